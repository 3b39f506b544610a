//! The learned forcing term of every DOF (paper eq 4),
//! `f_j = Σ_i Ψ_i (w_z,ij z + w_b,ij √E0) / Σ_i Ψ_i`, evaluated at an
//! oscillator state.
//!
//! The policy's playback (time-scaling coupling) evaluates it from a
//! table built at construction ([`table`]): `f_j = z·A_j(φ) + √E0·B_j(φ)`
//! with `A_j`, `B_j` piecewise polynomials in the kernel phase, within
//! 1e-13 of the weight scale of the kernel sum (derived and tested
//! there). Banks too narrow for a table of sane size, and the exact
//! forcing of [`PhaseCoupling::Paper`](crate::PhaseCoupling::Paper), sum
//! the kernels as follows.
//!
//! On the usual uniform kernel grid the kernels are listed once by the
//! recurrence of [`KernelEval::visit`], then each block of DOFs sums over
//! them in registers. Each DOF sums its kernels in visit order with plain
//! IEEE operations (no fused multiply-add), so the result is the same bit
//! for bit on SSE2 or AVX2 lanes whatever the block width; an AVX2 build of
//! the same loop is selected at run time when the CPU has it. The
//! playback lists the kernels by the branch-free fixed-count visit
//! ([`KernelEval::visit_fixed`], the same kernels and order as the loop),
//! and for one block of DOFs (1–4) evaluates a tick's middle and end in
//! one interleaved pass that sums inside the visit ([`Forcing::eval_pair`]).
//! Other banks take the general path over [`KernelEval::normalized`].

use crate::kernels::{FIXED_CAP, KernelEval};
use crate::oscillator::OscillatorState;
use crate::pattern::Pattern;

mod table;

use table::Table;

/// Lanes a weight row is padded to: the DOF loop then runs only blocks of
/// 16 and 4 (four-wide vectors on AVX2), never single DOFs.
const LANES: usize = 4;

/// A pattern's weights laid out for evaluation, with scratch sized once.
#[derive(Debug, Clone)]
pub(crate) struct Forcing {
    bank: KernelEval,
    /// DOF count rounded up to a multiple of [`LANES`]; weight rows and
    /// outputs are padded with zeros to it.
    stride: usize,
    /// `w_z` weights, kernel-major: `wz[i * stride + j]`.
    wz: Vec<f64>,
    /// Bias weights, kernel-major.
    wb: Vec<f64>,
    psi: Vec<f64>,
    active: Vec<usize>,
    visited: Visited,
    /// The CPU has AVX2 (detected once; selects the wide loop).
    avx2: bool,
    /// Kernels with the library `exp` (the bits as before 2026-12-21):
    /// see [`Forcing::new`].
    exact: bool,
    /// The forcing tabulated in the phase ([`table`]), when the bank
    /// allows a table of sane size and the forcing is not `exact`; then
    /// every evaluation takes it instead of the kernel sum.
    table: Option<Table>,
}

impl Forcing {
    /// Lays out a validated pattern's weights and, unless `exact`, builds
    /// its table ([`table`]: ~0.3 ms at 1 DOF and ~0.5 ms at 30 for the
    /// default bank in a release build, ~5 ms for a bank off the uniform
    /// grid; `None` for banks too narrow for one, which keep the kernel
    /// sum). Not for the real-time path: the policy builds it once, at
    /// construction. Nothing changes the weights afterwards (they are set
    /// here only; a new pattern means a new policy), so the table stays
    /// valid for the policy's life.
    ///
    /// With `exact`, the kernel recurrence uses the library `exp`, which
    /// keeps the forcing bit-identical to the one before the branch-free
    /// exponential (2026-12-21), and there is no table; the policy asks
    /// for it under [`PhaseCoupling::Paper`](crate::PhaseCoupling::Paper),
    /// whose perturbed dynamics amplify an ulp (see `Policy::exact_forcing`).
    pub(crate) fn new(pattern: &Pattern, exact: bool) -> Self {
        let n = pattern.dofs();
        let nk = pattern.kernels.len();
        let stride = n.div_ceil(LANES) * LANES;
        let mut wz = vec![0.0; nk * stride];
        let mut wb = vec![0.0; nk * stride];
        for (j, w) in pattern.weights.iter().enumerate() {
            for (i, pair) in w.iter().enumerate() {
                wz[i * stride + j] = pair[0];
                wb[i * stride + j] = pair[1];
            }
        }
        let table = if exact {
            None
        } else {
            Table::build(&pattern.kernels, &wz, &wb, stride)
        };
        Self {
            bank: KernelEval::new(&pattern.kernels),
            stride,
            wz,
            wb,
            psi: vec![0.0; nk],
            active: vec![0; nk],
            visited: Visited::new(nk),
            avx2: has_avx2(),
            exact,
            table,
        }
    }

