//! The compiled kernel of attrecon: attitude algebra and the square-root information filter's
//! linear algebra. Pure Rust, no Python; the `attrecon-py` crate binds it.
//!
//! * [`quaternion`]: scalar-first passive quaternions, `x_b = A(q_b_a) x_a`, with the
//!   product defined so that `A(p ⊗ q) = A(p) A(q)`.
//! * [`householder`]: in-place Householder triangularization of information arrays, the
//!   structured measurement update, back substitution and covariance.
//! * [`interp`]: uniform-grid cubic Hermite (and linear) interpolation, the same scheme as the
//!   Python environment table, and the [`interp::EnvironmentGrid`] the dynamics read.
//! * [`geomagnetic`]: the spherical-harmonic synthesis of an IGRF-type field model, the same
//!   recursions as the Python model's, point by point.
//! * [`torques`]: gravity-gradient, eddy-current, magnetic-dipole, aerodynamic and
//!   solar-pressure torques as pure functions in SI units.
//! * [`integrator`]: the adaptive Dormand-Prince 8(5,3) Runge-Kutta integrator with dense
//!   output, over fixed-size states.
//! * [`truth`]: the truth rigid-body attitude dynamics and their propagation to output times.
//! * [`csv`]: named columns written as CSV text, floats in their shortest round-trip digits.
//! * [`fixed_width`]: numbers read from a plain table of fixed-width fields (the IERS file).
//! * [`estimator`]: the square-root information filter over the paper's 26-element state plus the
//!   inertia, field-model and CO2 horizon errors (37 numbers, 33 error states), with its
//!   own dynamics and sensor models, the deterministic start and the sequential driver.

pub mod csv;
pub mod estimator;
pub mod fixed_width;
pub mod geomagnetic;
pub mod gyro_filter;
pub mod householder;
pub mod integrator;
pub mod interp;
pub mod quaternion;
pub mod torques;
pub mod truth;

pub use householder::LinalgError;
pub use quaternion::Quaternion;

// Re-exported so the binding uses exactly the nalgebra version the kernel was built with.
pub use nalgebra;
