//! The sequential driver: runs the filter over a sorted measurement stream and reports the
//! state and its 1-sigma at requested output times, a residual record for every measurement,
//! and (optionally) what a fixed-interval smoother needs from every time update.
//!
//! The filter's time axis is the union of the measurement epochs and the output times, with
//! gaps cut into pieces of at most `max_time_update_step_s`; each piece is one time update
//! (and one smoother record). Outputs between measurements thus come from the reference
//! propagated from the last update and the time-updated `R`, exactly as a separate prediction
//! would give, and the smoother later has a record at every output time. All measurements
//! with the same time stamp form one epoch: each is gated against the estimate so far and
//! applied, then the estimate is folded into the reference once.

// Unit symbols keep their case in names (`b_gcrs_nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use super::config::EstimatorConfig;
use super::dynamics::{
    check_output_times, invert_dynamic_transition, CoilSchedule, FilterDynamics, FilterEnvironment,
    PropagationStats,
};
use super::measurements::{horizon_model, magnetometer_model, sun_sensor_model, HorizonGeometry};
use super::offload::{Chunk, Offload};
use super::srif::{
    chi_square_quantile, fold_and_reset_with, innovation, sigmas_from_sqrt_info_with,
    sqrt_info_from_upper_triangle, srif_time_update_with_decay, upper_triangle_columns,
    TimeUpdateWork, UPPER_TRIANGLE_LEN,
};
use super::state::{
    DynamicTransition, ErrorVector, ReferenceState, SqrtInfo, DX_B_ERR, DX_OMEGA, DX_THETA,
    DYNAMIC_LEN, ERROR_LEN, FIELD_ERROR_LEN, KINEMATIC_LEN, STATE_LEN,
};
use super::EstimatorError;
use crate::householder::{self, LinalgError};
use crate::quaternion::{is_rotation_matrix, skew, ROTATION_MATRIX_TOLERANCE};
use nalgebra::{Const, DMatrix, DVector, Dyn, Matrix3, OMatrix, SMatrix, SVector, Vector3};
use std::ops::AddAssign;

/// How far (1e-6) a direction given as a unit vector may be from unit length.
pub const UNIT_VECTOR_TOLERANCE: f64 = 1e-6;

/// Which sensor a measurement comes from; the codes are the binding's `meas_kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum MeasurementKind {
    Sun = 0,
    Magnetometer = 1,
    Horizon = 2,
}

/// The edge of a horizon crossing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HorizonEdge {
    /// The line of sight enters the Earth (g falls through zero).
    EarthIn,
    /// It leaves the Earth (g rises through zero).
    EarthOut,
}

/// One measurement with the environment its model needs, computed at its time by Python.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MeasurementData {
    Sun {
        alpha_rad: f64,
        beta_rad: f64,
        /// The apparent Sun direction (unit).
        sun_gcrs: Vector3<f64>,
    },
    Magnetometer {
        reading_nT: Vector3<f64>,
        /// The model field (IGRF) at the spacecraft.
        b_gcrs_nT: Vector3<f64>,
    },
    Horizon {
        edge: HorizonEdge,
        r_itrs_km: Vector3<f64>,
        gcrs_to_itrs: Matrix3<f64>,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    pub t_s: f64,
    pub data: MeasurementData,
}

impl Measurement {
    pub fn kind(&self) -> MeasurementKind {
        match self.data {
            MeasurementData::Sun { .. } => MeasurementKind::Sun,
            MeasurementData::Magnetometer { .. } => MeasurementKind::Magnetometer,
            MeasurementData::Horizon { .. } => MeasurementKind::Horizon,
        }
    }
}

/// What became of a measurement; the codes are the binding's `status`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum MeasurementStatus {
    Used = 0,
    /// Its chi-square exceeded the gate.
    RejectedGate = 1,
    /// The model is undefined at the estimate (Sun behind the sensor, line of sight along the
    /// vertical, inside the horizon, zero noise).
    RejectedGeometry = 2,
    /// A horizon crossing whose predicted direction (in or out) disagrees with the report.
    RejectedEdge = 3,
    /// Before the filter's start time.
    BeforeStart = 4,
}

/// Names of the status codes, in code order.
pub const STATUS_NAMES: [&str; 5] = [
    "used",
    "rejected_gate",
    "rejected_geometry",
    "rejected_edge",
    "before_start",
];

/// One component of one measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResidualRecord {
    /// Position of the measurement in the input stream.
    pub measurement_index: usize,
    pub t_s: f64,
    pub kind: MeasurementKind,
    /// 0, 1 for α, β; 0, 1, 2 for the magnetometer axes; 0 for a horizon crossing.
    pub component: u8,
    /// 1-sigma of the measurement noise (rad, nT, or rad of g).
    pub sigma: f64,
    /// Measured minus predicted by the estimate just before this measurement.
    pub prefit: f64,
    /// Measured minus predicted by the reference after its epoch's update (nonlinear).
    pub postfit: f64,
    /// `prefit / sigma`.
    pub prefit_whitened: f64,
    /// 1-sigma of the prefit residual, `sqrt(sigma^2 + (H P Hᵀ)_ii)`.
    pub innovation_sigma: f64,
    /// `dᵀ S^-1 d` of the whole measurement (the gate's statistic).
    pub chi_square: f64,
    pub status: MeasurementStatus,
    /// `dg/dt` for a horizon crossing (rad/s; the timing residual is `-prefit / rate`), NaN
    /// otherwise.
    pub horizon_rate_rad_s: f64,
}

