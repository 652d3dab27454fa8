//! The body relabeling (estimator::relabeling): its generator is what a rotation of the body
//! frame does to the error state, the three measurement models and the transition leave it
//! alone, the relabeled fold carries it onto the new reference's exactly (the plain
//! first-order reset does not) and is the plain fold off the horizon sensor's columns, the
//! smoother undoes it and recovers the reference's parts fold by fold, and over a noisy arc
//! with an inertia symmetric about the spin axis the filter keeps the blind direction's
//! information at the prior's where the plain reset lets it grow.

#![allow(non_snake_case)]

mod common;
#[path = "estimator_scenario.rs"]
mod scenario;

use attrecon_core::estimator::dynamics::PropagationStats;
use attrecon_core::estimator::measurements::{
    horizon_model, magnetometer_model, sun_sensor_model, HorizonGeometry,
};
use attrecon_core::estimator::relabeling::{
    BodyRelabeling, Generator, RelabelingParts, RelabelingReset,
};
use attrecon_core::estimator::smoother::{estimator_reset_inverse_blocks, undo_reset};
use attrecon_core::estimator::srif::{fold_and_reset, fold_and_reset_relabeled_with, reset_block};
use attrecon_core::estimator::state::*;
use attrecon_core::estimator::{run_filter, smooth_run, CoilSchedule, FilterDynamics, FilterRun};
use attrecon_core::householder::Simd;
use attrecon_core::nalgebra::{DMatrix, DVector, Matrix3, Vector3, Vector6};
use attrecon_core::Quaternion;
use common::SplitMix64;

/// `|H V|` relative to `|H| |V|` (largest elements): the models are exactly invariant, so
/// only rounding is left (a few ulps of products of order 1).
const BLIND_TO_MEASUREMENTS_REL_TOL: f64 = 1e-12;

/// `|Φ V − V|` relative to `|V|` over 10 s: the transition is integrated in the body-axes
/// rate error, where the generator's rate part `ω × ε` turns with the nutation, so the
/// Runge-Kutta substeps' truncation is what is left (the transition's own accuracy, 1.4e-6
/// over 10 s against central differences in estimator_jacobians.rs); a wrong block of the
/// generator would leave a part of order one.
const CARRIED_BY_TRANSITION_REL_TOL: f64 = 1e-5;

/// `M' V(x⁺) = V(x⁻) M_b`, and the fold's information against `M'ᵀ (R⁻ᵀ R⁻) M'`, relative to
/// the largest element: rounding of products of order one (and of the fold's
/// triangularizations).
const EXACT_REL_TOL: f64 = 1e-12;

/// The plain reset misses `V(x⁻) M_b` by terms of the correction's size (1e-3 here) times
/// the generator's (the inertia rows, a few kg m²): at least this, relative.
const PLAIN_RESET_MISS_MIN: f64 = 1e-4;

/// The fold's `c` against a least-squares fit by singular values on `R⁻`: the fold solves the
/// 3 x 3 normal equations of `R⁻ M`, whose condition (the square of the information's along
/// the generator, 1e2 to 1e4 for random `R`) costs a few digits.
const LEAST_SQUARES_TOL: f64 = 1e-9;

/// The smoother's undoing of a fold, as in the plain reset's test (estimator_smoother.rs).
const RESET_INFO_REL_TOL: f64 = 1e-12;

/// The parts the smoother recovers going back through a run's folds against the filter's
/// own references: rounding of one composition per fold, over the run's few thousand.
const PARTS_BACK_REL_TOL: f64 = 1e-11;

/// The information along the phase relabeling over the arc against the prior's, relabeled:
/// nothing adds to it, and the transition carries the generator to its truncation (5e-9 per
/// 10 s, 1 500 times over the arc; 1e-5 measured).
const PHASE_INFORMATION_KEPT_TOL: f64 = 1e-4;

/// The plain reset's leak over the same arc, relative to the prior's information: at least.
const PHASE_INFORMATION_LEAK_MIN: f64 = 1e-3;

/// The plain reset's phase error at the end of the arc against the relabeled one's: the drift
/// along the blind direction dominates it.
const PHASE_DRIFT_RATIO_MIN: f64 = 4.0;

/// Corrections of a fold, rad and the states' own units: a few times the filter's per-epoch
/// corrections early in an arc.
const CORRECTION_SCALE: f64 = 1e-3;

