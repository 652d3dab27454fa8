//! The truth attitude dynamics: free rigid body invariants over a day, the axisymmetric
//! body's closed-form nutation, eddy-current spin decay against its averaged rate, each
//! reported torque against its formula, coil switches and refused input. The one-day run at
//! 1 Hz with every torque is a benchmark (`benches/day.rs`).

#![allow(non_snake_case)]

mod common;
#[path = "truth_scenario.rs"]
mod scenario;

use attrecon_core::integrator::Dop853Options;
use attrecon_core::interp::EnvironmentGrid;
use attrecon_core::nalgebra::{Matrix3, Vector3};
use attrecon_core::truth::{
    angular_momentum_gcrs, propagate, rotational_energy_J, CoilSegment, TorqueSelection,
    TruthError, TruthParameters,
};
use attrecon_core::Quaternion;
use common::SplitMix64;
use scenario::{
    grid_from, nominal_inertia, orbit_environment, params, run, times, DAY_S, SPIN_RAD_S,
};
use std::f64::consts::TAU;

/// A fixed field and position: enough for the free body and the constant-field decay.
fn constant_environment(t_end_s: f64, b_gcrs_nT: [f64; 3]) -> EnvironmentGrid {
    grid_from(t_end_s, 600.0, |_| {
        (
            [7000.0, 0.0, 0.0],
            [0.0, 7.5, 0.0],
            [0.0, 7.0, 0.0],
            b_gcrs_nT,
            1e-13,
            1.0,
        )
    })
}

#[test]
fn free_body_with_products_of_inertia_conserves_momentum_and_energy_for_a_day() {
    let inertia = nominal_inertia();
    let env = constant_environment(DAY_S, [20_000.0, 0.0, 0.0]);
    let p = params(inertia, TorqueSelection::NONE);
    let q0 = SplitMix64::new(11).unit_quaternion();
    // A visible tumble on top of the spin (nutation of several degrees).
    let omega0 = Vector3::new(0.01, -0.006, SPIN_RAD_S);
    let out = times(DAY_S, 1.0);
    let traj = run(&env, &p, &q0, omega0, &out);
    assert_eq!(traj.q_body_gcrs.len(), out.len());

    let h0 = angular_momentum_gcrs(&q0, &omega0, &inertia);
    let e0 = rotational_energy_J(&omega0, &inertia);
    let (mut worst_h, mut worst_e) = (0.0f64, 0.0f64);
    for (q, omega) in traj.q_body_gcrs.iter().zip(&traj.omega_body_rad_s) {
        worst_h = worst_h.max((angular_momentum_gcrs(q, omega, &inertia) - h0).norm() / h0.norm());
        worst_e = worst_e.max((rotational_energy_J(omega, &inertia) - e0).abs() / e0);
        assert!(q.scalar() >= 0.0 && (q.norm() - 1.0).abs() < 1e-15);
    }
    println!(
        "free body, one day at 1 Hz: max relative |ΔH_gcrs| {worst_h:.2e}, |ΔE| {worst_e:.2e}; \
         {:?}",
        traj.stats
    );
    assert!(worst_h < 1e-10, "angular momentum drift {worst_h:e}");
    assert!(worst_e < 1e-10, "energy drift {worst_e:e}");
    // No torque: every reported term is zero.
    assert!(traj
        .torques
        .iter()
        .all(|t| t.total_body_N_m() == Vector3::zeros()));
}

