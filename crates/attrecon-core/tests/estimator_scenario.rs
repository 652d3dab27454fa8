//! A synthetic scenario for the estimator tests, included by the `estimator_*` test files
//! with `#[path]`: a circular 740 km orbit at 69.8 deg, the Sun 10 deg from the orbit plane,
//! a tilted dipole field fixed in a uniformly rotating Earth, an ALEXIS-like spinner, and a
//! truth flown with the estimator's own dynamics that produces noise-free sun, magnetometer
//! and horizon-crossing measurements with the estimator's own models (a perfect model).
//!
//! It is compiled as its own (empty) test binary too, hence the dead-code allowance.

#![allow(dead_code, non_snake_case)]

use attrecon_core::estimator::dynamics::PropagationStats;
use attrecon_core::estimator::measurements::{
    horizon_model, magnetometer_model, sun_sensor_model, HorizonGeometry,
};
use attrecon_core::estimator::start::{a_priori_sqrt_info, PriorSigmas};
use attrecon_core::estimator::state::{ReferenceState, SqrtInfo};
use attrecon_core::estimator::{
    CoilCommand, CoilSchedule, EstimatorConfig, FilterDynamics, FilterEnvironment, HorizonEdge,
    Measurement, MeasurementData,
};
use attrecon_core::integrator::Dop853Options;
use attrecon_core::interp::UniformGrid;
use attrecon_core::nalgebra::{Matrix3, Vector2, Vector3, Vector6};
use attrecon_core::Quaternion;
use std::f64::consts::TAU;

pub const SPIN_RAD_S: f64 = TAU / 50.0;
pub const EARTH_RADIUS_KM: f64 = 6378.137;
pub const ORBIT_RADIUS_KM: f64 = EARTH_RADIUS_KM + 740.0;
pub const MU_KM3_S2: f64 = 398_600.441_8;
pub const EARTH_RATE_RAD_S: f64 = 7.292_115e-5;
pub const INCLINATION_RAD: f64 = 69.8 * std::f64::consts::PI / 180.0;
pub const GRID_STEP_S: f64 = 10.0;
/// Equatorial surface field of the test dipole (nT).
pub const DIPOLE_FIELD_NT: f64 = 30_000.0;
/// Root-finding tolerance of the truth crossing times (s): far below the 5 ms noise the
/// filter assumes.
pub const CROSSING_TOLERANCE_S: f64 = 1e-9;

pub fn nominal_inertia() -> Matrix3<f64> {
    // The default scenario's nominal tensor: diag(9, 10, 14) with products of 0.1 kg m^2.
    Matrix3::new(9.0, 0.1, 0.1, 0.1, 10.0, 0.1, 0.1, 0.1, 14.0)
}

fn orbit_axes() -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let p = Vector3::x();
    let q = Vector3::new(0.0, INCLINATION_RAD.cos(), INCLINATION_RAD.sin());
    (p, q, p.cross(&q))
}

/// Position and velocity (km, km/s, GCRS) of the circular orbit.
pub fn orbit(t_s: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (p, q, _) = orbit_axes();
    let n = (MU_KM3_S2 / ORBIT_RADIUS_KM.powi(3)).sqrt();
    let u = n * t_s;
    (
        (p * u.cos() + q * u.sin()) * ORBIT_RADIUS_KM,
        (-p * u.sin() + q * u.cos()) * (ORBIT_RADIUS_KM * n),
    )
}

/// The Sun 10 deg from the orbit plane, 30 deg along it from the node.
pub fn sun_gcrs() -> Vector3<f64> {
    let (p, q, normal) = orbit_axes();
    let (beta, lambda) = (10f64.to_radians(), 30f64.to_radians());
    ((p * lambda.cos() + q * lambda.sin()) * beta.cos() + normal * beta.sin()).normalize()
}

/// GCRS -> ITRS as a rotation about z by the Earth angle (enough for a test: the filter
/// takes the matrix as given).
pub fn gcrs_to_itrs(t_s: f64) -> Matrix3<f64> {
    let angle = 0.3 + EARTH_RATE_RAD_S * t_s;
    let (s, c) = angle.sin_cos();
    Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
}