/// What the smoother needs, per time update from `t_start_s[k]` to `t_end_s[k]`
/// (`x_{k+1} = Φ_k (x_k + E w_k)`, `E` selecting `noise_indices`):
///
/// * `phi_top[k]`: rows δω, δθ of the dynamic-block Φ, row-major (6 x 10); the other rows
///   are `[0 0 I 0; 0 0 0 1]` and the calibration block the identity;
/// * `phi_field[k]`: the field-model error's transition `exp(-dt/τ)` (1 when off), the same
///   on its three axes: Φ's diagonal block after the dynamic one is `phi_field[k] I`;
/// * `noise_span_s[k * nw + j]`: the span whose process noise entered through input `j` at
///   step `k` (s; 0 where the input's lump was not due, see
///   [`EstimatorConfig::process_noise_interval_s`] and
///   [`EstimatorConfig::field_error_noise_interval_s`]); `E`'s column `j` is zero then;
/// * `starred`: for each step, in order, the rows `[R_w* | R_wx* | z_w*]` (`nw + 33 + 1`
///   numbers each, row-major) of the noise inputs that carried noise there, in input order;
///   an input without noise that step would have the row `[e_j | 0 | 0]`, which is not kept,
///   and a step without noise has none (its `w_k` is empty).
///   The field-model error's noise inputs are scaled so that `E` stays a selection:
///   `w = Φ⁻¹ G w_true`, variance `σ² (1 − φ_span²) / φ²` (`φ` the step's decay, `φ_span`
///   the span's);
/// * `dx_hat[k]`: the correction folded into the reference at `t_end_s[k]` (zero when there
///   was no measurement). The starred rows refer to the error about the reference before that
///   correction; the smoothed error at `t_end_s[k]` about the reference after it maps back
///   through `δx⁻ = J⁻¹ δx⁺ + dx_hat` (the reset Jacobian of docs/models/estimator.md). The
///   reference itself is not kept: at an output epoch it is the filter's output state, which
///   is all the smoother reads it for.
#[derive(Clone, Debug, PartialEq)]
pub struct SmootherRecord {
    pub noise_indices: Vec<usize>,
    pub t_start_s: Vec<f64>,
    pub t_end_s: Vec<f64>,
    pub phi_top: Vec<[f64; KINEMATIC_LEN * DYNAMIC_LEN]>,
    pub phi_field: Vec<f64>,
    pub noise_span_s: Vec<f64>,
    pub starred: Vec<f64>,
    pub dx_hat: Vec<[f64; ERROR_LEN]>,
    /// The correction at the start time (measurements at `t0_s`).
    pub initial_dx_hat: [f64; ERROR_LEN],
}

impl SmootherRecord {
    pub fn len(&self) -> usize {
        self.t_end_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_end_s.is_empty()
    }

    /// Bytes held per time update (for memory budgets), on average over the record.
    pub fn bytes_per_step(&self) -> usize {
        let steps = self.len().max(1);
        8 * (3 + self.noise_indices.len() + KINEMATIC_LEN * DYNAMIC_LEN + ERROR_LEN)
            + 8 * self.starred.len() / steps
    }
}

/// Counts of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunStats {
    pub epochs: usize,
    pub time_updates: usize,
    pub measurements_used: usize,
    pub measurements_rejected: usize,
    pub propagation: PropagationStats,
}

/// The filter's products.
#[derive(Clone, Debug, PartialEq)]
pub struct FilterRun {
    pub output_t_s: Vec<f64>,
    pub output_x: Vec<[f64; STATE_LEN]>,
    pub output_sigma: Vec<[f64; ERROR_LEN]>,
    pub residuals: Vec<ResidualRecord>,
    pub record: Option<SmootherRecord>,
    /// The filter at the end: time, reference and square-root information (z is zero).
    pub final_t_s: f64,
    pub final_x: [f64; STATE_LEN],
    pub final_r: Vec<f64>,
    pub stats: RunStats,
}

impl Default for FilterRun {
    fn default() -> Self {
        Self {
            output_t_s: Vec::new(),
            output_x: Vec::new(),
            output_sigma: Vec::new(),
            residuals: Vec::new(),
            record: None,
            final_t_s: 0.0,
            final_x: [0.0; STATE_LEN],
            final_r: Vec::new(),
            stats: RunStats::default(),
        }
    }
}

type NoiseMatrix = OMatrix<f64, Const<ERROR_LEN>, Dyn>;

/// Where the filter is: reference, information array and the work buffers of the updates.
struct Filter<'a> {
    dynamics: FilterDynamics<'a>,
    config: &'a EstimatorConfig,
    q_sun: crate::Quaternion,
    q_mag: crate::Quaternion,
    q_hor: crate::Quaternion,
    /// Gate per measurement dimension (index 1 ..= 3).
    gate: [f64; 4],
    x: ReferenceState,
    r: SqrtInfo,
    z: ErrorVector,
    /// `(error index, spectral density)` per noise input; the field-model error's inputs
    /// (indices `DX_B_ERR..DX_B_ERR + 3`) carry its sigma instead.
    noise: Vec<(usize, f64)>,
    e: NoiseMatrix,
    r_w: DMatrix<f64>,
    z_w: DVector<f64>,
    /// The same without noise inputs, for the time updates between the lumps.
    e_none: NoiseMatrix,
    r_w_none: DMatrix<f64>,
    z_w_none: DVector<f64>,
    /// The lumps per noise input: [`Lump::Walks`] or [`Lump::FieldError`].
    noise_lump: Vec<Lump>,
    /// The end of each lump's span whose process noise has entered (s), by [`Lump`].
    noise_until_s: [f64; 2],
    /// The span whose noise enters at the current time update, per noise input (s).
    input_span_s: Vec<f64>,
    work: TimeUpdateWork,
    /// The build of the linear-algebra kernels, found once per run.
    simd: householder::Simd,
    step_hint_s: Option<f64>,
    record: Option<SmootherRecord>,
    stats: RunStats,
}

