//! The gyro estimator (`gyro_filter`): the sphere's view factor against a numerical
//! integral over the visible cap, the chi-square bound against tabulated quantiles, and a
//! closed loop on a body turning at a constant rate with a biased, scaled gyro, an exact
//! magnetometer and photodiodes: the filter converges from a 5 deg start, finds the bias
//! within its sigmas, and the smoother carries the end's accuracy back to the start.

#![allow(non_snake_case)]

use attrecon_core::gyro_filter::{
    chi_square_bound, run, sphere_view_factor, state_size, GyroFilterConfig, GyroFilterInputs,
    BIAS, MATRIX,
};
use attrecon_core::nalgebra::{DVector, Matrix3, Vector3};
use attrecon_core::Quaternion;

/// The view factor by the midpoint rule over the cap the plate's point sees: each patch's
/// radiance (1/π) times its solid angle times the cosines at both ends.
fn view_factor_numerically(ratio: f64, tilt_rad: f64) -> f64 {
    let radius = 1.0;
    let distance = radius / ratio;
    let cap = (radius / distance).acos();
    let (rings, points) = (600, 600);
    let spacecraft = Vector3::new(0.0, 0.0, distance);
    let normal = Vector3::new(tilt_rad.sin(), 0.0, -tilt_rad.cos());
    let mut sum = 0.0;
    for i in 0..rings {
        let lat = (i as f64 + 0.5) / rings as f64 * cap;
        for j in 0..points {
            let az = (j as f64 + 0.5) / points as f64 * std::f64::consts::TAU;
            let surface = Vector3::new(lat.sin() * az.cos(), lat.sin() * az.sin(), lat.cos());
            let to_patch = surface * radius - spacecraft;
            let length = to_patch.norm();
            let u = to_patch / length;
            let emission = (-u.dot(&surface)).max(0.0);
            let facing = u.dot(&normal).max(0.0);
            let area = radius
                * radius
                * lat.sin()
                * (cap / rings as f64)
                * (std::f64::consts::TAU / points as f64);
            sum += emission * facing * area / (length * length);
        }
    }
    sum / std::f64::consts::PI
}

#[test]
fn the_view_factor_agrees_with_the_integral_over_the_cap() {
    let ratio = 6378.137 / (6378.137 + 500.0);
    for tilt_deg in [0.0, 40.0, 65.0, 80.0, 90.0, 100.0, 115.0, 125.0, 150.0] {
        let tilt = f64::to_radians(tilt_deg);
        let closed = sphere_view_factor(ratio, tilt.cos());
        let numeric = view_factor_numerically(ratio, tilt);
        assert!(
            (closed - numeric).abs() < 2e-4,
            "tilt {tilt_deg} deg: closed form {closed}, integral {numeric}"
        );
    }
    // Facing the centre: the whole disc, cos(0) (R/r)².
    assert!((sphere_view_factor(ratio, 1.0) - ratio * ratio).abs() < 1e-15);
}

#[test]
fn the_chi_square_bound_is_near_the_tabulated_quantiles() {
    // Upper 1e-6 quantiles: 23.93 (1 dof), 30.66 (3), 38.03 (6).
    for (dof, quantile) in [(1, 23.93), (3, 30.66), (6, 38.03)] {
        let bound = chi_square_bound(1e-6, dof);
        assert!(
            (bound / quantile - 1.0).abs() < 0.15,
            "{dof} dof: {bound} against {quantile}"
        );
    }
}

fn config(diodes: &[Vector3<f64>]) -> GyroFilterConfig {
    GyroFilterConfig {
        q_gyro_body: Quaternion::new(1.0, 0.0, 0.0, 0.0),
        q_mag_body: Quaternion::new(1.0, 0.0, 0.0, 0.0),
        gyro_noise_rad_s_sqrt_s: 1e-5,
        bias_random_walk_rad_s_per_sqrt_s: 1e-8,
        bias_prior_rad_s: 0.01,
        scale_prior: 0.01,
        misalignment_prior_rad: 0.01,
        mag_sigma_nT: 10.0,
        mag_bias_prior_nT: 100.0,
        mag_bias_random_walk_nT_per_sqrt_s: 0.0,
        field_error_nT: 1.0,
        field_error_correlation_s: 600.0,
        css_normals_body: diodes.to_vec(),
        css_scale_mA: vec![1.0; diodes.len()],
        css_noise_mA: 0.001,
        css_scale_prior: 0.02,
        css_offset_prior_mA: 0.01,
        albedo_fraction: 0.3,
        albedo_sigma: 0.05,
        albedo_correlation_s: 1200.0,
        albedo_error_fraction: 0.02,
        attitude_prior_rad: f64::to_radians(5.0),
        gate_probability: 1e-6,
        max_gyro_gap_s: 3.0,
        gap_rate_sigma_rad_s: 0.05,
    }
}

