//! Every conversion between the wire types (`motion.v1`) and the domain
//! types, in one place. Wire → domain conversions validate (through
//! `validate.rs`) and answer INVALID_ARGUMENT naming the field; domain →
//! wire conversions cannot fail.

use motion_engine::{SessionState, Setpoint, StopMode};
use motion_policy::{
    EffectiveParams, FitMethod, FitOptions, FitReport, Frequency, Modulation, PreprocessOptions,
};
use motion_proto::v1;

use crate::auth::Role;
use crate::error::{ServiceError, ServiceResult};
use crate::fleet::RobotStatus;
use crate::library::PatternSel;
use crate::robots::{NewRobot, RobotDef, RobotKind};
use crate::sessions::{
    MemberSpec, Perturbation, SessionView, StartSpec, StatsView, ViewState, WatchSample,
};
use crate::storage::{
    AuditRecord, DemoInfo, EventRecord, PatternRecord, RobotBackend, TokenRecord,
};
use crate::validate::{self, finite_opt, in_range, in_range_opt};

impl From<&DemoInfo> for v1::DemonstrationInfo {
    fn from(d: &DemoInfo) -> Self {
        Self {
            name: d.name.clone(),
            dof_names: d.dof_names.clone(),
            units: d.units.clone(),
            tags: d.tags.clone(),
            source: d.source.clone(),
            samples: d.samples,
            duration_s: d.duration_s,
            created_unix_ms: d.created_ms,
        }
    }
}

/// Wire method from the domain's.
pub fn method_to_wire(m: FitMethod) -> v1::FitMethod {
    match m {
        FitMethod::Batch => v1::FitMethod::Batch,
        FitMethod::Lwr => v1::FitMethod::Lwr,
        FitMethod::Rls => v1::FitMethod::Rls,
    }
}

fn report_to_wire(r: &FitReport) -> v1::FitReport {
    v1::FitReport {
        frequency_hz: r.frequency_hz,
        frequency_extracted: r.frequency_extracted,
        periods: r.periods,
        samples: r.samples as u64,
        dofs: r
            .dofs
            .iter()
            .map(|d| v1::DofQuality {
                name: d.name.clone(),
                forcing_nrmse: d.forcing_nrmse,
                trajectory_nrmse: d.trajectory_nrmse,
            })
            .collect(),
        warnings: r.warnings.clone(),
        frequency_analysis: r.frequency_analysis.as_ref().map(analysis_to_wire),
    }
}

fn analysis_to_wire(a: &motion_policy::FrequencyReport) -> v1::FrequencyAnalysis {
    v1::FrequencyAnalysis {
        confidence: a.confidence,
        summary: a.summary(),
        dofs: a
            .dofs
            .iter()
            .map(|d| v1::DofPeriodicity {
                name: d.name.clone(),
                role: d.role.as_str().into(),
                exclusion: d
                    .exclusion
                    .map(|e| e.as_str().to_owned())
                    .unwrap_or_default(),
                score: d.score,
                own_hz: d.own_hz,
                drift: d.drift,
                reason: d.reason.clone(),
            })
            .collect(),
        alternatives: a
            .alternatives
            .iter()
            .map(|c| v1::FrequencyCandidate {
                hz: c.hz,
                score: c.score,
                ratio: c.ratio,
                kind: match c.kind {
                    motion_policy::CandidateKind::Harmonic => "harmonic",
                    motion_policy::CandidateKind::MultiplePeriod => "multiple_period",
                    motion_policy::CandidateKind::Unrelated => "unrelated",
                }
                .into(),
                label: c.label.clone(),
                reason: c.reason.clone(),
            })
            .collect(),
        refinement: a.refinement.as_str().into(),
    }
}

impl From<&PatternRecord> for v1::PatternInfo {
    fn from(p: &PatternRecord) -> Self {
        Self {
            library: p.library.clone(),
            version: p.version,
            demonstration: p.demonstration.clone(),
            method: method_to_wire(p.pattern.method) as i32,
            frequency_hz: p.pattern.frequency_hz,
            dof_names: p.pattern.dof_names.clone(),
            created_unix_ms: p.created_ms,
            report: p.pattern.report.as_ref().map(report_to_wire),
            parameters_json: p.parameters_json.clone(),
        }
    }
}

fn finite(field: &str, v: Option<f64>) -> ServiceResult<Option<f64>> {
    finite_opt(field, v)
}