/// A measurement's prediction in the common form the update needs.
struct Predicted<const P: usize> {
    observed: SVector<f64, P>,
    predicted: SVector<f64, P>,
    jacobian: SMatrix<f64, P, ERROR_LEN>,
    sigma: SVector<f64, P>,
    horizon_rate_rad_s: f64,
}

// One lives on the stack per measurement; boxing the larger variants would allocate per
// measurement for nothing.
#[allow(clippy::large_enum_variant)]
enum Prediction {
    Sun(Predicted<2>),
    Magnetometer(Predicted<3>),
    Horizon(Predicted<1>),
    Refused(MeasurementStatus, usize),
}

impl<'a> Filter<'a> {
    fn predict(&self, m: &Measurement) -> Result<Prediction, EstimatorError> {
        let x = &self.x;
        let config = self.config;
        Ok(match m.data {
            MeasurementData::Sun {
                alpha_rad,
                beta_rad,
                sun_gcrs,
            } => match sun_sensor_model(x, &sun_gcrs, &self.q_sun) {
                Ok(p) => Prediction::Sun(Predicted {
                    observed: SVector::<f64, 2>::new(alpha_rad, beta_rad),
                    predicted: p.value,
                    jacobian: p.jacobian,
                    sigma: SVector::<f64, 2>::repeat(config.sun_sigma_rad),
                    horizon_rate_rad_s: f64::NAN,
                }),
                Err(_) => Prediction::Refused(MeasurementStatus::RejectedGeometry, 2),
            },
            MeasurementData::Magnetometer {
                reading_nT,
                b_gcrs_nT,
            } => {
                let p = magnetometer_model(x, &b_gcrs_nT, &self.q_mag);
                Prediction::Magnetometer(Predicted {
                    observed: reading_nT,
                    predicted: p.value,
                    jacobian: p.jacobian,
                    sigma: SVector::<f64, 3>::repeat(config.mag_sigma_nT),
                    horizon_rate_rad_s: f64::NAN,
                })
            }
            MeasurementData::Horizon {
                edge,
                r_itrs_km,
                gcrs_to_itrs,
            } => {
                let v_gcrs_km_s = self.dynamics.environment().sample(m.t_s)?.v_gcrs_km_s;
                let geometry = HorizonGeometry {
                    r_itrs_km,
                    gcrs_to_itrs,
                    v_gcrs_km_s,
                };
                match horizon_model(x, &geometry, &self.q_hor, config.co2_height_km) {
                    Ok(p) => {
                        let sigma =
                            p.sigma_rad(config.horizon_timing_sigma_s, config.co2_height_sigma_km);
                        let agrees = match edge {
                            HorizonEdge::EarthIn => p.g_rate_rad_s < 0.0,
                            HorizonEdge::EarthOut => p.g_rate_rad_s > 0.0,
                        };
                        if !(sigma > 0.0 && sigma.is_finite()) {
                            Prediction::Refused(MeasurementStatus::RejectedGeometry, 1)
                        } else if !agrees {
                            Prediction::Refused(MeasurementStatus::RejectedEdge, 1)
                        } else {
                            Prediction::Horizon(Predicted {
                                observed: SVector::<f64, 1>::zeros(),
                                predicted: SVector::<f64, 1>::new(p.g_rad),
                                jacobian: p.jacobian,
                                sigma: SVector::<f64, 1>::new(sigma),
                                horizon_rate_rad_s: p.g_rate_rad_s,
                            })
                        }
                    }
                    Err(_) => Prediction::Refused(MeasurementStatus::RejectedGeometry, 1),
                }
            }
        })
    }

    /// Gates and applies one measurement; appends its residual rows (postfit filled later).
    fn update<const P: usize>(
        &mut self,
        index: usize,
        m: &Measurement,
        p: &Predicted<P>,
        residuals: &mut Vec<ResidualRecord>,
    ) -> Result<bool, EstimatorError> {
        let mut h = p.jacobian;
        let mut y = p.observed - p.predicted;
        for i in 0..P {
            let w = 1.0 / p.sigma[i];
            h.row_mut(i).scale_mut(w);
            y[i] *= w;
        }
        let inn = innovation(&self.r, &self.z, &h, &y)?;
        let used = inn.chi_square <= self.gate[P];
        if used {
            householder::srif_measurement_update_fixed(&mut self.r, &mut self.z, &mut h, &mut y);
            self.stats.measurements_used += 1;
        } else {
            self.stats.measurements_rejected += 1;
        }
        let status = if used {
            MeasurementStatus::Used
        } else {
            MeasurementStatus::RejectedGate
        };
        for i in 0..P {
            residuals.push(ResidualRecord {
                measurement_index: index,
                t_s: m.t_s,
                kind: m.kind(),
                component: i as u8,
                sigma: p.sigma[i],
                prefit: inn.residual[i] * p.sigma[i],
                postfit: f64::NAN,
                prefit_whitened: inn.residual[i],
                innovation_sigma: p.sigma[i] * inn.variance[i].sqrt(),
                chi_square: inn.chi_square,
                status,
                horizon_rate_rad_s: p.horizon_rate_rad_s,
            });
        }
        Ok(used)
    }

