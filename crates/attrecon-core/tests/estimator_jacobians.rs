//! The estimator's analytic Jacobians against central finite differences taken with the
//! filter's own `⊕`: the three measurement models at random states (the magnetometer's with
//! the field-model error columns), the transition matrix of the whole error state (dynamic
//! block, calibration, field-model decay) over 1 s and 10 s of a spinning body with every
//! filter torque on (and a coil switch inside the 10 s), the state layout's `⊕`/`⊖` round trip, and the first-order
//! reset Jacobian.

#![allow(non_snake_case)]

mod common;
#[path = "estimator_scenario.rs"]
mod scenario;

use attrecon_core::estimator::dynamics::PropagationStats;
use attrecon_core::estimator::measurements::{
    horizon_model, line_of_sight_angle_model, magnetometer_model, sighting_model, sun_sensor_model,
    HorizonGeometry,
};
use attrecon_core::estimator::state::*;
use attrecon_core::estimator::{error_state_transition, FieldErrorModel, FilterDynamics};
use attrecon_core::integrator::Dop853Options;
use attrecon_core::nalgebra::{DMatrix, Matrix3, Vector3, Vector6};
use attrecon_core::quaternion::skew;
use attrecon_core::Quaternion;
use common::SplitMix64;

/// Required agreement of an analytic Jacobian with central differences, relative to the
/// largest scaled element of its row (measurements) or column (transition matrix).
const JACOBIAN_REL_TOL: f64 = 1e-6;

/// The same for a transition matrix over 10 s: its Runge-Kutta substeps of 1 s each leave
/// about `(|ω| h)⁵ / 120` = 3e-7 of it per second at the test's 0.13 rad/s, 3e-6 over the
/// span; the linearization the filter makes anyway neglects terms of the attitude error's
/// order (1e-3 rad), a thousand times more.
const TRANSITION_10_S_REL_TOL: f64 = 5e-6;

/// Typical size of each error state, used to scale finite-difference steps and to compare
/// Jacobian elements of different units on one footing.
fn error_scales() -> ErrorVector {
    let mut s = ErrorVector::zeros();
    let groups: [(usize, usize, f64); 11] = [
        (DX_OMEGA, 3, 1e-3),
        (DX_THETA, 3, 1e-2),
        (DX_N_D, 3, 1e-6),
        (DX_K_E, 1, 1e4),
        (DX_D_INERTIA, 6, 1e-2),
        (DX_THETA_MAG, 3, 1e-2),
        (DX_B_MAG, 3, 1e2),
        (DX_THETA_SUN, 3, 1e-2),
        (DX_THETA_HOR, 3, 1e-2),
        (DX_B_ERR, 3, 5e1),
        (DX_CO2_HEIGHT, 2, 3.0),
    ];
    for (first, len, scale) in groups {
        for i in first..first + len {
            s[i] = scale;
        }
    }
    s
}

/// Finite-difference step, as a fraction of each element's typical size: truncation error
/// ~(1e-4)^2 = 1e-8 relative of the second derivative, rounding ~1e-16/1e-6 for angles.
const FD_STEP_FRACTION: f64 = 1e-4;

fn small_rotation(rng: &mut SplitMix64, angle_rad: f64) -> Quaternion {
    Quaternion::from_rotation_vector(&(rng.vector3().normalize() * angle_rad))
}

fn random_state(rng: &mut SplitMix64) -> ReferenceState {
    ReferenceState {
        omega_body_rad_s: rng.vector3() * 0.01 + Vector3::new(0.0, 0.0, scenario::SPIN_RAD_S),
        q_body_gcrs: rng.unit_quaternion(),
        n_d_body_N_m: rng.vector3() * 1e-7,
        k_e_N_m_s_T2: 2e4 * (1.0 + 0.5 * rng.normal()),
        d_inertia_body_kg_m2: Vector6::from_fn(|_, _| 0.05 * rng.normal()),
        q_mag: small_rotation(rng, 0.02),
        b_mag_nT: rng.vector3() * 100.0,
        q_sun: small_rotation(rng, 0.02),
        q_hor: small_rotation(rng, 0.02),
        b_err_gcrs_nT: rng.vector3() * 50.0,
        co2_height_bias_km: 3.0 * rng.normal(),
        co2_height_latitude_km: 3.0 * rng.normal(),
    }
}

