//! What one tick of a session costs on this machine, measured before the
//! session starts (admission control: the daemon refuses a session whose
//! tick does not fit the CPU budget left by the running ones).

use std::sync::Arc;
use std::time::{Duration, Instant};

use motion_policy::Policy;
use rtrb::RingBuffer;

use crate::backend::Backend;
use crate::clock::SimulatedClock;
use crate::config::SessionConfig;
use crate::error::EngineError;
use crate::handle::Shared;
use crate::rt_loop::{Queues, RtLoop};
use crate::state::Fault;

/// Most ticks [`measure_tick_cost`] times in one call.
pub const MAX_COST_TICKS: usize = 100_000;

/// The compute cost of a session's tick (the whole tick: commands,
/// measurements, policy step, safety filter, the backend's `read` and
/// `write` — physics for a simulator — and publishing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickCost {
    /// Ticks timed (a warm-up of a tenth as many ran before, untimed).
    pub ticks: usize,
    /// 10th percentile: the tick's own cost with little of the machine's
    /// other load in it (preemptions and cache misses from other work only
    /// ever add time), what admission control compares.
    pub p10: Duration,
    /// Median time per tick.
    pub median: Duration,
    /// 99th percentile.
    pub p99: Duration,
    /// Slowest tick.
    pub max: Duration,
    /// The policy faulted during the measurement (its state became
    /// non-finite): the figures then describe holding, not playing, and the
    /// session should be refused.
    pub fault: Option<Fault>,
}