fn relabeling() -> BodyRelabeling {
    BodyRelabeling::from_config(&scenario::config()).unwrap()
}

fn small_rotation(rng: &mut SplitMix64, angle_rad: f64) -> Quaternion {
    Quaternion::from_rotation_vector(&(rng.vector3().normalize() * angle_rad))
}

/// A reference with a disturbance torque, an inertia error and misalignments of the sizes the
/// filter meets (and larger), the rest as the scenario's truth.
fn random_reference(rng: &mut SplitMix64) -> ReferenceState {
    ReferenceState {
        omega_body_rad_s: rng.vector3() * 0.01 + Vector3::new(0.0, 0.0, scenario::SPIN_RAD_S),
        q_body_gcrs: rng.unit_quaternion(),
        n_d_body_N_m: rng.vector3() * 1e-6,
        d_inertia_body_kg_m2: Vector6::from_fn(|_, _| 0.05 * rng.normal()),
        q_mag: small_rotation(rng, 0.02),
        q_sun: small_rotation(rng, 0.02),
        q_hor: small_rotation(rng, 0.02),
        b_mag_nT: rng.vector3() * 100.0,
        b_err_gcrs_nT: rng.vector3() * 50.0,
        ..scenario::truth_start()
    }
}

fn generator_at(x: &ReferenceState) -> Generator {
    relabeling().generator(&RelabelingParts::of(x))
}

fn to_dmatrix(v: &Generator) -> DMatrix<f64> {
    DMatrix::from_column_slice(ERROR_LEN, 3, v.as_slice())
}

fn block3(dx: &ErrorVector, first: usize) -> Vector3<f64> {
    Vector3::new(dx[first], dx[first + 1], dx[first + 2])
}

#[test]
fn the_generator_is_what_a_rotation_of_the_body_frame_does() {
    // Relabel a reference by a small rotation and compare its error with V ε.
    let config = scenario::config();
    let i0 = (config.inertia_body_kg_m2 + config.inertia_body_kg_m2.transpose()) * 0.5;
    let (q_sun_nominal, q_mag_nominal, q_hor_nominal) = config.mountings();
    let mut rng = SplitMix64::new(501);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        let x = random_reference(&mut rng);
        let epsilon = rng.vector3() * 1e-6;
        let turn = Quaternion::from_rotation_vector(&epsilon);
        let a = turn.to_dcm();
        let d = &x.d_inertia_body_kg_m2;
        let inertia = i0 + Matrix3::new(d[0], d[3], d[4], d[3], d[1], d[5], d[4], d[5], d[2]);
        let turned = a * inertia * a.transpose() - i0;
        // A_sensor_body A(ε)ᵀ = A(q_mis') A(q_nominal).
        let unturn = |q_mis: &Quaternion, q_nominal: &Quaternion| {
            q_mis
                .multiply(q_nominal)
                .multiply(&turn.conjugate())
                .multiply(&q_nominal.conjugate())
        };
        let relabeled = ReferenceState {
            q_body_gcrs: turn.multiply(&x.q_body_gcrs),
            omega_body_rad_s: turn.rotate(&x.omega_body_rad_s),
            n_d_body_N_m: i0 * a * i0.try_inverse().unwrap() * x.n_d_body_N_m,
            d_inertia_body_kg_m2: Vector6::new(
                turned[(0, 0)],
                turned[(1, 1)],
                turned[(2, 2)],
                turned[(0, 1)],
                turned[(0, 2)],
                turned[(1, 2)],
            ),
            q_sun: unturn(&x.q_sun, &q_sun_nominal),
            q_mag: unturn(&x.q_mag, &q_mag_nominal),
            q_hor: unturn(&x.q_hor, &q_hor_nominal),
            ..x
        };
        let dx = relabeled.minus(&x);
        let predicted = generator_at(&x) * epsilon;
        worst = worst.max((dx - predicted).amax() / predicted.amax());
    }
    // Second order in ε (1e-12) against the first-order change (1e-6 of each block's size).
    println!("relabeled reference against V ε: {worst:.1e}");
    assert!(worst < 1e-5, "{worst:e}");
}

