//! Exports for the tests only (built with the cargo feature `testing`): the square-root
//! information primitives, the sensor models with their Jacobians, the transition matrix and
//! the smoother on a general linear system, so the Python tests can check them against
//! independent computations. Nothing in the package calls them.

use crate::convert::*;
use crate::errors::estimator_error;
use crate::errors::linalg_error;
use crate::estimator::config::{estimator_config, fixed_vector, reference_state};
use crate::estimator::inputs::{filter_coils, filter_environment};
use attrecon_core::estimator::measurements::{self, HorizonGeometry, Prediction};
use attrecon_core::estimator::smoother::{smooth_linear, LinearRecord};
use attrecon_core::estimator::srif::{self, TimeUpdateWork};
use attrecon_core::estimator::state::{DYNAMIC_LEN, ERROR_LEN, STATE_LEN};
use attrecon_core::estimator::{error_state_transition, propagate_states};
use attrecon_core::householder::{self, LinalgError};
use attrecon_core::nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use attrecon_core::quaternion::{is_rotation_matrix, ROTATION_MATRIX_TOLERANCE};
use numpy::ndarray::{Array1, Array2, Array3, ArrayView1, ArrayView2, ArrayView3, Axis, Ix3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Householder triangularization of a stacked information array, returned as a new array
/// (the input is not modified).
///
/// a: (m, k) with the state columns first and right-hand side column(s) last; n_state: the
/// number of leading columns to reduce (0 <= n_state <= k). In the result those columns are
/// upper triangular with a non-negative diagonal; rows n_state: of the later columns hold the
/// residuals. A^T A of the whole array is preserved.
#[pyfunction]
pub(crate) fn householder_triangularize<'py>(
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
pub(crate) fn srif_measurement_update<'py>(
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
pub(crate) fn srif_solve<'py>(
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
pub(crate) fn srif_covariance<'py>(
    py: Python<'py>,
    r: ArrayIn<'py>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let r_mat = to_dmatrix(&matrix_2d("r", r.as_array(), "(n, n)")?);
    let n = r_mat.nrows();
    let mut p = DMatrix::zeros(n, n);
    householder::covariance_from_sqrt_info(&r_mat, &mut p).map_err(linalg_error)?;
    Ok(from_dmatrix(&p).into_pyarray(py))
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
pub(crate) fn estimator_propagate<'py>(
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
    for (n, (_, dynamic)) in states.iter().enumerate() {
        let base = n * ERROR_LEN * ERROR_LEN;
        let whole = error_state_transition(dynamic, &field, outputs[n] - t0_s);
        // nalgebra stores columns; numpy wants rows.
        phi[base..base + ERROR_LEN * ERROR_LEN].copy_from_slice(whole.transpose().as_slice());
    }
    let out = PyDict::new(py);
    out.set_item("x", rows_to_array(&x)?.into_pyarray(py))?;
    out.set_item(
        "phi",
        array3(phi, (k, ERROR_LEN, ERROR_LEN))?.into_pyarray(py),
    )?;
    Ok(out)
}

/// A model's prediction (P,) and Jacobian (P, 33).
type ModelOutput<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

pub(crate) fn model_output<'py, const P: usize>(
    py: Python<'py>,
    p: &Prediction<P>,
) -> ModelOutput<'py> {
    let y = Array1::from_iter(p.value.iter().copied());
    let h = Array2::from_shape_fn((P, ERROR_LEN), |(i, j)| p.jacobian[(i, j)]);
    (y.into_pyarray(py), h.into_pyarray(py))
}

/// The estimator's fine sun sensor model: predicted angles [alpha, beta] (rad) and their
/// Jacobian (2, 33) with respect to the error state, for the reference state x (37,), the Sun
/// direction sun_gcrs (3,), unit, and the config dict of estimator_run. Raises ValueError
/// when the Sun is behind the sensor.
#[pyfunction]
pub(crate) fn sun_sensor_model<'py>(
    py: Python<'py>,
    x: ArrayIn<'py>,
    sun_gcrs: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
) -> PyResult<ModelOutput<'py>> {
    let x = reference_state("x", &x)?;
    let sun = fixed_vector("sun_gcrs", &sun_gcrs, "a unit vector")?;
    let config = estimator_config(config)?;
    let (q_sun, _, _) = config.mountings();
    let p =
        measurements::sun_sensor_model(&x, &sun, &q_sun).map_err(|e| value_error(e.to_string()))?;
    Ok(model_output(py, &p))
}

/// The estimator's magnetometer model: predicted reading (3,) nT in sensor axes of the field
/// b_gcrs_nT (3,) (the model field) plus the state's field-model error, and its Jacobian
/// (3, 33), for x (37,) and the config dict.
#[pyfunction]
#[allow(non_snake_case)]
pub(crate) fn magnetometer_model<'py>(
    py: Python<'py>,
    x: ArrayIn<'py>,
    b_gcrs_nT: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
) -> PyResult<ModelOutput<'py>> {
    let x = reference_state("x", &x)?;
    let b = fixed_vector("b_gcrs_nT", &b_gcrs_nT, "the field in nT")?;
    let config = estimator_config(config)?;
    let (_, q_mag, _) = config.mountings();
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
pub(crate) fn horizon_model<'py>(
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
    let (_, _, q_hor) = config.mountings();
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

