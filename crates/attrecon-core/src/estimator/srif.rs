//! The square-root information filter's updates beyond the Householder kernels of
//! [`crate::householder`]: Bierman's time update with the structure of this problem, the
//! chi-square gate on the innovation, and the fold-and-reset of the estimate into the
//! reference.
//!
//! The information array `[R | z]` states `R δx = z - v`, `v ~ N(0, I)`.
//!
//! Time update for `x_{k+1} = Φ x_k + G w_k`, `R_w w_k = z_w - v_w` (Bierman 1977, ch. VI):
//!
//! ```text
//! [ R_w        0      z_w ]   Householder   [ R_w*  R_wx*  z_w* ]
//! [ -R Φ⁻¹ G   R Φ⁻¹   z  ]  ------------>  [ 0     R'     z'   ]
//! ```
//!
//! The starred rows are what a smoother needs. With `Φ = blockdiag(Φ_d, I)` and `G` non-zero
//! only in the first `m` rows, rows `m..n` of the lower block are `[0, R_i, z_i]`, already in
//! triangular position; the same holds for the rows of `Φ_d` that are the identity's, and a
//! diagonal block of `Φ` after `Φ_d` (the field-model error's decay) only scales columns of
//! `R`, in place. So only `nw` rows and the state rows down to the last that `Φ_d⁻¹` fills
//! or the noise reaches are reduced (for the filter: the 6 kinematic rows between the noise
//! lumps, 9 with the torque walks' noise, 19 with the field-model error's, instead of 33).
//! The array is
//! row-major and reduced by [`householder::triangularize_row_major`], which skips the rows
//! that are zero in a pivot's column (the noise rows below the diagonal of `R_w`).

use super::relabeling::{apply_relabeled_reset, BodyRelabeling, GeneratorCache, RelabelingParts};
use super::state::{
    ErrorVector, ReferenceState, SqrtInfo, DX_OMEGA, DX_THETA, DX_THETA_HOR, DX_THETA_SUN,
    ERROR_LEN, MULTIPLICATIVE_BLOCKS,
};
use crate::householder::{self, LinalgError};
use crate::quaternion::{skew, Quaternion};
use nalgebra::{DMatrix, Dim, Dyn, Matrix, Matrix3, Storage, StorageMut, Vector3, U1};

/// Columns per register-held block of `R Φ_d⁻¹` in the time update.
const PHI_BLOCK: usize = 8;

/// The working array of a time update; its first `nw` rows hold the starred rows afterwards.
#[derive(Clone, Debug, Default)]
pub struct TimeUpdateWork {
    /// Row-major `(nw + active) x stride`, `stride` the `nw + n + 1` columns rounded up to a
    /// multiple of [`householder::ROW_BLOCK`] (the padding stays zero).
    array: Vec<f64>,
    stride: usize,
    noise_len: usize,
    state_len: usize,
    /// `(state, noise input, value)` of the non-zeros of `Φ⁻¹ G`.
    noise_entries: Vec<(usize, usize, f64)>,
    /// The dynamic block of `Φ⁻¹`, row-major, rows padded to whole blocks of `PHI_BLOCK`.
    phi_dyn_inv_rows: Vec<f64>,
    /// Scratch of the triangularization.
    tail: Vec<(usize, f64)>,
    /// The kernels' build, found when the work is made.
    simd: householder::Simd,
}

impl TimeUpdateWork {
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of process-noise inputs of the last update.
    pub fn noise_len(&self) -> usize {
        self.noise_len
    }

    /// The starred rows of the last update, `nw x (nw + n + 1)`: `[R_w* | R_wx* | z_w*]`.
    pub fn starred(&self) -> nalgebra::DMatrixView<'_, f64, Dyn, Dyn> {
        let (rows, cols) = (self.noise_len, self.noise_len + self.state_len + 1);
        // A strided view of the array's first rows: nothing is copied.
        let len = if rows == 0 {
            0
        } else {
            (rows - 1) * self.stride + cols
        };
        nalgebra::DMatrixView::from_slice_with_strides_generic(
            &self.array[..len],
            Dyn(rows),
            Dyn(cols),
            Dyn(self.stride),
            Dyn(1),
        )
    }

    /// Row `i < nw` of [`TimeUpdateWork::starred`] as a slice.
    pub fn starred_row(&self, i: usize) -> &[f64] {
        assert!(i < self.noise_len, "starred row {i} of {}", self.noise_len);
        let start = i * self.stride;
        &self.array[start..start + self.noise_len + self.state_len + 1]
    }
}

