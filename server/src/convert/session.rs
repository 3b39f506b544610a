//! Sessions and groups on the wire: starts, modulations, stops,
//! perturbations, and what Get/List/Watch answer.

use motion_engine::{SessionState, StopMode};
use motion_policy::{EffectiveParams, Frequency, Modulation};
use motion_proto::v1;

use super::pattern::pattern_sel;
use crate::error::{ServiceError, ServiceResult};
use crate::sessions::{
    MemberSpec, Perturbation, ReplayItem, ReplayStart, SessionView, StartSpec, StatsView,
    ViewState, WatchSample,
};
use crate::storage::EventRecord;
use crate::validate::{self, in_range, in_range_opt};

/// Bounds of a modulation (what the policy and the robots' physics
/// allow): amplitude ×(0, 10], frequency (0, 20] Hz or ×(0, 10], midpoint
/// offsets within ±2π rad, coupling gains α_u ≤ 1e5 1/rad² and α_y ≤ 1000
/// 1/s (a 1 ms time constant: stronger coupling only amplifies sensor
/// noise and, past the tick rate, turns the policy state non-finite),
/// ramps ≤ 60 s.
pub fn modulation(m: &v1::Modulation) -> ServiceResult<Modulation> {
    let frequency = match (
        in_range_opt("modulation.frequency_hz", m.frequency_hz, 1e-3, 20.0, "Hz")?,
        in_range_opt(
            "modulation.frequency_scale",
            m.frequency_scale,
            1e-3,
            10.0,
            "x",
        )?,
    ) {
        (Some(hz), _) => Some(Frequency::Hz(hz)),
        (None, Some(s)) => Some(Frequency::Scale(s)),
        (None, None) => None,
    };
    if m.midpoint_offset.len() > 4096 {
        return Err(ServiceError::invalid(
            "modulation.midpoint_offset",
            format!("{} values; at most one per DOF", m.midpoint_offset.len()),
        ));
    }
    for (i, &o) in m.midpoint_offset.iter().enumerate() {
        in_range(
            &format!("modulation.midpoint_offset[{i}]"),
            o,
            -std::f64::consts::TAU,
            std::f64::consts::TAU,
            "rad",
        )?;
    }
    Ok(Modulation {
        amplitude_scale: in_range_opt(
            "modulation.amplitude_scale",
            m.amplitude_scale,
            1e-3,
            10.0,
            "x",
        )?,
        frequency,
        midpoint_offset: (!m.midpoint_offset.is_empty()).then(|| m.midpoint_offset.clone()),
        alpha_u: in_range_opt("modulation.alpha_u", m.alpha_u, 0.0, 1e5, "1/rad^2")?,
        alpha_y: in_range_opt("modulation.alpha_y", m.alpha_y, 0.0, 1000.0, "1/s")?,
        ramp: in_range("modulation.ramp_s", m.ramp_s, 0.0, 60.0, "s")?,
    })
}

fn mapping(field: &str, m: &[v1::DofMapping]) -> ServiceResult<Vec<(String, String)>> {
    let mut mapping = Vec::with_capacity(m.len());
    for (i, m) in m.iter().enumerate() {
        validate::label(&format!("{field}[{i}].dof"), &m.dof)?;
        validate::label(&format!("{field}[{i}].joint"), &m.joint)?;
        if mapping.iter().any(|(d, _): &(String, String)| *d == m.dof) {
            return Err(ServiceError::invalid(
                field,
                format!("DOF `{}` is mapped twice", m.dof),
            ));
        }
        mapping.push((m.dof.clone(), m.joint.clone()));
    }
    Ok(mapping)
}

fn keepalive(k: f64) -> ServiceResult<Option<f64>> {
    match k {
        0.0 => Ok(None),
        k => Ok(Some(in_range("keepalive_s", k, 0.05, 10.0, "s")?)),
    }
}

