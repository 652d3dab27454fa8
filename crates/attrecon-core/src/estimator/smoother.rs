//! The fixed-interval smoother over the forward filter's record: Bierman's square-root
//! information smoother (1977, ch. X, p. 216), with the filter's reference resets undone on
//! the way back. docs/models/estimator.md ("Smoother") has the derivation.
//!
//! Epochs are numbered `j = 0 ..= N`: `0` is the start (after any measurements there), `j = k
//! + 1` the end of time update `k`. Each step of the record reads
//! `x_{k+1}⁻ = Φ_k (x_k + E w_k)` with starred rows `R_w* w_k + R_wx* x_{k+1}⁻ = z_w* − v`, and
//! after the epoch's measurements the reset `x_{k+1}⁻ = dx_hat + M x_{k+1}⁺` (`M` the identity
//! outside a few 3 x 3 blocks: the four rotations of the filter, `M = I + ½[δθ̂×]`).
//!
//! The sweep starts from the final `[R | z]` and, per step back:
//!
//! 1. undoes the reset: `R ← R M⁻¹`, `z ← z + R dx_hat` (information about `x⁻`);
//! 2. stacks the starred rows on it through the dynamics and triangularizes
//!
//!    ```text
//!    [ R_w* + R_wx* Φ E   R_wx* Φ   z_w* ]              [ *   *    * ]
//!    [ R Φ E              R Φ       z    ]  Householder  [ 0   R_k  z_k ]
//!    ```
//!
//!    whose lower right block is the smoothed information of `x_k` (after its epoch's reset).
//!
//! Only the estimate's information is carried back: `O(1)` memory besides the outputs, and
//! the record is read in place.

use super::offload::{Chunk, Offload};
use super::run::{rate_error_columns, FilterRun, SmootherRecord};
use super::srif::sigmas_from_sqrt_info_with;
use super::state::{
    ErrorVector, ReferenceState, SqrtInfo, DX_B_ERR, DX_OMEGA, DX_THETA, DYNAMIC_LEN, ERROR_LEN,
    ERROR_NAMES, FIELD_ERROR_LEN, KINEMATIC_LEN, MULTIPLICATIVE_BLOCKS, STATE_LEN, X_OMEGA,
};
use super::EstimatorError;
use crate::householder::{self, LinalgError};
use crate::quaternion::{skew, Quaternion};
use nalgebra::{DMatrix, DVector, Dyn, Matrix, Matrix3, Storage, Vector3};
use std::ops::AddAssign;

/// A consistency ratio is left out (NaN) when `σ_f² − σ_s²` is below this fraction of `σ_f²`:
/// both variances carry rounding of order 1e-14 relative, so a smaller difference is noise
/// (at the last epoch it is exactly zero).
pub const CONSISTENCY_MIN_VARIANCE_FRACTION: f64 = 1e-8;

/// `(x_s − x_f) / sqrt(σ_f² − σ_s²)` for one state: unit normal when the model is right, since
/// the smoothed error is orthogonal to `x_s − x_f` and so `P_f = P_s + Cov(x_s − x_f)`. NaN when
/// the variance difference is not resolved (see [`CONSISTENCY_MIN_VARIANCE_FRACTION`]).
pub fn consistency_ratio(difference: f64, sigma_filter: f64, sigma_smoothed: f64) -> f64 {
    // (σf − σs)(σf + σs) rather than σf² − σs²: one rounding less in the difference.
    let variance = (sigma_filter - sigma_smoothed) * (sigma_filter + sigma_smoothed);
    if variance > CONSISTENCY_MIN_VARIANCE_FRACTION * sigma_filter * sigma_filter {
        difference / variance.sqrt()
    } else {
        f64::NAN
    }
}

/// Per-state root mean square of consistency ratios, NaN ratios left out.
#[derive(Clone, Debug, PartialEq)]
pub struct ConsistencyRms {
    sum_sq: Vec<f64>,
    count: Vec<usize>,
}

impl ConsistencyRms {
    pub fn new(state_len: usize) -> Self {
        Self {
            sum_sq: vec![0.0; state_len],
            count: vec![0; state_len],
        }
    }

    /// Adds one epoch's ratios (one per state).
    pub fn add(&mut self, ratios: &[f64]) {
        for ((sum, count), r) in self.sum_sq.iter_mut().zip(&mut self.count).zip(ratios) {
            if r.is_finite() {
                *sum += r * r;
                *count += 1;
            }
        }
    }

    /// Ratios counted per state.
    pub fn counts(&self) -> &[usize] {
        &self.count
    }

    /// The RMS per state (NaN for a state without any ratio).
    pub fn rms(&self) -> Vec<f64> {
        self.sum_sq
            .iter()
            .zip(&self.count)
            .map(|(s, &c)| {
                if c > 0 {
                    (s / c as f64).sqrt()
                } else {
                    f64::NAN
                }
            })
            .collect()
    }
}

/// Columns per block of the row updates in [`triangularize_rows`]; the array's row stride is a
/// multiple of it.
const LANES: usize = 4;

/// Householder triangularization, in place, of the first `n_reduce` columns of the row-major
/// `m x stride` array `a` (Bierman's reflections from the left, right-hand sides carried), each
/// reflection limited to the rows from the pivot to the last non-zero of its column and
/// skipping zero rows in between. Those rows are left alone by the reflection anyway, so the
/// result is that of a full triangularization (up to the order of roundings) at the cost of
/// the non-zero part: for the smoother's 37 x 38 array, the dense 25-row corner. Row-major,
/// because the columns are short and the rows long: each reflection is then a few contiguous
/// row updates. The diagonal comes out non-negative, as in [`crate::householder`]; `w` is
/// scratch of at least `stride` numbers.
///
/// `stride` must be a multiple of [`LANES`]: the row updates of column j's reflection run in
/// whole blocks of `LANES` from the block holding column j + 1, without a scalar remainder
/// loop (the rows are only 13 to 37 numbers long, so the remainders and loop set-up cost as
/// much as the blocks). The columns this adds before j + 1 are zero in the rows below j and
/// stay zero; column j is overwritten with its final value after the update, and every other
/// column is computed exactly as without the blocks.
#[inline(always)]
fn triangularize_rows(a: &mut [f64], m: usize, stride: usize, n_reduce: usize, w: &mut [f64]) {
    debug_assert!(stride.is_multiple_of(LANES) && a.len() >= m * stride);
    for j in 0..n_reduce.min(m) {
        let last = (j + 1..m)
            .rev()
            .find(|&i| a[i * stride + j] != 0.0)
            .unwrap_or(j);
        let pivot = a[j * stride + j];
        let tail_sq: f64 = (j + 1..=last).map(|i| a[i * stride + j].powi(2)).sum();
        if tail_sq == 0.0 && pivot >= 0.0 {
            continue;
        }
        let sigma = (pivot * pivot + tail_sq).sqrt();
        // u0 = pivot − sigma without cancellation for a positive pivot (Parlett); one division
        // per column for both u0 and 1 / (sigma u0), since the columns form a latency chain.
        let (u0, denom) = if pivot <= 0.0 {
            (pivot - sigma, sigma * (pivot - sigma))
        } else {
            let t = 1.0 / (pivot + sigma);
            (-tail_sq * t, -sigma * tail_sq * t)
        };
        // denom underflows only when the tail is negligible against the pivot.
        if denom != 0.0 {
            let start = (j + 1) / LANES * LANES;
            let w = &mut w[start..stride];
            let (above, below) = a.split_at_mut((j + 1) * stride);
            let pivot_row = &mut above[j * stride + start..];
            let rows = &mut below[..(last - j) * stride];
            // w = uᵀ A / denom over the columns from start, then A += u w.
            for (wc, v) in w.iter_mut().zip(pivot_row.iter()) {
                *wc = u0 * v;
            }
            for row in rows.chunks_exact(stride) {
                let u = row[j];
                if u != 0.0 {
                    for (wc, v) in w.iter_mut().zip(&row[start..]) {
                        *wc += u * v;
                    }
                }
            }
            // One division, not one per column.
            let scale = 1.0 / denom;
            for wc in w.iter_mut() {
                *wc *= scale;
            }
            for (v, wc) in pivot_row.iter_mut().zip(w.iter()) {
                *v += u0 * wc;
            }
            for row in rows.chunks_exact_mut(stride) {
                let u = row[j];
                if u != 0.0 {
                    for (v, wc) in row[start..].iter_mut().zip(w.iter()) {
                        *v += u * wc;
                    }
                    row[j] = 0.0;
                }
            }
            a[j * stride + j] = sigma;
        } else {
            for i in j + 1..=last {
                a[i * stride + j] = 0.0;
            }
        }
    }
}

