//! Starting a session: from a validated [`StartSpec`] to a running RT
//! thread and its actor.
//!
//! A session plays one pattern on one or more robots (its *members*): a
//! single-robot session is a group of one member at offset 0 (its policy is
//! `Policy::new`'s, bit for bit), a phase-locked group has several, driven
//! through one `MultiBackend` by one RT thread, so they share one time
//! base, one rhythm and one coupling (a block of one member makes them all
//! wait). The work that can take more than a millisecond (building the
//! policy, the envelope rollout, simulated robots' physics worlds) runs on
//! the blocking pool, so a start never stalls the API or a robot's link.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use motion_engine::{
    Backend, GroupMember, JointLimits, MonotonicClock, MultiBackend, RemoteLinkEnds, SessionConfig,
    remote_backend, spawn, tracked,
};
use motion_policy::{EffectiveParams, Modulation, Pattern, Policy, PolicyConfig};
use motion_sim::{HumanoidModel, HumanoidSim, SimOptions};
use tokio::sync::{broadcast, mpsc};

use crate::error::{ServiceError, ServiceResult};
use crate::library::{self, PatternSel};
use crate::robots::{RemoteSlot, RobotDef, RobotKind, Robots};
use crate::storage::{NewSessionRow, RecordHeader};
use crate::sync::Locked;

use super::Sessions;
use super::actor::Actor;
use super::envelope::{Envelope, check_limits};
use super::events::{EventLog, StatsView};
use super::replay::RecordSink;
use super::session::{
    FIRST_BEAT_S, FRAME_HZ, KeepAlive, KeepAliveState, Member, Session, SessionView, Snapshot,
};

/// How long a start waits for a just-linked remote robot's first state.
const FIRST_STATE_WAIT: Duration = Duration::from_secs(1);
/// How long a take-over waits for the previous session to let go.
const TAKE_OVER_WAIT: Duration = Duration::from_secs(3);
/// Control messages queued per session.
const CONTROL_QUEUE: usize = 16;
/// Frames and events buffered for watchers (each watcher has its own
/// buffer after that).
const BROADCAST: usize = 256;
/// Most members of a group.
pub const MAX_MEMBERS: usize = 16;
/// Largest share of its tick period one session's tick may take.
pub const MAX_TICK_SHARE: f64 = 0.8;

/// A session's reserved CPU share (tick cost / period), given back when
/// it drops (the session ended, or its start failed after admission).
#[derive(Debug)]
pub(super) struct Load {
    share: f64,
    total: Arc<Mutex<f64>>,
}

impl Drop for Load {
    fn drop(&mut self) {
        let mut t = self.total.locked();
        *t = (*t - self.share).max(0.0);
    }
}

/// One robot of a session.
#[derive(Debug, Clone, PartialEq)]
pub struct MemberSpec {
    /// Robot name.
    pub robot: String,
    /// Phase offset, cycles in [0, 1).
    pub offset_cycles: f64,
    /// Explicit DOF → joint names on this robot; DOFs not named map to the
    /// joint of the same name.
    pub mapping: Vec<(String, String)>,
}

/// A session to start, validated at the boundary.
#[derive(Debug, Clone, PartialEq)]
pub struct StartSpec {
    /// The group's name (`None`: a single-robot session).
    pub group: Option<String>,
    /// The robots (one for a single-robot session; 1..=[`MAX_MEMBERS`]).
    pub members: Vec<MemberSpec>,
    /// Pattern to play.
    pub pattern: PatternSel,
    /// Tick rate, Hz (validated: [100, 2000]).
    pub tick_hz: f64,
    /// Soft start, s (validated: [0, 30]).
    pub soft_start_s: f64,
    /// Initial modulation.
    pub modulation: Modulation,
    /// Identity starting it (the session's owner).
    pub owner: String,
    /// Take over remote robots other sessions drive.
    pub take_over: bool,
    /// Keep-alive window of an attached session, s (validated: [0.05, 10]).
    pub keepalive_s: Option<f64>,
    /// Record the session for replay (always on when a member is
    /// simulated).
    pub record: bool,
    /// Robot-paced ticks, fraction of a period in [0, 0.9] (validated;
    /// `None`: the daemon's setting). Only a single remote robot paces.
    pub pace_early: Option<f64>,
}

/// One member, resolved.
struct Resolved {
    def: RobotDef,
    spec: MemberSpec,
    limits: Vec<JointLimits>,
    /// Pattern DOF → this robot's joint.
    mapping: Vec<usize>,
}

