//! The core's names, exported once so that Python never spells them itself: the estimator's
//! state layout, its tuning knobs, the measurement kinds and rejection reasons by code, the
//! truth's parameters and torque terms.

use crate::estimator::config::{knob_table, REQUIRED_KEYS};
use attrecon_core::estimator::schema::{MEASUREMENT_KINDS, REJECTION_REASONS};
use attrecon_core::estimator::state::{ERROR_NAMES, STATE_NAMES};
use attrecon_core::truth::{TORQUE_NAMES, TRUTH_PARAMETER_NAMES};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The core's schema as a dict: state_names (37) and error_names (33) of the estimator's
/// reference and error states; estimator_required_keys, the configuration's non-knob keys;
/// estimator_knobs, a list of dicts (name, unit, low, high, default or default_same_as, doc);
/// measurement_kinds and rejection_reasons, names by code ("" for a used measurement);
/// truth_parameters and torque_names of truth_propagate.
#[pyfunction]
pub(crate) fn schema(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("state_names", STATE_NAMES.to_vec())?;
    out.set_item("error_names", ERROR_NAMES.to_vec())?;
    out.set_item("estimator_required_keys", REQUIRED_KEYS.to_vec())?;
    out.set_item("estimator_knobs", knob_table(py)?)?;
    out.set_item("measurement_kinds", MEASUREMENT_KINDS.to_vec())?;
    out.set_item("rejection_reasons", REJECTION_REASONS.to_vec())?;
    out.set_item("truth_parameters", TRUTH_PARAMETER_NAMES.to_vec())?;
    out.set_item("torque_names", TORQUE_NAMES.to_vec())?;
    Ok(out)
}
