//! `attrecon._core`: the Python face of attrecon-core.
//!
//! Only shape checks and array conversion live here; every number is computed by
//! attrecon-core. Inputs are time-major float64 arrays (other dtypes and sequences are
//! converted by numpy); a single item (a `(4,)` quaternion, a `(3, 3)` matrix) may stand in for
//! a stack of one, and a single item is paired with every row of the other argument. Bad input
//! raises `ValueError` with a sentence naming the bad shape or value and what was expected.

use attrecon_core::csv::{Column, CsvError};
use attrecon_core::estimator::measurements::{self, HorizonGeometry, Prediction};
use attrecon_core::estimator::run::STATUS_NAMES;
use attrecon_core::estimator::smoother::{smooth_linear, LinearRecord};
use attrecon_core::estimator::srif::{self, TimeUpdateWork};
use attrecon_core::estimator::start;
use attrecon_core::estimator::state::{
    ReferenceState, SqrtInfo, DX_B_ERR, DYNAMIC_LEN, ERROR_LEN, ERROR_NAMES, FIELD_ERROR_LEN,
    KINEMATIC_LEN, STATE_LEN, STATE_NAMES,
};
use attrecon_core::estimator::{
    propagate_from_epochs, propagate_states, run_filter, smooth_record, CoilCommand, CoilSchedule,
    EstimatorConfig, EstimatorError, FilterEnvironment, FilterRun, HorizonEdge, Measurement,
    MeasurementData, ProcessNoise, RecordView, SmoothedRun,
};
use attrecon_core::householder::{self, LinalgError};
use attrecon_core::integrator::{Dop853Options, DEFAULT_ATOL, DEFAULT_RTOL};
use attrecon_core::interp::{EnvironmentColumns, EnvironmentGrid, UniformGrid};
use attrecon_core::nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3, Vector6};
use attrecon_core::quaternion::{
    is_rotation_matrix, ROTATION_MATRIX_TOLERANCE, UNIT_NORM_TOLERANCE,
};
use attrecon_core::truth::{self, CoilSegment, TorqueSelection, TruthParameters};
use attrecon_core::Quaternion;
use numpy::ndarray::{
    Array1, Array2, Array3, ArrayD, ArrayView1, ArrayView2, ArrayView3, ArrayViewD, Axis, Ix1, Ix2,
    Ix3, IxDyn,
};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayDyn, PyArrayLikeDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat, PyString};

type ArrayIn<'py> = PyArrayLikeDyn<'py, f64, AllowTypeChange>;

/// Python-style shape text, `(4,)` or `(5, 3)`, so messages read like numpy's.
fn fmt_shape(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => {
            let parts: Vec<String> = shape.iter().map(|n| n.to_string()).collect();
            format!("({})", parts.join(", "))
        }
    }
}

fn value_error(message: String) -> PyErr {
    PyValueError::new_err(message)
}

fn linalg_error(err: LinalgError) -> PyErr {
    value_error(err.to_string())
}

/// `(width,)` or `(N, width)` as an `(N, width)` view; the flag says it was a single item.
fn rows<'a>(
    name: &str,
    data: ArrayViewD<'a, f64>,
    width: usize,
    what: &str,
) -> PyResult<(ArrayView2<'a, f64>, bool)> {
    let shape = data.shape().to_vec();
    let bad = || {
        value_error(format!(
            "{name} has shape {}; expected ({width},) for one {what} or (N, {width}) for N of them",
            fmt_shape(&shape)
        ))
    };
    match shape.as_slice() {
        [w] if *w == width => {
            let single = data.into_dimensionality::<Ix1>().map_err(|_| bad())?;
            Ok((single.insert_axis(Axis(0)), true))
        }
        [_, w] if *w == width => Ok((data.into_dimensionality::<Ix2>().map_err(|_| bad())?, false)),
        _ => Err(bad()),
    }
}

/// `(3, 3)` or `(N, 3, 3)` as an `(N, 3, 3)` view; the flag says it was a single matrix.
fn matrices<'a>(name: &str, data: ArrayViewD<'a, f64>) -> PyResult<(ArrayView3<'a, f64>, bool)> {
    let shape = data.shape().to_vec();
    let bad = || {
        value_error(format!(
            "{name} has shape {}; expected (3, 3) for one rotation matrix or (N, 3, 3) for N of \
             them",
            fmt_shape(&shape)
        ))
    };
    match shape.as_slice() {
        [3, 3] => {
            let single = data.into_dimensionality::<Ix2>().map_err(|_| bad())?;
            Ok((single.insert_axis(Axis(0)), true))
        }
        [_, 3, 3] => Ok((data.into_dimensionality::<Ix3>().map_err(|_| bad())?, false)),
        _ => Err(bad()),
    }
}

fn matrix_2d<'a>(
    name: &str,
    data: ArrayViewD<'a, f64>,
    expected: &str,
) -> PyResult<ArrayView2<'a, f64>> {
    let shape = data.shape().to_vec();
    data.into_dimensionality::<Ix2>().map_err(|_| {
        value_error(format!(
            "{name} has shape {}; expected a 2-D array {expected}",
            fmt_shape(&shape)
        ))
    })
}

fn vector_1d<'a>(
    name: &str,
    data: ArrayViewD<'a, f64>,
    expected: &str,
) -> PyResult<ArrayView1<'a, f64>> {
    let shape = data.shape().to_vec();
    data.into_dimensionality::<Ix1>().map_err(|_| {
        value_error(format!(
            "{name} has shape {}; expected a 1-D array {expected}",
            fmt_shape(&shape)
        ))
    })
}

/// Number of output rows when pairing two stacks: equal lengths, or one of length 1.
fn paired_len(names: (&str, &str), len_a: usize, len_b: usize, what: &str) -> PyResult<usize> {
    match (len_a, len_b) {
        _ if len_a == len_b => Ok(len_a),
        (1, n) | (n, 1) => Ok(n),
        _ => Err(value_error(format!(
            "{} holds {len_a} {what} and {} holds {len_b}; expected the same number, or a \
             single one to pair with each",
            names.0, names.1
        ))),
    }
}

/// Row i of a stack, reusing row 0 of a stack of one.
fn pick(len: usize, i: usize) -> usize {
    if len == 1 {
        0
    } else {
        i
    }
}

fn quat_row(rows: &ArrayView2<'_, f64>, i: usize) -> Quaternion {
    let i = pick(rows.nrows(), i);
    Quaternion::new(rows[[i, 0]], rows[[i, 1]], rows[[i, 2]], rows[[i, 3]])
}

/// Row i as a quaternion, refused unless unit: a non-unit quaternion would scale vectors.
fn unit_quat_row(
    name: &str,
    rows: &ArrayView2<'_, f64>,
    single: bool,
    i: usize,
) -> PyResult<Quaternion> {
    let q = quat_row(rows, i);
    if q.is_unit(UNIT_NORM_TOLERANCE) {
        return Ok(q);
    }
    let which = if single {
        name.to_string()
    } else {
        format!("{name}[{}]", pick(rows.nrows(), i))
    };
    Err(value_error(format!(
        "{which} has norm {:.9}; expected a unit quaternion (norm within {UNIT_NORM_TOLERANCE:e} of 1)",
        q.norm()
    )))
}

/// `(len, *item)` array, or `item` alone when the inputs were single items.
fn stacked_output<'py>(
    py: Python<'py>,
    values: Vec<f64>,
    len: usize,
    item: &[usize],
    single: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let mut shape = Vec::with_capacity(item.len() + 1);
    if !single {
        shape.push(len);
    }
    shape.extend_from_slice(item);
    let array = ArrayD::from_shape_vec(IxDyn(&shape), values)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))?;
    Ok(array.into_pyarray(py))
}

fn to_dmatrix(view: &ArrayView2<'_, f64>) -> DMatrix<f64> {
    DMatrix::from_fn(view.nrows(), view.ncols(), |i, j| view[[i, j]])
}

fn to_dvector(view: &ArrayView1<'_, f64>) -> DVector<f64> {
    DVector::from_fn(view.len(), |i, _| view[i])
}

fn from_dmatrix(m: &DMatrix<f64>) -> Array2<f64> {
    Array2::from_shape_fn(m.shape(), |(i, j)| m[(i, j)])
}

fn from_dvector(v: &DVector<f64>) -> Array1<f64> {
    Array1::from_iter(v.iter().copied())
}

/// p ⊗ q for scalar-first quaternions, defined so that A(p ⊗ q) = A(p) A(q).
///
/// p, q: (4,) or (N, 4); a single quaternion pairs with every row of the other. No unit-norm
/// check (the product is plain algebra). Returns (4,) or (N, 4).
#[pyfunction]
fn quat_multiply<'py>(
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
fn quat_to_dcm<'py>(py: Python<'py>, q: ArrayIn<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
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
fn dcm_to_quat<'py>(py: Python<'py>, m: ArrayIn<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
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
fn quat_rotate<'py>(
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
fn quat_angle_deg<'py>(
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

/// Householder triangularization of a stacked information array, returned as a new array
/// (the input is not modified).
///
/// a: (m, k) with the state columns first and right-hand side column(s) last; n_state: the
/// number of leading columns to reduce (0 <= n_state <= k). In the result those columns are
/// upper triangular with a non-negative diagonal; rows n_state: of the later columns hold the
/// residuals. A^T A of the whole array is preserved.
#[pyfunction]
fn householder_triangularize<'py>(
    py: Python<'py>,
    a: ArrayIn<'py>,
    n_state: i64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let view = matrix_2d("a", a.as_array(), "(m, k)")?;
    let n_state = usize::try_from(n_state).map_err(|_| {
        value_error(format!(
            "n_state is {n_state}; expected 0 <= n_state <= {}",
            view.ncols()
        ))
    })?;
    let mut work = to_dmatrix(&view);
    householder::triangularize(&mut work, n_state).map_err(linalg_error)?;
    Ok(from_dmatrix(&work).into_pyarray(py))
}

/// SRIF measurement update [R z; H y] -> [R' z'; 0 e] (inputs not modified).
///
/// r: (n, n) upper triangular (the part below the diagonal is ignored); z: (n,);
/// h: (p, n) and y: (p,) whitened measurement rows. Returns (r_new, z_new, e): r_new upper
/// triangular with a non-negative diagonal, and |e|^2 the residual sum of squares.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn srif_measurement_update<'py>(
    py: Python<'py>,
    r: ArrayIn<'py>,
    z: ArrayIn<'py>,
    h: ArrayIn<'py>,
    y: ArrayIn<'py>,
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
)> {
    let mut r_new = to_dmatrix(&matrix_2d("r", r.as_array(), "(n, n)")?);
    let mut z_new = to_dvector(&vector_1d("z", z.as_array(), "(n,)")?);
    let mut h_work = to_dmatrix(&matrix_2d("h", h.as_array(), "(p, n)")?);
    let mut e = to_dvector(&vector_1d("y", y.as_array(), "(p,)")?);
    householder::srif_measurement_update(&mut r_new, &mut z_new, &mut h_work, &mut e)
        .map_err(linalg_error)?;
    Ok((
        from_dmatrix(&r_new).into_pyarray(py),
        from_dvector(&z_new).into_pyarray(py),
        from_dvector(&e).into_pyarray(py),
    ))
}

/// Solves R x = z by back substitution for upper-triangular r (n, n) and z (n,).
///
/// Raises ValueError if a diagonal element of r is zero (a state without information).
#[pyfunction]
fn srif_solve<'py>(
    py: Python<'py>,
    r: ArrayIn<'py>,
    z: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let r_mat = to_dmatrix(&matrix_2d("r", r.as_array(), "(n, n)")?);
    let mut x = to_dvector(&vector_1d("z", z.as_array(), "(n,)")?);
    householder::solve_upper_triangular_in_place(&r_mat, &mut x).map_err(linalg_error)?;
    Ok(from_dvector(&x).into_pyarray(py))
}