#[test]
fn the_generator_is_blind_to_the_measurements() {
    let config = scenario::config();
    let (q_sun, q_mag, q_hor) = config.mountings();
    let mut rng = SplitMix64::new(502);
    let mut worst: f64 = 0.0;
    let mut check = |h: DMatrix<f64>, v: &DMatrix<f64>| {
        let hv = &h * v;
        worst = worst.max(hv.amax() / (h.amax() * v.amax()));
    };
    let mut horizon_checked = 0;
    for _ in 0..40 {
        let x = random_reference(&mut rng);
        let v = to_dmatrix(&generator_at(&x));
        // A Sun in the sensor's field of view.
        let a_sensor_gcrs = x.q_sun.multiply(&q_sun).multiply(&x.q_body_gcrs);
        let sun = a_sensor_gcrs
            .conjugate()
            .rotate(&(Vector3::z() + rng.vector3() * 0.25).normalize());
        let p = sun_sensor_model(&x, &sun, &q_sun).unwrap();
        check(
            DMatrix::from_column_slice(2, ERROR_LEN, p.jacobian.as_slice()),
            &v,
        );
        let p = magnetometer_model(&x, &(rng.vector3() * 25_000.0), &q_mag);
        check(
            DMatrix::from_column_slice(3, ERROR_LEN, p.jacobian.as_slice()),
            &v,
        );
        let geometry = HorizonGeometry {
            r_itrs_km: rng.vector3().normalize() * scenario::ORBIT_RADIUS_KM,
            gcrs_to_itrs: rng.unit_quaternion().to_dcm(),
            v_gcrs_km_s: rng.vector3().normalize() * 7.5,
        };
        if let Ok(p) = horizon_model(&x, &geometry, &q_hor, 40.0) {
            check(
                DMatrix::from_column_slice(1, ERROR_LEN, p.jacobian.as_slice()),
                &v,
            );
            horizon_checked += 1;
        }
    }
    println!("measurement Jacobians times the generator: {worst:.1e} ({horizon_checked} horizon)");
    assert!(horizon_checked > 10);
    assert!(worst < BLIND_TO_MEASUREMENTS_REL_TOL, "{worst:e}");
}

#[test]
fn the_transition_carries_the_generator_onto_itself() {
    // Without coils: a commanded dipole is fixed in the structure and tells the frames apart.
    let environment = scenario::environment(200.0);
    let coils = CoilSchedule::new(vec![]).unwrap();
    let config = scenario::config();
    let dynamics = FilterDynamics::new(&config, &environment, &coils).unwrap();
    let mut rng = SplitMix64::new(503);
    let mut worst: f64 = 0.0;
    for _ in 0..5 {
        let mut x = random_reference(&mut rng);
        x.q_body_gcrs = scenario::truth_start().q_body_gcrs;
        x.n_d_body_N_m = rng.vector3() * 3e-5;
        let (_, phi) = dynamics
            .propagate_with_transition(&x, 12.0, 22.0, &mut None, &mut PropagationStats::default())
            .unwrap();
        let v = generator_at(&x);
        let v_dynamic = v.fixed_view::<DYNAMIC_LEN, 3>(0, 0);
        let carried = phi * v_dynamic;
        worst = worst.max((carried - v_dynamic).amax() / v_dynamic.amax());
    }
    println!("transition over 10 s times the generator, less it: {worst:.1e}");
    assert!(worst < CARRIED_BY_TRANSITION_REL_TOL, "{worst:e}");
}

/// The first-order reset `M` of a fold of `dx_hat` (the filter's: the rate's `A(δq(θ̂))ᵀ`, each
/// rotation's `I + ½[θ̂×]`).
fn plain_reset(dx_hat: &ErrorVector) -> SqrtInfo {
    let mut m = SqrtInfo::identity();
    let turn = Quaternion::from_rotation_vector(&block3(dx_hat, DX_THETA)).to_dcm();
    m.fixed_view_mut::<3, 3>(DX_OMEGA, DX_OMEGA)
        .copy_from(&turn.transpose());
    for (_, first) in MULTIPLICATIVE_BLOCKS {
        m.fixed_view_mut::<3, 3>(first, first)
            .copy_from(&reset_block(&block3(dx_hat, first)));
    }
    m
}

