//! The estimator's tuning knobs, each defined once: its name (the key of the spacecraft
//! file's `[ground]` table and of the binding's configuration), unit, plausible range,
//! default and meaning, and where it lands in [`EstimatorConfig`]. The binding builds the
//! configuration from this table and exports it, and the Python side reads the spacecraft file
//! with it, so a new knob is one entry here, its use in the filter, and its line in
//! docs/models/estimator.md.
//!
//! The sensors' noise figures (sun sensor angle, magnetometer, horizon timing, the CO2 layer's
//! nominal height) are not knobs: they describe the sensors, and the spacecraft file gives
//! them in each sensor's table.

#![allow(non_snake_case)]

use super::config::{
    EstimatorConfig, DEFAULT_FAILED_SPAN_REJECTIONS, DEFAULT_FIELD_ERROR_CORRELATION_S,
    DEFAULT_LOST_FILTER_S, DEFAULT_RECOVERY_MEASUREMENTS, DEFAULT_RECOVERY_PROBABILITY,
    DEFAULT_REINITIALIZATION_GAP_S,
};
use super::EstimatorError;

/// Where a knob's value comes from when it is not given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KnobDefault {
    Value(f64),
    /// The value of another knob (named), e.g. the spin-axis torque walk the transverse one.
    SameAs(&'static str),
}

/// One scalar tuning knob.
#[derive(Clone, Copy, Debug)]
pub struct Knob {
    pub name: &'static str,
    pub unit: &'static str,
    /// Inclusive plausible range; a value outside it is refused with the knob's name.
    pub low: f64,
    pub high: f64,
    pub default: KnobDefault,
    /// A count: only whole numbers are accepted.
    pub whole: bool,
    pub doc: &'static str,
    pub set: fn(&mut EstimatorConfig, f64),
}

macro_rules! knob {
    ($name:literal, $unit:literal, [$low:expr, $high:expr], $default:expr, $doc:literal,
     |$c:ident, $v:ident| $set:expr) => {
        knob!(@ false, $name, $unit, [$low, $high], $default, $doc, |$c, $v| $set)
    };
    (whole $name:literal, $unit:literal, [$low:expr, $high:expr], $default:expr, $doc:literal,
     |$c:ident, $v:ident| $set:expr) => {
        knob!(@ true, $name, $unit, [$low, $high], $default, $doc, |$c, $v| $set)
    };
    (@ $whole:expr, $name:literal, $unit:literal, [$low:expr, $high:expr], $default:expr,
     $doc:literal, |$c:ident, $v:ident| $set:expr) => {
        Knob {
            name: $name,
            unit: $unit,
            low: $low,
            high: $high,
            default: $default,
            whole: $whole,
            doc: $doc,
            set: |$c: &mut EstimatorConfig, $v: f64| $set,
        }
    };
}

use KnobDefault::{SameAs, Value};

