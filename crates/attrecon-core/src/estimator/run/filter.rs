//! The filter between epochs ([`Filter`]: its reference, square-root information array and
//! work buffers) and its steps: a measurement's prediction in one form for every sensor, the
//! gate and measurement update with the residual rows it writes, the time update with its
//! lumps of process noise and its entry in the smoother record, and an epoch's postfit
//! residuals. docs/models/estimator.md ("SRIF updates", "Measurement models", "What is stored
//! for the smoother") has the maths.

// Unit symbols keep their case in names (`b_gcrs_nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use super::stream::{
    component_count, HorizonEdge, Measurement, MeasurementData, MeasurementStatus, ResidualRecord,
};
use super::RunStats;
use crate::estimator::config::EstimatorConfig;
use crate::estimator::dynamics::{invert_dynamic_transition, FilterDynamics};
use crate::estimator::measurements::{
    horizon_model, magnetometer_model, sighting_model, sun_sensor_model, HorizonGeometry,
};
use crate::estimator::record::SmootherRecord;
use crate::estimator::relabeling::{BodyRelabeling, GeneratorCache};
use crate::estimator::srif::{innovation, srif_time_update_with_decay, TimeUpdateWork};
use crate::estimator::state::{
    ErrorVector, ReferenceState, SqrtInfo, DYNAMIC_LEN, ERROR_LEN, FIELD_ERROR_LEN,
};
use crate::estimator::EstimatorError;
use crate::householder;
use nalgebra::{Const, DMatrix, DVector, Dyn, OMatrix, SMatrix, SVector};

pub(super) type NoiseMatrix = OMatrix<f64, Const<ERROR_LEN>, Dyn>;

/// The relabeled reset's `c` of a time update without a fold (row-major).
const IDENTITY_3X3: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// Where the filter is: reference, information array and the work buffers of the updates.
pub(super) struct Filter<'a> {
    pub(super) dynamics: FilterDynamics<'a>,
    pub(super) config: &'a EstimatorConfig,
    pub(super) q_sun: crate::Quaternion,
    pub(super) q_mag: crate::Quaternion,
    pub(super) q_hor: crate::Quaternion,
    /// Gate per measurement dimension (index 1 ..= 3).
    pub(super) gate: [f64; 4],
    pub(super) x: ReferenceState,
    pub(super) r: SqrtInfo,
    pub(super) z: ErrorVector,
    /// `(error index, spectral density)` per noise input; the field-model error's inputs
    /// (indices `DX_B_ERR..DX_B_ERR + 3`) carry its sigma instead.
    pub(super) noise: Vec<(usize, f64)>,
    pub(super) e: NoiseMatrix,
    pub(super) r_w: DMatrix<f64>,
    pub(super) z_w: DVector<f64>,
    /// The same without noise inputs, for the time updates between the lumps.
    pub(super) e_none: NoiseMatrix,
    pub(super) r_w_none: DMatrix<f64>,
    pub(super) z_w_none: DVector<f64>,
    /// The lumps per noise input: [`Lump::Walks`] or [`Lump::FieldError`].
    pub(super) noise_lump: Vec<Lump>,
    /// The end of each lump's span whose process noise has entered (s), by [`Lump`].
    pub(super) noise_until_s: [f64; 2],
    /// The span whose noise enters at the current time update, per noise input (s).
    pub(super) input_span_s: Vec<f64>,
    pub(super) work: TimeUpdateWork,
    /// The build of the linear-algebra kernels, found once per run.
    pub(super) simd: householder::Simd,
    pub(super) step_hint_s: Option<f64>,
    /// The relabeled reset's generator, when the configuration asks for it.
    pub(super) relabeling: Option<BodyRelabeling>,
    /// The generator of the reference's parts after the last fold.
    pub(super) generators: GeneratorCache,
    pub(super) record: Option<SmootherRecord>,
    pub(super) stats: RunStats,
}