/// Covariance P = R^-1 R^-T of an upper-triangular square-root information matrix r (n, n);
/// sqrt(diag(P)) are the 1-sigma values. Raises ValueError if a diagonal element is zero.
#[pyfunction]
fn srif_covariance<'py>(py: Python<'py>, r: ArrayIn<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let r_mat = to_dmatrix(&matrix_2d("r", r.as_array(), "(n, n)")?);
    let n = r_mat.nrows();
    let mut p = DMatrix::zeros(n, n);
    householder::covariance_from_sqrt_info(&r_mat, &mut p).map_err(linalg_error)?;
    Ok(from_dmatrix(&p).into_pyarray(py))
}

// ---- truth dynamics ---------------------------------------------------------------------------

/// Torque names accepted in `params["torques"]`; the output key of each is
/// `torque_<name>_body_N_m`.
const TORQUE_NAMES: [&str; 6] = [
    "gravity_gradient",
    "eddy_current",
    "residual_dipole",
    "aerodynamic",
    "solar_pressure",
    "coil",
];

/// Keys of the `params` dict of `truth_propagate`, all required.
const PARAM_KEYS: [&str; 8] = [
    "inertia_body_kg_m2",
    "eddy_coefficient_N_m_s_T2",
    "residual_dipole_body_A_m2",
    "drag_coefficient",
    "area_m2",
    "centre_of_pressure_body_m",
    "windmill_torque_N_m",
    "torques",
];

/// An `(M, 3)` grid column as rows.
fn grid_vectors(name: &str, data: &ArrayIn<'_>) -> PyResult<Vec<[f64; 3]>> {
    let view = data.as_array();
    let shape = view.shape().to_vec();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(value_error(format!(
            "{name} has shape {}; expected (M, 3), one row per grid point",
            fmt_shape(&shape)
        )));
    }
    Ok(view
        .outer_iter()
        .map(|row| [row[0], row[1], row[2]])
        .collect())
}

/// A 1-D array as a vector; `what` completes "expected ...".
fn flat(name: &str, data: &ArrayIn<'_>, what: &str) -> PyResult<Vec<f64>> {
    Ok(vector_1d(name, data.as_array(), what)?.to_vec())
}

fn fixed_vector3(name: &str, data: &ArrayIn<'_>) -> PyResult<Vector3<f64>> {
    let view = data.as_array();
    match view.shape() {
        [3] => Ok(Vector3::new(view[[0]], view[[1]], view[[2]])),
        shape => Err(value_error(format!(
            "{name} has shape {}; expected (3,)",
            fmt_shape(shape)
        ))),
    }
}

fn param_array<'py>(key: &str, value: &Bound<'py, PyAny>) -> PyResult<ArrayIn<'py>> {
    value.extract::<ArrayIn<'py>>().map_err(|_| {
        value_error(format!(
            "params['{key}'] is not an array of numbers; expected a float array"
        ))
    })
}

fn param_float(key: &str, value: &Bound<'_, PyAny>) -> PyResult<f64> {
    value
        .extract::<f64>()
        .map_err(|_| value_error(format!("params['{key}'] is not a number; expected a float")))
}

fn torque_selection(value: &Bound<'_, PyAny>) -> PyResult<TorqueSelection> {
    let expected = format!("expected a list of names from {TORQUE_NAMES:?}");
    if value.is_instance_of::<PyString>() {
        return Err(value_error(format!(
            "params['torques'] is a single string; {expected}"
        )));
    }
    let names: Vec<String> = value.extract().map_err(|_| {
        value_error(format!(
            "params['torques'] is not a list of names; {expected}"
        ))
    })?;
    let mut on = TorqueSelection::NONE;
    for name in &names {
        let flag = match name.as_str() {
            "gravity_gradient" => &mut on.gravity_gradient,
            "eddy_current" => &mut on.eddy_current,
            "residual_dipole" => &mut on.residual_dipole,
            "aerodynamic" => &mut on.aerodynamic,
            "solar_pressure" => &mut on.solar_pressure,
            "coil" => &mut on.coil,
            other => {
                return Err(value_error(format!(
                    "params['torques'] names the unknown torque '{other}'; {expected}"
                )))
            }
        };
        *flag = true;
    }
    Ok(on)
}

/// The truth parameters from the `params` dict (every key of PARAM_KEYS, nothing else).
fn truth_parameters(params: &Bound<'_, PyDict>) -> PyResult<TruthParameters> {
    for key in params.keys() {
        let key: String = key.extract().map_err(|_| {
            value_error(format!(
                "params has a key that is not a string; expected the keys {PARAM_KEYS:?}"
            ))
        })?;
        if !PARAM_KEYS.contains(&key.as_str()) {
            return Err(value_error(format!(
                "params has the unknown key '{key}'; expected exactly the keys {PARAM_KEYS:?}"
            )));
        }
    }
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        params.get_item(key)?.ok_or_else(|| {
            value_error(format!(
                "params is missing the key '{key}'; expected exactly the keys {PARAM_KEYS:?}"
            ))
        })
    };
    let inertia = param_array("inertia_body_kg_m2", &get("inertia_body_kg_m2")?)?;
    let inertia_view = inertia.as_array();
    if inertia_view.shape() != [3, 3] {
        return Err(value_error(format!(
            "params['inertia_body_kg_m2'] has shape {}; expected (3, 3)",
            fmt_shape(inertia_view.shape())
        )));
    }
    let vector = |key: &str| -> PyResult<Vector3<f64>> {
        fixed_vector3(&format!("params['{key}']"), &param_array(key, &get(key)?)?)
    };
    Ok(TruthParameters {
        inertia_body_kg_m2: Matrix3::from_fn(|r, c| inertia_view[[r, c]]),
        eddy_coefficient_N_m_s_T2: param_float(
            "eddy_coefficient_N_m_s_T2",
            &get("eddy_coefficient_N_m_s_T2")?,
        )?,
        residual_dipole_body_A_m2: vector("residual_dipole_body_A_m2")?,
        drag_coefficient: param_float("drag_coefficient", &get("drag_coefficient")?)?,
        area_m2: param_float("area_m2", &get("area_m2")?)?,
        centre_of_pressure_body_m: vector("centre_of_pressure_body_m")?,
        windmill_torque_N_m: param_float("windmill_torque_N_m", &get("windmill_torque_N_m")?)?,
        coil_schedule: Vec::new(),
        torques: torque_selection(&get("torques")?)?,
    })
}

/// The coil schedule from `coil_t_s` (K,) and `coil_dipole_body_A_m2` (K, 3), both or neither.
#[allow(non_snake_case)] // unit symbols keep their case (docs/conventions.md)
fn coil_schedule(
    coil_t_s: Option<&ArrayIn<'_>>,
    coil_dipole_body_A_m2: Option<&ArrayIn<'_>>,
) -> PyResult<Vec<CoilSegment>> {
    let (times, dipoles) = match (coil_t_s, coil_dipole_body_A_m2) {
        (None, None) => return Ok(Vec::new()),
        (Some(t), Some(m)) => (t, m),
        _ => {
            return Err(value_error(
                "only one of coil_t_s and coil_dipole_body_A_m2 was given; expected both or \
                 neither"
                    .to_string(),
            ))
        }
    };
    let times = flat("coil_t_s", times, "(K,) of switch times in s")?;
    let view = dipoles.as_array();
    let shape = view.shape().to_vec();
    if shape != [times.len(), 3] {
        return Err(value_error(format!(
            "coil_dipole_body_A_m2 has shape {}; expected ({}, 3), one dipole per time in \
             coil_t_s",
            fmt_shape(&shape),
            times.len()
        )));
    }
    Ok(times
        .iter()
        .zip(view.outer_iter())
        .map(|(t, m)| CoilSegment {
            t_start_s: *t,
            dipole_body_A_m2: Vector3::new(m[0], m[1], m[2]),
        })
        .collect())
}

fn vectors_to_array(rows: impl Iterator<Item = Vector3<f64>>, n: usize) -> PyResult<Array2<f64>> {
    let mut flat = Vec::with_capacity(3 * n);
    for v in rows {
        flat.extend_from_slice(v.as_slice());
    }
    Array2::from_shape_vec((n, 3), flat)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))
}

/// Picks one torque term out of the per-time record.
type TermOf = fn(&truth::TorqueTerms) -> Vector3<f64>;