/// Bierman's SRIF time update, in place on `r` (n x n, upper triangular) and `z` (n).
///
/// * `phi_dyn_inv` (d x d, `d <= n`): the leading block of `Φ^-1`; the rest of `Φ` is the
///   identity.
/// * `phi_inv_g` (n x nw): `Φ^-1 G`.
/// * `r_w` (nw x nw, upper triangular with a positive diagonal), `z_w` (nw): the a-priori
///   information of the process noise `w` (`z_w = 0` for zero-mean noise).
///
/// On return `r`, `z` hold `R'`, `z'` and `work.starred()` the rows `[R_w* R_wx* z_w*]`.
/// The strictly lower triangle of `r` is not read and is zero on return.
#[allow(clippy::too_many_arguments)]
pub fn srif_time_update<N, D, W, SR, SZ, SP, SG, SRW, SZW>(
    r: &mut Matrix<f64, N, N, SR>,
    z: &mut Matrix<f64, N, U1, SZ>,
    phi_dyn_inv: &Matrix<f64, D, D, SP>,
    phi_inv_g: &Matrix<f64, N, W, SG>,
    r_w: &Matrix<f64, W, W, SRW>,
    z_w: &Matrix<f64, W, U1, SZW>,
    work: &mut TimeUpdateWork,
) -> Result<(), LinalgError>
where
    N: Dim,
    D: Dim,
    W: Dim,
    SR: StorageMut<f64, N, N>,
    SZ: StorageMut<f64, N, U1>,
    SP: Storage<f64, D, D>,
    SG: Storage<f64, N, W>,
    SRW: Storage<f64, W, W>,
    SZW: Storage<f64, W, U1>,
{
    srif_time_update_with_decay(r, z, phi_dyn_inv, &[], phi_inv_g, r_w, z_w, work)
}

/// [`srif_time_update`] with `Φ⁻¹ = blockdiag(phi_dyn_inv, diag(decay_phi_inv), I)`: the
/// `t = decay_phi_inv.len()` states right after the dynamic block have a diagonal transition
/// (the field-model error's Gauss-Markov decay): their columns of `R` are scaled, which keeps
/// `R` triangular, so their rows are reduced only when the noise reaches them; the rows after
/// them, which meet neither a transition nor the noise, are left as they are.
#[allow(clippy::too_many_arguments)]
pub fn srif_time_update_with_decay<N, D, W, SR, SZ, SP, SG, SRW, SZW>(
    r: &mut Matrix<f64, N, N, SR>,
    z: &mut Matrix<f64, N, U1, SZ>,
    phi_dyn_inv: &Matrix<f64, D, D, SP>,
    decay_phi_inv: &[f64],
    phi_inv_g: &Matrix<f64, N, W, SG>,
    r_w: &Matrix<f64, W, W, SRW>,
    z_w: &Matrix<f64, W, U1, SZW>,
    work: &mut TimeUpdateWork,
) -> Result<(), LinalgError>
where
    N: Dim,
    D: Dim,
    W: Dim,
    SR: StorageMut<f64, N, N>,
    SZ: StorageMut<f64, N, U1>,
    SP: Storage<f64, D, D>,
    SG: Storage<f64, N, W>,
    SRW: Storage<f64, W, W>,
    SZW: Storage<f64, W, U1>,
{
    #[cfg(target_arch = "x86_64")]
    if work.simd.is_avx2() {
        // SAFETY: a `Simd` that says AVX2 is made only where the CPU has it.
        return unsafe {
            time_update_avx2(r, z, phi_dyn_inv, decay_phi_inv, phi_inv_g, r_w, z_w, work)
        };
    }
    time_update_body(r, z, phi_dyn_inv, decay_phi_inv, phi_inv_g, r_w, z_w, work)
}

