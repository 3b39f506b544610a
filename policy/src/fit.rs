//! Learning a pattern from a demonstration (paper section 2.4).
//!
//! The oscillator's phase along the demonstration is taken from the limit
//! cycle at the base frequency (`θ(t) = k0 (t − t0)`), so the pattern's
//! phase 0 is the demonstration's first sample and a rollout from phase 0
//! lines up with the demonstration in time. The regression target is eq 9,
//! `f_target = ẏ_demo − β (y_m − y_demo)`; the features are the normalised
//! kernels times `z̃ = [z, √E0]`.
//!
//! Three methods share those features:
//! * [`FitMethod::Batch`]: global least squares over all kernels at once,
//!   every DOF a right-hand side. The normal equations are accumulated in
//!   chunks with faer matrix products (memory stays bounded for millions of
//!   samples) and solved by Cholesky with a small relative ridge.
//! * [`FitMethod::Lwr`]: each kernel's local model fitted independently by
//!   weighted least squares, the batch limit of the paper's LWR.
//! * [`FitMethod::Rls`]: the incremental LWR of eq 10
//!   ([`IncrementalLwr`](crate::IncrementalLwr)), one pass over the data.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use nalgebra::{Matrix2, Vector2};

use crate::config::{DT_RANGE, PolicyConfig, TempoMode};
use crate::demo::{Demonstration, PreprocessOptions, Preprocessed};
use crate::error::{PolicyError, Result, check_positive, check_range};
use crate::frequency::{analyze_frequency, check_frequency_from};
use crate::kernels::{DEFAULT_KERNELS, DEFAULT_WIDTH, KernelBank, KernelEval};
use crate::oscillator::{OscillatorState, kernel_phase_from_cycle_phase};
use crate::pattern::{FORMAT_VERSION, Pattern};
use crate::policy::Policy;
use crate::report::{DofReport, FitMethod, FitReport};
use crate::rls::IncrementalLwr;

/// Rows per chunk when accumulating the normal equations.
const CHUNK: usize = 4096;

/// Fit settings; defaults are the paper's.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// Learning method (default batch).
    pub method: FitMethod,
    /// Base frequency, Hz; extracted from the data when `None` (default).
    pub frequency_hz: Option<f64>,
    /// Kernel count N (default 25).
    pub kernels: usize,
    /// Kernel width h, 1/rad². Default for batch: `DEFAULT_WIDTH · (N/25)²`
    /// (the paper's overlap between neighbours for any N). The per-kernel
    /// methods (LWR, RLS) fit each local model alone, so their bias grows
    /// with the kernel's width: their default is four times narrower in `h`
    /// (σ halved), which takes the Fig 2 task from 2.4 % to 0.4 % NRMSE.
    pub width: Option<f64>,
    /// Oscillator convergence rate μ (default 20).
    pub mu: f64,
    /// Transformation gain β, 1/s (default 3).
    pub beta: f64,
    /// Oscillator energy E0 (default 0.5).
    pub e0: f64,
    /// Baseline y_m: one value per DOF, or one for all; default the demo mean.
    pub midpoint: Option<Vec<f64>>,
    /// Relative ridge (Tikhonov) for the batch and LWR solves (default 1e-10).
    pub ridge: f64,
    /// Forgetting factor λ for RLS, in (0, 1] (default 0.9995).
    pub lambda: f64,
    /// Resampling and smoothing.
    pub preprocess: PreprocessOptions,
    /// Compute the per-DOF errors of the report (default true). They take
    /// a forcing evaluation per sample and a rollout over the whole
    /// demonstration, about as long as the regression itself.
    pub evaluate: bool,
    /// DOF names the frequency extraction uses (default `None`: all DOFs;
    /// the others are still scored in the report). Unknown names are an
    /// error naming the DOF, also when the frequency is given.
    pub frequency_from: Option<Vec<String>>,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            method: FitMethod::Batch,
            frequency_hz: None,
            kernels: DEFAULT_KERNELS,
            width: None,
            mu: 20.0,
            beta: 3.0,
            e0: 0.5,
            midpoint: None,
            ridge: 1e-10,
            lambda: 0.9995,
            preprocess: PreprocessOptions::default(),
            evaluate: true,
            frequency_from: None,
        }
    }
}