/// What the sweep reads of forward step `k` (epoch `k` to epoch `k + 1`).
trait Steps {
    fn state_len(&self) -> usize;
    fn noise_len(&self) -> usize;
    /// Size `d` of the leading block of Φ; the rest of Φ is the identity.
    fn dynamic_len(&self) -> usize;
    /// How many leading rows of that block are general: the rows after them are rows of the
    /// identity, at every step.
    fn general_transition_rows(&self) -> usize {
        self.dynamic_len()
    }
    fn len(&self) -> usize;
    /// The leading `d x d` block of `Φ_k`, row-major.
    fn transition(&self, k: usize, phi_dyn: &mut [f64]);
    /// The non-zeros of `E_k = Φ_k⁻¹ G_k` (n x nw) as (state, noise input, value).
    fn noise_entries(&self, k: usize, entries: &mut Vec<(usize, usize, f64)>);
    /// Starred rows of step `k`, row-major, `nw + n + 1` numbers each: one for each noise
    /// input in [`Steps::starred_inputs`], in that order; empty for a step without process
    /// noise (then [`Steps::noise_entries`] is empty too).
    fn starred(&self, k: usize) -> &[f64];
    /// The noise inputs (columns of `E_k`) whose starred rows step `k` keeps, increasing. An
    /// input left out carried no noise at that step: its column of `E_k` is zero and its row
    /// `[e_j | 0 | 0]` is apart from the state, so the sweep need not see it.
    fn starred_inputs(&self, k: usize, inputs: &mut Vec<usize>);
    /// The reset at epoch `k + 1`: fills the blocks of `M⁻¹` where `M` is not the identity
    /// and returns `dx_hat` (n numbers).
    fn reset(&self, k: usize, inverse_blocks: &mut Vec<(usize, Matrix3<f64>)>) -> &[f64];
    /// A diagonal block of `Φ_k` outside the dynamic block: `(first state, length, value)`
    /// when those states have the transition `value I` instead of `I`.
    fn decay(&self, _k: usize) -> Option<(usize, usize, f64)> {
        None
    }
}

/// The sweep's array, row-major `(nw + n) x (nw + n + 1)`: its lower right block (rows and
/// columns from `nw`) holds the smoothed `[R | z]`, which each step rebuilds in place, and the
/// top rows and left columns are the starred rows and noise columns of the step. Rows are
/// `stride` numbers apart, `width` rounded up to a multiple of [`LANES`]; the padding is zero.
struct SweepArray {
    n: usize,
    nw: usize,
    width: usize,
    stride: usize,
    data: Vec<f64>,
}

impl SweepArray {
    fn new(r: &DMatrix<f64>, z: &DVector<f64>, nw: usize) -> Self {
        let n = r.nrows();
        let width = nw + n + 1;
        // `nw` noise columns before `[R | z]`, rows padded to whole blocks of LANES.
        let stride = width.next_multiple_of(LANES);
        let mut array = Self {
            n,
            nw,
            width,
            stride,
            data: vec![0.0; (nw + n) * stride],
        };
        for i in 0..n {
            let row = array.info_row_mut(i);
            for j in 0..n {
                row[j] = r[(i, j)];
            }
            row[n] = z[i];
        }
        array
    }

    /// Row `i` of `[R | z]` (n + 1 numbers).
    fn info_row(&self, i: usize) -> &[f64] {
        let start = (self.nw + i) * self.stride + self.nw;
        &self.data[start..start + self.n + 1]
    }

    /// The upper triangle of `[R | z]`, row by row: row `i` from column `i` to `z`
    /// ([`packed_info_len`] numbers in all).
    fn upper_info_rows(&self) -> impl Iterator<Item = &[f64]> {
        (0..self.n).map(move |i| {
            let start = (self.nw + i) * self.stride + self.nw;
            &self.data[start + i..start + self.n + 1]
        })
    }

    fn info_row_mut(&mut self, i: usize) -> &mut [f64] {
        let start = (self.nw + i) * self.stride + self.nw;
        &mut self.data[start..start + self.n + 1]
    }

    fn r(&self, i: usize, j: usize) -> f64 {
        self.info_row(i)[j]
    }

    fn z(&self, i: usize) -> f64 {
        self.info_row(i)[self.n]
    }

    fn to_parts(&self) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.n;
        (
            DMatrix::from_fn(n, n, |i, j| self.r(i, j)),
            DVector::from_fn(n, |i, _| self.z(i)),
        )
    }
}

/// Buffers of one backward step besides the array, allocated once per sweep.
struct StepWork {
    phi_dyn: Vec<f64>,
    /// [`Steps::general_transition_rows`].
    general_rows: usize,
    decay: Option<(usize, usize, f64)>,
    entries: Vec<(usize, usize, f64)>,
    /// [`Steps::starred_inputs`] of the step.
    starred_inputs: Vec<usize>,
    blocks: Vec<(usize, Matrix3<f64>)>,
    scratch: Vec<f64>,
    /// The CPU has AVX2 (see [`combine_with_step`]).
    avx2: bool,
}

/// Maps `[R | z]` about the error after a reset, `δx⁺`, to the error before it: with
/// `δx⁻ = dx_hat + M δx⁺`, `R δx⁺ = z − v` becomes `(R M⁻¹) δx⁻ = z + R M⁻¹ dx_hat − v`.
/// `inverse_blocks` are the blocks of `M⁻¹` (first index, 3 x 3 block, inside the states). `R`
/// must be upper triangular (only the rows down to a block's end meet its columns).
fn undo_reset_info(
    array: &mut SweepArray,
    dx_hat: &[f64],
    inverse_blocks: &[(usize, Matrix3<f64>)],
) {
    let n = array.n;
    for &(offset, m_inv) in inverse_blocks {
        for i in 0..offset + 3 {
            let row = &mut array.info_row_mut(i)[offset..offset + 3];
            let mapped = nalgebra::RowVector3::new(row[0], row[1], row[2]) * m_inv;
            row.copy_from_slice(mapped.as_slice());
        }
    }
    if dx_hat.iter().any(|v| *v != 0.0) {
        for i in 0..n {
            let row = array.info_row_mut(i);
            let shift: f64 = row[..n].iter().zip(dx_hat).map(|(r, d)| r * d).sum();
            row[n] += shift;
        }
    }
}

/// The blocks of `M⁻¹` from those of `M`, refusing one outside the states or singular.
fn inverse_blocks(
    blocks: &[(usize, Matrix3<f64>)],
    n: usize,
) -> Result<Vec<(usize, Matrix3<f64>)>, EstimatorError> {
    blocks
        .iter()
        .map(|&(offset, m)| {
            if offset + 3 > n {
                return Err(input(format!(
                    "a reset block starts at {offset}; expected a 3 x 3 block inside the {n} \
                     states"
                )));
            }
            match m.try_inverse() {
                Some(m_inv) if m_inv.iter().all(|v| v.is_finite()) => Ok((offset, m_inv)),
                _ => Err(input(format!(
                    "the reset block at {offset} is {m:?}; expected a finite invertible matrix"
                ))),
            }
        })
        .collect()
}

