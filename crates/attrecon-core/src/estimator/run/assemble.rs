//! The measurement stream assembled from each sensor's rows and the environment table's grid:
//! every row gets the environment its model needs, interpolated at its time, and the rows of
//! all sensors are merged into time order (kind order within one time stamp, each sensor's
//! rows in their given order). The interpolation is the Python table's (cubic Hermite through
//! values and rates, `python/attrecon/environment/table.py`), term for term in the same order.

// Unit symbols keep their case in names (`b_gcrs_nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use super::stream::{HorizonEdge, Measurement, MeasurementData, MeasurementKind, MoonSight};
use crate::estimator::EstimatorError;
use crate::interp::{GridPoint, HermiteColumn, InterpError, UniformGrid};
use crate::quaternion::Quaternion;
use nalgebra::{Matrix3, Vector3};

/// The speed of light (km/s), for the aberration of the Sun's direction.
pub const SPEED_OF_LIGHT_KM_S: f64 = 299_792.458;
/// IAU mean radius of the Moon (km; Archinal et al. 2018, the IAU WGCCRE report of 2015), the
/// value python/attrecon/environment/moon.py gives the simulator.
pub const MOON_RADIUS_KM: f64 = 1737.4;

/// The environment table's columns that the measurement models read, one row per grid point
/// (the Python table's names; matrices row-major).
#[derive(Clone, Debug, Default)]
pub struct StreamColumns {
    pub r_gcrs_km: Vec<[f64; 3]>,
    pub v_gcrs_km_s: Vec<[f64; 3]>,
    pub a_gcrs_km_s2: Vec<[f64; 3]>,
    pub sun_gcrs_km: Vec<[f64; 3]>,
    pub sun_velocity_gcrs_km_s: Vec<[f64; 3]>,
    pub earth_velocity_bcrs_km_s: Vec<[f64; 3]>,
    pub earth_acceleration_bcrs_km_s2: Vec<[f64; 3]>,
    pub b_gcrs_nT: Vec<[f64; 3]>,
    pub b_rate_gcrs_nT_s: Vec<[f64; 3]>,
    pub gcrs_to_itrs: Vec<[f64; 9]>,
    pub gcrs_to_itrs_rate: Vec<[f64; 9]>,
    /// The geocentric Moon and its velocity (GCRS, km, km/s); empty when not known, and the
    /// horizon rows then carry no Moon.
    pub moon_gcrs_km: Vec<[f64; 3]>,
    pub moon_velocity_gcrs_km_s: Vec<[f64; 3]>,
}

/// The measurement models' environment, interpolated on the grid.
#[derive(Clone, Debug)]
pub struct StreamEnvironment {
    grid: UniformGrid,
    position: HermiteColumn<3>,
    velocity: HermiteColumn<3>,
    sun: HermiteColumn<3>,
    earth_velocity: HermiteColumn<3>,
    field: HermiteColumn<3>,
    gcrs_to_itrs: HermiteColumn<9>,
    moon: Option<HermiteColumn<3>>,
}

impl StreamEnvironment {
    /// Checks every column against the grid (one finite row per point).
    pub fn new(grid: UniformGrid, columns: StreamColumns) -> Result<Self, InterpError> {
        let c = columns;
        let moon = if c.moon_gcrs_km.is_empty() && c.moon_velocity_gcrs_km_s.is_empty() {
            None
        } else {
            Some(HermiteColumn::new(
                &grid,
                ("moon_gcrs_km", "moon_velocity_gcrs_km_s"),
                c.moon_gcrs_km,
                c.moon_velocity_gcrs_km_s,
            )?)
        };
        Ok(Self {
            moon,
            position: HermiteColumn::new(
                &grid,
                ("r_gcrs_km", "v_gcrs_km_s"),
                c.r_gcrs_km,
                c.v_gcrs_km_s.clone(),
            )?,
            velocity: HermiteColumn::new(
                &grid,
                ("v_gcrs_km_s", "a_gcrs_km_s2"),
                c.v_gcrs_km_s,
                c.a_gcrs_km_s2,
            )?,
            sun: HermiteColumn::new(
                &grid,
                ("sun_gcrs_km", "sun_velocity_gcrs_km_s"),
                c.sun_gcrs_km,
                c.sun_velocity_gcrs_km_s,
            )?,
            earth_velocity: HermiteColumn::new(
                &grid,
                ("earth_velocity_bcrs_km_s", "earth_acceleration_bcrs_km_s2"),
                c.earth_velocity_bcrs_km_s,
                c.earth_acceleration_bcrs_km_s2,
            )?,
            field: HermiteColumn::new(
                &grid,
                ("b_gcrs_nT", "b_rate_gcrs_nT_s"),
                c.b_gcrs_nT,
                c.b_rate_gcrs_nT_s,
            )?,
            gcrs_to_itrs: HermiteColumn::new(
                &grid,
                ("gcrs_to_itrs", "gcrs_to_itrs_rate"),
                c.gcrs_to_itrs,
                c.gcrs_to_itrs_rate,
            )?,
            grid,
        })
    }

