//! `attrecon._core`: the Python face of attrecon-core.
//!
//! Only shape checks and array conversion live here; every number is computed by
//! attrecon-core. Inputs are time-major float64 arrays (other dtypes and sequences are
//! converted by numpy); a single item (a `(4,)` quaternion, a `(3, 3)` matrix) may stand in for
//! a stack of one, and a single item is paired with every row of the other argument. Bad input
//! raises a `ValueError` subclass of `errors` with a sentence naming the bad shape or value and
//! what was expected.
//!
//! * [`algebra`]: quaternion stacks; [`truth`]: the truth simulator's propagation;
//! * [`geomagnetic`]: the field model's synthesis;
//! * [`estimator`]: the filter run object, its smoother, priors, start and propagation;
//! * [`schema`]: the core's names (state layout, tuning knobs, kinds, reasons, torques);
//! * [`csv`]: the table writer; [`fixed_width`]: the fixed-width table reader; [`testing`] (feature `testing`): the primitives the tests check.

mod algebra;
mod convert;
mod csv;
mod errors;
mod estimator;
mod fixed_width;
mod geomagnetic;
mod gyro_filter;
mod schema;
#[cfg(feature = "testing")]
mod testing;
mod truth;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    for (name, error) in [
        ("CoreError", py.get_type::<errors::CoreError>()),
        ("InputError", py.get_type::<errors::InputError>()),
        ("ConfigError", py.get_type::<errors::ConfigError>()),
        ("EstimatorError", py.get_type::<errors::EstimatorError>()),
        ("LinalgError", py.get_type::<errors::LinalgError>()),
    ] {
        m.add(name, error)?;
    }
    m.add_class::<estimator::run::FilterRun>()?;
    m.add_class::<estimator::run::SmoothedFilterRun>()?;
    m.add_class::<estimator::run::Residuals>()?;
    m.add_function(wrap_pyfunction!(algebra::quat_multiply, m)?)?;
    m.add_function(wrap_pyfunction!(algebra::quat_to_dcm, m)?)?;
    m.add_function(wrap_pyfunction!(algebra::dcm_to_quat, m)?)?;
    m.add_function(wrap_pyfunction!(algebra::quat_rotate, m)?)?;
    m.add_function(wrap_pyfunction!(algebra::quat_angle_deg, m)?)?;
    m.add_function(wrap_pyfunction!(truth::truth_propagate, m)?)?;
    m.add_function(wrap_pyfunction!(geomagnetic::field_synthesis, m)?)?;
    m.add_function(wrap_pyfunction!(estimator::stream::measurement_stream, m)?)?;
    m.add_function(wrap_pyfunction!(estimator::run::estimator_run, m)?)?;
    m.add_function(wrap_pyfunction!(
        estimator::propagate::estimator_propagate_from_epochs,
        m
    )?)?;
    m.add_function(wrap_pyfunction!(estimator::start::triad, m)?)?;
    m.add_function(wrap_pyfunction!(estimator::start::rate_from_fixes, m)?)?;
    m.add_function(wrap_pyfunction!(estimator::prior::a_priori_sqrt_info, m)?)?;
    m.add_function(wrap_pyfunction!(gyro_filter::gyro_filter_run, m)?)?;
    m.add_function(wrap_pyfunction!(schema::schema, m)?)?;
    m.add_function(wrap_pyfunction!(csv::write_csv_columns, m)?)?;
    m.add_function(wrap_pyfunction!(fixed_width::fixed_width_columns, m)?)?;
    #[cfg(feature = "testing")]
    testing::register(m)?;
    Ok(())
}