/// A centred dipole tilted 10 deg from the ITRS z axis, in GCRS (nT).
pub fn field_gcrs_nT(t_s: f64) -> Vector3<f64> {
    let m = gcrs_to_itrs(t_s);
    let (r_gcrs, _) = orbit(t_s);
    let r_itrs = m * r_gcrs;
    let tilt = 10f64.to_radians();
    let axis = -Vector3::new(tilt.sin(), 0.0, tilt.cos());
    let r_hat = r_itrs.normalize();
    let scale = DIPOLE_FIELD_NT * (EARTH_RADIUS_KM / r_itrs.norm()).powi(3);
    m.transpose() * ((r_hat * (3.0 * axis.dot(&r_hat)) - axis) * scale)
}

/// The grid from `0` to past `t_end_s`; the field's rate by a central difference.
pub fn environment(t_end_s: f64) -> FilterEnvironment {
    let len = (t_end_s / GRID_STEP_S).ceil() as usize + 2;
    let grid = UniformGrid::new(0.0, GRID_STEP_S, len).unwrap();
    let (mut r, mut v, mut b, mut b_rate) = (vec![], vec![], vec![], vec![]);
    let dt = 1e-3;
    for k in 0..len {
        let t = GRID_STEP_S * k as f64;
        let (rk, vk) = orbit(t);
        r.push([rk.x, rk.y, rk.z]);
        v.push([vk.x, vk.y, vk.z]);
        let bk = field_gcrs_nT(t);
        b.push([bk.x, bk.y, bk.z]);
        let rate = (field_gcrs_nT(t + dt) - field_gcrs_nT(t - dt)) / (2.0 * dt);
        b_rate.push([rate.x, rate.y, rate.z]);
    }
    FilterEnvironment::new(grid, r, v, b, b_rate).unwrap()
}

/// `q_sensor_body` of a sensor whose +z is the body direction `los`, +x towards body +z.
pub fn mounting_from_line_of_sight(los: &Vector3<f64>) -> Quaternion {
    let z = los.normalize();
    let helper = if z.z.abs() < 0.99 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let x = (helper - z * helper.dot(&z)).normalize();
    let y = z.cross(&x);
    Quaternion::from_dcm(&Matrix3::from_rows(&[
        x.transpose(),
        y.transpose(),
        z.transpose(),
    ]))
}

/// The ALEXIS-like configuration: sun sensor and magnetometer along the body axes, the horizon
/// sensor looking along body +x, 90 deg from the spin axis.
pub fn config() -> EstimatorConfig {
    EstimatorConfig::with_mountings(
        nominal_inertia(),
        Quaternion::IDENTITY,
        Quaternion::from_rotation_vector(&Vector3::new(0.0, 0.0, 0.3)),
        mounting_from_line_of_sight(&Vector3::x()),
    )
}

/// A coil schedule with two switches in the first minutes (A m^2).
pub fn coils() -> CoilSchedule {
    CoilSchedule::new(vec![
        CoilCommand {
            t_start_s: 30.5,
            dipole_body_A_m2: Vector3::new(0.0, 0.0, 2.0),
        },
        CoilCommand {
            t_start_s: 95.25,
            dipole_body_A_m2: Vector3::new(0.5, -0.3, 0.0),
        },
    ])
    .unwrap()
}

fn small_rotation(axis: [f64; 3], angle_deg: f64) -> Quaternion {
    Quaternion::from_rotation_vector(&(Vector3::from(axis).normalize() * angle_deg.to_radians()))
}

/// The truth at t = 0: body +z 1.5 deg from the Sun, spinning at 2π/50 s with some nutation,
/// a constant disturbance, eddy currents, and non-zero misalignments and bias.
pub fn truth_start() -> ReferenceState {
    let sun = sun_gcrs();
    let x_axis = sun.cross(&Vector3::z()).normalize();
    let y_axis = sun.cross(&x_axis);
    let rows = Matrix3::from_rows(&[x_axis.transpose(), y_axis.transpose(), sun.transpose()]);
    let aligned = Quaternion::from_dcm(&rows);
    ReferenceState {
        omega_body_rad_s: Vector3::new(0.002, -0.001, SPIN_RAD_S),
        q_body_gcrs: small_rotation([1.0, 0.4, 0.0], 1.5).multiply(&aligned),
        n_d_body_N_m: Vector3::new(4e-8, -2.5e-8, 1e-8),
        k_e_N_m_s_T2: 2.0e4,
        d_inertia_body_kg_m2: Vector6::zeros(),
        q_mag: small_rotation([0.3, -1.0, 0.2], 0.5),
        b_mag_nT: Vector3::new(120.0, -80.0, 200.0),
        q_sun: small_rotation([1.0, 1.0, 0.1], 0.25),
        q_hor: small_rotation([-0.2, 0.5, 1.0], 0.3),
        b_err_gcrs_nT: Vector3::zeros(),
        co2_height_bias_km: 0.0,
        co2_height_latitude_km: 0.0,
    }
}