/// [`time_update_body`] compiled for AVX2 (the same operations in the same order: the same
/// numbers, bit for bit).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn time_update_avx2<N, D, W, SR, SZ, SP, SG, SRW, SZW>(
    r: &mut Matrix<f64, N, N, SR>,
    z: &mut Matrix<f64, N, U1, SZ>,
    phi_dyn_inv: &Matrix<f64, D, D, SP>,
    decay_phi_inv: &[f64],
    phi_inv_g: &Matrix<f64, N, W, SG>,
    r_w: &Matrix<f64, W, W, SRW>,
    z_w: &Matrix<f64, W, U1, SZW>,
    work: &mut TimeUpdateWork,
) -> Result<(), LinalgError>
where
    N: Dim,
    D: Dim,
    W: Dim,
    SR: StorageMut<f64, N, N>,
    SZ: StorageMut<f64, N, U1>,
    SP: Storage<f64, D, D>,
    SG: Storage<f64, N, W>,
    SRW: Storage<f64, W, W>,
    SZW: Storage<f64, W, U1>,
{
    time_update_body(r, z, phi_dyn_inv, decay_phi_inv, phi_inv_g, r_w, z_w, work)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn time_update_body<N, D, W, SR, SZ, SP, SG, SRW, SZW>(
    r: &mut Matrix<f64, N, N, SR>,
    z: &mut Matrix<f64, N, U1, SZ>,
    phi_dyn_inv: &Matrix<f64, D, D, SP>,
    decay_phi_inv: &[f64],
    phi_inv_g: &Matrix<f64, N, W, SG>,
    r_w: &Matrix<f64, W, W, SRW>,
    z_w: &Matrix<f64, W, U1, SZW>,
    work: &mut TimeUpdateWork,
) -> Result<(), LinalgError>
where
    N: Dim,
    D: Dim,
    W: Dim,
    SR: StorageMut<f64, N, N>,
    SZ: StorageMut<f64, N, U1>,
    SP: Storage<f64, D, D>,
    SG: Storage<f64, N, W>,
    SRW: Storage<f64, W, W>,
    SZW: Storage<f64, W, U1>,
{
    let n = r.nrows();
    let d = phi_dyn_inv.nrows();
    let nw = r_w.nrows();
    let shape_error = |what: String| Err(LinalgError::Shape(what));
    if r.ncols() != n || z.nrows() != n {
        return shape_error(format!(
            "r has shape ({n}, {}) and z length {}; expected a square r and z of the same size",
            r.ncols(),
            z.nrows()
        ));
    }
    if phi_dyn_inv.ncols() != d || d > n {
        return shape_error(format!(
            "phi_dyn_inv has shape ({d}, {}); expected a square block no larger than ({n}, {n})",
            phi_dyn_inv.ncols()
        ));
    }
    let decay_end = d + decay_phi_inv.len();
    if decay_end > n {
        return shape_error(format!(
            "phi_dyn_inv ({d}, {d}) and the {} decaying states after it exceed the {n} \
             states; expected d + decaying <= n",
            decay_phi_inv.len()
        ));
    }
    if phi_inv_g.shape() != (n, nw) || r_w.ncols() != nw || z_w.nrows() != nw {
        return shape_error(format!(
            "phi_inv_g has shape ({}, {}), r_w ({nw}, {}) and z_w length {}; expected \
             ({n}, {nw}), ({nw}, {nw}) and {nw}",
            phi_inv_g.nrows(),
            phi_inv_g.ncols(),
            r_w.ncols(),
            z_w.nrows()
        ));
    }
    // Rows of R Φ^-1 G that can be non-zero: those up to the last row where Φ^-1 G is.
    let last_noisy_row = (0..n)
        .rev()
        .find(|&i| (0..nw).any(|j| phi_inv_g[(i, j)] != 0.0))
        .map_or(0, |i| i + 1);
    let cols = nw + n + 1;
    let stride = cols.next_multiple_of(householder::ROW_BLOCK);
    work.noise_len = nw;
    work.state_len = n;
    work.stride = stride;
    // The non-zeros of Φ^-1 G by column: for the filter's noise (a selection) one each.
    work.noise_entries.clear();
    for j in 0..nw {
        for k in 0..n {
            let value = phi_inv_g[(k, j)];
            if value != 0.0 {
                work.noise_entries.push((k, j, value));
            }
        }
    }
    // Φ_d⁻¹'s rows from `general` on are the identity's (for the filter, every row after the
    // six kinematic ones): row i of R Φ_d⁻¹ is then Σ_{k < general} R_ik Φ⁻¹_k· plus R's own
    // entries from column `general` on, and a row i >= general is R's row as it is.
    let general = (0..d)
        .rev()
        .find(|&k| (0..d).any(|j| phi_dyn_inv[(k, j)] != if j == k { 1.0 } else { 0.0 }))
        .map_or(0, |k| k + 1);
    // Rows to reduce: those R Φ_d⁻¹ fills left of the diagonal (the first `general`) and those
    // the noise reaches; the others are R's own rows.
    let active = general.max(last_noisy_row);
    let rows = nw + active;
    // Every entry is written below (no zeroing of the whole array first).
    work.array.resize(rows * stride, 0.0);
    // Rows padded with zeros to whole blocks.
    let d_padded = d.next_multiple_of(PHI_BLOCK);
    work.phi_dyn_inv_rows.clear();
    work.phi_dyn_inv_rows.resize(general * d_padded, 0.0);
    for k in 0..general {
        for j in 0..d {
            work.phi_dyn_inv_rows[k * d_padded + j] = phi_dyn_inv[(k, j)];
        }
    }
    let a = &mut work.array;
    // [R_w 0 z_w], zeros in the padding.
    for (i, row) in a.chunks_exact_mut(stride).take(nw).enumerate() {
        row[..i].fill(0.0);
        for j in i..nw {
            row[j] = r_w[(i, j)];
        }
        row[nw..nw + n].fill(0.0);
        row[nw + n] = z_w[i];
        row[cols..].fill(0.0);
    }
    // [-R Φ^-1 G, R Φ^-1, z] for the active rows; R is upper triangular, so row i starts at i.
    for (i, row) in a.chunks_exact_mut(stride).skip(nw).enumerate() {
        let (noise, rest) = row.split_at_mut(nw);
        noise.fill(0.0);
        for &(k, j, value) in &work.noise_entries {
            if k >= i {
                noise[j] -= r[(i, k)] * value;
            }
        }
        // Row i of R Φ_d^-1, each sum over k upwards, a block of columns at a time with its
        // sums held in registers through the k loop; R's own entries from `general` on.
        let (dynamic, rest) = rest.split_at_mut(d);
        for (block, sums_out) in dynamic.chunks_mut(PHI_BLOCK).enumerate() {
            let columns = block * PHI_BLOCK..(block + 1) * PHI_BLOCK;
            let mut sums = [0.0; PHI_BLOCK];
            for (k, phi_row) in work
                .phi_dyn_inv_rows
                .chunks_exact(d_padded)
                .enumerate()
                .skip(i)
            {
                let r_ik = r[(i, k)];
                let phi_kj: &[f64; PHI_BLOCK] = phi_row[columns.clone()].try_into().unwrap();
                for (sum, phi_kj) in sums.iter_mut().zip(phi_kj) {
                    *sum += r_ik * phi_kj;
                }
            }
            for (j, sum) in columns.zip(sums.iter_mut()) {
                if j >= general.max(i) && j < d {
                    *sum += r[(i, j)];
                }
            }
            sums_out.copy_from_slice(&sums[..sums_out.len()]);
        }
        // R is zero left of its diagonal; the decaying columns scaled, the others R's own.
        let start = d.max(i);
        rest[..start - d].fill(0.0);
        for j in start..decay_end {
            rest[j - d] = r[(i, j)] * decay_phi_inv[j - d];
        }
        for j in start.max(decay_end)..n {
            rest[j - d] = r[(i, j)];
        }
        rest[n - d] = z[i];
        rest[n - d + 1..].fill(0.0);
    }
    work.tail.resize(rows, (0, 0.0));
    householder::triangularize_row_major_with(work.simd, a, rows, stride, rows, &mut work.tail)?;
    // The rows from `active` on are R's own, the decaying columns scaled: a diagonal block
    // keeps them upper triangular, so they need no reduction.
    for (j, decay) in (d..decay_end).zip(decay_phi_inv) {
        for i in active..=j {
            r[(i, j)] *= decay;
        }
    }
    // Column by column (R's storage order): the active rows' upper triangle from the array,
    // zeros below the diagonal.
    let state_rows = &a[nw * stride..];
    for j in 0..n {
        for i in 0..active.min(j + 1) {
            r[(i, j)] = state_rows[i * stride + nw + j];
        }
        for i in j + 1..n {
            r[(i, j)] = 0.0;
        }
    }
    for i in 0..active {
        z[i] = state_rows[i * stride + nw + n];
    }
    Ok(())
}

/// The time update for a general `Φ` (n x n) and `G` (n x nw): inverts Φ and calls
/// [`srif_time_update`] with the whole matrix as the dynamic block. For tests and for callers
/// without this problem's structure.
pub fn srif_time_update_general(
    r: &mut DMatrix<f64>,
    z: &mut nalgebra::DVector<f64>,
    phi: &DMatrix<f64>,
    g: &DMatrix<f64>,
    r_w: &DMatrix<f64>,
    z_w: &nalgebra::DVector<f64>,
    work: &mut TimeUpdateWork,
) -> Result<(), LinalgError> {
    let n = r.nrows();
    if phi.shape() != (n, n) {
        return Err(LinalgError::Shape(format!(
            "phi has shape ({}, {}); expected ({n}, {n}) like r",
            phi.nrows(),
            phi.ncols()
        )));
    }
    if g.nrows() != n {
        return Err(LinalgError::Shape(format!(
            "g has shape ({}, {}); expected ({n}, nw), one row per state",
            g.nrows(),
            g.ncols()
        )));
    }
    let phi_inv = phi
        .clone()
        .try_inverse()
        .ok_or(LinalgError::Singular { index: 0 })?;
    let phi_inv_g = &phi_inv * g;
    srif_time_update(r, z, &phi_inv, &phi_inv_g, r_w, z_w, work)
}

/// The whitened innovation test of `p` rows against the current estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Innovation<const P: usize> {
    /// `d = y - H R^-1 z`: the whitened residual against the current estimate `R^-1 z`.
    pub residual: nalgebra::SVector<f64, P>,
    /// Diagonal of `S = I + H P Hᵀ` (whitened units), `P = R^-1 R^-T`.
    pub variance: nalgebra::SVector<f64, P>,
    /// `dᵀ S^-1 d`.
    pub chi_square: f64,
}

