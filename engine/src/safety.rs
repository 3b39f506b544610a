//! Per-joint limits applied to every setpoint that leaves the RT thread.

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
    /// A filter starting at `initial` (clamped into range).
    pub fn new(limits: Vec<JointLimits>, initial: &[f64], dt: f64) -> Self {
        let last = limits
            .iter()
            .zip(initial)
            .map(|(l, &q)| {
                if q.is_finite() {
                    q.clamp(l.lower, l.upper)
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
            if !want.is_finite() || !want_v.is_finite() {
                out_pos[i] = prev;
                out_vel[i] = 0.0;
                self.clamped += 1;
                continue;
            }
            let step = l.max_velocity * self.dt;
            let q = want.clamp(l.lower, l.upper).clamp(prev - step, prev + step);
            let v = want_v.clamp(-l.max_velocity, l.max_velocity);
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
}