/// A noise-free truth at 1 Hz and the measurements it makes.
pub struct Truth {
    pub t_s: Vec<f64>,
    pub x: Vec<ReferenceState>,
    pub measurements: Vec<Measurement>,
    pub horizon_count: usize,
}

/// The truth integration: tighter than the filter's, so its own error is negligible.
pub fn truth_options() -> Dop853Options {
    Dop853Options {
        rtol: 1e-13,
        atol: 1e-15,
        ..Dop853Options::default()
    }
}

/// Flies the truth for `duration_s` and makes noise-free measurements: sun and magnetometer
/// every second, horizon crossings by bisection on g along the trajectory.
pub fn fly(
    environment: &FilterEnvironment,
    coils: &CoilSchedule,
    config: &EstimatorConfig,
    x0: &ReferenceState,
    duration_s: f64,
) -> Truth {
    let mut dynamics = FilterDynamics::new(config, environment, coils).unwrap();
    dynamics.set_integrator_options(truth_options());
    let mut stats = PropagationStats::default();
    let sun = sun_gcrs();
    let (q_sun, q_mag, q_hor) = (
        config.q_sun_body_nominal,
        config.q_mag_body_nominal,
        config.q_hor_body_nominal,
    );
    let g_at = |x: &ReferenceState, t: f64| {
        let m = gcrs_to_itrs(t);
        let (r, v) = orbit(t);
        let geometry = HorizonGeometry {
            r_itrs_km: m * r,
            gcrs_to_itrs: m,
            v_gcrs_km_s: v,
        };
        horizon_model(x, &geometry, &q_hor, config.co2_height_km)
            .unwrap()
            .g_rad
    };
    let steps = duration_s.round() as usize;
    let mut truth = Truth {
        t_s: Vec::with_capacity(steps + 1),
        x: Vec::with_capacity(steps + 1),
        measurements: Vec::new(),
        horizon_count: 0,
    };
    let mut x = *x0;
    let mut g_previous = g_at(&x, 0.0);
    for k in 0..=steps {
        let t = k as f64;
        if k > 0 {
            let x_next = dynamics.propagate(&x, t - 1.0, t, &mut stats).unwrap();
            let g_next = g_at(&x_next, t);
            if g_previous.signum() != g_next.signum() {
                // Bisection on g between the two samples, propagating from the earlier one.
                let (mut low, mut high) = (t - 1.0, t);
                while high - low > CROSSING_TOLERANCE_S {
                    let mid = 0.5 * (low + high);
                    let x_mid = dynamics.propagate(&x, t - 1.0, mid, &mut stats).unwrap();
                    if g_at(&x_mid, mid).signum() == g_previous.signum() {
                        low = mid;
                    } else {
                        high = mid;
                    }
                }
                let t_c = 0.5 * (low + high);
                let m = gcrs_to_itrs(t_c);
                truth.measurements.push(Measurement {
                    t_s: t_c,
                    data: MeasurementData::Horizon {
                        edge: if g_previous > 0.0 {
                            HorizonEdge::EarthIn
                        } else {
                            HorizonEdge::EarthOut
                        },
                        r_itrs_km: m * orbit(t_c).0,
                        gcrs_to_itrs: m,
                        moon: None,
                    },
                });
                truth.horizon_count += 1;
            }
            x = x_next;
            g_previous = g_next;
        }
        let angles = sun_sensor_model(&x, &sun, &q_sun).unwrap().value;
        truth.measurements.push(Measurement {
            t_s: t,
            data: MeasurementData::Sun {
                alpha_rad: angles[0],
                beta_rad: angles[1],
                sun_gcrs: sun,
            },
        });
        let b = field_gcrs_nT(t);
        truth.measurements.push(Measurement {
            t_s: t,
            data: MeasurementData::Magnetometer {
                reading_nT: magnetometer_model(&x, &b, &q_mag).value,
                b_gcrs_nT: b,
            },
        });
        truth.t_s.push(t);
        truth.x.push(x);
    }
    truth
}

