//! The filter's fault handling beyond the per-measurement gate (docs/models/estimator.md,
//! "Fault handling"):
//!
//! * **failed spans**: a run of gate rejections of one sensor (`n` among its last `2n − 1`
//!   measurements, `failed_span_rejections`) marks the sensor failed from the first of them;
//!   its measurements are then assessed against the estimate but not used, until
//!   `recovery_measurements` consecutive ones have a chi-square sum inside its quantile of
//!   `recovery_probability`. Each span is reported with its sensor, start, end and reason;
//! * **the Moon**: a horizon crossing whose line of sight, with the estimated attitude, passes
//!   within the Moon's disc (plus the field of view's half-width and the gate's multiple of the
//!   line of sight's uncertainty) while the Moon stands clear of the Earth is dropped;
//! * **the lost filter**: when every sensor that reports but at most one has been in a failed
//!   span for `lost_filter_s` (two at least), the filter counts as lost from the latest of
//!   those spans' starts; the driver stops there and the caller restarts from a new
//!   deterministic fix. One sensor still passing does not vouch for the attitude: a single
//!   direction leaves the rotation about it free (an attitude turned about the Sun line keeps
//!   every sun reading), while two sensors failing together for that long is not what the
//!   faults of sensors do.

use super::filter::Filter;
use super::stream::{Measurement, MeasurementData, MeasurementKind, MeasurementStatus};
use crate::estimator::config::EstimatorConfig;
use crate::estimator::measurements::{line_of_sight_angle_model, WGS84_A_KM};
use crate::estimator::srif::{chi_square_quantile, innovation};
use crate::estimator::state::ErrorVector;
use crate::estimator::EstimatorError;
use nalgebra::SVector;
use std::collections::VecDeque;

/// A span of one sensor's measurements excluded as failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FailedSpan {
    pub kind: MeasurementKind,
    /// The first rejected measurement of the run that opened the span (s).
    pub start_s: f64,
    /// The last measurement excluded in it (s): the one that completed the recovery, or the
    /// sensor's last measurement when the run ended in the span.
    pub end_s: f64,
    /// What the rejections that opened it were: [`MeasurementStatus::RejectedGate`] or, for
    /// crossings predicted in the other direction, [`MeasurementStatus::RejectedEdge`].
    pub reason: MeasurementStatus,
    /// Measurements excluded as failed inside it (the rejections that opened it not counted).
    pub measurements: usize,
    /// Whether the sensor recovered (false: the run ended, or stopped, inside the span).
    pub recovered: bool,
}

/// Where the filter was lost: the residuals of every reporting sensor but at most one failed
/// together, which is what an estimate, or a covariance, that has lost the truth shows (a
/// sensor failing alone leaves the others consistent; the one left passing may be consistent
/// with a wrong attitude turned about its direction).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LostFilter {
    /// From when the filter is taken as lost (s): the latest start of those sensors' spans; a
    /// restart's fix is sought from here on.
    pub since_s: f64,
    /// The epoch at which that was found (s); the run stopped there.
    pub detected_s: f64,
}

/// What one measurement told of its sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Outcome {
    /// Assessed against the estimate: its chi-square over `dof` components and whether it
    /// passed the gate.
    Assessed {
        chi_square: f64,
        dof: usize,
        passed: bool,
    },
    /// A crossing predicted in the other direction than reported.
    WrongEdge,
}

impl Outcome {
    fn rejection(&self) -> Option<MeasurementStatus> {
        match self {
            Outcome::Assessed { passed: true, .. } => None,
            Outcome::Assessed { passed: false, .. } => Some(MeasurementStatus::RejectedGate),
            Outcome::WrongEdge => Some(MeasurementStatus::RejectedEdge),
        }
    }
}

struct OpenSpan {
    start_s: f64,
    reason: MeasurementStatus,
    measurements: usize,
    /// Chi-squares of the latest consecutive consistent measurements (at most the recovery
    /// count), with their components.
    recovering: VecDeque<(f64, usize)>,
}

#[derive(Default)]
struct SensorMonitor {
    /// The latest outcomes while the sensor is not failed: (time, rejection).
    recent: VecDeque<(f64, Option<MeasurementStatus>)>,
    open: Option<OpenSpan>,
    last_s: Option<f64>,
}

/// The failed-span state of the sensors (the sightings of every frame as one), the spans found, and the lost-filter test.
pub(super) struct FaultMonitor {
    sensors: [SensorMonitor; 4],
    spans: Vec<FailedSpan>,
    rejections: usize,
    window: usize,
    recovery_count: usize,
    /// The recovery quantile by total components (index 1 ..= 9).
    recovery_bound: [f64; 10],
    lost_after_s: f64,
}

