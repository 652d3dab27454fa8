//! The filter's reference resets undone on the smoothed information: with
//! `δx⁻ = dx_hat + M δx⁺`, `[R | z]` about `δx⁺` becomes `[R M⁻¹ | z + R M⁻¹ dx_hat]` about
//! `δx⁻`; and the blocks of `M⁻¹`, in closed form for the estimator's reset, with the
//! relabeled reset's part (`M' = M (I + K Wᵀ)`, estimator::relabeling) where the filter used it.
//! docs/models/estimator.md ("Fold and reset", "Smoother") has the maths.

use super::input;
use super::sweep::SweepArray;
use crate::estimator::relabeling::{RelabelingReset, CORRECTED_ROWS, CORRECTION_ROW_COUNT};
use crate::estimator::srif::reset_block_inverse;
use crate::estimator::state::{
    DX_OMEGA, DX_THETA, DX_THETA_HOR, DX_THETA_SUN, ERROR_LEN, MULTIPLICATIVE_BLOCKS,
};
use crate::estimator::EstimatorError;
use crate::quaternion::Quaternion;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// The relabeled reset's part of a fold's `M'⁻¹ = (I + K Wᵀ)⁻¹ M⁻¹`: `K`'s rows (each padded to
/// four numbers, a register's width) and the matrix that takes each row's `R_i K` into the sun
/// sensor's columns.
#[derive(Clone, Copy, Debug)]
pub struct RelabelingUndo {
    k_rows: [(usize, [f64; 4]); CORRECTION_ROW_COUNT],
    undo: Matrix3<f64>,
}

impl RelabelingUndo {
    /// Refuses a fold whose `I + Wᵀ K` is singular (no filter's fold is).
    pub fn new(reset: RelabelingReset) -> Result<Self, EstimatorError> {
        let undo = reset.undo_matrix().ok_or_else(|| {
            input(
                "a relabeled reset cannot be undone (I + Wᵀ K is singular); expected the \
                 corrections of a filter's fold"
                    .to_string(),
            )
        })?;
        let k_rows = reset.k_rows.map(|(row, [a, b, c])| (row, [a, b, c, 0.0]));
        Ok(Self { k_rows, undo })
    }
}

/// `R_i K` for the rows `i` below `rows` of the array's `R` (upper triangular), its three
/// numbers in the first three of four: four rows at a time, their sums side by side (each over
/// K's rows in order), from the first of K's rows that the block's first row meets (those
/// before add exact zeros). Built for AVX2 inside [`undo_reset_info`]'s AVX2 build.
#[inline(always)]
fn sqrt_info_times_k(
    array: &SweepArray,
    k_rows: &[(usize, [f64; 4]); CORRECTION_ROW_COUNT],
    rows: usize,
) -> [[f64; 4]; CORRECTED_ROWS] {
    let mut r_k = [[0.0; 4]; CORRECTED_ROWS];
    for (block, sums) in r_k[..rows].chunks_mut(4).enumerate() {
        let first_row = 4 * block;
        let block_rows: [&[f64]; 4] =
            std::array::from_fn(|r| array.info_row((first_row + r).min(rows - 1)));
        let first = k_rows.partition_point(|(j, _)| *j < first_row);
        for &(j, k_j) in &k_rows[first..] {
            for (sum, row) in sums.iter_mut().zip(block_rows) {
                let r_ij = row[j];
                for (s, k) in sum.iter_mut().zip(k_j) {
                    *s += r_ij * k;
                }
            }
        }
    }
    r_k
}