/// Propagates the truth attitude dynamics (rigid body, full inertia, environmental and coil
/// torques) with the adaptive DOP853 integrator and returns the state and every torque term
/// at the output times.
///
/// Environment on the grid t_k = grid_t0_s + k grid_step_s (all (M, 3) or (M,), time-major):
/// r_gcrs_km with its rate v_gcrs_km_s, v_gcrs_km_s with a_gcrs_km_s2, the air-relative
/// velocity v_air_gcrs_km_s (v - ω_E x r) with v_air_rate_gcrs_km_s2, b_gcrs_nT with
/// b_rate_gcrs_nT_s, density_kg_m3 with density_rate_kg_m3_s (all cubic Hermite, as the
/// Python environment table), and illuminated_fraction in [0, 1] (linear).
///
/// params: a dict with exactly the keys inertia_body_kg_m2 (3, 3), eddy_coefficient_N_m_s_T2,
/// residual_dipole_body_A_m2 (3,), drag_coefficient, area_m2, centre_of_pressure_body_m (3,),
/// windmill_torque_N_m, and torques (a list of names from gravity_gradient, eddy_current,
/// residual_dipole, aerodynamic, solar_pressure, coil).
///
/// q0_body_gcrs (4,) unit and omega0_body_rad_s (3,) are the state at output_t_s[0];
/// output_t_s (N,) is non-decreasing, inside the grid. Coil dipoles are piecewise constant:
/// coil_dipole_body_A_m2[i] (A m^2) from coil_t_s[i] (strictly increasing) to the next
/// switch, zero before the first; the integration stops at every switch. rtol, atol: the
/// integrator's tolerances per state component.
///
/// Returns a dict: t_s (N,), q_body_gcrs (N, 4) (unit, w >= 0), omega_body_rad_s (N, 3),
/// torque_<name>_body_N_m (N, 3) for each of the six torques (zero when off), and the ints
/// steps_accepted, steps_rejected, derivative_evaluations. Raises ValueError for bad shapes or
/// values. The GIL is released while integrating.
#[pyfunction]
#[pyo3(signature = (
    grid_t0_s, grid_step_s, r_gcrs_km, v_gcrs_km_s, a_gcrs_km_s2, v_air_gcrs_km_s,
    v_air_rate_gcrs_km_s2, b_gcrs_nT, b_rate_gcrs_nT_s, density_kg_m3, density_rate_kg_m3_s,
    illuminated_fraction, params, q0_body_gcrs, omega0_body_rad_s, output_t_s,
    coil_t_s = None, coil_dipole_body_A_m2 = None, rtol = DEFAULT_RTOL, atol = DEFAULT_ATOL
))]
#[allow(clippy::too_many_arguments, non_snake_case)]
fn truth_propagate<'py>(
    py: Python<'py>,
    grid_t0_s: f64,
    grid_step_s: f64,
    r_gcrs_km: ArrayIn<'py>,
    v_gcrs_km_s: ArrayIn<'py>,
    a_gcrs_km_s2: ArrayIn<'py>,
    v_air_gcrs_km_s: ArrayIn<'py>,
    v_air_rate_gcrs_km_s2: ArrayIn<'py>,
    b_gcrs_nT: ArrayIn<'py>,
    b_rate_gcrs_nT_s: ArrayIn<'py>,
    density_kg_m3: ArrayIn<'py>,
    density_rate_kg_m3_s: ArrayIn<'py>,
    illuminated_fraction: ArrayIn<'py>,
    params: &Bound<'py, PyDict>,
    q0_body_gcrs: ArrayIn<'py>,
    omega0_body_rad_s: ArrayIn<'py>,
    output_t_s: ArrayIn<'py>,
    coil_t_s: Option<ArrayIn<'py>>,
    coil_dipole_body_A_m2: Option<ArrayIn<'py>>,
    rtol: f64,
    atol: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let r = grid_vectors("r_gcrs_km", &r_gcrs_km)?;
    let grid = UniformGrid::new(grid_t0_s, grid_step_s, r.len())
        .map_err(|e| value_error(e.to_string()))?;
    let scalar_column = "(M,), one value per grid point";
    let columns = EnvironmentColumns {
        r_gcrs_km: r,
        v_gcrs_km_s: grid_vectors("v_gcrs_km_s", &v_gcrs_km_s)?,
        a_gcrs_km_s2: grid_vectors("a_gcrs_km_s2", &a_gcrs_km_s2)?,
        v_air_gcrs_km_s: grid_vectors("v_air_gcrs_km_s", &v_air_gcrs_km_s)?,
        v_air_rate_gcrs_km_s2: grid_vectors("v_air_rate_gcrs_km_s2", &v_air_rate_gcrs_km_s2)?,
        b_gcrs_nT: grid_vectors("b_gcrs_nT", &b_gcrs_nT)?,
        b_rate_gcrs_nT_s: grid_vectors("b_rate_gcrs_nT_s", &b_rate_gcrs_nT_s)?,
        density_kg_m3: flat("density_kg_m3", &density_kg_m3, scalar_column)?,
        density_rate_kg_m3_s: flat("density_rate_kg_m3_s", &density_rate_kg_m3_s, scalar_column)?,
        illuminated_fraction: flat("illuminated_fraction", &illuminated_fraction, scalar_column)?,
    };
    let environment =
        EnvironmentGrid::new(grid, columns).map_err(|e| value_error(e.to_string()))?;

    let mut truth_params = truth_parameters(params)?;
    truth_params.coil_schedule = coil_schedule(coil_t_s.as_ref(), coil_dipole_body_A_m2.as_ref())?;
    if !truth_params.coil_schedule.is_empty() && !truth_params.torques.coil {
        return Err(value_error(format!(
            "coil_t_s holds {} switch times but params['torques'] does not name 'coil'; \
             expected 'coil' among the torques, or no coil schedule",
            truth_params.coil_schedule.len()
        )));
    }
    let q0_view = q0_body_gcrs.as_array();
    if q0_view.shape() != [4] {
        return Err(value_error(format!(
            "q0_body_gcrs has shape {}; expected (4,), scalar first",
            fmt_shape(q0_view.shape())
        )));
    }
    let q0 = Quaternion::new(q0_view[[0]], q0_view[[1]], q0_view[[2]], q0_view[[3]]);
    let omega0 = fixed_vector3("omega0_body_rad_s", &omega0_body_rad_s)?;
    let times = flat("output_t_s", &output_t_s, "(N,) of output times in s")?;
    let Some(&t0_s) = times.first() else {
        return Err(value_error(
            "output_t_s is empty; expected at least one time (the first is the start)".to_string(),
        ));
    };
    let options = Dop853Options {
        rtol,
        atol,
        ..Dop853Options::default()
    };

    // Everything the integration reads is owned here, so Python threads can run meanwhile.
    let trajectory = py
        .detach(|| {
            truth::propagate(
                &environment,
                &truth_params,
                t0_s,
                &q0,
                &omega0,
                &times,
                &options,
            )
        })
        .map_err(|e| value_error(e.to_string()))?;

    let n = times.len();
    let out = PyDict::new(py);
    let mut q_flat = Vec::with_capacity(4 * n);
    for q in &trajectory.q_body_gcrs {
        q_flat.extend_from_slice(&q.to_array());
    }
    let q_array = Array2::from_shape_vec((n, 4), q_flat)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))?;
    out.set_item("t_s", Array1::from(times).into_pyarray(py))?;
    out.set_item("q_body_gcrs", q_array.into_pyarray(py))?;
    out.set_item(
        "omega_body_rad_s",
        vectors_to_array(trajectory.omega_body_rad_s.iter().copied(), n)?.into_pyarray(py),
    )?;
    let terms = &trajectory.torques;
    let columns: [(&str, TermOf); 6] = [
        ("gravity_gradient", |t| t.gravity_gradient_body_N_m),
        ("eddy_current", |t| t.eddy_current_body_N_m),
        ("residual_dipole", |t| t.residual_dipole_body_N_m),
        ("aerodynamic", |t| t.aerodynamic_body_N_m),
        ("solar_pressure", |t| t.solar_pressure_body_N_m),
        ("coil", |t| t.coil_body_N_m),
    ];
    for (name, pick_term) in columns {
        out.set_item(
            format!("torque_{name}_body_N_m"),
            vectors_to_array(terms.iter().map(pick_term), n)?.into_pyarray(py),
        )?;
    }
    out.set_item("steps_accepted", trajectory.stats.accepted_steps)?;
    out.set_item("steps_rejected", trajectory.stats.rejected_steps)?;
    out.set_item("derivative_evaluations", trajectory.stats.evaluations)?;
    Ok(out)
}

// ---- estimator ---------------------------------------------------------------------------------

/// Required keys of the estimator's `config` dict.
const ESTIMATOR_REQUIRED_KEYS: [&str; 10] = [
    "inertia_body_kg_m2",
    "q_sun_body_nominal",
    "q_mag_body_nominal",
    "q_hor_body_nominal",
    "sun_sigma_rad",
    "mag_sigma_nT",
    "horizon_timing_sigma_s",
    "co2_height_km",
    "co2_height_sigma_km",
    "disturbance_torque_random_walk_N_m_per_sqrt_s",
];

/// Optional keys of the estimator's `config` dict (defaults in docs/models/estimator.md).
const ESTIMATOR_OPTIONAL_KEYS: [&str; 16] = [
    "gate_probability",
    "disturbance_torque_spin_axis_random_walk_N_m_per_sqrt_s",
    "field_error_sigma_nT",
    "field_error_correlation_s",
    "omega_random_walk_rad_s_per_sqrt_s",
    "attitude_random_walk_rad_per_sqrt_s",
    "eddy_coefficient_random_walk_N_m_s_T2_per_sqrt_s",
    "mag_misalignment_random_walk_rad_per_sqrt_s",
    "mag_bias_random_walk_nT_per_sqrt_s",
    "sun_misalignment_random_walk_rad_per_sqrt_s",
    "hor_misalignment_random_walk_rad_per_sqrt_s",
    "max_time_update_step_s",
    "process_noise_interval_s",
    "field_error_noise_interval_s",
    "integrator_rtol",
    "integrator_atol",
];

fn estimator_error(err: EstimatorError) -> PyErr {
    value_error(err.to_string())
}

fn config_float(config: &Bound<'_, PyDict>, key: &str) -> PyResult<Option<f64>> {
    match config.get_item(key)? {
        None => Ok(None),
        Some(value) => value
            .extract::<f64>()
            .map(Some)
            .map_err(|_| value_error(format!("config['{key}'] is not a number; expected a float"))),
    }
}

fn config_quaternion(config: &Bound<'_, PyDict>, key: &str) -> PyResult<Quaternion> {
    let value = required(config, key)?;
    let array = value.extract::<ArrayIn<'_>>().map_err(|_| {
        value_error(format!(
            "config['{key}'] is not an array of numbers; expected (4,), scalar first"
        ))
    })?;
    let view = array.as_array();
    if view.shape() != [4] {
        return Err(value_error(format!(
            "config['{key}'] has shape {}; expected (4,), scalar first",
            fmt_shape(view.shape())
        )));
    }
    Ok(Quaternion::new(view[[0]], view[[1]], view[[2]], view[[3]]))
}

fn required<'py>(config: &Bound<'py, PyDict>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    config.get_item(key)?.ok_or_else(|| {
        value_error(format!(
            "config is missing the key '{key}'; expected every key of \
             {ESTIMATOR_REQUIRED_KEYS:?} (and optionally {ESTIMATOR_OPTIONAL_KEYS:?})"
        ))
    })
}

/// The estimator configuration from its dict: every required key, any optional ones, nothing
/// else. Values are checked by the core, whose messages name the key.
fn estimator_config(config: &Bound<'_, PyDict>) -> PyResult<EstimatorConfig> {
    for key in config.keys() {
        let key: String = key.extract().map_err(|_| {
            value_error("config has a key that is not a string; expected string keys".to_string())
        })?;
        if !ESTIMATOR_REQUIRED_KEYS.contains(&key.as_str())
            && !ESTIMATOR_OPTIONAL_KEYS.contains(&key.as_str())
        {
            return Err(value_error(format!(
                "config has the unknown key '{key}'; expected keys from \
                 {ESTIMATOR_REQUIRED_KEYS:?} and {ESTIMATOR_OPTIONAL_KEYS:?}"
            )));
        }
    }
    let inertia = param_array(
        "inertia_body_kg_m2",
        &required(config, "inertia_body_kg_m2")?,
    )?;
    let inertia_view = inertia.as_array();
    if inertia_view.shape() != [3, 3] {
        return Err(value_error(format!(
            "config['inertia_body_kg_m2'] has shape {}; expected (3, 3)",
            fmt_shape(inertia_view.shape())
        )));
    }
    let need = |key: &str| -> PyResult<f64> {
        required(config, key)?;
        Ok(config_float(config, key)?.unwrap_or(f64::NAN))
    };
    let optional = |key: &str, default: f64| -> PyResult<f64> {
        Ok(config_float(config, key)?.unwrap_or(default))
    };
    let mut c = EstimatorConfig::with_mountings(
        Matrix3::from_fn(|r, col| inertia_view[[r, col]]),
        config_quaternion(config, "q_sun_body_nominal")?,
        config_quaternion(config, "q_mag_body_nominal")?,
        config_quaternion(config, "q_hor_body_nominal")?,
    );
    c.sun_sigma_rad = need("sun_sigma_rad")?;
    c.mag_sigma_nT = need("mag_sigma_nT")?;
    c.horizon_timing_sigma_s = need("horizon_timing_sigma_s")?;
    c.co2_height_km = need("co2_height_km")?;
    c.co2_height_sigma_km = need("co2_height_sigma_km")?;
    let torque_walk = need("disturbance_torque_random_walk_N_m_per_sqrt_s")?;
    c.process_noise = ProcessNoise {
        omega_rad_s_per_sqrt_s: optional("omega_random_walk_rad_s_per_sqrt_s", 0.0)?,
        attitude_rad_per_sqrt_s: optional("attitude_random_walk_rad_per_sqrt_s", 0.0)?,
        disturbance_torque_N_m_per_sqrt_s: torque_walk,
        disturbance_torque_spin_axis_N_m_per_sqrt_s: optional(
            "disturbance_torque_spin_axis_random_walk_N_m_per_sqrt_s",
            torque_walk,
        )?,
        eddy_coefficient_N_m_s_T2_per_sqrt_s: optional(
            "eddy_coefficient_random_walk_N_m_s_T2_per_sqrt_s",
            0.0,
        )?,
        mag_misalignment_rad_per_sqrt_s: optional(
            "mag_misalignment_random_walk_rad_per_sqrt_s",
            0.0,
        )?,
        mag_bias_nT_per_sqrt_s: optional("mag_bias_random_walk_nT_per_sqrt_s", 0.0)?,
        sun_misalignment_rad_per_sqrt_s: optional(
            "sun_misalignment_random_walk_rad_per_sqrt_s",
            0.0,
        )?,
        hor_misalignment_rad_per_sqrt_s: optional(
            "hor_misalignment_random_walk_rad_per_sqrt_s",
            0.0,
        )?,
    };
    // Default 0: the field-model error states are kept but pinned (off).
    c.field_error_sigma_nT = optional("field_error_sigma_nT", c.field_error_sigma_nT)?;
    c.field_error_correlation_s =
        optional("field_error_correlation_s", c.field_error_correlation_s)?;
    c.gate_probability = optional("gate_probability", c.gate_probability)?;
    c.max_time_update_step_s = optional("max_time_update_step_s", c.max_time_update_step_s)?;
    c.process_noise_interval_s = optional("process_noise_interval_s", c.process_noise_interval_s)?;
    // Unset, the field error's noise keeps the walks' lumps.
    c.field_error_noise_interval_s =
        optional("field_error_noise_interval_s", c.process_noise_interval_s)?;
    c.integrator_rtol = optional("integrator_rtol", c.integrator_rtol)?;
    c.integrator_atol = optional("integrator_atol", c.integrator_atol)?;
    c.validate().map_err(estimator_error)?;
    Ok(c)
}