/// The relabeled reset `M' = M (I + K Wᵀ)` from its parts.
fn relabeled_reset(dx_hat: &ErrorVector, correction: &RelabelingReset) -> SqrtInfo {
    let mut k = DMatrix::<f64>::zeros(ERROR_LEN, 3);
    for (row, values) in correction.k_rows {
        for c in 0..3 {
            k[(row, c)] = values[c];
        }
    }
    let mut w_t = DMatrix::<f64>::zeros(3, ERROR_LEN);
    w_t.view_mut((0, DX_THETA_SUN), (3, 3))
        .copy_from(&(-correction.s_sun_after.transpose()));
    let change = DMatrix::<f64>::identity(ERROR_LEN, ERROR_LEN) + k * w_t;
    plain_reset(dx_hat) * SqrtInfo::from_fn(|i, j| change[(i, j)])
}

/// A fold of random corrections from a random reference: `(x⁻, x⁺, dx_hat, R⁻, z⁻)`.
fn random_fold(
    rng: &mut SplitMix64,
    scale: f64,
) -> (ReferenceState, ErrorVector, SqrtInfo, ErrorVector) {
    let x = random_reference(rng);
    let r_dyn = rng.sqrt_info(ERROR_LEN);
    let r = SqrtInfo::from_fn(|i, j| r_dyn[(i, j)]);
    let dx = ErrorVector::from_fn(|_, _| scale * rng.normal());
    (x, dx, r, r * dx)
}

/// The relabeled fold: the correction and the blind direction's change of coordinates `c`.
fn relabeled_fold(
    x: &mut ReferenceState,
    r: &mut SqrtInfo,
    z: &mut ErrorVector,
) -> (ErrorVector, Matrix3<f64>) {
    let (dx_hat, c) =
        fold_and_reset_relabeled_with(Simd::PORTABLE, x, r, z, Some(&relabeling())).unwrap();
    (dx_hat, c.expect("the relabeled fold's c"))
}

/// The least-squares `c` of the fold, from `R⁻` itself: the `c` that minimizes
/// `|R⁻ (V(x⁻) c − M V(x⁺))|` (what the fold fits on `R⁻ M`, up to a rotation of the rows).
fn least_squares_c(
    r_before: &SqrtInfo,
    v_before: &Generator,
    m_v_after: &Generator,
) -> Matrix3<f64> {
    let a = to_dmatrix(&(r_before * v_before));
    let y = to_dmatrix(&(r_before * m_v_after));
    let c = a.svd(true, true).solve(&y, 1e-14).unwrap();
    Matrix3::from_fn(|i, j| c[(i, j)])
}

#[test]
fn the_relabeled_reset_carries_the_blind_direction_exactly() {
    let mut rng = SplitMix64::new(504);
    let (mut worst_carried, mut worst_fold, mut worst_c) = (0.0f64, 0.0f64, 0.0f64);
    let mut least_plain_miss = f64::MAX;
    for _ in 0..20 {
        let (x_before, dx, r_before, z_before) = random_fold(&mut rng, CORRECTION_SCALE);
        let (mut x, mut r, mut z) = (x_before, r_before, z_before);
        let (dx_hat, c) = relabeled_fold(&mut x, &mut r, &mut z);
        assert!((dx_hat - dx).amax() < 1e-9 * dx.amax());
        let (v_before, v_after) = (generator_at(&x_before), generator_at(&x));
        let correction = RelabelingReset::new(&v_before, &v_after, dx_hat.as_slice(), &c);
        let m = relabeled_reset(&dx_hat, &correction);
        let target = v_before * c;
        worst_carried = worst_carried.max((m * v_after - target).amax() / target.amax());
        // The plain reset carries V(x⁺) onto no V(x⁻) c' (its best fit misses).
        let plain = plain_reset(&dx_hat) * v_after;
        let c_plain = least_squares_c(&SqrtInfo::identity(), &v_before, &plain);
        least_plain_miss = least_plain_miss.min((plain - v_before * c_plain).amax() / plain.amax());
        // c is the least-squares one, and the fold's information is R⁻'s taken through M'.
        let c_expected = least_squares_c(&r_before, &v_before, &plain);
        worst_c = worst_c.max((c - c_expected).amax());
        let expected = m.transpose() * r_before.transpose() * r_before * m;
        let got = r.transpose() * r;
        worst_fold = worst_fold.max((got - expected).amax() / expected.amax());
        for i in 0..ERROR_LEN {
            assert!(r[(i, i)] > 0.0);
            assert!((0..i).all(|j| r[(i, j)] == 0.0));
        }
    }
    println!(
        "M' V(x⁺) against V(x⁻) c: {worst_carried:.1e} (M V(x⁺) misses every V(x⁻) c' by at \
         least {least_plain_miss:.1e}); c against the least-squares fit on R⁻: {worst_c:.1e}; \
         the fold's information against M'ᵀ R⁻ᵀ R⁻ M': {worst_fold:.1e}"
    );
    assert!(worst_carried < EXACT_REL_TOL, "{worst_carried:e}");
    assert!(worst_fold < EXACT_REL_TOL, "{worst_fold:e}");
    assert!(worst_c < LEAST_SQUARES_TOL, "{worst_c:e}");
    assert!(
        least_plain_miss > PLAIN_RESET_MISS_MIN,
        "{least_plain_miss:e}"
    );
}

