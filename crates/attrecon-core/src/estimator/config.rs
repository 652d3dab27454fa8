//! The estimator's configuration: the ground's knowledge of the spacecraft (nominal inertia,
//! nominal sensor mountings), the noise of each sensor, the process noise, and the filter's
//! own settings. Every field carries its unit; [`EstimatorConfig::validate`] names the first
//! bad one.

// Unit symbols keep their case in names (`N_m`, `nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use super::EstimatorError;
use crate::quaternion::{Quaternion, UNIT_NORM_TOLERANCE};
use nalgebra::{Matrix3, SymmetricEigen};

/// Default gate: a measurement is rejected when its chi-square exceeds the quantile of this
/// probability. With ~170 000 measurements a day, 1e-6 lets through about one false rejection
/// in six days while a gross error (tens of sigma) is always caught.
pub const DEFAULT_GATE_PROBABILITY: f64 = 1.0 - 1e-6;

/// Default longest time update (s). Process noise enters once per time update (see
/// docs/models/estimator.md), so long gaps are cut into pieces this long; 10 s is 1/5 of a
/// spin, short enough that the lumped noise is indistinguishable from the continuous one.
pub const DEFAULT_MAX_TIME_UPDATE_STEP_S: f64 = 10.0;
/// Longest lump of process noise (s): beyond it the lumps would misplace the walks.
pub const MAX_PROCESS_NOISE_INTERVAL_S: f64 = 600.0;
/// Process noise at every time update unless a configuration lumps it (see
/// [`EstimatorConfig::process_noise_interval_s`]).
pub const DEFAULT_PROCESS_NOISE_INTERVAL_S: f64 = 0.0;

/// Default relative tolerance of the reference and transition-matrix integration. A 1 s step
/// then has a local error near 1e-12 rad, far below every sensor's noise, and the transition
/// matrix agrees with finite differences to about 1e-9.
pub const DEFAULT_INTEGRATOR_RTOL: f64 = 1e-11;

/// Default absolute tolerance (the quaternion is O(1), rates O(0.1) rad/s).
pub const DEFAULT_INTEGRATOR_ATOL: f64 = 1e-13;

/// Largest accepted asymmetry of the inertia tensor relative to its largest element (a matrix
/// written out to 12 digits).
pub const INERTIA_SYMMETRY_TOLERANCE: f64 = 1e-12;

/// Default correlation time of the field-model error (s): the ~600 s over which the
/// residual of IGRF along the orbit stays correlated in the validation scenario.
pub const DEFAULT_FIELD_ERROR_CORRELATION_S: f64 = 600.0;

/// Prior 1-sigma (nT) given to the field-model error states when the field error is off
/// (`field_error_sigma_nT = 0`): the states stay in the layout but so tightly pinned at zero
/// that they add ~1e-16 of the 70 nT magnetometer variance, while the prior matrix stays
/// invertible (no infinite information).
pub const FIELD_ERROR_OFF_SIGMA_NT: f64 = 1e-6;

/// Default count of gate rejections among a sensor's last `2n − 1` measurements that opens a
/// failed span of that sensor: a good measurement is rejected with the gate's probability
/// (1e-6 by default), so three among five good ones have a probability near 1e-17, while
/// isolated outliers striking a fraction f of the measurements reach it with about 10 f³
/// (1e-4 at 2 %).
pub const DEFAULT_FAILED_SPAN_REJECTIONS: f64 = 3.0;
/// Default count of consecutive measurements, assessed but not used, whose chi-square sum must
/// lie inside its quantile for the sensor to recover.
pub const DEFAULT_RECOVERY_MEASUREMENTS: f64 = 3.0;
/// Default probability of that quantile: good measurements recover at the first try with 99 %,
/// and a fault that the state's uncertainty half hides (a 440 nT offset against a 150 nT
/// innovation sigma: a chi-square of 26 over 9 components) does not.
pub const DEFAULT_RECOVERY_PROBABILITY: f64 = 0.99;
/// Default time (s) during which every sensor that reports must be in a failed span before the
/// filter counts as lost and the run restarts: six spins of the ALEXIS-like spacecraft, longer
/// than the faults of two sensors that happen together (a moved stretch of telemetry).
pub const DEFAULT_LOST_FILTER_S: f64 = 300.0;
/// Default gap (s) without any measurement after which the dynamic states are started again
/// from the data: with the ALEXIS-like tuning (a disturbance torque walking at 5e-6 N m/√s
/// across the spin axis) an hour without data leaves the spin axis uncertain by some 20 deg,
/// beyond the reach of the linearized measurement models.
pub const DEFAULT_REINITIALIZATION_GAP_S: f64 = 3600.0;