#[test]
fn axisymmetric_nutation_matches_the_closed_form() {
    // I1 = I2: ω_perp turns about body z at λ = (I3 - I1)/I1 ω3, and the attitude is a spin
    // about the fixed angular momentum at |H|/I1 followed by a body turn of -λ t about z:
    // q(t) = dq(-λ t e_z) ⊗ dq(Ω t) ⊗ q0 with Ω = H_body(0)/I1 (rotation vectors, rad).
    let (i1, i3) = (10.0, 14.0);
    let inertia = Matrix3::from_diagonal(&Vector3::new(i1, i1, i3));
    let (omega_t, omega3) = (0.02, SPIN_RAD_S);
    let lambda = (i3 - i1) / i1 * omega3;
    let nutation_period_s = TAU / lambda;
    let t_end_s = 16.0 * nutation_period_s;
    let env = constant_environment(t_end_s + 1.0, [20_000.0, 0.0, 0.0]);
    let p = params(inertia, TorqueSelection::NONE);
    let q0 = SplitMix64::new(12).unit_quaternion();
    let omega0 = Vector3::new(omega_t, 0.0, omega3);
    let out = times(t_end_s.floor(), 0.5);
    let traj = run(&env, &p, &q0, omega0, &out);

    let big_omega = Vector3::new(omega_t, 0.0, i3 * omega3 / i1);
    let (mut worst_angle, mut worst_rate) = (0.0f64, 0.0f64);
    for ((t, q), omega) in out
        .iter()
        .zip(&traj.q_body_gcrs)
        .zip(&traj.omega_body_rad_s)
    {
        let q_exact = Quaternion::from_rotation_vector(&Vector3::new(0.0, 0.0, -lambda * t))
            * Quaternion::from_rotation_vector(&(big_omega * *t))
            * q0;
        let omega_exact = Vector3::new(
            omega_t * (lambda * t).cos(),
            omega_t * (lambda * t).sin(),
            omega3,
        );
        worst_angle = worst_angle.max(q.angle_to(&q_exact));
        worst_rate = worst_rate.max((omega - omega_exact).amax());
    }
    println!(
        "nutation over {:.1} periods ({t_end_s:.0} s): max attitude error {worst_angle:.2e} rad, \
         max rate error {worst_rate:.2e} rad/s; {:?}",
        t_end_s / nutation_period_s,
        traj.stats
    );
    assert!(worst_angle < 1e-9, "attitude error {worst_angle:e} rad");
    assert!(worst_rate < 1e-12, "rate error {worst_rate:e} rad/s");
}

/// Spin decay over `t_end_s` from a spin about +z (body z = GCRS z at the start), against the
/// averaged rate `ω_z(0) (1 - exp(-k_e/I_zz ∫ |b_perp|^2 dt))`, trapezoid rule on 10 s outputs.
struct Decay {
    /// Measured decay over the prediction with b_perp normal to body z along the trajectory.
    ratio_along_trajectory: f64,
    /// The same with b_perp normal to the initial spin axis (GCRS z) throughout: the a priori
    /// rate, which ignores the slow tilt of the axis towards the field.
    ratio_a_priori: f64,
    /// Fraction of the spin lost.
    fraction_lost: f64,
}

fn eddy_decay(env: &EnvironmentGrid, t_end_s: f64) -> Decay {
    let inertia = Matrix3::from_diagonal(&Vector3::new(9.0, 10.0, 14.0));
    let torques = TorqueSelection {
        eddy_current: true,
        ..TorqueSelection::NONE
    };
    let p = params(inertia, torques);
    let omega0 = Vector3::new(0.0, 0.0, SPIN_RAD_S);
    let out = times(t_end_s, 10.0);
    let traj = run(env, &p, &Quaternion::IDENTITY, omega0, &out);
    let perp_sq = |b: Vector3<f64>| b.x * b.x + b.y * b.y;
    let integral =
        |values: Vec<f64>| -> f64 { values.windows(2).map(|w| 0.5 * (w[0] + w[1]) * 10.0).sum() };
    let along = integral(
        out.iter()
            .zip(&traj.q_body_gcrs)
            .map(|(t, q)| perp_sq(q.to_dcm() * env.sample(*t).unwrap().b_gcrs_nT * 1e-9))
            .collect(),
    );
    let a_priori = integral(
        out.iter()
            .map(|t| perp_sq(env.sample(*t).unwrap().b_gcrs_nT * 1e-9))
            .collect(),
    );
    let predicted = |integral: f64| SPIN_RAD_S * (1.0 - (-2.0e4 / 14.0 * integral).exp());
    let measured = SPIN_RAD_S - traj.omega_body_rad_s.last().unwrap().z;
    Decay {
        ratio_along_trajectory: measured / predicted(along),
        ratio_a_priori: measured / predicted(a_priori),
        fraction_lost: measured / SPIN_RAD_S,
    }
}

