//! What a model costs to simulate, for admission control: a static
//! estimate from its structure ([`CostEstimate`]) and a measurement on a
//! throwaway world ([`HumanoidModel::measure_step_cost`]).
//!
//! The daemon runs each simulated session's physics inside its 1 kHz RT
//! thread, so a model whose step does not fit the tick period starves
//! that session and, on a shared core, the others: a 256-joint chain
//! measured 136 ms per 1 ms tick (issue 11). The estimate is cheap enough
//! for `AddRobot`; the measurement is what a session start should compare
//! with its tick period (it includes the machine's speed and load).

use std::time::{Duration, Instant};

use motion_engine::Backend;

use crate::checks::Tree;
use crate::{HumanoidModel, HumanoidSim, LIMIT_TOLERANCE, MAX_MEASURE_TICKS, SimError, SimOptions};

/// A static estimate of the physics cost of one step, from the model's
/// structure. With a fixed root every branch leaving it is its own rapier
/// multibody; per physics step and solver iteration a multibody of `n`
/// bodies and `d` degrees of freedom assembles its mass matrix in about
/// `n·d²` multiply-adds and factors it (two LU decompositions) in about
/// `d³`, so `work = Σ (n·d² + d³)` over the multibodies. Multiply by
/// [`SimOptions::substeps`] × [`SimOptions::solver_iterations`] for a tick.
/// Measured in an optimised build (`benches/step.rs`, `BENCHMARKS.md`):
/// 6–9 ns per unit of `work`, from the default humanoid (`work` ≈ 11,000,
/// a median of ~0.1 ms per 1 kHz tick) to a 253-DOF single multibody
/// (`work` ≈ 3.2e7, 191 ms per tick).
#[derive(Debug, Clone, PartialEq)]
pub struct CostEstimate {
    /// Degrees of freedom simulated: driven joints plus mimic joints.
    pub dofs: usize,
    /// Rigid bodies (every link but the fixed root).
    pub bodies: usize,
    /// Multibodies (branches leaving the root).
    pub multibodies: usize,
    /// Degrees of freedom of the largest multibody.
    pub largest_multibody_dofs: usize,
    /// `Σ (n·d² + d³)` over the multibodies (see above), dimensionless.
    pub work: f64,
}

/// Computes the estimate from the tree and which joints move.
pub(crate) fn estimate(tree: &Tree, moving: &[bool]) -> CostEstimate {
    let n = tree.parent_joint.len();
    // The branch (index of the root's child joint) each link belongs to.
    let mut branch = vec![usize::MAX; n];
    let branches = tree.children[tree.root].len();
    let (mut bodies, mut dofs) = (vec![0usize; branches], vec![0usize; branches]);
    for &l in &tree.order {
        let Some(k) = tree.parent_joint[l] else {
            continue;
        };
        let p = tree.joint_parent[k];
        branch[l] = if p == tree.root {
            tree.children[p].iter().position(|&c| c == k).unwrap_or(0)
        } else {
            branch[p]
        };
        bodies[branch[l]] += 1;
        dofs[branch[l]] += usize::from(moving[k]);
    }
    let work = bodies
        .iter()
        .zip(&dofs)
        .map(|(&b, &d)| {
            let (b, d) = (b as f64, d as f64);
            b * d * d + d * d * d
        })
        .sum();
    CostEstimate {
        dofs: dofs.iter().sum(),
        bodies: n.saturating_sub(1),
        multibodies: branches,
        largest_multibody_dofs: dofs.iter().copied().max().unwrap_or(0),
        work,
    }
}

/// What one session tick of a model measured on this machine.
#[derive(Debug, Clone, PartialEq)]
pub struct StepCost {
    /// Ticks measured, ≥ 1 (fewer than asked when the budget ran out).
    pub ticks: usize,
    /// Building the world ([`HumanoidSim::new`]), paid once per session.
    pub build: Duration,
    /// 10th percentile of one tick: its own cost with little of the
    /// machine's other load in it.
    pub p10: Duration,
    /// Median of one tick (motor targets plus the physics step).
    pub median: Duration,
    /// 99th percentile of one tick.
    pub p99: Duration,
    /// Slowest tick.
    pub max: Duration,
}