    /// Length of an output buffer: the DOF count padded to a multiple of 4.
    pub(crate) fn stride(&self) -> usize {
        self.stride
    }

    /// Forcing `f_j` of every DOF at oscillator state `s` with frequency
    /// `k` (rad/s) and energy `e0` into `out` (length [`stride`](Self::stride);
    /// the padding gets zeros). Allocation-free.
    #[inline]
    pub(crate) fn eval(&mut self, s: OscillatorState, k: f64, e0: f64, out: &mut [f64]) {
        self.eval_at(s.kernel_phase(k), s.z, e0.sqrt(), out);
    }

    /// [`eval`](Self::eval) at a state whose kernel phase `φ` (rad) the
    /// caller already has (the tick tracks it, see
    /// [`crate::policy`]), its `z` (1/s) and `√E0`.
    #[inline]
    pub(crate) fn eval_at(&mut self, phi: f64, z: f64, sqrt_e0: f64, out: &mut [f64]) {
        debug_assert_eq!(out.len(), self.stride);
        if let Some(table) = &self.table {
            #[cfg(target_arch = "x86_64")]
            if self.avx2 {
                // SAFETY: `avx2` is true only when the CPU reported AVX2 at
                // construction (`is_x86_feature_detected!`).
                #[allow(unsafe_code)]
                unsafe {
                    table_avx2(table, phi, z, sqrt_e0, out)
                };
                return;
            }
            table.eval::<16>(phi, z, sqrt_e0, out);
            return;
        }
        if !self.bank.is_uniform() {
            out.fill(0.0);
            let n = self.stride;
            let count = self.bank.normalized(phi, &mut self.psi, &mut self.active);
            for &i in &self.active[..count] {
                let (a, b) = (&self.wz[i * n..(i + 1) * n], &self.wb[i * n..(i + 1) * n]);
                axpy2(out, a, b, self.psi[i] * z, self.psi[i] * sqrt_e0);
            }
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is true only when the CPU reported AVX2 at
            // construction (`is_x86_feature_detected!`).
            #[allow(unsafe_code)]
            unsafe {
                let wide: unsafe fn(_, _, _, _, _, _, _, _) = if self.exact {
                    forcing_avx2::<true>
                } else {
                    forcing_avx2::<false>
                };
                wide(
                    &self.bank,
                    &self.wz,
                    &self.wb,
                    phi,
                    z,
                    sqrt_e0,
                    &mut self.visited,
                    out,
                )
            };
            return;
        }
        let uniform = if self.exact {
            forcing_uniform::<true, 16>
        } else {
            forcing_uniform::<false, 16>
        };
        uniform(
            &self.bank,
            &self.wz,
            &self.wb,
            phi,
            z,
            sqrt_e0,
            &mut self.visited,
            out,
        );
    }