/// Fit options from the wire parameters (unset = the paper's defaults).
pub fn fit_options(p: &v1::FitParameters) -> ServiceResult<FitOptions> {
    let method = match v1::FitMethod::try_from(p.method) {
        Ok(v1::FitMethod::Unspecified | v1::FitMethod::Batch) => FitMethod::Batch,
        Ok(v1::FitMethod::Lwr) => FitMethod::Lwr,
        Ok(v1::FitMethod::Rls) => FitMethod::Rls,
        Err(_) => {
            return Err(ServiceError::invalid(
                "parameters.method",
                format!("unknown method {} (expected BATCH, LWR or RLS)", p.method),
            ));
        }
    };
    let d = FitOptions::default();
    if p.midpoint.iter().any(|v| !v.is_finite()) {
        return Err(ServiceError::invalid(
            "parameters.midpoint",
            "values must be finite",
        ));
    }
    let kernels = p.kernels.unwrap_or(d.kernels as u32);
    if !(2..=1000).contains(&kernels) {
        return Err(ServiceError::invalid(
            "parameters.kernels",
            format!("{kernels} is outside [2, 1000]"),
        ));
    }
    Ok(FitOptions {
        method,
        frequency_hz: finite("parameters.frequency_hz", p.frequency_hz)?,
        kernels: kernels as usize,
        width: finite("parameters.width", p.width)?,
        mu: finite("parameters.mu", p.mu)?.unwrap_or(d.mu),
        beta: finite("parameters.beta", p.beta)?.unwrap_or(d.beta),
        e0: finite("parameters.e0", p.e0)?.unwrap_or(d.e0),
        midpoint: (!p.midpoint.is_empty()).then(|| p.midpoint.clone()),
        lambda: finite("parameters.lambda", p.lambda)?.unwrap_or(d.lambda),
        frequency_from: if p.frequency_from.is_empty() {
            None
        } else {
            for (i, d) in p.frequency_from.iter().enumerate() {
                validate::label(&format!("parameters.frequency_from[{i}]"), d)?;
            }
            Some(p.frequency_from.clone())
        },
        preprocess: PreprocessOptions {
            dt: None,
            smoothing: finite("parameters.smoothing_s", p.smoothing_s)?.unwrap_or(0.0),
        },
        ..d
    })
}

/// The parameters as the user gave them, as JSON (stored with the pattern).
pub fn parameters_json(p: &v1::FitParameters) -> String {
    let method = v1::FitMethod::try_from(p.method).map_or("unknown", |m| m.as_str_name());
    serde_json::json!({
        "method": method,
        "frequency_hz": p.frequency_hz,
        "kernels": p.kernels,
        "width": p.width,
        "mu": p.mu,
        "beta": p.beta,
        "e0": p.e0,
        "midpoint": p.midpoint,
        "lambda": p.lambda,
        "smoothing_s": p.smoothing_s,
        "frequency_from": p.frequency_from,
    })
    .to_string()
}

