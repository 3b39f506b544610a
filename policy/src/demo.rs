//! Demonstrations and their preprocessing (paper section 2.4).
//!
//! A [`Demonstration`] is a validated recording: strictly increasing times
//! (seconds), one finite value per DOF per sample. [`Demonstration::preprocess`]
//! resamples it onto a uniform step, optionally smooths it, and estimates the
//! velocity `ẏ` that the fit's target (eq 9) needs.

use crate::error::{PolicyError, Result, check_non_negative};

/// Largest relative deviation of a step from the median step for the
/// timestamps to count as uniform (no resampling).
const UNIFORM_TOLERANCE: f64 = 1e-6;

/// A recorded movement: times and one column per DOF.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    dof_names: Vec<String>,
    times: Vec<f64>,
    /// Column-major: `columns[dof][sample]`.
    columns: Vec<Vec<f64>>,
}

impl Demonstration {
    /// Builds and validates a demonstration from rows (`rows[sample][dof]`).
    pub fn new(dof_names: Vec<String>, times: Vec<f64>, rows: Vec<Vec<f64>>) -> Result<Self> {
        let n = dof_names.len();
        if rows.len() != times.len() {
            return Err(PolicyError::DimensionMismatch {
                what: "sample rows (one per time)",
                expected: times.len(),
                found: rows.len(),
            });
        }
        let mut columns = vec![Vec::with_capacity(times.len()); n];
        for (r, row) in rows.iter().enumerate() {
            if row.len() != n {
                return Err(PolicyError::RaggedRow {
                    row: r,
                    expected: n,
                    found: row.len(),
                });
            }
            for (c, &v) in row.iter().enumerate() {
                columns[c].push(v);
            }
        }
        Self::from_columns(dof_names, times, columns)
    }

    /// Builds and validates a demonstration from columns (`columns[dof][sample]`).
    pub fn from_columns(
        dof_names: Vec<String>,
        times: Vec<f64>,
        columns: Vec<Vec<f64>>,
    ) -> Result<Self> {
        if dof_names.is_empty() {
            return Err(PolicyError::DimensionMismatch {
                what: "DOF count (at least one)",
                expected: 1,
                found: 0,
            });
        }
        if columns.len() != dof_names.len() {
            return Err(PolicyError::DimensionMismatch {
                what: "DOF columns",
                expected: dof_names.len(),
                found: columns.len(),
            });
        }
        if times.len() < 4 {
            return Err(PolicyError::TooShort {
                reason: format!("{} samples; at least 4 are needed", times.len()),
            });
        }
        for (r, &t) in times.iter().enumerate() {
            if !t.is_finite() {
                return Err(PolicyError::NonFinite {
                    row: r,
                    column: "t".into(),
                    value: t,
                });
            }
            if r > 0 && t <= times[r - 1] {
                return Err(PolicyError::NonIncreasingTime {
                    row: r,
                    t,
                    previous: times[r - 1],
                });
            }
        }
        for (c, col) in columns.iter().enumerate() {
            if col.len() != times.len() {
                return Err(PolicyError::DimensionMismatch {
                    what: "samples in a DOF column",
                    expected: times.len(),
                    found: col.len(),
                });
            }
            if let Some(r) = col.iter().position(|v| !v.is_finite()) {
                return Err(PolicyError::NonFinite {
                    row: r,
                    column: dof_names[c].clone(),
                    value: col[r],
                });
            }
        }
        Ok(Self {
            dof_names,
            times,
            columns,
        })
    }