/// What the blocking pool prepares.
struct Prepared {
    policy: Policy,
    shadow: Policy,
    envelope: Envelope,
    targets: EffectiveParams,
    /// A physics world per simulated member (`None` for remote ones).
    sims: Vec<Option<HumanoidSim>>,
    /// Measured compute of one tick (policy, filter and every physics
    /// world), seconds.
    tick_cost_s: f64,
}

/// Ticks measured for admission: enough for a stable median, a few ms.
const COST_TICKS: usize = 200;
/// Time a simulated member's cost measurement may take.
const COST_BUDGET: Duration = Duration::from_millis(500);

fn prepare(
    pattern: &Pattern,
    spec: &StartSpec,
    limits: &[JointLimits],
    mapping: &[usize],
    models: &[Option<Arc<HumanoidModel>>],
) -> ServiceResult<Prepared> {
    let config = PolicyConfig {
        dt: 1.0 / spec.tick_hz,
        ..PolicyConfig::default()
    };
    let offsets: Vec<f64> = spec.members.iter().map(|m| m.offset_cycles).collect();
    let mut policy = if offsets.len() == 1 {
        Policy::new(pattern, &config)?
    } else {
        Policy::group(pattern, &offsets, &config)?
    };
    let mut shadow = policy.clone();
    let envelope = Envelope::of(pattern)?;
    let targets = shadow.resolve(&spec.modulation)?;
    check_limits(
        &targets,
        pattern.e0,
        pattern.k0(),
        &envelope,
        limits,
        mapping,
    )?;
    shadow.set_targets(&targets, 0.0)?;
    policy.set_targets(&targets, 0.0)?;
    let dt = 1.0 / spec.tick_hz;
    let sims = models
        .iter()
        .map(|m| {
            m.as_ref()
                .map(|m| HumanoidSim::new(m, &SimOptions::default(), dt))
                .transpose()
        })
        .collect::<Result<_, _>>()?;
    // What a tick costs here, off the RT thread, on throwaway backends:
    // the policy and filter against ideal tracking, plus each physics world.
    let ideal = motion_engine::KinematicRobot::new(
        limits.to_vec(),
        limits.iter().map(|l| 0.5 * (l.lower + l.upper)).collect(),
    );
    // The 10th percentile, not the median: on a busy machine (other
    // sessions, builds, tests in parallel) preemptions inflate the median,
    // while the question is what the tick itself needs.
    let mut tick_cost_s =
        motion_engine::measure_tick_cost(policy.clone(), ideal, mapping, COST_TICKS)?
            .p10
            .as_secs_f64();
    for m in models.iter().flatten() {
        tick_cost_s += m
            .measure_step_cost(&SimOptions::default(), dt, COST_TICKS, COST_BUDGET)?
            .p10
            .as_secs_f64();
    }
    Ok(Prepared {
        policy,
        shadow,
        envelope,
        targets,
        sims,
        tick_cost_s,
    })
}