fn check_decay(d: &Decay, what: &str) {
    println!(
        "eddy decay, {what}: measured/predicted - 1 = {:.2e} (along the trajectory), {:.2e} \
         (a priori); spin lost {:.4}",
        d.ratio_along_trajectory - 1.0,
        d.ratio_a_priori - 1.0,
        d.fraction_lost
    );
    assert!((d.ratio_along_trajectory - 1.0).abs() < 0.05);
    assert!((d.ratio_a_priori - 1.0).abs() < 0.05);
    assert!((0.005..0.02).contains(&d.fraction_lost));
}

#[test]
fn eddy_current_decay_matches_the_averaged_rate_with_a_constant_field() {
    // |b| = 30 000 nT at 60 deg from the spin axis, two orbits.
    let psi = 60.0_f64.to_radians();
    let b = [30_000.0 * psi.sin(), 0.0, 30_000.0 * psi.cos()];
    let t_end_s = 12_000.0;
    check_decay(
        &eddy_decay(&constant_environment(t_end_s, b), t_end_s),
        "constant field",
    );
}

#[test]
fn eddy_current_decay_matches_the_averaged_rate_with_a_varying_field() {
    // |b| = 30 000 nT turning about the spin axis once per orbit while its angle to the axis
    // swings between 25 and 75 deg.
    let t_end_s = 12_000.0;
    let env = grid_from(t_end_s, 10.0, |t| {
        let phase = TAU * t / 6000.0;
        let psi = (50.0 + 25.0 * phase.sin()).to_radians();
        let b = [
            30_000.0 * psi.sin() * phase.cos(),
            30_000.0 * psi.sin() * phase.sin(),
            30_000.0 * psi.cos(),
        ];
        (
            [7000.0, 0.0, 0.0],
            [0.0, 7.5, 0.0],
            [0.0, 7.0, 0.0],
            b,
            1e-13,
            1.0,
        )
    });
    check_decay(&eddy_decay(&env, t_end_s), "varying field");
}

#[test]
fn reported_torques_are_the_formulas_at_the_output_states() {
    let inertia = nominal_inertia();
    let env = orbit_environment(600.0);
    let p = params(inertia, TorqueSelection::ALL);
    let q0 = SplitMix64::new(13).unit_quaternion();
    let out = times(600.0, 7.0);
    let traj = run(&env, &p, &q0, Vector3::new(0.001, -0.002, SPIN_RAD_S), &out);
    for (i, t) in out.iter().enumerate() {
        // Written from the formulas with the attitude matrix, apart from the torques module.
        let a = traj.q_body_gcrs[i].to_dcm();
        let omega = traj.omega_body_rad_s[i];
        let e = env.sample(*t).unwrap();
        let r = a * e.r_gcrs_km * 1e3;
        let n = r / r.norm();
        let gg = n.cross(&(inertia * n)) * (3.0 * 3.986004418e14 / r.norm().powi(3));
        let b = a * e.b_gcrs_nT * 1e-9;
        let eddy = omega.cross(&b).cross(&b) * 2.0e4;
        let residual = Vector3::new(0.02, -0.01, 0.05).cross(&b);
        let v = a * e.v_air_gcrs_km_s * 1e3;
        let force = v * (-0.5 * e.density_kg_m3 * 2.2 * 0.8 * v.norm());
        let aero = Vector3::new(0.02, 0.01, 0.05).cross(&force);
        let srp = Vector3::new(0.0, 0.0, e.illuminated_fraction * 2e-7);
        let got = &traj.torques[i];
        for (name, value, expected) in [
            ("gravity gradient", got.gravity_gradient_body_N_m, gg),
            ("eddy", got.eddy_current_body_N_m, eddy),
            ("residual", got.residual_dipole_body_N_m, residual),
            ("aero", got.aerodynamic_body_N_m, aero),
            ("srp", got.solar_pressure_body_N_m, srp),
        ] {
            assert!(
                (value - expected).norm() <= 1e-12 * expected.norm().max(1e-300),
                "t = {t}: {name} {value:?} vs {expected:?}"
            );
        }
        assert_eq!(got.coil_body_N_m, Vector3::zeros());
    }
}