    /// [`eval_at`](Self::eval_at) at two states, `(φ, z)` each, into
    /// `out_a` and `out_b`: the same bits as two calls. With a table and
    /// more than one block of DOFs, one pass when both fall in one
    /// interval ([`Table::eval_pair`]); without a table, one block of DOFs
    /// on a grid the fixed visit serves evaluates both at once
    /// (`forcing_pair`: their chains of dependent operations overlap);
    /// otherwise two calls.
    #[inline]
    pub(crate) fn eval_pair(
        &mut self,
        a: (f64, f64),
        b: (f64, f64),
        sqrt_e0: f64,
        out_a: &mut [f64],
        out_b: &mut [f64],
    ) {
        debug_assert_eq!(out_a.len(), self.stride);
        debug_assert_eq!(out_b.len(), self.stride);
        // (A table at one block of DOFs: two evaluations, which measured
        // ~4 ns a tick faster at 1 DOF than the pair.)
        if let Some(table) = self.table.as_ref().filter(|_| self.stride > LANES) {
            #[cfg(target_arch = "x86_64")]
            if self.avx2 {
                // SAFETY: `avx2` is true only when the CPU reported AVX2 at
                // construction (`is_x86_feature_detected!`).
                #[allow(unsafe_code)]
                unsafe {
                    table_pair_avx2(table, [a, b], sqrt_e0, [out_a, out_b])
                };
                return;
            }
            table.eval_pair::<16>([a, b], sqrt_e0, [out_a, out_b]);
            return;
        }
        // (Only for one block of DOFs: wider ones list the kernels and
        // sum them throughput-bound, and the pair measured 2–3 % slower
        // at 30 DOF than two evaluations.)
        if self.table.is_none() && self.stride == LANES && self.bank.is_uniform() && !self.exact {
            #[cfg(target_arch = "x86_64")]
            if self.avx2 {
                // SAFETY: `avx2` is true only when the CPU reported AVX2
                // at construction (`is_x86_feature_detected!`).
                #[allow(unsafe_code)]
                let done = unsafe {
                    pair_avx2(
                        &self.bank,
                        &self.wz,
                        &self.wb,
                        [a, b],
                        sqrt_e0,
                        &mut self.visited,
                        [out_a, out_b],
                    )
                };
                if done {
                    return;
                }
                self.eval_at(a.0, a.1, sqrt_e0, out_a);
                self.eval_at(b.0, b.1, sqrt_e0, out_b);
                return;
            }
            if forcing_pair::<16>(
                &self.bank,
                &self.wz,
                &self.wb,
                [a, b],
                sqrt_e0,
                &mut self.visited,
                [&mut *out_a, &mut *out_b],
            ) {
                return;
            }
        }
        self.eval_at(a.0, a.1, sqrt_e0, out_a);
        self.eval_at(b.0, b.1, sqrt_e0, out_b);
    }
}

/// True when the CPU supports AVX2.
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `out += a·x + b·y`, elementwise (the general, non-uniform bank path).
#[inline(always)]
fn axpy2(out: &mut [f64], x: &[f64], y: &[f64], a: f64, b: f64) {
    for ((o, &xv), &yv) in out.iter_mut().zip(x).zip(y) {
        *o += a * xv + b * yv;
    }
}

/// Scratch for one forcing evaluation: the kernels visited (an index may
/// appear twice, once per image) with their `Ψ·z` and `Ψ·√E0`.
#[derive(Debug, Clone)]
struct Visited {
    index: Vec<usize>,
    pz: Vec<f64>,
    pb: Vec<f64>,
    /// The same for [`KernelEval::visit_fixed_n`] (one per phase of a
    /// pair), in arrays of its fixed capacity (its writes need no bounds
    /// check).
    fixed: [FixedVisited; 2],
}

#[derive(Debug, Clone)]
struct FixedVisited {
    index: [usize; FIXED_CAP],
    pz: [f64; FIXED_CAP],
    pb: [f64; FIXED_CAP],
}

impl Visited {
    fn new(kernels: usize) -> Self {
        let cap = 2 * kernels + 1;
        Self {
            index: vec![0; cap],
            pz: vec![0.0; cap],
            pb: vec![0.0; cap],
            fixed: [(); 2].map(|_| FixedVisited {
                index: [0; FIXED_CAP],
                pz: [0.0; FIXED_CAP],
                pb: [0.0; FIXED_CAP],
            }),
        }
    }
}