/// The innovation of the whitened rows `h` (p x n) and `y` (p) against `[R | z]`: with
/// `W = H R^-1` (one forward substitution per row), `d = y - W z` and `S = I + W Wᵀ`.
pub fn innovation<const P: usize>(
    r: &SqrtInfo,
    z: &ErrorVector,
    h: &nalgebra::SMatrix<f64, P, ERROR_LEN>,
    y: &nalgebra::SVector<f64, P>,
) -> Result<Innovation<P>, LinalgError> {
    if let Some(index) = (0..ERROR_LEN).find(|&i| r[(i, i)] == 0.0 || !r[(i, i)].is_finite()) {
        return Err(LinalgError::Singular { index });
    }
    // w R = h (R upper triangular) by forward substitution, a column of w at a time for all P
    // rows: column j needs column j of R, contiguous in its storage, and w's columns before
    // it. Each sum runs over k upwards, as a row-by-row substitution takes it.
    let mut w = nalgebra::SMatrix::<f64, P, ERROR_LEN>::zeros();
    let (w_columns, _) = w.as_mut_slice().as_chunks_mut::<P>();
    let (h_columns, _) = h.as_slice().as_chunks::<P>();
    for (j, r_column) in r.as_slice().chunks_exact(ERROR_LEN).enumerate() {
        let (done, rest) = w_columns.split_at_mut(j);
        let mut sums = h_columns[j];
        for (w_k, r_kj) in done.iter().zip(&r_column[..j]) {
            for (sum, w_rk) in sums.iter_mut().zip(w_k) {
                *sum -= w_rk * r_kj;
            }
        }
        rest[0] = sums.map(|sum| sum / r_column[j]);
    }
    let residual = y - w * z;
    let s = nalgebra::SMatrix::<f64, P, P>::identity() + w * w.transpose();
    let variance = s.diagonal();
    // S >= I, so its Cholesky factor exists.
    let chi_square = match s.cholesky() {
        Some(c) => residual.dot(&c.solve(&residual)),
        None => f64::INFINITY,
    };
    Ok(Innovation {
        residual,
        variance,
        chi_square,
    })
}