/// Central differences of `f` (P outputs) along each error state, with `x ⊕ ±h e_j`.
fn finite_differences<F: Fn(&ReferenceState) -> Vec<f64>>(
    x: &ReferenceState,
    f: F,
) -> DMatrix<f64> {
    let scales = error_scales();
    let p = f(x).len();
    let mut jac = DMatrix::zeros(p, ERROR_LEN);
    for j in 0..ERROR_LEN {
        let h = FD_STEP_FRACTION * scales[j];
        let mut dx = ErrorVector::zeros();
        dx[j] = h;
        let plus = f(&x.plus(&dx));
        let minus = f(&x.plus(&(-dx)));
        for i in 0..p {
            jac[(i, j)] = (plus[i] - minus[i]) / (2.0 * h);
        }
    }
    jac
}

/// Worst row of `|analytic - fd| s` relative to the row's largest `|analytic| s`.
fn row_relative_error(analytic: &DMatrix<f64>, fd: &DMatrix<f64>) -> f64 {
    let scales = error_scales();
    let mut worst: f64 = 0.0;
    for i in 0..analytic.nrows() {
        let row_scale = (0..ERROR_LEN)
            .map(|j| (analytic[(i, j)] * scales[j]).abs())
            .fold(0.0, f64::max);
        for j in 0..ERROR_LEN {
            let diff = ((analytic[(i, j)] - fd[(i, j)]) * scales[j]).abs();
            worst = worst.max(diff / row_scale);
        }
    }
    worst
}

fn to_dmatrix<const R: usize, const C: usize>(
    m: &attrecon_core::nalgebra::SMatrix<f64, R, C>,
) -> DMatrix<f64> {
    DMatrix::from_fn(R, C, |i, j| m[(i, j)])
}

#[test]
fn plus_and_minus_are_inverse() {
    let mut rng = SplitMix64::new(11);
    for _ in 0..50 {
        let x = random_state(&mut rng);
        let dx = ErrorVector::from_fn(|i, _| rng.normal() * error_scales()[i]);
        let back = x.plus(&dx).minus(&x);
        assert!((back - dx).amax() < 1e-12 * dx.amax(), "{back} vs {dx}");
        let round = ReferenceState::from_array("x", &x.to_array()).unwrap();
        assert!(round.minus(&x).amax() < 1e-15);
    }
}

/// The rate error is the one a rotation of the body frame leaves alone: relabel the body by a
/// rotation `C` (`q ← C ⊗ q`, `ω ← A(C) ω`, the spacecraft itself unchanged) and the error
/// against the original is `C`'s rotation vector in the attitude and nothing in the rate,
/// wherever the state sits. (A body-axes difference `A(C) ω − ω` would be `ω × θ`, 2e-4 rad/s
/// here.)
#[test]
fn a_rotation_of_the_body_frame_leaves_no_rate_error() {
    let mut rng = SplitMix64::new(12);
    for _ in 0..50 {
        let x = random_state(&mut rng);
        let theta = rng.vector3() * 1e-3;
        let c = Quaternion::from_rotation_vector(&theta);
        let relabeled = ReferenceState {
            q_body_gcrs: c.multiply(&x.q_body_gcrs),
            omega_body_rad_s: c.rotate(&x.omega_body_rad_s),
            ..x
        };
        let dx = relabeled.minus(&x);
        assert!((dx.fixed_rows::<3>(DX_THETA) - theta).amax() < 1e-15);
        // Rounding only: a rotation and its inverse cost a few ulps of the rate each.
        let rounding = 1e-14 * x.omega_body_rad_s.norm();
        assert!(dx.fixed_rows::<3>(DX_OMEGA).amax() < rounding, "{dx}");
    }
}

