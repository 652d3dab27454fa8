//! The measurement stream the filter reads and what it reports per measurement: the sensors'
//! data ([`Measurement`]), what became of each ([`MeasurementStatus`], named in
//! `schema::REJECTION_REASONS`), its residual rows ([`ResidualRecord`]), and the checks of the stream as a
//! whole before a run. The sensor models are in `estimator::measurements`;
//! docs/models/estimator.md ("Measurement models", "Driver") has the maths.

// Unit symbols keep their case in names (`b_gcrs_nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use crate::estimator::EstimatorError;
use crate::quaternion::{
    is_rotation_matrix, Quaternion, ROTATION_MATRIX_TOLERANCE, UNIT_NORM_TOLERANCE,
};
use nalgebra::{Matrix3, Vector3};

/// How far (1e-6) a direction given as a unit vector may be from unit length.
pub const UNIT_VECTOR_TOLERANCE: f64 = 1e-6;

/// Which sensor a measurement comes from; the codes are the binding's `meas_kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum MeasurementKind {
    Sun = 0,
    Magnetometer = 1,
    Horizon = 2,
    /// A point source seen in a sighting frame of the spacecraft file.
    Sighting = 3,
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
        /// Where the Moon stands, when the stream knows it: a crossing it would give is
        /// dropped rather than used (docs/models/estimator.md, "Fault handling").
        moon: Option<MoonSight>,
    },
    Sighting {
        /// The angles of the sun sensor's convention in the sighting frame, boresight +z:
        /// `α = atan2(s_x, s_z)`, `β = atan2(s_y, s_z)`.
        alpha_rad: f64,
        beta_rad: f64,
        /// The source's apparent direction from the spacecraft (GCRS, unit): its catalogue
        /// direction with the aberration of the spacecraft's barycentric velocity.
        direction_gcrs: Vector3<f64>,
        /// The frame's mounting `x_frame = A(q) x_body`, taken as known.
        q_frame_body: Quaternion,
        /// 1-sigma of each angle (rad).
        sigma_rad: f64,
        /// The frame's position among the spacecraft file's sighting frames.
        frame: u8,
    },
}

/// The Moon as the spacecraft sees it at a measurement's time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MoonSight {
    /// Direction from the spacecraft (GCRS, unit).
    pub direction_gcrs: Vector3<f64>,
    /// Angular radius of its disc (rad).
    pub angular_radius_rad: f64,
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
            MeasurementData::Sighting { .. } => MeasurementKind::Sighting,
        }
    }
}

/// What became of a measurement; the codes are the binding's `status`, named by
/// `schema::REJECTION_REASONS`.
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
    /// Inside a failed span of its sensor: assessed against the estimate, not used.
    FailedSpan = 5,
    /// A horizon crossing the Moon would give with the estimated attitude.
    Moon = 6,
}

/// One component of one measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResidualRecord {
    /// Position of the measurement in the input stream.
    pub measurement_index: usize,
    pub t_s: f64,
    pub kind: MeasurementKind,
    /// 0, 1 for α, β (sun sensor and sightings); 0, 1, 2 for the magnetometer axes; 0 for a
    /// horizon crossing.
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

pub(super) fn check_measurements(measurements: &[Measurement]) -> Result<(), EstimatorError> {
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
                moon,
                ..
            } => {
                finite("r_itrs_km", r_itrs_km.as_slice())?;
                if let Some(moon) = moon {
                    check_unit(
                        format!("the Moon's direction of measurement {i}"),
                        &moon.direction_gcrs,
                    )?;
                    if !(moon.angular_radius_rad > 0.0 && moon.angular_radius_rad < 0.1) {
                        return Err(EstimatorError::Input(format!(
                            "the Moon's angular radius of measurement {i} is {} rad; expected \
                             0 to 0.1 rad (0.26 deg seen from near the Earth)",
                            moon.angular_radius_rad
                        )));
                    }
                }
                if !is_rotation_matrix(gcrs_to_itrs, ROTATION_MATRIX_TOLERANCE) {
                    return Err(EstimatorError::Input(format!(
                        "the GCRS->ITRS matrix of measurement {i} is not a rotation; expected \
                         M^T M = I to within {ROTATION_MATRIX_TOLERANCE:e} and det M > 0"
                    )));
                }
            }
            MeasurementData::Sighting {
                alpha_rad,
                beta_rad,
                direction_gcrs,
                q_frame_body,
                sigma_rad,
                ..
            } => {
                finite("sighting angles (rad)", &[*alpha_rad, *beta_rad])?;
                check_unit(
                    format!("the source direction of measurement {i}"),
                    direction_gcrs,
                )?;
                if !q_frame_body.is_unit(UNIT_NORM_TOLERANCE) {
                    return Err(EstimatorError::Input(format!(
                        "the sighting frame's q_frame_body of measurement {i} has norm {:.9}; \
                         expected a unit quaternion (norm within {UNIT_NORM_TOLERANCE:e} of 1)",
                        q_frame_body.norm()
                    )));
                }
                if !(*sigma_rad > 0.0 && sigma_rad.is_finite()) {
                    return Err(EstimatorError::Input(format!(
                        "the sighting noise of measurement {i} is {sigma_rad} rad; expected a \
                         positive finite number"
                    )));
                }
            }
        }
    }
    Ok(())
}

pub(super) fn push_refused(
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

pub(super) fn component_count(kind: MeasurementKind) -> usize {
    match kind {
        MeasurementKind::Sun => 2,
        MeasurementKind::Magnetometer => 3,
        MeasurementKind::Horizon => 1,
        MeasurementKind::Sighting => 2,
    }
}
