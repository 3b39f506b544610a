//! Per-joint limits applied to every setpoint that leaves the RT thread,
//! and the plausibility range of a joint's measurements.
//!
//! Every limit check here is written so that NaN cannot pass: a value is
//! inside a range only if `x >= lo && x <= hi` holds, which is false for
//! NaN, and nothing calls `f64::clamp` (it panics on a NaN or inverted
//! bound). The limits themselves are checked before a session starts
//! ([`JointLimits::check`]).

/// A measurement more than this fraction of its joint's range outside the
/// range is implausible (see [`JointLimits::plausible_range`]).
pub const PLAUSIBLE_MARGIN_FRACTION: f64 = 0.1;
/// The smallest plausibility margin, rad (~3°).
pub const PLAUSIBLE_MARGIN_MIN: f64 = 0.05;

/// A joint's name and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    /// Joint name.
    pub name: String,
    /// Lowest position, rad.
    pub lower: f64,
    /// Highest position, rad.
    pub upper: f64,
    /// Largest speed, rad/s.
    pub max_velocity: f64,
}

impl JointLimits {
    /// Checks the limits: finite, `lower <= upper`, `max_velocity > 0`.
    /// The error names the joint and the bad value.
    pub fn check(&self) -> Result<(), String> {
        let name = &self.name;
        if !(self.lower.is_finite() && self.upper.is_finite() && self.lower <= self.upper) {
            return Err(format!(
                "joint `{name}`: range [{}, {}] rad must be finite with lower <= upper",
                self.lower, self.upper
            ));
        }
        if !(self.max_velocity.is_finite() && self.max_velocity > 0.0) {
            return Err(format!(
                "joint `{name}`: max_velocity {} rad/s must be finite and > 0",
                self.max_velocity
            ));
        }
        Ok(())
    }

    /// The range a measurement of this joint must lie in to be used, rad:
    /// the joint's range widened on each side by
    /// max([`PLAUSIBLE_MARGIN_FRACTION`] × (upper − lower),
    /// [`PLAUSIBLE_MARGIN_MIN`]). A real joint overshoots its limits by
    /// servo lag and encoder offsets (on the simulator by < 0.01 rad); a
    /// reading a tenth of the range beyond is a broken sensor, a wrong unit
    /// (degrees for radians) or a wrong joint order, and must not drive the
    /// coupling (eqs 7–8).
    pub fn plausible_range(&self) -> (f64, f64) {
        let margin =
            (PLAUSIBLE_MARGIN_FRACTION * (self.upper - self.lower)).max(PLAUSIBLE_MARGIN_MIN);
        (self.lower - margin, self.upper + margin)
    }
}

/// `x` limited to `[lo, hi]`; never panics, and a NaN `x` gives `lo`.
fn limit(x: f64, lo: f64, hi: f64) -> f64 {
    if x >= lo && x <= hi {
        x
    } else if x > hi {
        hi
    } else {
        lo
    }
}

/// Clamps positions into the joint range and moves at most
/// `max_velocity · dt` per tick; non-finite inputs hold the last output.
/// Allocation-free after construction.
#[derive(Debug, Clone)]
pub struct SafetyFilter {
    limits: Vec<JointLimits>,
    last: Vec<f64>,
    dt: f64,
    clamped: u64,
}

impl SafetyFilter {
    /// A filter starting at `initial` (clamped into range; a non-finite
    /// value starts at the middle of the range).
    pub fn new(limits: Vec<JointLimits>, initial: &[f64], dt: f64) -> Self {
        let last = limits
            .iter()
            .zip(initial)
            .map(|(l, &q)| {
                if q.is_finite() {
                    limit(q, l.lower, l.upper)
                } else {
                    0.5 * (l.lower + l.upper)
                }
            })
            .collect();
        Self {
            limits,
            last,
            dt,
            clamped: 0,
        }
    }

    /// Last safe output, rad.
    pub fn last(&self) -> &[f64] {
        &self.last
    }

    /// Setpoints clamped so far (a joint-tick counts once).
    pub fn clamped(&self) -> u64 {
        self.clamped
    }

