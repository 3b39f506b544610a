//! The limit cycle a modulation would produce, checked against the joint
//! limits before it is sent to the RT thread.
//!
//! [`Envelope`] is the fitted pattern's per-DOF excursion around its
//! midpoint and its peak speed over one period, from an offline rollout.
//! Amplitude scales the excursion (`√(E0/E0_pattern)`, eq 1's energy),
//! tempo scales the speed (`k/k0`), and the midpoint shifts it; with those
//! [`check_limits`] predicts the new limit cycle and refuses targets whose
//! cycle leaves a joint's range or exceeds its velocity limit. The RT
//! thread's safety filter still clamps every setpoint; this check makes a
//! request that *would* be clamped fail loudly instead, unless the caller
//! asked for clamping.

use std::cmp::Ordering;

use motion_engine::JointLimits;
use motion_policy::{EffectiveParams, Pattern, Policy, PolicyConfig, rollout};

use crate::error::{ServiceError, ServiceResult};

/// Per-DOF envelope of a pattern over one period: `y − y_m` range (rad)
/// and peak speed (rad/s) at the pattern's own amplitude and frequency.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    lo: Vec<f64>,
    hi: Vec<f64>,
    speed: Vec<f64>,
}

impl Envelope {
    /// Measures the envelope with a three-period offline rollout (the
    /// last two periods count, after the transient). Costs a few ms: run
    /// it off the async runtime.
    pub fn of(pattern: &Pattern) -> ServiceResult<Self> {
        let dt = (0.02f64).min(0.05 / pattern.frequency_hz).max(1e-4);
        let mut p = Policy::new(
            pattern,
            &PolicyConfig {
                dt,
                ..PolicyConfig::default()
            },
        )?;
        let period = 1.0 / pattern.frequency_hz;
        let r = rollout(&mut p, 3.0 * period, None, &[])?;
        let n = pattern.dofs();
        let mut env = Self {
            lo: vec![f64::INFINITY; n],
            hi: vec![f64::NEG_INFINITY; n],
            speed: vec![0.0; n],
        };
        for i in r.len() / 3..r.len() {
            let s = r.sample(i);
            for j in 0..n {
                let off = s.y[j] - pattern.midpoint[j];
                env.lo[j] = env.lo[j].min(off);
                env.hi[j] = env.hi[j].max(off);
                env.speed[j] = env.speed[j].max(s.ydot[j].abs());
            }
        }
        Ok(env)
    }

    /// An envelope given directly (tests, and patterns whose envelope is
    /// known): per DOF the lowest and highest `y − y_m` (rad) and the peak
    /// speed (rad/s).
    pub fn from_parts(lo: Vec<f64>, hi: Vec<f64>, speed: Vec<f64>) -> Self {
        Self { lo, hi, speed }
    }

    /// DOFs covered.
    pub fn dofs(&self) -> usize {
        self.lo.len()
    }
}

