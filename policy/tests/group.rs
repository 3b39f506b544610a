//! Phase-locked groups: one pattern on several members at phase offsets,
//! one time base, one rhythm (issue 9), and the paper's perturbation
//! feedback extended to the group (a blocked member holds everyone).

mod support;

use std::f64::consts::{PI, TAU};

use motion_policy::{
    EffectiveParams, FitOptions, Freeze, Frequency, MAX_GROUP_MEMBERS, Modulation, Pattern, Policy,
    PolicyConfig, Rollout, fit, rollout, rollout_blocking,
};
use support::*;

/// A 2-DOF, 1 Hz pattern (a two-harmonic wave and a phase-shifted sine).
fn two_dof_pattern() -> Pattern {
    let d = demo(&["a", "b"], 1e-3, 8.0, |t| {
        vec![
            (TAU * t).sin() + 0.3 * (2.0 * TAU * t).cos(),
            0.8 * (TAU * t + 1.3).sin(),
        ]
    });
    let opts = FitOptions {
        frequency_hz: Some(1.0),
        ..FitOptions::default()
    };
    fit(&d, &opts).expect("fit").pattern
}

fn coupled() -> PolicyConfig {
    PolicyConfig {
        alpha_u: 200.0,
        alpha_y: 50.0,
        ..PolicyConfig::default()
    }
}

/// `(θ_m − θ)/2π − offset` wrapped to (−0.5, 0.5], from recorded phases.
fn recorded_error(r: &Rollout, row: usize, m: usize, offset: f64) -> f64 {
    let d = (r.member_phase[row * r.members + m] - r.phase[row]) / TAU - offset;
    let e = d.rem_euclid(1.0);
    if e > 0.5 { e - 1.0 } else { e }
}

/// Unwrapped advance of `phase` over rows `a..b` (1 ms apart), in cycles
/// per second.
fn rate(phase: &[f64], a: usize, b: usize) -> f64 {
    let mut total = 0.0;
    for i in a..b {
        let mut d = phase[i + 1] - phase[i];
        if d < -PI {
            d += TAU;
        }
        total += d;
    }
    total / TAU / ((b - a) as f64 * 1e-3)
}

#[test]
fn a_blocked_member_holds_the_whole_group_which_resumes_locked() {
    // Two members in anti-phase for a minute of 1 kHz ticks: a ramped
    // frequency × amplitude modulation at 15 s, member 1 blocked (Fig 3)
    // from 30 to 31.5 s.
    let pattern = two_dof_pattern();
    let offsets = [0.0, 0.5];
    let mut p = Policy::group(&pattern, &offsets, &coupled()).expect("group");
    assert_eq!((p.members(), p.dofs(), p.pattern_dofs()), (2, 4, 2));
    let modulation = Modulation {
        frequency: Some(Frequency::Scale(1.3)),
        amplitude_scale: Some(1.2),
        ramp: 1.0,
        ..Modulation::default()
    };
    let block = Freeze {
        start: 30.0,
        end: 31.5,
    };
    let member_1 = p.member_dofs(1);
    let r = rollout_blocking(&mut p, 60.0, Some((block, member_1)), &[(15.0, modulation)])
        .expect("rollout");
    assert_eq!(r.len(), 60_001);

    // Locked at every tick, before, during and after both.
    let mut worst: f64 = 0.0;
    for row in 0..r.len() {
        for (m, &o) in offsets.iter().enumerate() {
            worst = worst.max(recorded_error(&r, row, m, o).abs());
        }
    }
    println!("worst |phase error| over 60 s: {worst:e} cycles");
    assert!(worst <= 1e-3, "phase error {worst} cycles");

    // The modulation reached every member: both at 1.3 Hz before the block.
    let (m0, m1) = (r.member(0), r.member(1));
    for (m, phase) in [(0, &m0), (1, &m1)] {
        let f = rate(phase, 20_000, 29_000);
        assert!((f - 1.3).abs() < 1e-3, "member {m} plays {f} Hz");
    }
    // The block halts both members' phases, not only the blocked one's...
    for (m, phase) in [(0, &m0), (1, &m1)] {
        let during = rate(phase, 30_200, 31_200) / 1.3;
        println!("member {m}: phase rate while member 1 is blocked {during:.3} of nominal");
        assert!(
            during < 0.15,
            "member {m} kept moving at {during} of its rate"
        );
    }
    // ...which then resume together at the modulated rhythm.
    for (m, phase) in [(0, &m0), (1, &m1)] {
        let f = rate(phase, 33_000, 59_000);
        assert!((f - 1.3).abs() < 1e-3, "member {m} resumed at {f} Hz");
    }
    // And the block was a block: member 1's measured positions held.
    let s = r.sample(31_000);
    let held = s.measured.expect("blocked");
    assert!((held[2] - r.sample(30_000).y[2]).abs() < 1e-12);
}