/// A group start by `owner`: a name, 1–16 members at offsets in [0, 1)
/// cycles.
pub fn group_spec(req: &v1::StartGroupRequest, owner: &str) -> ServiceResult<StartSpec> {
    validate::name("name", &req.name)?;
    if req.members.is_empty() || req.members.len() > crate::sessions::MAX_MEMBERS {
        return Err(ServiceError::invalid(
            "members",
            format!(
                "{} members; a group has 1 to {}",
                req.members.len(),
                crate::sessions::MAX_MEMBERS
            ),
        ));
    }
    let mut members = Vec::with_capacity(req.members.len());
    for (i, m) in req.members.iter().enumerate() {
        validate::name(&format!("members[{i}].robot"), &m.robot)?;
        let offset = m.offset_cycles;
        if !(0.0..1.0).contains(&offset) {
            return Err(ServiceError::invalid(
                format!("members[{i}].offset_cycles"),
                format!("{offset} cycles is outside [0, 1)"),
            ));
        }
        members.push(MemberSpec {
            robot: m.robot.clone(),
            offset_cycles: offset,
            mapping: mapping(&format!("members[{i}].mapping"), &m.mapping)?,
        });
    }
    Ok(StartSpec {
        group: Some(req.name.clone()),
        members,
        pattern: pattern_sel(req.pattern.as_ref(), "pattern")?,
        tick_hz: validate::tick_hz(req.tick_hz)?,
        soft_start_s: in_range(
            "soft_start_s",
            req.soft_start_s.unwrap_or(1.0),
            0.0,
            30.0,
            "s",
        )?,
        modulation: modulation(&req.modulation.clone().unwrap_or_default())?,
        owner: owner.to_owned(),
        take_over: req.take_over,
        keepalive_s: keepalive(req.keepalive_s)?,
        record: false,
        pace_early: None,
    })
}

/// A session start by `owner`.
pub fn start_spec(req: &v1::StartSessionRequest, owner: &str) -> ServiceResult<StartSpec> {
    validate::name("robot", &req.robot)?;
    Ok(StartSpec {
        group: None,
        members: vec![MemberSpec {
            robot: req.robot.clone(),
            offset_cycles: 0.0,
            mapping: mapping("mapping", &req.mapping)?,
        }],
        pattern: pattern_sel(req.pattern.as_ref(), "pattern")?,
        tick_hz: validate::tick_hz(req.tick_hz)?,
        soft_start_s: in_range(
            "soft_start_s",
            req.soft_start_s.unwrap_or(1.0),
            0.0,
            30.0,
            "s",
        )?,
        modulation: modulation(&req.modulation.clone().unwrap_or_default())?,
        owner: owner.to_owned(),
        take_over: req.take_over,
        keepalive_s: keepalive(req.keepalive_s)?,
        record: req.record,
        pace_early: in_range_opt(
            "pace_early",
            req.pace_early,
            0.0,
            motion_engine::MAX_PACE_EARLY,
            "periods",
        )?,
    })
}

/// A stop mode (unset = hold); decay time [0, 60] s.
pub fn stop_mode(mode: i32, decay_s: f64) -> ServiceResult<StopMode> {
    match v1::StopMode::try_from(mode) {
        Ok(v1::StopMode::Unspecified | v1::StopMode::Hold) => Ok(StopMode::Hold),
        Ok(v1::StopMode::EndOfCycle) => Ok(StopMode::EndOfCycle),
        Ok(v1::StopMode::Decay) => Ok(StopMode::Decay {
            seconds: in_range("decay_s", decay_s, 0.0, 60.0, "s")?,
        }),
        Err(_) => Err(ServiceError::invalid(
            "mode",
            format!("unknown stop mode {mode}"),
        )),
    }
}