/// Forcing of every DOF for a uniform kernel grid: the kernels are listed
/// first, then each block of DOFs accumulates over them in registers.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forcing_uniform<const LIBRARY_EXP: bool, const WIDE: usize>(
    bank: &KernelEval,
    wz: &[f64],
    wb: &[f64],
    phi: f64,
    z: f64,
    sqrt_e0: f64,
    visited: &mut Visited,
    out: &mut [f64],
) {
    let n = out.len();
    let mut count = 0usize;
    // The playback's kernels by the branch-free visit where it serves the
    // grid (the same kernels, values, order and sum: the same bits).
    let fixed = if LIBRARY_EXP {
        None
    } else {
        let v = &mut visited.fixed[0];
        bank.visit_fixed(phi, |i, psi, live| {
            // Every candidate is written, the position advances only
            // for the live ones (`count ≤ FIXED_CAP` by construction;
            // the `min` lets the compiler drop the bounds checks).
            let c = count.min(FIXED_CAP - 1);
            v.index[c] = i * n;
            v.pz[c] = psi * z;
            v.pb[c] = psi * sqrt_e0;
            count = c + usize::from(live);
        })
    };
    let (sum, index, pz, pb) = match fixed {
        Some(sum) => {
            let v = &visited.fixed[0];
            (sum, &v.index[..count], &v.pz[..count], &v.pb[..count])
        }
        None => {
            let sum = bank.visit_with::<LIBRARY_EXP, _>(phi, visited, |v, i, psi| {
                v.index[count] = i * n;
                v.pz[count] = psi * z;
                v.pb[count] = psi * sqrt_e0;
                count += 1;
            });
            let v = &*visited;
            (sum, &v.index[..count], &v.pz[..count], &v.pb[..count])
        }
    };
    accumulate::<WIDE>(index, pz, pb, wz, wb, 1.0 / sum, out);
}

/// `out = inv · Σ_e (pz_e · wz[e] + pb_e · wb[e])` over the listed kernels,
/// DOF by DOF. Blocks of `WIDE` DOFs (32 with AVX2: eight independent
/// 4-wide accumulators, which amortise the per-kernel loads, bounds
/// checks and loop overhead over twice the lanes; 16 with SSE2, whose 16
/// registers hold eight 2-wide accumulators), then 16, then blocks of 4
/// (`n` is a multiple of 4). The sum over kernels is a dependency chain
/// per accumulator; every DOF sums its kernels in the same order whatever
/// its block, so the block widths do not change any bit.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn accumulate<const WIDE: usize>(
    index: &[usize],
    pz: &[f64],
    pb: &[f64],
    wz: &[f64],
    wb: &[f64],
    inv: f64,
    out: &mut [f64],
) {
    let n = out.len();
    let mut j = 0;
    while WIDE > 16 && j + WIDE <= n {
        accumulate_block::<WIDE>(index, pz, pb, wz, wb, j, inv, out);
        j += WIDE;
    }
    while j + 16 <= n {
        accumulate_block::<16>(index, pz, pb, wz, wb, j, inv, out);
        j += 16;
    }
    while j + 4 <= n {
        accumulate_block::<4>(index, pz, pb, wz, wb, j, inv, out);
        j += 4;
    }
    while j < n {
        accumulate_block::<1>(index, pz, pb, wz, wb, j, inv, out);
        j += 1;
    }
}

