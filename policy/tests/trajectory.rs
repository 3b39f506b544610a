//! The tick against its recording: every scenario runs the crate's
//! [`Policy`] and the plain re-statement of the tick as of commit 6b53bd5
//! (`support/oracle.rs`) side by side, with the same inputs, and compares
//! positions, velocities, the oscillator and its phase at every tick.

#[path = "support/oracle.rs"]
mod oracle;
mod support;

use std::f64::consts::TAU;

use motion_policy::{
    Frequency, KernelBank, Modulation, Pattern, PhaseCoupling, Policy, PolicyConfig, TempoMode,
};
use oracle::Oracle;
use support::*;

/// Largest allowed difference to the recording: positions in the DOF's
/// unit (rad), phases in rad, velocities in unit/s. Issue 10's bound for a
/// faster tick is 1e-9 rad over 100 periods. (Until the per-DOF weights
/// became a branch-free polynomial the tick matched the recording bit for
/// bit; it now differs by a few ulp per tick, ~1e-11 rad at worst.)
const POSITION_TOLERANCE: f64 = 1e-9;
const VELOCITY_TOLERANCE: f64 = 1e-7;
const PHASE_TOLERANCE: f64 = 1e-9;

/// A policy and the oracle, driven with the same inputs.
struct Pair {
    p: Policy,
    o: Oracle,
    worst_y: f64,
    worst_ydot: f64,
    worst_phase: f64,
    ticks: usize,
}

impl Pair {
    fn new(pattern: &Pattern, config: &PolicyConfig) -> Self {
        let mut pair = Self {
            p: Policy::new(pattern, config).expect("policy"),
            o: Oracle::new(pattern, config),
            worst_y: 0.0,
            worst_ydot: 0.0,
            worst_phase: 0.0,
            ticks: 0,
        };
        pair.compare();
        pair
    }

    fn compare(&mut self) {
        for (a, b) in self.p.position().iter().zip(&self.o.y) {
            self.worst_y = self.worst_y.max((a - b).abs());
        }
        for (a, b) in self.p.velocity().iter().zip(&self.o.ydot) {
            self.worst_ydot = self.worst_ydot.max((a - b).abs());
        }
        let d = (self.p.phase() - self.o.phase()).rem_euclid(TAU);
        self.worst_phase = self.worst_phase.max(d.min(TAU - d));
        assert_eq!(self.p.position().len(), self.o.y.len());
    }

    fn step(&mut self) {
        self.p.step();
        self.o.step(None);
        self.ticks += 1;
        self.compare();
    }

    fn step_measured(&mut self, m: &[f64]) {
        self.p.step_measured(m).expect("sizes match");
        self.o.step(Some(m));
        self.ticks += 1;
        self.compare();
    }

    fn modulate(&mut self, m: &Modulation) {
        let t = self.p.modulate(m).expect("valid modulation");
        self.o
            .set_targets(t.e0, t.k, &t.midpoint, t.alpha_u, t.alpha_y, m.ramp);
        assert_eq!(self.p.midpoint(), self.o.midpoint().as_slice());
    }

    fn reset(&mut self, theta: f64, y0: &[f64]) {
        self.p.reset(theta, y0).expect("reset");
        self.o.reset(theta, y0);
        self.compare();
    }

    fn check(&self, what: &str) {
        assert!(self.ticks > 0);
        println!(
            "{what}: {} ticks, worst |Δy| {:e}, |Δẏ| {:e}, |Δθ| {:e}",
            self.ticks, self.worst_y, self.worst_ydot, self.worst_phase
        );
        assert!(
            self.worst_y <= POSITION_TOLERANCE,
            "{what}: position off by {:e}",
            self.worst_y
        );
        assert!(
            self.worst_ydot <= VELOCITY_TOLERANCE,
            "{what}: velocity off by {:e}",
            self.worst_ydot
        );
        assert!(
            self.worst_phase <= PHASE_TOLERANCE,
            "{what}: phase off by {:e}",
            self.worst_phase
        );
        // Both really moved: a policy stuck at its start would agree too.
        let energy = self.p.energy();
        assert!(energy > 0.0 && (energy - self.o.energy()).abs() < 1e-6);
    }
}