    fn time_update(&mut self, t0_s: f64, t1_s: f64) -> Result<(), EstimatorError> {
        let (x_next, phi) = self.dynamics.propagate_with_transition(
            &self.x,
            t0_s,
            t1_s,
            &mut self.step_hint_s,
            &mut self.stats.propagation,
        )?;
        let phi_inv = invert_dynamic_transition(&phi).ok_or_else(|| {
            EstimatorError::Input(format!(
                "the transition matrix from {t0_s} s to {t1_s} s is singular; expected an \
                 invertible one (is the state finite?)"
            ))
        })?;
        let dt_s = t1_s - t0_s;
        let spans_s = [Lump::Walks, Lump::FieldError].map(|lump| self.noise_span(lump, t0_s, dt_s));
        let field = self.dynamics.field_error();
        let phi_field = field.transition(dt_s);
        let noisy = spans_s.iter().any(|span| *span > 0.0);
        if noisy {
            // x⁺ = φ (x + w) with w = w_true / φ keeps E a selection (see SmootherRecord);
            // w_true carries the field error's noise over the whole span. An input whose
            // lump is not due has no column in E and unit information (its row stays apart).
            for (col, ((index, density), lump)) in
                self.noise.iter().zip(&self.noise_lump).enumerate()
            {
                let span_s = spans_s[*lump as usize];
                self.input_span_s[col] = span_s;
                self.e[(*index, col)] = if span_s > 0.0 { 1.0 } else { 0.0 };
                self.r_w[(col, col)] = if span_s == 0.0 {
                    1.0
                } else if *lump == Lump::FieldError {
                    phi_field / field.noise_variance_nT2(span_s).sqrt()
                } else {
                    1.0 / (density * span_s.sqrt())
                };
            }
        }
        let (e, r_w, z_w) = if noisy {
            (&self.e, &self.r_w, &self.z_w)
        } else {
            (&self.e_none, &self.r_w_none, &self.z_w_none)
        };
        let decay_inv = [1.0 / phi_field; FIELD_ERROR_LEN];
        // Off, φ = 1: nothing decays.
        let decay: &[f64] = if field.is_on() { &decay_inv } else { &[] };
        srif_time_update_with_decay(
            &mut self.r,
            &mut self.z,
            &phi_inv,
            decay,
            e,
            r_w,
            z_w,
            &mut self.work,
        )?;
        self.x = x_next;
        self.stats.time_updates += 1;
        if let Some(record) = self.record.as_mut() {
            record.t_start_s.push(t0_s);
            record.t_end_s.push(t1_s);
            record.phi_top.push(std::array::from_fn(|k| {
                phi[(k / DYNAMIC_LEN, k % DYNAMIC_LEN)]
            }));
            record.phi_field.push(phi_field);
            if noisy {
                record.noise_span_s.extend_from_slice(&self.input_span_s);
                // An input whose lump was not due has the row [e_j | 0 | 0]: not kept.
                for (i, span_s) in self.input_span_s.iter().enumerate() {
                    if *span_s > 0.0 {
                        record.starred.extend_from_slice(self.work.starred_row(i));
                    }
                }
            } else {
                record
                    .noise_span_s
                    .extend(std::iter::repeat_n(0.0, self.noise.len()));
            }
            record.dx_hat.push([0.0; ERROR_LEN]);
        }
        Ok(())
    }

    /// The span (s) of `lump`'s process noise that enters at the time update from `t0_s`
    /// lasting `dt_s`: 0 inside a span already covered (or without inputs in the lump); else
    /// the lump's configured span, or the update itself when longer (or when every update
    /// carries its own noise).
    fn noise_span(&mut self, lump: Lump, t0_s: f64, dt_s: f64) -> f64 {
        if !self.noise_lump.contains(&lump) {
            return 0.0;
        }
        let interval_s = match lump {
            Lump::Walks => self.config.process_noise_interval_s,
            Lump::FieldError => self.config.field_error_noise_interval_s,
        };
        let until_s = &mut self.noise_until_s[lump as usize];
        // A time update that starts within a microsecond of the span's end starts the next.
        if t0_s < *until_s - NOISE_SPAN_SLACK_S {
            return 0.0;
        }
        let span_s = dt_s.max(interval_s);
        *until_s = t0_s + span_s;
        span_s
    }
}

/// The two schedules of process-noise lumps: the walks (disturbance torque and the other
/// configured random walks) every `process_noise_interval_s`, the field-model error every
/// `field_error_noise_interval_s`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Lump {
    Walks = 0,
    FieldError = 1,
}

/// Moves a square-root information matrix between the body-axes rate error `δω_b` and the
/// filter's `δω` (state module), `δω_b = δω + [ω x] δθ`: `sign` 1 takes `R` about
/// `[δω_b, δθ, ...]` to `R` about `[δω, δθ, ...]` (`R ← R (I + L)`), −1 back (`R (I − L)`).
/// `R` must be upper triangular: then only the attitude columns' first three rows change,
/// by the rate columns' (the only rows they fill) times `±[ω x]`, and `R` stays triangular.
/// Nothing below the diagonal is read.
pub fn rate_error_columns(r: &mut SqrtInfo, omega_rad_s: &Vector3<f64>, sign: f64) {
    let change = r.fixed_view::<3, 3>(DX_OMEGA, DX_OMEGA) * skew(omega_rad_s) * sign;
    r.fixed_view_mut::<3, 3>(DX_OMEGA, DX_THETA)
        .add_assign(&change);
}

/// Time stamps carry rounding of order 1e-12 s: a span ending this close to a time update's
/// start is taken as ending at it.
const NOISE_SPAN_SLACK_S: f64 = 1e-6;

fn check_unit(name: String, v: &Vector3<f64>) -> Result<(), EstimatorError> {
    if v.iter().all(|c| c.is_finite()) && (v.norm() - 1.0).abs() <= UNIT_VECTOR_TOLERANCE {
        Ok(())
    } else {
        Err(EstimatorError::Input(format!(
            "{name} is {:?}; expected a unit vector (norm within {UNIT_VECTOR_TOLERANCE:e} of 1)",
            v.as_slice()
        )))
    }
}

