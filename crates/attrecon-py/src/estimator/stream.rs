//! The measurement stream assembled in the core from each sensor's rows and the environment
//! table's grid, returned as the four time-major arrays `estimator_run` takes.

// Unit symbols keep their case in names, as docs/conventions.md asks.
#![allow(non_snake_case)]

use crate::convert::*;
use crate::errors::estimator_error;
use attrecon_core::estimator::{
    assemble_stream, HorizonEdge, MeasurementData, SensorRows, SightingFrame, StreamColumns,
    StreamEnvironment,
};
use attrecon_core::interp::UniformGrid;
use attrecon_core::Quaternion;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

type StreamArrays<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

/// The measurement stream of the given sensor rows: `(t_s, kind, value, env)` sorted by time
/// and kind, laid out as `estimator_run` reads them (python/attrecon/estimation/stream.py).
///
/// The grid is the environment table's (`EnvironmentTable.stream_grid()`): its first time and
/// step (s), then per point the position, velocity and acceleration (GCRS, km, km/s, km/s²),
/// the geocentric Sun and its velocity, the Earth's barycentric velocity and acceleration,
/// the model field and its rate (nT, nT/s), and the GCRS -> ITRS matrix and its rate (row-
/// major, (M, 9)); optionally the geocentric Moon and its velocity (km, km/s), which puts the
/// Moon's direction and angular radius into the horizon rows. The rows: sun times (s) with α,
/// β (rad, (N, 2)); magnetometer times with the readings (nT, sensor axes, (N, 3)); crossing
/// times with 1 for Earth-in, 0 for Earth-out; optionally sighting times with α, β (rad,
/// (N, 2)), the source's catalogue direction (ICRS unit vectors, (N, 3)) and the index of
/// its frame (N,) among the frames given by `sighting_frame_q_body` ((F, 4), scalar first)
/// and `sighting_frame_sigma_rad` ((F,)). `env` is (N, 16): columns 12..15 hold the
/// Moon's direction (GCRS, unit) and angular radius (rad) for a horizon row when the Moon is
/// given, zeros otherwise; a sighting's row holds the source's apparent direction (GCRS),
/// its frame's mounting and sigma, and its value row the frame's index third. The GIL is
/// released while the stream is assembled.
#[pyfunction]
#[pyo3(signature = (
    grid_t0_s, grid_step_s, r_gcrs_km, v_gcrs_km_s, a_gcrs_km_s2, sun_gcrs_km,
    sun_velocity_gcrs_km_s, earth_velocity_bcrs_km_s, earth_acceleration_bcrs_km_s2, b_gcrs_nT,
    b_rate_gcrs_nT_s, gcrs_to_itrs, gcrs_to_itrs_rate, *, sun_t_s, sun_angles_rad, mag_t_s,
    mag_sensor_nT, horizon_t_s, horizon_earth_in, moon_gcrs_km = None,
    moon_velocity_gcrs_km_s = None, sighting_t_s = None, sighting_angles_rad = None,
    sighting_source_icrs = None, sighting_frame = None, sighting_frame_q_body = None,
    sighting_frame_sigma_rad = None
))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn measurement_stream<'py>(
    py: Python<'py>,
    grid_t0_s: f64,
    grid_step_s: f64,
    r_gcrs_km: ArrayIn<'py>,
    v_gcrs_km_s: ArrayIn<'py>,
    a_gcrs_km_s2: ArrayIn<'py>,
    sun_gcrs_km: ArrayIn<'py>,
    sun_velocity_gcrs_km_s: ArrayIn<'py>,
    earth_velocity_bcrs_km_s: ArrayIn<'py>,
    earth_acceleration_bcrs_km_s2: ArrayIn<'py>,
    b_gcrs_nT: ArrayIn<'py>,
    b_rate_gcrs_nT_s: ArrayIn<'py>,
    gcrs_to_itrs: ArrayIn<'py>,
    gcrs_to_itrs_rate: ArrayIn<'py>,
    sun_t_s: ArrayIn<'py>,
    sun_angles_rad: ArrayIn<'py>,
    mag_t_s: ArrayIn<'py>,
    mag_sensor_nT: ArrayIn<'py>,
    horizon_t_s: ArrayIn<'py>,
    horizon_earth_in: ArrayIn<'py>,
    moon_gcrs_km: Option<ArrayIn<'py>>,
    moon_velocity_gcrs_km_s: Option<ArrayIn<'py>>,
    sighting_t_s: Option<ArrayIn<'py>>,
    sighting_angles_rad: Option<ArrayIn<'py>>,
    sighting_source_icrs: Option<ArrayIn<'py>>,
    sighting_frame: Option<ArrayIn<'py>>,
    sighting_frame_q_body: Option<ArrayIn<'py>>,
    sighting_frame_sigma_rad: Option<ArrayIn<'py>>,
) -> PyResult<StreamArrays<'py>> {
    let (moon, moon_velocity) = match (&moon_gcrs_km, &moon_velocity_gcrs_km_s) {
        (Some(m), Some(v)) => (
            grid_vectors("moon_gcrs_km", m)?,
            grid_vectors("moon_velocity_gcrs_km_s", v)?,
        ),
        (None, None) => (Vec::new(), Vec::new()),
        _ => {
            return Err(value_error(
                "moon_gcrs_km and moon_velocity_gcrs_km_s go together; give both or neither"
                    .to_string(),
            ))
        }
    };
    let per_point = "one row per grid point";
    let columns = StreamColumns {
        r_gcrs_km: grid_vectors("r_gcrs_km", &r_gcrs_km)?,
        v_gcrs_km_s: grid_vectors("v_gcrs_km_s", &v_gcrs_km_s)?,
        a_gcrs_km_s2: grid_vectors("a_gcrs_km_s2", &a_gcrs_km_s2)?,
        sun_gcrs_km: grid_vectors("sun_gcrs_km", &sun_gcrs_km)?,
        sun_velocity_gcrs_km_s: grid_vectors("sun_velocity_gcrs_km_s", &sun_velocity_gcrs_km_s)?,
        earth_velocity_bcrs_km_s: grid_vectors(
            "earth_velocity_bcrs_km_s",
            &earth_velocity_bcrs_km_s,
        )?,
        earth_acceleration_bcrs_km_s2: grid_vectors(
            "earth_acceleration_bcrs_km_s2",
            &earth_acceleration_bcrs_km_s2,
        )?,
        b_gcrs_nT: grid_vectors("b_gcrs_nT", &b_gcrs_nT)?,
        b_rate_gcrs_nT_s: grid_vectors("b_rate_gcrs_nT_s", &b_rate_gcrs_nT_s)?,
        gcrs_to_itrs: fixed_rows::<9>("gcrs_to_itrs", &gcrs_to_itrs, per_point)?,
        gcrs_to_itrs_rate: fixed_rows::<9>("gcrs_to_itrs_rate", &gcrs_to_itrs_rate, per_point)?,
        moon_gcrs_km: moon,
        moon_velocity_gcrs_km_s: moon_velocity,
    };
    let grid = UniformGrid::new(grid_t0_s, grid_step_s, columns.r_gcrs_km.len())
        .map_err(|e| value_error(e.to_string()))?;
    let environment =
        StreamEnvironment::new(grid, columns).map_err(|e| value_error(e.to_string()))?;
    let times = "(N,) of times in s";
    let sun_t = flat("sun_t_s", &sun_t_s, times)?;
    let sun_angles = fixed_rows::<2>("sun_angles_rad", &sun_angles_rad, "α and β per sun time")?;
    let mag_t = flat("mag_t_s", &mag_t_s, times)?;
    let mag_nT = fixed_rows::<3>("mag_sensor_nT", &mag_sensor_nT, "a reading per time")?;
    let horizon_t = flat("horizon_t_s", &horizon_t_s, times)?;
    let edges = flat(
        "horizon_earth_in",
        &horizon_earth_in,
        "(N,) of 1 (Earth-in) or 0 (Earth-out)",
    )?;
    if let Some(i) = edges.iter().position(|e| *e != 0.0 && *e != 1.0) {
        return Err(value_error(format!(
            "horizon_earth_in[{i}] is {}; expected 1 (Earth-in) or 0 (Earth-out)",
            edges[i]
        )));
    }
    let earth_in: Vec<bool> = edges.iter().map(|e| *e == 1.0).collect();
    let sightings = sighting_rows(
        sighting_t_s.as_ref(),
        sighting_angles_rad.as_ref(),
        sighting_source_icrs.as_ref(),
        sighting_frame.as_ref(),
        sighting_frame_q_body.as_ref(),
        sighting_frame_sigma_rad.as_ref(),
    )?;
    let stream = py
        .detach(|| {
            assemble_stream(
                &environment,
                &SensorRows {
                    sun_t_s: &sun_t,
                    sun_angles_rad: &sun_angles,
                    mag_t_s: &mag_t,
                    mag_sensor_nT: &mag_nT,
                    horizon_t_s: &horizon_t,
                    horizon_earth_in: &earth_in,
                    sighting_t_s: &sightings.t_s,
                    sighting_angles_rad: &sightings.angles_rad,
                    sighting_source_icrs: &sightings.source_icrs,
                    sighting_frame: &sightings.frame,
                    sighting_frames: &sightings.frames,
                },
            )
        })
        .map_err(estimator_error)?;

    let n = stream.len();
    let mut t = Vec::with_capacity(n);
    let mut kind = Vec::with_capacity(n);
    let mut value = vec![0.0; 3 * n];
    const WIDTH: usize = 16;
    let mut env = vec![0.0; WIDTH * n];
    for (i, m) in stream.iter().enumerate() {
        t.push(m.t_s);
        kind.push(m.kind() as i64);
        let (value_row, env_row) = (
            &mut value[3 * i..3 * i + 3],
            &mut env[WIDTH * i..WIDTH * (i + 1)],
        );
        match m.data {
            MeasurementData::Sun {
                alpha_rad,
                beta_rad,
                sun_gcrs,
            } => {
                value_row[..2].copy_from_slice(&[alpha_rad, beta_rad]);
                env_row[..3].copy_from_slice(sun_gcrs.as_slice());
            }
            MeasurementData::Magnetometer {
                reading_nT,
                b_gcrs_nT,
            } => {
                value_row.copy_from_slice(reading_nT.as_slice());
                env_row[..3].copy_from_slice(b_gcrs_nT.as_slice());
            }
            MeasurementData::Horizon {
                edge,
                r_itrs_km,
                gcrs_to_itrs,
                moon,
            } => {
                value_row[0] = if edge == HorizonEdge::EarthIn {
                    1.0
                } else {
                    -1.0
                };
                env_row[..3].copy_from_slice(r_itrs_km.as_slice());
                // Row-major, as the stream's layout has it (nalgebra stores columns).
                for r in 0..3 {
                    for c in 0..3 {
                        env_row[3 + 3 * r + c] = gcrs_to_itrs[(r, c)];
                    }
                }
                if let Some(moon) = moon {
                    env_row[12..15].copy_from_slice(moon.direction_gcrs.as_slice());
                    env_row[15] = moon.angular_radius_rad;
                }
            }
            MeasurementData::Sighting {
                alpha_rad,
                beta_rad,
                direction_gcrs,
                q_frame_body,
                sigma_rad,
                frame,
            } => {
                value_row.copy_from_slice(&[alpha_rad, beta_rad, f64::from(frame)]);
                env_row[..3].copy_from_slice(direction_gcrs.as_slice());
                env_row[3..7].copy_from_slice(&q_frame_body.to_array());
                env_row[7] = sigma_rad;
            }
        }
    }
    let shaped = |data: Vec<f64>, width: usize| {
        Array2::from_shape_vec((n, width), data)
            .map_err(|e| value_error(format!("internal shape error building the stream: {e}")))
    };
    Ok((
        Array1::from(t).into_pyarray(py),
        Array1::from(kind).into_pyarray(py),
        shaped(value, 3)?.into_pyarray(py),
        shaped(env, WIDTH)?.into_pyarray(py),
    ))
}