impl HumanoidModel {
    /// Measures what one session tick of this model costs here: builds a
    /// throwaway world with `options` and a tick of `dt` seconds, drives
    /// every joint along a 1 Hz sine of up to 0.2 rad inside its range
    /// (ramped in over 0.1 s) for `ticks` ticks (1 ..=
    /// [`MAX_MEASURE_TICKS`]), and times each tick. It stops early once
    /// `budget` (wall time, including the build) is spent, after at least
    /// one tick, so a model far too expensive costs about one tick to
    /// refuse. Blocking and CPU-bound: call it off any async runtime.
    ///
    /// The daemon's admission control compares `median` (or `p99`) with
    /// the tick period less what the sessions already running take.
    ///
    /// Errors: [`SimError::Options`] for options, `dt` or `ticks` out of
    /// range; [`SimError::Unstable`] when a joint's angle becomes
    /// non-finite or leaves its range by more than [`LIMIT_TOLERANCE`]
    /// (naming the joint), i.e. the model cannot be simulated stably.
    pub fn measure_step_cost(
        &self,
        options: &SimOptions,
        dt: f64,
        ticks: usize,
        budget: Duration,
    ) -> Result<StepCost, SimError> {
        if !(1..=MAX_MEASURE_TICKS).contains(&ticks) {
            return Err(SimError::Options(format!(
                "ticks = {ticks} outside [1, {MAX_MEASURE_TICKS}]"
            )));
        }
        let start = Instant::now();
        let mut sim = HumanoidSim::new(self, options, dt)?;
        let build = start.elapsed();
        let limits = sim.joints().to_vec();
        let n = limits.len();
        let (mut measured, mut pos, mut vel) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut costs = Vec::with_capacity(ticks);
        for k in 0..ticks {
            let t = k as f64 * dt;
            sim.read(t, &mut measured);
            for (j, l) in limits.iter().enumerate() {
                let m = measured[j];
                if !(m.is_finite()
                    && m >= l.lower - LIMIT_TOLERANCE
                    && m <= l.upper + LIMIT_TOLERANCE)
                {
                    return Err(SimError::Unstable {
                        joint: l.name.clone(),
                        value: m,
                        ticks: k,
                        reason: format!(
                            "range [{}, {}] rad, tolerance {LIMIT_TOLERANCE} rad",
                            l.lower, l.upper
                        ),
                    });
                }
            }
            sine(t, &limits, &mut pos, &mut vel);
            let tick = Instant::now();
            sim.write(t, &pos, &vel);
            costs.push(tick.elapsed());
            if start.elapsed() >= budget {
                break;
            }
        }
        costs.sort_unstable();
        let at = |q: f64| costs[((costs.len() - 1) as f64 * q).round() as usize];
        Ok(StepCost {
            ticks: costs.len(),
            build,
            p10: at(0.1),
            median: at(0.5),
            p99: at(0.99),
            max: at(1.0),
        })
    }
}

/// A 1 Hz sine of up to 0.2 rad (and 40% of the range) about the joint's
/// zero clamped inside its range, ramped in over 0.1 s.
fn sine(t: f64, limits: &[motion_engine::JointLimits], pos: &mut [f64], vel: &mut [f64]) {
    let w = std::f64::consts::TAU;
    let s = (t / 0.1).min(1.0);
    for ((l, p), v) in limits.iter().zip(pos.iter_mut()).zip(vel.iter_mut()) {
        let a = 0.2f64.min(0.4 * (l.upper - l.lower));
        let mid = 0.0f64.clamp(l.lower + a, l.upper - a);
        *p = mid + s * a * (w * t).sin();
        *v = s * a * w * (w * t).cos();
    }
}