/// `erfc(x)` for `x >= 0`: the Taylor series of erf below 2 (its terms peak near 2.4 there,
/// so no more than one digit cancels), the continued fraction of erfc above (evaluated from
/// its tail, 200 levels: converged to rounding for x >= 2).
fn erfc(x: f64) -> f64 {
    if x < 2.0 {
        let x2 = x * x;
        let mut term = x;
        let mut sum = x;
        let mut n = 0.0;
        while term.abs() > 1e-17 * sum.abs() {
            n += 1.0;
            term *= -x2 / n;
            sum += term / (2.0 * n + 1.0);
        }
        1.0 - sum * std::f64::consts::FRAC_2_SQRT_PI
    } else {
        // erfc x = exp(-x^2)/sqrt(pi) * 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + 2/(x + ...))))).
        let mut tail = x;
        for k in (1..=200).rev() {
            tail = x + 0.5 * k as f64 / tail;
        }
        (-x * x).exp() / (std::f64::consts::PI.sqrt() * tail)
    }
}

/// The chi-square survival function `P(X > x)` for `dof` degrees of freedom (1 ..= 10), by
/// the closed forms of the regularized upper incomplete gamma function at integer and
/// half-integer order.
pub fn chi_square_survival(dof: usize, x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return 1.0;
    }
    let half = 0.5 * x;
    if dof.is_multiple_of(2) {
        // e^{-x/2} Σ_{i<dof/2} (x/2)^i / i!
        let mut term = 1.0;
        let mut sum = 1.0;
        for i in 1..dof / 2 {
            term *= half / i as f64;
            sum += term;
        }
        (-half).exp() * sum
    } else {
        // erfc(sqrt(x/2)) + e^{-x/2} Σ_{i=1}^{(dof-1)/2} (x/2)^{i-1/2} / Γ(i + 1/2)
        let mut term = (half / std::f64::consts::PI).sqrt() * 2.0; // (x/2)^{1/2}/Γ(3/2)
        let mut sum = 0.0;
        for i in 1..=(dof - 1) / 2 {
            if i > 1 {
                term *= half / (i as f64 - 0.5);
            }
            sum += term;
        }
        erfc(half.sqrt()) + (-half).exp() * sum
    }
}

/// Largest number of degrees of freedom [`chi_square_quantile`] serves (the filter's
/// measurements have 1 to 3 components).
pub const MAX_CHI_SQUARE_DOF: usize = 10;

/// The `probability` quantile of the chi-square distribution with `dof` degrees of freedom
/// (1 ..= [`MAX_CHI_SQUARE_DOF`]), by bisection on the survival function in log scale (to
/// 1e-12 relative); `None` outside those ranges.
pub fn chi_square_quantile(dof: usize, probability: f64) -> Option<f64> {
    if !((1..=MAX_CHI_SQUARE_DOF).contains(&dof) && probability > 0.0 && probability < 1.0) {
        return None;
    }
    let target = (1.0 - probability).ln();
    let above = |x: f64| chi_square_survival(dof, x).ln() > target;
    let mut high = dof as f64 + 1.0;
    while above(high) {
        high *= 2.0;
    }
    let mut low = 0.0;
    while high - low > 1e-12 * high {
        let mid = 0.5 * (low + high);
        if above(mid) {
            low = mid;
        } else {
            high = mid;
        }
    }
    Some(0.5 * (low + high))
}