#[test]
fn coil_switches_stop_the_integration_and_switch_the_torque() {
    let inertia = nominal_inertia();
    let env = orbit_environment(700.0);
    let torques = TorqueSelection {
        coil: true,
        eddy_current: true,
        ..TorqueSelection::NONE
    };
    let m1 = Vector3::new(0.0, 2.0, 0.0);
    let m2 = Vector3::new(-1.5, 0.0, 0.5);
    let mut p = params(inertia, torques);
    p.coil_schedule = vec![
        CoilSegment {
            t_start_s: 100.0,
            dipole_body_A_m2: m1,
        },
        CoilSegment {
            t_start_s: 250.5,
            dipole_body_A_m2: m2,
        },
        CoilSegment {
            t_start_s: 400.0,
            dipole_body_A_m2: Vector3::zeros(),
        },
    ];
    let q0 = SplitMix64::new(14).unit_quaternion();
    let omega0 = Vector3::new(0.001, 0.0, SPIN_RAD_S);
    let mut out = times(600.0, 1.0);
    out.push(600.0); // a repeated time is allowed
    out.insert(251, 250.5);
    let traj = run(&env, &p, &q0, omega0, &out);

    // The same flight pieced together by hand, one constant dipole per call.
    let mut q = q0;
    let mut omega = omega0;
    let mut t0 = 0.0;
    let mut worst_angle = 0.0f64;
    let mut worst_rate = 0.0f64;
    for (t_end, dipole) in [
        (100.0, Vector3::zeros()),
        (250.5, m1),
        (400.0, m2),
        (600.0, Vector3::zeros()),
    ] {
        let mut piece = params(inertia, torques);
        piece.coil_schedule = vec![CoilSegment {
            t_start_s: t0,
            dipole_body_A_m2: dipole,
        }];
        let piece_out: Vec<f64> = out
            .iter()
            .copied()
            .filter(|t| *t >= t0 && *t <= t_end)
            .collect();
        let part = propagate(
            &env,
            &piece,
            t0,
            &q,
            &omega,
            &piece_out,
            &Dop853Options::default(),
        )
        .unwrap();
        for (k, t) in piece_out.iter().enumerate() {
            let i = out.iter().position(|x| x == t).unwrap();
            worst_angle = worst_angle.max(part.q_body_gcrs[k].angle_to(&traj.q_body_gcrs[i]));
            worst_rate =
                worst_rate.max((part.omega_body_rad_s[k] - traj.omega_body_rad_s[i]).amax());
        }
        q = *part.q_body_gcrs.last().unwrap();
        omega = *part.omega_body_rad_s.last().unwrap();
        t0 = t_end;
    }
    println!("coil schedule vs pieces: {worst_angle:.2e} rad, {worst_rate:.2e} rad/s");
    assert!(worst_angle < 1e-10 && worst_rate < 1e-12);

    // The torque follows the schedule, switching at (not after) each start time.
    for (i, t) in out.iter().enumerate() {
        let expected_m = if *t < 100.0 {
            Vector3::zeros()
        } else if *t < 250.5 {
            m1
        } else if *t < 400.0 {
            m2
        } else {
            Vector3::zeros()
        };
        let b = traj.q_body_gcrs[i].to_dcm() * env.sample(*t).unwrap().b_gcrs_nT * 1e-9;
        let expected = expected_m.cross(&b);
        assert!(
            (traj.torques[i].coil_body_N_m - expected).norm()
                <= 1e-13 * expected.norm().max(1e-300),
            "t = {t}"
        );
    }
    // The coils did something: ω moved by far more than the tolerance.
    assert!((traj.omega_body_rad_s[400] - traj.omega_body_rad_s[100]).amax() > 1e-5);
}

#[test]
fn a_switch_just_before_the_end_is_a_short_last_segment() {
    let env = orbit_environment(100.0);
    let torques = TorqueSelection {
        coil: true,
        ..TorqueSelection::NONE
    };
    let mut p = params(nominal_inertia(), torques);
    let t_end_s = 60.0;
    // 1e-13 s is below the step-size floor 16 eps t = 2.1e-13 s at t = 60 s.
    p.coil_schedule = vec![CoilSegment {
        t_start_s: t_end_s - 1e-13,
        dipole_body_A_m2: Vector3::new(0.0, 1.0, 0.0),
    }];
    let traj = run(
        &env,
        &p,
        &Quaternion::IDENTITY,
        Vector3::new(0.0, 0.0, SPIN_RAD_S),
        &[0.0, t_end_s],
    );
    // The torque is on at the end, and 1e-13 s of it changed nothing measurable.
    assert!(traj.torques[1].coil_body_N_m.norm() > 0.0);
    let mut off = p.clone();
    off.coil_schedule.clear();
    let reference = run(
        &env,
        &off,
        &Quaternion::IDENTITY,
        Vector3::new(0.0, 0.0, SPIN_RAD_S),
        &[0.0, t_end_s],
    );
    assert!(traj.q_body_gcrs[1].angle_to(&reference.q_body_gcrs[1]) < 1e-14);
}