/// The tick bench's pattern: `dofs` DOFs of a 1 Hz two-harmonic wave with
/// per-DOF phase offsets, 25 kernels.
fn bench_pattern(dofs: usize) -> Pattern {
    let names: Vec<String> = (0..dofs).map(|j| format!("j{j}")).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let d = demo(&names, 1e-3, 5.0, |t| {
        (0..dofs)
            .map(|j| {
                let o = j as f64 * 0.37;
                (TAU * t + o).sin() + 0.4 * (3.0 * TAU * t + 2.0 * o).cos()
            })
            .collect()
    });
    let opts = motion_policy::FitOptions {
        frequency_hz: Some(1.0),
        ..motion_policy::FitOptions::default()
    };
    motion_policy::fit(&d, &opts).expect("fit").pattern
}

const HUNDRED_PERIODS: usize = 100_000;

#[test]
fn one_dof_ideal_tracking_matches_the_recording_over_100_periods() {
    let mut pair = Pair::new(&fig2_pattern(), &PolicyConfig::default());
    for _ in 0..HUNDRED_PERIODS {
        pair.step();
    }
    pair.check("1 DOF ideal");
}

#[test]
fn thirty_dofs_ideal_tracking_match_the_recording_over_100_periods() {
    let mut pair = Pair::new(&bench_pattern(30), &PolicyConfig::default());
    for _ in 0..HUNDRED_PERIODS {
        pair.step();
    }
    pair.check("30 DOF ideal");
}

/// Measured positions that exercise every branch of the coupling: exact
/// tracking, small tracking errors, a Fig 3 block of some DOFs, a lagging
/// servo and the bench's constant input.
fn measured_inputs(pair: &mut Pair, ticks: usize, blocked: usize) {
    let n = pair.o.y.len();
    let mut held = vec![0.0; n];
    let mut previous = pair.o.y.clone();
    let mut m = vec![0.0; n];
    for i in 0..ticks {
        let t = (i % 50_000) as f64 * 1e-3;
        let y = pair.o.y.clone();
        if (t - 20.0).abs() < 1e-9 {
            held.copy_from_slice(&y);
        }
        for j in 0..n {
            m[j] = if t < 10.0 {
                y[j]
            } else if t < 20.0 {
                y[j] + 0.02 * (j as f64 + 7.0 * t).sin()
            } else if t < 21.5 {
                if j < blocked { held[j] } else { y[j] }
            } else if t < 40.0 {
                previous[j]
            } else {
                0.1
            };
        }
        previous = y;
        pair.step_measured(&m);
    }
}

#[test]
fn thirty_dofs_with_measured_positions_match_the_recording_over_100_periods() {
    let config = PolicyConfig {
        alpha_u: 200.0,
        alpha_y: 50.0,
        ..PolicyConfig::default()
    };
    let mut pair = Pair::new(&bench_pattern(30), &config);
    measured_inputs(&mut pair, HUNDRED_PERIODS, 3);
    pair.check("30 DOF measured");
}

/// The coupled step's fast forms (`etd::step_shared`): a servo's small
/// errors (±0.5 mrad on every DOF: the short `2^y`) for 60 s, then the
/// bench's constant input (the full one), at 1 ms (the degree-4
/// expansion of the weights), 10 ms (degree 6) and 20 ms (an interval
/// too wide for both: the degree-13 series). (Errors of ±0.02 rad after
/// the small ones are left out: there the measured input, taken from the
/// oracle's positions, feeds the two runs' difference back into the
/// slow-down, and it grew from 1e-14 to π rad of phase by 100 s on the
/// code before these fast forms as well; the same errors from exact
/// tracking are in `measured_inputs`.)
#[test]
fn thirty_dofs_with_small_errors_and_long_ticks_match_the_recording() {
    let pattern = bench_pattern(30);
    for dt in [1e-3, 1e-2, 2e-2] {
        let config = PolicyConfig {
            dt,
            alpha_u: 200.0,
            alpha_y: 20.0,
            ..PolicyConfig::default()
        };
        let mut pair = Pair::new(&pattern, &config);
        let ticks = (100.0 / dt).round() as usize;
        let mut m = vec![0.0; 30];
        for i in 0..ticks {
            let t = i as f64 * dt;
            let y = pair.o.y.clone();
            for (j, m) in m.iter_mut().enumerate() {
                *m = if t < 60.0 {
                    y[j] + 5e-4 * (j as f64 * 0.7 + 7.0 * t).sin()
                } else {
                    0.1
                };
            }
            pair.step_measured(&m);
        }
        pair.check(&format!("30 DOF small errors, dt {dt}"));
    }
}