/// The sweep's reset mapping on a matrix and vector (for tests): `inverse_blocks` are the
/// blocks of `M⁻¹` (first index, 3 x 3 block; `M` is the identity elsewhere), as
/// [`estimator_reset_inverse_blocks`] gives them; `r` upper triangular. The result is no
/// longer triangular inside the blocks.
pub fn undo_reset(
    r: &mut DMatrix<f64>,
    z: &mut DVector<f64>,
    dx_hat: &[f64],
    inverse_blocks: &[(usize, Matrix3<f64>)],
) -> Result<(), EstimatorError> {
    let n = r.nrows();
    if r.ncols() != n || z.len() != n || dx_hat.len() != n {
        return Err(input(format!(
            "undo_reset got r ({}, {}), z ({}) and dx_hat ({}); expected ({n}, {n}), ({n}) and \
             ({n})",
            r.nrows(),
            r.ncols(),
            z.len(),
            dx_hat.len()
        )));
    }
    if let Some((offset, _)) = inverse_blocks.iter().find(|(o, _)| o + 3 > n) {
        return Err(input(format!(
            "a reset block starts at {offset}; expected a 3 x 3 block inside the {n} states"
        )));
    }
    let mut array = SweepArray::new(r, z, 0);
    undo_reset_info(&mut array, dx_hat, inverse_blocks);
    (*r, *z) = array.to_parts();
    Ok(())
}

/// `row[..d] ← row[..d] Φ_d` for the leading block `phi` (d x d, row-major) whose rows from
/// `general` on are rows of the identity: only the first `general` entries of the row mix; the
/// others pass through, added after the mixed terms as the full product's sum adds them.
/// `product` is scratch of `d` numbers.
#[inline(always)]
fn times_transition(row: &mut [f64], phi: &[f64], general: usize, product: &mut [f64]) {
    let d = product.len();
    product.fill(0.0);
    for (s, phi_k) in row[..general].iter().zip(phi.chunks_exact(d)) {
        if *s != 0.0 {
            for (v, f) in product.iter_mut().zip(phi_k) {
                *v += s * f;
            }
        }
    }
    for (v, s) in product[general..].iter_mut().zip(&row[general..d]) {
        *v += s;
    }
    row[..d].copy_from_slice(product);
}

/// One step back: from the information about `x_{k+1}⁻` in the array's `[R | z]` to that about
/// `x_k`, in place.
fn combine_with_step(array: &mut SweepArray, starred: &[f64], d: usize, work: &mut StepWork) {
    #[cfg(target_arch = "x86_64")]
    if work.avx2 {
        // SAFETY: `work.avx2` is set only where the CPU has AVX2.
        unsafe { combine_with_step_avx2(array, starred, d, work) };
        return;
    }
    combine_with_step_portable(array, starred, d, work);
}

/// [`combine_with_step_portable`] compiled for AVX2: four numbers per instruction in the row
/// updates instead of SSE2's two. Every number is computed by the same multiplications and
/// additions in the same order (Rust fuses none into FMAs, and the sums over rows stay
/// sequential), so the result is the same bit for bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn combine_with_step_avx2(
    array: &mut SweepArray,
    starred: &[f64],
    d: usize,
    work: &mut StepWork,
) {
    combine_with_step_portable(array, starred, d, work);
}

#[inline(always)]
fn combine_with_step_portable(
    array: &mut SweepArray,
    starred: &[f64],
    d: usize,
    work: &mut StepWork,
) {
    let (n, nw, width, stride) = (array.n, array.nw, array.width, array.stride);
    let m = nw + n;
    let general = work.general_rows;
    // Rows of R with anything in the first `general` columns: R Φ is R itself in the others.
    let rows_mixed = (0..n)
        .rev()
        .find(|&i| array.info_row(i)[..general].iter().any(|v| *v != 0.0))
        .map_or(0, |i| i + 1);
    let phi = &work.phi_dyn;
    let product = &mut work.scratch[..d];
    let a = &mut array.data;
    // Lower rows: [0 | R Φ | z]; columns from d on are R's own (Φ is the identity there).
    for (i, row) in a.chunks_exact_mut(stride).skip(nw).take(n).enumerate() {
        row[..nw].fill(0.0);
        if i < rows_mixed {
            times_transition(&mut row[nw..], phi, general, product);
        }
    }
    // Top rows: [R_w* | R_wx* Φ | z_w*] of the inputs that carried noise, zeros for the others
    // (the triangularization passes over zero rows and columns without work).
    let inputs = &work.starred_inputs;
    if inputs.len() < nw {
        for row in a.chunks_exact_mut(stride).take(nw) {
            row[..width].fill(0.0);
        }
    }
    for (&input, starred_row) in inputs.iter().zip(starred.chunks_exact(width)) {
        let row = &mut a[input * stride..(input + 1) * stride];
        row[..width].copy_from_slice(starred_row);
        times_transition(&mut row[nw..], phi, general, product);
    }
    // A diagonal block of Φ scales its columns, in every row (R's and the starred ones).
    if let Some((first, len, value)) = work.decay {
        for row in a.chunks_exact_mut(stride).take(m) {
            for v in &mut row[nw + first..nw + first + len] {
                *v *= value;
            }
        }
    }
    // Noise columns: + (· Φ) E, both blocks at once (column nw + k holds (· Φ)[:, k]).
    for &(k, j, value) in &work.entries {
        for row in a.chunks_exact_mut(stride).take(m) {
            row[j] += value * row[nw + k];
        }
    }
    triangularize_rows(a, m, stride, nw + n, &mut work.scratch);
}

/// The backward sweep: calls `visit(j, array)` with the smoothed `[R | z]` at every epoch
/// `j = N, N − 1, ..., 0` (about the error after that epoch's reset; `R` upper triangular).
fn sweep<S, F>(
    steps: &S,
    r: &DMatrix<f64>,
    z: &DVector<f64>,
    mut visit: F,
) -> Result<(), EstimatorError>
where
    S: Steps,
    F: FnMut(usize, &SweepArray) -> Result<(), EstimatorError>,
{
    let (n, nw, d) = (steps.state_len(), steps.noise_len(), steps.dynamic_len());
    let mut array = SweepArray::new(r, z, nw);
    let mut work = StepWork {
        phi_dyn: vec![0.0; d * d],
        general_rows: steps.general_transition_rows().min(d),
        decay: None,
        entries: Vec::with_capacity(n * nw),
        starred_inputs: Vec::with_capacity(nw),
        blocks: Vec::with_capacity(MULTIPLICATIVE_BLOCKS.len()),
        scratch: vec![0.0; array.stride],
        avx2: householder::has_avx2(),
    };
    for k in (0..steps.len()).rev() {
        visit(k + 1, &array)?;
        let dx_hat = steps.reset(k, &mut work.blocks);
        undo_reset_info(&mut array, dx_hat, &work.blocks);
        steps.transition(k, &mut work.phi_dyn);
        work.decay = steps.decay(k);
        steps.noise_entries(k, &mut work.entries);
        steps.starred_inputs(k, &mut work.starred_inputs);
        combine_with_step(&mut array, steps.starred(k), d, &mut work);
    }
    visit(0, &array)
}

// --- a general linear record (tests and the binding's srif_smooth) ---------------------------

/// A linear system's forward record for [`smooth_linear`]: per step `Φ` (n x n, general),
/// `E = Φ⁻¹ G` and the starred rows of the SRIF time update, and optionally the reset at the
/// step's end (`x⁻ = dx_hat + M x⁺`, `M` the identity outside 3 x 3 blocks).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinearRecord {
    state_len: usize,
    noise_len: usize,
    /// Row-major n x n per step.
    phi: Vec<f64>,
    /// Row-major n x nw per step.
    e: Vec<f64>,
    /// Row-major nw x (nw + n + 1) per step.
    starred: Vec<f64>,
    dx_hat: Vec<f64>,
    /// Blocks of `M⁻¹` per step (inverted once here rather than in every sweep).
    blocks: Vec<Vec<(usize, Matrix3<f64>)>>,
}