#[test]
fn sun_sensor_jacobian_matches_finite_differences() {
    let mut rng = SplitMix64::new(21);
    let q_nominal = rng.unit_quaternion();
    let mut worst: f64 = 0.0;
    for _ in 0..40 {
        let x = random_state(&mut rng);
        // A Sun inside a 30 deg cone about the boresight, expressed in GCRS.
        let a_sensor_gcrs = x.q_sun.multiply(&q_nominal).multiply(&x.q_body_gcrs);
        let s_sensor = (Vector3::z() + rng.vector3() * 0.25).normalize();
        let sun = a_sensor_gcrs.conjugate().rotate(&s_sensor);
        let analytic = sun_sensor_model(&x, &sun, &q_nominal).unwrap();
        let fd = finite_differences(&x, |x| {
            sun_sensor_model(x, &sun, &q_nominal)
                .unwrap()
                .value
                .as_slice()
                .to_vec()
        });
        let value = analytic.value;
        assert!((value[0] - s_sensor.x.atan2(s_sensor.z)).abs() < 1e-14);
        assert!((value[1] - s_sensor.y.atan2(s_sensor.z)).abs() < 1e-14);
        worst = worst.max(row_relative_error(&to_dmatrix(&analytic.jacobian), &fd));
    }
    println!("sun sensor Jacobian: worst relative difference {worst:.2e}");
    assert!(worst < JACOBIAN_REL_TOL, "{worst:e}");
}

#[test]
fn sighting_jacobian_matches_finite_differences_and_is_on_the_attitude_alone() {
    let mut rng = SplitMix64::new(22);
    let q_frame_body = rng.unit_quaternion();
    let mut worst: f64 = 0.0;
    for _ in 0..40 {
        let x = random_state(&mut rng);
        // A source inside a 15 deg cone about the boresight, expressed in GCRS.
        let a_frame_gcrs = q_frame_body.multiply(&x.q_body_gcrs);
        let s_frame = (Vector3::z() + rng.vector3() * 0.12).normalize();
        let source = a_frame_gcrs.conjugate().rotate(&s_frame);
        let analytic = sighting_model(&x, &source, &q_frame_body).unwrap();
        let fd = finite_differences(&x, |x| {
            sighting_model(x, &source, &q_frame_body)
                .unwrap()
                .value
                .as_slice()
                .to_vec()
        });
        let value = analytic.value;
        assert!((value[0] - s_frame.x.atan2(s_frame.z)).abs() < 1e-14);
        assert!((value[1] - s_frame.y.atan2(s_frame.z)).abs() < 1e-14);
        // The mounting is known: every column but the attitude's is zero, exactly.
        for column in 0..analytic.jacobian.ncols() {
            if !(DX_THETA..DX_THETA + 3).contains(&column) {
                assert_eq!(
                    analytic.jacobian.column(column).amax(),
                    0.0,
                    "column {column}"
                );
            }
        }
        worst = worst.max(row_relative_error(&to_dmatrix(&analytic.jacobian), &fd));
    }
    println!("sighting Jacobian: worst relative difference {worst:.2e}");
    assert!(worst < JACOBIAN_REL_TOL, "{worst:e}");
    // A source behind the frame has no angles.
    let x = random_state(&mut rng);
    let behind = q_frame_body
        .multiply(&x.q_body_gcrs)
        .conjugate()
        .rotate(&-Vector3::z());
    assert!(sighting_model(&x, &behind, &q_frame_body).is_err());
}

#[test]
fn line_of_sight_angle_jacobian_matches_finite_differences() {
    let mut rng = SplitMix64::new(23);
    let q_nominal = rng.unit_quaternion();
    let mut worst: f64 = 0.0;
    for k in 0..40 {
        let x = random_state(&mut rng);
        // A target from 0.5 to 60 deg off the line of sight, expressed in GCRS.
        let a_sensor_gcrs = x.q_hor.multiply(&q_nominal).multiply(&x.q_body_gcrs);
        let off_rad = (0.5 + 59.5 * k as f64 / 39.0).to_radians();
        let across = Vector3::new(rng.normal(), rng.normal(), 0.0).normalize();
        let t_sensor = Vector3::z() * off_rad.cos() + across * off_rad.sin();
        let target = a_sensor_gcrs.conjugate().rotate(&t_sensor);
        let analytic = line_of_sight_angle_model(&x, &target, &q_nominal);
        assert!(
            (analytic.value[0] - off_rad).abs() < 1e-12,
            "{}",
            analytic.value[0]
        );
        let fd = finite_differences(&x, |x| {
            vec![line_of_sight_angle_model(x, &target, &q_nominal).value[0]]
        });
        worst = worst.max(row_relative_error(&to_dmatrix(&analytic.jacobian), &fd));
    }
    println!("line of sight angle Jacobian: worst relative difference {worst:.2e}");
    assert!(worst < JACOBIAN_REL_TOL, "{worst:e}");
}

