//! The attitude at any time: the filter's dynamics propagated from the solution's epochs.

use super::config::estimator_config;
use super::inputs::{filter_coils, filter_environment};
use crate::convert::*;
use crate::errors::estimator_error;
use attrecon_core::estimator::propagate_from_epochs;
use attrecon_core::estimator::state::{ReferenceState, STATE_LEN};
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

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
pub(crate) fn estimator_propagate_from_epochs<'py>(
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