/// Folds the estimate into the reference and resets the information vector:
/// `δx̂ = R^-1 z`, `x_ref ← x_ref ⊕ δx̂`, `z ← 0`, and returns `δx̂`.
///
/// `z ← 0` is exact for the additive elements: with `δx' = δx - δx̂`,
/// `R δx' = z - v - R δx̂ = -v`. For the multiplicative ones the new error is
/// `δθ' ≈ (I - ½[δθ̂ x]) (δθ - δθ̂)`, so `R` is multiplied on the right by
/// `(I + ½[δθ̂ x])` in each rotation block (the first-order reset Jacobian) and the three
/// rows of the block re-triangularized; `z` stays zero, since those rows' `z` is zero. The
/// rate error turns with the body's correction, exactly: `δω' = A(δq(δθ̂)) (δω − δω̂)`, so its
/// columns are multiplied by `A(δq(δθ̂))ᵀ`.
pub fn fold_and_reset(
    x: &mut ReferenceState,
    r: &mut SqrtInfo,
    z: &mut ErrorVector,
) -> Result<ErrorVector, LinalgError> {
    fold_and_reset_with(householder::Simd::PORTABLE, x, r, z)
}

/// [`fold_and_reset`] with the build `simd` selects for the relabeled reset's products (the
/// same numbers, bit for bit); each rotation block's rows are re-triangularized in place
/// ([`householder::retriangularize_rows_fixed`]).
pub fn fold_and_reset_with(
    simd: householder::Simd,
    x: &mut ReferenceState,
    r: &mut SqrtInfo,
    z: &mut ErrorVector,
) -> Result<ErrorVector, LinalgError> {
    fold_and_reset_relabeled_with(simd, x, r, z, None).map(|(dx_hat, _)| dx_hat)
}

/// `I + ½[θ̂×]`, the first-order reset's block for a rotation corrected by `theta_hat`.
pub fn reset_block(theta_hat: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::identity() + skew(theta_hat) * 0.5
}

/// The inverse of [`reset_block`] in closed form: `(I + S)⁻¹ = I − (S − S²) / (1 + s²)` for
/// `S = ½[θ̂×]`, `s = |θ̂| / 2` (as `S³ = −s² S`).
pub fn reset_block_inverse(theta_hat: &Vector3<f64>) -> Matrix3<f64> {
    let half = skew(theta_hat) * 0.5;
    let scale = 1.0 / (1.0 + 0.25 * theta_hat.norm_squared());
    Matrix3::identity() - (half - half * half) * scale
}

/// [`fold_and_reset_with`], and with `relabeling` the reset that carries the body relabeling's
/// blind direction onto the new reference's (`M' = M (I + K Wᵀ)`, [`super::relabeling`]): the
/// sun sensor's columns gain `(R K) Wᵀ` once every block is multiplied, and the sun's and the
/// horizon's rows are re-triangularized together. Returns the
/// correction and, with `relabeling`, the blind direction's change of coordinates `c` the
/// reset used ([`apply_relabeled_reset`]), which the smoother needs.
pub fn fold_and_reset_relabeled_with(
    simd: householder::Simd,
    x: &mut ReferenceState,
    r: &mut SqrtInfo,
    z: &mut ErrorVector,
    relabeling: Option<&BodyRelabeling>,
) -> Result<(ErrorVector, Option<Matrix3<f64>>), LinalgError> {
    let mut cache = GeneratorCache::default();
    fold_and_reset_relabeled_cached(simd, x, r, z, relabeling.map(|g| (g, &mut cache)))
}

/// [`fold_and_reset_relabeled_with`] taking `V(x⁻)` from `cache` where the previous fold
/// left it, and leaving `V(x⁺)` there for the next (the same numbers as computing both).
pub fn fold_and_reset_relabeled_cached(
    simd: householder::Simd,
    x: &mut ReferenceState,
    r: &mut SqrtInfo,
    z: &mut ErrorVector,
    relabeling: Option<(&BodyRelabeling, &mut GeneratorCache)>,
) -> Result<(ErrorVector, Option<Matrix3<f64>>), LinalgError> {
    #[cfg(target_arch = "x86_64")]
    if simd.is_avx2() {
        // SAFETY: a `Simd` that says AVX2 is made only where the CPU has it.
        return unsafe { fold_and_reset_avx2(simd, x, r, z, relabeling) };
    }
    fold_and_reset_body(simd, x, r, z, relabeling)
}