/// Every tuning knob, in the order docs/models/estimator.md lists them.
pub const KNOBS: [Knob; 23] =
    [
        knob!(
            "disturbance_torque_random_walk_N_m_per_sqrt_s",
            "N m/sqrt(s)",
            [0.0, 1.0],
            Value(1e-9),
            "random walk of the unmodelled torque's body x and y components",
            |c, v| c.process_noise.disturbance_torque_N_m_per_sqrt_s = v
        ),
        knob!(
            "disturbance_torque_spin_axis_random_walk_N_m_per_sqrt_s",
            "N m/sqrt(s)",
            [0.0, 1.0],
            SameAs("disturbance_torque_random_walk_N_m_per_sqrt_s"),
            "the same for body z, about the spin axis",
            |c, v| c.process_noise.disturbance_torque_spin_axis_N_m_per_sqrt_s = v
        ),
        knob!(
            "rate_random_walk_rad_s_per_sqrt_s",
            "rad/s/sqrt(s)",
            [0.0, 1.0],
            Value(0.0),
            "random walk of the body rate (a white torque per unit inertia)",
            |c, v| c.process_noise.omega_rad_s_per_sqrt_s = v
        ),
        knob!(
            "attitude_random_walk_rad_per_sqrt_s",
            "rad/sqrt(s)",
            [0.0, 1.0],
            Value(0.0),
            "random walk of the attitude itself",
            |c, v| c.process_noise.attitude_rad_per_sqrt_s = v
        ),
        knob!(
            "eddy_coefficient_random_walk_N_m_s_T2_per_sqrt_s",
            "N m s/T^2/sqrt(s)",
            [0.0, 1e8],
            Value(0.0),
            "random walk of the eddy-current factor",
            |c, v| c.process_noise.eddy_coefficient_N_m_s_T2_per_sqrt_s = v
        ),
        knob!(
            "mag_misalignment_random_walk_rad_per_sqrt_s",
            "rad/sqrt(s)",
            [0.0, 1.0],
            Value(0.0),
            "random walk of the magnetometer's misalignment",
            |c, v| c.process_noise.mag_misalignment_rad_per_sqrt_s = v
        ),
        knob!(
            "mag_bias_random_walk_nT_per_sqrt_s",
            "nT/sqrt(s)",
            [0.0, 1e5],
            Value(0.0),
            "random walk of the magnetometer's bias",
            |c, v| c.process_noise.mag_bias_nT_per_sqrt_s = v
        ),
        knob!(
            "sun_misalignment_random_walk_rad_per_sqrt_s",
            "rad/sqrt(s)",
            [0.0, 1.0],
            Value(0.0),
            "random walk of the sun sensor's misalignment",
            |c, v| c.process_noise.sun_misalignment_rad_per_sqrt_s = v
        ),
        knob!(
            "hor_misalignment_random_walk_rad_per_sqrt_s",
            "rad/sqrt(s)",
            [0.0, 1.0],
            Value(0.0),
            "random walk of the horizon sensor's misalignment",
            |c, v| c.process_noise.hor_misalignment_rad_per_sqrt_s = v
        ),
        knob!("field_model_error_nT", "nT", [0.0, 1e4], Value(50.0),
        "stationary 1-sigma per GCRS axis of the geomagnetic model's error, estimated as three \
         Gauss-Markov states (0: off)",
        |c, v| c.field_error_sigma_nT = v),
        knob!(
            "field_model_error_correlation_s",
            "s",
            [1.0, 1e6],
            Value(DEFAULT_FIELD_ERROR_CORRELATION_S),
            "correlation time of the geomagnetic model's error",
            |c, v| c.field_error_correlation_s = v
        ),
        knob!(
            "field_model_error_noise_interval_s",
            "s",
            [0.0, 600.0],
            Value(10.0),
            "the field-model error's noise enters in lumps of this span (0: at every time update)",
            |c, v| c.field_error_noise_interval_s = v
        ),
        knob!(
            "co2_height_error_km",
            "km",
            [0.0, 100.0],
            Value(3.0),
            "1-sigma of the CO2 horizon's height, as measurement noise of each crossing",
            |c, v| c.co2_height_sigma_km = v
        ),
        knob!(
            "gate_probability",
            "",
            [0.5, 1.0 - 1e-15],
            Value(1.0 - 1e-6),
            "probability inside the chi-square gate",
            |c, v| c.gate_probability = v
        ),
        knob!(
            "process_noise_interval_s",
            "s",
            [0.0, 600.0],
            Value(2.0),
            "the random walks' noise enters in lumps of this span (0: at every time update)",
            |c, v| c.process_noise_interval_s = v
        ),
        knob!(
            "max_time_update_step_s",
            "s",
            [0.01, 600.0],
            Value(10.0),
            "longest single time update; longer gaps are cut into pieces",
            |c, v| c.max_time_update_step_s = v
        ),
        knob!(
            "integrator_rtol",
            "",
            [1e-14, 1e-3],
            Value(1e-11),
            "relative tolerance of the reference and transition-matrix integration",
            |c, v| c.integrator_rtol = v
        ),
        knob!(
            "integrator_atol",
            "",
            [0.0, 1.0],
            Value(1e-13),
            "absolute tolerance of that integration",
            |c, v| c.integrator_atol = v
        ),
        knob!(
            whole "failed_span_rejections",
            "",
            [1.0, 50.0],
            Value(DEFAULT_FAILED_SPAN_REJECTIONS),
            "gate rejections n among a sensor's last 2n - 1 measurements that open a failed \
             span of the sensor (a whole number)",
            |c, v| c.failed_span_rejections = v
        ),
        knob!(
            whole "recovery_measurements",
            "",
            [1.0, 3.0],
            Value(DEFAULT_RECOVERY_MEASUREMENTS),
            "consecutive measurements of a failed sensor, assessed but not used, whose \
             chi-square sum inside its recovery_probability quantile ends the span",
            |c, v| c.recovery_measurements = v
        ),
        knob!(
            "recovery_probability",
            "",
            [0.5, 1.0 - 1e-15],
            Value(DEFAULT_RECOVERY_PROBABILITY),
            "probability of the quantile a recovering sensor's chi-square sum must lie within",
            |c, v| c.recovery_probability = v
        ),
        knob!(
            "lost_filter_s",
            "s",
            [0.0, 86400.0],
            Value(DEFAULT_LOST_FILTER_S),
            "every reporting sensor in a failed span this long: the filter is lost and the run \
             restarts from a new fix (0: never)",
            |c, v| c.lost_filter_s = v
        ),
        knob!(
            "reinitialization_gap_s",
            "s",
            [10.0, 1e7],
            Value(DEFAULT_REINITIALIZATION_GAP_S),
            "a gap without measurements longer than this starts the attitude and rate again \
             from the data, the constants kept",
            |c, v| c.reinitialization_gap_s = v
        ),
    ];