fn check_measurements(measurements: &[Measurement]) -> Result<(), EstimatorError> {
    let mut previous_s = f64::NEG_INFINITY;
    for (i, m) in measurements.iter().enumerate() {
        if !(m.t_s.is_finite() && m.t_s >= previous_s) {
            return Err(EstimatorError::Input(format!(
                "meas_t_s[{i}] is {} s, after {previous_s} s; expected finite times in \
                 non-decreasing order",
                m.t_s
            )));
        }
        previous_s = m.t_s;
        let finite = |name: &str, v: &[f64]| {
            if v.iter().all(|c| c.is_finite()) {
                Ok(())
            } else {
                Err(EstimatorError::Input(format!(
                    "measurement {i} has {name} = {v:?}; expected finite numbers"
                )))
            }
        };
        match &m.data {
            MeasurementData::Sun {
                alpha_rad,
                beta_rad,
                sun_gcrs,
            } => {
                finite("sun angles (rad)", &[*alpha_rad, *beta_rad])?;
                check_unit(format!("sun_gcrs of measurement {i}"), sun_gcrs)?;
            }
            MeasurementData::Magnetometer {
                reading_nT,
                b_gcrs_nT,
            } => {
                finite("a magnetometer reading (nT)", reading_nT.as_slice())?;
                finite("b_gcrs_nT", b_gcrs_nT.as_slice())?;
            }
            MeasurementData::Horizon {
                r_itrs_km,
                gcrs_to_itrs,
                ..
            } => {
                finite("r_itrs_km", r_itrs_km.as_slice())?;
                if !is_rotation_matrix(gcrs_to_itrs, ROTATION_MATRIX_TOLERANCE) {
                    return Err(EstimatorError::Input(format!(
                        "the GCRS->ITRS matrix of measurement {i} is not a rotation; expected \
                         M^T M = I to within {ROTATION_MATRIX_TOLERANCE:e} and det M > 0"
                    )));
                }
            }
        }
    }
    Ok(())
}

