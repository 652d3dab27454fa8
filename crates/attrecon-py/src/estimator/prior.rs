//! The a-priori square-root information from the 1-sigma of every error state.

use super::config::fixed_vector;
use crate::convert::*;
use crate::errors::estimator_error;
use attrecon_core::estimator::start;
use attrecon_core::estimator::state::ERROR_LEN;
use attrecon_core::nalgebra::{Vector2, Vector3, Vector6};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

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
pub(crate) fn a_priori_sqrt_info<'py>(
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
