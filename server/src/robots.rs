//! The robot registry: the built-in simulated humanoid, robots stored in
//! SQLite, parsed models (cached), and the live link of each remote robot.
//!
//! A remote robot's [`RemoteSlot`] is where its network link and the
//! session driving it meet: the session puts the link side of its queues
//! ([`RemoteLinkEnds`]) in the slot; whichever connection currently serves
//! the robot moves measurements in and setpoints out through them. A
//! reconnect therefore continues the same session (the engine's watchdog
//! held the robot in between). The slot's mutexes are only ever taken on
//! the async side; the RT thread owns the other ends of the queues.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use motion_engine::{JointLimits, RemoteLinkEnds};
use motion_proto::v1;
use motion_sim::HumanoidModel;

use crate::error::{ServiceError, ServiceResult};
use crate::storage::{RobotBackend, RobotRecord, Storage, StoredJoint};
use crate::validate;

/// Most joints a robot may have.
pub const MAX_JOINTS: usize = 256;

/// How a resolved robot is driven.
#[derive(Debug, Clone)]
pub enum RobotKind {
    /// A rapier humanoid built from this model for each session.
    Simulated(Arc<HumanoidModel>),
    /// A robot behind a link.
    Remote(Arc<RemoteSlot>),
}

/// A robot ready to drive.
#[derive(Debug, Clone)]
pub struct RobotDef {
    /// Name.
    pub name: String,
    /// Backend.
    pub kind: RobotKind,
    /// Joints, in the backend's order.
    pub joints: Vec<StoredJoint>,
    /// The configured built-in robot.
    pub builtin: bool,
    /// ms since the Unix epoch (0 for the built-in robot).
    pub created_ms: i64,
    /// URDF `<robot name>` when there is a URDF.
    pub model: String,
    /// What the URDF loader skipped.
    pub warnings: Vec<String>,
}

impl RobotDef {
    /// Joint limits for the engine.
    pub fn limits(&self) -> Vec<JointLimits> {
        self.joints
            .iter()
            .map(|j| JointLimits {
                name: j.name.clone(),
                lower: j.lower,
                upper: j.upper,
                max_velocity: j.max_velocity,
            })
            .collect()
    }

    /// The wire form.
    pub fn to_wire(&self) -> v1::Robot {
        let (backend, connected, session_id) = match &self.kind {
            RobotKind::Simulated(_) => (v1::BackendKind::Simulated, false, String::new()),
            RobotKind::Remote(slot) => (
                v1::BackendKind::Remote,
                slot.connected(),
                slot.session_id().unwrap_or_default(),
            ),
        };
        v1::Robot {
            name: self.name.clone(),
            backend: backend as i32,
            joints: self
                .joints
                .iter()
                .map(|j| v1::Joint {
                    name: j.name.clone(),
                    lower: j.lower,
                    upper: j.upper,
                    max_velocity: j.max_velocity,
                    max_effort: j.max_effort,
                })
                .collect(),
            model: self.model.clone(),
            builtin: self.builtin,
            connected,
            session_id,
            created_ms: self.created_ms,
            warnings: self.warnings.clone(),
        }
    }
}

/// The session currently driving a remote robot, as its link sees it.
#[derive(Debug)]
pub struct Driven {
    /// Session id.
    pub session_id: String,
    /// The link side of the session's queues.
    pub ends: RemoteLinkEnds,
    /// Set when a (re)connected link must drop queued setpoints first.
    pub fresh_link: bool,
}

/// Live state of one remote robot.
#[derive(Debug, Default)]
pub struct RemoteSlot {
    connected: AtomicBool,
    /// Newest measured positions, rad (the soft start begins there).
    last_pose: Mutex<Option<Vec<f64>>>,
    /// The session driving the robot, if any.
    pub driven: Mutex<Option<Driven>>,
}

impl RemoteSlot {
    /// A link is open.
    pub fn connected(&self) -> bool {
        self.connected.load(Ordering::Relaxed)
    }

    /// Marks a link open; false when one is open already.
    pub fn claim(&self) -> bool {
        self.connected
            .compare_exchange(false, true, Ordering::AcqRel, Ordering::Relaxed)
            .is_ok()
    }

    /// Marks the link closed.
    pub fn release(&self) {
        self.connected.store(false, Ordering::Release);
    }

    /// The driving session's id.
    pub fn session_id(&self) -> Option<String> {
        self.driven
            .lock()
            .ok()
            .and_then(|d| d.as_ref().map(|d| d.session_id.clone()))
    }

    /// Stores the newest measured pose.
    pub fn set_pose(&self, pose: &[f64]) {
        if let Ok(mut p) = self.last_pose.lock() {
            match p.as_mut() {
                Some(v) if v.len() == pose.len() => v.copy_from_slice(pose),
                _ => *p = Some(pose.to_vec()),
            }
        }
    }

    /// The newest measured pose, if any arrived.
    pub fn pose(&self) -> Option<Vec<f64>> {
        self.last_pose.lock().ok().and_then(|p| p.clone())
    }