/// The sighting rows and their frames, checked: all six arrays or none.
struct SightingRows {
    t_s: Vec<f64>,
    angles_rad: Vec<[f64; 2]>,
    source_icrs: Vec<[f64; 3]>,
    frame: Vec<u8>,
    frames: Vec<SightingFrame>,
}

fn sighting_rows(
    t_s: Option<&ArrayIn<'_>>,
    angles_rad: Option<&ArrayIn<'_>>,
    source_icrs: Option<&ArrayIn<'_>>,
    frame: Option<&ArrayIn<'_>>,
    frame_q_body: Option<&ArrayIn<'_>>,
    frame_sigma_rad: Option<&ArrayIn<'_>>,
) -> PyResult<SightingRows> {
    let (Some(t_s), Some(angles_rad), Some(source_icrs), Some(frame), Some(q), Some(sigma)) = (
        t_s,
        angles_rad,
        source_icrs,
        frame,
        frame_q_body,
        frame_sigma_rad,
    ) else {
        if [
            t_s,
            angles_rad,
            source_icrs,
            frame,
            frame_q_body,
            frame_sigma_rad,
        ]
        .iter()
        .any(Option::is_some)
        {
            return Err(value_error(
                "sighting_t_s, sighting_angles_rad, sighting_source_icrs, sighting_frame, \
                 sighting_frame_q_body and sighting_frame_sigma_rad go together; give all or \
                 none"
                    .to_string(),
            ));
        }
        return Ok(SightingRows {
            t_s: Vec::new(),
            angles_rad: Vec::new(),
            source_icrs: Vec::new(),
            frame: Vec::new(),
            frames: Vec::new(),
        });
    };
    let frame = flat("sighting_frame", frame, "(N,) of frame indices")?;
    if let Some(i) = frame
        .iter()
        .position(|f| !(0.0..=255.0).contains(f) || f.fract() != 0.0)
    {
        return Err(value_error(format!(
            "sighting_frame[{i}] is {}; expected a frame index, a whole number from 0 to 255",
            frame[i]
        )));
    }
    let q = fixed_rows::<4>("sighting_frame_q_body", q, "a quaternion per frame")?;
    let sigma = flat("sighting_frame_sigma_rad", sigma, "(F,) of sigmas in rad")?;
    if q.len() != sigma.len() {
        return Err(value_error(format!(
            "sighting_frame_sigma_rad has {} entries for {} frames; expected one per frame",
            sigma.len(),
            q.len()
        )));
    }
    Ok(SightingRows {
        t_s: flat("sighting_t_s", t_s, "(N,) of times in s")?,
        angles_rad: fixed_rows::<2>("sighting_angles_rad", angles_rad, "α and β per time")?,
        source_icrs: fixed_rows::<3>("sighting_source_icrs", source_icrs, "a direction per time")?,
        frame: frame.iter().map(|f| *f as u8).collect(),
        frames: q
            .iter()
            .zip(&sigma)
            .map(|(q, sigma_rad)| SightingFrame {
                q_frame_body: Quaternion::new(q[0], q[1], q[2], q[3]),
                sigma_rad: *sigma_rad,
            })
            .collect(),
    })
}
