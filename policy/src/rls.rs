//! Incremental locally weighted regression (paper eq 10).
//!
//! Each kernel `i` keeps its own recursive least-squares estimate of the
//! local model `f ≈ w_iᵀ z̃` with forgetting factor `λ`, learned
//! independently of every other kernel. The inverse covariance `P_i` depends
//! only on `z̃` and `Ψ_i`, so one `P_i` serves all DOFs.
//!
//! Eq 10 as printed updates `w_i += P_i z̃ e_i` without the kernel's weight;
//! then every kernel would move by the full error of every sample, however
//! far. The receptive-field weighted regression the paper cites scales the
//! update by `Ψ_i`, and so does this implementation:
//! `w_i += Ψ_i P_i^{t+1} z̃ e_i`. Kernels with `Ψ_i` below 1e-4 are not
//! updated (nor forgotten) for that sample.

use nalgebra::{Matrix2, Vector2};

use crate::error::{Result, check_range};
use crate::kernels::KernelBank;

/// Kernels whose raw activation is below this skip the update.
pub(crate) const ACTIVE: f64 = 1e-4;

/// Initial `P_i = P0 · I` (a weak prior: the first samples dominate).
const P0: f64 = 1e4;

/// Online learner for all DOFs of one pattern. Updates are allocation-free.
#[derive(Debug, Clone)]
pub struct IncrementalLwr {
    bank: KernelBank,
    n: usize,
    lambda: f64,
    p: Vec<Matrix2<f64>>,
    /// Weights, kernel-major: `w[i * n + j]`.
    w: Vec<Vector2<f64>>,
    psi: Vec<f64>,
    updates: u64,
}

impl IncrementalLwr {
    /// A learner for `dofs` DOFs over `bank`, forgetting factor `lambda` in (0, 1].
    pub fn new(bank: KernelBank, dofs: usize, lambda: f64) -> Result<Self> {
        bank.validate()?;
        check_range("lambda", lambda, 0.0, 1.0)?;
        if lambda == 0.0 {
            return Err(crate::PolicyError::InvalidParameter {
                name: "lambda",
                value: lambda,
                reason: "must lie in (0, 1]",
            });
        }
        let nk = bank.len();
        Ok(Self {
            n: dofs,
            lambda,
            p: vec![Matrix2::identity() * P0; nk],
            w: vec![Vector2::zeros(); nk * dofs],
            psi: vec![0.0; nk],
            bank,
            updates: 0,
        })
    }

    /// Learns one sample: kernel phase `phi`, driving signal `z̃ = [z, √E0]`
    /// and the target forcing of every DOF (eq 9).
    pub fn update(&mut self, phi: f64, z: f64, sqrt_e0: f64, targets: &[f64]) {
        debug_assert_eq!(targets.len(), self.n);
        let x = Vector2::new(z, sqrt_e0);
        self.bank.raw(phi, &mut self.psi);
        let n = self.n;
        for i in 0..self.bank.len() {
            let psi = self.psi[i];
            if psi < ACTIVE {
                continue;
            }
            let p = self.p[i];
            let px = p * x;
            let denom = self.lambda / psi + x.dot(&px);
            let p_new = (p - px * px.transpose() / denom) / self.lambda;
            self.p[i] = p_new;
            let gain = p_new * x * psi;
            for (w, &f) in self.w[i * n..(i + 1) * n].iter_mut().zip(targets) {
                let e = f - w.dot(&x);
                *w += gain * e;
            }
        }
        self.updates += 1;
    }

    /// Samples learned so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Weights as stored in a [`Pattern`](crate::Pattern): `[dof][kernel]`.
    pub fn weights(&self) -> Vec<Vec<[f64; 2]>> {
        (0..self.n)
            .map(|j| {
                (0..self.bank.len())
                    .map(|i| {
                        let w = self.w[i * self.n + j];
                        [w[0], w[1]]
                    })
                    .collect()
            })
            .collect()
    }
}