impl LinearRecord {
    pub fn new(state_len: usize, noise_len: usize) -> Self {
        Self {
            state_len,
            noise_len,
            ..Self::default()
        }
    }

    pub fn len(&self) -> usize {
        self.blocks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }

    /// Appends a step `x_{k+1} = Φ (x_k + E w_k)` with the starred rows its time update left
    /// (`TimeUpdateWork::starred`), without a reset.
    pub fn push_step<S: Storage<f64, Dyn, Dyn>>(
        &mut self,
        phi: &DMatrix<f64>,
        phi_inv_g: &DMatrix<f64>,
        starred: &Matrix<f64, Dyn, Dyn, S>,
    ) -> Result<(), EstimatorError> {
        let (n, nw) = (self.state_len, self.noise_len);
        let bad = |what: &str, shape: (usize, usize), expected: (usize, usize)| {
            Err(EstimatorError::Input(format!(
                "{what} of step {} has shape {shape:?}; expected {expected:?}",
                self.len()
            )))
        };
        if phi.shape() != (n, n) {
            return bad("phi", phi.shape(), (n, n));
        }
        if phi_inv_g.shape() != (n, nw) {
            return bad("phi_inv_g", phi_inv_g.shape(), (n, nw));
        }
        if starred.shape() != (nw, nw + n + 1) {
            return bad("the starred rows", starred.shape(), (nw, nw + n + 1));
        }
        let finite = phi.iter().chain(phi_inv_g.iter()).chain(starred.iter());
        if finite.into_iter().any(|v| !v.is_finite()) {
            return Err(EstimatorError::Input(format!(
                "step {} holds a number that is not finite; expected finite phi, g and starred \
                 rows",
                self.len()
            )));
        }
        // nalgebra stores columns: the transpose's storage is the row-major order.
        self.phi.extend_from_slice(phi.transpose().as_slice());
        self.e.extend_from_slice(phi_inv_g.transpose().as_slice());
        for i in 0..nw {
            self.starred.extend(starred.row(i).iter());
        }
        self.dx_hat.extend(std::iter::repeat_n(0.0, n));
        self.blocks.push(Vec::new());
        Ok(())
    }

    /// [`LinearRecord::push_step`] for `x_{k+1} = Φ x_k + G w_k`: solves for `E = Φ⁻¹ G`.
    pub fn push_step_general<S: Storage<f64, Dyn, Dyn>>(
        &mut self,
        phi: &DMatrix<f64>,
        g: &DMatrix<f64>,
        starred: &Matrix<f64, Dyn, Dyn, S>,
    ) -> Result<(), EstimatorError> {
        let n = self.state_len;
        if phi.shape() != (n, n) || g.nrows() != n {
            return Err(EstimatorError::Input(format!(
                "phi ({}, {}) and g ({}, {}) of step {}; expected ({n}, {n}) and ({n}, nw)",
                phi.nrows(),
                phi.ncols(),
                g.nrows(),
                g.ncols(),
                self.len()
            )));
        }
        let e = phi.clone().lu().solve(g).ok_or_else(|| {
            EstimatorError::Input(format!(
                "phi of step {} is singular; expected an invertible transition matrix",
                self.len()
            ))
        })?;
        self.push_step(phi, &e, starred)
    }

    /// Sets the reset at the end of the last step: `x⁻ = dx_hat + M x⁺`, `M` the identity
    /// outside `blocks` (first index, 3 x 3 block; disjoint, invertible).
    pub fn set_reset(
        &mut self,
        dx_hat: &DVector<f64>,
        blocks: &[(usize, Matrix3<f64>)],
    ) -> Result<(), EstimatorError> {
        let n = self.state_len;
        let k = self.len().checked_sub(1).ok_or_else(|| {
            EstimatorError::Input("set_reset before any step; expected a step first".to_string())
        })?;
        if dx_hat.len() != n || dx_hat.iter().any(|v| !v.is_finite()) {
            return Err(EstimatorError::Input(format!(
                "dx_hat has length {} or a non-finite number; expected {n} finite numbers",
                dx_hat.len()
            )));
        }
        let mut used = vec![false; n];
        for (offset, _) in blocks {
            let range = *offset..offset + 3;
            if range.end > n || used[range.clone()].iter().any(|u| *u) {
                return Err(EstimatorError::Input(format!(
                    "the reset block at {offset} is outside the {n} states or overlaps another; \
                     expected disjoint 3 x 3 blocks"
                )));
            }
            used[range].fill(true);
        }
        let inverse = inverse_blocks(blocks, n)?;
        self.dx_hat[k * n..(k + 1) * n].copy_from_slice(dx_hat.as_slice());
        self.blocks[k] = inverse;
        Ok(())
    }
}

impl Steps for LinearRecord {
    fn state_len(&self) -> usize {
        self.state_len
    }

    fn noise_len(&self) -> usize {
        self.noise_len
    }

    fn dynamic_len(&self) -> usize {
        self.state_len
    }

    fn len(&self) -> usize {
        self.blocks.len()
    }

    fn transition(&self, k: usize, phi_dyn: &mut [f64]) {
        let size = self.state_len * self.state_len;
        phi_dyn.copy_from_slice(&self.phi[k * size..(k + 1) * size]);
    }

    fn noise_entries(&self, k: usize, entries: &mut Vec<(usize, usize, f64)>) {
        let nw = self.noise_len;
        let size = self.state_len * nw;
        entries.clear();
        for (at, &value) in self.e[k * size..(k + 1) * size].iter().enumerate() {
            if value != 0.0 {
                entries.push((at / nw, at % nw, value));
            }
        }
    }

    fn starred(&self, k: usize) -> &[f64] {
        let size = self.noise_len * (self.noise_len + self.state_len + 1);
        &self.starred[k * size..(k + 1) * size]
    }

    fn starred_inputs(&self, _k: usize, inputs: &mut Vec<usize>) {
        inputs.clear();
        inputs.extend(0..self.noise_len);
    }

    fn reset(&self, k: usize, inverse_blocks: &mut Vec<(usize, Matrix3<f64>)>) -> &[f64] {
        inverse_blocks.clear();
        inverse_blocks.extend_from_slice(&self.blocks[k]);
        &self.dx_hat[k * self.state_len..(k + 1) * self.state_len]
    }
}

/// Smoothed estimates and covariances of a linear record, one per epoch `0 ..= N`.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearSmoothed {
    pub x: Vec<DVector<f64>>,
    pub covariance: Vec<DMatrix<f64>>,
}

/// Smooths a [`LinearRecord`] from the filter's final `[R | z]` (at epoch N, after its reset).
/// Epoch `j`'s estimate is about the error after that epoch's reset.
pub fn smooth_linear(
    record: &LinearRecord,
    final_r: &DMatrix<f64>,
    final_z: &DVector<f64>,
) -> Result<LinearSmoothed, EstimatorError> {
    let n = record.state_len;
    if final_r.shape() != (n, n) || final_z.len() != n {
        return Err(EstimatorError::Input(format!(
            "final_r has shape {:?} and final_z length {}; expected ({n}, {n}) and {n}",
            final_r.shape(),
            final_z.len()
        )));
    }
    let mut r = final_r.clone();
    let mut z = final_z.clone();
    triangularize_info(&mut r, &mut z)?;
    let epochs = record.len() + 1;
    let mut out = LinearSmoothed {
        x: vec![DVector::zeros(n); epochs],
        covariance: vec![DMatrix::zeros(n, n); epochs],
    };
    sweep(record, &r, &z, |j, array| {
        let (r, mut x) = array.to_parts();
        householder::solve_upper_triangular_in_place(&r, &mut x)?;
        householder::covariance_from_sqrt_info(&r, &mut out.covariance[j])?;
        out.x[j] = x;
        Ok(())
    })?;
    Ok(out)
}