fn parameter_error(p: &TruthParameters) -> &'static str {
    let env = constant_environment(100.0, [20_000.0, 0.0, 0.0]);
    match propagate(
        &env,
        p,
        0.0,
        &Quaternion::IDENTITY,
        &Vector3::new(0.0, 0.0, SPIN_RAD_S),
        &[10.0],
        &Dop853Options::default(),
    ) {
        Err(TruthError::Parameter { name, message }) => {
            assert!(message.contains("expected"), "{message}");
            name
        }
        other => panic!("expected a parameter error, got {other:?}"),
    }
}

#[test]
fn bad_parameters_are_refused_by_name() {
    let good = params(nominal_inertia(), TorqueSelection::ALL);
    let mut p = good.clone();
    p.inertia_body_kg_m2[(0, 1)] = 0.2;
    assert_eq!(parameter_error(&p), "inertia_body_kg_m2");
    let mut p = good.clone();
    p.inertia_body_kg_m2 = Matrix3::from_diagonal(&Vector3::new(9.0, -10.0, 14.0));
    assert_eq!(parameter_error(&p), "inertia_body_kg_m2");
    let mut p = good.clone();
    p.inertia_body_kg_m2 = Matrix3::from_diagonal(&Vector3::new(1.0, 2.0, 14.0));
    assert_eq!(parameter_error(&p), "inertia_body_kg_m2");
    let mut p = good.clone();
    p.eddy_coefficient_N_m_s_T2 = -1.0;
    assert_eq!(parameter_error(&p), "eddy_coefficient_N_m_s_T2");
    let mut p = good.clone();
    p.centre_of_pressure_body_m.y = f64::NAN;
    assert_eq!(parameter_error(&p), "centre_of_pressure_body_m");
    let mut p = good.clone();
    p.area_m2 = f64::INFINITY;
    assert_eq!(parameter_error(&p), "area_m2");
    let mut p = good.clone();
    p.coil_schedule = vec![
        CoilSegment {
            t_start_s: 50.0,
            dipole_body_A_m2: Vector3::zeros(),
        },
        CoilSegment {
            t_start_s: 50.0,
            dipole_body_A_m2: Vector3::x(),
        },
    ];
    assert_eq!(parameter_error(&p), "coil_t_s");
}

#[test]
fn bad_states_and_times_are_refused() {
    // The grid's 600 s step makes it span 0 .. 600 s.
    let env = constant_environment(100.0, [20_000.0, 0.0, 0.0]);
    let p = params(nominal_inertia(), TorqueSelection::ALL);
    let omega = Vector3::new(0.0, 0.0, SPIN_RAD_S);
    let opts = Dop853Options::default();
    let q_bad = Quaternion::new(1.0, 0.01, 0.0, 0.0);
    assert!(matches!(
        propagate(&env, &p, 0.0, &q_bad, &omega, &[1.0], &opts),
        Err(TruthError::Parameter {
            name: "q0_body_gcrs",
            ..
        })
    ));
    let q = Quaternion::IDENTITY;
    for out in [&[5.0, 4.0][..], &[-1.0][..], &[f64::NAN][..], &[600.5][..]] {
        let err = propagate(&env, &p, 0.0, &q, &omega, out, &opts).unwrap_err();
        assert!(
            matches!(err, TruthError::OutputTimes(_)),
            "{out:?}: {err:?}"
        );
        assert!(err.to_string().contains("expected"));
    }
    // Only the start: the initial state back, nothing integrated.
    let traj = propagate(&env, &p, 0.0, &q, &omega, &[0.0, 0.0], &opts).unwrap();
    assert_eq!(traj.q_body_gcrs, vec![q, q]);
    assert_eq!(traj.stats.accepted_steps, 0);
    let traj = propagate(&env, &p, 0.0, &q, &omega, &[], &opts).unwrap();
    assert!(traj.q_body_gcrs.is_empty());
}
