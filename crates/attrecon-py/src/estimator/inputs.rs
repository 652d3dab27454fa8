//! The filter's inputs from numpy: the environment grid, the coil schedule and the
//! measurement stream (kinds coded as the core's `MeasurementKind`).

use crate::convert::*;
use crate::errors::estimator_error;
use crate::truth::coil_schedule;
use attrecon_core::estimator::{
    CoilCommand, CoilSchedule, FilterEnvironment, HorizonEdge, Measurement, MeasurementData,
    MoonSight,
};
use attrecon_core::interp::UniformGrid;
use attrecon_core::nalgebra::{Matrix3, Vector3};
use attrecon_core::Quaternion;
use numpy::ndarray::ArrayView2;
use pyo3::prelude::*;

/// The filter's environment grid from its four (M, 3) columns.
#[allow(non_snake_case)]
pub(crate) fn filter_environment(
    grid_t0_s: f64,
    grid_step_s: f64,
    r_gcrs_km: &ArrayIn<'_>,
    v_gcrs_km_s: &ArrayIn<'_>,
    b_gcrs_nT: &ArrayIn<'_>,
    b_rate_gcrs_nT_s: &ArrayIn<'_>,
) -> PyResult<FilterEnvironment> {
    let r = grid_vectors("r_gcrs_km", r_gcrs_km)?;
    let grid = UniformGrid::new(grid_t0_s, grid_step_s, r.len())
        .map_err(|e| value_error(e.to_string()))?;
    FilterEnvironment::new(
        grid,
        r,
        grid_vectors("v_gcrs_km_s", v_gcrs_km_s)?,
        grid_vectors("b_gcrs_nT", b_gcrs_nT)?,
        grid_vectors("b_rate_gcrs_nT_s", b_rate_gcrs_nT_s)?,
    )
    .map_err(|e| value_error(e.to_string()))
}

#[allow(non_snake_case)]
pub(crate) fn filter_coils(
    coil_t_s: Option<&ArrayIn<'_>>,
    coil_dipole_body_A_m2: Option<&ArrayIn<'_>>,
) -> PyResult<CoilSchedule> {
    let segments = coil_schedule(coil_t_s, coil_dipole_body_A_m2)?;
    CoilSchedule::new(
        segments
            .into_iter()
            .map(|s| CoilCommand {
                t_start_s: s.t_start_s,
                dipole_body_A_m2: s.dipole_body_A_m2,
            })
            .collect(),
    )
    .map_err(estimator_error)
}

/// Columns of `meas_env`: 12, or 16 with the Moon for the horizon rows (a sighting's need
/// 12: the source's direction, the frame's `q_frame_body` and the angles' sigma in rad).
pub(crate) const ENV_COLUMNS: usize = 12;
pub(crate) const ENV_COLUMNS_WITH_MOON: usize = 16;

/// The measurement stream from the four time-major arrays (layout in `estimator_run`).
pub(crate) fn measurement_stream(
    meas_t_s: &ArrayIn<'_>,
    meas_kind: &ArrayIn<'_>,
    meas_value: &ArrayIn<'_>,
    meas_env: &ArrayIn<'_>,
) -> PyResult<Vec<Measurement>> {
    let t = flat("meas_t_s", meas_t_s, "(N,) of measurement times in s")?;
    let n = t.len();
    let kind = flat(
        "meas_kind",
        meas_kind,
        "(N,) of kinds (0 sun, 1 mag, 2 horizon, 3 sighting)",
    )?;
    let value = matrix_2d("meas_value", meas_value.as_array(), "(N, 3)")?;
    let env = matrix_2d("meas_env", meas_env.as_array(), "(N, 12) or (N, 16)")?;
    if kind.len() != n {
        return Err(value_error(format!(
            "meas_kind has {} entries; expected {n}, one per time in meas_t_s",
            kind.len()
        )));
    }
    if value.shape() != [n, 3] {
        return Err(value_error(format!(
            "meas_value has shape {}; expected ({n}, 3), one row per measurement",
            fmt_shape(value.shape())
        )));
    }
    let with_moon = env.shape() == [n, ENV_COLUMNS_WITH_MOON];
    if env.shape() != [n, ENV_COLUMNS] && !with_moon {
        return Err(value_error(format!(
            "meas_env has shape {}; expected ({n}, 12) or ({n}, 16), one row per measurement",
            fmt_shape(env.shape())
        )));
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let v3 = |a: &ArrayView2<'_, f64>, c: usize| {
            Vector3::new(a[[i, c]], a[[i, c + 1]], a[[i, c + 2]])
        };
        let data = match kind[i] {
            0.0 => MeasurementData::Sun {
                alpha_rad: value[[i, 0]],
                beta_rad: value[[i, 1]],
                sun_gcrs: v3(&env, 0),
            },
            1.0 => MeasurementData::Magnetometer {
                reading_nT: v3(&value, 0),
                b_gcrs_nT: v3(&env, 0),
            },
            2.0 => {
                let edge = match value[[i, 0]] {
                    1.0 => HorizonEdge::EarthIn,
                    -1.0 => HorizonEdge::EarthOut,
                    e => {
                        return Err(value_error(format!(
                            "meas_value[{i}, 0] is {e} for a horizon crossing; expected +1 \
                             (Earth-in) or -1 (Earth-out)"
                        )))
                    }
                };
                // The Moon in 12..16 (direction, angular radius); a zero radius: not known.
                let moon = (with_moon && env[[i, 15]] != 0.0).then(|| MoonSight {
                    direction_gcrs: v3(&env, 12),
                    angular_radius_rad: env[[i, 15]],
                });
                MeasurementData::Horizon {
                    edge,
                    r_itrs_km: v3(&env, 0),
                    gcrs_to_itrs: Matrix3::from_fn(|r, c| env[[i, 3 + 3 * r + c]]),
                    moon,
                }
            }
            3.0 => {
                let frame = value[[i, 2]];
                if !(0.0..=255.0).contains(&frame) || frame.fract() != 0.0 {
                    return Err(value_error(format!(
                        "meas_value[{i}, 2] is {frame} for a sighting; expected its frame's \
                         index, a whole number from 0 to 255"
                    )));
                }
                MeasurementData::Sighting {
                    alpha_rad: value[[i, 0]],
                    beta_rad: value[[i, 1]],
                    direction_gcrs: v3(&env, 0),
                    q_frame_body: Quaternion::new(
                        env[[i, 3]],
                        env[[i, 4]],
                        env[[i, 5]],
                        env[[i, 6]],
                    ),
                    sigma_rad: env[[i, 7]],
                    frame: frame as u8,
                }
            }
            k => {
                return Err(value_error(format!(
                    "meas_kind[{i}] is {k}; expected 0 (sun), 1 (magnetometer), 2 (horizon) or \
                     3 (sighting)"
                )))
            }
        };
        out.push(Measurement { t_s: t[i], data });
    }
    Ok(out)
}