/// Brings `[r | z]` to upper-triangular form (a no-op, bit for bit, when it already is, with a
/// non-negative diagonal) and refuses a singular `r`.
fn triangularize_info(r: &mut DMatrix<f64>, z: &mut DVector<f64>) -> Result<(), EstimatorError> {
    let n = r.nrows();
    if r.iter().chain(z.iter()).any(|v| !v.is_finite()) {
        return Err(EstimatorError::Input(
            "final_r or final_z holds a number that is not finite; expected finite numbers"
                .to_string(),
        ));
    }
    let mut array = DMatrix::zeros(n, n + 1);
    array.view_mut((0, 0), (n, n)).copy_from(r);
    array.column_mut(n).copy_from(z);
    householder::triangularize(&mut array, n)?;
    r.copy_from(&array.view((0, 0), (n, n)));
    z.copy_from(&array.column(n));
    if let Some(index) = (0..n).find(|&i| r[(i, i)] == 0.0) {
        return Err(EstimatorError::Linalg(LinalgError::Singular { index }));
    }
    Ok(())
}

// --- the estimator's record ------------------------------------------------------------------

/// The forward record as borrowed slices (row-major, time-major: what
/// `estimator_run(..., keep_record=True)` returns as `record_*` arrays), so the smoother can
/// read numpy's buffers without a copy. Layout per time update `k`: `phi_top` 6 x 16,
/// `phi_field` 1, `noise_span_s` `nw` (one per noise input), `dx_hat` 33, and `starred`
/// `nw + 33 + 1` numbers for each noise input with a positive span (see [`SmootherRecord`]).
#[derive(Clone, Copy, Debug)]
pub struct RecordView<'a> {
    pub noise_indices: &'a [usize],
    pub t_start_s: &'a [f64],
    pub t_end_s: &'a [f64],
    pub phi_top: &'a [f64],
    pub phi_field: &'a [f64],
    pub noise_span_s: &'a [f64],
    pub starred: &'a [f64],
    pub dx_hat: &'a [f64],
}

impl SmootherRecord {
    /// The record as the smoother reads it.
    pub fn view(&self) -> RecordView<'_> {
        RecordView {
            noise_indices: &self.noise_indices,
            t_start_s: &self.t_start_s,
            t_end_s: &self.t_end_s,
            phi_top: self.phi_top.as_flattened(),
            phi_field: &self.phi_field,
            noise_span_s: &self.noise_span_s,
            starred: &self.starred,
            dx_hat: self.dx_hat.as_flattened(),
        }
    }
}

/// The estimator's record as [`Steps`]: Φ = blockdiag(Φ_d, I) with Φ_d's last four rows
/// `[0 0 I 0; 0 0 0 1]`, E selecting the noise indices, and the filter's reset blocks.
struct EstimatorSteps<'a> {
    record: RecordView<'a>,
    /// Where each step's starred rows start in `record.starred`, and where the last ends.
    starred_start: Vec<usize>,
}

impl<'a> EstimatorSteps<'a> {
    fn new(record: RecordView<'a>) -> Self {
        let row_len = record.noise_indices.len() + ERROR_LEN + 1;
        let steps = record.t_end_s.len();
        let mut starred_start = Vec::with_capacity(steps + 1);
        let mut next = 0;
        starred_start.push(next);
        for k in 0..steps {
            next += starred_row_count(&record, k) * row_len;
            starred_start.push(next);
        }
        Self {
            record,
            starred_start,
        }
    }
}

/// How many noise inputs carried noise at step `k`: the starred rows the record keeps for it.
fn starred_row_count(record: &RecordView<'_>, k: usize) -> usize {
    let nw = record.noise_indices.len();
    record.noise_span_s[k * nw..(k + 1) * nw]
        .iter()
        .filter(|span| **span > 0.0)
        .count()
}

/// The blocks of `M⁻¹` for the filter's reset, `M = I + ½[δθ̂×]` in each rotation block with
/// a non-zero correction and `M = A(δq(δθ̂))ᵀ` in the rate's (the matrices that
/// `srif::fold_and_reset` multiplies `R` by on the right). In closed form: the rate's inverse
/// is `A` itself, and `(I + S)⁻¹ = I − (S − S²) / (1 + s²)` for `S = ½[δθ̂×]`, `s = |δθ̂| / 2`
/// (as `S³ = −s² S`): no general inversion per block and step.
pub fn estimator_reset_inverse_blocks(
    dx_hat: &[f64],
    inverse_blocks: &mut Vec<(usize, Matrix3<f64>)>,
) {
    inverse_blocks.clear();
    let theta_body = Vector3::new(dx_hat[DX_THETA], dx_hat[DX_THETA + 1], dx_hat[DX_THETA + 2]);
    if theta_body != Vector3::zeros() {
        let rotation = Quaternion::from_rotation_vector(&theta_body).to_dcm();
        inverse_blocks.push((DX_OMEGA, rotation));
    }
    for (_, offset) in MULTIPLICATIVE_BLOCKS {
        let theta = Vector3::new(dx_hat[offset], dx_hat[offset + 1], dx_hat[offset + 2]);
        if theta != Vector3::zeros() {
            let half = skew(&theta) * 0.5;
            let scale = 1.0 / (1.0 + 0.25 * theta.norm_squared());
            inverse_blocks.push((offset, Matrix3::identity() - (half - half * half) * scale));
        }
    }
}

impl Steps for EstimatorSteps<'_> {
    fn state_len(&self) -> usize {
        ERROR_LEN
    }

    fn noise_len(&self) -> usize {
        self.record.noise_indices.len()
    }

    fn dynamic_len(&self) -> usize {
        DYNAMIC_LEN
    }

    fn general_transition_rows(&self) -> usize {
        KINEMATIC_LEN
    }

    fn len(&self) -> usize {
        self.record.t_end_s.len()
    }

    fn transition(&self, k: usize, phi_dyn: &mut [f64]) {
        let top_len = KINEMATIC_LEN * DYNAMIC_LEN;
        phi_dyn[..top_len].copy_from_slice(&self.record.phi_top[k * top_len..(k + 1) * top_len]);
        phi_dyn[top_len..].fill(0.0);
        for i in KINEMATIC_LEN..DYNAMIC_LEN {
            phi_dyn[i * DYNAMIC_LEN + i] = 1.0;
        }
    }

    fn noise_entries(&self, k: usize, entries: &mut Vec<(usize, usize, f64)>) {
        entries.clear();
        let nw = self.record.noise_indices.len();
        let spans = &self.record.noise_span_s[k * nw..(k + 1) * nw];
        for (column, (&index, span)) in self.record.noise_indices.iter().zip(spans).enumerate() {
            if *span > 0.0 {
                entries.push((index, column, 1.0));
            }
        }
    }

    fn starred(&self, k: usize) -> &[f64] {
        &self.record.starred[self.starred_start[k]..self.starred_start[k + 1]]
    }

    fn starred_inputs(&self, k: usize, inputs: &mut Vec<usize>) {
        let nw = self.record.noise_indices.len();
        let spans = &self.record.noise_span_s[k * nw..(k + 1) * nw];
        inputs.clear();
        inputs.extend((0..nw).filter(|&j| spans[j] > 0.0));
    }

    fn reset(&self, k: usize, inverse_blocks: &mut Vec<(usize, Matrix3<f64>)>) -> &[f64] {
        let dx_hat = &self.record.dx_hat[k * ERROR_LEN..(k + 1) * ERROR_LEN];
        estimator_reset_inverse_blocks(dx_hat, inverse_blocks);
        dx_hat
    }

    fn decay(&self, k: usize) -> Option<(usize, usize, f64)> {
        let phi = self.record.phi_field[k];
        (phi != 1.0).then_some((DX_B_ERR, FIELD_ERROR_LEN, phi))
    }
}

