//! Quaternion algebra on stacks of quaternions and vectors (scalar first, passive,
//! docs/conventions.md).

use crate::convert::*;
use attrecon_core::nalgebra::{Matrix3, Vector3};
use attrecon_core::quaternion::{is_rotation_matrix, ROTATION_MATRIX_TOLERANCE};
use attrecon_core::Quaternion;
use numpy::ndarray::Axis;
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyFloat;

/// p ⊗ q for scalar-first quaternions, defined so that A(p ⊗ q) = A(p) A(q).
///
/// p, q: (4,) or (N, 4); a single quaternion pairs with every row of the other. No unit-norm
/// check (the product is plain algebra). Returns (4,) or (N, 4).
#[pyfunction]
pub(crate) fn quat_multiply<'py>(
    py: Python<'py>,
    p: ArrayIn<'py>,
    q: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (p_rows, p_single) = rows("p", p.as_array(), 4, "quaternion")?;
    let (q_rows, q_single) = rows("q", q.as_array(), 4, "quaternion")?;
    let n = paired_len(("p", "q"), p_rows.nrows(), q_rows.nrows(), "quaternions")?;
    let mut out = Vec::with_capacity(4 * n);
    for i in 0..n {
        out.extend_from_slice(
            &quat_row(&p_rows, i)
                .multiply(&quat_row(&q_rows, i))
                .to_array(),
        );
    }
    stacked_output(py, out, n, &[4], p_single && q_single)
}

/// Attitude matrices A(q) (passive: x_b = A(q_b_a) x_a) of unit quaternions.
///
/// q: (4,) or (N, 4), unit norm. Returns (3, 3) or (N, 3, 3).
#[pyfunction]
pub(crate) fn quat_to_dcm<'py>(
    py: Python<'py>,
    q: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (q_rows, single) = rows("q", q.as_array(), 4, "quaternion")?;
    let n = q_rows.nrows();
    let mut out = Vec::with_capacity(9 * n);
    for i in 0..n {
        let m = unit_quat_row("q", &q_rows, single, i)?.to_dcm();
        for r in 0..3 {
            for c in 0..3 {
                out.push(m[(r, c)]);
            }
        }
    }
    stacked_output(py, out, n, &[3, 3], single)
}

/// Unit quaternions (canonical sign w >= 0) of attitude matrices, by Shepperd's method.
///
/// m: (3, 3) or (N, 3, 3) proper rotation matrices (orthonormal to 1e-6, determinant > 0).
/// Returns (4,) or (N, 4).
#[pyfunction]
pub(crate) fn dcm_to_quat<'py>(
    py: Python<'py>,
    m: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (stack, single) = matrices("m", m.as_array())?;
    let n = stack.len_of(Axis(0));
    let mut out = Vec::with_capacity(4 * n);
    for i in 0..n {
        let dcm = Matrix3::from_fn(|r, c| stack[[i, r, c]]);
        if !is_rotation_matrix(&dcm, ROTATION_MATRIX_TOLERANCE) {
            let which = if single {
                "m".to_string()
            } else {
                format!("m[{i}]")
            };
            return Err(value_error(format!(
                "{which} is not a rotation matrix; expected M^T M = I to within \
                 {ROTATION_MATRIX_TOLERANCE:e} and det M > 0 (det M = {:.9})",
                dcm.determinant()
            )));
        }
        out.extend_from_slice(&Quaternion::from_dcm(&dcm).to_array());
    }
    stacked_output(py, out, n, &[4], single)
}

/// A(q) v: frame-a components v_a in, frame-b components out, for q = q_b_a.
///
/// q: (4,) or (N, 4), unit norm; v: (3,) or (N, 3); a single one pairs with every row of the
/// other. Returns (3,) or (N, 3).
#[pyfunction]
pub(crate) fn quat_rotate<'py>(
    py: Python<'py>,
    q: ArrayIn<'py>,
    v: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (q_rows, q_single) = rows("q", q.as_array(), 4, "quaternion")?;
    let (v_rows, v_single) = rows("v", v.as_array(), 3, "vector")?;
    let n = paired_len(("q", "v"), q_rows.nrows(), v_rows.nrows(), "rows")?;
    let mut out = Vec::with_capacity(3 * n);
    for i in 0..n {
        let quat = unit_quat_row("q", &q_rows, q_single, i)?;
        let k = pick(v_rows.nrows(), i);
        let x_a = Vector3::new(v_rows[[k, 0]], v_rows[[k, 1]], v_rows[[k, 2]]);
        out.extend_from_slice(quat.rotate(&x_a).as_slice());
    }
    stacked_output(py, out, n, &[3], q_single && v_single)
}

/// Principal angle in degrees, in [0, 180], of qa ⊗ qb^-1 (the attitude error between two
/// solutions); insensitive to the sign of either quaternion.
///
/// qa, qb: (4,) or (N, 4), unit norm; a single one pairs with every row of the other.
/// Returns a float for two single quaternions, else an (N,) array.
#[pyfunction]
pub(crate) fn quat_angle_deg<'py>(
    py: Python<'py>,
    qa: ArrayIn<'py>,
    qb: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyAny>> {
    let (a_rows, a_single) = rows("qa", qa.as_array(), 4, "quaternion")?;
    let (b_rows, b_single) = rows("qb", qb.as_array(), 4, "quaternion")?;
    let n = paired_len(("qa", "qb"), a_rows.nrows(), b_rows.nrows(), "quaternions")?;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let a = unit_quat_row("qa", &a_rows, a_single, i)?;
        let b = unit_quat_row("qb", &b_rows, b_single, i)?;
        out.push(a.angle_to(&b).to_degrees());
    }
    if a_single && b_single {
        Ok(PyFloat::new(py, out[0]).into_any())
    } else {
        Ok(stacked_output(py, out, n, &[], false)?.into_any())
    }
}