/// A perturbation: joints to block or a link to push, in a window of
/// [0, 600] s starting [0, 600] s from now.
pub fn perturbation(req: &v1::PerturbSessionRequest) -> ServiceResult<Perturbation> {
    let start_in_s = in_range("start_in_s", req.start_in_s, 0.0, 600.0, "s")?;
    let robot = if req.robot.is_empty() {
        None
    } else {
        validate::name("robot", &req.robot)?;
        Some(req.robot.clone())
    };
    let duration_s = in_range("duration_s", req.duration_s, 0.0, 600.0, "s")?;
    if !req.push_link.is_empty() {
        if !req.joints.is_empty() {
            return Err(ServiceError::invalid(
                "joints",
                "give either joints to block or a link to push, not both",
            ));
        }
        validate::label("push_link", &req.push_link)?;
        return Ok(Perturbation::Push {
            robot,
            link: req.push_link.clone(),
            force_n: validate::force(&req.force_n)?,
            start_in_s,
            duration_s,
        });
    }
    if !req.force_n.is_empty() {
        return Err(ServiceError::invalid("force_n", "only with push_link"));
    }
    if req.joints.is_empty() {
        return Err(ServiceError::invalid(
            "joints",
            "name at least one joint to block (or a push_link)",
        ));
    }
    for (i, j) in req.joints.iter().enumerate() {
        validate::label(&format!("joints[{i}]"), j)?;
    }
    Ok(Perturbation::Block {
        robot,
        joints: req.joints.clone(),
        start_in_s,
        duration_s,
    })
}

/// The wire state.
pub fn state_to_wire(s: ViewState) -> v1::SessionState {
    match s {
        ViewState::Aborted => v1::SessionState::Aborted,
        ViewState::Engine(s) => engine_state_to_wire(s),
    }
}

fn engine_state_to_wire(s: SessionState) -> v1::SessionState {
    match s {
        SessionState::Starting => v1::SessionState::Starting,
        SessionState::Running => v1::SessionState::Running,
        SessionState::Holding => v1::SessionState::Holding,
        SessionState::Stopping => v1::SessionState::Stopping,
        SessionState::Stopped => v1::SessionState::Stopped,
        SessionState::Faulted => v1::SessionState::Faulted,
    }
}

/// Parameters on the wire (frequency in Hz).
pub fn params_to_wire(p: &EffectiveParams) -> v1::Parameters {
    v1::Parameters {
        e0: p.e0,
        frequency_hz: p.k / std::f64::consts::TAU,
        midpoint: p.midpoint.clone(),
        alpha_u: p.alpha_u,
        alpha_y: p.alpha_y,
    }
}

fn stats_to_wire(s: &StatsView) -> v1::TickStats {
    v1::TickStats {
        ticks: s.ticks,
        missed: s.missed,
        clamped: s.clamped,
        dropped_samples: s.dropped_frames,
        lateness_p50_us: s.lateness_p50_us,
        lateness_p99_us: s.lateness_p99_us,
        lateness_max_us: s.lateness_max_us,
        compute_p99_us: s.compute_p99_us,
        realtime: s.realtime,
        stale_ticks: s.stale_ticks,
        paced_ticks: s.paced_ticks,
        tracking_error_max_rad: s.tracking_error_max_rad,
        tracking_error_rms_rad: s.tracking_error_rms_rad,
        cpu: s.cpu.map(|c| c as u32),
    }
}

impl From<&SessionView> for v1::SessionInfo {
    fn from(v: &SessionView) -> Self {
        Self {
            id: v.id.clone(),
            robot: v.robot.clone(),
            library: v.library.clone(),
            version: v.version,
            state: state_to_wire(v.state) as i32,
            phase: v.stats.phase,
            tick_hz: v.tick_hz,
            parameters: v.params.as_ref().map(params_to_wire),
            stats: Some(stats_to_wire(&v.stats)),
            dof_names: v.dof_names.clone(),
            joints: v.joints.clone(),
            started_unix_ms: v.started_ms,
            ended_unix_ms: v.ended_ms.unwrap_or(0),
            owner: v.owner.clone(),
            group: v.group.clone(),
            keepalive_s: v.keepalive_s.unwrap_or(0.0),
            daemon_id: v.daemon.clone(),
        }
    }
}