/// The smoother's products at the filter's output times.
#[derive(Clone, Debug, PartialEq)]
pub struct SmoothedRun {
    pub t_s: Vec<f64>,
    /// Smoothed state `x_f ⊕ δx̂_s`, `x_f` the filter's (quaternions with `w >= 0`).
    pub x: Vec<[f64; STATE_LEN]>,
    /// 1-sigma of the error states, `sqrt(diag(R_s⁻¹ R_s⁻ᵀ))`.
    pub sigma: Vec<[f64; ERROR_LEN]>,
    /// `(x_s − x_f) / sqrt(σ_f² − σ_s²)` per output and state (NaN where unresolved); empty
    /// when no filter sigmas were given.
    pub consistency: Vec<[f64; ERROR_LEN]>,
    /// RMS of `consistency` per state over the outputs (NaN without any ratio).
    pub consistency_rms: [f64; ERROR_LEN],
}

fn input(message: String) -> EstimatorError {
    EstimatorError::Input(message)
}

/// Position of the first number that fails `ok`. The check runs over blocks of 256 without an
/// early exit inside a block, which the compiler vectorizes (a day's record is 30 million
/// numbers); only a block that fails is searched.
fn first_failing(values: &[f64], ok: impl Fn(f64) -> bool + Copy) -> Option<usize> {
    const BLOCK: usize = 256;
    values.chunks(BLOCK).enumerate().find_map(|(b, block)| {
        let all_ok = block.iter().fold(true, |all, v| all & ok(*v));
        (!all_ok).then(|| b * BLOCK + block.iter().position(|v| !ok(*v)).unwrap_or(0))
    })
}

/// Checks the record as a whole before any work; returns the epoch of each output time.
fn check_record(
    record: &RecordView<'_>,
    final_r: &SqrtInfo,
    output_t_s: &[f64],
    filter_x: &[f64],
    filter_sigma: Option<&[f64]>,
) -> Result<Vec<usize>, EstimatorError> {
    let steps = record.t_end_s.len();
    let nw = record.noise_indices.len();
    for (i, &index) in record.noise_indices.iter().enumerate() {
        let previous = i.checked_sub(1).map(|p| record.noise_indices[p]);
        if index >= ERROR_LEN || previous.is_some_and(|p| p >= index) {
            return Err(input(format!(
                "record_noise_indices[{i}] is {index}; expected increasing error-state indices \
                 below {ERROR_LEN}"
            )));
        }
    }
    let lengths = [
        ("record_t_start_s", record.t_start_s.len(), 1),
        ("record_phi_field", record.phi_field.len(), 1),
        (
            "record_phi_top",
            record.phi_top.len(),
            KINEMATIC_LEN * DYNAMIC_LEN,
        ),
        ("record_noise_span_s", record.noise_span_s.len(), nw),
        ("record_dx_hat", record.dx_hat.len(), ERROR_LEN),
    ];
    for (name, len, per_step) in lengths {
        if len != steps * per_step {
            return Err(input(format!(
                "{name} holds {len} numbers; expected {per_step} per time update for the {steps} \
                 time updates of record_t_end_s ({})",
                steps * per_step
            )));
        }
    }
    if let Some(k) = record
        .noise_span_s
        .iter()
        .position(|span| !(*span >= 0.0 && span.is_finite()))
    {
        return Err(input(format!(
            "record_noise_span_s[{}, {}] is {}; expected a finite span >= 0 s",
            k / nw,
            k % nw,
            record.noise_span_s[k]
        )));
    }
    let rows: usize = (0..steps).map(|k| starred_row_count(record, k)).sum();
    let row_len = nw + ERROR_LEN + 1;
    if record.starred.len() != rows * row_len {
        return Err(input(format!(
            "record_starred holds {} numbers; expected {row_len} for each of the {rows} noise \
             inputs that carried noise at a time update (record_noise_span_s > 0) ({})",
            record.starred.len(),
            rows * row_len
        )));
    }
    for k in 0..steps {
        let (t0, t1) = (record.t_start_s[k], record.t_end_s[k]);
        let joined = k == 0 || t0 == record.t_end_s[k - 1];
        if !(t0.is_finite() && t1.is_finite() && t1 > t0 && joined) {
            return Err(input(format!(
                "time update {k} runs from {t0} s to {t1} s; expected finite times, each update \
                 starting where the previous one ended and ending after it starts"
            )));
        }
    }
    for (name, values) in [
        ("record_phi_top", record.phi_top),
        ("record_phi_field", record.phi_field),
        ("record_starred", record.starred),
        ("record_dx_hat", record.dx_hat),
    ] {
        if let Some(i) = first_failing(values, f64::is_finite) {
            return Err(input(format!(
                "{name} holds {} at flat index {i}; expected finite numbers",
                values[i]
            )));
        }
    }
    if let Some(k) = record
        .phi_field
        .iter()
        .position(|p| !(*p > 0.0 && *p <= 1.0))
    {
        return Err(input(format!(
            "record_phi_field[{k}] is {}; expected a decay factor in (0, 1]",
            record.phi_field[k]
        )));
    }
    if filter_x.len() != output_t_s.len() * STATE_LEN {
        return Err(input(format!(
            "the filter states hold {} numbers; expected {} x {STATE_LEN} (one row per output \
             time)",
            filter_x.len(),
            output_t_s.len()
        )));
    }
    for (k, row) in filter_x.as_chunks::<STATE_LEN>().0.iter().enumerate() {
        // The row's name is only spelled out for the error sentence.
        if ReferenceState::from_array("", row).is_err() {
            ReferenceState::from_array(&format!("x[{k}]"), row)?;
        }
    }
    if final_r.iter().any(|v| !v.is_finite()) {
        return Err(input(
            "final_r holds a number that is not finite; expected a finite (25, 25) matrix"
                .to_string(),
        ));
    }
    if let Some(sigma) = filter_sigma {
        if sigma.len() != output_t_s.len() * ERROR_LEN {
            return Err(input(format!(
                "the filter sigmas hold {} numbers; expected {} x {ERROR_LEN} (one row per \
                 output time)",
                sigma.len(),
                output_t_s.len()
            )));
        }
        if let Some(i) = first_failing(sigma, |s| s > 0.0 && s.is_finite()) {
            return Err(input(format!(
                "filter sigma [{}, {}] ({}) is {}; expected positive finite numbers",
                i / ERROR_LEN,
                i % ERROR_LEN,
                ERROR_NAMES[i % ERROR_LEN],
                sigma[i]
            )));
        }
    }
    let mut epochs = Vec::with_capacity(output_t_s.len());
    let mut previous = f64::NEG_INFINITY;
    for (i, &t) in output_t_s.iter().enumerate() {
        let epoch = if steps == 0 {
            // Without time updates every output is at the start.
            Some(0)
        } else if t == record.t_start_s[0] {
            Some(0)
        } else {
            record
                .t_end_s
                .binary_search_by(|probe| probe.total_cmp(&t))
                .ok()
                .map(|k| k + 1)
        };
        match epoch {
            Some(j) if t >= previous => epochs.push(j),
            _ => {
                return Err(input(format!(
                    "output_t_s[{i}] is {t} s, which is not an epoch of the record at or after \
                     {previous} s; expected the filter's output times (the start or the end of a \
                     time update, non-decreasing)"
                )))
            }
        }
        previous = t;
    }
    Ok(epochs)
}

/// Output epochs per hand-over to the output thread: 128 copies of the upper triangle of
/// `[R | z]` (608 kB), so a day takes 675 hand-overs rather than one per epoch (each wakes the
/// worker through the kernel, see the filter's `SIGMA_CHUNK`).
const OUTPUT_CHUNK: usize = 128;

/// Numbers of `[R | z]`'s upper triangle as [`SweepArray::upper_info_rows`] gives it.
const fn packed_info_len(n: usize) -> usize {
    n * (n + 1) / 2 + n
}

