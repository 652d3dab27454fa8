//! The attitude estimator: an extended Kalman filter in square-root information form
//! (Bierman 1977) over the paper's 26-element state plus a 6-element inertia error, a
//! 3-element field-model error and a 2-element horizon height profile, carried as a
//! 37-element reference state plus a 33-element error state (docs/models/estimator.md has
//! the math).
//!
//! * [`state`]: the 37/33 layout and its index constants, `⊕` and `⊖`.
//! * [`config`]: the ground's spacecraft model, sensor noise, process noise and settings.
//! * [`schema`]: the tuning knobs, each defined once (name, unit, range, default).
//! * [`dynamics`]: the filter's own dynamics (not the truth simulator's), the variational
//!   equations, the environment grid and the coil schedule.
//! * [`measurements`]: sun sensor, magnetometer and horizon crossing models with analytic
//!   Jacobians.
//! * [`srif`]: Bierman's time update, the chi-square gate, fold and reset, 1-sigma values.
//! * [`relabeling`]: the error state's blind direction (the body frame relabeled) and the
//!   fold's reset that keeps it blind.
//! * [`start`]: TRIAD, the rate from two fixes, the a-priori information.
//! * [`run`]: the sequential driver and its products (outputs, residuals), over the
//!   measurement stream.
//! * [`record`]: what the driver keeps of every time update for the smoother.
//! * [`smoother`]: the fixed-interval square-root information smoother over that record.
//! * [`propagate`]: the reference and its transition matrix propagated without measurements,
//!   and the whole error state's transition matrix from the dynamic block's.

pub mod config;
pub mod dynamics;
pub mod measurements;
mod offload;
pub mod propagate;
pub mod record;
pub mod relabeling;
pub mod run;
pub mod schema;
pub mod smoother;
pub mod srif;
pub mod start;
pub mod state;

pub use config::{EstimatorConfig, FieldErrorModel, ProcessNoise};
pub use dynamics::{CoilCommand, CoilSchedule, FilterDynamics, FilterEnvironment};
pub use propagate::{error_state_transition, propagate_from_epochs, propagate_states};
pub use record::{RecordView, SmootherRecord};
pub use run::{
    assemble_stream, run_filter, FailedSpan, FilterRun, HorizonEdge, LostFilter, Measurement,
    MeasurementData, MeasurementKind, MeasurementStatus, MoonSight, ResidualRecord, SensorRows,
    SightingFrame, StreamColumns, StreamEnvironment,
};
pub use smoother::{smooth_record, smooth_run, SmoothedRun};
pub use state::{ErrorVector, ReferenceState, SqrtInfo};

use crate::householder::LinalgError;
use crate::integrator::IntegrationError;
use crate::interp::InterpError;
use std::fmt;

/// Why an estimator call refused its input or stopped.
#[derive(Clone, Debug, PartialEq)]
pub enum EstimatorError {
    /// A bad configuration field; `name` is its key.
    Config {
        name: &'static str,
        message: String,
    },
    /// Bad input data (times out of order, a non-unit direction, ...).
    Input(String),
    /// The deterministic start could not be made.
    Start(String),
    State(state::StateError),
    Environment(InterpError),
    Integration(IntegrationError<InterpError>),
    Linalg(LinalgError),
}

impl fmt::Display for EstimatorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EstimatorError::Config { message, .. } => f.write_str(message),
            EstimatorError::Input(message) | EstimatorError::Start(message) => f.write_str(message),
            EstimatorError::State(e) => e.fmt(f),
            EstimatorError::Environment(e) => e.fmt(f),
            EstimatorError::Integration(e) => e.fmt(f),
            EstimatorError::Linalg(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for EstimatorError {}

impl From<InterpError> for EstimatorError {
    fn from(e: InterpError) -> Self {
        EstimatorError::Environment(e)
    }
}

impl From<IntegrationError<InterpError>> for EstimatorError {
    fn from(e: IntegrationError<InterpError>) -> Self {
        EstimatorError::Integration(e)
    }
}

impl From<LinalgError> for EstimatorError {
    fn from(e: LinalgError) -> Self {
        EstimatorError::Linalg(e)
    }
}

impl From<state::StateError> for EstimatorError {
    fn from(e: state::StateError) -> Self {
        EstimatorError::State(e)
    }
}
