//! The exceptions the core raises, one per kind of failure, all `ValueError`s (a call with bad
//! input is a value problem to Python): `CoreError` is the base, `InputError` a bad argument
//! (shape, value, order), `ConfigError` a bad configuration key or value, `EstimatorError` a
//! filter, start or smoother that cannot complete on this input, `LinalgError` a singular
//! matrix. Each core error maps to exactly one of them, with the core's sentence.

use attrecon_core::estimator::EstimatorError as CoreEstimatorError;
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::PyErr;

create_exception!(
    _core,
    CoreError,
    PyValueError,
    "Input the core refuses, or a computation it cannot complete."
);
create_exception!(
    _core,
    InputError,
    CoreError,
    "An argument of the wrong shape, value or order."
);
create_exception!(
    _core,
    ConfigError,
    CoreError,
    "A configuration key or value the estimator refuses."
);
create_exception!(
    _core,
    EstimatorError,
    CoreError,
    "The filter, its start or the smoother cannot complete on this input."
);
create_exception!(
    _core,
    LinalgError,
    CoreError,
    "A singular or ill-formed matrix."
);

pub(crate) fn input_error(message: String) -> PyErr {
    InputError::new_err(message)
}

#[cfg(feature = "testing")]
pub(crate) fn linalg_error(err: attrecon_core::householder::LinalgError) -> PyErr {
    LinalgError::new_err(err.to_string())
}

pub(crate) fn estimator_error(err: CoreEstimatorError) -> PyErr {
    let message = err.to_string();
    match err {
        CoreEstimatorError::Config { .. } => ConfigError::new_err(message),
        CoreEstimatorError::Input(_) | CoreEstimatorError::State(_) => InputError::new_err(message),
        CoreEstimatorError::Linalg(_) => LinalgError::new_err(message),
        CoreEstimatorError::Start(_)
        | CoreEstimatorError::Environment(_)
        | CoreEstimatorError::Integration(_) => EstimatorError::new_err(message),
    }
}