/// The tests' priors: 3e-4 rad/s, 2 deg, 1e-6 N m, 1e4 N m s/T², 300 nT, the inertia pinned at
/// the nominal, `misalignment_deg` on every misalignment and `field_error_nT` (0: off) on the
/// field-model error.
pub fn priors(misalignment_deg: f64, field_error_nT: f64) -> SqrtInfo {
    let v = |s: f64| Vector3::repeat(s);
    let mis = v(misalignment_deg.to_radians());
    a_priori_sqrt_info(
        &PriorSigmas {
            omega_rad_s: v(3e-4),
            attitude_rad: v(2f64.to_radians()),
            n_d_N_m: v(1e-6),
            k_e_N_m_s_T2: 1e4,
            mag_misalignment_rad: mis,
            mag_bias_nT: v(300.0),
            sun_misalignment_rad: mis,
            hor_misalignment_rad: mis,
            field_error_nT,
            inertia_kg_m2: Vector6::zeros(),
            co2_height_km: Vector2::zeros(),
        }
        .to_error_vector(),
    )
    .expect("the tests' priors are positive")
}

/// The noise-free closed loop's acceptance bound on the attitude error (deg).
pub const CONVERGED_ATTITUDE_DEG: f64 = 1e-4;

/// The scenario's ground priors: 1 deg on every misalignment.
pub const MISALIGNMENT_PRIOR_DEG: f64 = 1.0;

/// Misalignment priors that fix the attitude gauge. A common rotation of the body frame and
/// of all three sensor frames leaves every measurement unchanged, so with 1 deg priors only
/// the dynamics (inertia, body-fixed coil dipole) pin the rotation about the spin axis, which
/// takes most of a day of noise-free data (the one-day benchmark, benches/day.rs, checks that
/// case). The filter starts at the true calibration, so these priors are truthful.
pub const GAUGE_PRIOR_DEG: f64 = 0.01;

/// The truth start moved by 1 deg in attitude and 1e-4 rad/s in rate: where the filter starts.
pub fn perturbed_start(truth: &ReferenceState) -> ReferenceState {
    let mut x = *truth;
    let axis = Vector3::new(0.6, -0.7, 0.4).normalize();
    x.q_body_gcrs = x.q_body_gcrs.apply_error(&(axis * 1f64.to_radians()));
    x.omega_body_rad_s += Vector3::new(-0.3, 0.8, 0.5).normalize() * 1e-4;
    x
}

/// The scenario over a span: what the filter is given, and the truth.
pub struct Case {
    pub environment: FilterEnvironment,
    pub coils: CoilSchedule,
    pub config: EstimatorConfig,
    pub truth: Truth,
    /// The measurements the filter reads: the truth's own, noise-free, unless `add_noise`.
    pub measurements: Vec<Measurement>,
}

/// The truth flown from `truth_start` for `duration_s` with the scenario's coils.
pub fn case(duration_s: f64) -> Case {
    let environment = environment(duration_s + 20.0);
    let coils = coils();
    let config = config();
    let truth = fly(&environment, &coils, &config, &truth_start(), duration_s);
    let measurements = truth.measurements.clone();
    Case {
        environment,
        coils,
        config,
        truth,
        measurements,
    }
}

/// Replaces the case's measurements with the truth's plus white noise of the filter's own
/// sigmas, drawn from `normal`: sun angles, magnetometer axes, and horizon crossing times
/// (the crossing's geometry is then that of the reported time, as the ground would compute
/// it). The measurements stay in time order.
pub fn add_noise(case: &mut Case, mut normal: impl FnMut() -> f64) {
    let config = &case.config;
    let mut measurements: Vec<Measurement> = case
        .truth
        .measurements
        .iter()
        .map(|m| {
            let mut m = *m;
            match &mut m.data {
                MeasurementData::Sun {
                    alpha_rad,
                    beta_rad,
                    ..
                } => {
                    *alpha_rad += config.sun_sigma_rad * normal();
                    *beta_rad += config.sun_sigma_rad * normal();
                }
                MeasurementData::Magnetometer { reading_nT, .. } => {
                    *reading_nT += Vector3::new(normal(), normal(), normal()) * config.mag_sigma_nT;
                }
                MeasurementData::Horizon {
                    r_itrs_km,
                    gcrs_to_itrs: m_itrs,
                    ..
                } => {
                    m.t_s += config.horizon_timing_sigma_s * normal();
                    *m_itrs = gcrs_to_itrs(m.t_s);
                    *r_itrs_km = *m_itrs * orbit(m.t_s).0;
                }
                MeasurementData::Sighting {
                    alpha_rad,
                    beta_rad,
                    sigma_rad,
                    ..
                } => {
                    *alpha_rad += *sigma_rad * normal();
                    *beta_rad += *sigma_rad * normal();
                }
            }
            m
        })
        .collect();
    measurements.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    case.measurements = measurements;
}