#[test]
fn the_relabeled_fold_is_the_plain_one_off_the_sun_sensors_columns() {
    // RᵀR after either fold, as a quadratic form on deviations with no sun sensor
    // misalignment: the two agree; on the sun sensor's own columns they differ.
    let mut rng = SplitMix64::new(505);
    let (mut worst, mut least_difference) = (0.0f64, f64::MAX);
    for _ in 0..20 {
        let (x0, _, r0, z0) = random_fold(&mut rng, CORRECTION_SCALE);
        let (mut x_a, mut r_a, mut z_a) = (x0, r0, z0);
        relabeled_fold(&mut x_a, &mut r_a, &mut z_a);
        let (mut x_b, mut r_b, mut z_b) = (x0, r0, z0);
        fold_and_reset(&mut x_b, &mut r_b, &mut z_b).unwrap();
        assert_eq!(x_a.to_array(), x_b.to_array());
        assert_eq!(z_a, z_b);
        let (info_a, info_b) = (r_a.transpose() * r_a, r_b.transpose() * r_b);
        let scale = info_b.amax();
        let off_sun = |rng: &mut SplitMix64| {
            let mut u = ErrorVector::from_fn(|_, _| rng.normal());
            u.fixed_rows_mut::<3>(DX_THETA_SUN).fill(0.0);
            u
        };
        let (u, w) = (off_sun(&mut rng), off_sun(&mut rng));
        let form =
            |info: &SqrtInfo, a: &ErrorVector, b: &ErrorVector| (a.transpose() * info * b)[0];
        worst = worst.max((form(&info_a, &u, &w) - form(&info_b, &u, &w)).abs() / scale);
        let mut sun = ErrorVector::zeros();
        sun.fixed_rows_mut::<3>(DX_THETA_SUN)
            .copy_from(&rng.vector3());
        let difference = form(&info_a, &sun, &sun) - form(&info_b, &sun, &sun);
        least_difference = least_difference.min(difference.abs() / scale);
    }
    println!(
        "relabeled against plain fold: {worst:.1e} off the sun sensor's columns, at least \
         {least_difference:.1e} on them"
    );
    assert!(worst < EXACT_REL_TOL, "{worst:e}");
    assert!(
        least_difference > PLAIN_RESET_MISS_MIN * CORRECTION_SCALE,
        "{least_difference:e}"
    );
}

#[test]
fn the_avx2_relabeled_fold_is_the_portable_one_bit_for_bit() {
    if !Simd::detect().is_avx2() {
        // Only one build exists on this CPU: there is nothing to compare.
        eprintln!("no AVX2 on this CPU: the AVX2 build is not compared");
        return;
    }
    let mut rng = SplitMix64::new(509);
    let bits = |r: &SqrtInfo| r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for _ in 0..20 {
        let (x0, _, r0, z0) = random_fold(&mut rng, CORRECTION_SCALE);
        let mut folded = Vec::new();
        for simd in [Simd::PORTABLE, Simd::detect()] {
            let (mut x, mut r, mut z) = (x0, r0, z0);
            let (_, c) =
                fold_and_reset_relabeled_with(simd, &mut x, &mut r, &mut z, Some(&relabeling()))
                    .unwrap();
            folded.push((bits(&r), c.unwrap().map(f64::to_bits)));
        }
        assert_eq!(folded[0], folded[1]);
    }
}