    /// Filters desired positions into `out_pos` and velocities into `out_vel`.
    pub fn apply(
        &mut self,
        desired: &[f64],
        desired_vel: &[f64],
        out_pos: &mut [f64],
        out_vel: &mut [f64],
    ) {
        for (i, l) in self.limits.iter().enumerate() {
            let prev = self.last[i];
            let (want, want_v) = (desired[i], desired_vel[i]);
            if !(want.is_finite() && want_v.is_finite()) {
                out_pos[i] = prev;
                out_vel[i] = 0.0;
                self.clamped += 1;
                continue;
            }
            let step = l.max_velocity * self.dt;
            let q = limit(want, l.lower, l.upper);
            let q = limit(q, prev - step, prev + step);
            let v = limit(want_v, -l.max_velocity, l.max_velocity);
            let v = if (q <= l.lower && v < 0.0) || (q >= l.upper && v > 0.0) {
                0.0
            } else {
                v
            };
            if q != want || v != want_v {
                self.clamped += 1;
            }
            out_pos[i] = q;
            out_vel[i] = v;
            self.last[i] = q;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joint() -> JointLimits {
        JointLimits {
            name: "j".into(),
            lower: -1.0,
            upper: 1.0,
            max_velocity: 2.0,
        }
    }

    #[test]
    fn clamps_range_rate_and_non_finite() {
        let mut f = SafetyFilter::new(vec![joint()], &[0.0], 0.01);
        let (mut p, mut v) = ([0.0], [0.0]);
        f.apply(&[5.0], &[10.0], &mut p, &mut v);
        assert_eq!(p[0], 0.02, "rate-limited to 2 rad/s × 10 ms");
        assert_eq!(v[0], 2.0);
        for _ in 0..100 {
            f.apply(&[5.0], &[0.0], &mut p, &mut v);
        }
        assert_eq!(p[0], 1.0, "held at the upper limit");
        f.apply(&[f64::NAN], &[0.0], &mut p, &mut v);
        assert_eq!((p[0], v[0]), (1.0, 0.0));
        assert_eq!(f.clamped(), 102);
    }

    #[test]
    fn nan_never_passes_a_limit() {
        assert_eq!(limit(f64::NAN, -1.0, 1.0), -1.0);
        assert_eq!(limit(f64::INFINITY, -1.0, 1.0), 1.0);
        assert_eq!(limit(0.5, -1.0, 1.0), 0.5);
        // An inverted range gives a bound, not a panic.
        assert_eq!(limit(0.0, 1.0, -1.0), -1.0);
        let mut f = SafetyFilter::new(vec![joint()], &[f64::NAN], 0.01);
        assert_eq!(f.last(), [0.0], "a non-finite start is the range's middle");
        let (mut p, mut v) = ([9.0], [9.0]);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            f.apply(&[bad], &[0.0], &mut p, &mut v);
            assert_eq!((p[0], v[0]), (0.0, 0.0));
            f.apply(&[0.0], &[bad], &mut p, &mut v);
            assert_eq!((p[0], v[0]), (0.0, 0.0));
        }
    }

    #[test]
    fn limits_are_checked_and_nan_is_refused() {
        assert_eq!(joint().check(), Ok(()));
        let bad = [
            (f64::NAN, 1.0, 1.0),
            (-1.0, f64::INFINITY, 1.0),
            (1.0, -1.0, 1.0),
            (-1.0, 1.0, 0.0),
            (-1.0, 1.0, f64::NAN),
            (-1.0, 1.0, -2.0),
        ];
        for (lower, upper, max_velocity) in bad {
            let j = JointLimits {
                lower,
                upper,
                max_velocity,
                ..joint()
            };
            let err = j.check().expect_err("refused");
            assert!(err.contains("joint `j`"), "{err}");
        }
    }

    #[test]
    fn the_plausible_range_widens_the_joint_range_by_a_tenth_or_3_degrees() {
        assert_eq!(joint().plausible_range(), (-1.2, 1.2));
        let narrow = JointLimits {
            lower: 0.0,
            upper: 0.1,
            ..joint()
        };
        let (lo, hi) = narrow.plausible_range();
        assert!(
            (lo + 0.05).abs() < 1e-15 && (hi - 0.15).abs() < 1e-15,
            "{lo} {hi}"
        );
    }
}