/// A pattern reference (INVALID_ARGUMENT `pattern` when missing).
pub fn pattern_sel(r: Option<&v1::PatternRef>, field: &str) -> ServiceResult<PatternSel> {
    let r = r.ok_or_else(|| ServiceError::invalid(field, "missing"))?;
    validate::name(&format!("{field}.library"), &r.library)?;
    Ok(PatternSel {
        library: r.library.clone(),
        version: (r.version != 0).then_some(r.version),
    })
}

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
            parameters: Some(params_to_wire(&f.params)),
            events: s.events.iter().map(|e| e.as_ref().into()).collect(),
        }
    }
}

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
pub fn setpoint_to_wire(session_id: &str, s: &Setpoint) -> v1::LinkResponse {
    v1::LinkResponse {
        msg: Some(v1::link_response::Msg::Setpoint(v1::Setpoint {
            session_id: session_id.to_owned(),
            tick: s.tick,
            t: s.t,
            measurement_seq: s.measurement_seq,
            position: s.position.clone(),
            velocity: s.velocity.clone(),
        })),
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
            link: r.link.map(|l| v1::LinkStatus {
                states_per_s: l.states_per_s,
                last_state_age_s: l.last_state_age_s,
                states: l.states,
                sequence_gaps: l.sequence_gaps,
                stale_states: l.stale_states,
                setpoints_dropped: l.setpoints_dropped,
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

/// A token to create, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct NewTokenSpec {
    /// Unique name.
    pub name: String,
    /// Role.
    pub role: Role,
    /// Robots it is limited to.
    pub robots: Vec<String>,
    /// Lifetime, s (`None`: never expires).
    pub expires_in_s: Option<f64>,
}

/// Checks a token request: a valid name, a role, robots that fit the role
/// (none for admin, exactly one for robot), a lifetime within 10 years.
pub fn token_spec(
    name: &str,
    role: Option<Role>,
    robots: &[String],
    expires_in_s: f64,
) -> ServiceResult<NewTokenSpec> {
    validate::name("name", name)?;
    let role = role.ok_or_else(|| {
        ServiceError::invalid(
            "role",
            "give ROLE_VIEWER, ROLE_OPERATOR, ROLE_ADMIN or ROLE_ROBOT",
        )
    })?;
    for (i, r) in robots.iter().enumerate() {
        validate::name(&format!("robots[{i}]"), r)?;
    }
    match (role, robots.len()) {
        (Role::Admin, n) if n > 0 => {
            return Err(ServiceError::invalid(
                "robots",
                "an admin token is never limited to robots",
            ));
        }
        (Role::Robot, n) if n != 1 => {
            return Err(ServiceError::invalid(
                "robots",
                format!("a robot token is bound to exactly one robot ({n} given)"),
            ));
        }
        _ => {}
    }
    let expires_in_s = match expires_in_s {
        0.0 => None,
        s => Some(in_range(
            "expires_in_s",
            s,
            1.0,
            crate::auth::MAX_TOKEN_LIFETIME_S,
            "s",
        )?),
    };
    Ok(NewTokenSpec {
        name: name.to_owned(),
        role,
        robots: robots.to_vec(),
        expires_in_s,
    })
}

/// A token to create, from the wire.
pub fn new_token(req: &v1::CreateTokenRequest) -> ServiceResult<NewTokenSpec> {
    let role = match v1::Role::try_from(req.role) {
        Ok(v1::Role::Viewer) => Some(Role::Viewer),
        Ok(v1::Role::Operator) => Some(Role::Operator),
        Ok(v1::Role::Admin) => Some(Role::Admin),
        Ok(v1::Role::Robot) => Some(Role::Robot),
        Ok(v1::Role::Unspecified) | Err(_) => None,
    };
    token_spec(&req.name, role, &req.robots, req.expires_in_s)
}

impl From<&TokenRecord> for v1::TokenInfo {
    fn from(t: &TokenRecord) -> Self {
        let role = match Role::parse(&t.role) {
            Some(Role::Viewer) => v1::Role::Viewer,
            Some(Role::Operator) => v1::Role::Operator,
            Some(Role::Admin) => v1::Role::Admin,
            Some(Role::Robot) => v1::Role::Robot,
            None => v1::Role::Unspecified,
        };
        Self {
            name: t.name.clone(),
            role: role as i32,
            robots: t.robots.clone(),
            created_unix_ms: t.created_ms,
            expires_unix_ms: t.expires_ms.unwrap_or(0),
            revoked_unix_ms: t.revoked_ms.unwrap_or(0),
            last_used_unix_ms: t.last_used_ms.unwrap_or(0),
        }
    }
}

impl From<&AuditRecord> for v1::AuditEntry {
    fn from(e: &AuditRecord) -> Self {
        Self {
            unix_ms: e.unix_ms,
            identity: e.identity.clone(),
            role: e.role.clone(),
            method: e.method.clone(),
            target: e.target.clone(),
            robot: e.robot.clone(),
            code: e.code.clone(),
            detail: e.detail.clone(),
            peer: e.peer.clone(),
        }
    }
}

/// A duration as people type it: `90d`, `12h`, `30m`, `45s`, `2w`, or plain
/// seconds; returns seconds (finite, > 0).
pub fn duration_s(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let (number, unit) = match t.find(|c: char| c.is_ascii_alphabetic()) {
        Some(i) => (&t[..i], &t[i..]),
        None => (t, "s"),
    };
    let scale = match unit {
        "s" => 1.0,
        "m" => 60.0,
        "h" => 3600.0,
        "d" => 86_400.0,
        "w" => 7.0 * 86_400.0,
        other => return Err(format!("unknown unit `{other}` (use s, m, h, d or w)")),
    };
    let v: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("`{number}` is not a number"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err("must be a positive duration".into());
    }
    Ok(v * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_like_people_write_them() {
        assert_eq!(duration_s("90d"), Ok(90.0 * 86_400.0));
        assert_eq!(duration_s("12h"), Ok(43_200.0));
        assert_eq!(duration_s("1.5m"), Ok(90.0));
        assert_eq!(duration_s("3600"), Ok(3600.0));
        assert!(duration_s("5y").unwrap_err().contains("unknown unit"));
        assert!(duration_s("-1h").is_err());
        assert!(duration_s("h").is_err());
    }

    #[test]
    fn token_requests_fit_their_role() {
        assert!(token_spec("ops", Some(Role::Operator), &["arm".into()], 0.0).is_ok());
        let e = token_spec("r", Some(Role::Robot), &[], 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("exactly one robot"), "{e}");
        let e = token_spec("a", Some(Role::Admin), &["arm".into()], 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("never limited"), "{e}");
        assert!(token_spec("x", None, &[], 0.0).is_err());
        assert!(token_spec("bad name", Some(Role::Viewer), &[], 0.0).is_err());
        assert!(token_spec("x", Some(Role::Viewer), &[], f64::NAN).is_err());
    }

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