#[test]
fn one_dof_fig3_block_matches_the_recording_in_both_couplings() {
    for coupling in [PhaseCoupling::TimeScaling, PhaseCoupling::Paper] {
        let config = PolicyConfig {
            alpha_u: 200.0,
            alpha_y: 50.0,
            phase_coupling: coupling,
            ..PolicyConfig::default()
        };
        let mut pair = Pair::new(&fig2_pattern(), &config);
        measured_inputs(&mut pair, HUNDRED_PERIODS, 1);
        pair.check(&format!("1 DOF measured, {coupling:?}"));
        if coupling == PhaseCoupling::Paper {
            // The literal coupling keeps the recording's bits (its
            // perturbed dynamics amplify an ulp past the bound: see
            // `exact_forcing` in policy.rs).
            assert_eq!(pair.worst_y, 0.0, "Paper coupling is bit-identical");
            assert_eq!(pair.worst_phase, 0.0, "Paper coupling is bit-identical");
        }
    }
}

/// Ramped and immediate modulations of every knob, a reset, then the
/// same again in the other tempo mode and at 10 and 20 ms ticks. At
/// 20 ms the frequency changes move the tracked kernel phase between its
/// series (1 and 1.3 Hz: under 0.1 rad per half-tick) and its `atan2`
/// fallback (2 Hz: 0.126 rad), both ways.
#[test]
fn modulated_and_reset_runs_match_the_recording() {
    let pattern = bench_pattern(3);
    for (tempo, dt) in [
        (TempoMode::ShapePreserving, 1e-3),
        (TempoMode::Paper, 1e-3),
        (TempoMode::ShapePreserving, 1e-2),
        (TempoMode::ShapePreserving, 2e-2),
    ] {
        let config = PolicyConfig {
            dt,
            tempo,
            alpha_u: 100.0,
            alpha_y: 20.0,
            ..PolicyConfig::default()
        };
        let mut pair = Pair::new(&pattern, &config);
        let ticks = (100.0 / dt).round() as usize;
        let at = |s: f64| (s / dt).round() as usize;
        for i in 0..ticks {
            if i == at(2.0) {
                pair.modulate(&Modulation {
                    amplitude_scale: Some(1.5),
                    frequency: Some(Frequency::Scale(1.3)),
                    midpoint_offset: Some(vec![0.2, -0.1, 0.05]),
                    ramp: 0.5,
                    ..Modulation::default()
                });
            }
            if i == at(5.0) {
                pair.modulate(&Modulation {
                    frequency: Some(Frequency::Hz(2.0)),
                    alpha_u: Some(300.0),
                    ramp: 0.0,
                    ..Modulation::default()
                });
            }
            if i == at(30.0) {
                pair.reset(1.0, &[0.1, 0.2, 0.3]);
            }
            if i == at(40.0) {
                pair.modulate(&Modulation {
                    amplitude_scale: Some(0.7),
                    frequency: Some(Frequency::Scale(0.6)),
                    alpha_y: Some(5.0),
                    ramp: 3.0,
                    ..Modulation::default()
                });
            }
            if (at(60.0)..at(61.0)).contains(&i) {
                let y = pair.o.y.clone();
                pair.step_measured(&[y[0] + 0.3, y[1], y[2] - 0.01]);
            } else {
                pair.step();
            }
        }
        pair.check(&format!("modulated, {tempo:?}, dt {dt}"));
    }
}

#[test]
fn a_non_uniform_kernel_bank_matches_the_recording() {
    for narrow in [false, true] {
        let mut pattern = bench_pattern(2);
        // Move two centres: not the recurrence's grid (the forcing is
        // tabulated); with one kernel 50× narrower too, no table of sane
        // size serves the bank: the general (non-recurrence) path.
        let KernelBank { centers, widths } = &mut pattern.kernels;
        centers[3] += 0.05;
        centers[17] -= 0.03;
        if narrow {
            widths[5] *= 50.0;
        }
        let config = PolicyConfig {
            alpha_u: 200.0,
            alpha_y: 50.0,
            ..PolicyConfig::default()
        };
        let mut pair = Pair::new(&pattern, &config);
        measured_inputs(&mut pair, 30_000, 1);
        pair.check(&format!("non-uniform bank, narrow kernel {narrow}"));
    }
}
