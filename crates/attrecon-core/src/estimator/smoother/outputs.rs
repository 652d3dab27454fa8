//! The smoothed products at an output epoch, made on the output thread from a copy of the
//! epoch's `[R | z]`: `δx̂_s`, the 1-sigma values, `x_f ⊕ δx̂_s` and the consistency ratios.
//! docs/models/estimator.md ("Smoother") has the maths.

use super::consistency::{consistency_ratio, ConsistencyRms};
use crate::estimator::srif::sigmas_from_sqrt_info_with;
use crate::estimator::state::{
    rate_error_columns, ErrorVector, ReferenceState, SqrtInfo, DX_OMEGA, DX_THETA, ERROR_LEN,
    STATE_LEN, X_OMEGA,
};
use crate::estimator::EstimatorError;
use crate::householder;
use nalgebra::Vector3;
use std::ops::AddAssign;

/// Output epochs per hand-over to the output thread: 128 copies of the upper triangle of
/// `[R | z]` (608 kB), so a day takes 675 hand-overs rather than one per epoch (each wakes the
/// worker through the kernel, see the filter's `SIGMA_CHUNK`).
pub(super) const OUTPUT_CHUNK: usize = 128;

/// Numbers of `[R | z]`'s upper triangle as [`SweepArray::upper_info_rows`] gives it.
///
/// [`SweepArray::upper_info_rows`]: super::sweep::SweepArray::upper_info_rows
pub(super) const fn packed_info_len(n: usize) -> usize {
    n * (n + 1) / 2 + n
}

/// One output epoch of the sweep as the output thread takes it: the outputs there and the
/// smoothed `[R | z]`'s upper triangle ([`SweepArray::upper_info_rows`]).
///
/// [`SweepArray::upper_info_rows`]: super::sweep::SweepArray::upper_info_rows
pub(super) struct OutputEpoch<'a> {
    pub(super) outputs: std::ops::Range<usize>,
    pub(super) info: &'a [f64],
    pub(super) simd: householder::Simd,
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
pub(super) fn smoothed_outputs(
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