/// Runs the filter from `(t0_s, x0, r0)` over `measurements` (sorted by time) and reports at
/// `output_t_s` (non-decreasing, none before `t0_s`).
///
/// * `r0`: any square-root information matrix of the a-priori error (`r0ᵀ r0` is the
///   information); it is triangularized first and must have full rank. The prior mean is
///   `x0` itself (z = 0).
/// * Measurements before `t0_s` are recorded with [`MeasurementStatus::BeforeStart`]; the
///   run ends at the later of the last measurement and the last output time, which must lie
///   inside the environment grid.
/// * `keep_record`: keep the [`SmootherRecord`] (about 1.7 kB per time update with the
///   default six noise inputs and lumps).
#[allow(clippy::too_many_arguments)]
pub fn run_filter(
    environment: &FilterEnvironment,
    coils: &CoilSchedule,
    config: &EstimatorConfig,
    measurements: &[Measurement],
    x0: &ReferenceState,
    r0: &SqrtInfo,
    t0_s: f64,
    output_t_s: &[f64],
    keep_record: bool,
) -> Result<FilterRun, EstimatorError> {
    let dynamics = FilterDynamics::new(config, environment, coils)?;
    let grid = environment.grid();
    if !grid.contains(t0_s) {
        return Err(EstimatorError::Input(format!(
            "the start time t0_s = {t0_s} s is outside the environment grid; expected {} <= \
             t0_s <= {} s",
            grid.t0_s(),
            grid.t_last_s()
        )));
    }
    check_output_times(output_t_s, t0_s)?;
    check_measurements(measurements)?;
    let t_end_s = output_t_s
        .last()
        .copied()
        .unwrap_or(t0_s)
        .max(measurements.last().map_or(t0_s, |m| m.t_s));
    if !grid.contains(t_end_s) {
        return Err(EstimatorError::Input(format!(
            "the run ends at {t_end_s} s (last measurement or output), after the environment \
             grid's end at {} s; expected every time inside the grid",
            grid.t_last_s()
        )));
    }
    if r0.iter().any(|v| !v.is_finite()) {
        return Err(EstimatorError::Input(
            "r0 holds a number that is not finite; expected a finite (25, 25) matrix".to_string(),
        ));
    }
    let mut r = *r0;
    householder::triangularize(&mut r, ERROR_LEN)?;
    rate_error_columns(&mut r, &x0.omega_body_rad_s, 1.0);
    if let Some(i) = (0..ERROR_LEN).find(|&i| r[(i, i)] == 0.0) {
        return Err(EstimatorError::Linalg(LinalgError::Singular { index: i }));
    }

    let field_noise = config.field_error().is_on().then_some((
        DX_B_ERR,
        FIELD_ERROR_LEN,
        config.field_error_sigma_nT,
    ));
    // Noise inputs in increasing state order (the field-model error's after k_e).
    let mut groups: Vec<(usize, usize, f64)> = config
        .process_noise
        .groups()
        .iter()
        .copied()
        .chain(field_noise)
        .filter(|(_, _, density)| *density > 0.0)
        .collect();
    groups.sort_by_key(|(first, _, _)| *first);
    let noise: Vec<(usize, f64)> = groups
        .into_iter()
        .flat_map(|(first, len, density)| (first..first + len).map(move |i| (i, density)))
        .collect();
    let nw = noise.len();
    let noise_lump: Vec<Lump> = noise
        .iter()
        .map(|(index, _)| {
            if (DX_B_ERR..DX_B_ERR + FIELD_ERROR_LEN).contains(index) {
                Lump::FieldError
            } else {
                Lump::Walks
            }
        })
        .collect();
    // Each time update with noise sets its columns (the inputs whose lump is due).
    let e = NoiseMatrix::zeros_generic(Const::<ERROR_LEN>, Dyn(nw));
    let mut gate = [0.0; 4];
    for (dof, bound) in gate.iter_mut().enumerate().skip(1) {
        *bound = chi_square_quantile(dof, config.gate_probability).ok_or_else(|| {
            EstimatorError::Config {
                name: "gate_probability",
                message: format!(
                    "gate_probability is {}; expected a probability strictly between 0 and 1",
                    config.gate_probability
                ),
            }
        })?;
    }
    let (q_sun, q_mag, q_hor) = config.mountings();
    let record = keep_record.then(|| {
        // Reserved exactly: growing by doubling would copy and briefly hold twice the record.
        let schedules: Vec<(f64, usize)> = [
            (Lump::Walks, config.process_noise_interval_s),
            (Lump::FieldError, config.field_error_noise_interval_s),
        ]
        .into_iter()
        .map(|(lump, interval_s)| {
            let inputs = noise_lump.iter().filter(|l| **l == lump).count();
            (interval_s, inputs)
        })
        .filter(|(_, inputs)| *inputs > 0)
        .collect();
        let (steps, starred_rows) = planned_time_updates(
            measurements,
            output_t_s,
            t0_s,
            config.max_time_update_step_s,
            &schedules,
        );
        let row_len = nw + ERROR_LEN + 1;
        SmootherRecord {
            noise_indices: noise.iter().map(|(i, _)| *i).collect(),
            t_start_s: Vec::with_capacity(steps),
            t_end_s: Vec::with_capacity(steps),
            phi_top: Vec::with_capacity(steps),
            phi_field: Vec::with_capacity(steps),
            noise_span_s: Vec::with_capacity(steps * nw),
            starred: Vec::with_capacity(starred_rows * row_len),
            dx_hat: Vec::with_capacity(steps),
            initial_dx_hat: [0.0; ERROR_LEN],
        }
    });
    let mut filter = Filter {
        dynamics,
        config,
        q_sun,
        q_mag,
        q_hor,
        gate,
        x: *x0,
        r,
        z: ErrorVector::zeros(),
        noise,
        e,
        r_w: DMatrix::zeros(nw, nw),
        z_w: DVector::zeros(nw),
        e_none: NoiseMatrix::zeros_generic(Const::<ERROR_LEN>, Dyn(0)),
        r_w_none: DMatrix::zeros(0, 0),
        z_w_none: DVector::zeros(0),
        noise_lump,
        noise_until_s: [f64::NEG_INFINITY; 2],
        input_span_s: vec![0.0; nw],
        work: TimeUpdateWork::new(),
        simd: householder::Simd::detect(),
        step_hint_s: None,
        record,
        stats: RunStats::default(),
    };

    let mut run = FilterRun {
        output_t_s: Vec::with_capacity(output_t_s.len()),
        output_x: Vec::with_capacity(output_t_s.len()),
        output_sigma: Vec::with_capacity(output_t_s.len()),
        residuals: Vec::with_capacity(measurements.iter().map(|m| component_count(m.kind())).sum()),
        ..FilterRun::default()
    };
    let next = measurements.partition_point(|m| m.t_s < t0_s);
    for (index, m) in measurements[..next].iter().enumerate() {
        let components = component_count(m.kind());
        push_refused(
            &mut run.residuals,
            index,
            m,
            MeasurementStatus::BeforeStart,
            components,
        );
    }
    // The output sigmas are the row norms of R⁻¹, which nothing downstream in the recursion
    // reads: a second thread computes them from copies of R while the filter goes on.
    let mut sigmas = Vec::with_capacity(output_t_s.len());
    let mut sigma_error = None;
    let simd = filter.simd;
    let t_s = std::thread::scope(|scope| {
        let record_len = UPPER_TRIANGLE_LEN;
        let mut to_sigmas = Offload::spawn(scope, SIGMA_CHUNK, record_len, |chunk: &Chunk<_>| {
            for (omega_rad_s, r) in chunk.records() {
                // The products' rate sigma is the body-axes rate's.
                let mut r_body_rate = sqrt_info_from_upper_triangle(r);
                rate_error_columns(&mut r_body_rate, omega_rad_s, -1.0);
                match sigmas_from_sqrt_info_with(simd, &r_body_rate) {
                    Ok(sigma) => sigmas.push(std::array::from_fn(|i| sigma[i])),
                    Err(error) => {
                        sigma_error = Some(error);
                        return false;
                    }
                }
            }
            true
        });
        let t_s = run_epochs(
            &mut filter,
            measurements,
            output_t_s,
            t0_s,
            next,
            &mut run,
            &mut to_sigmas,
        );
        to_sigmas.finish();
        t_s
    });
    // A sigma that failed belongs to an output before anything the filter did after it.
    if let Some(error) = sigma_error {
        return Err(error.into());
    }
    let t_s = t_s?;
    run.output_sigma = sigmas;
    run.final_t_s = t_s;
    run.final_x = filter.x.to_array();
    run.final_r = filter.r.transpose().iter().copied().collect();
    run.stats = filter.stats;
    run.record = filter.record;
    Ok(run)
}

/// Outputs per hand-over to the sigma thread: 128 copies of R's upper triangle (575 kB), so
/// a day's 86 400 outputs take 675 hand-overs rather than one each. Each wakes the worker
/// through the kernel; at 32 a chunk the wake-ups cost the filter 4 % of its day.
const SIGMA_CHUNK: usize = 128;