    /// DOF names.
    pub fn dof_names(&self) -> &[String] {
        &self.dof_names
    }
    /// Sample times, seconds.
    pub fn times(&self) -> &[f64] {
        &self.times
    }
    /// One DOF's samples.
    pub fn column(&self, dof: usize) -> &[f64] {
        &self.columns[dof]
    }
    /// All columns, `[dof][sample]`.
    pub fn columns(&self) -> &[Vec<f64>] {
        &self.columns
    }
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }
    /// Never true for a validated demonstration.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }
    /// Recorded duration, seconds.
    pub fn duration(&self) -> f64 {
        self.times[self.times.len() - 1] - self.times[0]
    }

    /// Median sample step, seconds.
    pub fn median_step(&self) -> f64 {
        let mut steps: Vec<f64> = self.times.windows(2).map(|w| w[1] - w[0]).collect();
        steps.sort_by(f64::total_cmp);
        steps[steps.len() / 2]
    }

    /// Resamples, smooths and differentiates (see [`PreprocessOptions`]).
    pub fn preprocess(&self, opts: &PreprocessOptions) -> Result<Preprocessed> {
        let dt = match opts.dt {
            Some(dt) => crate::error::check_positive("resample dt", dt)?,
            None => self.median_step(),
        };
        let t0 = self.times[0];
        let span = self.duration();
        let count = (span / dt).floor() as usize + 1;
        if count < 4 {
            return Err(PolicyError::TooShort {
                reason: format!("{count} samples after resampling at {dt} s"),
            });
        }
        if count > 50_000_000 {
            return Err(PolicyError::InvalidParameter {
                name: "resample dt",
                value: dt,
                reason: "would create more than 50 million samples",
            });
        }
        let uniform = opts.dt.is_none()
            && self
                .times
                .windows(2)
                .all(|w| ((w[1] - w[0]) - dt).abs() <= UNIFORM_TOLERANCE * dt);
        let mut positions: Vec<Vec<f64>> = if uniform {
            self.columns.clone()
        } else {
            self.columns
                .iter()
                .map(|col| resample_linear(&self.times, col, t0, dt, count))
                .collect()
        };
        let smoothing = check_non_negative("smoothing", opts.smoothing)?;
        if smoothing > 0.0 {
            let sigma = smoothing / dt;
            for col in &mut positions {
                *col = gaussian_smooth(col, sigma);
            }
        }
        let velocities = positions.iter().map(|c| differentiate(c, dt)).collect();
        Ok(Preprocessed {
            dof_names: self.dof_names.clone(),
            t0,
            dt,
            positions,
            velocities,
            resampled: !uniform,
        })
    }
}

/// How to prepare a demonstration for fitting.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PreprocessOptions {
    /// Uniform step to resample onto, seconds; default the median step.
    pub dt: Option<f64>,
    /// Standard deviation of a Gaussian smoothing of the positions, seconds;
    /// 0 (default) disables it. Use ~10–30 ms for noisy motion capture.
    pub smoothing: f64,
}

/// A demonstration on a uniform time grid, with velocities.
#[derive(Debug, Clone, PartialEq)]
pub struct Preprocessed {
    /// DOF names.
    pub dof_names: Vec<String>,
    /// Time of the first sample, seconds.
    pub t0: f64,
    /// Uniform step, seconds.
    pub dt: f64,
    /// Positions `[dof][sample]`.
    pub positions: Vec<Vec<f64>>,
    /// Velocities `[dof][sample]`, unit/s (central differences).
    pub velocities: Vec<Vec<f64>>,
    /// Whether the timestamps had to be resampled.
    pub resampled: bool,
}

impl Preprocessed {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.positions.first().map_or(0, Vec::len)
    }
    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Covered duration, seconds.
    pub fn duration(&self) -> f64 {
        (self.len().saturating_sub(1)) as f64 * self.dt
    }
}

fn resample_linear(times: &[f64], values: &[f64], t0: f64, dt: f64, count: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(count);
    let mut seg = 0;
    for i in 0..count {
        let t = t0 + i as f64 * dt;
        while seg + 2 < times.len() && times[seg + 1] < t {
            seg += 1;
        }
        let (ta, tb) = (times[seg], times[seg + 1]);
        let a = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
        out.push(values[seg] + a * (values[seg + 1] - values[seg]));
    }
    out
}

/// Gaussian smoothing with standard deviation `sigma` samples, mirrored ends.
fn gaussian_smooth(x: &[f64], sigma: f64) -> Vec<f64> {
    if sigma < 0.3 {
        return x.to_vec();
    }
    let half = (4.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-half..=half)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp())
        .collect();
    let norm: f64 = kernel.iter().sum();
    let n = x.len() as isize;
    let at = |i: isize| -> f64 {
        // Reflect about the end samples (odd extension keeps slopes).
        if i < 0 {
            2.0 * x[0] - x[(-i).min(n - 1) as usize]
        } else if i >= n {
            2.0 * x[(n - 1) as usize] - x[(2 * (n - 1) - i).max(0) as usize]
        } else {
            x[i as usize]
        }
    };
    (0..n)
        .map(|i| {
            kernel
                .iter()
                .enumerate()
                .map(|(k, w)| w * at(i + k as isize - half))
                .sum::<f64>()
                / norm
        })
        .collect()
}