impl FaultMonitor {
    pub(super) fn new(config: &EstimatorConfig) -> Result<Self, EstimatorError> {
        let rejections = config.failed_span_rejections as usize;
        let recovery_count = config.recovery_measurements as usize;
        let mut recovery_bound = [0.0; 10];
        for (dof, bound) in recovery_bound.iter_mut().enumerate().skip(1) {
            *bound = chi_square_quantile(dof, config.recovery_probability).ok_or_else(|| {
                EstimatorError::Config {
                    name: "recovery_probability",
                    message: format!(
                        "recovery_probability is {}; expected a probability strictly between 0 \
                         and 1",
                        config.recovery_probability
                    ),
                }
            })?;
        }
        Ok(Self {
            sensors: Default::default(),
            spans: Vec::new(),
            rejections,
            window: 2 * rejections - 1,
            recovery_count,
            recovery_bound,
            lost_after_s: config.lost_filter_s,
        })
    }

    pub(super) fn is_failed(&self, kind: MeasurementKind) -> bool {
        self.sensors[kind as usize].open.is_some()
    }

    /// Takes one measurement's outcome at `t_s`: may open the sensor's span (when not failed)
    /// or close it (when failed).
    pub(super) fn record(&mut self, kind: MeasurementKind, t_s: f64, outcome: Outcome) {
        let sensor = &mut self.sensors[kind as usize];
        sensor.last_s = Some(t_s);
        match sensor.open.as_mut() {
            None => {
                sensor.recent.push_back((t_s, outcome.rejection()));
                if sensor.recent.len() > self.window {
                    sensor.recent.pop_front();
                }
                // Counted in place: this runs for every measurement.
                let (mut rejected, mut edges, mut first_s) = (0, 0, f64::NAN);
                for (t, rejection) in &sensor.recent {
                    if let Some(status) = rejection {
                        if rejected == 0 {
                            first_s = *t;
                        }
                        rejected += 1;
                        edges += usize::from(*status == MeasurementStatus::RejectedEdge);
                    }
                }
                if rejected >= self.rejections {
                    sensor.open = Some(OpenSpan {
                        start_s: first_s,
                        reason: if 2 * edges > rejected {
                            MeasurementStatus::RejectedEdge
                        } else {
                            MeasurementStatus::RejectedGate
                        },
                        measurements: 0,
                        recovering: VecDeque::with_capacity(self.recovery_count),
                    });
                    sensor.recent.clear();
                }
            }
            Some(span) => {
                span.measurements += 1;
                match outcome {
                    Outcome::Assessed {
                        chi_square,
                        dof,
                        passed: true,
                    } => {
                        span.recovering.push_back((chi_square, dof));
                        if span.recovering.len() > self.recovery_count {
                            span.recovering.pop_front();
                        }
                    }
                    _ => span.recovering.clear(),
                }
                if span.recovering.len() == self.recovery_count {
                    let (sum, dof) = span
                        .recovering
                        .iter()
                        .fold((0.0, 0), |(s, d), (c, p)| (s + c, d + p));
                    if sum <= self.recovery_bound[dof.min(9)] {
                        self.spans.push(FailedSpan {
                            kind,
                            start_s: span.start_s,
                            end_s: t_s,
                            reason: span.reason,
                            measurements: span.measurements,
                            recovered: true,
                        });
                        sensor.open = None;
                    }
                }
            }
        }
    }

    /// Whether the filter counts as lost at `t_s`: of the sensors that reported within the
    /// last `lost_filter_s`, all but at most one, and two at least, are in failed spans that
    /// have lasted that long. Returns the latest of those spans' starts.
    pub(super) fn lost(&self, t_s: f64) -> Option<f64> {
        if self.lost_after_s <= 0.0 {
            return None;
        }
        let (mut reporting, mut failed) = (0, 0);
        let mut since_s = f64::NEG_INFINITY;
        for sensor in &self.sensors {
            let Some(last_s) = sensor.last_s else {
                continue;
            };
            if last_s < t_s - self.lost_after_s {
                continue;
            }
            reporting += 1;
            if let Some(span) = sensor
                .open
                .as_ref()
                .filter(|s| t_s - s.start_s >= self.lost_after_s)
            {
                failed += 1;
                since_s = since_s.max(span.start_s);
            }
        }
        (failed >= 2 && failed + 1 >= reporting).then_some(since_s)
    }