impl From<&EventRecord> for v1::SessionEvent {
    fn from(e: &EventRecord) -> Self {
        Self {
            unix_ms: e.unix_ms,
            kind: e.kind.clone(),
            detail_json: e.detail_json.clone(),
        }
    }
}

impl From<&WatchSample> for v1::WatchSessionResponse {
    fn from(s: &WatchSample) -> Self {
        let f = &s.frame;
        Self {
            t: f.t,
            tick: f.tick,
            phase: f.phase,
            energy: f.energy,
            state: engine_state_to_wire(f.state) as i32,
            y: f.y.clone(),
            ydot: f.ydot.clone(),
            measured: f.measured.clone(),
            setpoint: f.setpoint.clone(),
            lost: s.lost,
            tick_unix_ns: s.tick_unix_ns,
            started_unix_ns: s.started_unix_ns,
            parameters: Some(params_to_wire(&f.params)),
            events: s.events.iter().map(|e| e.as_ref().into()).collect(),
        }
    }
}

impl From<&SessionView> for v1::GroupInfo {
    fn from(v: &SessionView) -> Self {
        Self {
            name: v.group.clone(),
            session_id: v.id.clone(),
            state: state_to_wire(v.state) as i32,
            phase: v.stats.phase,
            members: v
                .members
                .iter()
                .map(|m| v1::GroupMember {
                    robot: m.robot.clone(),
                    session_id: v.id.clone(),
                    offset_cycles: m.offset_cycles,
                    phase: m.phase,
                    phase_error_cycles: m.phase_error_cycles,
                    joints: m.joints.clone(),
                })
                .collect(),
            owner: v.owner.clone(),
            library: v.library.clone(),
            version: v.version,
            tick: v.tick,
            parameters: v.params.as_ref().map(params_to_wire),
        }
    }
}

/// A replay's first message.
pub fn replay_header(s: &ReplayStart) -> v1::ReplaySessionResponse {
    v1::ReplaySessionResponse {
        item: Some(v1::replay_session_response::Item::Header(
            v1::ReplayHeader {
                joints: s.joints.clone(),
                tick_hz: s.tick_hz,
                recorded_ticks: s.recorded_ticks,
            },
        )),
    }
}

/// A replay's trajectory chunk or verdict; `start` names the joints and
/// gives the tick rate.
pub fn replay_item(item: ReplayItem, start: &ReplayStart) -> v1::ReplaySessionResponse {
    use v1::replay_session_response::Item;
    let item = match item {
        ReplayItem::Rows { ticks, setpoints } => Item::Trajectory(v1::ReplayTrajectory {
            ticks,
            setpoints_rad: setpoints,
        }),
        ReplayItem::Done(o) => Item::Result(v1::ReplayResult {
            identical: o.identical(),
            ticks_compared: o.report.ticks,
            recorded_ticks: o.recorded_ticks,
            incomplete: o.incomplete,
            lost_ticks: o.lost_ticks,
            first_difference: o.report.first_difference.map(|d| v1::ReplayDifference {
                tick: d.tick,
                time_s: d.tick as f64 / start.tick_hz,
                joint: start.joints.get(d.joint).cloned().unwrap_or_default(),
                recorded_rad: d.recorded,
                replayed_rad: d.replayed,
            }),
        }),
    };
    v1::ReplaySessionResponse { item: Some(item) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modulations_are_bounded_and_nan_fails() {
        let ok = v1::Modulation {
            amplitude_scale: Some(1.5),
            alpha_u: Some(800.0),
            alpha_y: Some(50.0),
            ..Default::default()
        };
        assert!(modulation(&ok).is_ok());
        for bad in [
            v1::Modulation {
                alpha_y: Some(1e9),
                ..Default::default()
            },
            v1::Modulation {
                amplitude_scale: Some(f64::NAN),
                ..Default::default()
            },
            v1::Modulation {
                midpoint_offset: vec![100.0],
                ..Default::default()
            },
            v1::Modulation {
                ramp_s: -1.0,
                ..Default::default()
            },
        ] {
            assert!(modulation(&bad).is_err(), "{bad:?}");
        }
    }
}