/// Member 1's DOF 0 blocked from 1 s to 2.5 s (member 1 is then half a
/// cycle into the pattern, where Fig 3 blocks), everything else tracking:
/// returns (member 0's and member 1's phase rates while blocked as
/// fractions of nominal, member 0's largest excursion beyond its free
/// range, rad).
fn block_one_dof_of_member_1() -> (f64, f64, f64) {
    let pattern = two_dof_pattern();
    let mut p = Policy::group(&pattern, &[0.0, 0.5], &coupled()).expect("group");
    let block = Freeze {
        start: 1.0,
        end: 2.5,
    };
    let r = rollout_blocking(&mut p, 6.0, Some((block, 2..3)), &[]).expect("rollout");
    let (rate0, rate1) = (
        rate(&r.member(0), 1200, 2200),
        rate(&r.member(1), 1200, 2200),
    );
    let mut excursion: f64 = 0.0;
    for j in 0..2 {
        let y = r.dof(j);
        let (lo, hi) = y[..1000]
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        for &v in &y[1000..] {
            excursion = excursion.max(lo - v).max(v - hi);
        }
    }
    (rate0, rate1, excursion)
}

#[test]
fn another_members_block_pauses_a_tracking_member_on_its_path() {
    // The slow-down and each DOF's share of it are the group's: member 0
    // carries none of the error, so its oscillator and its DOFs take all
    // of the slow-down and wait on their path. With a per-member Σe² its
    // oscillator would not slow at all (rate 1) and its DOFs would leave
    // the pattern, as eq 8 printed does for a tracking DOF (see
    // `a_blocked_dof_pauses_the_others_on_their_path` in paper.rs).
    let (rate0, rate1, excursion) = block_one_dof_of_member_1();
    println!(
        "while member 1 is blocked: rates {rate0:.3} and {rate1:.3}, member 0's excursion {excursion:.4} rad"
    );
    assert!(rate0 < 0.2, "member 0 must wait: rate {rate0}");
    assert!(
        (rate0 - rate1).abs() < 1e-6,
        "one slow-down: {rate0} vs {rate1}"
    );
    assert!(
        excursion < 0.02,
        "member 0 left its range by {excursion} rad"
    );
}

#[test]
fn each_member_plays_the_single_policy_shifted_by_its_offset() {
    let pattern = two_dof_pattern();
    let offsets = [0.0, 0.5, 0.25];
    let config = PolicyConfig::default();
    let mut g = Policy::group(&pattern, &offsets, &config).expect("group");
    let mut single = Policy::new(&pattern, &config).expect("policy");
    let ticks = 20_000;
    let reference = rollout(&mut single, (ticks + 500) as f64 * 1e-3, None, &[]).expect("run");
    let mut worst: f64 = 0.0;
    for i in 0..=ticks {
        for (m, &o) in offsets.iter().enumerate() {
            let shift = (o * 1000.0) as usize;
            let expected = reference.sample(i + shift).y;
            for (a, b) in g.position()[g.member_dofs(m)].iter().zip(expected) {
                worst = worst.max((a - b).abs());
            }
        }
        g.step();
    }
    println!("worst |member − shifted single| {worst:e} rad");
    assert!(worst < 1e-9, "{worst}");
    // Each member's phase is its own oscillator's, `offset` ahead of the group.
    for (m, &o) in offsets.iter().enumerate() {
        let ahead = (g.member_phase(m) - g.phase()).rem_euclid(TAU) / TAU;
        assert!(
            (ahead - o).abs() < 1e-9 || (ahead - o).abs() > 1.0 - 1e-9,
            "{m}"
        );
        assert!(g.phase_error_cycles(m).abs() < 1e-9);
        assert_eq!(g.member_offset(m), o);
    }
}

