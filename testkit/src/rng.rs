//! A reproducible random source for fuzz harnesses.

/// SplitMix64 with the probability `edge` that a harness picks an edge
/// case (a boundary value, a malformed token) instead of a plausible one.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
    /// Probability in `[0, 1]` of an edge case, for the harness to use
    /// (e.g. `r.chance(r.edge)`); a harness may vary it per input.
    pub edge: f64,
}

impl Rng {
    /// A generator at `seed` with no edge cases (`edge` = 0).
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed,
            edge: 0.0,
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// One of `items` (not empty).
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

#[cfg(test)]
mod tests {
    use super::Rng;

    #[test]
    fn a_seed_gives_one_sequence_and_the_helpers_stay_in_range() {
        let (mut a, mut b) = (Rng::new(7), Rng::new(7));
        let xs: Vec<u64> = (0..100).map(|_| a.next_u64()).collect();
        let ys: Vec<u64> = (0..100).map(|_| b.next_u64()).collect();
        assert_eq!(xs, ys);
        assert_ne!(Rng::new(8).next_u64(), xs[0]);
        let mut r = Rng::new(1);
        let mut seen = [false; 5];
        for _ in 0..1000 {
            let u = r.unit();
            assert!((0.0..1.0).contains(&u));
            seen[r.below(5)] = true;
        }
        assert!(seen.iter().all(|&s| s), "every value of below(5) comes up");
        assert!(!r.chance(0.0) && r.chance(1.0));
    }
}