/// Maps pattern DOFs onto robot joints: explicitly (DOFs not named map to
/// the joint of the same name), or all by equal names.
pub fn map_dofs(
    pattern: &Pattern,
    mapping: &[(String, String)],
    limits: &[JointLimits],
    robot: &str,
) -> ServiceResult<Vec<usize>> {
    let joint = |name: &str| limits.iter().position(|l| l.name == name);
    if let Some((dof, _)) = mapping.iter().find(|(d, _)| !pattern.dof_names.contains(d)) {
        return Err(ServiceError::invalid(
            "mapping",
            format!(
                "the pattern has no DOF `{dof}` (its DOFs: {})",
                pattern.dof_names.join(", ")
            ),
        ));
    }
    let mut unmapped = Vec::new();
    let mut out = Vec::with_capacity(pattern.dofs());
    for d in &pattern.dof_names {
        let target = mapping
            .iter()
            .find(|(dof, _)| dof == d)
            .map_or(d.as_str(), |(_, j)| j.as_str());
        match joint(target) {
            Some(j) => out.push(j),
            None if target == d => unmapped.push(d.clone()),
            None => {
                return Err(ServiceError::invalid(
                    "mapping",
                    format!("robot `{robot}` has no joint `{target}` (for DOF `{d}`)"),
                ));
            }
        }
    }
    if !unmapped.is_empty() {
        return Err(ServiceError::invalid(
            "mapping",
            format!(
                "robot `{robot}` has no joint named like the pattern DOF(s) {}; map them with DOF=JOINT",
                unmapped
                    .iter()
                    .map(|d| format!("`{d}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    let mut sorted = out.clone();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(ServiceError::invalid(
            "mapping",
            format!("two DOFs drive joint `{}`", limits[w[0]].name),
        ));
    }
    Ok(out)
}

/// `at` (an instant in the past or now) on the wall clock, ns since the
/// Unix epoch.
fn unix_ns_at(at: std::time::Instant) -> i64 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    now.saturating_sub(at.elapsed()).as_nanos() as i64
}

impl Sessions {
    /// Starts a session (see the module docs); answers once the RT thread
    /// runs, with the sessions it took robots over from (`s3 of alice`).
    pub async fn start(
        &self,
        robots: &Robots,
        spec: StartSpec,
    ) -> ServiceResult<(SessionView, Vec<String>)> {
        if spec.members.is_empty() || spec.members.len() > MAX_MEMBERS {
            return Err(ServiceError::invalid(
                "members",
                format!("{} members; 1 to {MAX_MEMBERS}", spec.members.len()),
            ));
        }
        if let Some(name) = &spec.group
            && self.group(name).is_some()
        {
            return Err(ServiceError::AlreadyExists {
                kind: "group",
                name: name.clone(),
            });
        }
        let record = library::resolve(&self.storage, &spec.pattern).await?;
        let mut members = Vec::with_capacity(spec.members.len());
        for (i, m) in spec.members.iter().enumerate() {
            if spec.members[..i].iter().any(|o| o.robot == m.robot) {
                return Err(ServiceError::invalid(
                    "members",
                    format!("robot `{}` is a member twice", m.robot),
                ));
            }
            let def = robots.resolve(&self.storage, &m.robot).await?;
            let limits = def.limits();
            let mapping = map_dofs(&record.pattern, &m.mapping, &limits, &def.name)?;
            members.push(Resolved {
                def,
                spec: m.clone(),
                limits,
                mapping,
            });
        }
        let group = spec.group.is_some();
        // Remote robots are served by one daemon at a time: take (or share
        // this daemon's) lease on each; another daemon's is a refusal that
        // names it. Groups stay within one daemon.
        let mut leases = Vec::new();
        for m in &members {
            if let RobotKind::Remote(_) = m.def.kind {
                match self.node.hold(&m.def.name).await {
                    Ok(g) => leases.push(g),
                    Err(ServiceError::ServedElsewhere {
                        what,
                        daemon,
                        address,
                        ..
                    }) if group => {
                        return Err(ServiceError::ServedElsewhere {
                            what,
                            daemon,
                            address,
                            note: " (groups stay within one daemon: every member must be served by the daemon that starts the group)",
                        });
                    }
                    Err(e) => return Err(e),
                }
            }
        }
        // The session's joints: every member's, in member order.
        let mut limits = Vec::new();
        let mut mapping = Vec::new();
        let mut joint_ranges = Vec::new();
        for m in &members {
            let base = limits.len();
            mapping.extend(m.mapping.iter().map(|j| base + j));
            limits.extend(m.limits.iter().cloned().map(|mut l| {
                if group {
                    l.name = format!("{}:{}", m.def.name, l.name);
                }
                l
            }));
            joint_ranges.push(base..limits.len());
        }
        let models: Vec<Option<Arc<HumanoidModel>>> = members
            .iter()
            .map(|m| match &m.def.kind {
                RobotKind::Simulated(model) => Some(model.clone()),
                RobotKind::Remote(_) => None,
            })
            .collect();
        let prepared = {
            let (pattern, spec, limits, mapping) = (
                record.pattern.clone(),
                spec.clone(),
                limits.clone(),
                mapping.clone(),
            );
            tokio::task::spawn_blocking(move || {
                prepare(&pattern, &spec, &limits, &mapping, &models)
            })
            .await
            .map_err(|e| ServiceError::Internal(format!("session preparation: {e}")))??
        };
        let load = self.admit(prepared.tick_cost_s, spec.tick_hz)?;
        let mut took_over = Vec::new();
        if spec.take_over {
            for m in &members {
                if let RobotKind::Remote(slot) = &m.def.kind
                    && let Some(t) = self.take_over(slot, &spec.owner).await?
                {
                    took_over.push(t);
                }
            }
        }
        let mut backends = Vec::with_capacity(members.len());
        let mut remotes = Vec::new();
        let mut link_ranges = Vec::new();
        let mut links_total = 0;
        for (m, sim) in members.iter().zip(prepared.sims) {
            let (backend, remote) = self.backend(&m.def, &m.limits, sim).await?;
            let links = match &m.def.kind {
                RobotKind::Simulated(model) => model.links().len(),
                RobotKind::Remote(_) => 0,
            };
            link_ranges.push(links_total..links_total + links);
            links_total += links;
            backends.push(GroupMember { backend, links });
            if let Some(r) = remote {
                remotes.push(r);
            }
        }
        let qualified = |m: &Resolved, name: &str| {
            if group {
                format!("{}:{name}", m.def.name)
            } else {
                name.to_owned()
            }
        };
        let dof_names: Vec<String> = members
            .iter()
            .flat_map(|m| record.pattern.dof_names.iter().map(move |d| (m, d)))
            .map(|(m, d)| qualified(m, d))
            .collect();
        let joints: Vec<String> = mapping.iter().map(|&j| limits[j].name.clone()).collect();
        let robot_label = members
            .iter()
            .map(|m| m.def.name.as_str())
            .collect::<Vec<_>>()
            .join(",");
        let db_id = self
            .storage
            .insert_session(&NewSessionRow {
                robot: &robot_label,
                library: &record.library,
                version: record.version,
                tick_hz: spec.tick_hz,
                dof_names: &dof_names,
                joints: &joints,
                owner: &spec.owner,
                group: spec.group.as_deref().unwrap_or(""),
                daemon: self.node.id(),
            })
            .await?;
        let id = format!("s{db_id}");
        let mut attached: Vec<Arc<RemoteSlot>> = Vec::new();
        for (slot, robot, ends, epoch) in remotes {
            if let Err(e) = slot.attach(&robot, &id, ends, epoch) {
                // Another start won the robot meanwhile.
                for s in &attached {
                    s.detach(&id);
                }
                let _ = self.storage.end_session(db_id, "stopped", "{}").await;
                return Err(e);
            }
            attached.push(slot);
        }
        let backend: Box<dyn Backend> = if backends.len() == 1 {
            backends
                .pop()
                .map(|m| m.backend)
                .ok_or_else(|| ServiceError::Internal("no backend".into()))?
        } else {
            Box::new(MultiBackend::new(backends)?)
        };
        let (backend, tracker) = tracked(backend, self.settings.watchdog_s);
        let recorded = spec.record
            || members
                .iter()
                .any(|m| matches!(m.def.kind, RobotKind::Simulated(_)));
        let pace_early = spec.pace_early.unwrap_or(self.settings.pace_early);
        let session_config = SessionConfig {
            record: recorded,
            name: id.clone(),
            mapping: mapping.clone(),
            soft_start: spec.soft_start_s,
            frame_every: (spec.tick_hz / FRAME_HZ).round().max(1.0) as u32,
            realtime: true,
            watchdog: self.settings.watchdog_s,
            cpu: self.next_cpu(),
            pace_early,
            ..SessionConfig::default()
        };
        let pinned_to = session_config.cpu;
        let sink = recorded.then(|| {
            RecordSink::start(
                self.storage.clone(),
                db_id,
                id.clone(),
                RecordHeader {
                    offsets: spec.members.iter().map(|m| m.offset_cycles).collect(),
                    targets: prepared.targets.clone(),
                    joints: limits.clone(),
                    mapping: mapping.clone(),
                    soft_start_s: spec.soft_start_s,
                    watchdog_s: self.settings.watchdog_s,
                    pose: Vec::new(),
                },
                (self.settings.record_max_s * spec.tick_hz).ceil() as u64,
            )
        });
        let clock = MonotonicClock::new();
        let origin_unix_ns = unix_ns_at(clock.origin());
        let handle = match spawn(prepared.policy, backend, clock, session_config) {
            Ok(h) => h,
            Err(e) => {
                for s in &attached {
                    s.detach(&id);
                }
                let _ = self.storage.end_session(db_id, "faulted", "{}").await;
                return Err(e.into());
            }
        };
        let session_members: Vec<Member> = members
            .iter()
            .zip(&joint_ranges)
            .zip(&link_ranges)
            .map(|((m, joint_range), link_range)| Member {
                robot: m.def.name.clone(),
                offset_cycles: m.spec.offset_cycles,
                simulated: matches!(m.def.kind, RobotKind::Simulated(_)),
                joint_range: joint_range.clone(),
                link_range: link_range.clone(),
                joints: m
                    .mapping
                    .iter()
                    .map(|&j| m.limits[j].name.clone())
                    .collect(),
            })
            .collect();
        let links: Vec<String> = members
            .iter()
            .flat_map(|m| match &m.def.kind {
                RobotKind::Simulated(model) => model
                    .links()
                    .iter()
                    .map(|l| qualified(m, l))
                    .collect::<Vec<_>>(),
                RobotKind::Remote(_) => Vec::new(),
            })
            .collect();
        let (control, controls) = mpsc::channel(CONTROL_QUEUE);
        let (samples, _) = broadcast::channel(BROADCAST);
        let watchers = Arc::new(Mutex::new(Some(samples)));
        let session = Arc::new(Session {
            id: id.clone(),
            daemon: self.node.id().to_owned(),
            db_id,
            robot: robot_label.clone(),
            library: record.library.clone(),
            version: record.version,
            tick_hz: spec.tick_hz,
            dof_names,
            pattern_dofs: record.pattern.dofs(),
            joints,
            robot_joints: limits.iter().map(|l| l.name.clone()).collect(),
            links,
            members: session_members,
            started_ms: crate::storage::unix_ms(),
            origin_unix_ns,
            control,
            tracker: Mutex::new(Some(tracker)),
            watchers: watchers.clone(),
            owner: spec.owner.clone(),
            group: spec.group.clone().unwrap_or_default(),
            keepalive: spec.keepalive_s.map(|w| KeepAlive {
                window: Duration::from_secs_f64(w),
                state: Mutex::new(KeepAliveState::Until(
                    std::time::Instant::now() + Duration::from_secs_f64(w.max(FIRST_BEAT_S)),
                )),
            }),
            snapshot: Mutex::new(Snapshot {
                state: handle.state(),
                stats: StatsView::from(&handle.stats()),
                targets: prepared.targets.clone(),
                stopping: false,
                member_phases: Vec::new(),
                frame_phase: f64::NAN,
                tick: 0,
            }),
        });
        self.live.locked().insert(id.clone(), session.clone());
        let events = EventLog::start(self.storage.clone(), db_id, watchers);
        events.record(
            "started",
            serde_json::json!({
                "robot": robot_label,
                "group": spec.group,
                "members": spec.members.iter().map(|m| serde_json::json!({"robot": m.robot, "offset_cycles": m.offset_cycles})).collect::<Vec<_>>(),
                "library": record.library,
                "version": record.version,
                "tick_hz": spec.tick_hz,
                "soft_start_s": spec.soft_start_s,
                "dofs": session.dof_names,
                "joints": session.joints,
                "owner": spec.owner,
                "took_over": took_over,
                "e0": prepared.targets.e0,
                "frequency_hz": prepared.targets.k / std::f64::consts::TAU,
                "pace_early": pace_early,
            }),
        );
        let actor = Actor {
            session: session.clone(),
            handle,
            shadow: prepared.shadow,
            pattern: record.pattern,
            envelope: prepared.envelope,
            limits,
            mapping,
            controls,
            events,
            storage: self.storage.clone(),
            remotes: attached,
            _leases: leases,
            record: sink,
            _load: load,
            pinned_to,
            registry: self.live.clone(),
            faults: self.faults.clone(),
            ended: self.ended.clone(),
            released: false,
        };
        tokio::spawn(actor.run());
        tracing::info!(session = %id, robot = %robot_label, group = ?spec.group, library = %record.library, version = record.version, tick_hz = spec.tick_hz, "session started");
        Ok((session.view(), took_over))
    }

    /// Reserves the CPU share of a session whose tick costs `cost_s` at
    /// `tick_hz`, or refuses it with RESOURCE_EXHAUSTED: one tick must fit
    /// in [`MAX_TICK_SHARE`] of its period, and every session's share
    /// together in `rt_load_limit` × the CPUs the RT threads may use.
    fn admit(&self, cost_s: f64, tick_hz: f64) -> ServiceResult<Load> {
        let period = 1.0 / tick_hz;
        let share = cost_s / period;
        if !(0.0..=MAX_TICK_SHARE).contains(&share) {
            return Err(ServiceError::ResourceExhausted(format!(
                "one tick of this session costs {:.0} us here, {:.0} % of its {:.0} us period (at most {:.0} %): use a simpler model or a lower tick_hz",
                cost_s * 1e6,
                share * 100.0,
                period * 1e6,
                MAX_TICK_SHARE * 100.0
            )));
        }
        let capacity = self.settings.rt_load_limit * self.settings.rt_cpu_count as f64;
        let mut total = self.load.locked();
        if *total + share > capacity {
            return Err(ServiceError::ResourceExhausted(format!(
                "the running sessions use {:.2} CPUs of the {capacity:.2} sessions may use ({} x {} CPUs); this one needs {share:.2} more: stop a session or raise --rt-load-limit",
                *total, self.settings.rt_load_limit, self.settings.rt_cpu_count
            )));
        }
        *total += share;
        Ok(Load {
            share,
            total: self.load.clone(),
        })
    }

    /// Stops the session driving a remote robot on behalf of `by` and
    /// waits (up to [`TAKE_OVER_WAIT`]) until it has let go of the robot;
    /// returns who was taken over (`s3 of alice`).
    async fn take_over(&self, slot: &RemoteSlot, by: &str) -> ServiceResult<Option<String>> {
        let Some(other) = slot.session_id() else {
            return Ok(None);
        };
        let mut taken = other.clone();
        let live = self.live.locked().get(&other).cloned();
        if let Some(s) = live {
            taken = format!("{other} of {}", s.owner());
            // A session that ended meanwhile needs no stop.
            let _ = s.take_over(by).await;
        }
        let deadline = tokio::time::Instant::now() + TAKE_OVER_WAIT;
        while slot.session_id().as_deref() == Some(other.as_str()) {
            if tokio::time::Instant::now() >= deadline {
                return Err(ServiceError::FailedPrecondition(format!(
                    "session `{other}` did not let go of the robot within {} s",
                    TAKE_OVER_WAIT.as_secs_f64()
                )));
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        Ok(Some(taken))
    }

    /// A robot's backend: a fresh physics world for a simulated robot; for
    /// a remote robot, which must be linked, have reported a pose (the soft
    /// start begins there) and be free, the RT side of its queues (the link
    /// side goes into its slot, with the robot's name and the epoch of the
    /// lease it is driven under).
    async fn backend(
        &self,
        robot: &RobotDef,
        limits: &[JointLimits],
        sim: Option<HumanoidSim>,
    ) -> ServiceResult<(
        Box<dyn Backend>,
        Option<(Arc<RemoteSlot>, String, RemoteLinkEnds, u64)>,
    )> {
        match (&robot.kind, sim) {
            (RobotKind::Simulated(_), Some(sim)) => Ok((Box::new(sim), None)),
            (RobotKind::Remote(slot), _) => {
                if !slot.connected() {
                    return Err(ServiceError::FailedPrecondition(format!(
                        "robot `{}` is not connected (no RobotService.Link open)",
                        robot.name
                    )));
                }
                if let Some(other) = slot.session_id() {
                    let owner = self
                        .live
                        .locked()
                        .get(&other)
                        .map(|s| s.owner().to_owned())
                        .unwrap_or_default();
                    return Err(ServiceError::FailedPrecondition(format!(
                        "robot `{}` is driven by session `{other}` of `{owner}`; stop it, or start with take_over",
                        robot.name
                    )));
                }
                let pose = slot.first_pose(FIRST_STATE_WAIT).await.ok_or_else(|| {
                    ServiceError::FailedPrecondition(format!(
                        "robot `{}` has not reported a joint state within {} s of linking",
                        robot.name,
                        FIRST_STATE_WAIT.as_secs_f64()
                    ))
                })?;
                let (mut be, ends) = remote_backend(limits.to_vec(), pose);
                // Driven only while this daemon's lease on it is known held
                // (the start took it above).
                let (fence, epoch) = self.node.lease(&robot.name).await.ok_or_else(|| {
                    ServiceError::Internal(format!(
                        "robot `{}`: no lease fence after taking its lease",
                        robot.name
                    ))
                })?;
                be.fence_with(fence);
                Ok((
                    Box::new(be),
                    Some((slot.clone(), robot.name.clone(), ends, epoch)),
                ))
            }
            (RobotKind::Simulated(_), None) => Err(ServiceError::Internal(
                "a simulated robot's world was not built".into(),
            )),
        }
    }
}