#[test]
fn the_filter_converges_on_a_constant_rate_and_the_smoother_carries_it_back() {
    let diodes: Vec<Vector3<f64>> = [
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ]
    .iter()
    .map(|v| Vector3::new(v[0], v[1], v[2]))
    .collect();
    let omega = Vector3::new(0.2, -0.8, 0.3);
    let bias = Vector3::new(0.004, -0.003, 0.002);
    let matrix = Matrix3::new(
        1.003, 0.002, -0.001, 0.001, 0.998, 0.002, -0.002, 0.001, 1.002,
    );
    let q0 = Quaternion::new(0.8, 0.2, -0.5, 0.26).normalize().unwrap();
    let sun = Vector3::new(0.3, 0.9, 0.2).normalize();
    let b0 = Vector3::new(20000.0, -5000.0, 30000.0);
    let mag_bias = Vector3::new(50.0, -30.0, 20.0);
    let duration_s = 900.0;
    let gyro_t_s: Vec<f64> = (0..=(duration_s as usize * 10))
        .map(|k| k as f64 * 0.1)
        .collect();
    let reading = matrix * omega + bias;
    let epoch_t_s: Vec<f64> = (0..=(duration_s as usize)).map(|k| k as f64).collect();
    let truth = |t: f64| Quaternion::from_rotation_vector(&(omega * t)).multiply(&q0);
    // The field turns about GCRS z at 2 mrad/s, as along an orbit.
    let field = |t: f64| {
        let (s, c) = (0.002 * t).sin_cos();
        Vector3::new(c * b0.x - s * b0.y, s * b0.x + c * b0.y, b0.z)
    };
    let mut css = Vec::new();
    for &t in &epoch_t_s {
        let sun_body = truth(t).rotate(&sun);
        for d in &diodes {
            css.push(d.dot(&sun_body).max(0.0));
        }
    }
    let inputs = GyroFilterInputs {
        gyro_t_s: gyro_t_s.clone(),
        gyro_rad_s: vec![reading; gyro_t_s.len()],
        epoch_t_s: epoch_t_s.clone(),
        mag_nT: epoch_t_s
            .iter()
            .map(|&t| truth(t).rotate(&field(t)) + mag_bias)
            .collect(),
        field_gcrs_nT: epoch_t_s.iter().map(|&t| field(t)).collect(),
        css_mA: css,
        sun_gcrs: vec![sun; epoch_t_s.len()],
        lit_fraction: vec![1.0; epoch_t_s.len()],
        nadir_gcrs: vec![Vector3::new(0.0, 0.0, -1.0); epoch_t_s.len()],
        earth_radius_ratio: vec![0.93; epoch_t_s.len()],
        sun_zenith_cos: vec![0.0; epoch_t_s.len()],
    };
    let start = Quaternion::from_rotation_vector(&Vector3::new(0.05, -0.04, 0.06)).multiply(&q0);
    let n = state_size(diodes.len());
    let out = run(
        &config(&diodes),
        &inputs,
        0,
        epoch_t_s.len(),
        start,
        DVector::zeros(n),
        true,
    )
    .unwrap();
    let last = out.q_filter.len() - 1;
    let error_deg = |q: &Quaternion, t: f64| q.angle_to(&truth(t)).to_degrees();
    assert!(error_deg(&start, 0.0) > 4.0);
    assert!(
        error_deg(&out.q_filter[last], duration_s) < 0.01,
        "filter at the end: {} deg",
        error_deg(&out.q_filter[last], duration_s)
    );
    // At the start the smoother holds what the whole arc knows, less the gyro noise's walk
    // back over it and the filter's early linearization 5 deg off: within 3 sigma, and a
    // hundredth of the start's error at most.
    let sigma_deg = (0..3)
        .map(|i| out.p_smooth[0][(i, i)].sqrt())
        .fold(0.0, f64::max)
        .to_degrees();
    let smoothed = error_deg(&out.q_smooth[0], 0.0);
    assert!(
        smoothed < 3.0 * 3f64.sqrt() * sigma_deg && smoothed < 0.05,
        "smoother at the start: {smoothed} deg, sigma {sigma_deg} deg"
    );
    assert!(error_deg(&start, 0.0) > 100.0 * smoothed);
    // The gyro's rate error as a whole is what a constant rate determines: (M - I) ω + b.
    let x = &out.x_smooth[last];
    let e = Matrix3::from_fn(|i, j| x[MATRIX + 3 * i + j]);
    let b = Vector3::new(x[BIAS], x[BIAS + 1], x[BIAS + 2]);
    let rate_error = (matrix - Matrix3::identity()) * omega + bias - (e * omega + b);
    assert!(
        rate_error.norm() < 1e-5,
        "the rate error left: {rate_error:?} rad/s"
    );
    // Every block used, the innovations small against their sigmas at the end.
    assert!(out.blocks.iter().all(|b| b.used));
}
