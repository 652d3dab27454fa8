//! The truth simulator's attitude propagation: the parameter dict, the environment grid and
//! the coil schedule in, the state and every torque term out.

use crate::convert::*;
use attrecon_core::integrator::{Dop853Options, DEFAULT_ATOL, DEFAULT_RTOL};
use attrecon_core::interp::{EnvironmentColumns, EnvironmentGrid, UniformGrid};
use attrecon_core::nalgebra::{Matrix3, Vector3};
use attrecon_core::truth::{
    self, CoilSegment, TorqueSelection, TruthParameters, TORQUE_NAMES, TRUTH_PARAMETER_NAMES,
};
use attrecon_core::Quaternion;
use numpy::ndarray::{Array1, Array2};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

/// Keys of the `params` dict of `truth_propagate`, all required.
const PARAM_KEYS: [&str; 8] = TRUTH_PARAMETER_NAMES;

pub(crate) fn param_float(key: &str, value: &Bound<'_, PyAny>) -> PyResult<f64> {
    value
        .extract::<f64>()
        .map_err(|_| value_error(format!("params['{key}'] is not a number; expected a float")))
}

pub(crate) fn torque_selection(value: &Bound<'_, PyAny>) -> PyResult<TorqueSelection> {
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
        let mut switches = on.switches();
        let Some((_, flag)) = switches.iter_mut().find(|(known, _)| known == name) else {
            return Err(value_error(format!(
                "params['torques'] names the unknown torque '{name}'; {expected}"
            )));
        };
        **flag = true;
    }
    Ok(on)
}

/// The truth parameters from the `params` dict (every key of PARAM_KEYS, nothing else).
pub(crate) fn truth_parameters(params: &Bound<'_, PyDict>) -> PyResult<TruthParameters> {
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
pub(crate) fn coil_schedule(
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

pub(crate) fn vectors_to_array(
    rows: impl Iterator<Item = Vector3<f64>>,
    n: usize,
) -> PyResult<Array2<f64>> {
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
pub(crate) fn truth_propagate<'py>(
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
