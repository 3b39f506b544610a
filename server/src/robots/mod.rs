//! The robot registry: the built-in simulated humanoid, robots stored in
//! SQLite, parsed models (cached), and the live [`RemoteSlot`] of each
//! remote robot (where its network link and the session driving it meet).

mod slot;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use motion_engine::JointLimits;
use motion_sim::HumanoidModel;

pub use slot::{LinkQuality, RemoteSlot};

use crate::error::{ServiceError, ServiceResult};
use crate::storage::{RobotBackend, RobotRecord, Storage, StoredJoint};
use crate::sync::Locked;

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
}

/// A robot to add, validated at the boundary (names, joint limits).
#[derive(Debug, Clone, PartialEq)]
pub struct NewRobot {
    /// Unique name.
    pub name: String,
    /// Where its setpoints go.
    pub backend: RobotBackend,
    /// A URDF document (required for simulated robots; optional for remote
    /// ones, which then take their joints from it).
    pub urdf: Option<String>,
    /// Joints of a remote robot without a URDF (empty otherwise).
    pub joints: Vec<StoredJoint>,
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
        Ok(self
            .slots
            .locked()
            .entry(name.to_owned())
            .or_default()
            .clone())
    }

    fn def(&self, r: RobotRecord) -> ServiceResult<RobotDef> {
        let (kind, model, warnings) = match r.backend {
            RobotBackend::Simulated => {
                let cached = self.models.locked().get(&r.name).cloned();
                let model = match cached {
                    Some(m) => m,
                    None => {
                        let urdf = r.urdf.as_deref().unwrap_or_default();
                        let m = Arc::new(HumanoidModel::from_urdf(urdf).map_err(|e| {
                            ServiceError::Internal(format!("stored URDF of `{}`: {e}", r.name))
                        })?);
                        self.models.locked().insert(r.name.clone(), m.clone());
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

    /// The link figures of every remote robot known here, as (name, JSON
    /// of its [`LinkQuality`]): what the heartbeat publishes on the leases
    /// it renews, for the other daemons' fleet views (a held robot whose
    /// link dropped is published too: disconnected).
    pub fn published_links(&self) -> Vec<(String, String)> {
        let slots: Vec<(String, Arc<RemoteSlot>)> = self
            .slots
            .locked()
            .iter()
            .map(|(n, s)| (n.clone(), s.clone()))
            .collect();
        slots
            .into_iter()
            .filter_map(|(n, s)| serde_json::to_string(&s.quality()).ok().map(|j| (n, j)))
            .collect()
    }

    /// Every robot: the built-in one first, then the stored ones by name.
    pub async fn list(&self, storage: &Storage) -> ServiceResult<Vec<RobotDef>> {
        let mut out: Vec<RobotDef> = self.builtin_def().into_iter().collect();
        for r in storage.list_robots().await? {
            out.push(self.def(r)?);
        }
        Ok(out)
    }

    /// Stores a new robot (validated at the boundary): a simulated robot's
    /// joints come from its URDF, a remote robot's from its URDF or from
    /// `joints`.
    pub async fn add(&self, storage: &Storage, new: NewRobot) -> ServiceResult<RobotDef> {
        if self.builtin.as_ref().is_some_and(|(n, _)| *n == new.name) {
            return Err(ServiceError::AlreadyExists {
                kind: "robot",
                name: new.name,
            });
        }
        let model = match &new.urdf {
            None => None,
            Some(urdf) => Some(HumanoidModel::from_urdf(urdf).map_err(|e| match e {
                motion_sim::SimError::TooLarge { .. } => {
                    ServiceError::ResourceExhausted(format!("urdf: {e}"))
                }
                e => ServiceError::invalid("urdf", e.to_string()),
            })?),
        };
        let joints = match (new.backend, &model, new.joints.is_empty()) {
            (RobotBackend::Simulated, None, _) => {
                return Err(ServiceError::invalid(
                    "urdf",
                    "a simulated robot needs a URDF",
                ));
            }
            (RobotBackend::Simulated, Some(_), false) => {
                return Err(ServiceError::invalid(
                    "joints",
                    "a simulated robot's joints come from its URDF; leave `joints` empty",
                ));
            }
            (_, Some(m), true) => joints_of(m),
            (RobotBackend::Remote, None, false) => new.joints.clone(),
            (RobotBackend::Remote, Some(_), false) => {
                return Err(ServiceError::invalid(
                    "joints",
                    "give either a URDF or joints, not both",
                ));
            }
            (RobotBackend::Remote, None, true) => {
                return Err(ServiceError::invalid(
                    "joints",
                    "a remote robot needs joints (or a URDF to read them from)",
                ));
            }
        };
        if joints.len() > MAX_JOINTS {
            return Err(ServiceError::invalid(
                "joints",
                format!("{} joints; at most {MAX_JOINTS}", joints.len()),
            ));
        }
        let record = storage
            .insert_robot(&new.name, new.backend, new.urdf.as_deref(), &joints)
            .await?
            .ok_or_else(|| ServiceError::AlreadyExists {
                kind: "robot",
                name: new.name.clone(),
            })?;
        if let (RobotBackend::Simulated, Some(m)) = (new.backend, model) {
            self.models.locked().insert(new.name.clone(), Arc::new(m));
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
        self.models.locked().remove(name);
        self.slots.locked().remove(name);
        Ok(())
    }
}