/// Maps `[R | z]` about the error after a reset, `δx⁺`, to the error before it: with
/// `δx⁻ = dx_hat + M δx⁺`, `R δx⁺ = z − v` becomes `(R M⁻¹) δx⁻ = z + R M⁻¹ dx_hat − v`.
/// `inverse_blocks` are the blocks of `M⁻¹` (first index, 3 x 3 block, inside the states);
/// with `relabeling`, `R (I + K Wᵀ)⁻¹` comes first (row by row, in the sun sensor's
/// columns). `R` must be upper triangular (only the rows down to a block's end meet its
/// columns). Compiled a second time for AVX2, chosen by `avx2` (the same operations in the
/// same order: the same numbers, bit for bit).
pub(super) fn undo_reset_info(
    array: &mut SweepArray,
    dx_hat: &[f64],
    inverse_blocks: &[(usize, Matrix3<f64>)],
    relabeling: Option<&RelabelingUndo>,
    avx2: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is set only where the CPU has AVX2.
        unsafe { undo_reset_info_avx2(array, dx_hat, inverse_blocks, relabeling) };
        return;
    }
    let _ = avx2;
    undo_reset_info_portable(array, dx_hat, inverse_blocks, relabeling);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn undo_reset_info_avx2(
    array: &mut SweepArray,
    dx_hat: &[f64],
    inverse_blocks: &[(usize, Matrix3<f64>)],
    relabeling: Option<&RelabelingUndo>,
) {
    undo_reset_info_portable(array, dx_hat, inverse_blocks, relabeling);
}

/// How far left of its diagonal a row of `R M'⁻¹` can have entries: two columns inside a 3 x 3
/// block of `M⁻¹`, and five in the horizon sensor's rows, which the relabeled reset's undoing
/// fills in the sun sensor's columns.
const LEFT_OF_DIAGONAL: usize = DX_THETA_HOR + 2 - DX_THETA_SUN;

#[inline(always)]
fn undo_reset_info_portable(
    array: &mut SweepArray,
    dx_hat: &[f64],
    inverse_blocks: &[(usize, Matrix3<f64>)],
    relabeling: Option<&RelabelingUndo>,
) {
    let n = array.n;
    if let Some(relabeling) = relabeling {
        // Each row's R_i K first, then the sun sensor's columns.
        let rows = CORRECTED_ROWS.min(n);
        let r_k = sqrt_info_times_k(array, &relabeling.k_rows, rows);
        for (i, g) in r_k[..rows].iter().enumerate() {
            let change = nalgebra::RowVector3::new(g[0], g[1], g[2]) * relabeling.undo;
            let row = array.info_row_mut(i);
            for c in 0..3 {
                row[DX_THETA_SUN + c] += change[c];
            }
        }
    }
    for &(offset, m_inv) in inverse_blocks {
        // The relabeled reset's undoing fills the sun sensor's columns down to the horizon's
        // rows.
        let rows = match (offset, relabeling) {
            (DX_THETA_SUN, Some(_)) => CORRECTED_ROWS,
            _ => offset + 3,
        };
        for i in 0..rows {
            let row = &mut array.info_row_mut(i)[offset..offset + 3];
            let mapped = nalgebra::RowVector3::new(row[0], row[1], row[2]) * m_inv;
            row.copy_from_slice(mapped.as_slice());
        }
    }
    if dx_hat.iter().any(|v| *v != 0.0) {
        for i in 0..n {
            // The entries further left are exact zeros, whose products add nothing.
            let first = i.saturating_sub(LEFT_OF_DIAGONAL);
            let row = array.info_row_mut(i);
            debug_assert!(row[..first].iter().all(|v| *v == 0.0), "row {i} of R M⁻¹");
            let shift: f64 = row[first..n]
                .iter()
                .zip(&dx_hat[first..])
                .map(|(r, d)| r * d)
                .sum();
            row[n] += shift;
        }
    }
}