/// The knob of this name.
pub fn knob(name: &str) -> Option<&'static Knob> {
    KNOBS.iter().find(|k| k.name == name)
}

/// Every knob's value from `given` (its default when `given` has none), checked against its
/// range: `(name, value)` in table order. A `SameAs` default takes the other knob's value as
/// given or defaulted.
pub fn resolve(
    given: impl Fn(&str) -> Option<f64>,
) -> Result<Vec<(&'static str, f64)>, EstimatorError> {
    fn value_of(entry: &Knob, given: &dyn Fn(&str) -> Option<f64>) -> Result<f64, EstimatorError> {
        if let Some(v) = given(entry.name) {
            return Ok(v);
        }
        match entry.default {
            Value(v) => Ok(v),
            SameAs(other) => value_of(knob(other).expect("a known knob"), given),
        }
    }
    let mut out = Vec::with_capacity(KNOBS.len());
    for knob in &KNOBS {
        let value = value_of(knob, &given)?;
        if !(value >= knob.low && value <= knob.high) || (knob.whole && value.fract() != 0.0) {
            let kind = if knob.whole {
                "a whole number from "
            } else {
                ""
            };
            return Err(EstimatorError::Config {
                name: knob.name,
                message: format!(
                    "{} is {value}; expected {kind}{} to {} {}",
                    knob.name, knob.low, knob.high, knob.unit
                ),
            });
        }
        out.push((knob.name, value));
    }
    Ok(out)
}

/// Sets every knob of `config` from `given` (defaults where it has none) and validates it.
pub fn apply(
    config: &mut EstimatorConfig,
    given: impl Fn(&str) -> Option<f64>,
) -> Result<(), EstimatorError> {
    for (name, value) in resolve(given)? {
        (knob(name).expect("a known knob").set)(config, value);
    }
    config.validate()
}

/// Names of the measurement kinds, by [`super::MeasurementKind`] code: the `sensor` column of
/// the residual table and the binding's `meas_kind` codes.
pub const MEASUREMENT_KINDS: [&str; 4] = ["sun", "mag", "horizon", "sighting"];

/// Why a measurement was not used, by [`super::MeasurementStatus`] code (`""`: used): the
/// `reason` column of the residual table and the summary's counts.
pub const REJECTION_REASONS: [&str; 7] = [
    "",
    "gate",
    "geometry",
    "edge",
    "before start",
    "failed span",
    "moon",
];