/// One output epoch of the sweep as the output thread takes it: the outputs there and the
/// smoothed `[R | z]`'s upper triangle ([`SweepArray::upper_info_rows`]).
struct OutputEpoch<'a> {
    outputs: std::ops::Range<usize>,
    info: &'a [f64],
    simd: householder::Simd,
}

impl OutputEpoch<'_> {
    /// `R` (zeros below the diagonal) and `z`.
    fn r_and_z(&self) -> (SqrtInfo, ErrorVector) {
        let mut r = SqrtInfo::zeros();
        let mut z = ErrorVector::zeros();
        let mut start = 0;
        for i in 0..ERROR_LEN {
            let row = &self.info[start..start + ERROR_LEN + 1 - i];
            for (j, v) in row[..ERROR_LEN - i].iter().enumerate() {
                r[(i, i + j)] = *v;
            }
            z[i] = row[ERROR_LEN - i];
            start += row.len();
        }
        (r, z)
    }
}

/// Fills the smoothed outputs of one epoch (the last first) and adds their consistency
/// ratios to `rms`.
fn smoothed_outputs(
    epoch: &OutputEpoch,
    x_rows: &[[f64; STATE_LEN]],
    filter_sigma: Option<&[f64]>,
    x: &mut [[f64; STATE_LEN]],
    sigmas: &mut [[f64; ERROR_LEN]],
    consistency: &mut [[f64; ERROR_LEN]],
    rms: &mut ConsistencyRms,
) -> Result<(), EstimatorError> {
    let (mut r_fixed, mut dx) = epoch.r_and_z();
    householder::solve_upper_triangular_in_place(&r_fixed, &mut dx)?;
    // The sigmas and the consistency of the body-axes rate, as the filter reports them.
    let omega_ref_rad_s = match x_rows.get(epoch.outputs.start) {
        Some(x_ref) => Vector3::new(x_ref[X_OMEGA], x_ref[X_OMEGA + 1], x_ref[X_OMEGA + 2]),
        None => Vector3::zeros(),
    };
    rate_error_columns(&mut r_fixed, &omega_ref_rad_s, -1.0);
    let sigma = sigmas_from_sqrt_info_with(epoch.simd, &r_fixed)?;
    let mut dx_body = dx;
    let theta = dx.fixed_rows::<3>(DX_THETA).into_owned();
    dx_body
        .fixed_rows_mut::<3>(DX_OMEGA)
        .add_assign(&omega_ref_rad_s.cross(&theta));
    for i in epoch.outputs.clone().rev() {
        let x_ref = &x_rows[i];
        // x ⊕ 0 is x itself, bit for bit (⊕ would renormalize the quaternions).
        x[i] = if dx.iter().all(|v| *v == 0.0) {
            *x_ref
        } else {
            ReferenceState::from_array("x", x_ref)?.plus(&dx).to_array()
        };
        sigmas[i] = std::array::from_fn(|s| sigma[s]);
        if let Some(filter) = filter_sigma {
            let row = &filter[i * ERROR_LEN..(i + 1) * ERROR_LEN];
            let ratios: [f64; ERROR_LEN] =
                std::array::from_fn(|s| consistency_ratio(dx_body[s], row[s], sigma[s]));
            rms.add(&ratios);
            if let Some(slot) = consistency.get_mut(i) {
                *slot = ratios;
            }
        }
    }
    Ok(())
}

/// Smooths the filter's record and reports at `output_t_s`, which must be epochs of the record
/// (the filter's own output times are). `final_r` is the filter's final square-root
/// information (its z is zero). `filter_x` is the filter's state at the same outputs
/// (row-major K x 35): the reference at each output epoch (z = 0 after every fold), about
/// which the smoothed error is read, so `x_s = x_f ⊕ δx̂_s`. With `filter_sigma` (the filter's
/// 1-sigma there, K x 31) also the consistency ratios.
///
/// The record is checked as a whole first; the sweep then reads it in place and needs `O(1)`
/// memory besides the outputs. `per_epoch_consistency` keeps the ratios of every output
/// (`K x 31` numbers); without it only their RMS per state is kept.
pub fn smooth_record(
    record: &RecordView<'_>,
    final_r: &SqrtInfo,
    output_t_s: &[f64],
    filter_x: &[f64],
    filter_sigma: Option<&[f64]>,
    per_epoch_consistency: bool,
) -> Result<SmoothedRun, EstimatorError> {
    let epoch_of = check_record(record, final_r, output_t_s, filter_x, filter_sigma)?;
    let mut r = DMatrix::from_column_slice(ERROR_LEN, ERROR_LEN, final_r.as_slice());
    let mut z = DVector::zeros(ERROR_LEN);
    triangularize_info(&mut r, &mut z)?;
    let count = output_t_s.len();
    let mut out = SmoothedRun {
        t_s: output_t_s.to_vec(),
        x: vec![[0.0; STATE_LEN]; count],
        sigma: vec![[0.0; ERROR_LEN]; count],
        consistency: if filter_sigma.is_some() && per_epoch_consistency {
            vec![[f64::NAN; ERROR_LEN]; count]
        } else {
            Vec::new()
        },
        consistency_rms: [f64::NAN; ERROR_LEN],
    };
    let mut rms = ConsistencyRms::new(ERROR_LEN);
    let steps = EstimatorSteps::new(*record);
    let x_rows = filter_x.as_chunks::<STATE_LEN>().0;
    // The smoothed outputs (δx̂, sigmas, x ⊕ δx̂, the ratios) are read off each output epoch's
    // [R | z] and feed nothing back into the sweep: a second thread makes them from copies
    // while the sweep goes on. It takes the epochs in the sweep's order, so the ratios' sums
    // add up as before.
    let mut output_error = None;
    let record_len = packed_info_len(ERROR_LEN);
    let simd = householder::Simd::detect();
    let sweep_result = std::thread::scope(|scope| {
        let consume = |chunk: &Chunk<std::ops::Range<usize>>| {
            for (outputs, info) in chunk.records() {
                let epoch = OutputEpoch {
                    outputs: outputs.clone(),
                    info,
                    simd,
                };
                if let Err(error) = smoothed_outputs(
                    &epoch,
                    x_rows,
                    filter_sigma,
                    &mut out.x,
                    &mut out.sigma,
                    &mut out.consistency,
                    &mut rms,
                ) {
                    output_error = Some(error);
                    return false;
                }
            }
            true
        };
        let mut to_outputs = Offload::spawn(scope, OUTPUT_CHUNK, record_len, consume);
        // Outputs are filled from the back as the sweep passes their epochs.
        let mut pending = count;
        let result = sweep(&steps, &r, &z, |epoch, info| {
            if pending == 0 || epoch_of[pending - 1] != epoch {
                return Ok(());
            }
            let mut first = pending;
            while first > 0 && epoch_of[first - 1] == epoch {
                first -= 1;
            }
            let outputs = first..pending;
            pending = first;
            to_outputs
                .push(outputs, info.upper_info_rows())
                .map_err(|_| input("the smoother's output thread stopped".to_string()))
        });
        to_outputs.finish();
        result
    });
    // The output thread's error is about an epoch the sweep had passed before anything else.
    if let Some(error) = output_error {
        return Err(error);
    }
    sweep_result?;
    if filter_sigma.is_some() {
        let values = rms.rms();
        out.consistency_rms = std::array::from_fn(|s| values[s]);
    }
    Ok(out)
}