/// Spectral densities of the random walks (sqrt of the power spectral density of the white
/// noise driving each element). Zero switches a walk off; only `disturbance_torque` is on in
/// a usual run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ProcessNoise {
    /// Walk of the body rate (an extra white torque noise per unit inertia).
    pub omega_rad_s_per_sqrt_s: f64,
    /// Walk of the attitude itself.
    pub attitude_rad_per_sqrt_s: f64,
    /// The unmodelled disturbance torque n_d, its body x and y components.
    pub disturbance_torque_N_m_per_sqrt_s: f64,
    /// The same for its body z component, about the spin axis: the inertia error that makes
    /// the transverse walk fast gives almost no torque about the axis, where the eddy currents
    /// are the torque to estimate.
    pub disturbance_torque_spin_axis_N_m_per_sqrt_s: f64,
    pub eddy_coefficient_N_m_s_T2_per_sqrt_s: f64,
    pub mag_misalignment_rad_per_sqrt_s: f64,
    pub mag_bias_nT_per_sqrt_s: f64,
    pub sun_misalignment_rad_per_sqrt_s: f64,
    pub hor_misalignment_rad_per_sqrt_s: f64,
}

impl ProcessNoise {
    /// `(first error index, length, spectral density)` of every group, in error-state order.
    pub fn groups(&self) -> [(usize, usize, f64); 9] {
        use super::state::*;
        [
            (DX_OMEGA, 3, self.omega_rad_s_per_sqrt_s),
            (DX_THETA, 3, self.attitude_rad_per_sqrt_s),
            (DX_N_D, 2, self.disturbance_torque_N_m_per_sqrt_s),
            (
                DX_N_D + 2,
                1,
                self.disturbance_torque_spin_axis_N_m_per_sqrt_s,
            ),
            (DX_K_E, 1, self.eddy_coefficient_N_m_s_T2_per_sqrt_s),
            (DX_THETA_MAG, 3, self.mag_misalignment_rad_per_sqrt_s),
            (DX_B_MAG, 3, self.mag_bias_nT_per_sqrt_s),
            (DX_THETA_SUN, 3, self.sun_misalignment_rad_per_sqrt_s),
            (DX_THETA_HOR, 3, self.hor_misalignment_rad_per_sqrt_s),
        ]
    }

    fn named(&self) -> [(&'static str, f64); 9] {
        [
            (
                "omega_random_walk_rad_s_per_sqrt_s",
                self.omega_rad_s_per_sqrt_s,
            ),
            (
                "attitude_random_walk_rad_per_sqrt_s",
                self.attitude_rad_per_sqrt_s,
            ),
            (
                "disturbance_torque_random_walk_N_m_per_sqrt_s",
                self.disturbance_torque_N_m_per_sqrt_s,
            ),
            (
                "disturbance_torque_spin_axis_random_walk_N_m_per_sqrt_s",
                self.disturbance_torque_spin_axis_N_m_per_sqrt_s,
            ),
            (
                "eddy_coefficient_random_walk_N_m_s_T2_per_sqrt_s",
                self.eddy_coefficient_N_m_s_T2_per_sqrt_s,
            ),
            (
                "mag_misalignment_random_walk_rad_per_sqrt_s",
                self.mag_misalignment_rad_per_sqrt_s,
            ),
            (
                "mag_bias_random_walk_nT_per_sqrt_s",
                self.mag_bias_nT_per_sqrt_s,
            ),
            (
                "sun_misalignment_random_walk_rad_per_sqrt_s",
                self.sun_misalignment_rad_per_sqrt_s,
            ),
            (
                "hor_misalignment_random_walk_rad_per_sqrt_s",
                self.hor_misalignment_rad_per_sqrt_s,
            ),
        ]
    }
}

/// The field-model error as a first-order Gauss-Markov process per GCRS axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldErrorModel {
    /// Stationary 1-sigma (nT); 0 means off.
    pub sigma_nT: f64,
    pub correlation_s: f64,
}

impl FieldErrorModel {
    /// Whether the field-model error is estimated (a positive sigma).
    pub fn is_on(&self) -> bool {
        self.sigma_nT > 0.0
    }