/// What the gate made of a measurement.
pub(super) struct Assessment {
    pub(super) used: bool,
    /// Inside the gate (whether or not it was applied).
    pub(super) passed: bool,
    pub(super) chi_square: f64,
}

/// A measurement's prediction in the common form the update needs.
pub(super) struct Predicted<const P: usize> {
    observed: SVector<f64, P>,
    predicted: SVector<f64, P>,
    jacobian: SMatrix<f64, P, ERROR_LEN>,
    sigma: SVector<f64, P>,
    horizon_rate_rad_s: f64,
}

// One lives on the stack per measurement; boxing the larger variants would allocate per
// measurement for nothing.
#[allow(clippy::large_enum_variant)]
pub(super) enum Prediction {
    Sun(Predicted<2>),
    Magnetometer(Predicted<3>),
    Horizon(Predicted<1>),
    Sighting(Predicted<2>),
    Refused(MeasurementStatus, usize),
}

impl<'a> Filter<'a> {
    pub(super) fn predict(&self, m: &Measurement) -> Result<Prediction, EstimatorError> {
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
                ..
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
            MeasurementData::Sighting {
                alpha_rad,
                beta_rad,
                direction_gcrs,
                q_frame_body,
                sigma_rad,
                ..
            } => match sighting_model(x, &direction_gcrs, &q_frame_body) {
                Ok(p) => Prediction::Sighting(Predicted {
                    observed: SVector::<f64, 2>::new(alpha_rad, beta_rad),
                    predicted: p.value,
                    jacobian: p.jacobian,
                    sigma: SVector::<f64, 2>::repeat(sigma_rad),
                    horizon_rate_rad_s: f64::NAN,
                }),
                Err(_) => Prediction::Refused(MeasurementStatus::RejectedGeometry, 2),
            },
        })
    }

    /// Gates and (when `apply`, i.e. its sensor is not in a failed span) applies one
    /// measurement; appends its residual rows (postfit filled later).
    pub(super) fn update<const P: usize>(
        &mut self,
        index: usize,
        m: &Measurement,
        p: &Predicted<P>,
        residuals: &mut Vec<ResidualRecord>,
        apply: bool,
    ) -> Result<Assessment, EstimatorError> {
        let mut h = p.jacobian;
        let mut y = p.observed - p.predicted;
        for i in 0..P {
            let w = 1.0 / p.sigma[i];
            h.row_mut(i).scale_mut(w);
            y[i] *= w;
        }
        let inn = innovation(&self.r, &self.z, &h, &y)?;
        let passed = inn.chi_square <= self.gate[P];
        let used = passed && apply;
        if used {
            householder::srif_measurement_update_fixed_with(
                self.simd,
                &mut self.r,
                &mut self.z,
                &mut h,
                &mut y,
            );
            self.stats.measurements_used += 1;
        } else {
            self.stats.measurements_rejected += 1;
        }
        let status = if !apply {
            MeasurementStatus::FailedSpan
        } else if used {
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
        Ok(Assessment {
            used,
            passed,
            chi_square: inn.chi_square,
        })
    }

    pub(super) fn time_update(&mut self, t0_s: f64, t1_s: f64) -> Result<(), EstimatorError> {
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
            if self.relabeling.is_some() {
                record.relabeling_c.push(IDENTITY_3X3);
            }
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
pub(super) enum Lump {
    Walks = 0,
    FieldError = 1,
}

/// Time stamps carry rounding of order 1e-12 s: a span ending this close to a time update's
/// start is taken as ending at it.
const NOISE_SPAN_SLACK_S: f64 = 1e-6;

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
        Prediction::Sighting(p) => put(p.observed.as_slice(), p.predicted.as_slice()),
        Prediction::Refused(..) => {}
    }
    out
}

/// Fills the postfit residuals of one epoch's rows from the reference after its update.
pub(super) fn postfit(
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