#[test]
fn undo_reset_inverts_the_relabeled_fold() {
    let mut rng = SplitMix64::new(506);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        // Corrections of a few degrees in every rotation block.
        let (x0, _, r, z) = random_fold(&mut rng, 0.05);
        let (mut x, mut r_plus, mut z_plus) = (x0, r, z);
        let (dx_hat, c) = relabeled_fold(&mut x, &mut r_plus, &mut z_plus);
        // What the smoother has: the parts after the fold, the correction and c.
        let after = RelabelingParts::of(&x);
        let before = after.before_fold(dx_hat.as_slice());
        let generator = relabeling();
        let correction = RelabelingReset::new(
            &generator.generator(&before),
            &generator.generator(&after),
            dx_hat.as_slice(),
            &c,
        );
        let mut blocks = Vec::new();
        estimator_reset_inverse_blocks(dx_hat.as_slice(), &mut blocks);
        let mut r_back = DMatrix::from_column_slice(ERROR_LEN, ERROR_LEN, r_plus.as_slice());
        let mut z_back = DVector::from_column_slice(z_plus.as_slice());
        undo_reset(
            &mut r_back,
            &mut z_back,
            dx_hat.as_slice(),
            &blocks,
            Some(&correction),
        )
        .unwrap();
        let (info, info_back) = (r.transpose() * r, r_back.transpose() * &r_back);
        let (vector, vector_back) = (r.transpose() * z, r_back.transpose() * &z_back);
        let info_err =
            (DMatrix::from_column_slice(ERROR_LEN, ERROR_LEN, info.as_slice()) - info_back).amax()
                / info.amax();
        let vector_err =
            (DVector::from_column_slice(vector.as_slice()) - vector_back).amax() / vector.amax();
        worst = worst.max(info_err).max(vector_err);
    }
    println!("undo_reset after the relabeled fold: information recovered to {worst:.2e}");
    assert!(worst < RESET_INFO_REL_TOL, "{worst:e}");
}

// --- a noisy arc, inertia symmetric about the spin axis --------------------------------------

/// The synthetic scenario's inertia made symmetric about body z (truth and filter alike), so
/// that nothing but the misalignment priors holds the spin phase.
const SYMMETRIC_INERTIA: [f64; 3] = [9.5, 9.5, 14.0];
/// The misalignment priors of the arc (deg): wide enough that the phase is held loosely.
const ARC_MISALIGNMENT_PRIOR_DEG: f64 = 0.3;
/// The disturbance walk across and about the spin axis (N m/√s), the default scenario's.
const ARC_TORQUE_WALK_N_M_PER_SQRT_S: [f64; 2] = [5e-6, 3e-8];
/// Length of the arc (s): two and a half orbits.
const ARC_S: f64 = 15_000.0;

fn symmetric_run(relabeled: bool, case: &scenario::Case) -> FilterRun {
    let mut config = case.config.clone();
    config.relabeled_reset = relabeled;
    let prior = scenario::priors(ARC_MISALIGNMENT_PRIOR_DEG, 0.0);
    run_filter(
        &case.environment,
        &case.coils,
        &config,
        &case.measurements,
        &scenario::truth_start(),
        &prior,
        0.0,
        &case.truth.t_s,
        true,
    )
    .unwrap()
}

fn symmetric_case(seed: u64) -> scenario::Case {
    let environment = scenario::environment(ARC_S + 20.0);
    let coils = CoilSchedule::new(vec![]).unwrap();
    let mut config = scenario::config();
    config.inertia_body_kg_m2 = Matrix3::from_diagonal(&Vector3::from(SYMMETRIC_INERTIA));
    config.process_noise.disturbance_torque_N_m_per_sqrt_s = ARC_TORQUE_WALK_N_M_PER_SQRT_S[0];
    config
        .process_noise
        .disturbance_torque_spin_axis_N_m_per_sqrt_s = ARC_TORQUE_WALK_N_M_PER_SQRT_S[1];
    let truth = scenario::fly(
        &environment,
        &coils,
        &config,
        &scenario::truth_start(),
        ARC_S,
    );
    let mut case = scenario::Case {
        measurements: truth.measurements.clone(),
        environment,
        coils,
        config,
        truth,
    };
    let mut rng = SplitMix64::new(seed);
    scenario::add_noise(&mut case, || rng.normal());
    case
}