fn reference_state(name: &str, x: &ArrayIn<'_>) -> PyResult<ReferenceState> {
    let view = x.as_array();
    if view.shape() != [STATE_LEN] {
        return Err(value_error(format!(
            "{name} has shape {}; expected ({STATE_LEN},), the reference state",
            fmt_shape(view.shape())
        )));
    }
    let values: [f64; STATE_LEN] = std::array::from_fn(|i| view[[i]]);
    ReferenceState::from_array(name, &values).map_err(|e| value_error(e.to_string()))
}

fn fixed_vector(name: &str, data: &ArrayIn<'_>, what: &str) -> PyResult<Vector3<f64>> {
    let view = data.as_array();
    match view.shape() {
        [3] => Ok(Vector3::new(view[[0]], view[[1]], view[[2]])),
        shape => Err(value_error(format!(
            "{name} has shape {}; expected (3,), {what}",
            fmt_shape(shape)
        ))),
    }
}

fn fixed_matrix3(name: &str, data: &ArrayIn<'_>) -> PyResult<Matrix3<f64>> {
    let view = data.as_array();
    if view.shape() != [3, 3] {
        return Err(value_error(format!(
            "{name} has shape {}; expected (3, 3)",
            fmt_shape(view.shape())
        )));
    }
    Ok(Matrix3::from_fn(|r, c| view[[r, c]]))
}

/// The filter's environment grid from its four (M, 3) columns.
#[allow(non_snake_case)]
fn filter_environment(
    grid_t0_s: f64,
    grid_step_s: f64,
    r_gcrs_km: &ArrayIn<'_>,
    v_gcrs_km_s: &ArrayIn<'_>,
    b_gcrs_nT: &ArrayIn<'_>,
    b_rate_gcrs_nT_s: &ArrayIn<'_>,
) -> PyResult<FilterEnvironment> {
    let r = grid_vectors("r_gcrs_km", r_gcrs_km)?;
    let grid = UniformGrid::new(grid_t0_s, grid_step_s, r.len())
        .map_err(|e| value_error(e.to_string()))?;
    FilterEnvironment::new(
        grid,
        r,
        grid_vectors("v_gcrs_km_s", v_gcrs_km_s)?,
        grid_vectors("b_gcrs_nT", b_gcrs_nT)?,
        grid_vectors("b_rate_gcrs_nT_s", b_rate_gcrs_nT_s)?,
    )
    .map_err(|e| value_error(e.to_string()))
}

#[allow(non_snake_case)]
fn filter_coils(
    coil_t_s: Option<&ArrayIn<'_>>,
    coil_dipole_body_A_m2: Option<&ArrayIn<'_>>,
) -> PyResult<CoilSchedule> {
    let segments = coil_schedule(coil_t_s, coil_dipole_body_A_m2)?;
    CoilSchedule::new(
        segments
            .into_iter()
            .map(|s| CoilCommand {
                t_start_s: s.t_start_s,
                dipole_body_A_m2: s.dipole_body_A_m2,
            })
            .collect(),
    )
    .map_err(estimator_error)
}

/// The measurement stream from the four time-major arrays (layout in `estimator_run`).
fn measurement_stream(
    meas_t_s: &ArrayIn<'_>,
    meas_kind: &ArrayIn<'_>,
    meas_value: &ArrayIn<'_>,
    meas_env: &ArrayIn<'_>,
) -> PyResult<Vec<Measurement>> {
    let t = flat("meas_t_s", meas_t_s, "(N,) of measurement times in s")?;
    let n = t.len();
    let kind = flat(
        "meas_kind",
        meas_kind,
        "(N,) of kinds (0 sun, 1 mag, 2 horizon)",
    )?;
    let value = matrix_2d("meas_value", meas_value.as_array(), "(N, 3)")?;
    let env = matrix_2d("meas_env", meas_env.as_array(), "(N, 12)")?;
    if kind.len() != n {
        return Err(value_error(format!(
            "meas_kind has {} entries; expected {n}, one per time in meas_t_s",
            kind.len()
        )));
    }
    if value.shape() != [n, 3] {
        return Err(value_error(format!(
            "meas_value has shape {}; expected ({n}, 3), one row per measurement",
            fmt_shape(value.shape())
        )));
    }
    if env.shape() != [n, 12] {
        return Err(value_error(format!(
            "meas_env has shape {}; expected ({n}, 12), one row per measurement",
            fmt_shape(env.shape())
        )));
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let v3 = |a: &ArrayView2<'_, f64>, c: usize| {
            Vector3::new(a[[i, c]], a[[i, c + 1]], a[[i, c + 2]])
        };
        let data = match kind[i] {
            0.0 => MeasurementData::Sun {
                alpha_rad: value[[i, 0]],
                beta_rad: value[[i, 1]],
                sun_gcrs: v3(&env, 0),
            },
            1.0 => MeasurementData::Magnetometer {
                reading_nT: v3(&value, 0),
                b_gcrs_nT: v3(&env, 0),
            },
            2.0 => {
                let edge = match value[[i, 0]] {
                    1.0 => HorizonEdge::EarthIn,
                    -1.0 => HorizonEdge::EarthOut,
                    e => {
                        return Err(value_error(format!(
                            "meas_value[{i}, 0] is {e} for a horizon crossing; expected +1 \
                             (Earth-in) or -1 (Earth-out)"
                        )))
                    }
                };
                MeasurementData::Horizon {
                    edge,
                    r_itrs_km: v3(&env, 0),
                    gcrs_to_itrs: Matrix3::from_fn(|r, c| env[[i, 3 + 3 * r + c]]),
                }
            }
            k => {
                return Err(value_error(format!(
                    "meas_kind[{i}] is {k}; expected 0 (sun), 1 (magnetometer) or 2 (horizon)"
                )))
            }
        };
        out.push(Measurement { t_s: t[i], data });
    }
    Ok(out)
}

/// `(N, W)` from owned rows, reusing their allocation.
fn owned_rows<const W: usize>(rows: Vec<[f64; W]>) -> PyResult<Array2<f64>> {
    let n = rows.len();
    Array2::from_shape_vec((n, W), rows.into_flattened())
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))
}

fn rows_to_array<const W: usize>(rows: &[[f64; W]]) -> PyResult<Array2<f64>> {
    let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    Array2::from_shape_vec((rows.len(), W), flat)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))
}

fn array3(values: Vec<f64>, shape: (usize, usize, usize)) -> PyResult<Array3<f64>> {
    Array3::from_shape_vec(shape, values)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))
}