    /// The apparent direction of the Sun from the spacecraft (GCRS unit vector): the line of
    /// sight shifted by the aberration of the spacecraft's barycentric velocity, to first
    /// order in v/c (the second-order term is below 0.002 arcsec).
    fn sun_direction_gcrs(&self, p: &GridPoint) -> Vector3<f64> {
        let r = self.position.at(p);
        let v = self.velocity.at(p);
        let sun = self.sun.at(p);
        let earth_velocity = self.earth_velocity.at(p);
        let line_of_sight: [f64; 3] = std::array::from_fn(|i| sun[i] - r[i]);
        let velocity: [f64; 3] = std::array::from_fn(|i| earth_velocity[i] + v[i]);
        let length = norm(&line_of_sight);
        let u: [f64; 3] = std::array::from_fn(|i| line_of_sight[i] / length);
        let beta: [f64; 3] = std::array::from_fn(|i| velocity[i] / SPEED_OF_LIGHT_KM_S);
        let along = u[0] * beta[0] + u[1] * beta[1] + u[2] * beta[2];
        let shifted: [f64; 3] = std::array::from_fn(|i| u[i] + beta[i] - u[i] * along);
        let length = norm(&shifted);
        Vector3::from_fn(|i, _| shifted[i] / length)
    }

    /// The apparent direction of a distant source (GCRS unit vector) whose catalogue
    /// direction is `u_icrs` (unit; the ICRS and GCRS axes coincide): the aberration of the
    /// spacecraft's barycentric velocity to first order in v/c, as for the Sun.
    fn source_direction_gcrs(&self, p: &GridPoint, u_icrs: &[f64; 3]) -> Vector3<f64> {
        let v = self.velocity.at(p);
        let earth_velocity = self.earth_velocity.at(p);
        let beta: [f64; 3] =
            std::array::from_fn(|i| (earth_velocity[i] + v[i]) / SPEED_OF_LIGHT_KM_S);
        let u = u_icrs;
        let along = u[0] * beta[0] + u[1] * beta[1] + u[2] * beta[2];
        let shifted: [f64; 3] = std::array::from_fn(|i| u[i] + beta[i] - u[i] * along);
        let length = norm(&shifted);
        Vector3::from_fn(|i, _| shifted[i] / length)
    }

    fn horizon(&self, p: &GridPoint, edge: HorizonEdge) -> MeasurementData {
        let r = self.position.at(p);
        let m = self.gcrs_to_itrs.at(p);
        let gcrs_to_itrs = Matrix3::from_fn(|i, j| m[3 * i + j]);
        // Summed as numpy's einsum sums three products here (the first and third, then the
        // second), so that the stream is the Python table's to the bit.
        let r_itrs_km =
            Vector3::from_fn(|i, _| (m[3 * i] * r[0] + m[3 * i + 2] * r[2]) + m[3 * i + 1] * r[1]);
        // The Moon's geometric direction: its aberration (~20 arcsec) is a fiftieth of its
        // disc's radius, well inside the margin of the crossing test.
        let moon = self.moon.as_ref().map(|column| {
            let m = column.at(p);
            let line_of_sight: [f64; 3] = std::array::from_fn(|i| m[i] - r[i]);
            let distance_km = norm(&line_of_sight);
            MoonSight {
                direction_gcrs: Vector3::from_fn(|i, _| line_of_sight[i] / distance_km),
                angular_radius_rad: (MOON_RADIUS_KM / distance_km).asin(),
            }
        });
        MeasurementData::Horizon {
            edge,
            r_itrs_km,
            gcrs_to_itrs,
            moon,
        }
    }
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// A sighting frame as the measurement stream needs it: its known mounting and its noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SightingFrame {
    /// `x_frame = A(q) x_body` (unit).
    pub q_frame_body: Quaternion,
    /// 1-sigma of each angle (rad).
    pub sigma_rad: f64,
}

/// Each sensor's rows, in time order within the sensor (α, β in rad; the magnetometer in nT,
/// sensor axes; a crossing's edge as `true` for Earth-in; a sighting's angles in rad, its
/// source's catalogue direction as an ICRS unit vector and its frame's index in `frames`).
#[derive(Clone, Copy, Debug, Default)]
pub struct SensorRows<'a> {
    pub sun_t_s: &'a [f64],
    pub sun_angles_rad: &'a [[f64; 2]],
    pub mag_t_s: &'a [f64],
    pub mag_sensor_nT: &'a [[f64; 3]],
    pub horizon_t_s: &'a [f64],
    pub horizon_earth_in: &'a [bool],
    pub sighting_t_s: &'a [f64],
    pub sighting_angles_rad: &'a [[f64; 2]],
    pub sighting_source_icrs: &'a [[f64; 3]],
    pub sighting_frame: &'a [u8],
    pub sighting_frames: &'a [SightingFrame],
}

