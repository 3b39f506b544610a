//! Helpers shared by the session benchmarks (`sessions`, `soak`): the
//! gait pattern they play, a remote robot's link played in-process, and
//! quantiles.
#![allow(dead_code)]

use std::time::{Duration, Instant};

use motion_policy::{Demonstration, FitOptions, fit};
use motion_proto::v1;
use motion_proto::v1::robot_service_client::RobotServiceClient;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Channel;

/// The six leg joints the gait pattern drives.
pub(crate) const DOFS: [&str; 6] = [
    "l_hip_pitch",
    "l_knee",
    "l_ankle_pitch",
    "r_hip_pitch",
    "r_knee",
    "r_ankle_pitch",
];

/// A 1 Hz gait-like pattern on the six leg joints.
pub(crate) fn gait_pattern_json() -> String {
    let times: Vec<f64> = (0..800).map(|i| i as f64 / 100.0).collect();
    let rows = times
        .iter()
        .map(|&t| {
            (0..6)
                .map(|j| {
                    let w = std::f64::consts::TAU * t + j as f64 * 0.9;
                    let mid = if j % 3 == 1 { 0.6 } else { 0.0 };
                    mid + 0.25 * w.sin() + 0.05 * (2.0 * w).sin()
                })
                .collect()
        })
        .collect();
    let demo = Demonstration::new(DOFS.iter().map(|s| s.to_string()).collect(), times, rows)
        .expect("demo");
    fit(&demo, &FitOptions::default())
        .expect("fit")
        .pattern
        .to_json()
}

/// A robot's servo clock: a periodic `timerfd` (`CLOCK_MONOTONIC`,
/// deadlines exactly `period` apart) on the robot's own runtime, as a
/// robot controller's fixed-rate loop would wake. (A tokio interval is
/// not one: the runtime's timer has a 1 ms resolution, so at 1 kHz its
/// ticks fire late, then in pairs, and a robot's states would arrive in
/// bursts.) The runtime's poller wakes on the timer itself: no clock
/// thread and no hand-off between threads per state, so twenty simulated
/// robots cost the shared host less (`motion-robot` keeps a clock thread,
/// which is portable). After a stall the deadlines it missed are skipped,
/// not replayed in a burst.
pub(crate) struct ServoClock {
    fd: tokio::io::unix::AsyncFd<std::os::fd::OwnedFd>,
}

impl ServoClock {
    /// Starts the clock: the first deadline is `period` from now. Must be
    /// called on a tokio runtime with I/O enabled.
    pub(crate) fn start(period: Duration) -> std::io::Result<Self> {
        use rustix::time::{Itimerspec, TimerfdClockId, TimerfdFlags, TimerfdTimerFlags, Timespec};
        let fd = rustix::time::timerfd_create(
            TimerfdClockId::Monotonic,
            TimerfdFlags::NONBLOCK | TimerfdFlags::CLOEXEC,
        )?;
        let every = Timespec {
            tv_sec: period.as_secs() as _,
            tv_nsec: period.subsec_nanos() as _,
        };
        rustix::time::timerfd_settime(
            &fd,
            TimerfdTimerFlags::empty(),
            &Itimerspec {
                it_interval: every,
                it_value: every,
            },
        )?;
        // SAFETY: the `OwnedFd` owns an open timerfd, keeps it open until
        // the `AsyncFd` drops it, and `as_raw_fd` always returns that fd.
        #[allow(unsafe_code)]
        let fd = unsafe {
            tokio::io::unix::AsyncFd::register_with_interest(fd, tokio::io::Interest::READABLE)
        }
        .map_err(std::io::Error::from)?;
        Ok(Self { fd })
    }

    /// Waits for the next deadline; returns how many deadlines passed
    /// since the last call (1, or more after a stall).
    pub(crate) async fn tick(&mut self) -> std::io::Result<u64> {
        loop {
            let mut ready = self.fd.readable().await?;
            let read = ready.try_io(|fd| {
                let mut count = [0u8; 8];
                rustix::io::read(fd.get_ref(), &mut count)
                    .map(|_| u64::from_ne_bytes(count))
                    .map_err(std::io::Error::from)
            });
            if let Ok(result) = read {
                return result;
            }
        }
    }
}

/// Time from a robot's newest setpoint arrival to its next state send, µs
/// (the first [`TRIPS_KEPT`] of all robots): near zero means the robot's
/// sends ride on the wake-up that delivered the setpoint, so its phase is
/// locked to the daemon's tick.
pub(crate) static SEND_AFTER_SETPOINT: std::sync::Mutex<Vec<f64>> =
    std::sync::Mutex::new(Vec::new());