    /// The spans found, those still open closed at each sensor's last measurement.
    pub(super) fn finish(mut self) -> Vec<FailedSpan> {
        for (code, sensor) in self.sensors.iter_mut().enumerate() {
            if let Some(span) = sensor.open.take() {
                self.spans.push(FailedSpan {
                    kind: [
                        MeasurementKind::Sun,
                        MeasurementKind::Magnetometer,
                        MeasurementKind::Horizon,
                        MeasurementKind::Sighting,
                    ][code],
                    start_s: span.start_s,
                    end_s: sensor.last_s.unwrap_or(span.start_s),
                    reason: span.reason,
                    measurements: span.measurements,
                    recovered: false,
                });
            }
        }
        self.spans.sort_by(|a, b| {
            a.start_s
                .total_cmp(&b.start_s)
                .then((a.kind as u8).cmp(&(b.kind as u8)))
        });
        self.spans
    }
}

/// The line of sight's angular uncertainty is found in units of this angle (rad), so the
/// whitened variance `1 + σ²/σ_ref²` keeps its digits.
const LINE_OF_SIGHT_REFERENCE_RAD: f64 = 1e-3;

/// Whether a horizon crossing is the Moon's: with the estimated attitude the line of sight
/// passes within the Moon's angular radius, plus the field of view's half-width and the gate's
/// multiple of the angle's 1-sigma, of the Moon's centre, and the Moon stands clear of the
/// Earth's disc (the CO2 horizon on a sphere of the equatorial radius; a crossing with the
/// Moon behind the Earth is the Earth's). Always false for other measurements and for a
/// stream without the Moon.
pub(super) fn moon_in_sight(filter: &Filter<'_>, m: &Measurement) -> Result<bool, EstimatorError> {
    let MeasurementData::Horizon {
        moon: Some(moon),
        r_itrs_km,
        gcrs_to_itrs,
        ..
    } = &m.data
    else {
        return Ok(false);
    };
    let r_gcrs_km = gcrs_to_itrs.transpose() * r_itrs_km;
    let distance_km = r_gcrs_km.norm();
    let horizon_km = WGS84_A_KM + filter.config.co2_height_km + filter.x.co2_height_bias_km;
    let earth_radius_rad = (horizon_km / distance_km).min(1.0).asin();
    let from_nadir_rad = (-r_gcrs_km / distance_km).angle(&moon.direction_gcrs);
    if from_nadir_rad <= earth_radius_rad - moon.angular_radius_rad {
        return Ok(false);
    }
    let p = line_of_sight_angle_model(&filter.x, &moon.direction_gcrs, &filter.q_hor);
    let h = p.jacobian / LINE_OF_SIGHT_REFERENCE_RAD;
    let inn = innovation(
        &filter.r,
        &ErrorVector::zeros(),
        &h,
        &SVector::<f64, 1>::zeros(),
    )?;
    let sigma_rad = LINE_OF_SIGHT_REFERENCE_RAD * (inn.variance[0] - 1.0).max(0.0).sqrt();
    let margin_rad = moon.angular_radius_rad
        + filter.config.horizon_field_of_view_half_rad
        + filter.gate[1].sqrt() * sigma_rad;
    Ok(p.value[0] <= margin_rad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Quaternion;
    use nalgebra::Matrix3;

    fn monitor() -> FaultMonitor {
        let config = EstimatorConfig::with_mountings(
            Matrix3::identity(),
            Quaternion::IDENTITY,
            Quaternion::IDENTITY,
            Quaternion::IDENTITY,
        );
        FaultMonitor::new(&config).unwrap()
    }

    /// A magnetometer reading inside the gate with this chi-square (3 components).
    fn good(chi_square: f64) -> Outcome {
        Outcome::Assessed {
            chi_square,
            dof: 3,
            passed: true,
        }
    }

    const REJECTED: Outcome = Outcome::Assessed {
        chi_square: 1e4,
        dof: 3,
        passed: false,
    };
    const MAG: MeasurementKind = MeasurementKind::Magnetometer;
    const SUN: MeasurementKind = MeasurementKind::Sun;
    const HORIZON: MeasurementKind = MeasurementKind::Horizon;

    #[test]
    fn isolated_rejections_open_no_span() {
        let mut m = monitor();
        // Two rejections among every five (the default opens at three of five).
        for k in 0..100 {
            let outcome = if k % 5 == 0 || k % 5 == 3 {
                REJECTED
            } else {
                good(3.0)
            };
            m.record(MAG, k as f64, outcome);
            assert!(!m.is_failed(MAG), "failed at {k}");
        }
        assert!(m.finish().is_empty());
    }

    #[test]
    fn a_run_of_rejections_opens_a_span_that_ends_on_consistent_residuals() {
        let mut m = monitor();
        m.record(MAG, 0.0, good(2.0));
        // Three rejections among five: the span starts at the first of them.
        for (t, outcome) in [(1.0, REJECTED), (2.0, good(2.0)), (3.0, REJECTED)] {
            m.record(MAG, t, outcome);
            assert!(!m.is_failed(MAG));
        }
        m.record(MAG, 4.0, REJECTED);
        assert!(m.is_failed(MAG));
        assert!(!m.is_failed(SUN), "another sensor is not touched");
        // Inside the span: rejections, and two consistent readings cut by a third rejection.
        for (t, outcome) in [
            (5.0, REJECTED),
            (6.0, good(2.0)),
            (7.0, good(2.0)),
            (8.0, REJECTED),
        ] {
            m.record(MAG, t, outcome);
            assert!(m.is_failed(MAG), "recovered at {t}");
        }
        // Three consistent readings (chi-square 9 over 9 components, inside the 99 % point
        // of 21.67): recovered at the third.
        for t in [9.0, 10.0] {
            m.record(MAG, t, good(3.0));
            assert!(m.is_failed(MAG));
        }
        m.record(MAG, 11.0, good(3.0));
        assert!(!m.is_failed(MAG));
        let spans = m.finish();
        assert_eq!(
            spans,
            [FailedSpan {
                kind: MAG,
                start_s: 1.0,
                end_s: 11.0,
                reason: MeasurementStatus::RejectedGate,
                measurements: 7,
                recovered: true,
            }]
        );
    }

    #[test]
    fn residuals_inside_the_gate_but_too_large_together_do_not_recover() {
        // A persistent offset: each reading passes the gate (chi-square 10 < 30.7 for 3
        // components) but three sum to 30, beyond the 99 % point of 9 components (21.67).
        let mut m = monitor();
        for t in 0..3 {
            m.record(MAG, t as f64, REJECTED);
        }
        assert!(m.is_failed(MAG));
        for t in 3..60 {
            m.record(MAG, t as f64, good(10.0));
            assert!(m.is_failed(MAG), "recovered at {t}");
        }
        let spans = m.finish();
        assert_eq!(spans.len(), 1);
        assert!(!spans[0].recovered);
        assert_eq!((spans[0].start_s, spans[0].end_s), (0.0, 59.0));
    }

    #[test]
    fn crossings_against_the_predicted_edge_open_an_edge_span() {
        let mut m = monitor();
        let horizon = MeasurementKind::Horizon;
        for t in [10.0, 35.0, 60.0] {
            m.record(horizon, t, Outcome::WrongEdge);
        }
        assert!(m.is_failed(horizon));
        let spans = m.finish();
        assert_eq!(spans[0].reason, MeasurementStatus::RejectedEdge);
        assert_eq!(spans[0].start_s, 10.0);
    }

    #[test]
    fn the_filter_is_lost_when_every_reporting_sensor_has_failed_long_enough() {
        let lost_after_s = crate::estimator::config::DEFAULT_LOST_FILTER_S;
        let mut m = monitor();
        let mut t = 0.0;
        // The magnetometer fails from 0 s, the sun sensor from 100 s.
        while t < 100.0 {
            m.record(MAG, t, REJECTED);
            m.record(SUN, t, good(1.0));
            assert_eq!(
                m.lost(t),
                None,
                "one failed sensor of two is not a lost filter"
            );
            t += 1.0;
        }
        while t < 100.0 + lost_after_s {
            m.record(MAG, t, REJECTED);
            m.record(SUN, t, REJECTED);
            assert_eq!(m.lost(t), None, "not yet for long enough at {t}");
            t += 1.0;
        }
        assert_eq!(m.lost(t), Some(100.0));
        // A sensor alone, the others silent for longer than the window: not lost.
        let mut alone = monitor();
        alone.record(SUN, 0.0, good(1.0));
        for k in 0..1000 {
            alone.record(MAG, 1.0 + k as f64, REJECTED);
        }
        assert_eq!(alone.lost(1000.0), None);
    }

    #[test]
    fn two_failed_sensors_of_three_are_a_lost_filter_and_one_is_not() {
        let lost_after_s = crate::estimator::config::DEFAULT_LOST_FILTER_S;
        let mut m = monitor();
        let mut t = 0.0;
        // The magnetometer fails from 0 s, the horizon sensor from 50 s; the sun sensor
        // passes throughout (as it does for an attitude turned about the Sun line).
        while t < 50.0 + lost_after_s {
            m.record(MAG, t, REJECTED);
            m.record(SUN, t, good(1.0));
            if t >= 50.0 {
                m.record(HORIZON, t, REJECTED);
            } else {
                m.record(HORIZON, t, good(1.0));
            }
            assert_eq!(m.lost(t), None, "not yet at {t}");
            t += 1.0;
        }
        assert_eq!(m.lost(t), Some(50.0));
        // The magnetometer alone failed, for long: the two others hold the attitude.
        let mut one = monitor();
        for k in 0..1000 {
            let t = k as f64;
            one.record(MAG, t, REJECTED);
            one.record(SUN, t, good(1.0));
            one.record(HORIZON, t, good(1.0));
        }
        assert_eq!(one.lost(999.0), None);
    }
}
