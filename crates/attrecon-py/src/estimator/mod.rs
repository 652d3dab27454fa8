//! The estimator's Python face: configuration and inputs in, the measurement stream assembled, a `FilterRun` object out, the
//! smoother on it, the a-priori information, the start's pieces and the attitude at any time.

pub(crate) mod config;
pub(crate) mod inputs;
pub(crate) mod prior;
pub(crate) mod propagate;
pub(crate) mod run;
pub(crate) mod start;
pub(crate) mod stream;