#[test]
fn a_modulated_member_is_the_single_policy_modulated_at_its_own_time() {
    // Modulating the group at group time 2 s is modulating member 1 at its
    // single-policy time 2.5 s.
    let pattern = two_dof_pattern();
    let config = coupled();
    let m = Modulation {
        frequency: Some(Frequency::Scale(1.5)),
        amplitude_scale: Some(0.8),
        midpoint_offset: Some(vec![0.1, -0.2]),
        ramp: 0.7,
        ..Modulation::default()
    };
    let mut g = Policy::group(&pattern, &[0.0, 0.5], &config).expect("group");
    let r = rollout(&mut g, 6.0, None, &[(2.0, m.clone())]).expect("group run");
    let mut single = Policy::new(&pattern, &config).expect("policy");
    let s = rollout(&mut single, 6.5, None, &[(2.5, m)]).expect("single run");
    let mut worst: f64 = 0.0;
    for i in 0..r.len() {
        for (a, b) in r.sample(i).y[2..].iter().zip(s.sample(i + 500).y) {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst < 1e-9, "{worst}");
}

#[test]
fn a_one_member_group_at_offset_zero_is_the_single_policy_bit_for_bit() {
    let pattern = two_dof_pattern();
    let config = coupled();
    let mut a = Policy::new(&pattern, &config).expect("policy");
    let mut b = Policy::group(&pattern, &[0.0], &config).expect("group");
    let m = Modulation {
        frequency: Some(Frequency::Scale(1.2)),
        ramp: 0.3,
        ..Modulation::default()
    };
    a.modulate(&m).expect("modulate");
    b.modulate(&m).expect("modulate");
    for i in 0..5000 {
        if (1500..3000).contains(&i) {
            let held = [0.2, a.position()[1]];
            a.step_measured(&held).expect("step");
            b.step_measured(&held).expect("step");
        } else {
            a.step();
            b.step();
        }
        assert_eq!(a.phase().to_bits(), b.phase().to_bits());
        assert_eq!(a.member_phase(0).to_bits(), a.phase().to_bits());
        for (x, y) in a.position().iter().zip(b.position()) {
            assert_eq!(x.to_bits(), y.to_bits());
        }
    }
}

#[test]
fn modulation_targets_every_member() {
    let pattern = two_dof_pattern();
    let mut p =
        Policy::group(&pattern, &[0.0, 0.25, 0.5], &PolicyConfig::default()).expect("group");
    let base = pattern.midpoint.clone();
    // One value per pattern DOF: the same offsets on every member's block.
    let t = p
        .modulate(&Modulation {
            midpoint_offset: Some(vec![0.1, -0.3]),
            ..Modulation::default()
        })
        .expect("per pattern DOF");
    assert_eq!(t.midpoint.len(), 6);
    for m in 0..3 {
        assert!((t.midpoint[2 * m] - (base[0] + 0.1)).abs() < 1e-15);
        assert!((t.midpoint[2 * m + 1] - (base[1] - 0.3)).abs() < 1e-15);
    }
    assert_eq!(p.midpoint(), t.midpoint.as_slice());
    // One value per DOF of the group.
    let per_dof = vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
    let t = p
        .resolve(&Modulation {
            midpoint_offset: Some(per_dof.clone()),
            ..Modulation::default()
        })
        .expect("per DOF");
    for d in 0..6 {
        assert!((t.midpoint[d] - (base[d % 2] + per_dof[d])).abs() < 1e-15);
    }
    // Anything else is refused.
    for wrong in [vec![0.1], vec![0.0; 4], vec![0.0; 7]] {
        let m = Modulation {
            midpoint_offset: Some(wrong),
            ..Modulation::default()
        };
        assert!(p.resolve(&m).is_err());
    }
    let short = EffectiveParams {
        midpoint: vec![0.0; 2],
        ..p.targets()
    };
    assert!(p.set_targets(&short, 0.0).is_err());
    assert!(p.step_measured(&[0.0; 2]).is_err());
    assert!(p.step_measured(&[0.0; 6]).is_ok());
}

#[test]
fn offsets_are_checked_and_wrapped_into_one_cycle() {
    let pattern = two_dof_pattern();
    let c = PolicyConfig::default();
    assert!(Policy::group(&pattern, &[], &c).is_err());
    assert!(Policy::group(&pattern, &vec![0.0; MAX_GROUP_MEMBERS + 1], &c).is_err());
    assert!(Policy::group(&pattern, &vec![0.0; MAX_GROUP_MEMBERS], &c).is_ok());
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(Policy::group(&pattern, &[0.0, bad], &c).is_err(), "{bad}");
    }
    let p = Policy::group(&pattern, &[1.25, -0.25, 2.0, -1e-300], &c).expect("group");
    assert_eq!(p.member_offset(0), 0.25);
    assert_eq!(p.member_offset(1), 0.75);
    assert_eq!(p.member_offset(2), 0.0);
    assert!((0.0..1.0).contains(&p.member_offset(3)));
    // Out-of-range members answer NaN or nothing, never panic.
    assert!(p.member_phase(4).is_nan() && p.member_offset(4).is_nan());
    assert!(p.phase_error_cycles(4).is_nan());
    assert!(p.member_dofs(4).is_empty());
    assert_eq!(p.member_dofs(3), 6..8);
}