/// A fitted pattern and its report (also stored in `pattern.report`).
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    /// The pattern.
    pub pattern: Pattern,
    /// The fit report.
    pub report: FitReport,
}

/// Fits `demo` with `opts`.
pub fn fit(demo: &Demonstration, opts: &FitOptions) -> Result<Fitted> {
    fit_with_progress(demo, opts, &mut |_, _| true)
}

/// Like [`fit`], calling `progress(stage, fraction)` as work advances
/// (`fraction` in [0, 1] within a stage); returning `false` cancels with
/// [`PolicyError::Cancelled`].
pub fn fit_with_progress(
    demo: &Demonstration,
    opts: &FitOptions,
    progress: &mut dyn FnMut(&'static str, f64) -> bool,
) -> Result<Fitted> {
    if !progress("preprocess", 0.0) {
        return Err(PolicyError::Cancelled);
    }
    let pre = demo.preprocess(&opts.preprocess)?;
    fit_preprocessed(&pre, opts, progress)
}

/// Fits an already preprocessed demonstration.
pub fn fit_preprocessed(
    pre: &Preprocessed,
    opts: &FitOptions,
    progress: &mut dyn FnMut(&'static str, f64) -> bool,
) -> Result<Fitted> {
    check_positive("mu", opts.mu)?;
    check_positive("beta", opts.beta)?;
    check_positive("e0", opts.e0)?;
    check_range("ridge", opts.ridge, 0.0, 1.0)?;
    let n = pre.dof_names.len();
    let mut warnings = Vec::new();

    if !progress("frequency", 0.0) {
        return Err(PolicyError::Cancelled);
    }
    if let Some(from) = &opts.frequency_from {
        check_frequency_from(&pre.dof_names, from)?;
    }
    let (frequency_hz, periodicity, frequency_analysis) = match opts.frequency_hz {
        Some(f) => (check_positive("frequency", f)?, None, None),
        None => {
            let est = analyze_frequency(pre, opts.frequency_from.as_deref())?;
            if est.periodicity < 0.5 {
                warnings.push(format!(
                    "the data looks weakly periodic (autocorrelation {:.2} at one period)",
                    est.periodicity
                ));
            }
            if est.confidence < 0.3 {
                warnings.push(format!(
                    "the base frequency is uncertain: {}; give the frequency or choose the DOFs (frequency_from)",
                    est.summary()
                ));
            }
            (est.hz, Some(est.periodicity), Some(est))
        }
    };
    let periods = pre.duration() * frequency_hz;
    if periods < 1.0 {
        return Err(PolicyError::TooShort {
            reason: format!(
                "{:.3} s covers {periods:.2} periods of {frequency_hz:.4} Hz; at least one full period is needed",
                pre.duration()
            ),
        });
    }
    if periods < 2.0 {
        warnings.push(format!(
            "only {periods:.2} periods of data: two or more give a more reliable pattern"
        ));
    }

    let nk = opts.kernels;
    let width = match opts.width {
        Some(h) => h,
        None => {
            let local = if opts.method == FitMethod::Batch {
                1.0
            } else {
                4.0
            };
            local * DEFAULT_WIDTH * (nk as f64 / DEFAULT_KERNELS as f64).powi(2)
        }
    };
    let bank = KernelBank::uniform(nk, width)?;
    let midpoint = match &opts.midpoint {
        None => pre
            .positions
            .iter()
            .map(|c| c.iter().sum::<f64>() / c.len() as f64)
            .collect(),
        Some(m) if m.len() == 1 => vec![m[0]; n],
        Some(m) if m.len() == n => m.clone(),
        Some(m) => {
            return Err(PolicyError::DimensionMismatch {
                what: "midpoint values (one, or one per DOF)",
                expected: n,
                found: m.len(),
            });
        }
    };
    if let Some(&v) = midpoint.iter().find(|v| !v.is_finite()) {
        return Err(PolicyError::InvalidParameter {
            name: "midpoint",
            value: v,
            reason: "must be finite",
        });
    }

    let features = Features::new(pre, &bank, frequency_hz, opts.e0, opts.beta, &midpoint);
    let weights = match opts.method {
        FitMethod::Batch => fit_batch(&features, opts.ridge, progress)?,
        FitMethod::Lwr => fit_lwr(&features, opts.ridge, progress)?,
        FitMethod::Rls => fit_rls(&features, opts.lambda, progress)?,
    };

    let mut pattern = Pattern {
        format_version: FORMAT_VERSION,
        dof_names: pre.dof_names.clone(),
        units: Vec::new(),
        frequency_hz,
        e0: opts.e0,
        mu: opts.mu,
        beta: opts.beta,
        midpoint,
        kernels: bank.clone(),
        weights,
        initial_position: pre.positions.iter().map(|c| c[0]).collect(),
        initial_phase: 0.0,
        method: opts.method,
        report: None,
    };
    if !progress("report", 0.0) {
        return Err(PolicyError::Cancelled);
    }
    let dofs = if opts.evaluate {
        quality(&features, &pattern, pre)?
    } else {
        Vec::new()
    };
    for d in &dofs {
        if d.trajectory_nrmse > 0.05 || d.forcing_nrmse > 0.1 {
            warnings.push(format!(
                "DOF `{}` fits poorly (trajectory NRMSE {:.1} %, forcing NRMSE {:.1} %): smooth noisy recordings, add kernels for complex shapes, or give the frequency",
                d.name,
                100.0 * d.trajectory_nrmse,
                100.0 * d.forcing_nrmse
            ));
        }
    }
    let report = FitReport {
        method: opts.method,
        frequency_hz,
        frequency_extracted: opts.frequency_hz.is_none(),
        periodicity,
        periods,
        samples: pre.len(),
        dt: pre.dt,
        dofs,
        warnings,
        frequency_analysis,
    };
    pattern.report = Some(report.clone());
    pattern.validate()?;
    progress("done", 1.0);
    Ok(Fitted { pattern, report })
}

/// Regression inputs shared by the three methods.
struct Features<'a> {
    pre: &'a Preprocessed,
    bank: &'a KernelBank,
    eval: KernelEval,
    k0: f64,
    e0: f64,
    targets: Vec<Vec<f64>>,
}

impl<'a> Features<'a> {
    fn new(
        pre: &'a Preprocessed,
        bank: &'a KernelBank,
        frequency_hz: f64,
        e0: f64,
        beta: f64,
        midpoint: &[f64],
    ) -> Self {
        let targets = pre
            .positions
            .iter()
            .zip(&pre.velocities)
            .zip(midpoint)
            .map(|((y, yd), &ym)| {
                y.iter()
                    .zip(yd)
                    .map(|(&y, &yd)| yd - beta * (ym - y))
                    .collect()
            })
            .collect();
        Self {
            pre,
            bank,
            eval: KernelEval::new(bank),
            k0: std::f64::consts::TAU * frequency_hz,
            e0,
            targets,
        }
    }

    fn len(&self) -> usize {
        self.pre.len()
    }

    /// Kernel phase φ and `z` at sample `t` on the limit cycle.
    fn state(&self, t: usize) -> (f64, f64) {
        let theta = self.k0 * t as f64 * self.pre.dt;
        let s = OscillatorState::on_limit_cycle(theta, self.e0, self.k0);
        (wrap(kernel_phase_from_cycle_phase(theta)), s.z)
    }
}

fn wrap(x: f64) -> f64 {
    crate::kernels::wrap_pi(x)
}

fn fit_batch(
    f: &Features<'_>,
    ridge: f64,
    progress: &mut dyn FnMut(&'static str, f64) -> bool,
) -> Result<Vec<Vec<[f64; 2]>>> {
    let nk = f.bank.len();
    let n = f.targets.len();
    let cols = 2 * nk;
    let total = f.len();
    let sqrt_e0 = f.e0.sqrt();
    let mut gram = Mat::<f64>::zeros(cols, cols);
    let mut rhs = Mat::<f64>::zeros(cols, n);
    let mut psi = vec![0.0; nk];
    let mut active = vec![0usize; nk];
    let mut start = 0;
    while start < total {
        let rows = CHUNK.min(total - start);
        let mut x = Mat::<f64>::zeros(rows, cols);
        let mut y = Mat::<f64>::zeros(rows, n);
        for r in 0..rows {
            let t = start + r;
            let (phi, z) = f.state(t);
            let count = f.eval.normalized(phi, &mut psi, &mut active);
            for &i in &active[..count] {
                x[(r, 2 * i)] = psi[i] * z;
                x[(r, 2 * i + 1)] = psi[i] * sqrt_e0;
            }
            for j in 0..n {
                y[(r, j)] = f.targets[j][t];
            }
        }
        gram += x.transpose() * &x;
        rhs += x.transpose() * &y;
        start += rows;
        if !progress("regression", start as f64 / total as f64) {
            return Err(PolicyError::Cancelled);
        }
    }
    let mean_diag = (0..cols).map(|i| gram[(i, i)]).sum::<f64>() / cols as f64;
    let mut scale = ridge.max(1e-14);
    for _ in 0..6 {
        let mut g = gram.clone();
        for i in 0..cols {
            g[(i, i)] += scale * mean_diag;
        }
        if let Ok(llt) = g.llt(Side::Lower) {
            let w = llt.solve(&rhs);
            let ok = (0..cols).all(|r| (0..n).all(|c| w[(r, c)].is_finite()));
            if ok {
                return Ok((0..n)
                    .map(|j| {
                        (0..nk)
                            .map(|i| [w[(2 * i, j)], w[(2 * i + 1, j)]])
                            .collect()
                    })
                    .collect());
            }
        }
        scale *= 100.0;
    }
    Err(PolicyError::Singular {
        reason: "the normal equations are not positive definite even with a ridge of 1e-2".into(),
    })
}

fn fit_lwr(
    f: &Features<'_>,
    ridge: f64,
    progress: &mut dyn FnMut(&'static str, f64) -> bool,
) -> Result<Vec<Vec<[f64; 2]>>> {
    let nk = f.bank.len();
    let n = f.targets.len();
    let total = f.len();
    let sqrt_e0 = f.e0.sqrt();
    let mut a = vec![Matrix2::<f64>::zeros(); nk];
    let mut b = vec![Vector2::<f64>::zeros(); nk * n];
    let mut psi = vec![0.0; nk];
    for t in 0..total {
        let (phi, z) = f.state(t);
        f.bank.raw(phi, &mut psi);
        let x = Vector2::new(z, sqrt_e0);
        let xx = x * x.transpose();
        for i in 0..nk {
            let p = psi[i];
            if p < 1e-12 {
                continue;
            }
            a[i] += xx * p;
            for j in 0..n {
                b[i * n + j] += x * (p * f.targets[j][t]);
            }
        }
        if t % CHUNK == CHUNK - 1 && !progress("regression", t as f64 / total as f64) {
            return Err(PolicyError::Cancelled);
        }
    }
    // Locally, z and √E0 are nearly collinear where cos θ is flat; the
    // relative ridge (at least 1e-8 of the trace) keeps each 2×2 solvable.
    let mut w = vec![vec![[0.0; 2]; nk]; n];
    for i in 0..nk {
        let reg = ridge.max(1e-8) * a[i].trace();
        let m = a[i] + Matrix2::identity() * reg.max(1e-300);
        let inv = m.try_inverse().ok_or_else(|| PolicyError::Singular {
            reason: format!("kernel {i} sees no data"),
        })?;
        for (j, wj) in w.iter_mut().enumerate() {
            let sol = inv * b[i * n + j];
            wj[i] = [sol[0], sol[1]];
        }
    }
    Ok(w)
}

fn fit_rls(
    f: &Features<'_>,
    lambda: f64,
    progress: &mut dyn FnMut(&'static str, f64) -> bool,
) -> Result<Vec<Vec<[f64; 2]>>> {
    let n = f.targets.len();
    let mut learner = IncrementalLwr::new(f.bank.clone(), n, lambda)?;
    let sqrt_e0 = f.e0.sqrt();
    let mut targets = vec![0.0; n];
    let total = f.len();
    for t in 0..total {
        let (phi, z) = f.state(t);
        for (j, v) in targets.iter_mut().enumerate() {
            *v = f.targets[j][t];
        }
        learner.update(phi, z, sqrt_e0, &targets);
        if t % CHUNK == CHUNK - 1 && !progress("regression", t as f64 / total as f64) {
            return Err(PolicyError::Cancelled);
        }
    }
    Ok(learner.weights())
}

/// Forcing and trajectory errors of `pattern` on the demonstration.
fn quality(f: &Features<'_>, pattern: &Pattern, pre: &Preprocessed) -> Result<Vec<DofReport>> {
    let n = pattern.dofs();
    let nk = pattern.kernels.len();
    let sqrt_e0 = f.e0.sqrt();
    let mut psi = vec![0.0; nk];
    let mut active = vec![0usize; nk];
    let mut forcing_sq = vec![0.0; n];
    for t in 0..f.len() {
        let (phi, z) = f.state(t);
        let count = f.eval.normalized(phi, &mut psi, &mut active);
        for ((sq, w), target) in forcing_sq.iter_mut().zip(&pattern.weights).zip(&f.targets) {
            let v: f64 = active[..count]
                .iter()
                .map(|&i| psi[i] * (w[i][0] * z + w[i][1] * sqrt_e0))
                .sum();
            *sq += (v - target[t]).powi(2);
        }
    }

    // Trajectory: roll out from the demo's first sample on a tick that
    // divides (or is a multiple of) the sample step.
    let (tick, stride_up, stride_down) = rollout_tick(pre.dt, pattern.k0());
    let config = PolicyConfig {
        dt: tick,
        tempo: TempoMode::ShapePreserving,
        ..PolicyConfig::default()
    };
    let mut policy = Policy::new(pattern, &config)?;
    let mut traj_sq = vec![0.0; n];
    let mut compared = 0usize;
    let mut sample = 0usize;
    while sample < pre.len() {
        for (j, sq) in traj_sq.iter_mut().enumerate() {
            *sq += (policy.position()[j] - pre.positions[j][sample]).powi(2);
        }
        compared += 1;
        for _ in 0..stride_up {
            policy.step();
        }
        sample += stride_down;
    }

    Ok((0..n)
        .map(|j| DofReport {
            name: pattern.dof_names[j].clone(),
            forcing_nrmse: nrmse(forcing_sq[j] / f.len() as f64, &f.targets[j]),
            trajectory_nrmse: nrmse(traj_sq[j] / compared as f64, &pre.positions[j]),
        })
        .collect())
}

/// Picks a rollout tick for comparing against samples `dt` apart:
/// returns `(tick, ticks per comparison, samples per comparison)`.
fn rollout_tick(dt: f64, k0: f64) -> (f64, usize, usize) {
    let max_tick = DT_RANGE.1.min(std::f64::consts::TAU / 10.0 / k0);
    if dt < DT_RANGE.0 {
        let m = (DT_RANGE.0 / dt).ceil() as usize;
        (dt * m as f64, 1, m)
    } else {
        let m = (dt / max_tick).ceil().max(1.0) as usize;
        (dt / m as f64, m, 1)
    }
}

/// RMSE over the range of `reference` (plain RMSE for a constant reference).
fn nrmse(mse: f64, reference: &[f64]) -> f64 {
    let (lo, hi) = reference
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let range = hi - lo;
    let rmse = mse.sqrt();
    if range > 1e-12 { rmse / range } else { rmse }
}