/// Smooths a [`FilterRun`] made with `keep_record`, at its output times, with the consistency
/// ratios against its output sigmas.
pub fn smooth_run(run: &FilterRun) -> Result<SmoothedRun, EstimatorError> {
    let record = run.record.as_ref().ok_or_else(|| {
        input(
            "the filter run has no smoother record; expected a run made with keep_record"
                .to_string(),
        )
    })?;
    if run.final_r.len() != ERROR_LEN * ERROR_LEN {
        return Err(input(format!(
            "final_r holds {} numbers; expected {ERROR_LEN} x {ERROR_LEN}",
            run.final_r.len()
        )));
    }
    let final_r = SqrtInfo::from_row_slice(&run.final_r);
    smooth_record(
        &record.view(),
        &final_r,
        &run.output_t_s,
        run.output_x.as_flattened(),
        Some(run.output_sigma.as_flattened()),
        true,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::state::DX_N_D;

    /// Reproducible numbers in [-0.5, 0.5) (a linear congruential sequence from `seed`).
    fn uniform_numbers(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    /// An upper-triangular `R` (n x n, diagonal in [1, 1.5)) and a `z` from `next`.
    fn random_info(n: usize, next: &mut impl FnMut() -> f64) -> (DMatrix<f64>, DVector<f64>) {
        let r = DMatrix::from_fn(n, n, |i, j| match (i, j) {
            (i, j) if i == j => 1.0 + next().abs(),
            (i, j) if i < j => next(),
            _ => 0.0,
        });
        let z = DVector::from_fn(n, |_, _| next());
        (r, z)
    }

    /// The blocked row-major kernel against the column-major reference of
    /// `crate::householder` on a padded array with zero rows inside the reduced part and
    /// trailing zero rows (the cases it skips), and `times_transition` against the full product.
    #[test]
    fn blocked_kernels_match_the_references() {
        let (m, width): (usize, usize) = (13, 15);
        let stride = width.next_multiple_of(LANES);
        let mut next = uniform_numbers(7);
        let mut a = vec![0.0; m * stride];
        for i in 0..m - 3 {
            if i != 4 {
                for j in 0..width {
                    a[i * stride + j] = next();
                }
            }
        }
        let mut reference = DMatrix::from_fn(m, width, |i, j| a[i * stride + j]);
        let mut w = vec![f64::NAN; stride];
        triangularize_rows(&mut a, m, stride, 10, &mut w);
        householder::triangularize(&mut reference, 10).unwrap();
        for i in 0..m {
            for j in 0..stride {
                let got = a[i * stride + j];
                let expected = if j < width { reference[(i, j)] } else { 0.0 };
                assert!(
                    (got - expected).abs() < 1e-13,
                    "({i}, {j}): {got} vs {expected}"
                );
            }
        }

        let (d, general) = (5, 2);
        let phi: Vec<f64> = (0..d * d)
            .map(|at| match (at / d, at % d) {
                (k, _) if k < general => next(),
                (k, c) => f64::from(u8::from(k == c)),
            })
            .collect();
        let mut row: Vec<f64> = (0..d + 2).map(|_| next()).collect();
        let expected: Vec<f64> = (0..d)
            .map(|c| (0..d).map(|k| row[k] * phi[k * d + c]).sum())
            .collect();
        let tail = row[d..].to_vec();
        times_transition(&mut row, &phi, general, &mut vec![0.0; d]);
        for c in 0..d {
            assert!((row[c] - expected[c]).abs() < 1e-15, "column {c}");
        }
        assert_eq!(row[d..], tail[..], "entries past d are not touched");
    }

    /// The step compiled for AVX2 gives the portable one's numbers bit for bit, on a step of
    /// the estimator's shape (upper-triangular R, general rows, decay, selection noise).
    #[test]
    fn the_avx2_step_is_the_portable_step_bit_for_bit() {
        if !householder::has_avx2() {
            // Only one build exists on this CPU: there is nothing to compare.
            eprintln!("no AVX2 on this CPU: the AVX2 build is not compared");
            return;
        }
        let (n, nw, d) = (ERROR_LEN, 6, DYNAMIC_LEN);
        let mut next = uniform_numbers(11);
        let (r, z) = random_info(n, &mut next);
        let mut array = SweepArray::new(&r, &z, nw);
        let starred: Vec<f64> = (0..nw * array.width).map(|_| next()).collect();
        let phi_dyn: Vec<f64> = (0..d * d)
            .map(|at| match (at / d, at % d) {
                (k, _) if k < KINEMATIC_LEN => next(),
                (k, c) => f64::from(u8::from(k == c)),
            })
            .collect();
        let stride = array.stride;
        let work = |avx2| StepWork {
            phi_dyn: phi_dyn.clone(),
            general_rows: KINEMATIC_LEN,
            decay: Some((DX_B_ERR, FIELD_ERROR_LEN, 0.99)),
            starred_inputs: (0..nw).collect(),
            entries: [6, 7, 8, 16, 17, 18]
                .iter()
                .enumerate()
                .map(|(column, &state)| (state, column, 1.0))
                .collect(),
            blocks: Vec::new(),
            scratch: vec![0.0; stride],
            avx2,
        };
        let mut portable = SweepArray::new(&r, &z, nw);
        for _ in 0..3 {
            combine_with_step(&mut portable, &starred, d, &mut work(false));
            combine_with_step(&mut array, &starred, d, &mut work(true));
        }
        let bits = |a: &SweepArray| a.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&array), bits(&portable));
    }

    /// A step where only the walks' inputs (0 – 2, on δn_d) or only the field's (3 – 5, on
    /// the field error) carried noise: the sweep given their starred rows alone (zeros in the
    /// others' places) gives the smoothed `[R | z]` of the sweep given all six rows, the
    /// others as the `[e_j | 0 | 0]` their time update leaves, bit for bit.
    #[test]
    fn a_step_keeps_the_same_information_without_the_rows_of_inputs_that_carried_no_noise() {
        let (n, nw, d) = (ERROR_LEN, 6, DYNAMIC_LEN);
        let mut next = uniform_numbers(12);
        let (r, z) = random_info(n, &mut next);
        let width = nw + n + 1;
        let phi_dyn: Vec<f64> = (0..d * d)
            .map(|at| match (at / d, at % d) {
                (k, _) if k < KINEMATIC_LEN => next(),
                (k, c) => f64::from(u8::from(k == c)),
            })
            .collect();
        for (due, first_state) in [(0..3, DX_N_D), (3..6, DX_B_ERR)] {
            // The due inputs' rows: upper triangular in their own noise columns, zero in the
            // others'; the others' rows e_j.
            let mut kept_rows = Vec::new();
            let mut all_rows = Vec::new();
            for j in 0..nw {
                let row: Vec<f64> = (0..width)
                    .map(|col| match col {
                        col if col < nw && due.contains(&j) && due.contains(&col) && col >= j => {
                            next()
                        }
                        col if col < nw && due.contains(&j) => 0.0,
                        col if col < nw => f64::from(u8::from(col == j)),
                        _ if due.contains(&j) => next(),
                        _ => 0.0,
                    })
                    .collect();
                if due.contains(&j) {
                    kept_rows.extend_from_slice(&row);
                }
                all_rows.extend(row);
            }
            let work = |inputs: Vec<usize>, stride| StepWork {
                phi_dyn: phi_dyn.clone(),
                general_rows: KINEMATIC_LEN,
                decay: Some((DX_B_ERR, FIELD_ERROR_LEN, 0.99)),
                entries: due
                    .clone()
                    .map(|column| (first_state + column - due.start, column, 1.0))
                    .collect(),
                starred_inputs: inputs,
                blocks: Vec::new(),
                scratch: vec![0.0; stride],
                avx2: false,
            };
            let mut kept = SweepArray::new(&r, &z, nw);
            let mut full = SweepArray::new(&r, &z, nw);
            let stride = kept.stride;
            combine_with_step(
                &mut kept,
                &kept_rows,
                d,
                &mut work(due.clone().collect(), stride),
            );
            combine_with_step(
                &mut full,
                &all_rows,
                d,
                &mut work((0..nw).collect(), stride),
            );
            let info = |a: &SweepArray| {
                (0..n)
                    .flat_map(|i| {
                        a.info_row(i)
                            .iter()
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>()
                    })
                    .collect::<Vec<_>>()
            };
            assert_eq!(info(&kept), info(&full), "inputs {due:?} due");
        }
    }
}