#[test]
fn reset_restarts_every_member_at_its_offset() {
    let pattern = two_dof_pattern();
    let offsets = [0.0, 0.3];
    let mut p = Policy::group(&pattern, &offsets, &coupled()).expect("group");
    for _ in 0..1234 {
        p.step_measured(&[0.0, 0.0, 0.5, 0.5]).expect("step");
    }
    assert!(p.reset(1.0, &[0.0; 2]).is_err(), "one position per DOF");
    p.reset(1.0, &[0.1, 0.2, 0.3, 0.4]).expect("reset");
    assert_eq!((p.ticks(), p.time()), (0, 0.0));
    assert_eq!(p.position(), &[0.1, 0.2, 0.3, 0.4]);
    assert!((p.phase() - 1.0).abs() < 1e-12);
    assert!((p.member_phase(1) - (1.0 + 0.3 * TAU)).abs() < 1e-12);
    assert!(p.phase_error_cycles(1).abs() < 1e-12);
}

#[test]
fn same_group_and_inputs_give_bit_identical_trajectories() {
    let pattern = two_dof_pattern();
    let run = || {
        let mut p = Policy::group(&pattern, &[0.0, 0.5, 0.1], &coupled()).expect("group");
        let block = Freeze {
            start: 0.5,
            end: 1.0,
        };
        rollout_blocking(&mut p, 2.0, Some((block, 2..4)), &[]).expect("rollout")
    };
    let (a, b) = (run(), run());
    assert_eq!(a.y.len(), b.y.len());
    for (x, y) in
        a.y.iter()
            .zip(&b.y)
            .chain(a.member_phase.iter().zip(&b.member_phase))
    {
        assert_eq!(x.to_bits(), y.to_bits());
    }
}

#[test]
fn a_blocked_range_outside_the_policy_is_refused() {
    let pattern = two_dof_pattern();
    let mut p = Policy::group(&pattern, &[0.0, 0.5], &coupled()).expect("group");
    let f = Freeze {
        start: 0.0,
        end: 0.1,
    };
    for dofs in [3..5, 2..2] {
        assert!(rollout_blocking(&mut p, 0.2, Some((f, dofs)), &[]).is_err());
    }
}