/// Runs the attitude filter (square-root information EKF over the 37-element state: the
/// paper's 26, the inertia error, the field-model error and the CO2 horizon height profile)
/// from a start state to the end of the data and returns its products.
///
/// Environment grid t_k = grid_t0_s + k grid_step_s: r_gcrs_km (M, 3) with its rate
/// v_gcrs_km_s, b_gcrs_nT (M, 3) with b_rate_gcrs_nT_s (cubic Hermite).
///
/// config: dict with the keys inertia_body_kg_m2 (3, 3), q_sun_body_nominal,
/// q_mag_body_nominal, q_hor_body_nominal (4,) (sensor +z is the sun sensor's boresight and
/// the horizon sensor's line of sight), sun_sigma_rad, mag_sigma_nT (noise and field-model
/// error), horizon_timing_sigma_s, co2_height_km, co2_height_sigma_km,
/// disturbance_torque_random_walk_N_m_per_sqrt_s (body x and y);
/// optional disturbance_torque_spin_axis_random_walk_N_m_per_sqrt_s (body z, by default the
/// same), field_error_sigma_nT (0: off; the
/// stationary 1-sigma per GCRS axis of the Gauss-Markov field-model error),
/// field_error_correlation_s (600), gate_probability (1 - 1e-6),
/// the other random walks (0): omega_random_walk_rad_s_per_sqrt_s,
/// attitude_random_walk_rad_per_sqrt_s, eddy_coefficient_random_walk_N_m_s_T2_per_sqrt_s,
/// mag_misalignment_random_walk_rad_per_sqrt_s, mag_bias_random_walk_nT_per_sqrt_s,
/// sun_misalignment_random_walk_rad_per_sqrt_s, hor_misalignment_random_walk_rad_per_sqrt_s;
/// max_time_update_step_s (10), process_noise_interval_s (0: noise at every time update; else
/// lumped at the first update of each such span), field_error_noise_interval_s (the
/// process_noise_interval_s given; the same for the field-model error's noise, on its own
/// schedule), integrator_rtol (1e-11),
/// integrator_atol (1e-13).
///
/// Measurements, sorted by meas_t_s (N,): meas_kind (N,) 0 sun, 1 magnetometer, 2 horizon;
/// meas_value (N, 3): sun alpha, beta (rad), mag reading (nT, sensor axes), horizon +1
/// Earth-in / -1 Earth-out in column 0; meas_env (N, 12): sun_gcrs (unit) or b_gcrs_nT in
/// 0..3, or for a horizon crossing r_itrs_km in 0..3 and the GCRS->ITRS matrix row-major in
/// 3..12. Measurements with the same time are one epoch.
///
/// x0 (37,) reference state at t0_s (the prior mean), r0 (33, 33) its square-root
/// information (any square root of the information; triangularized) about the error with the
/// body-axes rate difference, as sigma is reported; the filter itself carries the rate error
/// through the attitude error (docs/design.md §29), and so do final_r and the record. output_t_s (K,)
/// non-decreasing, none before t0_s. Coil schedule as in truth_propagate. keep_record: also
/// return what the smoother needs (about 1.5 kB per time update).
///
/// Returns a dict: t_s (K,), x (K, 37), sigma (K, 33) (1-sigma of the error state); per
/// measurement component (rows R): res_index, res_t_s, res_kind, res_component, res_sigma,
/// res_prefit, res_postfit, res_prefit_whitened, res_innovation_sigma, res_chi_square,
/// res_status (0 used, 1 rejected by the gate, 2 geometry, 3 edge, 4 before start),
/// res_horizon_rate_rad_s; final_t_s, final_x (37,), final_r (33, 33); counts epochs,
/// time_updates, measurements_used, measurements_rejected, steps_accepted, steps_rejected,
/// derivative_evaluations, jacobian_evaluations; with keep_record the record_* arrays. Raises ValueError for bad
/// input. The GIL is released while the filter runs.
#[pyfunction]
#[pyo3(signature = (
    grid_t0_s, grid_step_s, r_gcrs_km, v_gcrs_km_s, b_gcrs_nT, b_rate_gcrs_nT_s, config,
    meas_t_s, meas_kind, meas_value, meas_env, x0, r0, t0_s, output_t_s,
    coil_t_s = None, coil_dipole_body_A_m2 = None, keep_record = false
))]
#[allow(clippy::too_many_arguments, non_snake_case)]
fn estimator_run<'py>(
    py: Python<'py>,
    grid_t0_s: f64,
    grid_step_s: f64,
    r_gcrs_km: ArrayIn<'py>,
    v_gcrs_km_s: ArrayIn<'py>,
    b_gcrs_nT: ArrayIn<'py>,
    b_rate_gcrs_nT_s: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
    meas_t_s: ArrayIn<'py>,
    meas_kind: ArrayIn<'py>,
    meas_value: ArrayIn<'py>,
    meas_env: ArrayIn<'py>,
    x0: ArrayIn<'py>,
    r0: ArrayIn<'py>,
    t0_s: f64,
    output_t_s: ArrayIn<'py>,
    coil_t_s: Option<ArrayIn<'py>>,
    coil_dipole_body_A_m2: Option<ArrayIn<'py>>,
    keep_record: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let environment = filter_environment(
        grid_t0_s,
        grid_step_s,
        &r_gcrs_km,
        &v_gcrs_km_s,
        &b_gcrs_nT,
        &b_rate_gcrs_nT_s,
    )?;
    let config = estimator_config(config)?;
    let measurements = measurement_stream(&meas_t_s, &meas_kind, &meas_value, &meas_env)?;
    let x0 = reference_state("x0", &x0)?;
    let r0_view = matrix_2d("r0", r0.as_array(), &format!("({ERROR_LEN}, {ERROR_LEN})"))?;
    if r0_view.shape() != [ERROR_LEN, ERROR_LEN] {
        return Err(value_error(format!(
            "r0 has shape {}; expected ({ERROR_LEN}, {ERROR_LEN}), the square-root \
             information of the error state",
            fmt_shape(r0_view.shape())
        )));
    }
    let r0 = SqrtInfo::from_fn(|i, j| r0_view[[i, j]]);
    let outputs = flat("output_t_s", &output_t_s, "(K,) of output times in s")?;
    let coils = filter_coils(coil_t_s.as_ref(), coil_dipole_body_A_m2.as_ref())?;

    // Everything the filter reads is owned here, so Python threads can run meanwhile.
    let run = py
        .detach(|| {
            run_filter(
                &environment,
                &coils,
                &config,
                &measurements,
                &x0,
                &r0,
                t0_s,
                &outputs,
                keep_record,
            )
        })
        .map_err(estimator_error)?;

    // The arrays move into numpy without a copy (a day with the record is ~150 MB).
    let FilterRun {
        output_t_s,
        output_x,
        output_sigma,
        residuals,
        record,
        final_t_s,
        final_x,
        final_r,
        stats,
    } = run;
    let out = PyDict::new(py);
    out.set_item("t_s", Array1::from(output_t_s).into_pyarray(py))?;
    out.set_item("x", owned_rows(output_x)?.into_pyarray(py))?;
    out.set_item("sigma", owned_rows(output_sigma)?.into_pyarray(py))?;
    // The residual columns fill from the end while the records are released a chunk at a
    // time (zeroed vectors take memory only as they are written), so a day's ~40 MB of
    // residuals is not held twice.
    let rows = residuals.len();
    let mut residuals = residuals;
    let mut index = vec![0_i64; rows];
    let mut kind = vec![0_i64; rows];
    let mut component = vec![0_i64; rows];
    let mut status = vec![0_i64; rows];
    let mut floats: [Vec<f64>; 8] = std::array::from_fn(|_| vec![0.0; rows]);
    const CHUNK: usize = 1 << 15;
    while !residuals.is_empty() {
        let start = residuals.len().saturating_sub(CHUNK);
        for (i, r) in residuals.iter().enumerate().skip(start) {
            index[i] = r.measurement_index as i64;
            kind[i] = r.kind as i64;
            component[i] = i64::from(r.component);
            status[i] = r.status as i64;
            let values = [
                r.t_s,
                r.sigma,
                r.prefit,
                r.postfit,
                r.prefit_whitened,
                r.innovation_sigma,
                r.chi_square,
                r.horizon_rate_rad_s,
            ];
            for (column, value) in floats.iter_mut().zip(values) {
                column[i] = value;
            }
        }
        residuals.truncate(start);
        residuals.shrink_to_fit();
    }
    for (name, column) in [
        ("res_index", index),
        ("res_kind", kind),
        ("res_component", component),
        ("res_status", status),
    ] {
        out.set_item(name, Array1::from(column).into_pyarray(py))?;
    }
    let [t_s, sigma, prefit, postfit, whitened, innovation, chi_square, horizon_rate] = floats;
    for (name, column) in [
        ("res_t_s", t_s),
        ("res_sigma", sigma),
        ("res_prefit", prefit),
        ("res_postfit", postfit),
        ("res_prefit_whitened", whitened),
        ("res_innovation_sigma", innovation),
        ("res_chi_square", chi_square),
        ("res_horizon_rate_rad_s", horizon_rate),
    ] {
        out.set_item(name, Array1::from(column).into_pyarray(py))?;
    }
    out.set_item("final_t_s", final_t_s)?;
    out.set_item("final_x", Array1::from(final_x.to_vec()).into_pyarray(py))?;
    let final_r = Array2::from_shape_vec((ERROR_LEN, ERROR_LEN), final_r)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))?;
    out.set_item("final_r", final_r.into_pyarray(py))?;
    out.set_item("epochs", stats.epochs)?;
    out.set_item("time_updates", stats.time_updates)?;
    out.set_item("measurements_used", stats.measurements_used)?;
    out.set_item("measurements_rejected", stats.measurements_rejected)?;
    out.set_item("steps_accepted", stats.propagation.steps_accepted)?;
    out.set_item("steps_rejected", stats.propagation.steps_rejected)?;
    out.set_item(
        "derivative_evaluations",
        stats.propagation.derivative_evaluations,
    )?;
    out.set_item(
        "jacobian_evaluations",
        stats.propagation.jacobian_evaluations,
    )?;
    if let Some(record) = record {
        let steps = record.len();
        let nw = record.noise_indices.len();
        out.set_item(
            "record_noise_indices",
            Array1::from_iter(record.noise_indices.iter().map(|i| *i as i64)).into_pyarray(py),
        )?;
        out.set_item(
            "record_t_start_s",
            Array1::from(record.t_start_s).into_pyarray(py),
        )?;
        out.set_item(
            "record_t_end_s",
            Array1::from(record.t_end_s).into_pyarray(py),
        )?;
        out.set_item(
            "record_phi_top",
            array3(
                record.phi_top.into_flattened(),
                (steps, KINEMATIC_LEN, DYNAMIC_LEN),
            )?
            .into_pyarray(py),
        )?;
        out.set_item(
            "record_phi_field",
            Array1::from(record.phi_field).into_pyarray(py),
        )?;
        let starred_rows = record
            .noise_span_s
            .iter()
            .filter(|span| **span > 0.0)
            .count();
        out.set_item(
            "record_noise_span_s",
            Array2::from_shape_vec((steps, nw), record.noise_span_s)
                .map_err(|e| value_error(format!("internal shape error building the result: {e}")))?
                .into_pyarray(py),
        )?;
        out.set_item(
            "record_starred",
            Array2::from_shape_vec((starred_rows, nw + ERROR_LEN + 1), record.starred)
                .map_err(|e| value_error(format!("internal shape error building the result: {e}")))?
                .into_pyarray(py),
        )?;
        out.set_item("record_dx_hat", owned_rows(record.dx_hat)?.into_pyarray(py))?;
        out.set_item(
            "record_initial_dx_hat",
            Array1::from(record.initial_dx_hat.to_vec()).into_pyarray(py),
        )?;
    }
    Ok(out)
}

/// Propagates a reference state with the filter's dynamics (not the truth's) and returns the
/// state and the error-state transition matrix from t0_s at each output time (over the
/// filter's error state: the rate error taken through the attitude error).
///
/// Grid, config and coil schedule as in estimator_run; x0 (37,) at t0_s; output_t_s (K,)
/// non-decreasing, none before t0_s. Returns a dict: x (K, 37) and phi (K, 33, 33) (the
/// calibration block is the identity, the field-model error's exp(-(t - t0_s)/tau) I, or I
/// when it is off).
#[pyfunction]
#[pyo3(signature = (
    grid_t0_s, grid_step_s, r_gcrs_km, v_gcrs_km_s, b_gcrs_nT, b_rate_gcrs_nT_s, config,
    x0, t0_s, output_t_s, coil_t_s = None, coil_dipole_body_A_m2 = None
))]
#[allow(clippy::too_many_arguments, non_snake_case)]
fn estimator_propagate<'py>(
    py: Python<'py>,
    grid_t0_s: f64,
    grid_step_s: f64,
    r_gcrs_km: ArrayIn<'py>,
    v_gcrs_km_s: ArrayIn<'py>,
    b_gcrs_nT: ArrayIn<'py>,
    b_rate_gcrs_nT_s: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
    x0: ArrayIn<'py>,
    t0_s: f64,
    output_t_s: ArrayIn<'py>,
    coil_t_s: Option<ArrayIn<'py>>,
    coil_dipole_body_A_m2: Option<ArrayIn<'py>>,
) -> PyResult<Bound<'py, PyDict>> {
    let environment = filter_environment(
        grid_t0_s,
        grid_step_s,
        &r_gcrs_km,
        &v_gcrs_km_s,
        &b_gcrs_nT,
        &b_rate_gcrs_nT_s,
    )?;
    let config = estimator_config(config)?;
    let x0 = reference_state("x0", &x0)?;
    let outputs = flat("output_t_s", &output_t_s, "(K,) of output times in s")?;
    let coils = filter_coils(coil_t_s.as_ref(), coil_dipole_body_A_m2.as_ref())?;
    let states = py
        .detach(|| propagate_states(&environment, &coils, &config, &x0, t0_s, &outputs))
        .map_err(estimator_error)?;
    let k = states.len();
    let x: Vec<[f64; STATE_LEN]> = states.iter().map(|(x, _)| x.to_array()).collect();
    let mut phi = vec![0.0; k * ERROR_LEN * ERROR_LEN];
    let field = config.field_error();
    for (n, (_, p)) in states.iter().enumerate() {
        let base = n * ERROR_LEN * ERROR_LEN;
        let phi_field = field.transition(outputs[n] - t0_s);
        for i in 0..ERROR_LEN {
            for j in 0..ERROR_LEN {
                phi[base + ERROR_LEN * i + j] = if i < DYNAMIC_LEN && j < DYNAMIC_LEN {
                    p[(i, j)]
                } else if i != j {
                    0.0
                } else if (DX_B_ERR..DX_B_ERR + FIELD_ERROR_LEN).contains(&i) {
                    phi_field
                } else {
                    1.0
                };
            }
        }
    }
    let out = PyDict::new(py);
    out.set_item("x", rows_to_array(&x)?.into_pyarray(py))?;
    out.set_item(
        "phi",
        array3(phi, (k, ERROR_LEN, ERROR_LEN))?.into_pyarray(py),
    )?;
    Ok(out)
}

