//! The estimator's configuration from its Python dict: the nominal inertia and mountings, the
//! sensors' noise, and the tuning knobs of the core's schema (`attrecon_core::estimator::schema`),
//! each under its one name. Values are checked by the core, whose messages name the key.

use crate::convert::*;
use crate::errors::estimator_error;
use attrecon_core::estimator::schema::{self, KnobDefault, KNOBS};
use attrecon_core::estimator::state::{ReferenceState, STATE_LEN};
use attrecon_core::estimator::EstimatorConfig;
use attrecon_core::nalgebra::{Matrix3, Vector3};
use attrecon_core::Quaternion;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Keys every configuration gives: what the ground knows of the spacecraft and its sensors.
pub(crate) const REQUIRED_KEYS: [&str; 8] = [
    "inertia_body_kg_m2",
    "q_sun_body_nominal",
    "q_mag_body_nominal",
    "q_hor_body_nominal",
    "sun_sigma_rad",
    "mag_sigma_nT",
    "horizon_timing_sigma_s",
    "co2_height_km",
];

/// Keys a configuration may give, what the ground knows of a sensor beyond its noise: the
/// horizon sensor's field of view (its half-width, rad; 0 by default, a line of sight without
/// width), against which a crossing the Moon gives is predicted.
pub(crate) const OPTIONAL_KEYS: [&str; 1] = ["horizon_field_of_view_half_rad"];

fn known_keys() -> String {
    let knobs: Vec<&str> = KNOBS.iter().map(|k| k.name).collect();
    format!("{REQUIRED_KEYS:?}, optionally {OPTIONAL_KEYS:?} and the tuning knobs {knobs:?}")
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

fn required<'py>(config: &Bound<'py, PyDict>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    config.get_item(key)?.ok_or_else(|| {
        value_error(format!(
            "config is missing the key '{key}'; expected the keys {}",
            known_keys()
        ))
    })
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

/// The estimator configuration from its dict: every required key, any knobs, nothing else.
pub(crate) fn estimator_config(config: &Bound<'_, PyDict>) -> PyResult<EstimatorConfig> {
    let mut knob_values = Vec::with_capacity(KNOBS.len());
    for key in config.keys() {
        let key: String = key.extract().map_err(|_| {
            value_error("config has a key that is not a string; expected string keys".to_string())
        })?;
        if schema::knob(&key).is_some() {
            knob_values.push((key.clone(), config_float(config, &key)?.unwrap_or(f64::NAN)));
        } else if !REQUIRED_KEYS.contains(&key.as_str()) && !OPTIONAL_KEYS.contains(&key.as_str()) {
            return Err(value_error(format!(
                "config has the unknown key '{key}'; expected {}",
                known_keys()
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
    if let Some(v) = config_float(config, "horizon_field_of_view_half_rad")? {
        c.horizon_field_of_view_half_rad = v;
    }
    schema::apply(&mut c, |name| {
        knob_values
            .iter()
            .find(|(key, _)| key == name)
            .map(|(_, v)| *v)
    })
    .map_err(estimator_error)?;
    Ok(c)
}

/// The tuning knobs as dicts (name, unit, low, high, default, whole, doc; `default_same_as`
/// names the knob whose value a knob takes by default instead of a number; `whole` marks a
/// count).
pub(crate) fn knob_table(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    KNOBS
        .iter()
        .map(|k| {
            let d = PyDict::new(py);
            d.set_item("name", k.name)?;
            d.set_item("unit", k.unit)?;
            d.set_item("low", k.low)?;
            d.set_item("high", k.high)?;
            match k.default {
                KnobDefault::Value(v) => d.set_item("default", v)?,
                KnobDefault::SameAs(other) => {
                    d.set_item("default", py.None())?;
                    d.set_item("default_same_as", other)?;
                }
            }
            d.set_item("whole", k.whole)?;
            d.set_item("doc", k.doc)?;
            Ok(d)
        })
        .collect()
}

pub(crate) fn reference_state(name: &str, x: &ArrayIn<'_>) -> PyResult<ReferenceState> {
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

pub(crate) fn fixed_vector(name: &str, data: &ArrayIn<'_>, what: &str) -> PyResult<Vector3<f64>> {
    let view = data.as_array();
    match view.shape() {
        [3] => Ok(Vector3::new(view[[0]], view[[1]], view[[2]])),
        shape => Err(value_error(format!(
            "{name} has shape {}; expected (3,), {what}",
            fmt_shape(shape)
        ))),
    }
}