/// Times `ticks` ticks (1..=[`MAX_COST_TICKS`]) of `policy` driving
/// `backend` through `mapping` (pattern DOF `j` → backend joint
/// `mapping[j]`), as a running session with coupling on (its most
/// expensive steady state), after an untimed warm-up of `ticks / 10`.
///
/// Runs the real tick code on the calling thread, flat out in simulated
/// time, and blocks for about `1.1 × ticks ×` the cost: call it on a
/// blocking pool (tokio's `spawn_blocking`), never on the async runtime or
/// an RT thread. Give it a **throwaway** backend, which it consumes: a
/// fresh simulator world for a simulated robot; for a remote robot a
/// [`KinematicRobot`](crate::KinematicRobot) with the robot's joints (a
/// remote backend without a link has nothing fresh to couple to and would
/// under-measure). The figures hold for this machine under its current
/// load: compare the p99 with the tick period times the CPU share the
/// running sessions leave.
pub fn measure_tick_cost<B: Backend>(
    policy: Policy,
    backend: B,
    mapping: &[usize],
    ticks: usize,
) -> Result<TickCost, EngineError> {
    if !(1..=MAX_COST_TICKS).contains(&ticks) {
        return Err(EngineError::InvalidConfig(format!(
            "ticks = {ticks} must be in 1..={MAX_COST_TICKS}"
        )));
    }
    let config = SessionConfig {
        name: "tick-cost".into(),
        mapping: mapping.to_vec(),
        soft_start: 0.0,
        coupling: true,
        ..SessionConfig::default()
    };
    config.check(policy.dofs(), backend.joints())?;
    let frame_every = u64::from(config.frame_every.max(1));
    let layout = crate::frame::FrameLayout::of(&policy);
    let (_commands, rt_commands) = RingBuffer::new(1);
    let (rt_garbage, _garbage) = RingBuffer::new(1);
    let (rt_frames, mut frames) = RingBuffer::new(layout.len());
    let queues = Queues {
        commands: rt_commands,
        garbage: rt_garbage,
        frames: rt_frames,
        record: None,
    };
    let shared = Arc::new(Shared::default());
    let mut rt = RtLoop::new(
        policy,
        backend,
        SimulatedClock::new(),
        config,
        queues,
        shared.clone(),
    );
    let warm_up = (ticks / 10) as u64;
    let mut spent = Vec::with_capacity(ticks);
    for k in 0..warm_up + ticks as u64 {
        let started = Instant::now();
        rt.tick(k);
        let took = started.elapsed();
        if k >= warm_up {
            spent.push(took);
        }
        // A watcher takes the frame, as in a watched session (untimed).
        if k.is_multiple_of(frame_every)
            && let Ok(chunk) = frames.read_chunk(layout.len())
        {
            chunk.commit_all();
        }
    }
    spent.sort_unstable();
    let at = |q: f64| spent[((spent.len() as f64 * q).ceil() as usize).clamp(1, spent.len()) - 1];
    Ok(TickCost {
        ticks,
        p10: at(0.1),
        median: at(0.5),
        p99: at(0.99),
        max: at(1.0),
        fault: shared.state.load().fault,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::KinematicRobot;
    use crate::safety::JointLimits;
    use motion_policy::{Demonstration, FitOptions, PolicyConfig, fit};

    fn policy(dofs: usize) -> Policy {
        let times: Vec<f64> = (0..=2000).map(|i| f64::from(i) * 1e-3).collect();
        let columns = (0..dofs)
            .map(|j| {
                let phase = j as f64;
                times
                    .iter()
                    .map(|&t| (std::f64::consts::TAU * t + phase).sin())
                    .collect()
            })
            .collect();
        let names = (0..dofs).map(|j| format!("d{j}")).collect();
        let demo = Demonstration::from_columns(names, times, columns).expect("demo");
        let opts = FitOptions {
            frequency_hz: Some(1.0),
            ..FitOptions::default()
        };
        let pattern = fit(&demo, &opts).expect("fit").pattern;
        let config = PolicyConfig {
            alpha_u: 10.0,
            ..PolicyConfig::default()
        };
        Policy::new(&pattern, &config).expect("policy")
    }

    fn robot(joints: usize) -> KinematicRobot {
        let limits = (0..joints)
            .map(|i| JointLimits {
                name: format!("j{i}"),
                lower: -2.0,
                upper: 2.0,
                max_velocity: 50.0,
            })
            .collect();
        KinematicRobot::new(limits, vec![0.0; joints])
    }

    /// A backend that burns `spin` of CPU in every read (a stand-in for
    /// physics), so the measured cost has a known floor.
    struct FakeSlowRobot {
        inner: KinematicRobot,
        spin: Duration,
    }

    impl Backend for FakeSlowRobot {
        fn joints(&self) -> &[JointLimits] {
            self.inner.joints()
        }
        fn read(&mut self, t: f64, m: &mut [f64]) -> bool {
            let start = Instant::now();
            while start.elapsed() < self.spin {
                std::hint::spin_loop();
            }
            self.inner.read(t, m)
        }
        fn write(&mut self, t: f64, p: &[f64], v: &[f64]) {
            self.inner.write(t, p, v);
        }
    }

    #[test]
    fn the_measured_cost_includes_the_backend_and_orders_its_percentiles() {
        let slow = FakeSlowRobot {
            inner: robot(3),
            spin: Duration::from_micros(200),
        };
        let cost = measure_tick_cost(policy(2), slow, &[0, 2], 50).expect("cost");
        assert_eq!(cost.ticks, 50);
        assert_eq!(cost.fault, None);
        assert!(cost.median >= Duration::from_micros(200), "{cost:?}");
        assert!(cost.median <= cost.p99 && cost.p99 <= cost.max, "{cost:?}");
    }

    #[test]
    fn bad_requests_are_refused() {
        let refused = |mapping: &[usize], ticks| {
            measure_tick_cost(policy(2), robot(3), mapping, ticks).is_err()
        };
        assert!(refused(&[0, 1], 0), "no ticks");
        assert!(refused(&[0, 1], MAX_COST_TICKS + 1), "too many");
        assert!(refused(&[0], 10), "mapping shorter than the DOFs");
        assert!(refused(&[0, 3], 10), "no joint 3");
        assert!(!refused(&[0, 1], 10));
    }
}