/// The playback's forcing at two states at once (a tick's middle and
/// end): `[(φ, z); 2]` into `outs`, each as [`forcing_uniform`] would give
/// it, bit for bit, with the two kernel visits interleaved
/// ([`KernelEval::visit_fixed_n`]) so that their dependency chains
/// overlap. At most [`LANES`] DOFs (one block) sum inside the visit,
/// without listing the kernels first: a candidate below the floor adds
/// `0·w` (a signed zero: no change to a non-zero sum), so every DOF sums
/// the same terms in the same order as the listed path. False (nothing
/// written) when the fixed visit does not serve the grid.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forcing_pair<const WIDE: usize>(
    bank: &KernelEval,
    wz: &[f64],
    wb: &[f64],
    states: [(f64, f64); 2],
    sqrt_e0: f64,
    visited: &mut Visited,
    outs: [&mut [f64]; 2],
) -> bool {
    let n = outs[0].len();
    let phis = states.map(|s| s.0);
    let zs = states.map(|s| s.1);
    if n == LANES {
        let (rows_z, rows_b) = (wz.as_chunks::<LANES>().0, wb.as_chunks::<LANES>().0);
        let mut acc = [[0.0f64; LANES]; 2];
        let sums = bank.visit_fixed_n(phis, |p, i, psi, live| {
            let psi = if live { psi } else { 0.0 };
            let (a, b) = (psi * zs[p & 1], psi * sqrt_e0);
            if let (Some(x), Some(y)) = (rows_z.get(i), rows_b.get(i)) {
                for l in 0..LANES {
                    acc[p & 1][l] += a * x[l] + b * y[l];
                }
            }
        });
        let Some(sums) = sums else {
            return false;
        };
        for ((out, acc), sum) in outs.into_iter().zip(acc).zip(sums) {
            let inv = 1.0 / sum;
            for (o, v) in out.iter_mut().zip(acc) {
                *o = v * inv;
            }
        }
        return true;
    }
    let mut count = [0usize; 2];
    let lists = &mut visited.fixed;
    let Some(sums) = bank.visit_fixed_n(phis, |p, i, psi, live| {
        let v = &mut lists[p & 1];
        // (`count ≤ FIXED_CAP` by construction; the `min` lets the
        // compiler drop the bounds checks.)
        let c = count[p & 1].min(FIXED_CAP - 1);
        v.index[c] = i * n;
        v.pz[c] = psi * zs[p & 1];
        v.pb[c] = psi * sqrt_e0;
        count[p & 1] = c + usize::from(live);
    }) else {
        return false;
    };
    for (p, out) in outs.into_iter().enumerate() {
        let v = &visited.fixed[p];
        let c = count[p];
        accumulate::<WIDE>(
            &v.index[..c],
            &v.pz[..c],
            &v.pb[..c],
            wz,
            wb,
            1.0 / sums[p],
            out,
        );
    }
    true
}

/// `out[j..j+B] = inv · Σ_e (pz_e · wz[e][j..] + pb_e · wb[e][j..])`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn accumulate_block<const B: usize>(
    index: &[usize],
    pz: &[f64],
    pb: &[f64],
    wz: &[f64],
    wb: &[f64],
    j: usize,
    inv: f64,
    out: &mut [f64],
) {
    let mut acc = [0.0f64; B];
    for ((&base, &a), &b) in index.iter().zip(pz).zip(pb) {
        let start = base + j;
        let (Some(x), Some(y)) = (wz.get(start..start + B), wb.get(start..start + B)) else {
            continue;
        };
        for l in 0..B {
            acc[l] += a * x[l] + b * y[l];
        }
    }
    for (o, v) in out[j..j + B].iter_mut().zip(acc) {
        *o = v * inv;
    }
}

/// [`forcing_uniform`] compiled for AVX2 (4-wide lanes, blocks of 32
/// DOFs; the same bits as the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn forcing_avx2<const LIBRARY_EXP: bool>(
    bank: &KernelEval,
    wz: &[f64],
    wb: &[f64],
    phi: f64,
    z: f64,
    sqrt_e0: f64,
    visited: &mut Visited,
    out: &mut [f64],
) {
    forcing_uniform::<LIBRARY_EXP, 32>(bank, wz, wb, phi, z, sqrt_e0, visited, out);
}

/// [`Table::eval`] compiled for AVX2 (4-wide lanes, blocks of 32 DOFs;
/// the same bits as the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn table_avx2(table: &Table, phi: f64, z: f64, sqrt_e0: f64, out: &mut [f64]) {
    table.eval::<32>(phi, z, sqrt_e0, out);
}

/// [`Table::eval_pair`] compiled for AVX2 (4-wide lanes; the same bits as
/// the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn table_pair_avx2(table: &Table, states: [(f64, f64); 2], sqrt_e0: f64, outs: [&mut [f64]; 2]) {
    table.eval_pair::<32>(states, sqrt_e0, outs);
}

