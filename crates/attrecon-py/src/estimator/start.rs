//! The deterministic start's pieces: TRIAD with its covariance, the rate from two fixes.

use super::config::fixed_vector;
use crate::convert::*;
use crate::errors::estimator_error;
use attrecon_core::estimator::start;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

/// TRIAD: q_body_gcrs (4,) with A primary_gcrs = primary_body exactly and the secondary in the
/// plane of the two body vectors (each (3,), any length). With primary_sigma_rad and
/// secondary_sigma_rad (the 1-sigma direction error of each body vector, per axis) also the
/// attitude error covariance (3, 3) in body axes (rad^2), else None. A start from the Sun and
/// the nadir direction is the same call with the nadir as the secondary.
#[pyfunction]
#[pyo3(signature = (
    primary_body, primary_gcrs, secondary_body, secondary_gcrs,
    primary_sigma_rad = None, secondary_sigma_rad = None
))]
#[allow(clippy::type_complexity)]
pub(crate) fn triad<'py>(
    py: Python<'py>,
    primary_body: ArrayIn<'py>,
    primary_gcrs: ArrayIn<'py>,
    secondary_body: ArrayIn<'py>,
    secondary_gcrs: ArrayIn<'py>,
    primary_sigma_rad: Option<f64>,
    secondary_sigma_rad: Option<f64>,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Option<Bound<'py, PyArray2<f64>>>)> {
    let b1 = fixed_vector("primary_body", &primary_body, "a direction")?;
    let r1 = fixed_vector("primary_gcrs", &primary_gcrs, "a direction")?;
    let b2 = fixed_vector("secondary_body", &secondary_body, "a direction")?;
    let r2 = fixed_vector("secondary_gcrs", &secondary_gcrs, "a direction")?;
    let q = start::triad(&b1, &r1, &b2, &r2).map_err(estimator_error)?;
    let covariance = match (primary_sigma_rad, secondary_sigma_rad) {
        (None, None) => None,
        (Some(s1), Some(s2)) => {
            if !(s1 >= 0.0 && s2 >= 0.0 && s1.is_finite() && s2.is_finite()) {
                return Err(value_error(format!(
                    "primary_sigma_rad is {s1} and secondary_sigma_rad {s2}; expected finite \
                     numbers >= 0"
                )));
            }
            let p = start::triad_covariance_body_rad2(&b1, &b2, s1, s2).map_err(estimator_error)?;
            Some(Array2::from_shape_fn((3, 3), |(i, j)| p[(i, j)]).into_pyarray(py))
        }
        _ => {
            return Err(value_error(
                "only one of primary_sigma_rad and secondary_sigma_rad was given; expected \
                 both or neither"
                    .to_string(),
            ))
        }
    };
    Ok((
        Array1::from(q.to_array().to_vec()).into_pyarray(py),
        covariance,
    ))
}

/// The body rate (3,) rad/s from two attitude fixes q1 at t1_s and q2 at t2_s > t1_s:
/// rotvec(q2 ⊗ q1^-1) / (t2 - t1); the turn between them must stay below half a revolution.
#[pyfunction]
pub(crate) fn rate_from_fixes<'py>(
    py: Python<'py>,
    q1_body_gcrs: ArrayIn<'py>,
    t1_s: f64,
    q2_body_gcrs: ArrayIn<'py>,
    t2_s: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (q1_rows, single1) = rows("q1_body_gcrs", q1_body_gcrs.as_array(), 4, "quaternion")?;
    let (q2_rows, single2) = rows("q2_body_gcrs", q2_body_gcrs.as_array(), 4, "quaternion")?;
    if !(single1 && single2) {
        return Err(value_error(
            "q1_body_gcrs and q2_body_gcrs must each be one (4,) quaternion".to_string(),
        ));
    }
    let q1 = unit_quat_row("q1_body_gcrs", &q1_rows, true, 0)?;
    let q2 = unit_quat_row("q2_body_gcrs", &q2_rows, true, 0)?;
    let omega = start::rate_from_fixes(&q1, t1_s, &q2, t2_s).map_err(estimator_error)?;
    Ok(Array1::from(omega.as_slice().to_vec()).into_pyarray(py))
}