    /// The newest pose, waiting up to `within` for a robot that has just
    /// linked to send its first state (a client that starts a session
    /// right after the robot shows up as connected would otherwise race
    /// it). Polls every 5 ms; `None` if nothing arrived or the link closed.
    pub async fn first_pose(&self, within: std::time::Duration) -> Option<Vec<f64>> {
        let deadline = tokio::time::Instant::now() + within;
        loop {
            if let Some(p) = self.pose() {
                return Some(p);
            }
            if !self.connected() || tokio::time::Instant::now() >= deadline {
                return None;
            }
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        }
    }
}

/// Every robot the daemon knows.
#[derive(Debug)]
pub struct Robots {
    builtin: Option<(String, Arc<HumanoidModel>)>,
    models: Mutex<HashMap<String, Arc<HumanoidModel>>>,
    slots: Mutex<HashMap<String, Arc<RemoteSlot>>>,
}

fn joints_of(model: &HumanoidModel) -> Vec<StoredJoint> {
    model
        .joints()
        .iter()
        .map(|j| StoredJoint {
            name: j.limits.name.clone(),
            lower: j.limits.lower,
            upper: j.limits.upper,
            max_velocity: j.limits.max_velocity,
            max_effort: j.effort,
        })
        .collect()
}

fn poisoned() -> ServiceError {
    ServiceError::Internal("robot registry lock poisoned".into())
}

impl Robots {
    /// The registry with the built-in simulated robot `builtin` (none when
    /// the name is empty).
    pub fn new(builtin: Option<(String, HumanoidModel)>) -> Self {
        Self {
            builtin: builtin.map(|(n, m)| (n, Arc::new(m))),
            models: Mutex::new(HashMap::new()),
            slots: Mutex::new(HashMap::new()),
        }
    }

    fn builtin_def(&self) -> Option<RobotDef> {
        self.builtin.as_ref().map(|(name, model)| RobotDef {
            name: name.clone(),
            kind: RobotKind::Simulated(model.clone()),
            joints: joints_of(model),
            builtin: true,
            created_ms: 0,
            model: model.name().to_owned(),
            warnings: model.warnings().to_vec(),
        })
    }

    fn slot(&self, name: &str) -> ServiceResult<Arc<RemoteSlot>> {
        let mut slots = self.slots.lock().map_err(|_| poisoned())?;
        Ok(slots.entry(name.to_owned()).or_default().clone())
    }

    fn def(&self, r: RobotRecord) -> ServiceResult<RobotDef> {
        let (kind, model, warnings) = match r.backend {
            RobotBackend::Simulated => {
                let cached = self
                    .models
                    .lock()
                    .map_err(|_| poisoned())?
                    .get(&r.name)
                    .cloned();
                let model = match cached {
                    Some(m) => m,
                    None => {
                        let urdf = r.urdf.as_deref().unwrap_or_default();
                        let m = Arc::new(HumanoidModel::from_urdf(urdf).map_err(|e| {
                            ServiceError::Internal(format!("stored URDF of `{}`: {e}", r.name))
                        })?);
                        self.models
                            .lock()
                            .map_err(|_| poisoned())?
                            .insert(r.name.clone(), m.clone());
                        m
                    }
                };
                let (name, warnings) = (model.name().to_owned(), model.warnings().to_vec());
                (RobotKind::Simulated(model), name, warnings)
            }
            RobotBackend::Remote => {
                let model = r
                    .urdf
                    .as_deref()
                    .and_then(|u| HumanoidModel::from_urdf(u).ok())
                    .map(|m| m.name().to_owned())
                    .unwrap_or_default();
                (RobotKind::Remote(self.slot(&r.name)?), model, Vec::new())
            }
        };
        Ok(RobotDef {
            name: r.name,
            kind,
            joints: r.joints,
            builtin: false,
            created_ms: r.created_ms,
            model,
            warnings,
        })
    }

    /// Looks a robot up by name.
    pub async fn resolve(&self, storage: &Storage, name: &str) -> ServiceResult<RobotDef> {
        if let Some(b) = self.builtin_def().filter(|b| b.name == name) {
            return Ok(b);
        }
        let record = storage
            .get_robot(name)
            .await?
            .ok_or_else(|| ServiceError::NotFound {
                kind: "robot",
                name: name.into(),
            })?;
        self.def(record)
    }

    /// Every robot: the built-in one first, then the stored ones by name.
    pub async fn list(&self, storage: &Storage) -> ServiceResult<Vec<RobotDef>> {
        let mut out: Vec<RobotDef> = self.builtin_def().into_iter().collect();
        for r in storage.list_robots().await? {
            out.push(self.def(r)?);
        }
        Ok(out)
    }