/// Second-order finite differences: central inside, one-sided at the ends.
fn differentiate(y: &[f64], dt: f64) -> Vec<f64> {
    let n = y.len();
    let mut d = vec![0.0; n];
    for i in 1..n - 1 {
        d[i] = (y[i + 1] - y[i - 1]) / (2.0 * dt);
    }
    d[0] = (-3.0 * y[0] + 4.0 * y[1] - y[2]) / (2.0 * dt);
    d[n - 1] = (3.0 * y[n - 1] - 4.0 * y[n - 2] + y[n - 3]) / (2.0 * dt);
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn sine_demo(times: Vec<f64>) -> Demonstration {
        let rows = times.iter().map(|&t| vec![(TAU * t).sin()]).collect();
        Demonstration::new(vec!["a".into()], times, rows).expect("valid demo")
    }

    #[test]
    fn rejects_bad_input_with_the_location() {
        let err = Demonstration::new(
            vec!["a".into(), "b".into()],
            vec![0.0, 0.1, 0.2, 0.3],
            vec![vec![0.0, 1.0], vec![0.0], vec![0.0, 1.0], vec![0.0, 1.0]],
        )
        .unwrap_err();
        assert_eq!(
            err,
            PolicyError::RaggedRow {
                row: 1,
                expected: 2,
                found: 1
            }
        );
        let err = Demonstration::new(
            vec!["a".into()],
            vec![0.0, 0.1, 0.1, 0.3],
            vec![vec![0.0]; 4],
        )
        .unwrap_err();
        assert!(matches!(err, PolicyError::NonIncreasingTime { row: 2, .. }));
        let err = Demonstration::new(
            vec!["a".into()],
            vec![0.0, 0.1, 0.2, 0.3],
            vec![vec![0.0], vec![0.0], vec![f64::NAN], vec![0.0]],
        )
        .unwrap_err();
        assert!(matches!(err, PolicyError::NonFinite { row: 2, .. }));
    }

    #[test]
    fn velocity_of_a_sine_is_accurate() {
        let times: Vec<f64> = (0..2001).map(|i| i as f64 * 1e-3).collect();
        let p = sine_demo(times)
            .preprocess(&PreprocessOptions::default())
            .expect("ok");
        assert!(!p.resampled);
        for (i, v) in p.velocities[0].iter().enumerate() {
            let t = i as f64 * 1e-3;
            assert!((v - TAU * (TAU * t).cos()).abs() < 1e-3, "sample {i}");
        }
    }

    #[test]
    fn irregular_timestamps_are_resampled() {
        // Jittered 1 kHz timestamps.
        let times: Vec<f64> = (0..2001)
            .map(|i| i as f64 * 1e-3 + if i % 2 == 1 { 2e-4 } else { 0.0 })
            .collect();
        let p = sine_demo(times)
            .preprocess(&PreprocessOptions {
                dt: Some(1e-3),
                smoothing: 0.0,
            })
            .expect("ok");
        assert!(p.resampled);
        for (i, y) in p.positions[0].iter().enumerate() {
            assert!((y - (TAU * i as f64 * 1e-3).sin()).abs() < 1e-4);
        }
    }

    #[test]
    fn smoothing_reduces_noise() {
        let mut state = 12345u64;
        let mut noise = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1
        };
        let times: Vec<f64> = (0..4001).map(|i| i as f64 * 1e-3).collect();
        let rows = times
            .iter()
            .map(|&t| vec![(TAU * t).sin() + noise()])
            .collect();
        let demo = Demonstration::new(vec!["a".into()], times, rows).expect("valid");
        let err = |opts: PreprocessOptions| {
            let p = demo.preprocess(&opts).expect("ok");
            p.positions[0]
                .iter()
                .enumerate()
                .map(|(i, y)| (y - (TAU * i as f64 * 1e-3).sin()).powi(2))
                .sum::<f64>()
        };
        let raw = err(PreprocessOptions::default());
        let smooth = err(PreprocessOptions {
            dt: None,
            smoothing: 0.01,
        });
        assert!(smooth < raw / 5.0, "{smooth} vs {raw}");
    }
}