/// The state at each output time, propagated with the filter's dynamics from the latest
/// solution epoch at or before it (the attitude at any time).
///
/// Grid, config and coil schedule as in estimator_run; epoch_t_s (K,) increasing and
/// epoch_x (K, 37) the solution's epochs; output_t_s (N,) non-decreasing, none before the
/// first epoch. Returns x (N, 37).
#[pyfunction]
#[pyo3(signature = (
    grid_t0_s, grid_step_s, r_gcrs_km, v_gcrs_km_s, b_gcrs_nT, b_rate_gcrs_nT_s, config,
    epoch_t_s, epoch_x, output_t_s, coil_t_s = None, coil_dipole_body_A_m2 = None
))]
#[allow(clippy::too_many_arguments, non_snake_case)]
fn estimator_propagate_from_epochs<'py>(
    py: Python<'py>,
    grid_t0_s: f64,
    grid_step_s: f64,
    r_gcrs_km: ArrayIn<'py>,
    v_gcrs_km_s: ArrayIn<'py>,
    b_gcrs_nT: ArrayIn<'py>,
    b_rate_gcrs_nT_s: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
    epoch_t_s: ArrayIn<'py>,
    epoch_x: ArrayIn<'py>,
    output_t_s: ArrayIn<'py>,
    coil_t_s: Option<ArrayIn<'py>>,
    coil_dipole_body_A_m2: Option<ArrayIn<'py>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let environment = filter_environment(
        grid_t0_s,
        grid_step_s,
        &r_gcrs_km,
        &v_gcrs_km_s,
        &b_gcrs_nT,
        &b_rate_gcrs_nT_s,
    )?;
    let config = estimator_config(config)?;
    let epochs = flat("epoch_t_s", &epoch_t_s, "(K,) of epoch times in s")?;
    let (x_rows, _) = rows("epoch_x", epoch_x.as_array(), STATE_LEN, "reference state")?;
    if x_rows.nrows() != epochs.len() {
        return Err(value_error(format!(
            "epoch_x has {} rows and epoch_t_s {} times; expected one state per epoch",
            x_rows.nrows(),
            epochs.len()
        )));
    }
    let states = x_rows
        .outer_iter()
        .enumerate()
        .map(|(k, row)| {
            let values: [f64; STATE_LEN] = std::array::from_fn(|i| row[i]);
            ReferenceState::from_array(&format!("epoch_x[{k}]"), &values)
                .map_err(|e| value_error(e.to_string()))
        })
        .collect::<PyResult<Vec<_>>>()?;
    let outputs = flat("output_t_s", &output_t_s, "(N,) of output times in s")?;
    let coils = filter_coils(coil_t_s.as_ref(), coil_dipole_body_A_m2.as_ref())?;
    let states = py
        .detach(|| propagate_from_epochs(&environment, &coils, &config, &epochs, &states, &outputs))
        .map_err(estimator_error)?;
    let x: Vec<[f64; STATE_LEN]> = states.iter().map(|x| x.to_array()).collect();
    Ok(rows_to_array(&x)?.into_pyarray(py))
}

/// A model's prediction (P,) and Jacobian (P, 33).
type ModelOutput<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

fn model_output<'py, const P: usize>(py: Python<'py>, p: &Prediction<P>) -> ModelOutput<'py> {
    let y = Array1::from_iter(p.value.iter().copied());
    let h = Array2::from_shape_fn((P, ERROR_LEN), |(i, j)| p.jacobian[(i, j)]);
    (y.into_pyarray(py), h.into_pyarray(py))
}

/// The estimator's fine sun sensor model: predicted angles [alpha, beta] (rad) and their
/// Jacobian (2, 33) with respect to the error state, for the reference state x (37,), the Sun
/// direction sun_gcrs (3,), unit, and the config dict of estimator_run. Raises ValueError
/// when the Sun is behind the sensor.
#[pyfunction]
fn sun_sensor_model<'py>(
    py: Python<'py>,
    x: ArrayIn<'py>,
    sun_gcrs: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
) -> PyResult<ModelOutput<'py>> {
    let x = reference_state("x", &x)?;
    let sun = fixed_vector("sun_gcrs", &sun_gcrs, "a unit vector")?;
    let config = estimator_config(config)?;
    let (q_sun, _, _) = config_mountings(&config);
    let p =
        measurements::sun_sensor_model(&x, &sun, &q_sun).map_err(|e| value_error(e.to_string()))?;
    Ok(model_output(py, &p))
}

/// The estimator's magnetometer model: predicted reading (3,) nT in sensor axes of the field
/// b_gcrs_nT (3,) (the model field) plus the state's field-model error, and its Jacobian
/// (3, 33), for x (37,) and the config dict.
#[pyfunction]
#[allow(non_snake_case)]
fn magnetometer_model<'py>(
    py: Python<'py>,
    x: ArrayIn<'py>,
    b_gcrs_nT: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
) -> PyResult<ModelOutput<'py>> {
    let x = reference_state("x", &x)?;
    let b = fixed_vector("b_gcrs_nT", &b_gcrs_nT, "the field in nT")?;
    let config = estimator_config(config)?;
    let (_, q_mag, _) = config_mountings(&config);
    Ok(model_output(
        py,
        &measurements::magnetometer_model(&x, &b, &q_mag),
    ))
}

/// The estimator's horizon crossing model: (g (1,) rad, its Jacobian (1, 33), sigma_g (rad),
/// dg/dt (rad/s)) for x (37,), r_itrs_km (3,), the GCRS->ITRS matrix gcrs_to_itrs (3, 3),
/// the config dict (CO2 height and its sigma, timing sigma) and optionally the orbital
/// velocity v_gcrs_km_s (3,) (it only enters dg/dt; zero if not given). g is negative while
/// the line of sight is on the Earth. Raises ValueError where g is undefined.
#[pyfunction]
#[pyo3(signature = (x, r_itrs_km, gcrs_to_itrs, config, v_gcrs_km_s = None))]
#[allow(clippy::type_complexity)]
fn horizon_model<'py>(
    py: Python<'py>,
    x: ArrayIn<'py>,
    r_itrs_km: ArrayIn<'py>,
    gcrs_to_itrs: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
    v_gcrs_km_s: Option<ArrayIn<'py>>,
) -> PyResult<(
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    f64,
    f64,
)> {
    let x = reference_state("x", &x)?;
    let r = fixed_vector("r_itrs_km", &r_itrs_km, "the position in km")?;
    let m = fixed_matrix3("gcrs_to_itrs", &gcrs_to_itrs)?;
    if !is_rotation_matrix(&m, ROTATION_MATRIX_TOLERANCE) {
        return Err(value_error(format!(
            "gcrs_to_itrs is not a rotation matrix; expected M^T M = I to within \
             {ROTATION_MATRIX_TOLERANCE:e} and det M > 0"
        )));
    }
    let v = match v_gcrs_km_s.as_ref() {
        Some(v) => fixed_vector("v_gcrs_km_s", v, "the velocity in km/s")?,
        None => Vector3::zeros(),
    };
    let config = estimator_config(config)?;
    let (_, _, q_hor) = config_mountings(&config);
    let geometry = HorizonGeometry {
        r_itrs_km: r,
        gcrs_to_itrs: m,
        v_gcrs_km_s: v,
    };
    let p = measurements::horizon_model(&x, &geometry, &q_hor, config.co2_height_km)
        .map_err(|e| value_error(e.to_string()))?;
    let sigma = p.sigma_rad(config.horizon_timing_sigma_s, config.co2_height_sigma_km);
    let y = Array1::from(vec![p.g_rad]).into_pyarray(py);
    let h = Array2::from_shape_fn((1, ERROR_LEN), |(_, j)| p.jacobian[(0, j)]).into_pyarray(py);
    Ok((y, h, sigma, p.g_rate_rad_s))
}

fn config_mountings(config: &EstimatorConfig) -> (Quaternion, Quaternion, Quaternion) {
    let n = |q: &Quaternion| q.normalize().unwrap_or(*q);
    (
        n(&config.q_sun_body_nominal),
        n(&config.q_mag_body_nominal),
        n(&config.q_hor_body_nominal),
    )
}

/// Bierman's SRIF time update as the filter implements it, for x_{k+1} = Φ x_k + G w_k:
/// triangularizes [R_w 0 z_w; -R Φ^-1 G  R Φ^-1  z] (inputs untouched).
///
/// r (n, n) upper triangular, z (n,), phi (n, n) invertible, g (n, nw), r_w (nw, nw) the
/// square-root information of w (upper triangular), z_w (nw,) (zero if not given). Returns
/// (r_new (n, n), z_new (n,), starred (nw, nw + n + 1)) with starred = [R_w* R_wx* z_w*].
#[pyfunction]
#[pyo3(signature = (r, z, phi, g, r_w, z_w = None))]
#[allow(clippy::type_complexity)]
fn srif_time_update<'py>(
    py: Python<'py>,
    r: ArrayIn<'py>,
    z: ArrayIn<'py>,
    phi: ArrayIn<'py>,
    g: ArrayIn<'py>,
    r_w: ArrayIn<'py>,
    z_w: Option<ArrayIn<'py>>,
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
)> {
    let mut r_new = to_dmatrix(&matrix_2d("r", r.as_array(), "(n, n)")?);
    let mut z_new = to_dvector(&vector_1d("z", z.as_array(), "(n,)")?);
    let phi = to_dmatrix(&matrix_2d("phi", phi.as_array(), "(n, n)")?);
    let g = to_dmatrix(&matrix_2d("g", g.as_array(), "(n, nw)")?);
    let r_w = to_dmatrix(&matrix_2d("r_w", r_w.as_array(), "(nw, nw)")?);
    let z_w = match z_w.as_ref() {
        Some(v) => to_dvector(&vector_1d("z_w", v.as_array(), "(nw,)")?),
        None => DVector::zeros(r_w.nrows()),
    };
    if r_w.nrows() != r_w.ncols() {
        return Err(value_error(format!(
            "r_w has shape ({}, {}); expected a square (nw, nw) matrix",
            r_w.nrows(),
            r_w.ncols()
        )));
    }
    let mut work = TimeUpdateWork::new();
    srif::srif_time_update_general(&mut r_new, &mut z_new, &phi, &g, &r_w, &z_w, &mut work)
        .map_err(|e| match e {
            LinalgError::Singular { .. } => {
                value_error("phi is singular; expected an invertible transition matrix".to_string())
            }
            other => linalg_error(other),
        })?;
    let starred = work.starred();
    let starred = Array2::from_shape_fn(starred.shape(), |(i, j)| starred[(i, j)]);
    Ok((
        from_dmatrix(&r_new).into_pyarray(py),
        from_dvector(&z_new).into_pyarray(py),
        starred.into_pyarray(py),
    ))
}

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
fn triad<'py>(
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
fn rate_from_fixes<'py>(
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

/// Optional keys of the prior sigmas dict, each default 0 (not estimated).
const PRIOR_OPTIONAL_KEYS: [&str; 4] = [
    "field_error_sigma_nT",
    "inertia_sigma_kg_m2",
    "co2_height_bias_sigma_km",
    "co2_height_latitude_sigma_km",
];

/// Keys of the `sigmas` dict of a_priori_sqrt_info, in error-state order.
const PRIOR_KEYS: [&str; 8] = [
    "omega_sigma_rad_s",
    "attitude_sigma_rad",
    "n_d_sigma_N_m",
    "k_e_sigma_N_m_s_T2",
    "mag_misalignment_sigma_rad",
    "mag_bias_sigma_nT",
    "sun_misalignment_sigma_rad",
    "hor_misalignment_sigma_rad",
];