    /// Validates and stores a new robot.
    pub async fn add(
        &self,
        storage: &Storage,
        req: v1::AddRobotRequest,
    ) -> ServiceResult<RobotDef> {
        validate::name("name", &req.name)?;
        if self.builtin.as_ref().is_some_and(|(n, _)| *n == req.name) {
            return Err(ServiceError::AlreadyExists {
                kind: "robot",
                name: req.name,
            });
        }
        let model = if req.urdf.is_empty() {
            None
        } else {
            Some(
                HumanoidModel::from_urdf(&req.urdf)
                    .map_err(|e| ServiceError::invalid("urdf", e.to_string()))?,
            )
        };
        let (backend, joints) = match v1::BackendKind::try_from(req.backend) {
            Ok(v1::BackendKind::Simulated) => {
                let Some(m) = &model else {
                    return Err(ServiceError::invalid(
                        "urdf",
                        "a simulated robot needs a URDF",
                    ));
                };
                if !req.joints.is_empty() {
                    return Err(ServiceError::invalid(
                        "joints",
                        "a simulated robot's joints come from its URDF; leave `joints` empty",
                    ));
                }
                (RobotBackend::Simulated, joints_of(m))
            }
            Ok(v1::BackendKind::Remote) => match (&model, req.joints.is_empty()) {
                (Some(m), true) => (RobotBackend::Remote, joints_of(m)),
                (None, false) => (RobotBackend::Remote, validate_joints(&req.joints)?),
                (Some(_), false) => {
                    return Err(ServiceError::invalid(
                        "joints",
                        "give either a URDF or joints, not both",
                    ));
                }
                (None, true) => {
                    return Err(ServiceError::invalid(
                        "joints",
                        "a remote robot needs joints (or a URDF to read them from)",
                    ));
                }
            },
            _ => {
                return Err(ServiceError::invalid(
                    "backend",
                    "must be BACKEND_KIND_SIMULATED or BACKEND_KIND_REMOTE",
                ));
            }
        };
        if joints.len() > MAX_JOINTS {
            return Err(ServiceError::invalid(
                "joints",
                format!("{} joints; at most {MAX_JOINTS}", joints.len()),
            ));
        }
        let urdf = (!req.urdf.is_empty()).then_some(req.urdf.as_str());
        let record = storage
            .insert_robot(&req.name, backend, urdf, &joints)
            .await?
            .ok_or_else(|| ServiceError::AlreadyExists {
                kind: "robot",
                name: req.name.clone(),
            })?;
        if let (RobotBackend::Simulated, Some(m)) = (backend, model) {
            self.models
                .lock()
                .map_err(|_| poisoned())?
                .insert(req.name.clone(), Arc::new(m));
        }
        self.def(record)
    }

    /// Removes a stored robot that nothing uses; `in_use` says whether a
    /// session drives it.
    pub async fn remove(&self, storage: &Storage, name: &str, in_use: bool) -> ServiceResult<()> {
        let def = self.resolve(storage, name).await?;
        if def.builtin {
            return Err(ServiceError::FailedPrecondition(format!(
                "`{name}` is the built-in simulated robot (configured with --sim-robot, not stored)"
            )));
        }
        if in_use {
            return Err(ServiceError::FailedPrecondition(format!(
                "robot `{name}` is driven by a running session; stop it first"
            )));
        }
        if let RobotKind::Remote(slot) = &def.kind
            && slot.connected()
        {
            return Err(ServiceError::FailedPrecondition(format!(
                "robot `{name}` has a link open; disconnect it first"
            )));
        }
        if !storage.delete_robot(name).await? {
            return Err(ServiceError::NotFound {
                kind: "robot",
                name: name.into(),
            });
        }
        self.models.lock().map_err(|_| poisoned())?.remove(name);
        self.slots.lock().map_err(|_| poisoned())?.remove(name);
        Ok(())
    }
}

fn validate_joints(joints: &[v1::Joint]) -> ServiceResult<Vec<StoredJoint>> {
    let mut out: Vec<StoredJoint> = Vec::with_capacity(joints.len());
    for (i, j) in joints.iter().enumerate() {
        let field = format!("joints[{i}]");
        validate::label(&format!("{field}.name"), &j.name)?;
        if out.iter().any(|o| o.name == j.name) {
            return Err(ServiceError::invalid(
                format!("{field}.name"),
                format!("`{}` repeats", j.name),
            ));
        }
        if !(j.lower.is_finite() && j.upper.is_finite() && j.lower < j.upper) {
            return Err(ServiceError::invalid(
                field,
                format!(
                    "limits [{}, {}] rad must be finite with lower < upper",
                    j.lower, j.upper
                ),
            ));
        }
        if !(j.max_velocity.is_finite() && j.max_velocity > 0.0) {
            return Err(ServiceError::invalid(
                format!("{field}.max_velocity"),
                format!("{} rad/s must be finite and > 0", j.max_velocity),
            ));
        }
        if !(j.max_effort.is_finite() && j.max_effort >= 0.0) {
            return Err(ServiceError::invalid(
                format!("{field}.max_effort"),
                format!("{} N*m must be finite and >= 0", j.max_effort),
            ));
        }
        out.push(StoredJoint {
            name: j.name.clone(),
            lower: j.lower,
            upper: j.upper,
            max_velocity: j.max_velocity,
            max_effort: j.max_effort,
        });
    }
    Ok(out)
}
