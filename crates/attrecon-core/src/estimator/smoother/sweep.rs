//! The smoother's backward sweep over any record that reads as [`Steps`], its array and the
//! row-major Householder kernel it triangularizes with.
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

use super::reset::{undo_reset_info, RelabelingUndo};
use crate::estimator::state::MULTIPLICATIVE_BLOCKS;
use crate::estimator::EstimatorError;
use crate::householder;
use nalgebra::{DMatrix, DVector, Matrix3};

/// Columns per block of the row updates in [`triangularize_rows`]; the array's row stride is a
/// multiple of it.
const LANES: usize = 4;

/// Householder triangularization, in place, of the columns `first..n_reduce` of the row-major
/// `m x stride` array `a` (Bierman's reflections from the left, right-hand sides carried; the
/// columns before `first` must be triangular already, as all-zero columns are), each
/// reflection limited to the rows from the pivot to the last non-zero of its column and
/// skipping zero rows in between. Those rows are left alone by the reflection anyway, so the
/// result is that of a full triangularization (up to the order of roundings) at the cost of
/// the non-zero part: for the smoother's 39 x 40 array (six noise inputs, 33 states), the dense
/// 25-row corner over the noise inputs and the states their noise reaches. Row-major,
/// because the columns are short and the rows long: each reflection is then a few contiguous
/// row updates. The diagonal comes out non-negative, as in [`crate::householder`]; `w` is
/// scratch of at least `stride` numbers.
///
/// `stride` must be a multiple of [`LANES`]: the row updates of column j's reflection run in
/// whole blocks of `LANES` from the block holding column j + 1, without a scalar remainder
/// loop (the rows are only tens of numbers long, so the remainders and loop set-up cost as
/// much as the blocks). The columns this adds before j + 1 are zero in the rows below j and
/// stay zero; column j is overwritten with its final value after the update, and every other
/// column is computed exactly as without the blocks.
#[inline(always)]
fn triangularize_rows(
    a: &mut [f64],
    m: usize,
    stride: usize,
    first: usize,
    n_reduce: usize,
    w: &mut [f64],
) {
    debug_assert!(stride.is_multiple_of(LANES) && a.len() >= m * stride);
    for j in first..n_reduce.min(m) {
        let last = last_non_zero(a, stride, j, m).unwrap_or(j);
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

/// The last row below `j` (from `j + 1` to `m - 1`) whose entry in column `j` is not zero,
/// looking from the bottom.
#[inline(always)]
fn last_non_zero(a: &[f64], stride: usize, j: usize, m: usize) -> Option<usize> {
    if j + 1 >= m {
        return None;
    }
    let mut column = a[(j + 1) * stride..m * stride]
        .chunks_exact(stride)
        .map(|row| row[j]);
    column.rposition(|v| v != 0.0).map(|k| j + 1 + k)
}

/// What the sweep reads of forward step `k` (epoch `k` to epoch `k + 1`).
pub(super) trait Steps {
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
    /// The reset at epoch `k + 1`: fills the blocks of `M⁻¹` where `M` is not the identity and
    /// the relabeled reset's part where the filter used one, and returns `dx_hat` (n
    /// numbers). The sweep asks for each step's reset once, from the last step back.
    fn reset(
        &mut self,
        k: usize,
        inverse_blocks: &mut Vec<(usize, Matrix3<f64>)>,
        relabeling: &mut Option<RelabelingUndo>,
    ) -> Result<&[f64], EstimatorError>;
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
pub(super) struct SweepArray {
    pub(super) n: usize,
    nw: usize,
    width: usize,
    stride: usize,
    data: Vec<f64>,
}

impl SweepArray {
    pub(super) fn new(r: &DMatrix<f64>, z: &DVector<f64>, nw: usize) -> Self {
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
    pub(super) fn info_row(&self, i: usize) -> &[f64] {
        let start = (self.nw + i) * self.stride + self.nw;
        &self.data[start..start + self.n + 1]
    }

    /// The upper triangle of `[R | z]`, row by row: row `i` from column `i` to `z`
    /// ([`packed_info_len`] numbers in all).
    ///
    /// [`packed_info_len`]: super::outputs::packed_info_len
    pub(super) fn upper_info_rows(&self) -> impl Iterator<Item = &[f64]> {
        (0..self.n).map(move |i| {
            let start = (self.nw + i) * self.stride + self.nw;
            &self.data[start + i..start + self.n + 1]
        })
    }

    pub(super) fn info_row_mut(&mut self, i: usize) -> &mut [f64] {
        let start = (self.nw + i) * self.stride + self.nw;
        &mut self.data[start..start + self.n + 1]
    }

    fn r(&self, i: usize, j: usize) -> f64 {
        self.info_row(i)[j]
    }

    fn z(&self, i: usize) -> f64 {
        self.info_row(i)[self.n]
    }

    pub(super) fn to_parts(&self) -> (DMatrix<f64>, DVector<f64>) {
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
    relabeling: Option<RelabelingUndo>,
    scratch: Vec<f64>,
    /// The CPU has AVX2 (see [`combine_with_step`]).
    avx2: bool,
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
    let (_, lower) = a[..m * stride].split_at_mut(nw * stride);
    for (i, row) in lower.chunks_exact_mut(stride).enumerate() {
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
    // Without noise the noise columns are zero throughout, their reductions nothing.
    let quiet = inputs.is_empty() && work.entries.is_empty();
    let first = if quiet { nw } else { 0 };
    triangularize_rows(a, m, stride, first, nw + n, &mut work.scratch);
}

/// The backward sweep: calls `visit(j, array)` with the smoothed `[R | z]` at every epoch
/// `j = N, N − 1, ..., 0` (about the error after that epoch's reset; `R` upper triangular).
pub(super) fn sweep<S, F>(
    steps: &mut S,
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
        relabeling: None,
        scratch: vec![0.0; array.stride],
        avx2: householder::has_avx2(),
    };
    for k in (0..steps.len()).rev() {
        visit(k + 1, &array)?;
        let dx_hat = steps.reset(k, &mut work.blocks, &mut work.relabeling)?;
        undo_reset_info(
            &mut array,
            dx_hat,
            &work.blocks,
            work.relabeling.as_ref(),
            work.avx2,
        );
        steps.transition(k, &mut work.phi_dyn);
        work.decay = steps.decay(k);
        steps.noise_entries(k, &mut work.entries);
        steps.starred_inputs(k, &mut work.starred_inputs);
        combine_with_step(&mut array, steps.starred(k), d, &mut work);
    }
    visit(0, &array)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::state::{
        DX_B_ERR, DX_N_D, DYNAMIC_LEN, ERROR_LEN, FIELD_ERROR_LEN, KINEMATIC_LEN,
    };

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
        triangularize_rows(&mut a, m, stride, 0, 10, &mut w);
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
            relabeling: None,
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
                relabeling: None,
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