/// The stream of every row of `rows` with its environment, sorted by time and, within one
/// time stamp, by kind (sun, magnetometer, horizon, sighting); equal keys keep their given
/// order.
pub fn assemble_stream(
    environment: &StreamEnvironment,
    rows: &SensorRows<'_>,
) -> Result<Vec<Measurement>, EstimatorError> {
    let pairs = [
        (
            "sun_angles_rad",
            rows.sun_t_s.len(),
            rows.sun_angles_rad.len(),
        ),
        (
            "mag_sensor_nT",
            rows.mag_t_s.len(),
            rows.mag_sensor_nT.len(),
        ),
        (
            "horizon_earth_in",
            rows.horizon_t_s.len(),
            rows.horizon_earth_in.len(),
        ),
        (
            "sighting_angles_rad",
            rows.sighting_t_s.len(),
            rows.sighting_angles_rad.len(),
        ),
        (
            "sighting_source_icrs",
            rows.sighting_t_s.len(),
            rows.sighting_source_icrs.len(),
        ),
        (
            "sighting_frame",
            rows.sighting_t_s.len(),
            rows.sighting_frame.len(),
        ),
    ];
    for (name, times, values) in pairs {
        if times != values {
            return Err(EstimatorError::Input(format!(
                "{name} has {values} rows for {times} times; expected one row per time"
            )));
        }
    }
    if let Some(i) = rows
        .sighting_frame
        .iter()
        .position(|f| *f as usize >= rows.sighting_frames.len())
    {
        return Err(EstimatorError::Input(format!(
            "sighting_frame[{i}] is {}; expected the index of one of the {} sighting frames",
            rows.sighting_frame[i],
            rows.sighting_frames.len()
        )));
    }
    // The order first, on small keys (a stable sort: each sensor's rows are a run already
    // in order, which it merges), then each measurement made in its place.
    let mut order: Vec<(f64, MeasurementKind, u32)> = Vec::with_capacity(
        rows.sun_t_s.len() + rows.mag_t_s.len() + rows.horizon_t_s.len() + rows.sighting_t_s.len(),
    );
    for (times, kind) in [
        (rows.sun_t_s, MeasurementKind::Sun),
        (rows.mag_t_s, MeasurementKind::Magnetometer),
        (rows.horizon_t_s, MeasurementKind::Horizon),
        (rows.sighting_t_s, MeasurementKind::Sighting),
    ] {
        order.extend(times.iter().enumerate().map(|(i, &t)| (t, kind, i as u32)));
    }
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1 as u8).cmp(&(b.1 as u8))));
    order
        .into_iter()
        .map(|(t_s, kind, i)| {
            let p = environment
                .grid
                .locate(t_s)
                .map_err(EstimatorError::Environment)?;
            let i = i as usize;
            let data = match kind {
                MeasurementKind::Sun => MeasurementData::Sun {
                    alpha_rad: rows.sun_angles_rad[i][0],
                    beta_rad: rows.sun_angles_rad[i][1],
                    sun_gcrs: environment.sun_direction_gcrs(&p),
                },
                MeasurementKind::Magnetometer => MeasurementData::Magnetometer {
                    reading_nT: Vector3::from(rows.mag_sensor_nT[i]),
                    b_gcrs_nT: Vector3::from(environment.field.at(&p)),
                },
                MeasurementKind::Horizon => {
                    let edge = if rows.horizon_earth_in[i] {
                        HorizonEdge::EarthIn
                    } else {
                        HorizonEdge::EarthOut
                    };
                    environment.horizon(&p, edge)
                }
                MeasurementKind::Sighting => {
                    let frame = rows.sighting_frame[i];
                    let spec = rows.sighting_frames[frame as usize];
                    MeasurementData::Sighting {
                        alpha_rad: rows.sighting_angles_rad[i][0],
                        beta_rad: rows.sighting_angles_rad[i][1],
                        direction_gcrs: environment
                            .source_direction_gcrs(&p, &rows.sighting_source_icrs[i]),
                        q_frame_body: spec.q_frame_body,
                        sigma_rad: spec.sigma_rad,
                        frame,
                    }
                }
            };
            Ok(Measurement { t_s, data })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid on which every column is linear in time (rates constant), so the Hermite
    /// interpolation is exact and the expected values are known in closed form.
    fn linear_environment() -> StreamEnvironment {
        let grid = UniformGrid::new(-10.0, 10.0, 5).unwrap();
        let line = |a: [f64; 3], b: [f64; 3]| -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
            let values = (0..5)
                .map(|k| {
                    let t = -10.0 + 10.0 * k as f64;
                    std::array::from_fn(|i| a[i] + b[i] * t)
                })
                .collect();
            (values, vec![b; 5])
        };
        let (r, v) = line([7000.0, 0.0, 0.0], [0.0, 7.5, 0.0]);
        let (sun, sun_velocity) = line([1.5e8, 0.0, 0.0], [0.0, 0.0, 0.0]);
        let (field, field_rate) = line([2.0e4, -1.0e4, 3.0e4], [1.0, 2.0, -3.0]);
        let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let columns = StreamColumns {
            r_gcrs_km: r,
            v_gcrs_km_s: v.clone(),
            a_gcrs_km_s2: vec![[0.0; 3]; 5],
            sun_gcrs_km: sun,
            sun_velocity_gcrs_km_s: sun_velocity,
            earth_velocity_bcrs_km_s: vec![[0.0; 3]; 5],
            earth_acceleration_bcrs_km_s2: vec![[0.0; 3]; 5],
            b_gcrs_nT: field,
            b_rate_gcrs_nT_s: field_rate,
            gcrs_to_itrs: vec![identity; 5],
            gcrs_to_itrs_rate: vec![[0.0; 9]; 5],
            moon_gcrs_km: Vec::new(),
            moon_velocity_gcrs_km_s: Vec::new(),
        };
        StreamEnvironment::new(grid, columns).unwrap()
    }

    #[test]
    fn rows_merge_in_time_then_kind_order_with_their_environment() {
        let environment = linear_environment();
        let rows = SensorRows {
            sun_t_s: &[0.0, 2.0],
            sun_angles_rad: &[[0.1, 0.2], [0.3, 0.4]],
            mag_t_s: &[0.0, 1.0],
            mag_sensor_nT: &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            horizon_t_s: &[0.0, 1.5],
            horizon_earth_in: &[false, true],
            ..SensorRows::default()
        };
        let stream = assemble_stream(&environment, &rows).unwrap();
        let order: Vec<(f64, MeasurementKind)> = stream.iter().map(|m| (m.t_s, m.kind())).collect();
        assert_eq!(
            order,
            [
                (0.0, MeasurementKind::Sun),
                (0.0, MeasurementKind::Magnetometer),
                (0.0, MeasurementKind::Horizon),
                (1.0, MeasurementKind::Magnetometer),
                (1.5, MeasurementKind::Horizon),
                (2.0, MeasurementKind::Sun),
            ]
        );
        let MeasurementData::Magnetometer { b_gcrs_nT, .. } = stream[3].data else {
            panic!("the fourth row is the magnetometer's")
        };
        // Exact but for the rounding of the cubic's terms.
        let expected_nT = Vector3::new(2.0e4 + 1.0, -1.0e4 + 2.0, 3.0e4 - 3.0);
        assert!((b_gcrs_nT - expected_nT).norm() < 1e-9, "{b_gcrs_nT}");
        let MeasurementData::Horizon {
            r_itrs_km, edge, ..
        } = stream[4].data
        else {
            panic!("the fifth row is a crossing")
        };
        assert_eq!(edge, HorizonEdge::EarthIn);
        assert!((r_itrs_km - Vector3::new(7000.0, 7.5 * 1.5, 0.0)).norm() < 1e-9);
        // At rest (no Earth velocity) the aberration is the spacecraft's 7.5 km/s across the
        // line of sight: an angle of v/c.
        let MeasurementData::Sun { sun_gcrs, .. } = stream[0].data else {
            panic!("the first row is the sun sensor's")
        };
        let expected_angle = 7.5 / SPEED_OF_LIGHT_KM_S;
        let angle = sun_gcrs.y.atan2(sun_gcrs.x);
        assert!(
            (angle - expected_angle).abs() < 1e-12,
            "{angle} vs {expected_angle}"
        );
        assert!((sun_gcrs.norm() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn rows_outside_the_grid_or_mismatched_are_refused() {
        let environment = linear_environment();
        let outside = SensorRows {
            mag_t_s: &[100.0],
            mag_sensor_nT: &[[1.0, 2.0, 3.0]],
            ..SensorRows::default()
        };
        assert!(matches!(
            assemble_stream(&environment, &outside),
            Err(EstimatorError::Environment(_))
        ));
        let mismatched = SensorRows {
            sun_t_s: &[0.0, 1.0],
            sun_angles_rad: &[[0.1, 0.2]],
            ..SensorRows::default()
        };
        let Err(EstimatorError::Input(message)) = assemble_stream(&environment, &mismatched) else {
            panic!("a missing row must be refused")
        };
        assert!(
            message.contains("sun_angles_rad has 1 rows for 2 times"),
            "{message}"
        );
    }
}