#[test]
fn magnetometer_jacobian_matches_finite_differences() {
    let mut rng = SplitMix64::new(22);
    let q_nominal = rng.unit_quaternion();
    let mut worst: f64 = 0.0;
    for _ in 0..40 {
        let x = random_state(&mut rng);
        let b = rng.vector3() * 25_000.0;
        let analytic = magnetometer_model(&x, &b, &q_nominal);
        let expected = x
            .q_mag
            .multiply(&q_nominal)
            .multiply(&x.q_body_gcrs)
            .rotate(&(b + x.b_err_gcrs_nT))
            + x.b_mag_nT;
        assert!((analytic.value - expected).amax() < 1e-9);
        // The field-model error enters as field: its columns are the field's own rotation.
        let rotation = x
            .q_mag
            .multiply(&q_nominal)
            .multiply(&x.q_body_gcrs)
            .to_dcm();
        let columns = analytic.jacobian.fixed_view::<3, 3>(0, DX_B_ERR);
        assert!((columns - rotation).amax() < 1e-12);
        let fd = finite_differences(&x, |x| {
            magnetometer_model(x, &b, &q_nominal)
                .value
                .as_slice()
                .to_vec()
        });
        worst = worst.max(row_relative_error(&to_dmatrix(&analytic.jacobian), &fd));
    }
    println!("magnetometer Jacobian: worst relative difference {worst:.2e}");
    assert!(worst < JACOBIAN_REL_TOL, "{worst:e}");
}

fn random_rotation_matrix(rng: &mut SplitMix64) -> Matrix3<f64> {
    rng.unit_quaternion().to_dcm()
}

#[test]
fn horizon_jacobian_and_rates_match_finite_differences() {
    let mut rng = SplitMix64::new(23);
    let q_nominal = scenario::mounting_from_line_of_sight(&Vector3::x());
    let (mut worst, mut worst_rate, mut worst_height): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let mut tested = 0;
    while tested < 40 {
        let x = random_state(&mut rng);
        let m = random_rotation_matrix(&mut rng);
        let r_itrs = rng.vector3().normalize() * (6378.0 + 740.0 + 20.0 * rng.normal());
        let v_gcrs = rng.vector3().normalize() * 7.5;
        let geometry = HorizonGeometry {
            r_itrs_km: r_itrs,
            gcrs_to_itrs: m,
            v_gcrs_km_s: v_gcrs,
        };
        let h_km = 40.0;
        let Ok(analytic) = horizon_model(&x, &geometry, &q_nominal, h_km) else {
            continue;
        };
        tested += 1;
        let fd = finite_differences(&x, |x| {
            vec![horizon_model(x, &geometry, &q_nominal, h_km).unwrap().g_rad]
        });
        worst = worst.max(row_relative_error(&to_dmatrix(&analytic.jacobian), &fd));

        // dg/dt: move along the motion for ±dt with the attitude turning at ω (A(t) =
        // A(δq(-ω dt)) A(0), i.e. an error of ω dt) and the spacecraft moving at v; the Earth
        // does not turn (its rotation leaves g unchanged).
        let dt = 1e-4;
        let g_after = |sign: f64| {
            let mut dx = ErrorVector::zeros();
            let turn = x.omega_body_rad_s * (sign * dt);
            // A(t) = exp(-[ω t x]) A(0): the multiplicative error δθ = ω t.
            dx.fixed_rows_mut::<3>(DX_THETA).copy_from(&turn);
            let moved = HorizonGeometry {
                r_itrs_km: r_itrs + m * v_gcrs * (sign * dt),
                ..geometry
            };
            horizon_model(&x.plus(&dx), &moved, &q_nominal, h_km)
                .unwrap()
                .g_rad
        };
        let rate_fd = (g_after(1.0) - g_after(-1.0)) / (2.0 * dt);
        worst_rate = worst_rate.max((rate_fd - analytic.g_rate_rad_s).abs() / rate_fd.abs());
        let dh = 1e-3;
        let height_fd = (horizon_model(&x, &geometry, &q_nominal, h_km + dh)
            .unwrap()
            .g_rad
            - horizon_model(&x, &geometry, &q_nominal, h_km - dh)
                .unwrap()
                .g_rad)
            / (2.0 * dh);
        worst_height =
            worst_height.max((height_fd - analytic.dg_dh_rad_per_km).abs() / height_fd.abs());
    }
    println!(
        "horizon Jacobian: worst relative difference {worst:.2e}; dg/dt {worst_rate:.2e}; \
         dg/dh {worst_height:.2e}"
    );
    assert!(worst < JACOBIAN_REL_TOL, "{worst:e}");
    assert!(worst_rate < JACOBIAN_REL_TOL, "{worst_rate:e}");
    assert!(worst_height < JACOBIAN_REL_TOL, "{worst_height:e}");
}