/// [`fold_and_reset_body`] compiled for AVX2 (the same operations in the same order: the same
/// numbers, bit for bit).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fold_and_reset_avx2(
    simd: householder::Simd,
    x: &mut ReferenceState,
    r: &mut SqrtInfo,
    z: &mut ErrorVector,
    relabeling: Option<(&BodyRelabeling, &mut GeneratorCache)>,
) -> Result<(ErrorVector, Option<Matrix3<f64>>), LinalgError> {
    fold_and_reset_body(simd, x, r, z, relabeling)
}

#[inline(always)]
fn fold_and_reset_body(
    simd: householder::Simd,
    x: &mut ReferenceState,
    r: &mut SqrtInfo,
    z: &mut ErrorVector,
    relabeling: Option<(&BodyRelabeling, &mut GeneratorCache)>,
) -> Result<(ErrorVector, Option<Matrix3<f64>>), LinalgError> {
    let mut dx_hat = *z;
    householder::solve_upper_triangular_fixed(r, &mut dx_hat)?;
    let v_before = relabeling
        .as_ref()
        .map(|(g, cache)| cache.generator(g, &RelabelingParts::of(x)));
    *x = x.plus(&dx_hat);
    z.fill(0.0);
    let generators = relabeling.zip(v_before).map(|((g, cache), v_before)| {
        let parts = RelabelingParts::of(x);
        let v_after = g.generator(&parts);
        cache.keep(parts, v_after);
        (v_before, v_after)
    });
    let mut c_used = None;
    let block_vector = |i: usize| Vector3::new(dx_hat[i], dx_hat[i + 1], dx_hat[i + 2]);
    let theta_body = block_vector(DX_THETA);
    let rate_block = (theta_body != Vector3::zeros()).then(|| {
        let rotation = Quaternion::from_rotation_vector(&theta_body).to_dcm();
        (DX_OMEGA, rotation.transpose())
    });
    let relabeled = generators.is_some();
    let rotation_blocks = MULTIPLICATIVE_BLOCKS.iter().filter_map(|&(_, block)| {
        let theta_hat = block_vector(block);
        // The relabeled reset goes through the sun's and the horizon's blocks whatever their
        // corrections: it changes the sun sensor's columns after the horizon's are multiplied.
        let corrected = relabeled && (block == DX_THETA_SUN || block == DX_THETA_HOR);
        (theta_hat != Vector3::zeros() || corrected).then(|| (block, reset_block(&theta_hat)))
    });
    for (block, j_inv) in rate_block.into_iter().chain(rotation_blocks) {
        // Only rows 0..block+3 have entries in these columns (contiguous in R's storage).
        let columns = &mut r.as_mut_slice()[block * ERROR_LEN..(block + 3) * ERROR_LEN];
        let (first, rest) = columns.split_at_mut(ERROR_LEN);
        let (second, third) = rest.split_at_mut(ERROR_LEN);
        let rows_with_entries = first
            .iter_mut()
            .zip(second.iter_mut())
            .zip(third.iter_mut());
        for ((a, b), c) in rows_with_entries.take(block + 3) {
            let new_row = nalgebra::RowVector3::new(*a, *b, *c) * j_inv;
            (*a, *b, *c) = (new_row[0], new_row[1], new_row[2]);
        }
        // With the relabeled reset the sun sensor's rows wait for the horizon's: the
        // correction fills the sun sensor's columns down to the horizon's rows.
        if relabeled && block == DX_THETA_SUN {
            continue;
        }
        let mut first_row = block;
        // The horizon block is the last: R is now R⁻ M, triangular but for the sun's and the
        // horizon's blocks.
        if let (DX_THETA_HOR, Some((v_before, v_after))) = (block, &generators) {
            let c = apply_relabeled_reset(simd, r, v_before, v_after, dx_hat.as_slice())
                .ok_or(LinalgError::Singular { index: DX_THETA })?;
            c_used = Some(c);
            first_row = DX_THETA_SUN;
        }
        // Re-triangularize rows first_row..block+3 in place: the block's, or the sun's and the
        // horizon's together.
        if first_row == block {
            householder::retriangularize_rows_fixed::<ERROR_LEN, 3>(r, first_row);
        } else {
            householder::retriangularize_rows_fixed::<ERROR_LEN, 6>(r, first_row);
        }
    }
    Ok((dx_hat, c_used))
}

/// Numbers in the upper triangle of a [`SqrtInfo`], diagonal included.
pub const UPPER_TRIANGLE_LEN: usize = ERROR_LEN * (ERROR_LEN + 1) / 2;

/// The upper triangle of `r`, column by column (each column's rows down to the diagonal,
/// contiguous in the column-major storage): half the numbers of the whole matrix, for the
/// copies handed to another thread.
pub fn upper_triangle_columns(r: &SqrtInfo) -> impl Iterator<Item = &[f64]> {
    let data = r.as_slice();
    (0..ERROR_LEN).map(move |j| &data[j * ERROR_LEN..j * ERROR_LEN + j + 1])
}