    /// The per-axis transition over `dt_s`: `exp(-dt/τ)`, or 1 when off (the pinned states
    /// then keep their prior information instead of gaining a factor `exp(dt/τ)` per step
    /// with no noise to balance it).
    pub fn transition(&self, dt_s: f64) -> f64 {
        if self.is_on() {
            (-dt_s / self.correlation_s).exp()
        } else {
            1.0
        }
    }

    /// The discrete process-noise variance per axis over `dt_s` (nT^2),
    /// `σ² (1 − exp(−2 dt/τ))` (by expm1: no cancellation for short steps); 0 when off.
    pub fn noise_variance_nT2(&self, dt_s: f64) -> f64 {
        if self.is_on() {
            -self.sigma_nT * self.sigma_nT * (-2.0 * dt_s / self.correlation_s).exp_m1()
        } else {
            0.0
        }
    }
}

/// Everything the filter needs besides the environment and the data.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimatorConfig {
    /// Nominal inertia tensor about the centre of mass, body axes (kg m^2), products included.
    pub inertia_body_kg_m2: Matrix3<f64>,
    /// Nominal mountings `q_sensor_body` (scalar first). The sun sensor's boresight and the
    /// horizon sensor's line of sight are sensor +z.
    pub q_sun_body_nominal: Quaternion,
    pub q_mag_body_nominal: Quaternion,
    pub q_hor_body_nominal: Quaternion,
    /// 1-sigma of each fine sun sensor angle (rad).
    pub sun_sigma_rad: f64,
    /// 1-sigma per magnetometer axis (nT): the white part (sensor noise, and the field-model
    /// error too when it is not estimated).
    pub mag_sigma_nT: f64,
    /// Stationary 1-sigma per GCRS axis of the field-model error (nT), a first-order
    /// Gauss-Markov process estimated as three states. 0 switches it off: the states are then
    /// constant (transition 1, no process noise) and pinned at zero by their prior.
    pub field_error_sigma_nT: f64,
    /// Correlation time of the field-model error (s).
    pub field_error_correlation_s: f64,
    /// 1-sigma of a horizon crossing time (s).
    pub horizon_timing_sigma_s: f64,
    /// Nominal height of the infrared (CO2) horizon above the WGS-84 ellipsoid (km).
    pub co2_height_km: f64,
    /// 1-sigma of that height (km).
    pub co2_height_sigma_km: f64,
    pub process_noise: ProcessNoise,
    /// Probability inside the chi-square gate, in (0, 1).
    pub gate_probability: f64,
    /// Longest single time update (s).
    pub max_time_update_step_s: f64,
    /// The process noise enters in lumps of this span (s): at the first time update of each
    /// span, with the variance of the whole span (or of the update, when longer); the others
    /// carry none. 0: at every time update. The walks and the field error change over
    /// minutes to hours, so a lump of a few seconds is the same model to a fraction of its
    /// variance, and an update without noise is a fraction of the cost (docs/design.md §22).
    pub process_noise_interval_s: f64,
    /// The field-model error's noise enters in lumps of its own span (s), on the same rule;
    /// 0: at every time update. Its correlation time is minutes, so its lumps can be longer
    /// than the torque walks', and a time update without its inputs reduces only the rows
    /// down to the torque's instead of down to the field error's (docs/design.md §30).
    pub field_error_noise_interval_s: f64,
    pub integrator_rtol: f64,
    pub integrator_atol: f64,
    /// Half-width of the horizon sensor's field of view (rad): the Moon gives a crossing when
    /// the line of sight passes within this much of its disc. 0: a line of sight without
    /// width (the simulator's model).
    pub horizon_field_of_view_half_rad: f64,
    /// Gate rejections among a sensor's last `2n − 1` measurements that open a failed span
    /// (a whole number).
    pub failed_span_rejections: f64,
    /// Consecutive measurements whose chi-square sum must lie inside its quantile of
    /// `recovery_probability` for a failed sensor to recover (a whole number, 1 to 3).
    pub recovery_measurements: f64,
    pub recovery_probability: f64,
    /// Every reporting sensor in a failed span this long (s): the filter is lost and the run
    /// restarts. 0: never.
    pub lost_filter_s: f64,
    /// A gap without measurements longer than this (s) starts the dynamic states again from
    /// the data (the driver of python/attrecon/estimation/segments.py reads it).
    pub reinitialization_gap_s: f64,
    /// The fold's reset carries the body relabeling's blind direction onto the new
    /// reference's (estimator::relabeling, docs/design.md §40). Off, the plain first-order
    /// reset, which lets the spin phase walk along that direction over days; kept to measure
    /// what the relabeled reset changes.
    pub relabeled_reset: bool,
}