#[test]
fn horizon_function_is_zero_on_the_tangent_ray() {
    // A line of sight grazing the inflated ellipsoid: g = 0 to rounding.
    let h = 40.0;
    let (a_h, c_h) = (6378.137 + h, 6356.752314245 + h);
    let r = Vector3::new(7100.0, 300.0, 1500.0);
    // In the scaled space the unit sphere: a tangent direction from r' is normal to the
    // tangent point p' with |p'| = 1.
    let r_scaled = Vector3::new(r.x / a_h, r.y / a_h, r.z / c_h);
    let rho = r_scaled.norm();
    let normal = r_scaled.cross(&Vector3::new(0.1, 1.0, 0.3)).normalize();
    let cos_a: f64 = 1.0 / rho;
    let sin_a = (1.0 - cos_a * cos_a).sqrt();
    let p = (r_scaled / rho) * cos_a + r_scaled.cross(&normal).normalize() * sin_a;
    let u_scaled = (p - r_scaled).normalize();
    let u_itrs = Vector3::new(u_scaled.x, u_scaled.y, u_scaled.z * c_h / a_h).normalize();
    // Body attitude that points the sensor's +z (body x) along u_itrs with M = I.
    let q_nominal = scenario::mounting_from_line_of_sight(&Vector3::x());
    let helper = u_itrs.cross(&Vector3::new(0.3, -0.2, 1.0)).normalize();
    let rows = Matrix3::from_rows(&[
        u_itrs.transpose(),
        helper.transpose(),
        u_itrs.cross(&helper).transpose(),
    ]);
    let x = ReferenceState::new(Quaternion::from_dcm(&rows), Vector3::zeros());
    let geometry = HorizonGeometry {
        r_itrs_km: r,
        gcrs_to_itrs: Matrix3::identity(),
        v_gcrs_km_s: Vector3::zeros(),
    };
    let g = horizon_model(&x, &geometry, &q_nominal, h).unwrap().g_rad;
    assert!(g.abs() < 1e-12, "{g:e}");
}

/// The filter dynamics with a fixed step: each finite-difference run then takes the same steps,
/// so the difference quotient carries no step-size-control noise.
fn fixed_step(dynamics: &mut FilterDynamics<'_>) {
    dynamics.set_integrator_options(Dop853Options {
        rtol: 1e-3,
        atol: 1e-3,
        initial_step_s: Some(0.05),
        max_step_s: 0.05,
        ..Dop853Options::default()
    });
}

/// Correlation time of the field-model error in the transition tests (s): short enough
/// that the 10 s step decays it by a visible 2 %.
const FIELD_ERROR_TEST_CORRELATION_S: f64 = 500.0;