/// [`forcing_pair`] compiled for AVX2 (4-wide lanes, blocks of 32 DOFs;
/// the same bits as the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn pair_avx2(
    bank: &KernelEval,
    wz: &[f64],
    wb: &[f64],
    states: [(f64, f64); 2],
    sqrt_e0: f64,
    visited: &mut Visited,
    outs: [&mut [f64]; 2],
) -> bool {
    forcing_pair::<32>(bank, wz, wb, states, sqrt_e0, visited, outs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 25-kernel bank and 30 DOFs of arbitrary weights, kernel-major.
    fn setup() -> (KernelEval, usize, Vec<f64>, Vec<f64>) {
        let bank =
            KernelEval::new(&crate::KernelBank::uniform(25, crate::DEFAULT_WIDTH).expect("bank"));
        let n = 32;
        let wz: Vec<f64> = (0..25 * n)
            .map(|i| ((i * 37) % 101) as f64 / 7.0 - 5.0)
            .collect();
        let wb: Vec<f64> = (0..25 * n)
            .map(|i| ((i * 53) % 97) as f64 / 11.0 - 4.0)
            .collect();
        (bank, n, wz, wb)
    }

    #[test]
    fn avx2_and_portable_paths_agree_bit_for_bit() {
        if !has_avx2() {
            // Without AVX2 the comparison would set a path against itself.
            println!("skipped: no AVX2 on this host");
            return;
        }
        let (bank, n, wz, wb) = setup();
        let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
        let (mut c, mut d) = (vec![0.0; n], vec![0.0; n]);
        let mut v = Visited::new(25);
        for step in 0..500 {
            let phi = -3.2 + step as f64 * 0.013;
            forcing_uniform::<false, 16>(&bank, &wz, &wb, phi, 0.7, 0.9, &mut v, &mut a);
            forcing_uniform::<true, 16>(&bank, &wz, &wb, phi, 0.7, 0.9, &mut v, &mut c);
            #[allow(unsafe_code)]
            // SAFETY: AVX2 was detected above.
            unsafe {
                forcing_avx2::<false>(&bank, &wz, &wb, phi, 0.7, 0.9, &mut v, &mut b);
                forcing_avx2::<true>(&bank, &wz, &wb, phi, 0.7, 0.9, &mut v, &mut d);
            };
            for (x, y) in a.iter().zip(&b).chain(c.iter().zip(&d)) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
        }
    }

    /// `eval_pair` gives the bits of two `eval_at` calls, at 1 DOF (the
    /// fused pair, AVX2 or portable) and 30 (two evaluations).
    #[test]
    fn a_pair_evaluation_is_two_evaluations_bit_for_bit() {
        let forcing = |dofs: usize| {
            let stride = dofs.div_ceil(LANES) * LANES;
            let mut wz = vec![0.0; 25 * stride];
            let mut wb = vec![0.0; 25 * stride];
            for i in 0..25 {
                for j in 0..dofs {
                    wz[i * stride + j] = ((i * 37 + j * 11) % 101) as f64 / 7.0 - 5.0;
                    wb[i * stride + j] = ((i * 53 + j) % 97) as f64 / 11.0 - 4.0;
                }
            }
            Forcing {
                bank: KernelEval::new(
                    &crate::KernelBank::uniform(25, crate::DEFAULT_WIDTH).expect("bank"),
                ),
                stride,
                wz,
                wb,
                psi: vec![0.0; 25],
                active: vec![0; 25],
                visited: Visited::new(25),
                avx2: false,
                exact: false,
                table: None,
            }
        };
        for dofs in [1, 30] {
            for avx2 in [false, true] {
                if avx2 && !has_avx2() {
                    continue;
                }
                let mut f = forcing(dofs);
                f.avx2 = avx2;
                let n = f.stride();
                let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
                let (mut c, mut d) = (vec![0.0; n], vec![0.0; n]);
                for step in 0..2000 {
                    let phi = -3.3 + step as f64 * 0.0033;
                    let (pa, pb) = ((phi, 0.7), (phi + 0.003, -0.4));
                    f.eval_pair(pa, pb, 0.9, &mut a, &mut b);
                    f.eval_at(pa.0, pa.1, 0.9, &mut c);
                    f.eval_at(pb.0, pb.1, 0.9, &mut d);
                    for (x, y) in a.iter().zip(&c).chain(b.iter().zip(&d)) {
                        assert_eq!(x.to_bits(), y.to_bits(), "{dofs} DOF, avx2 {avx2}");
                    }
                }
            }
        }
    }

    /// The policy's forcing takes the table on the default bank, and the
    /// table's values are the kernel sum's to its bound; the exact forcing
    /// (`PhaseCoupling::Paper`) and a bank too narrow for a table keep
    /// the kernel sum.
    #[test]
    fn the_playback_takes_the_table_where_one_serves() {
        let pattern = |dofs: usize, bank: crate::KernelBank| crate::Pattern {
            format_version: crate::FORMAT_VERSION,
            dof_names: (0..dofs).map(|j| format!("j{j}")).collect(),
            units: Vec::new(),
            frequency_hz: 1.0,
            e0: 0.5,
            mu: 20.0,
            beta: 3.0,
            midpoint: vec![0.0; dofs],
            weights: (0..dofs)
                .map(|j| {
                    (0..bank.len())
                        .map(|i| {
                            let w = ((i * 37 + j * 11) % 101) as f64 / 7.0 - 5.0;
                            [w, 0.5 * w - 1.0]
                        })
                        .collect()
                })
                .collect(),
            kernels: bank,
            initial_position: vec![0.0; dofs],
            initial_phase: 0.0,
            method: crate::FitMethod::Batch,
            report: None,
        };
        let default = || crate::KernelBank::uniform(25, crate::DEFAULT_WIDTH).expect("bank");
        for dofs in [1, 30] {
            let p = pattern(dofs, default());
            p.validate().expect("valid pattern");
            let mut table = Forcing::new(&p, false);
            assert!(table.table.is_some(), "{dofs} DOF");
            let mut sum = Forcing::new(&p, false);
            sum.table = None;
            assert!(Forcing::new(&p, true).table.is_none());
            let n = table.stride();
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            for step in 0..3000 {
                let phi = -3.3 + step as f64 * 0.0022;
                table.eval_at(phi, 0.7, 0.9, &mut a);
                sum.eval_at(phi, 0.7, 0.9, &mut b);
                // (Weights ≤ 10 here: the bound is 1e-13·(0.7·10 + 0.9·6).)
                for (x, y) in a.iter().zip(&b) {
                    assert!((x - y).abs() < 1.3e-12, "{x} vs {y}");
                }
            }
        }
        let mut narrow = default();
        narrow.widths[5] *= 50.0;
        assert!(Forcing::new(&pattern(1, narrow), false).table.is_none());
    }

    #[test]
    fn the_recurrence_path_agrees_with_the_general_path_to_rounding() {
        let (bank, n, wz, wb) = setup();
        let mut a = vec![0.0; n];
        let mut c = vec![0.0; n];
        let mut v = Visited::new(25);
        let (mut psi, mut act) = (vec![0.0; 25], vec![0; 25]);
        for step in 0..500 {
            let phi = -3.2 + step as f64 * 0.013;
            forcing_uniform::<false, 16>(&bank, &wz, &wb, phi, 0.7, 0.9, &mut v, &mut a);
            c.fill(0.0);
            let count = bank.bank().normalized(phi, &mut psi, &mut act);
            for &i in &act[..count] {
                axpy2(
                    &mut c,
                    &wz[i * n..(i + 1) * n],
                    &wb[i * n..(i + 1) * n],
                    psi[i] * 0.7,
                    psi[i] * 0.9,
                );
            }
            for (x, y) in a.iter().zip(&c) {
                assert!((x - y).abs() < 1e-12 * (1.0 + y.abs()), "{x} vs {y}");
            }
        }
    }
}