/// The blocks of `M⁻¹` from those of `M`, refusing one outside the states or singular.
pub(super) fn inverse_blocks(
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
/// [`estimator_reset_inverse_blocks`] gives them, and `relabeling` the relabeled reset's part
/// when the filter used it; `r` upper triangular. The result is no longer triangular inside
/// the blocks.
pub fn undo_reset(
    r: &mut DMatrix<f64>,
    z: &mut DVector<f64>,
    dx_hat: &[f64],
    inverse_blocks: &[(usize, Matrix3<f64>)],
    relabeling: Option<&RelabelingReset>,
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
    if relabeling.is_some() && n != ERROR_LEN {
        return Err(input(format!(
            "a relabeled reset needs the estimator's {ERROR_LEN} states; got {n}"
        )));
    }
    let relabeling = relabeling.copied().map(RelabelingUndo::new).transpose()?;
    let mut array = SweepArray::new(r, z, 0);
    undo_reset_info(
        &mut array,
        dx_hat,
        inverse_blocks,
        relabeling.as_ref(),
        crate::householder::has_avx2(),
    );
    (*r, *z) = array.to_parts();
    Ok(())
}

/// The blocks of `M⁻¹` for the filter's reset, `M = I + ½[δθ̂×]` in each rotation block with
/// a non-zero correction and `M = A(δq(δθ̂))ᵀ` in the rate's (the matrices that
/// `srif::fold_and_reset` multiplies `R` by on the right). In closed form: the rate's inverse
/// is `A` itself, the rotations' [`reset_block_inverse`]: no general inversion per block and
/// step.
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
            inverse_blocks.push((offset, reset_block_inverse(&theta)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::relabeling::CORRECTION_ROWS;

    /// Reproducible numbers in [-0.5, 0.5) (a linear congruential sequence from `seed`).
    fn uniform_numbers(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn sqrt_info_times_k_avx2(
        array: &SweepArray,
        k_rows: &[(usize, [f64; 4]); CORRECTION_ROW_COUNT],
        rows: usize,
    ) -> [[f64; 4]; CORRECTED_ROWS] {
        sqrt_info_times_k(array, k_rows, rows)
    }

    /// [`sqrt_info_times_k`] as the portable build or, with `avx2`, as the AVX2 build makes it.
    fn sqrt_info_times_k_built(
        array: &SweepArray,
        k_rows: &[(usize, [f64; 4]); CORRECTION_ROW_COUNT],
        rows: usize,
        avx2: bool,
    ) -> [[f64; 4]; CORRECTED_ROWS] {
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: called with `avx2` only where the CPU has AVX2.
            return unsafe { sqrt_info_times_k_avx2(array, k_rows, rows) };
        }
        sqrt_info_times_k(array, k_rows, rows)
    }

    /// `R K` on the corrected rows of a random upper-triangular `R` (with noise columns in
    /// front, as the sweep's array has them): the AVX2 build against the portable one bit for
    /// bit, and both against the dense product.
    #[test]
    fn the_blocked_r_k_is_the_dense_product() {
        let mut next = uniform_numbers(11);
        let r = DMatrix::from_fn(ERROR_LEN, ERROR_LEN, |i, j| match (i, j) {
            (i, j) if i == j => 1.0 + next().abs(),
            (i, j) if i < j => next(),
            _ => 0.0,
        });
        let z = DVector::from_fn(ERROR_LEN, |_, _| next());
        let array = SweepArray::new(&r, &z, 6);
        let rows = CORRECTION_ROWS
            .iter()
            .flat_map(|&(first, count)| first..first + count);
        let mut k_rows = [(0, [0.0; 4]); CORRECTION_ROW_COUNT];
        let mut k = DMatrix::<f64>::zeros(ERROR_LEN, 3);
        for (slot, j) in k_rows.iter_mut().zip(rows) {
            let values = [next(), next(), next()];
            *slot = (j, [values[0], values[1], values[2], 0.0]);
            for c in 0..3 {
                k[(j, c)] = values[c];
            }
        }
        let dense = &r * &k;
        let portable = sqrt_info_times_k_built(&array, &k_rows, CORRECTED_ROWS, false);
        for (i, got) in portable.iter().enumerate() {
            for c in 0..3 {
                assert!((got[c] - dense[(i, c)]).abs() < 1e-14, "({i}, {c})");
            }
        }
        if crate::householder::has_avx2() {
            let avx2 = sqrt_info_times_k_built(&array, &k_rows, CORRECTED_ROWS, true);
            let bits = |m: &[[f64; 4]; CORRECTED_ROWS]| {
                m.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>()
            };
            assert_eq!(bits(&portable), bits(&avx2));
        }
    }
}