/// The whole error-state transition over one step, `blockdiag(Φ_d, I, φ I)` with the
/// field-model error on, against central differences of the propagation.
fn check_transition_matrix(t0_s: f64, dt_s: f64) -> f64 {
    let environment = scenario::environment(200.0);
    let coils = scenario::coils();
    let mut config = scenario::config();
    config.field_error_sigma_nT = 50.0;
    config.field_error_correlation_s = FIELD_ERROR_TEST_CORRELATION_S;
    let mut rng = SplitMix64::new(31 + dt_s as u64);
    let mut x = scenario::truth_start();
    x.omega_body_rad_s += rng.vector3() * 1e-3;
    x.b_err_gcrs_nT = Vector3::new(40.0, -25.0, 60.0);
    // A disturbance torque and an inertia error at the reference, so that the columns of
    // n_d and of the inertia meet each other (n_d acts through the nominal inertia, the
    // modelled torques through the estimated one).
    x.n_d_body_N_m = Vector3::new(3e-5, -2e-5, 1e-6);
    x.d_inertia_body_kg_m2 = Vector6::new(0.09, -0.1, 0.14, 0.001, -0.001, 0.001);
    let dynamics = FilterDynamics::new(&config, &environment, &coils).unwrap();
    let mut stats = PropagationStats::default();
    let mut hint = None;
    let (x_end, phi) = dynamics
        .propagate_with_transition(&x, t0_s, t0_s + dt_s, &mut hint, &mut stats)
        .unwrap();

    let mut fd_dynamics = FilterDynamics::new(&config, &environment, &coils).unwrap();
    fixed_step(&mut fd_dynamics);
    let reference_end = fd_dynamics
        .propagate(&x, t0_s, t0_s + dt_s, &mut stats)
        .unwrap();
    assert!(reference_end.minus(&x_end).amax() < 1e-9);
    // The reference's field error decays with the same factor.
    let phi_field = (-dt_s / FIELD_ERROR_TEST_CORRELATION_S).exp();
    assert!((x_end.b_err_gcrs_nT - x.b_err_gcrs_nT * phi_field).amax() < 1e-12);
    let phi_full = error_state_transition(&phi, dynamics.field_error(), dt_s);
    for i in DX_B_ERR..DX_B_ERR + 3 {
        assert!((phi_full[(i, i)] - phi_field).abs() < 1e-15);
    }
    let scales = error_scales();
    let mut worst: f64 = 0.0;
    for j in 0..ERROR_LEN {
        let h = FD_STEP_FRACTION * scales[j];
        let mut dx = ErrorVector::zeros();
        dx[j] = h;
        let end = |dx: &ErrorVector| {
            fd_dynamics
                .propagate(
                    &x.plus(dx),
                    t0_s,
                    t0_s + dt_s,
                    &mut PropagationStats::default(),
                )
                .unwrap()
                .minus(&reference_end)
        };
        let column = (end(&dx) - end(&(-dx))) / (2.0 * h);
        // Compare in scaled units: Φ~_ij = Φ_ij s_j / s_i.
        let column_scale = (0..ERROR_LEN)
            .map(|i| (phi_full[(i, j)] * scales[j] / scales[i]).abs())
            .fold(0.0, f64::max);
        for i in 0..ERROR_LEN {
            let diff = ((phi_full[(i, j)] - column[i]) * scales[j] / scales[i]).abs();
            worst = worst.max(diff / column_scale);
        }
    }
    worst
}

#[test]
fn transition_matrix_matches_finite_differences_over_1_s() {
    let worst = check_transition_matrix(12.3, 1.0);
    println!("transition matrix over 1 s: worst relative difference {worst:.2e}");
    assert!(worst < JACOBIAN_REL_TOL, "{worst:e}");
}

#[test]
fn transition_matrix_matches_finite_differences_over_10_s_across_a_coil_switch() {
    // The schedule switches at 30.5 s, inside this step.
    let worst = check_transition_matrix(25.0, 10.0);
    println!(
        "transition matrix over 10 s with a coil switch: worst relative difference {worst:.2e}"
    );
    assert!(worst < TRANSITION_10_S_REL_TOL, "{worst:e}");
}