impl EstimatorConfig {
    /// A configuration with the given inertia and mountings and the defaults of the ALEXIS-like
    /// scenario for everything else (0.02 deg sun sensor, 70 nT magnetometer with field-model
    /// error, 5 ms horizon timing, 40 +- 3 km CO2 layer, 1e-9 N m/sqrt(s) disturbance walk).
    pub fn with_mountings(
        inertia_body_kg_m2: Matrix3<f64>,
        q_sun_body_nominal: Quaternion,
        q_mag_body_nominal: Quaternion,
        q_hor_body_nominal: Quaternion,
    ) -> Self {
        Self {
            inertia_body_kg_m2,
            q_sun_body_nominal,
            q_mag_body_nominal,
            q_hor_body_nominal,
            sun_sigma_rad: 0.02f64.to_radians(),
            mag_sigma_nT: 70.0,
            field_error_sigma_nT: 0.0,
            field_error_correlation_s: DEFAULT_FIELD_ERROR_CORRELATION_S,
            horizon_timing_sigma_s: 0.005,
            co2_height_km: 40.0,
            co2_height_sigma_km: 3.0,
            process_noise: ProcessNoise {
                disturbance_torque_N_m_per_sqrt_s: 1e-9,
                disturbance_torque_spin_axis_N_m_per_sqrt_s: 1e-9,
                ..ProcessNoise::default()
            },
            gate_probability: DEFAULT_GATE_PROBABILITY,
            max_time_update_step_s: DEFAULT_MAX_TIME_UPDATE_STEP_S,
            process_noise_interval_s: DEFAULT_PROCESS_NOISE_INTERVAL_S,
            field_error_noise_interval_s: DEFAULT_PROCESS_NOISE_INTERVAL_S,
            integrator_rtol: DEFAULT_INTEGRATOR_RTOL,
            integrator_atol: DEFAULT_INTEGRATOR_ATOL,
            horizon_field_of_view_half_rad: 0.0,
            failed_span_rejections: DEFAULT_FAILED_SPAN_REJECTIONS,
            recovery_measurements: DEFAULT_RECOVERY_MEASUREMENTS,
            recovery_probability: DEFAULT_RECOVERY_PROBABILITY,
            lost_filter_s: DEFAULT_LOST_FILTER_S,
            reinitialization_gap_s: DEFAULT_REINITIALIZATION_GAP_S,
            relabeled_reset: true,
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let bad =
            |name: &'static str, message: String| Err(EstimatorError::Config { name, message });
        let inertia = &self.inertia_body_kg_m2;
        if inertia.iter().any(|v| !v.is_finite()) {
            return bad(
                "inertia_body_kg_m2",
                format!("inertia_body_kg_m2 is {inertia:?}; expected finite numbers"),
            );
        }
        let asymmetry = (inertia - inertia.transpose()).amax();
        if asymmetry > INERTIA_SYMMETRY_TOLERANCE * inertia.amax() {
            return bad(
                "inertia_body_kg_m2",
                format!(
                    "inertia_body_kg_m2 differs from its transpose by {asymmetry:e} kg m^2; \
                     expected a symmetric tensor"
                ),
            );
        }
        let moments = SymmetricEigen::new((inertia + inertia.transpose()) * 0.5).eigenvalues;
        if moments.iter().any(|m| m.is_nan() || *m <= 0.0) {
            return bad(
                "inertia_body_kg_m2",
                format!(
                    "inertia_body_kg_m2 has principal moments {:?} kg m^2; expected all positive",
                    moments.as_slice()
                ),
            );
        }
        for (name, q) in [
            ("q_sun_body_nominal", &self.q_sun_body_nominal),
            ("q_mag_body_nominal", &self.q_mag_body_nominal),
            ("q_hor_body_nominal", &self.q_hor_body_nominal),
        ] {
            if !q.is_unit(UNIT_NORM_TOLERANCE) {
                return bad(
                    name,
                    format!(
                        "{name} has norm {:.9}; expected a unit quaternion (norm within \
                         {UNIT_NORM_TOLERANCE:e} of 1)",
                        q.norm()
                    ),
                );
            }
        }
        let positive = [
            ("sun_sigma_rad", self.sun_sigma_rad),
            ("mag_sigma_nT", self.mag_sigma_nT),
            ("horizon_timing_sigma_s", self.horizon_timing_sigma_s),
            ("max_time_update_step_s", self.max_time_update_step_s),
            ("field_error_correlation_s", self.field_error_correlation_s),
        ];
        for (name, value) in positive {
            if !(value > 0.0 && value.is_finite()) {
                return bad(
                    name,
                    format!("{name} is {value}; expected a positive finite number"),
                );
            }
        }
        let non_negative = [
            ("co2_height_km", self.co2_height_km),
            ("co2_height_sigma_km", self.co2_height_sigma_km),
            ("field_error_sigma_nT", self.field_error_sigma_nT),
        ];
        for (name, value) in non_negative.into_iter().chain(self.process_noise.named()) {
            if !(value >= 0.0 && value.is_finite()) {
                return bad(
                    name,
                    format!("{name} is {value}; expected a finite number >= 0"),
                );
            }
        }
        let intervals = [
            ("process_noise_interval_s", self.process_noise_interval_s),
            (
                "field_error_noise_interval_s",
                self.field_error_noise_interval_s,
            ),
        ];
        for (name, value) in intervals {
            if !(0.0..=MAX_PROCESS_NOISE_INTERVAL_S).contains(&value) {
                return bad(
                    name,
                    format!(
                        "{name} is {value}; expected 0 (every time update) to \
                         {MAX_PROCESS_NOISE_INTERVAL_S} s"
                    ),
                );
            }
        }
        if !(self.gate_probability > 0.0 && self.gate_probability < 1.0) {
            return bad(
                "gate_probability",
                format!(
                    "gate_probability is {}; expected a probability strictly between 0 and 1",
                    self.gate_probability
                ),
            );
        }
        let counts = [
            (
                "failed_span_rejections",
                self.failed_span_rejections,
                1.0,
                50.0,
            ),
            (
                "recovery_measurements",
                self.recovery_measurements,
                1.0,
                3.0,
            ),
        ];
        for (name, value, low, high) in counts {
            if !(value >= low && value <= high && value.fract() == 0.0) {
                return bad(
                    name,
                    format!("{name} is {value}; expected a whole number from {low} to {high}"),
                );
            }
        }
        if !(self.recovery_probability > 0.0 && self.recovery_probability < 1.0) {
            return bad(
                "recovery_probability",
                format!(
                    "recovery_probability is {}; expected a probability strictly between 0 \
                     and 1",
                    self.recovery_probability
                ),
            );
        }
        let spans = [
            ("lost_filter_s", self.lost_filter_s),
            ("reinitialization_gap_s", self.reinitialization_gap_s),
            (
                "horizon_field_of_view_half_rad",
                self.horizon_field_of_view_half_rad,
            ),
        ];
        for (name, value) in spans {
            if !(value >= 0.0 && value.is_finite()) {
                return bad(
                    name,
                    format!("{name} is {value}; expected a finite number >= 0"),
                );
            }
        }
        // The integrator's own limits (see integrator::Dop853Options::validate).
        if !(self.integrator_rtol >= 1e-14 && self.integrator_rtol < 1e-3) {
            return bad(
                "integrator_rtol",
                format!(
                    "integrator_rtol is {}; expected 1e-14 <= rtol < 1e-3",
                    self.integrator_rtol
                ),
            );
        }
        if !(self.integrator_atol >= 0.0 && self.integrator_atol.is_finite()) {
            return bad(
                "integrator_atol",
                format!(
                    "integrator_atol is {}; expected a finite number >= 0",
                    self.integrator_atol
                ),
            );
        }
        Ok(())
    }

    /// The field-model error process of this configuration.
    pub fn field_error(&self) -> FieldErrorModel {
        FieldErrorModel {
            sigma_nT: self.field_error_sigma_nT,
            correlation_s: self.field_error_correlation_s,
        }
    }

    /// The normalized nominal mountings (validated as unit first).
    pub fn mountings(&self) -> (Quaternion, Quaternion, Quaternion) {
        let n = |q: &Quaternion| q.normalize().unwrap_or(*q);
        (
            n(&self.q_sun_body_nominal),
            n(&self.q_mag_body_nominal),
            n(&self.q_hor_body_nominal),
        )
    }
}
