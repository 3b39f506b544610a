//! Smooth parameter transitions for online modulation.
//!
//! A [`Ramp`] moves a parameter from its current value to a target along a
//! smoothstep `3s² − 2s³` over a given time, so the parameter and its rate
//! are continuous at both ends: the policy's `y` and `ẏ` see no step. A new
//! target set mid-ramp starts from the current value.

/// A scalar that glides to its target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramp {
    from: f64,
    to: f64,
    duration: f64,
    elapsed: f64,
    value: f64,
}

impl Ramp {
    /// A ramp at rest at `value`.
    pub fn new(value: f64) -> Self {
        Self {
            from: value,
            to: value,
            duration: 0.0,
            elapsed: 0.0,
            value,
        }
    }

    /// Current value.
    #[inline]
    pub fn value(&self) -> f64 {
        self.value
    }

    /// Value at the end of the ramp.
    #[inline]
    pub fn target(&self) -> f64 {
        self.to
    }

    /// True while moving.
    #[inline]
    pub fn is_moving(&self) -> bool {
        self.elapsed < self.duration
    }

    /// Starts moving to `to` over `duration` seconds (0 = jump at once).
    pub fn set(&mut self, to: f64, duration: f64) {
        self.from = self.value;
        self.to = to;
        self.duration = duration.max(0.0);
        self.elapsed = 0.0;
        if self.duration == 0.0 {
            self.value = to;
        }
    }

    /// Advances time by `h` seconds.
    #[inline]
    pub fn advance(&mut self, h: f64) {
        if !self.is_moving() {
            return;
        }
        self.elapsed += h;
        if self.elapsed >= self.duration {
            self.value = self.to;
            self.elapsed = self.duration;
        } else {
            let s = self.elapsed / self.duration;
            self.value = self.from + (self.to - self.from) * s * s * (3.0 - 2.0 * s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reaches_target_smoothly_in_the_given_time() {
        let mut r = Ramp::new(1.0);
        r.set(3.0, 0.5);
        let mut prev = r.value();
        let mut max_step: f64 = 0.0;
        for _ in 0..500 {
            r.advance(0.001);
            max_step = max_step.max((r.value() - prev).abs());
            prev = r.value();
        }
        assert_eq!(r.value(), 3.0);
        // Peak rate of a smoothstep is 1.5 × (Δ / T) = 6 per second.
        assert!(max_step <= 6.0 * 0.001 + 1e-9, "{max_step}");
        // First step is tiny: zero rate at the start.
        let mut r = Ramp::new(0.0);
        r.set(1.0, 1.0);
        r.advance(0.001);
        assert!(r.value() < 1e-5);
    }

    #[test]
    fn zero_duration_jumps() {
        let mut r = Ramp::new(0.0);
        r.set(2.0, 0.0);
        assert_eq!(r.value(), 2.0);
        assert!(!r.is_moving());
    }
}
