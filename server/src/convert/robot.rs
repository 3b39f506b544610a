//! Robots, their links and the fleet view on the wire.

use motion_engine::Setpoint;
use motion_proto::v1;

use super::session::state_to_wire;
use crate::error::{ServiceError, ServiceResult};
use crate::fleet::{DaemonStatus, RobotStatus};
use crate::robots::{NewRobot, RobotDef, RobotKind};
use crate::storage::RobotBackend;
use crate::validate::{self};

impl From<&RobotDef> for v1::Robot {
    fn from(r: &RobotDef) -> Self {
        let (backend, connected, session_id) = match &r.kind {
            RobotKind::Simulated(_) => (v1::BackendKind::Simulated, false, String::new()),
            RobotKind::Remote(slot) => (
                v1::BackendKind::Remote,
                slot.connected(),
                slot.session_id().unwrap_or_default(),
            ),
        };
        Self {
            name: r.name.clone(),
            backend: backend as i32,
            joints: r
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
            model: r.model.clone(),
            builtin: r.builtin,
            connected,
            session_id,
            created_ms: r.created_ms,
            warnings: r.warnings.clone(),
        }
    }
}

/// A robot to add.
pub fn new_robot(req: &v1::AddRobotRequest) -> ServiceResult<NewRobot> {
    validate::name("name", &req.name)?;
    let backend = match v1::BackendKind::try_from(req.backend) {
        Ok(v1::BackendKind::Simulated) => RobotBackend::Simulated,
        Ok(v1::BackendKind::Remote) => RobotBackend::Remote,
        _ => {
            return Err(ServiceError::invalid(
                "backend",
                "must be BACKEND_KIND_SIMULATED or BACKEND_KIND_REMOTE",
            ));
        }
    };
    Ok(NewRobot {
        name: req.name.clone(),
        backend,
        urdf: (!req.urdf.is_empty()).then(|| req.urdf.clone()),
        joints: validate::joints(&req.joints)?,
    })
}

/// A setpoint for a robot's link.
pub fn setpoint_to_wire(session_id: &str, lease_epoch: u64, s: &Setpoint) -> v1::LinkResponse {
    v1::LinkResponse {
        msg: Some(v1::link_response::Msg::Setpoint(v1::Setpoint {
            session_id: session_id.to_owned(),
            tick: s.tick,
            t: s.t,
            measurement_seq: s.measurement_seq,
            position: s.position.clone(),
            velocity: s.velocity.clone(),
            lease_epoch,
        })),
    }
}

impl From<&DaemonStatus> for v1::DaemonStatus {
    fn from(d: &DaemonStatus) -> Self {
        Self {
            id: d.record.id.clone(),
            address: d.record.address.clone(),
            version: d.record.version.clone(),
            up: d.up,
            heartbeat_age_s: d.heartbeat_age_s,
            started_unix_ms: d.record.started_ms,
            answering: d.this,
            sim_robot: d.record.sim_robot.clone(),
        }
    }
}

impl From<&RobotStatus> for v1::RobotStatus {
    fn from(r: &RobotStatus) -> Self {
        Self {
            name: r.name.clone(),
            kind: if r.simulated {
                v1::BackendKind::Simulated
            } else {
                v1::BackendKind::Remote
            } as i32,
            connected: r.connected,
            daemon: r.daemon.clone(),
            daemon_id: r.daemon_id.clone(),
            link: r.link.map(|l| v1::LinkStatus {
                states_per_s: l.states_per_s,
                last_state_age_s: l.last_state_age_s,
                states: l.states,
                sequence_gaps: l.sequence_gaps,
                stale_states: l.stale_states,
                setpoints_dropped: l.setpoints_dropped,
                dwell_p50_us: l.dwell_p50_us,
                dwell_p99_us: l.dwell_p99_us,
            }),
            sessions: r
                .sessions
                .iter()
                .map(|s| v1::FleetSession {
                    id: s.id.clone(),
                    owner: s.owner.clone(),
                    library: s.library.clone(),
                    version: s.version,
                    state: state_to_wire(s.state) as i32,
                    // This robot's own phase (a group's members differ).
                    phase: s
                        .members
                        .iter()
                        .find(|m| m.robot == r.name && m.phase.is_finite())
                        .map_or(s.stats.phase, |m| m.phase),
                    frequency_hz: s
                        .params
                        .as_ref()
                        .map_or(0.0, |p| p.k / std::f64::consts::TAU),
                    lateness_p99_us: s.stats.lateness_p99_us,
                    missed: s.stats.missed,
                    clamped: s.stats.clamped,
                    tracking_error_max_rad: s.stats.tracking_error_max_rad,
                    group: s.group.clone(),
                })
                .collect(),
            last_fault: r
                .last_fault
                .as_ref()
                .map(|f| f.1.clone())
                .unwrap_or_default(),
            last_fault_unix_ms: r.last_fault.as_ref().map_or(0, |f| f.0),
        }
    }
}