/// One robot's link: follows setpoints with a 5 ms lag, reports at 1 kHz
/// until `until`; returns round trips in µs: all of them up to
/// [`TRIPS_KEPT`], beyond that a uniform sample of that many (reservoir
/// sampling), so a long soak's own measurements do not grow its memory.
pub(crate) async fn play_robot(channel: Channel, name: String, until: Instant) -> Vec<f64> {
    let mut client = RobotServiceClient::new(channel);
    let (tx, rx) = tokio::sync::mpsc::channel(1024);
    tx.send(v1::LinkRequest {
        msg: Some(v1::link_request::Msg::Hello(v1::LinkHello {
            robot: name,
            joints: DOFS.iter().map(|s| s.to_string()).collect(),
        })),
    })
    .await
    .expect("hello");
    let mut inbound = client
        .link(ReceiverStream::new(rx))
        .await
        .expect("link")
        .into_inner();
    let _accepted = inbound.next().await;
    let mut pos = [0.0f64; 6];
    let mut target = [0.0f64; 6];
    let mut seq = 0u64;
    let mut sent = std::collections::VecDeque::<(u64, Instant)>::new();
    let mut trips = Vec::with_capacity(TRIPS_KEPT);
    let (mut seen, mut lcg) = (0u64, 0x2545_f491_4f6c_dd1du64);
    let mut clock = ServoClock::start(Duration::from_millis(1)).expect("servo clock");
    let mut last_setpoint: Option<Instant> = None;
    let a = 1.0 - (-1e-3f64 / 5e-3).exp();
    loop {
        tokio::select! {
            m = inbound.next() => match m {
                Some(Ok(v1::LinkResponse { msg: Some(v1::link_response::Msg::Setpoint(s)) })) => {
                    target.copy_from_slice(&s.position);
                    last_setpoint = Some(Instant::now());
                    while let Some(&(q, at)) = sent.front() {
                        if q > s.measurement_seq { break; }
                        sent.pop_front();
                        if q == s.measurement_seq {
                            let trip = at.elapsed().as_secs_f64() * 1e6;
                            seen += 1;
                            if trips.len() < TRIPS_KEPT {
                                trips.push(trip);
                            } else {
                                lcg = lcg.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                                let slot = (lcg >> 11) % seen;
                                if let Some(t) = trips.get_mut(slot as usize) {
                                    *t = trip;
                                }
                            }
                        }
                    }
                }
                Some(Ok(_)) => {}
                _ => break,
            },
            deadline = clock.tick() => {
                if deadline.is_err() || Instant::now() >= until { break; }
                for (p, t) in pos.iter_mut().zip(&target) { *p += a * (t - *p); }
                seq += 1;
                if let Some(at) = last_setpoint.take()
                    && let Ok(mut gaps) = SEND_AFTER_SETPOINT.lock()
                    && gaps.len() < TRIPS_KEPT
                {
                    gaps.push(at.elapsed().as_secs_f64() * 1e6);
                }
                sent.push_back((seq, Instant::now()));
                let msg = v1::LinkRequest { msg: Some(v1::link_request::Msg::State(v1::JointState {
                    seq, time_s: 0.0, position: pos.to_vec(), velocity: vec![],
                }))};
                if tx.send(msg).await.is_err() { break; }
            }
        }
    }
    trips
}

pub(crate) fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q) as usize]
}

/// Round trips a robot keeps (100 s at 1 kHz: every one in the sessions
/// bench's runs).
pub(crate) const TRIPS_KEPT: usize = 100_000;

/// A remote robot named `name` with the six leg joints.
pub(crate) fn remote_gait_robot(name: &str) -> v1::AddRobotRequest {
    v1::AddRobotRequest {
        name: name.into(),
        backend: v1::BackendKind::Remote as i32,
        urdf: String::new(),
        joints: DOFS
            .iter()
            .map(|d| v1::Joint {
                name: d.to_string(),
                lower: -2.0,
                upper: 2.5,
                max_velocity: 10.0,
                max_effort: 0.0,
            })
            .collect(),
    }
}

/// CPU time (seconds, summed over threads) of this process's threads by
/// role, from `/proc/self/task/*/schedstat` (nanoseconds on the CPU,
/// exact) and each thread's `comm`: the daemon's RT threads
/// (`motion-rt-*`), the simulated robots (their runtime's thread, `robots`,
/// which also runs their servo clocks), the
/// platform probe (`motion-probe`), and the rest (the daemon's tokio
/// workers and storage threads; the bench's own few client calls run
/// there too). [`CpuByRole::since`] counts only threads alive at both
/// reads. Empty off Linux.
#[derive(Debug, Clone, Default)]
pub(crate) struct CpuByRole {
    /// Thread id → (comm, CPU seconds so far).
    threads: std::collections::HashMap<u32, (String, f64)>,
    /// The whole process's user and kernel CPU time so far, in clock
    /// ticks (`/proc/self/stat` fields 14 and 15): only their ratio is used.
    user_ticks: u64,
    system_ticks: u64,
    /// The whole host's idle (with iowait) and steal time so far, in
    /// clock ticks (`/proc/stat`'s `cpu` line), and its CPU count (the
    /// `cpuN` lines). Busy time is derived from idle, which the kernel
    /// accounts at idle entry and exit; its busy fields are sampled at the
    /// scheduler tick, which a thread waking at 1 kHz for a few µs
    /// aliases with.
    host_idle_ticks: u64,
    host_steal_ticks: u64,
    host_cpus: usize,
    /// When this read was taken (`None` off Linux).
    at: Option<Instant>,
}

