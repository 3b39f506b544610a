//! Offline rollouts: run a policy for a while and record everything, with
//! the paper's perturbation experiment (Fig 3), on every DOF or on some
//! (one member of a group, say), and scheduled modulations (Fig 8).

use crate::config::Modulation;
use std::ops::Range;

use crate::error::{PolicyError, Result, check_positive};
use crate::policy::Policy;

/// Blocks the "actual" position: between `start` and `end` (seconds) the
/// measured position `ỹ` holds the value `y` had at `start`; outside it `ỹ`
/// follows `y` exactly (ideal tracking, no coupling).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Freeze {
    /// Start of the block, seconds.
    pub start: f64,
    /// End of the block, seconds.
    pub end: f64,
}

/// One recorded instant.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutSample<'a> {
    /// Time, seconds.
    pub t: f64,
    /// Cycle phase θ, rad.
    pub phase: f64,
    /// Oscillator energy E.
    pub energy: f64,
    /// Desired positions.
    pub y: &'a [f64],
    /// Desired velocities, unit/s.
    pub ydot: &'a [f64],
    /// Measured positions fed back, when perturbed.
    pub measured: Option<&'a [f64]>,
}

/// A recorded rollout, one row per tick including `t = 0`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rollout {
    /// DOF count.
    pub dofs: usize,
    /// Times, seconds.
    pub t: Vec<f64>,
    /// Cycle phase θ, rad (of a group: the group phase).
    pub phase: Vec<f64>,
    /// Members of the policy (1 unless it is a group).
    pub members: usize,
    /// Each member's cycle phase θ_m, rad, row-major `[row * members + m]`.
    pub member_phase: Vec<f64>,
    /// Energy E.
    pub energy: Vec<f64>,
    /// Positions, row-major `[row * dofs + dof]`.
    pub y: Vec<f64>,
    /// Velocities, row-major.
    pub ydot: Vec<f64>,
    /// Measured positions, row-major (NaN where tracking was ideal).
    pub measured: Vec<f64>,
}

impl Rollout {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.t.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
    /// Row `i`.
    pub fn sample(&self, i: usize) -> RolloutSample<'_> {
        let r = i * self.dofs..(i + 1) * self.dofs;
        let m = &self.measured[r.clone()];
        RolloutSample {
            t: self.t[i],
            phase: self.phase[i],
            energy: self.energy[i],
            y: &self.y[r.clone()],
            ydot: &self.ydot[r],
            measured: if m.iter().all(|v| v.is_nan()) {
                None
            } else {
                Some(m)
            },
        }
    }
    /// One DOF's positions over time.
    pub fn dof(&self, dof: usize) -> Vec<f64> {
        self.y
            .iter()
            .skip(dof)
            .step_by(self.dofs)
            .copied()
            .collect()
    }

    /// Member `m`'s phase over time, rad.
    pub fn member(&self, m: usize) -> Vec<f64> {
        self.member_phase
            .iter()
            .skip(m)
            .step_by(self.members.max(1))
            .copied()
            .collect()
    }

    fn push(&mut self, p: &Policy, measured: Option<&[f64]>) {
        self.t.push(p.time());
        self.phase.push(p.phase());
        self.member_phase
            .extend((0..self.members).map(|m| p.member_phase(m)));
        self.energy.push(p.energy());
        self.y.extend_from_slice(p.position());
        self.ydot.extend_from_slice(p.velocity());
        match measured {
            Some(m) => self.measured.extend_from_slice(m),
            None => self
                .measured
                .extend(std::iter::repeat_n(f64::NAN, self.dofs)),
        }
    }
}

/// Runs `policy` for `duration` seconds from its current state.
///
/// `schedule` lists modulations applied at the first tick at or after their
/// time (seconds from now), in order.
pub fn rollout(
    policy: &mut Policy,
    duration: f64,
    freeze: Option<Freeze>,
    schedule: &[(f64, Modulation)],
) -> Result<Rollout> {
    let all = 0..policy.dofs();
    rollout_blocking(policy, duration, freeze.map(|f| (f, all)), schedule)
}

/// Like [`rollout`], with the freeze on the DOFs `block.1` only (e.g.
/// [`Policy::member_dofs`] of one member of a group): while it lasts the
/// other DOFs' measured positions follow `y` exactly, so the coupling sees
/// the blocked DOFs' error alone.
pub fn rollout_blocking(
    policy: &mut Policy,
    duration: f64,
    block: Option<(Freeze, Range<usize>)>,
    schedule: &[(f64, Modulation)],
) -> Result<Rollout> {
    check_positive("duration", duration)?;
    let steps = (duration / policy.dt()).round() as usize;
    if steps > 100_000_000 {
        return Err(PolicyError::InvalidParameter {
            name: "duration",
            value: duration,
            reason: "more than 100 million ticks",
        });
    }
    if let Some((_, dofs)) = &block
        && (dofs.start >= dofs.end || dofs.end > policy.dofs())
    {
        return Err(PolicyError::InvalidParameter {
            name: "blocked DOFs",
            value: dofs.end as f64,
            reason: "the blocked DOFs must be a non-empty range of the policy's DOFs",
        });
    }
    let freeze = block.as_ref().map(|b| b.0);
    let blocked = block.map_or(0..0, |b| b.1);
    if let Some(f) = freeze
        && (!f.start.is_finite() || !f.end.is_finite() || f.end < f.start)
    {
        return Err(PolicyError::InvalidParameter {
            name: "freeze",
            value: f.end,
            reason: "freeze needs finite START <= END",
        });
    }
    let n = policy.dofs();
    let mut out = Rollout {
        dofs: n,
        members: policy.members(),
        ..Rollout::default()
    };
    let cap = steps + 1;
    out.t.reserve(cap);
    out.member_phase.reserve(cap * out.members);
    out.y.reserve(cap * n);
    out.ydot.reserve(cap * n);
    out.measured.reserve(cap * n);
    let t_origin = policy.time();
    let mut held: Option<Vec<f64>> = None;
    let mut next_mod = 0;
    out.push(policy, None);
    for _ in 0..steps {
        let t = policy.time() - t_origin;
        while next_mod < schedule.len() && schedule[next_mod].0 <= t + 1e-12 {
            policy.modulate(&schedule[next_mod].1)?;
            next_mod += 1;
        }
        let frozen = freeze.is_some_and(|f| t + 1e-12 >= f.start && t + 1e-12 < f.end);
        if frozen {
            let hold = held.get_or_insert_with(|| policy.position().to_vec());
            // DOFs outside the block track their setpoint.
            for (j, (h, y)) in hold.iter_mut().zip(policy.position()).enumerate() {
                if !blocked.contains(&j) {
                    *h = *y;
                }
            }
            policy.step_measured(hold)?;
            out.push(policy, Some(hold));
        } else {
            held = None;
            policy.step();
            out.push(policy, None);
        }
    }
    Ok(out)
}