/// The filter's loop over the epochs from measurement `next` on: time updates, measurement
/// updates and folds, and the outputs (their `R` to `to_sigmas`). Returns the time reached.
#[allow(clippy::too_many_arguments)]
fn run_epochs(
    filter: &mut Filter<'_>,
    measurements: &[Measurement],
    output_t_s: &[f64],
    t0_s: f64,
    mut next: usize,
    run: &mut FilterRun,
    to_sigmas: &mut Offload<Vector3<f64>>,
) -> Result<f64, EstimatorError> {
    let max_step_s = filter.config.max_time_update_step_s;
    let mut t_s = t0_s;
    let mut next_output = 0;
    loop {
        let t_next_s = match (measurements.get(next), output_t_s.get(next_output)) {
            (None, None) => break,
            (Some(m), None) => m.t_s,
            (None, Some(&t)) => t,
            (Some(m), Some(&t)) => m.t_s.min(t),
        };
        let updated_in_time = t_next_s > t_s;
        if updated_in_time {
            let span_s = t_next_s - t_s;
            let pieces = (span_s / max_step_s).ceil().max(1.0) as usize;
            let start_s = t_s;
            for k in 1..=pieces {
                let end_s = if k == pieces {
                    t_next_s
                } else {
                    start_s + span_s * k as f64 / pieces as f64
                };
                filter.time_update(t_s, end_s)?;
                t_s = end_s;
            }
        }
        // The epoch: every measurement stamped t_s, then one fold into the reference.
        // A forward scan: the epoch holds a few measurements, and a binary search over the
        // whole remainder would miss the cache at every probe.
        let group_end = next
            + measurements[next..]
                .iter()
                .take_while(|m| m.t_s <= t_s)
                .count();
        if group_end > next {
            filter.stats.epochs += 1;
            let first_row = run.residuals.len();
            let mut any_used = false;
            for (index, m) in measurements.iter().enumerate().take(group_end).skip(next) {
                any_used |= match filter.predict(m)? {
                    Prediction::Sun(p) => filter.update(index, m, &p, &mut run.residuals)?,
                    Prediction::Magnetometer(p) => {
                        filter.update(index, m, &p, &mut run.residuals)?
                    }
                    Prediction::Horizon(p) => filter.update(index, m, &p, &mut run.residuals)?,
                    Prediction::Refused(status, components) => {
                        filter.stats.measurements_rejected += 1;
                        push_refused(&mut run.residuals, index, m, status, components);
                        false
                    }
                };
            }
            if any_used {
                let dx_hat =
                    fold_and_reset_with(filter.simd, &mut filter.x, &mut filter.r, &mut filter.z)?;
                if let Some(record) = filter.record.as_mut() {
                    let dx: [f64; ERROR_LEN] = std::array::from_fn(|i| dx_hat[i]);
                    if updated_in_time {
                        if let Some(last) = record.dx_hat.last_mut() {
                            *last = dx;
                        }
                    } else {
                        record.initial_dx_hat = dx;
                    }
                }
            }
            postfit(
                filter,
                &measurements[next..group_end],
                &mut run.residuals[first_row..],
            )?;
            next = group_end;
        }
        while next_output < output_t_s.len() && output_t_s[next_output] <= t_s {
            if to_sigmas
                .push(filter.x.omega_body_rad_s, upper_triangle_columns(&filter.r))
                .is_err()
            {
                // The sigma thread stopped at a singular R; its error is the run's.
                return Ok(t_s);
            }
            run.output_t_s.push(output_t_s[next_output]);
            run.output_x.push(filter.x.to_array());
            next_output += 1;
        }
    }
    Ok(t_s)
}

fn push_refused(
    residuals: &mut Vec<ResidualRecord>,
    index: usize,
    m: &Measurement,
    status: MeasurementStatus,
    components: usize,
) {
    for component in 0..components {
        residuals.push(ResidualRecord {
            measurement_index: index,
            t_s: m.t_s,
            kind: m.kind(),
            component: component as u8,
            sigma: f64::NAN,
            prefit: f64::NAN,
            postfit: f64::NAN,
            prefit_whitened: f64::NAN,
            innovation_sigma: f64::NAN,
            chi_square: f64::NAN,
            status,
            horizon_rate_rad_s: f64::NAN,
        });
    }
}

/// The number of time updates the driver will make (one per piece of each gap between
/// successive distinct event times, measurement epochs and outputs, after `t0_s`) and an
/// upper bound on the starred rows they keep: per schedule `(interval, inputs)` in
/// `schedules`, its inputs at each of its lumps, at most one per interval plus the pieces of
/// the long gaps, which may each start a lump.
fn planned_time_updates(
    measurements: &[Measurement],
    output_t_s: &[f64],
    t0_s: f64,
    max_step_s: f64,
    schedules: &[(f64, usize)],
) -> (usize, usize) {
    let mut times = measurements
        .iter()
        .map(|m| m.t_s)
        .filter(|t| *t >= t0_s)
        .peekable();
    let mut outputs = output_t_s.iter().copied().peekable();
    let (mut t_s, mut count, mut long_pieces) = (t0_s, 0, 0);
    loop {
        let next = match (times.peek(), outputs.peek()) {
            (None, None) => break,
            (Some(&a), None) => a,
            (None, Some(&b)) => b,
            (Some(&a), Some(&b)) => a.min(b),
        };
        if next > t_s {
            let pieces = ((next - t_s) / max_step_s).ceil().max(1.0) as usize;
            count += pieces;
            if pieces > 1 {
                long_pieces += pieces;
            }
            t_s = next;
        }
        while times.peek().is_some_and(|t| *t <= t_s) {
            times.next();
        }
        while outputs.peek().is_some_and(|t| *t <= t_s) {
            outputs.next();
        }
    }
    // Each schedule starts a lump at most once per interval or per long piece.
    let lumps = |interval_s: f64| {
        if interval_s > 0.0 {
            ((t_s - t0_s) / interval_s).ceil() as usize + 1 + long_pieces
        } else {
            count
        }
    };
    let rows = schedules
        .iter()
        .map(|(interval_s, inputs)| count.min(lumps(*interval_s)) * inputs)
        .sum();
    (count, rows)
}