/// The whole transition matrix from a dynamic block: that block copied, the field-model
/// error's decay `exp(-dt/τ)` on its three axes (1 when it is off), the identity on the
/// calibration block and zeros between the blocks.
#[test]
fn error_state_transition_has_the_dynamic_block_the_field_decay_and_the_identity() {
    // Distinct entries, none 0 or 1, so that a misplaced or missing copy shows.
    let dynamic = DynamicTransition::from_fn(|i, j| 2.0 + (i * DYNAMIC_LEN + j) as f64);
    let dt_s = 10.0;
    let on = FieldErrorModel {
        sigma_nT: 50.0,
        correlation_s: FIELD_ERROR_TEST_CORRELATION_S,
    };
    let off = FieldErrorModel {
        sigma_nT: 0.0,
        ..on
    };
    let decay_on = (-dt_s / FIELD_ERROR_TEST_CORRELATION_S).exp();
    let calibration = DX_B_ERR + FIELD_ERROR_LEN;
    let calibration_len = ERROR_LEN - calibration;
    for (field, decay) in [(on, decay_on), (off, 1.0)] {
        let phi = error_state_transition(&dynamic, &field, dt_s);
        assert_eq!(phi.fixed_view::<DYNAMIC_LEN, DYNAMIC_LEN>(0, 0), dynamic);
        assert_eq!(
            phi.fixed_view::<FIELD_ERROR_LEN, FIELD_ERROR_LEN>(DX_B_ERR, DX_B_ERR),
            Matrix3::identity() * decay
        );
        assert_eq!(
            phi.view(
                (calibration, calibration),
                (calibration_len, calibration_len)
            ),
            DMatrix::<f64>::identity(calibration_len, calibration_len)
        );
        let block = |i: usize| match i {
            i if i < DYNAMIC_LEN => 0,
            i if i < calibration => 1,
            _ => 2,
        };
        for i in 0..ERROR_LEN {
            for j in (0..ERROR_LEN).filter(|&j| block(j) != block(i)) {
                assert_eq!(phi[(i, j)], 0.0, "({i}, {j}) lies between the blocks");
            }
        }
    }
}

#[test]
fn reset_jacobian_is_first_order_exact() {
    // δθ' = rotvec(δq(θ̂ + e) ⊗ δq(θ̂)^-1) against (I - ½[θ̂ x]) e: the remainder is second
    // order in θ̂ and e together.
    let mut rng = SplitMix64::new(41);
    for _ in 0..20 {
        let theta_hat = rng.vector3() * 1e-2;
        let e = rng.vector3() * 1e-3;
        let exact = Quaternion::from_rotation_vector(&(theta_hat + e))
            .multiply(&Quaternion::from_rotation_vector(&theta_hat).conjugate())
            .rotation_vector();
        let first_order = (Matrix3::identity() - skew(&theta_hat) * 0.5) * e;
        let naive = e;
        let remainder = (exact - first_order).norm();
        // What is left is second order (terms in |θ̂|^2 |e| and |θ̂| |e|^2); the naive
        // δθ' = e misses the first-order |θ̂| |e| / 2.
        let second_order = (theta_hat.norm() + e.norm()) * theta_hat.norm() * e.norm();
        assert!(
            remainder < second_order,
            "{remainder:e} vs {second_order:e}"
        );
        assert!((exact - naive).norm() > 10.0 * remainder);
    }
}

/// The dense-output propagation (the attitude at any time) against one propagation per time,
/// across a coil switch (30.5 s) and at times on the start and on the switch: the same
/// states to the integrator's tolerance, far below any attitude knowledge.
#[test]
fn propagation_to_many_times_matches_one_propagation_each() {
    // 1e-11 relative tolerance of the reference's integration, over a few dozen steps.
    const AGREEMENT: f64 = 1e-9;
    let environment = scenario::environment(200.0);
    let coils = scenario::coils();
    let config = scenario::config();
    let dynamics = FilterDynamics::new(&config, &environment, &coils).unwrap();
    let mut x = scenario::truth_start();
    x.n_d_body_N_m = Vector3::new(3e-5, -2e-5, 1e-6);
    x.b_err_gcrs_nT = Vector3::new(40.0, -25.0, 60.0);
    let t0_s = 25.0;
    let times: Vec<f64> = [25.0, 25.0, 25.01, 26.3, 30.5, 30.5001, 33.7, 40.0]
        .into_iter()
        .chain((0..50).map(|k| 40.0 + 0.1 * k as f64))
        .collect();
    let mut stats = PropagationStats::default();
    let dense = dynamics
        .propagate_to_times(&x, t0_s, &times, &mut stats)
        .unwrap();
    assert_eq!(dense.len(), times.len());
    for (state, &t) in dense.iter().zip(&times) {
        let one = dynamics.propagate(&x, t0_s, t, &mut stats).unwrap();
        let difference = state.minus(&one).amax();
        assert!(difference < AGREEMENT, "at {t} s: {difference:e}");
    }
    assert!(dynamics
        .propagate_to_times(&x, t0_s, &[26.0, 25.5], &mut stats)
        .is_err());
}