/// The information along the spin-phase relabeling (about body z) in `r` at `x`.
fn phase_information(r: &SqrtInfo, x: &ReferenceState, config_inertia: &Matrix3<f64>) -> f64 {
    let config = scenario::config();
    let (q_sun, q_mag, q_hor) = config.mountings();
    let generator = BodyRelabeling::new(config_inertia, q_sun, q_mag, q_hor).unwrap();
    let v = generator.generator(&RelabelingParts::of(x));
    (r * v.column(2)).norm_squared()
}

#[test]
fn over_an_arc_the_relabeled_reset_keeps_the_phase_as_blind_as_the_prior() {
    let case = symmetric_case(507);
    let inertia = case.config.inertia_body_kg_m2;
    let mut prior = scenario::priors(ARC_MISALIGNMENT_PRIOR_DEG, 0.0);
    rate_error_columns(&mut prior, &scenario::truth_start().omega_body_rad_s, 1.0);
    let at_start = phase_information(&prior, &scenario::truth_start(), &inertia);
    let mut report = Vec::new();
    for relabeled in [true, false] {
        let run = symmetric_run(relabeled, &case);
        let x = ReferenceState::from_array("final", &run.final_x).unwrap();
        let r = SqrtInfo::from_row_slice(&run.final_r);
        let at_end = phase_information(&r, &x, &inertia);
        let truth = case.truth.x.last().unwrap();
        let phase_error_deg = x.minus(truth)[DX_THETA + 2].to_degrees();
        report.push((at_end / at_start - 1.0, phase_error_deg));
    }
    let ((kept, relabeled_deg), (leaked, plain_deg)) = (report[0], report[1]);
    println!(
        "information along the phase relabeling at the end, less the prior's, relative: \
         relabeled {kept:+.2e} (phase error {relabeled_deg:+.4} deg), plain {leaked:+.2e} \
         ({plain_deg:+.4} deg)"
    );
    assert!(kept.abs() < PHASE_INFORMATION_KEPT_TOL, "{kept:e}");
    assert!(leaked > PHASE_INFORMATION_LEAK_MIN, "{leaked:e}");
    assert!(
        plain_deg.abs() > PHASE_DRIFT_RATIO_MIN * relabeled_deg.abs(),
        "{plain_deg} vs {relabeled_deg}"
    );
}

#[test]
fn the_smoother_recovers_the_references_fold_by_fold() {
    // Going back from the final parts through every fold, as the smoother does, against the
    // filter's own reference at each output epoch (every second here).
    let mut case = scenario::case(600.0);
    let mut rng = SplitMix64::new(508);
    scenario::add_noise(&mut case, || rng.normal());
    let run = run_filter(
        &case.environment,
        &case.coils,
        &case.config,
        &case.measurements,
        &scenario::perturbed_start(&scenario::truth_start()),
        &scenario::priors(scenario::MISALIGNMENT_PRIOR_DEG, 0.0),
        0.0,
        &case.truth.t_s,
        true,
    )
    .unwrap();
    let record = run.record.as_ref().unwrap();
    let relabeling = record.relabeling.expect("the record of a relabeled run");
    assert_eq!(record.relabeling_c.len(), record.len());
    let mut parts = relabeling.final_parts;
    let (mut worst, mut compared) = (0.0f64, 0);
    for k in (0..record.len()).rev() {
        if let Ok(output) = run
            .output_t_s
            .binary_search_by(|t| t.total_cmp(&record.t_end_s[k]))
        {
            let filter = RelabelingParts::of(
                &ReferenceState::from_array("x", &run.output_x[output]).unwrap(),
            );
            let v_back = relabeling.generator.generator(&parts);
            let v_filter = relabeling.generator.generator(&filter);
            worst = worst.max((v_back - v_filter).amax() / v_filter.amax());
            compared += 1;
        }
        parts = parts.before_fold(&record.dx_hat[k]);
    }
    println!(
        "generators recovered going back, against the filter's: {worst:.1e} ({compared} epochs)"
    );
    assert!(compared > 500);
    assert!(worst < PARTS_BACK_REL_TOL, "{worst:e}");
    let smoothed = smooth_run(&run).unwrap();
    assert_eq!(smoothed.x.last(), run.output_x.last());
}