/// The a-priori square-root information R0 (33, 33) = diag(1/sigma) from the 1-sigma of every
/// error state. sigmas: a dict with exactly the keys omega_sigma_rad_s, attitude_sigma_rad,
/// n_d_sigma_N_m, mag_misalignment_sigma_rad, mag_bias_sigma_nT, sun_misalignment_sigma_rad,
/// hor_misalignment_sigma_rad (each a float or (3,)) and k_e_sigma_N_m_s_T2 (a float), and
/// optionally field_error_sigma_nT (a float >= 0, default 0): the field-model error's prior,
/// normally the config's field_error_sigma_nT; 0 (off) pins the three states with a 1e-6 nT
/// prior; and inertia_sigma_kg_m2 (a float or (6,), xx yy zz xy xz yz, each >= 0, default 0):
/// the inertia error's prior, 0 pinning an element at the nominal with 1e-9 kg m^2; and
/// co2_height_bias_sigma_km, co2_height_latitude_sigma_km (floats >= 0, default 0): the CO2
/// horizon height profile's priors, 0 pinning the term at zero with 1e-6 km.
#[pyfunction]
fn a_priori_sqrt_info<'py>(
    py: Python<'py>,
    sigmas: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    for key in sigmas.keys() {
        let key: String = key
            .extract()
            .map_err(|_| value_error("sigmas has a key that is not a string".to_string()))?;
        if !PRIOR_KEYS.contains(&key.as_str()) && !PRIOR_OPTIONAL_KEYS.contains(&key.as_str()) {
            return Err(value_error(format!(
                "sigmas has the unknown key '{key}'; expected exactly the keys {PRIOR_KEYS:?} \
                 and optionally {PRIOR_OPTIONAL_KEYS:?}"
            )));
        }
    }
    let get = |key: &str| -> PyResult<Bound<'py, PyAny>> {
        sigmas.get_item(key)?.ok_or_else(|| {
            value_error(format!(
                "sigmas is missing the key '{key}'; expected exactly the keys {PRIOR_KEYS:?}"
            ))
        })
    };
    // Name the first missing key in error-state order.
    for key in PRIOR_KEYS {
        get(key)?;
    }
    let group = |key: &str| -> PyResult<Vector3<f64>> {
        let value = get(key)?;
        if let Ok(v) = value.extract::<f64>() {
            return Ok(Vector3::repeat(v));
        }
        fixed_vector(
            &format!("sigmas['{key}']"),
            &param_array(key, &value)?,
            "or a float",
        )
    };
    let k_e = get("k_e_sigma_N_m_s_T2")?.extract::<f64>().map_err(|_| {
        value_error("sigmas['k_e_sigma_N_m_s_T2'] is not a number; expected a float".to_string())
    })?;
    // An optional float >= 0, 0 when absent. Negative is an error, not "off".
    let optional_sigma = |key: &str| -> PyResult<f64> {
        let value = match sigmas.get_item(key)? {
            None => return Ok(0.0),
            Some(value) => value.extract::<f64>().map_err(|_| {
                value_error(format!("sigmas['{key}'] is not a number; expected a float"))
            })?,
        };
        if !(value >= 0.0 && value.is_finite()) {
            return Err(value_error(format!(
                "sigmas['{key}'] is {value}; expected a finite number >= 0 (0: not estimated)"
            )));
        }
        Ok(value)
    };
    let field_error = optional_sigma("field_error_sigma_nT")?;
    let inertia = match sigmas.get_item("inertia_sigma_kg_m2")? {
        None => Vector6::zeros(),
        Some(value) => match value.extract::<f64>() {
            Ok(v) => Vector6::repeat(v),
            Err(_) => {
                let array = param_array("inertia_sigma_kg_m2", &value)?;
                let view = array.as_array();
                if view.shape() != [6] {
                    return Err(value_error(format!(
                        "sigmas['inertia_sigma_kg_m2'] has shape {:?}; expected (6,) (xx yy zz \
                         xy xz yz) or a float",
                        view.shape()
                    )));
                }
                Vector6::from_iterator(view.iter().copied())
            }
        },
    };
    if let Some(v) = inertia.iter().find(|v| !(**v >= 0.0 && v.is_finite())) {
        return Err(value_error(format!(
            "sigmas['inertia_sigma_kg_m2'] holds {v}; expected finite numbers >= 0 (0: that \
             element is not estimated)"
        )));
    }
    let priors = start::PriorSigmas {
        omega_rad_s: group("omega_sigma_rad_s")?,
        attitude_rad: group("attitude_sigma_rad")?,
        n_d_N_m: group("n_d_sigma_N_m")?,
        k_e_N_m_s_T2: k_e,
        mag_misalignment_rad: group("mag_misalignment_sigma_rad")?,
        mag_bias_nT: group("mag_bias_sigma_nT")?,
        sun_misalignment_rad: group("sun_misalignment_sigma_rad")?,
        hor_misalignment_rad: group("hor_misalignment_sigma_rad")?,
        field_error_nT: field_error,
        inertia_kg_m2: inertia,
        co2_height_km: Vector2::new(
            optional_sigma("co2_height_bias_sigma_km")?,
            optional_sigma("co2_height_latitude_sigma_km")?,
        ),
    };
    let r0 = start::a_priori_sqrt_info(&priors.to_error_vector()).map_err(estimator_error)?;
    Ok(Array2::from_shape_fn((ERROR_LEN, ERROR_LEN), |(i, j)| r0[(i, j)]).into_pyarray(py))
}

/// Names for the estimator's arrays: state_names (37), error_names (33), status_names (the
/// res_status codes in order) and kind_names (the meas_kind codes in order).
#[pyfunction]
fn estimator_layout(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("state_names", STATE_NAMES.to_vec())?;
    out.set_item("error_names", ERROR_NAMES.to_vec())?;
    out.set_item("status_names", STATUS_NAMES.to_vec())?;
    out.set_item("kind_names", vec!["sun", "mag", "horizon"])?;
    Ok(out)
}

// --- table writing -----------------------------------------------------------------------

/// Writes named columns as CSV text to `path` (created or truncated): a header line, then one
/// line per row, floats in their shortest round-trip digits (`nan`, `inf`, `-inf`), integers
/// in decimal, booleans `true` / `false`, byte strings without their NUL padding. Each column
/// is a contiguous 1-D numpy array of float64, int64 or bool, or a 2-D uint8 array
/// (rows, width) holding fixed-width byte strings (numpy `S` viewed as bytes). The GIL is
/// released while writing. With `append`, the rows go after the file's end and no header is
/// written (a table written chunk by chunk).
#[pyfunction]
#[pyo3(signature = (path, names, columns, append = false))]
fn write_csv_columns(
    py: Python<'_>,
    path: std::path::PathBuf,
    names: Vec<String>,
    columns: Vec<Bound<'_, PyAny>>,
    append: bool,
) -> PyResult<()> {
    enum Held<'py> {
        F64(numpy::PyReadonlyArray1<'py, f64>),
        I64(numpy::PyReadonlyArray1<'py, i64>),
        Bool(numpy::PyReadonlyArray1<'py, bool>),
        Bytes(numpy::PyReadonlyArray2<'py, u8>),
    }
    let mut held = Vec::with_capacity(columns.len());
    for (name, column) in names.iter().zip(&columns) {
        let value = if let Ok(a) = column.extract::<numpy::PyReadonlyArray1<'_, f64>>() {
            Held::F64(a)
        } else if let Ok(a) = column.extract::<numpy::PyReadonlyArray1<'_, i64>>() {
            Held::I64(a)
        } else if let Ok(a) = column.extract::<numpy::PyReadonlyArray1<'_, bool>>() {
            Held::Bool(a)
        } else if let Ok(a) = column.extract::<numpy::PyReadonlyArray2<'_, u8>>() {
            Held::Bytes(a)
        } else {
            return Err(value_error(format!(
                "column {name} is not a 1-D float64, int64 or bool array or a 2-D uint8 array \
                 of byte strings"
            )));
        };
        held.push(value);
    }
    let contiguous = |name: &str| value_error(format!("column {name} is not contiguous in memory"));
    let mut views = Vec::with_capacity(held.len());
    for (name, value) in names.iter().zip(&held) {
        views.push(match value {
            Held::F64(a) => Column::F64(a.as_slice().map_err(|_| contiguous(name))?),
            Held::I64(a) => Column::I64(a.as_slice().map_err(|_| contiguous(name))?),
            Held::Bool(a) => Column::Bool(a.as_slice().map_err(|_| contiguous(name))?),
            Held::Bytes(a) => Column::Bytes {
                data: a.as_slice().map_err(|_| contiguous(name))?,
                width: a.as_array().ncols(),
            },
        });
    }
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let result = py.detach(|| -> Result<(), CsvError> {
        let file = if append {
            std::fs::OpenOptions::new().append(true).open(&path)?
        } else {
            std::fs::File::create(&path)?
        };
        let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
        if append {
            attrecon_core::csv::write_csv_rows(&mut out, &names, &views)?;
        } else {
            attrecon_core::csv::write_csv(&mut out, &names, &views)?;
        }
        std::io::Write::flush(&mut out)?;
        Ok(())
    });
    result.map_err(|e| match e {
        CsvError::Io(error) => {
            pyo3::exceptions::PyOSError::new_err(format!("{}: {error}", path.display()))
        }
        table => value_error(table.to_string()),
    })
}

// --- the smoother ------------------------------------------------------------------------

/// One array of estimator_run's result dict.
fn run_array<'py>(run: &Bound<'py, PyDict>, key: &str) -> PyResult<ArrayIn<'py>> {
    let value = run.get_item(key)?.ok_or_else(|| {
        value_error(format!(
            "run has no '{key}'; expected the dict that estimator_run(..., keep_record=True) \
             returns"
        ))
    })?;
    value.extract::<ArrayIn<'py>>().map_err(|_| {
        value_error(format!(
            "run['{key}'] is not an array of numbers; expected a float array as estimator_run \
             returns it"
        ))
    })
}

fn check_run_shape(
    key: &str,
    view: &ArrayViewD<'_, f64>,
    expected: &[usize],
    what: &str,
) -> PyResult<()> {
    if view.shape() == expected {
        Ok(())
    } else {
        Err(value_error(format!(
            "run['{key}'] has shape {}; expected {}, {what}",
            fmt_shape(view.shape()),
            fmt_shape(expected)
        )))
    }
}

/// The numbers in row-major order: numpy's own buffer when it is C-contiguous (no copy; a
/// day's record is ~150 MB), a copy otherwise.
fn row_major<'a>(view: &'a ArrayViewD<'a, f64>) -> std::borrow::Cow<'a, [f64]> {
    match view.as_slice() {
        Some(slice) => std::borrow::Cow::Borrowed(slice),
        None => std::borrow::Cow::Owned(view.iter().copied().collect()),
    }
}

