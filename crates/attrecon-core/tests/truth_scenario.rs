//! The truth dynamics' test world, included by `truth.rs` and the day benchmark with
//! `#[path]`: ALEXIS-like parameters, environment grids from closed-form functions of time
//! (a circular 745 km orbit with an eclipse every orbit, a centred dipole field, a varying
//! density) and the propagation with the integrator's default options.
//!
//! It is compiled as its own (empty) test binary too, hence the dead-code allowance.

#![allow(dead_code, non_snake_case)]

use attrecon_core::integrator::Dop853Options;
use attrecon_core::interp::{EnvironmentColumns, EnvironmentGrid, UniformGrid};
use attrecon_core::nalgebra::{Matrix3, Vector3};
use attrecon_core::truth::{propagate, TorqueSelection, TruthParameters, TruthTrajectory};
use attrecon_core::Quaternion;
use std::f64::consts::TAU;

pub const SPIN_RAD_S: f64 = TAU / 50.0;
pub const DAY_S: f64 = 86_400.0;
pub const MU_KM3_S2: f64 = 398_600.441_8;
pub const EARTH_RADIUS_KM: f64 = 6378.137;
pub const EARTH_RATE_RAD_S: f64 = 7.292_115e-5;

pub fn nominal_inertia() -> Matrix3<f64> {
    // The default scenario's nominal tensor: diag(9, 10, 14) with products of 0.1 kg m^2.
    Matrix3::new(9.0, 0.1, 0.1, 0.1, 10.0, 0.1, 0.1, 0.1, 14.0)
}

pub fn params(inertia: Matrix3<f64>, torques: TorqueSelection) -> TruthParameters {
    TruthParameters {
        inertia_body_kg_m2: inertia,
        eddy_coefficient_N_m_s_T2: 2.0e4,
        residual_dipole_body_A_m2: Vector3::new(0.02, -0.01, 0.05),
        drag_coefficient: 2.2,
        area_m2: 0.8,
        centre_of_pressure_body_m: Vector3::new(0.02, 0.01, 0.05),
        windmill_torque_N_m: 2e-7,
        coil_schedule: Vec::new(),
        torques,
    }
}

/// An environment from closed-form functions of time sampled on a grid (rates from the
/// functions' derivatives or a fine central difference).
pub fn grid_from<F>(t_end_s: f64, step_s: f64, sample: F) -> EnvironmentGrid
where
    F: Fn(f64) -> ([f64; 3], [f64; 3], [f64; 3], [f64; 3], f64, f64),
{
    let len = (t_end_s / step_s).ceil() as usize + 1;
    let grid = UniformGrid::new(0.0, step_s, len).unwrap();
    let mut c = EnvironmentColumns::default();
    let dt = 1e-3;
    for k in 0..len {
        let t = step_s * k as f64;
        let (r, v, v_air, b, rho, lit) = sample(t);
        let (_, v_p, v_air_p, b_p, rho_p, _) = sample(t + dt);
        let (_, v_m, v_air_m, b_m, rho_m, _) = sample(t - dt);
        let rate = |p: [f64; 3], m: [f64; 3]| std::array::from_fn(|i| (p[i] - m[i]) / (2.0 * dt));
        c.r_gcrs_km.push(r);
        c.v_gcrs_km_s.push(v);
        c.a_gcrs_km_s2.push(rate(v_p, v_m));
        c.v_air_gcrs_km_s.push(v_air);
        c.v_air_rate_gcrs_km_s2.push(rate(v_air_p, v_air_m));
        c.b_gcrs_nT.push(b);
        c.b_rate_gcrs_nT_s.push(rate(b_p, b_m));
        c.density_kg_m3.push(rho);
        c.density_rate_kg_m3_s.push((rho_p - rho_m) / (2.0 * dt));
        c.illuminated_fraction.push(lit);
    }
    EnvironmentGrid::new(grid, c).unwrap()
}

/// A circular 745 km orbit at 69.8 deg with the Sun in its plane (an eclipse every orbit), a
/// centred dipole field (30 000 nT at the equator's surface), a density varying by 30 % along
/// the orbit and a cylindrical shadow with a 60 km linear penumbra.
pub fn orbit_environment(t_end_s: f64) -> EnvironmentGrid {
    let radius_km = EARTH_RADIUS_KM + 745.0;
    let n_rad_s = (MU_KM3_S2 / radius_km.powi(3)).sqrt();
    let inclination = 69.8_f64.to_radians();
    grid_from(t_end_s, 10.0, move |t| {
        let u = n_rad_s * t;
        let r = Vector3::new(
            u.cos(),
            u.sin() * inclination.cos(),
            u.sin() * inclination.sin(),
        ) * radius_km;
        let v = Vector3::new(
            -u.sin(),
            u.cos() * inclination.cos(),
            u.cos() * inclination.sin(),
        ) * (radius_km * n_rad_s);
        let v_air = v - Vector3::new(0.0, 0.0, EARTH_RATE_RAD_S).cross(&r);
        let r_hat = r / radius_km;
        let m_hat = Vector3::new(0.0, 0.0, -1.0);
        let b = (r_hat * (3.0 * m_hat.dot(&r_hat)) - m_hat)
            * (30_000.0 * (EARTH_RADIUS_KM / radius_km).powi(3));
        let rho = 1e-13 * (1.0 + 0.3 * u.sin());
        let sun = Vector3::x();
        let along = r.dot(&sun);
        let off_axis_km = (r - sun * along).norm();
        let lit = if along > 0.0 {
            1.0
        } else {
            ((off_axis_km - EARTH_RADIUS_KM) / 60.0 + 0.5).clamp(0.0, 1.0)
        };
        (r.into(), v.into(), v_air.into(), b.into(), rho, lit)
    })
}

pub fn times(t_end_s: f64, step_s: f64) -> Vec<f64> {
    let n = (t_end_s / step_s + 1e-9).floor() as usize;
    (0..=n).map(|k| step_s * k as f64).collect()
}

pub fn run(
    env: &EnvironmentGrid,
    p: &TruthParameters,
    q0: &Quaternion,
    omega0: Vector3<f64>,
    out: &[f64],
) -> TruthTrajectory {
    propagate(env, p, 0.0, q0, &omega0, out, &Dop853Options::default()).unwrap()
}