/// What [`CpuByRole::since`] found between two reads (CPU seconds).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct CpuSpent {
    pub rt: f64,
    pub robots: f64,
    pub probe: f64,
    pub daemon_other: f64,
    /// The process's kernel-mode share of its CPU time, 0–1
    /// (tick-sampled: approximate).
    pub kernel_share: f64,
    /// The host's busy CPU time over the same window (seconds, all
    /// processes, this one included), and the time the hypervisor gave
    /// to other guests (steal): busy well above this process's own
    /// figures means something else ran beside the bench.
    pub host_busy: f64,
    pub host_steal: f64,
    /// This process's CPU seconds over the window (every thread,
    /// including any that ended; tick-sampled, so approximate).
    pub process: f64,
    /// The window: wall seconds between the two reads.
    pub wall: f64,
    /// The host's CPUs (`/proc/stat`).
    pub host_cpus: usize,
}

impl CpuByRole {
    pub(crate) fn read() -> Self {
        let mut out = Self::default();
        let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
            return out;
        };
        for task in tasks.flatten() {
            let Some(tid) = task.file_name().to_str().and_then(|t| t.parse().ok()) else {
                continue;
            };
            let path = task.path();
            let comm = std::fs::read_to_string(path.join("comm")).unwrap_or_default();
            let ns: Option<f64> = std::fs::read_to_string(path.join("schedstat"))
                .ok()
                .and_then(|s| s.split_whitespace().next()?.parse().ok());
            if let Some(ns) = ns {
                out.threads.insert(tid, (comm.trim().to_owned(), ns / 1e9));
            }
        }
        if let Ok(stat) = std::fs::read_to_string("/proc/self/stat")
            && let Some((_, rest)) = stat.rsplit_once(')')
        {
            // `rest` starts at field 3 of stat(5).
            let f: Vec<&str> = rest.split_whitespace().collect();
            out.user_ticks = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0);
            out.system_ticks = f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0);
        }
        if let Ok(stat) = std::fs::read_to_string("/proc/stat")
            && let Some(line) = stat.lines().find(|l| l.starts_with("cpu "))
        {
            out.host_cpus = stat
                .lines()
                .filter(|l| {
                    l.strip_prefix("cpu")
                        .is_some_and(|r| r.starts_with(|c: char| c.is_ascii_digit()))
                })
                .count();
            // user nice system idle iowait irq softirq steal ...
            let f: Vec<u64> = line
                .split_whitespace()
                .skip(1)
                .filter_map(|v| v.parse().ok())
                .collect();
            if f.len() >= 8 {
                out.host_idle_ticks = f[3] + f[4];
                out.host_steal_ticks = f[7];
            }
        }
        out.at = Some(Instant::now());
        out
    }

    /// What the threads alive at both reads spent from `earlier` to `self`.
    pub(crate) fn since(&self, earlier: &Self) -> CpuSpent {
        let mut out = CpuSpent::default();
        for (tid, (comm, now)) in &self.threads {
            let Some((_, then)) = earlier.threads.get(tid) else {
                continue;
            };
            let s = now - then;
            if comm.starts_with("motion-rt-") {
                out.rt += s;
            } else if comm == "robots" {
                out.robots += s;
            } else if comm == "motion-probe" {
                out.probe += s;
            } else {
                out.daemon_other += s;
            }
        }
        let user = self.user_ticks.saturating_sub(earlier.user_ticks);
        let system = self.system_ticks.saturating_sub(earlier.system_ticks);
        out.kernel_share = system as f64 / (user + system).max(1) as f64;
        let hz = USER_HZ;
        out.process = (user + system) as f64 / hz;
        out.wall = match (earlier.at, self.at) {
            (Some(a), Some(b)) => b.saturating_duration_since(a).as_secs_f64(),
            _ => 0.0,
        };
        out.host_cpus = self.host_cpus;
        out.host_steal = self
            .host_steal_ticks
            .saturating_sub(earlier.host_steal_ticks) as f64
            / hz;
        let idle = self.host_idle_ticks.saturating_sub(earlier.host_idle_ticks) as f64 / hz;
        out.host_busy = (self.host_cpus as f64 * out.wall - idle - out.host_steal).max(0.0);
        out
    }
}

/// The unit of `/proc`'s tick counts (`sysconf(_SC_CLK_TCK)`, Linux's
/// `USER_HZ`): 100 per second on every architecture, whatever the
/// kernel's own tick rate.
const USER_HZ: f64 = 100.0;