/// The fixed-interval smoother (Bierman's square-root information smoother) over a filter
/// run's record, at the filter's output times.
///
/// run: the dict estimator_run(..., keep_record=True) returns; read are t_s (K,), x (K, 37),
/// sigma (K, 33), final_r (33, 33) and the record_* arrays (record_noise_indices,
/// record_t_start_s, record_t_end_s, record_phi_top, record_phi_field, record_noise_span_s,
/// record_starred, record_dx_hat).
///
/// Returns a dict: t_s (K,); x (K, 37), the smoothed reference state (the filter's reference
/// at each output, with the smoothed error folded in); sigma (K, 33), the smoothed 1-sigma of
/// the error states; consistency (K, 33), (x_smoothed - x_filter) / sqrt(sigma_filter^2 -
/// sigma_smoothed^2) per output and error state, about N(0, 1) for a right model (NaN where
/// the two sigmas agree to 1e-8 in variance, as at the last output); consistency_rms (33,),
/// its RMS over the outputs (NaN for a state with no ratio); with consistency=False the
/// per-output ratios are left out (only their RMS is kept: K x 33 numbers less). Raises
/// ValueError for a missing key or arrays that do not fit together.
///
/// The GIL is released while smoothing. The record arrays are read in place, without a copy:
/// do not modify them from another thread during the call.
#[pyfunction]
#[pyo3(signature = (run, consistency = true))]
fn estimator_smooth<'py>(
    py: Python<'py>,
    run: &Bound<'py, PyDict>,
    consistency: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let t_s = run_array(run, "t_s")?;
    let sigma = run_array(run, "sigma")?;
    let final_r = run_array(run, "final_r")?;
    let noise = run_array(run, "record_noise_indices")?;
    let t_start = run_array(run, "record_t_start_s")?;
    let t_end = run_array(run, "record_t_end_s")?;
    let phi_top = run_array(run, "record_phi_top")?;
    let phi_field = run_array(run, "record_phi_field")?;
    let noise_span = run_array(run, "record_noise_span_s")?;
    let starred = run_array(run, "record_starred")?;
    let dx_hat = run_array(run, "record_dx_hat")?;
    let filter_x = run_array(run, "x")?;

    let noise_view = noise.as_array();
    check_run_shape(
        "record_noise_indices",
        &noise_view,
        &[noise_view.len()],
        "one error-state index per process-noise input",
    )?;
    let mut noise_indices = Vec::with_capacity(noise_view.len());
    for (i, &v) in noise_view.iter().enumerate() {
        if !(v >= 0.0 && v < ERROR_LEN as f64 && v.fract() == 0.0) {
            return Err(value_error(format!(
                "run['record_noise_indices'][{i}] is {v}; expected an error-state index 0..{}",
                ERROR_LEN - 1
            )));
        }
        noise_indices.push(v as usize);
    }
    let nw = noise_indices.len();
    let t_end_view = t_end.as_array();
    let steps = t_end_view.len();
    check_run_shape(
        "record_t_end_s",
        &t_end_view,
        &[steps],
        "one end time per time update",
    )?;
    let per_step = "one row per time update (the length of run['record_t_end_s'])";
    let t_start_view = t_start.as_array();
    check_run_shape("record_t_start_s", &t_start_view, &[steps], per_step)?;
    let phi_view = phi_top.as_array();
    check_run_shape(
        "record_phi_top",
        &phi_view,
        &[steps, KINEMATIC_LEN, DYNAMIC_LEN],
        per_step,
    )?;
    let phi_field_view = phi_field.as_array();
    check_run_shape("record_phi_field", &phi_field_view, &[steps], per_step)?;
    let noise_span_view = noise_span.as_array();
    check_run_shape(
        "record_noise_span_s",
        &noise_span_view,
        &[steps, nw],
        "one row per time update, one span per process-noise input",
    )?;
    let starred_rows = noise_span_view.iter().filter(|span| **span > 0.0).count();
    let starred_view = starred.as_array();
    check_run_shape(
        "record_starred",
        &starred_view,
        &[starred_rows, nw + ERROR_LEN + 1],
        "one row per noise input and time update where it carried noise (record_noise_span_s > 0)",
    )?;
    let dx_view = dx_hat.as_array();
    check_run_shape("record_dx_hat", &dx_view, &[steps, ERROR_LEN], per_step)?;
    let final_r_view = final_r.as_array();
    check_run_shape(
        "final_r",
        &final_r_view,
        &[ERROR_LEN, ERROR_LEN],
        "the final square-root information",
    )?;
    let t_view = t_s.as_array();
    let outputs = t_view.len();
    check_run_shape("t_s", &t_view, &[outputs], "the output times")?;
    let sigma_view = sigma.as_array();
    check_run_shape(
        "sigma",
        &sigma_view,
        &[outputs, ERROR_LEN],
        "one row per output time",
    )?;
    let x_view = filter_x.as_array();
    check_run_shape(
        "x",
        &x_view,
        &[outputs, STATE_LEN],
        "one row per output time",
    )?;

    let t_start_s = row_major(&t_start_view);
    let t_end_s = row_major(&t_end_view);
    let phi_flat = row_major(&phi_view);
    let phi_field_flat = row_major(&phi_field_view);
    let noise_span_flat = row_major(&noise_span_view);
    let starred_flat = row_major(&starred_view);
    let dx_flat = row_major(&dx_view);
    let x_flat = row_major(&x_view);
    let output_t_s = row_major(&t_view);
    let sigma_flat = row_major(&sigma_view);
    let final_r = SqrtInfo::from_fn(|i, j| final_r_view[[i, j]]);
    let record = RecordView {
        noise_indices: &noise_indices,
        t_start_s: &t_start_s,
        t_end_s: &t_end_s,
        phi_top: &phi_flat,
        phi_field: &phi_field_flat,
        noise_span_s: &noise_span_flat,
        starred: &starred_flat,
        dx_hat: &dx_flat,
    };
    let smoothed = py
        .detach(|| {
            smooth_record(
                &record,
                &final_r,
                &output_t_s,
                &x_flat,
                Some(&sigma_flat),
                consistency,
            )
        })
        .map_err(estimator_error)?;

    let SmoothedRun {
        t_s,
        x,
        sigma,
        consistency: ratios,
        consistency_rms,
    } = smoothed;
    let out = PyDict::new(py);
    out.set_item("t_s", Array1::from(t_s).into_pyarray(py))?;
    out.set_item("x", owned_rows(x)?.into_pyarray(py))?;
    out.set_item("sigma", owned_rows(sigma)?.into_pyarray(py))?;
    if consistency {
        out.set_item("consistency", owned_rows(ratios)?.into_pyarray(py))?;
    }
    out.set_item(
        "consistency_rms",
        Array1::from(consistency_rms.to_vec()).into_pyarray(py),
    )?;
    Ok(out)
}

fn stack_3d<'a>(
    name: &str,
    data: &'a ArrayIn<'_>,
    expected: &str,
) -> PyResult<ArrayView3<'a, f64>> {
    let view = data.as_array();
    let shape = view.shape().to_vec();
    view.into_dimensionality::<Ix3>().map_err(|_| {
        value_error(format!(
            "{name} has shape {}; expected a 3-D array {expected}",
            fmt_shape(&shape)
        ))
    })
}

/// The square-root information smoother on a general linear system x_{k+1} = Φ_k x_k + G_k w_k
/// (for tests; the estimator's is estimator_smooth), from what srif_time_update leaves.
///
/// phi (N, n, n) and g (N, n, nw) of each step, starred (N, nw, nw + n + 1) the starred rows
/// each srif_time_update returned, final_r (n, n) and final_z (n,) (zero if not given) the
/// filter's information after the last epoch's measurements. Epoch j = 0..N is the state
/// after epoch j's measurements (step k runs from epoch k to k + 1). Returns (x (N + 1, n),
/// p (N + 1, n, n)): the smoothed estimates and covariances. Raises ValueError for shapes that
/// do not fit or a singular phi. The GIL is released while smoothing.
#[pyfunction]
#[pyo3(signature = (phi, g, starred, final_r, final_z = None))]
#[allow(clippy::type_complexity)]
fn srif_smooth<'py>(
    py: Python<'py>,
    phi: ArrayIn<'py>,
    g: ArrayIn<'py>,
    starred: ArrayIn<'py>,
    final_r: ArrayIn<'py>,
    final_z: Option<ArrayIn<'py>>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArrayDyn<f64>>)> {
    let final_r = to_dmatrix(&matrix_2d("final_r", final_r.as_array(), "(n, n)")?);
    let n = final_r.nrows();
    if final_r.ncols() != n {
        return Err(value_error(format!(
            "final_r has shape ({n}, {}); expected a square (n, n) matrix",
            final_r.ncols()
        )));
    }
    let final_z = match final_z.as_ref() {
        Some(v) => to_dvector(&vector_1d("final_z", v.as_array(), "(n,)")?),
        None => DVector::zeros(n),
    };
    let phi = stack_3d("phi", &phi, "(N, n, n)")?;
    let g = stack_3d("g", &g, "(N, n, nw)")?;
    let starred = stack_3d("starred", &starred, "(N, nw, nw + n + 1)")?;
    let steps = phi.shape()[0];
    let nw = g.shape()[2];
    for (name, view, expected) in [
        ("phi", &phi, [steps, n, n]),
        ("g", &g, [steps, n, nw]),
        ("starred", &starred, [steps, nw, nw + n + 1]),
    ] {
        if view.shape() != expected {
            return Err(value_error(format!(
                "{name} has shape {}; expected {} (N steps, n = {n} states from final_r, nw = \
                 {nw} noise inputs from g)",
                fmt_shape(view.shape()),
                fmt_shape(&expected)
            )));
        }
    }
    let mut record = LinearRecord::new(n, nw);
    for k in 0..steps {
        let step = |m: &ArrayView3<'_, f64>| {
            let s = m.index_axis(Axis(0), k);
            DMatrix::from_fn(s.nrows(), s.ncols(), |i, j| s[[i, j]])
        };
        record
            .push_step_general(&step(&phi), &step(&g), &step(&starred))
            .map_err(estimator_error)?;
    }
    let smoothed = py
        .detach(|| smooth_linear(&record, &final_r, &final_z))
        .map_err(estimator_error)?;
    let x = Array2::from_shape_fn((steps + 1, n), |(j, i)| smoothed.x[j][i]);
    let p = Array3::from_shape_fn((steps + 1, n, n), |(j, a, b)| {
        smoothed.covariance[j][(a, b)]
    });
    Ok((x.into_pyarray(py), p.into_dyn().into_pyarray(py)))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(quat_multiply, m)?)?;
    m.add_function(wrap_pyfunction!(quat_to_dcm, m)?)?;
    m.add_function(wrap_pyfunction!(dcm_to_quat, m)?)?;
    m.add_function(wrap_pyfunction!(quat_rotate, m)?)?;
    m.add_function(wrap_pyfunction!(quat_angle_deg, m)?)?;
    m.add_function(wrap_pyfunction!(householder_triangularize, m)?)?;
    m.add_function(wrap_pyfunction!(srif_measurement_update, m)?)?;
    m.add_function(wrap_pyfunction!(srif_solve, m)?)?;
    m.add_function(wrap_pyfunction!(srif_covariance, m)?)?;
    m.add_function(wrap_pyfunction!(truth_propagate, m)?)?;
    m.add_function(wrap_pyfunction!(estimator_run, m)?)?;
    m.add_function(wrap_pyfunction!(estimator_propagate, m)?)?;
    m.add_function(wrap_pyfunction!(estimator_propagate_from_epochs, m)?)?;
    m.add_function(wrap_pyfunction!(sun_sensor_model, m)?)?;
    m.add_function(wrap_pyfunction!(magnetometer_model, m)?)?;
    m.add_function(wrap_pyfunction!(horizon_model, m)?)?;
    m.add_function(wrap_pyfunction!(srif_time_update, m)?)?;
    m.add_function(wrap_pyfunction!(triad, m)?)?;
    m.add_function(wrap_pyfunction!(rate_from_fixes, m)?)?;
    m.add_function(wrap_pyfunction!(a_priori_sqrt_info, m)?)?;
    m.add_function(wrap_pyfunction!(estimator_layout, m)?)?;
    m.add_function(wrap_pyfunction!(write_csv_columns, m)?)?;
    m.add_function(wrap_pyfunction!(estimator_smooth, m)?)?;
    m.add_function(wrap_pyfunction!(srif_smooth, m)?)?;
    Ok(())
}