/// Bierman's SRIF time update as the filter implements it, for x_{k+1} = Φ x_k + G w_k:
/// triangularizes [R_w 0 z_w; -R Φ^-1 G  R Φ^-1  z] (inputs untouched).
///
/// r (n, n) upper triangular, z (n,), phi (n, n) invertible, g (n, nw), r_w (nw, nw) the
/// square-root information of w (upper triangular), z_w (nw,) (zero if not given). Returns
/// (r_new (n, n), z_new (n,), starred (nw, nw + n + 1)) with starred = [R_w* R_wx* z_w*].
#[pyfunction]
#[pyo3(signature = (r, z, phi, g, r_w, z_w = None))]
#[allow(clippy::type_complexity)]
pub(crate) fn srif_time_update<'py>(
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

pub(crate) fn stack_3d<'a>(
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
pub(crate) fn srif_smooth<'py>(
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

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(householder_triangularize, m)?)?;
    m.add_function(wrap_pyfunction!(srif_measurement_update, m)?)?;
    m.add_function(wrap_pyfunction!(srif_solve, m)?)?;
    m.add_function(wrap_pyfunction!(srif_covariance, m)?)?;
    m.add_function(wrap_pyfunction!(srif_time_update, m)?)?;
    m.add_function(wrap_pyfunction!(srif_smooth, m)?)?;
    m.add_function(wrap_pyfunction!(estimator_propagate, m)?)?;
    m.add_function(wrap_pyfunction!(sun_sensor_model, m)?)?;
    m.add_function(wrap_pyfunction!(magnetometer_model, m)?)?;
    m.add_function(wrap_pyfunction!(horizon_model, m)?)?;
    m.add_function(wrap_pyfunction!(filter_record, m)?)?;
    Ok(())
}

pub(crate) fn to_dmatrix(view: &ArrayView2<'_, f64>) -> DMatrix<f64> {
    DMatrix::from_fn(view.nrows(), view.ncols(), |i, j| view[[i, j]])
}

pub(crate) fn to_dvector(view: &ArrayView1<'_, f64>) -> DVector<f64> {
    DVector::from_fn(view.len(), |i, _| view[i])
}

pub(crate) fn from_dmatrix(m: &DMatrix<f64>) -> Array2<f64> {
    Array2::from_shape_fn(m.shape(), |(i, j)| m[(i, j)])
}

pub(crate) fn from_dvector(v: &DVector<f64>) -> Array1<f64> {
    Array1::from_iter(v.iter().copied())
}

pub(crate) fn array3(values: Vec<f64>, shape: (usize, usize, usize)) -> PyResult<Array3<f64>> {
    Array3::from_shape_vec(shape, values)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))
}

pub(crate) fn fixed_matrix3(name: &str, data: &ArrayIn<'_>) -> PyResult<Matrix3<f64>> {
    let view = data.as_array();
    if view.shape() != [3, 3] {
        return Err(value_error(format!(
            "{name} has shape {}; expected (3, 3)",
            fmt_shape(view.shape())
        )));
    }
    Ok(Matrix3::from_fn(|r, c| view[[r, c]]))
}

/// A copy of a filter run's smoother record as named arrays (record_noise_indices (nw,),
/// record_t_start_s, record_t_end_s, record_phi_field (steps,), record_phi_top (steps, 6, 16),
/// record_noise_span_s (steps, nw), record_starred (rows, nw + 33 + 1), record_dx_hat
/// (steps, 33), record_initial_dx_hat (33,), record_relabeling_c (steps, 3, 3), empty without
/// the relabeled reset), for checks of its layout. Raises EstimatorError when the run holds no
/// record.
#[pyfunction]
pub(crate) fn filter_record<'py>(
    py: Python<'py>,
    run: &Bound<'py, crate::estimator::run::FilterRun>,
) -> PyResult<Bound<'py, PyDict>> {
    use attrecon_core::estimator::state::KINEMATIC_LEN;
    let guard = run.get().record.lock().expect("record lock");
    let record = guard.as_ref().ok_or_else(|| {
        crate::errors::EstimatorError::new_err("this filter run holds no smoother record")
    })?;
    let steps = record.len();
    let nw = record.noise_indices.len();
    let out = PyDict::new(py);
    let indices: Vec<i64> = record.noise_indices.iter().map(|i| *i as i64).collect();
    out.set_item(
        "record_noise_indices",
        Array1::from(indices).into_pyarray(py),
    )?;
    for (name, values) in [
        ("record_t_start_s", &record.t_start_s),
        ("record_t_end_s", &record.t_end_s),
        ("record_phi_field", &record.phi_field),
    ] {
        out.set_item(name, Array1::from(values.clone()).into_pyarray(py))?;
    }
    let phi = record.phi_top.as_flattened().to_vec();
    out.set_item(
        "record_phi_top",
        array3(phi, (steps, KINEMATIC_LEN, DYNAMIC_LEN))?.into_pyarray(py),
    )?;
    let rows2 = |values: &[f64], width: usize| {
        Array2::from_shape_vec((values.len() / width.max(1), width), values.to_vec())
            .map_err(|e| value_error(format!("internal shape error: {e}")))
    };
    out.set_item(
        "record_noise_span_s",
        rows2(&record.noise_span_s, nw)?.into_pyarray(py),
    )?;
    out.set_item(
        "record_starred",
        rows2(&record.starred, nw + ERROR_LEN + 1)?.into_pyarray(py),
    )?;
    out.set_item(
        "record_dx_hat",
        rows2(record.dx_hat.as_flattened(), ERROR_LEN)?.into_pyarray(py),
    )?;
    out.set_item(
        "record_initial_dx_hat",
        Array1::from(record.initial_dx_hat.to_vec()).into_pyarray(py),
    )?;
    let c = record.relabeling_c.as_flattened().to_vec();
    out.set_item(
        "record_relabeling_c",
        array3(c, (record.relabeling_c.len(), 3, 3))?.into_pyarray(py),
    )?;
    Ok(out)
}