/// Refuses `targets` whose limit cycle leaves a joint's range or exceeds
/// its speed limit (FAILED_PRECONDITION naming the joint and the numbers).
/// `mapping[j]` is the robot joint DOF `j` drives; `pattern_e0`/`pattern_k0`
/// are the pattern's own energy and angular frequency (rad/s).
///
/// Written so that a NaN anywhere fails the check: every comparison asks
/// "is it inside?", never "is it outside?".
pub fn check_limits(
    targets: &EffectiveParams,
    pattern_e0: f64,
    pattern_k0: f64,
    env: &Envelope,
    limits: &[JointLimits],
    mapping: &[usize],
) -> ServiceResult<()> {
    let amp = (targets.e0 / pattern_e0).sqrt();
    let tempo = targets.k / pattern_k0;
    for (j, &joint) in mapping.iter().enumerate() {
        let l = &limits[joint];
        let dof = j % env.dofs();
        let (lo, hi) = (
            targets.midpoint[j] + amp * env.lo[dof],
            targets.midpoint[j] + amp * env.hi[dof],
        );
        if !(lo >= l.lower && hi <= l.upper) {
            return Err(ServiceError::FailedPrecondition(format!(
                "joint `{}`: the new limit cycle spans [{lo:.3}, {hi:.3}] rad, outside its limits [{:.3}, {:.3}] rad (set allow_clamping to play it clamped)",
                l.name, l.lower, l.upper
            )));
        }
        let speed = amp * tempo * env.speed[dof];
        if !matches!(
            speed.partial_cmp(&l.max_velocity),
            Some(Ordering::Less | Ordering::Equal)
        ) {
            return Err(ServiceError::FailedPrecondition(format!(
                "joint `{}`: the new limit cycle reaches {speed:.3} rad/s, above its limit {:.3} rad/s (set allow_clamping to play it clamped)",
                l.name, l.max_velocity
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joint(name: &str, lower: f64, upper: f64, max_velocity: f64) -> JointLimits {
        JointLimits {
            name: name.into(),
            lower,
            upper,
            max_velocity,
        }
    }

    /// One DOF swinging ±0.5 rad at up to 3 rad/s around its midpoint; the
    /// pattern's E0 is 1 and k0 is 2π (1 Hz).
    fn setup() -> (Envelope, Vec<JointLimits>) {
        (
            Envelope::from_parts(vec![-0.5], vec![0.5], vec![3.0]),
            vec![joint("knee", -1.0, 1.0, 10.0)],
        )
    }

    fn targets(e0: f64, hz: f64, midpoint: f64) -> EffectiveParams {
        EffectiveParams {
            e0,
            k: std::f64::consts::TAU * hz,
            midpoint: vec![midpoint],
            alpha_u: 0.0,
            alpha_y: 0.0,
        }
    }

    fn check(t: &EffectiveParams) -> ServiceResult<()> {
        let (env, limits) = setup();
        check_limits(t, 1.0, std::f64::consts::TAU, &env, &limits, &[0])
    }

    #[test]
    fn a_cycle_inside_the_range_and_speed_passes() {
        // Amplitude ×1.8 (E0 ×3.24): ±0.9 rad, 5.4 rad/s.
        check(&targets(3.24, 1.0, 0.0)).expect("inside");
        // Midpoint shifted by 0.4: [-0.1, 0.9] rad.
        check(&targets(1.0, 1.0, 0.4)).expect("inside");
    }

    #[test]
    fn a_cycle_past_the_range_is_refused_and_says_how_to_allow_it() {
        // Amplitude ×2.2: ±1.1 rad.
        let e = check(&targets(4.84, 1.0, 0.0)).unwrap_err().to_string();
        assert!(
            e.contains("joint `knee`") && e.contains("outside its limits"),
            "{e}"
        );
        assert!(e.contains("allow_clamping"), "{e}");
        // The midpoint alone can push it out: [0.1, 1.1] rad.
        let e = check(&targets(1.0, 1.0, 0.6)).unwrap_err().to_string();
        assert!(e.contains("[0.100, 1.100]"), "{e}");
    }

    #[test]
    fn a_cycle_past_the_speed_limit_is_refused() {
        // Range fine (±0.5 rad) but 4 Hz: 12 rad/s > 10.
        let e = check(&targets(1.0, 4.0, 0.0)).unwrap_err().to_string();
        assert!(e.contains("rad/s, above its limit 10.000"), "{e}");
        // 3 Hz: 9 rad/s passes.
        check(&targets(1.0, 3.0, 0.0)).expect("9 rad/s");
    }

    #[test]
    fn nan_never_passes() {
        assert!(check(&targets(f64::NAN, 1.0, 0.0)).is_err());
        assert!(check(&targets(1.0, f64::NAN, 0.0)).is_err());
        assert!(check(&targets(1.0, 1.0, f64::NAN)).is_err());
    }

    #[test]
    fn a_pattern_envelope_comes_from_its_rollout() {
        let t: Vec<f64> = (0..2000).map(|i| f64::from(i) * 1e-3).collect();
        let y = t
            .iter()
            .map(|&t| vec![0.3 * (std::f64::consts::TAU * t).sin()])
            .collect();
        let demo = motion_policy::Demonstration::new(vec!["a".into()], t, y).expect("demo");
        let fitted = motion_policy::fit(
            &demo,
            &motion_policy::FitOptions {
                frequency_hz: Some(1.0),
                ..motion_policy::FitOptions::default()
            },
        )
        .expect("fit");
        let env = Envelope::of(&fitted.pattern).expect("envelope");
        assert!(
            (env.hi[0] - 0.3).abs() < 0.02 && (env.lo[0] + 0.3).abs() < 0.02,
            "{env:?}"
        );
        // Peak speed of 0.3 sin(2πt) is 0.6π ≈ 1.885 rad/s.
        assert!(
            (env.speed[0] - 0.6 * std::f64::consts::PI).abs() < 0.05,
            "{env:?}"
        );
    }
}