/// Measured minus predicted, per component (unused components NaN).
fn residual_values(prediction: &Prediction) -> [f64; 3] {
    let mut out = [f64::NAN; 3];
    let mut put = |observed: &[f64], predicted: &[f64]| {
        for (i, (o, p)) in observed.iter().zip(predicted).enumerate() {
            out[i] = o - p;
        }
    };
    match prediction {
        Prediction::Sun(p) => put(p.observed.as_slice(), p.predicted.as_slice()),
        Prediction::Magnetometer(p) => put(p.observed.as_slice(), p.predicted.as_slice()),
        Prediction::Horizon(p) => put(p.observed.as_slice(), p.predicted.as_slice()),
        Prediction::Refused(..) => {}
    }
    out
}

fn component_count(kind: MeasurementKind) -> usize {
    match kind {
        MeasurementKind::Sun => 2,
        MeasurementKind::Magnetometer => 3,
        MeasurementKind::Horizon => 1,
    }
}

/// Fills the postfit residuals of one epoch's rows from the reference after its update.
fn postfit(
    filter: &Filter<'_>,
    group: &[Measurement],
    rows: &mut [ResidualRecord],
) -> Result<(), EstimatorError> {
    let mut row = 0;
    for m in group {
        let values = residual_values(&filter.predict(m)?);
        for value in values.iter().take(component_count(m.kind())) {
            rows[row].postfit = *value;
            row += 1;
        }
    }
    Ok(())
}

/// The reference propagated from `(t0_s, x0)` to each of `output_t_s` (non-decreasing, none
/// before `t0_s`) with the filter dynamics, and the transition matrix of the whole error
/// state's dynamic block from `t0_s` to each (the calibration block is the identity and the
/// field-model error's is `FieldErrorModel::transition(t - t0_s)`, both left to the caller).
pub fn propagate_states(
    environment: &FilterEnvironment,
    coils: &CoilSchedule,
    config: &EstimatorConfig,
    x0: &ReferenceState,
    t0_s: f64,
    output_t_s: &[f64],
) -> Result<Vec<(ReferenceState, DynamicTransition)>, EstimatorError> {
    let dynamics = FilterDynamics::new(config, environment, coils)?;
    check_output_times(output_t_s, t0_s)?;
    let mut out = Vec::with_capacity(output_t_s.len());
    let (mut x, mut t_s, mut phi) = (*x0, t0_s, DynamicTransition::identity());
    let mut hint = None;
    let mut stats = PropagationStats::default();
    for &t in output_t_s {
        if t > t_s {
            let (x_next, step_phi) =
                dynamics.propagate_with_transition(&x, t_s, t, &mut hint, &mut stats)?;
            x = x_next;
            phi = step_phi * phi;
            t_s = t;
        }
        out.push((x, phi));
    }
    Ok(out)
}

/// The state at each of `output_t_s` (non-decreasing), each propagated from the latest of
/// the solution epochs `(epoch_t_s[k], epoch_states[k])` (increasing times) at or before it:
/// the attitude at any time. Each epoch's outputs come from one integration's dense output,
/// and the epochs are shared between two threads (they are independent).
pub fn propagate_from_epochs(
    environment: &FilterEnvironment,
    coils: &CoilSchedule,
    config: &EstimatorConfig,
    epoch_t_s: &[f64],
    epoch_states: &[ReferenceState],
    output_t_s: &[f64],
) -> Result<Vec<ReferenceState>, EstimatorError> {
    let dynamics = FilterDynamics::new(config, environment, coils)?;
    if epoch_t_s.len() != epoch_states.len() || epoch_t_s.is_empty() {
        return Err(EstimatorError::Input(format!(
            "{} epoch times and {} epoch states; expected as many of each, at least one",
            epoch_t_s.len(),
            epoch_states.len()
        )));
    }
    let increasing = |k: usize| epoch_t_s[k] > epoch_t_s[k - 1] && epoch_t_s[k].is_finite();
    if let Some(k) = (1..epoch_t_s.len()).find(|&k| !increasing(k)) {
        return Err(EstimatorError::Input(format!(
            "epoch_t_s[{k}] = {} s does not follow {} s; expected increasing finite epoch times",
            epoch_t_s[k],
            epoch_t_s[k - 1]
        )));
    }
    if !epoch_t_s[0].is_finite() {
        return Err(EstimatorError::Input(format!(
            "epoch_t_s[0] is {} s; expected finite epoch times",
            epoch_t_s[0]
        )));
    }
    check_output_times(output_t_s, epoch_t_s[0])?;
    // The outputs by epoch: [start, end) of each epoch's run of outputs.
    let mut runs: Vec<(usize, usize, usize)> = Vec::new();
    let mut start = 0;
    while start < output_t_s.len() {
        let k = epoch_t_s.partition_point(|&t| t <= output_t_s[start]) - 1;
        let end = match epoch_t_s.get(k + 1) {
            Some(&next_epoch_s) => {
                start + output_t_s[start..].partition_point(|&t| t < next_epoch_s)
            }
            None => output_t_s.len(),
        };
        runs.push((k, start, end));
        start = end;
    }
    let propagate_runs = |runs: &[(usize, usize, usize)]| {
        let mut out = Vec::new();
        let mut stats = PropagationStats::default();
        for &(k, start, end) in runs {
            out.extend(dynamics.propagate_to_times(
                &epoch_states[k],
                epoch_t_s[k],
                &output_t_s[start..end],
                &mut stats,
            )?);
        }
        Ok::<_, EstimatorError>(out)
    };
    let (first_half, second_half) = runs.split_at(runs.len() / 2);
    let (first, rest) = std::thread::scope(|scope| {
        let second = scope.spawn(|| propagate_runs(second_half));
        let first = propagate_runs(first_half);
        let second = second
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (first, second)
    });
    let mut out = first?;
    out.extend(rest?);
    Ok(out)
}