/// The upper triangular matrix whose triangle [`upper_triangle_columns`] gave `packed`
/// ([`UPPER_TRIANGLE_LEN`] numbers), zeros below the diagonal.
pub fn sqrt_info_from_upper_triangle(packed: &[f64]) -> SqrtInfo {
    assert_eq!(packed.len(), UPPER_TRIANGLE_LEN, "upper triangle length");
    let mut r = SqrtInfo::zeros();
    let mut start = 0;
    for j in 0..ERROR_LEN {
        r.as_mut_slice()[j * ERROR_LEN..j * ERROR_LEN + j + 1]
            .copy_from_slice(&packed[start..start + j + 1]);
        start += j + 1;
    }
    r
}

/// 1-sigma of every error state, `sqrt(diag(R^-1 R^-T))`: the row norms of `R^-1`.
pub fn sigmas_from_sqrt_info(r: &SqrtInfo) -> Result<ErrorVector, LinalgError> {
    sigmas_from_sqrt_info_with(householder::Simd::PORTABLE, r)
}

/// [`sigmas_from_sqrt_info`] run by the build `simd` selects (the same numbers, bit for bit).
/// The per-output work of the filter and the smoother is mostly this.
pub fn sigmas_from_sqrt_info_with(
    simd: householder::Simd,
    r: &SqrtInfo,
) -> Result<ErrorVector, LinalgError> {
    if let Some(index) = (0..ERROR_LEN).find(|&i| r[(i, i)] == 0.0 || !r[(i, i)].is_finite()) {
        return Err(LinalgError::Singular { index });
    }
    #[cfg(target_arch = "x86_64")]
    if simd.is_avx2() {
        // SAFETY: a `Simd` that says AVX2 is made only where the CPU has it.
        return Ok(unsafe { row_norms_of_inverse_avx2(r) });
    }
    Ok(row_norms_of_inverse(r))
}

/// [`row_norms_of_inverse`] compiled for AVX2: the eight-lane sums in two registers instead
/// of four, the same operations in the same order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn row_norms_of_inverse_avx2(r: &SqrtInfo) -> ErrorVector {
    row_norms_of_inverse(r)
}

/// The row norms of `R^-1` for an `R` with a non-zero finite diagonal.
#[inline(always)]
fn row_norms_of_inverse(r: &SqrtInfo) -> ErrorVector {
    // U = R^-1 row by row from the bottom: U[k, c] = (δ_kc − Σ_{m=k+1..=c} R[k, m] U[m, c]) /
    // R[k, k], so each row's norm is ready as soon as the row is. The columns of a row are
    // taken eight at a time with the eight sums kept in registers across the whole m loop (the
    // compiler vectorizes the fixed-size lanes); the m past a lane's column meet U[m, c] = 0
    // and add nothing. The sums run over m downwards and the squares over c upwards, the order
    // of the column-by-column back substitution this replaces, so the result is the same bit
    // for bit. Rows are padded to a multiple of eight columns with zeros.
    const LANES: usize = 8;
    const CHUNKS: usize = ERROR_LEN.div_ceil(LANES);
    // R's rows (its storage holds columns), upper triangle only.
    let mut r_rows = [[0.0; ERROR_LEN]; ERROR_LEN];
    for (m, column) in r.as_slice().chunks_exact(ERROR_LEN).enumerate() {
        for (row, r_km) in r_rows.iter_mut().zip(&column[..=m]) {
            row[m] = *r_km;
        }
    }
    let mut u = [[[0.0; LANES]; CHUNKS]; ERROR_LEN];
    let mut variance = [0.0; ERROR_LEN];
    for k in (0..ERROR_LEN).rev() {
        // A division costs as much as ten of the multiply-adds around it: once per row.
        let inverse_diagonal = 1.0 / r_rows[k][k];
        let (done, below) = u.split_at_mut(k + 1);
        let row_k = &mut done[k];
        for chunk in k / LANES..CHUNKS {
            let first = chunk * LANES;
            let mut sums = [0.0; LANES];
            if first <= k {
                sums[k - first] = 1.0;
            }
            // Rows k+1 ..= last of U meet this chunk's columns.
            let count = (first + LANES).min(ERROR_LEN).saturating_sub(k + 1);
            let pairs = r_rows[k][k + 1..k + 1 + count].iter().zip(&below[..count]);
            for (r_km, u_m) in pairs.rev() {
                for (s, u_mc) in sums.iter_mut().zip(&u_m[chunk]) {
                    *s -= r_km * u_mc;
                }
            }
            row_k[chunk] = sums.map(|s| s * inverse_diagonal);
        }
        variance[k] = row_k.as_flattened()[k..]
            .iter()
            .fold(0.0, |sum, v| sum + v * v);
    }
    ErrorVector::from_fn(|i, _| variance[i].sqrt())
}
