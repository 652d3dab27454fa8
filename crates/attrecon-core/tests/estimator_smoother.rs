//! The fixed-interval smoother (`estimator::smoother`): on linear problems against a
//! covariance-form Rauch-Tung-Striebel smoother written here (with and without resets of the
//! error coordinates), its consistency ratios on an exact linear model, the reset mapping
//! against the filter's fold-and-reset, and on the estimator's noisy synthetic scenario
//! (smoother better than the filter, sigmas no larger, equal at the end), plus refused input.
//! The smoother's time over a day is a benchmark (`benches/day.rs`).

#![allow(non_snake_case)]

mod common;
#[path = "estimator_scenario.rs"]
mod scenario;

use attrecon_core::estimator::smoother::{
    consistency_ratio, estimator_reset_inverse_blocks, smooth_linear, smooth_record, smooth_run,
    undo_reset, ConsistencyRms, LinearRecord, RecordView, SmoothedRun,
    CONSISTENCY_MIN_VARIANCE_FRACTION,
};
use attrecon_core::estimator::srif::{fold_and_reset, srif_time_update, TimeUpdateWork};
use attrecon_core::estimator::state::*;
use attrecon_core::estimator::{run_filter, EstimatorError, FilterRun, ProcessNoise};
use attrecon_core::householder::{
    covariance_from_sqrt_info, solve_upper_triangular_in_place, srif_measurement_update,
    triangularize,
};
use attrecon_core::nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use attrecon_core::quaternion::{skew, Quaternion};
use common::SplitMix64;
use scenario::{perturbed_start, Case, GAUGE_PRIOR_DEG};

/// Smoother against RTS, state (relative to its norm): both exact in exact arithmetic; the
/// difference is rounding over tens of steps.
const STATE_REL_TOL: f64 = 1e-10;
/// And covariance (relative to its largest element).
const COVARIANCE_REL_TOL: f64 = 1e-8;
/// The reset mapping undoes the filter's fold-and-reset to rounding of O(1) numbers.
const RESET_INFO_REL_TOL: f64 = 1e-12;
/// Smoothed sigmas may exceed the filter's by rounding only (P_s <= P_f exactly).
const SIGMA_ROUNDING_REL: f64 = 1e-9;
/// The mean square of the consistency ratios is 1 within this many standard errors (the
/// standard error estimated from independent runs; 4 is a 6e-5 two-sided chance per state).
const CONSISTENCY_STANDARD_ERRORS: f64 = 4.0;
/// ... and that standard error must be small enough for the test to mean something.
const CONSISTENCY_MAX_STANDARD_ERROR: f64 = 0.05;
/// On the noisy scenario, the first part of the arc where the filter is still converging.
const EARLY_ARC_S: f64 = 60.0;
/// There the smoother's RMS attitude error must be at least this factor below the filter's.
const EARLY_IMPROVEMENT: f64 = 3.0;

// --- linear problems -------------------------------------------------------------------------

fn spd(rng: &mut SplitMix64, n: usize) -> DMatrix<f64> {
    let a = rng.matrix(n, n);
    &a * a.transpose() + DMatrix::identity(n, n) * (n as f64)
}

fn sqrt_info_of(p: &DMatrix<f64>) -> DMatrix<f64> {
    p.clone()
        .try_inverse()
        .unwrap()
        .cholesky()
        .unwrap()
        .l()
        .transpose()
}

fn covariance(r: &DMatrix<f64>) -> DMatrix<f64> {
    let mut p = DMatrix::zeros(r.nrows(), r.nrows());
    covariance_from_sqrt_info(r, &mut p).unwrap();
    p
}

fn solve(r: &DMatrix<f64>, z: &DVector<f64>) -> DVector<f64> {
    let mut x = z.clone();
    solve_upper_triangular_in_place(r, &mut x).unwrap();
    x
}

/// A normal sample with covariance `p`.
fn sample(rng: &mut SplitMix64, p: &DMatrix<f64>) -> DVector<f64> {
    let l = p.clone().cholesky().unwrap().l();
    l * DVector::from_fn(p.nrows(), |_, _| rng.normal())
}

/// One linear problem run through the library's SRIF (in moving error coordinates, when
/// `with_resets`) and smoother, and through a covariance Kalman filter and RTS smoother in
/// fixed coordinates.
struct LinearCase {
    /// RTS in fixed coordinates, per epoch.
    rts_x: Vec<DVector<f64>>,
    rts_p: Vec<DMatrix<f64>>,
    /// The library's smoother mapped to fixed coordinates.
    smoothed_x: Vec<DVector<f64>>,
    smoothed_p: Vec<DMatrix<f64>>,
    /// In the SRIF's own (moving) coordinates: filter and smoother estimates and sigmas.
    filter_y: Vec<DVector<f64>>,
    filter_sigma: Vec<DVector<f64>>,
    smooth_y: Vec<DVector<f64>>,
    smooth_sigma: Vec<DVector<f64>>,
}

const LINEAR_N: usize = 7;
const LINEAR_NW: usize = 2;
const LINEAR_P: usize = 2;
/// Rotation-like blocks of the test's reset, as in the estimator.
const LINEAR_BLOCKS: [usize; 2] = [1, 4];

fn linear_case(seed: u64, steps: usize, with_resets: bool) -> LinearCase {
    let (n, nw, p) = (LINEAR_N, LINEAR_NW, LINEAR_P);
    let mut rng = SplitMix64::new(seed);
    let p0 = spd(&mut rng, n);
    let m0 = DVector::from_fn(n, |_, _| rng.normal());
    let mut x_true = &m0 + sample(&mut rng, &p0);
    // Covariance Kalman filter in fixed coordinates.
    let (mut x_f, mut p_f) = (m0.clone(), p0.clone());
    let mut kf: Vec<(DVector<f64>, DMatrix<f64>)> = Vec::new();
    let mut predicted: Vec<(DVector<f64>, DMatrix<f64>)> = Vec::new();
    let mut transitions: Vec<DMatrix<f64>> = Vec::new();
    // SRIF in moving coordinates x = c + C y.
    let mut r = sqrt_info_of(&p0);
    let mut z = &r * &m0;
    let mut c = DVector::zeros(n);
    let mut big_c = DMatrix::identity(n, n);
    let mut coordinates: Vec<(DVector<f64>, DMatrix<f64>)> = Vec::new();
    let mut filter_y = Vec::new();
    let mut filter_sigma = Vec::new();
    let mut record = LinearRecord::new(n, nw);
    let mut work = TimeUpdateWork::new();
    for j in 0..=steps {
        if j > 0 {
            let f = DMatrix::identity(n, n) * 0.8 + rng.matrix(n, n) * (0.3 / (n as f64).sqrt());
            let gamma = rng.matrix(n, nw);
            let q = DVector::from_fn(nw, |_, _| 0.01 + 0.2 * rng.uniform());
            let w = DVector::from_fn(nw, |i, _| rng.normal() * q[i].sqrt());
            x_true = &f * &x_true + &gamma * w;
            x_f = &f * &x_f;
            p_f =
                &f * &p_f * f.transpose() + &gamma * DMatrix::from_diagonal(&q) * gamma.transpose();
            predicted.push((x_f.clone(), p_f.clone()));
            transitions.push(f.clone());
            // In the SRIF's coordinates: y⁻ = C⁻¹(x − F c), so Φ = C⁻¹ F C and G = C⁻¹ Γ.
            let c_inv = big_c.clone().try_inverse().unwrap();
            let phi = &c_inv * &f * &big_c;
            let phi_inv = phi.clone().try_inverse().unwrap();
            let e = &phi_inv * (&c_inv * &gamma);
            let r_w = DMatrix::from_diagonal(&q.map(|v| 1.0 / v.sqrt()));
            srif_time_update(
                &mut r,
                &mut z,
                &phi_inv,
                &e,
                &r_w,
                &DVector::zeros(nw),
                &mut work,
            )
            .unwrap();
            record.push_step(&phi, &e, &work.starred()).unwrap();
            c = &f * &c;
        }
        // Every fifth epoch has no measurement (an output between measurements).
        if j % 5 != 3 {
            let h = rng.matrix(p, n);
            let sigma = 0.3 + rng.uniform();
            let y = &h * &x_true + DVector::from_fn(p, |_, _| rng.normal() * sigma);
            let s = &h * &p_f * h.transpose() + DMatrix::identity(p, p) * (sigma * sigma);
            let k = &p_f * h.transpose() * s.try_inverse().unwrap();
            x_f = &x_f + &k * (&y - &h * &x_f);
            p_f = (DMatrix::identity(n, n) - &k * &h) * &p_f;
            p_f = (&p_f + p_f.transpose()) * 0.5;
            let mut h_w = &h * &big_c / sigma;
            let mut y_w = (&y - &h * &c) / sigma;
            srif_measurement_update(&mut r, &mut z, &mut h_w, &mut y_w).unwrap();
            if with_resets {
                // Fold the estimate (plus an offset, so z is not zero afterwards) and change
                // the coordinates by M in two 3 x 3 blocks: y⁻ = dx_hat + M y⁺.
                let dx_hat = solve(&r, &z) + DVector::from_fn(n, |_, _| 0.05 * rng.normal());
                let blocks: Vec<(usize, Matrix3<f64>)> = LINEAR_BLOCKS
                    .iter()
                    .map(|&o| {
                        (
                            o,
                            Matrix3::identity() + Matrix3::from_fn(|_, _| 0.2 * rng.normal()),
                        )
                    })
                    .collect();
                let mut m = DMatrix::identity(n, n);
                for (o, block) in &blocks {
                    m.view_mut((*o, *o), (3, 3)).copy_from(block);
                }
                let z_new = &z - &r * &dx_hat;
                let mut array = DMatrix::zeros(n, n + 1);
                array.view_mut((0, 0), (n, n)).copy_from(&(&r * &m));
                array.column_mut(n).copy_from(&z_new);
                triangularize(&mut array, n).unwrap();
                r = array.view((0, 0), (n, n)).into_owned();
                z = array.column(n).into_owned();
                c = &c + &big_c * &dx_hat;
                big_c = &big_c * &m;
                if j > 0 {
                    record.set_reset(&dx_hat, &blocks).unwrap();
                }
            }
        }
        kf.push((x_f.clone(), p_f.clone()));
        coordinates.push((c.clone(), big_c.clone()));
        filter_y.push(solve(&r, &z));
        filter_sigma.push(covariance(&r).diagonal().map(f64::sqrt));
    }
    // RTS in fixed coordinates.
    let mut rts_x = vec![kf[steps].0.clone()];
    let mut rts_p = vec![kf[steps].1.clone()];
    for k in (0..steps).rev() {
        let (x_p, p_p) = &predicted[k];
        let (x_k, p_k) = &kf[k];
        let gain = p_k * transitions[k].transpose() * p_p.clone().try_inverse().unwrap();
        let next_x = rts_x.last().unwrap().clone();
        let next_p = rts_p.last().unwrap().clone();
        rts_x.push(x_k + &gain * (next_x - x_p));
        rts_p.push(p_k + &gain * (next_p - p_p) * gain.transpose());
    }
    rts_x.reverse();
    rts_p.reverse();
    let smoothed = smooth_linear(&record, &r, &z).unwrap();
    let smoothed_x = (0..=steps)
        .map(|j| &coordinates[j].0 + &coordinates[j].1 * &smoothed.x[j])
        .collect();
    let smoothed_p = (0..=steps)
        .map(|j| &coordinates[j].1 * &smoothed.covariance[j] * coordinates[j].1.transpose())
        .collect();
    LinearCase {
        rts_x,
        rts_p,
        smoothed_x,
        smoothed_p,
        filter_y,
        filter_sigma,
        smooth_sigma: smoothed
            .covariance
            .iter()
            .map(|p| p.diagonal().map(f64::sqrt))
            .collect(),
        smooth_y: smoothed.x,
    }
}

fn worst_against_rts(case: &LinearCase) -> (f64, f64) {
    let mut worst = (0.0f64, 0.0f64);
    for j in 0..case.rts_x.len() {
        let state = (&case.smoothed_x[j] - &case.rts_x[j]).norm() / case.rts_x[j].norm();
        let cov = (&case.smoothed_p[j] - &case.rts_p[j]).amax() / case.rts_p[j].amax();
        worst = (worst.0.max(state), worst.1.max(cov));
    }
    worst
}

#[test]
fn linear_smoother_equals_rts() {
    for (seed, with_resets) in [(301, false), (302, true)] {
        let case = linear_case(seed, 60, with_resets);
        let (state, cov) = worst_against_rts(&case);
        println!(
            "linear, n = {LINEAR_N}, 60 steps, resets {with_resets}: smoother vs RTS state \
             {state:.2e}, covariance {cov:.2e}"
        );
        assert!(state < STATE_REL_TOL, "{state:e}");
        assert!(cov < COVARIANCE_REL_TOL, "{cov:e}");
        // The last epoch is the filter itself; the smoother is no worse anywhere.
        let last = case.smooth_y.len() - 1;
        assert!((&case.smooth_y[last] - &case.filter_y[last]).norm() == 0.0);
        for (s, f) in case.smooth_sigma.iter().zip(&case.filter_sigma) {
            assert!(s
                .iter()
                .zip(f.iter())
                .all(|(s, f)| *s <= f * (1.0 + SIGMA_ROUNDING_REL)));
        }
    }
}

#[test]
fn consistency_ratios_are_unit_normal_on_an_exact_linear_model() {
    let runs = 200;
    let mut mean_square_per_run = vec![Vec::new(); LINEAR_N];
    for run in 0..runs {
        let case = linear_case(1000 + run as u64, 40, true);
        let mut rms = ConsistencyRms::new(LINEAR_N);
        for j in 0..case.smooth_y.len() {
            let ratios: Vec<f64> = (0..LINEAR_N)
                .map(|i| {
                    consistency_ratio(
                        case.smooth_y[j][i] - case.filter_y[j][i],
                        case.filter_sigma[j][i],
                        case.smooth_sigma[j][i],
                    )
                })
                .collect();
            rms.add(&ratios);
        }
        // The last epoch has σ_f = σ_s: left out.
        assert!(rms.counts().iter().all(|&c| c == case.smooth_y.len() - 1));
        for (i, v) in rms.rms().iter().enumerate() {
            mean_square_per_run[i].push(v * v);
        }
    }
    for (i, values) in mean_square_per_run.iter().enumerate() {
        let mean = values.iter().sum::<f64>() / runs as f64;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (runs - 1) as f64;
        let standard_error = (var / runs as f64).sqrt();
        println!(
            "state {i}: consistency RMS {:.3} (mean square {mean:.3} +- {standard_error:.3})",
            mean.sqrt()
        );
        assert!(
            standard_error < CONSISTENCY_MAX_STANDARD_ERROR,
            "{standard_error}"
        );
        assert!(
            (mean - 1.0).abs() < CONSISTENCY_STANDARD_ERRORS * standard_error,
            "state {i}: mean square {mean} +- {standard_error}"
        );
    }
}

#[test]
fn consistency_ratio_leaves_out_unresolved_variances() {
    assert_eq!(consistency_ratio(0.3, 0.5, 0.4), 0.3 / 0.3);
    assert!(consistency_ratio(0.0, 1.0, 1.0).is_nan());
    assert!(consistency_ratio(1e-9, 1.0, 1.0 - 1e-12).is_nan());
    assert!(consistency_ratio(0.1, 1.0, 1.0 + 1e-15).is_nan());
}

#[test]
fn undo_reset_inverts_the_filters_fold_and_reset() {
    let mut rng = SplitMix64::new(303);
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let r_dyn = rng.sqrt_info(ERROR_LEN);
        let r = SqrtInfo::from_fn(|i, j| r_dyn[(i, j)]);
        // Corrections of a few degrees in every rotation block.
        let dx = ErrorVector::from_fn(|_, _| 0.05 * rng.normal());
        let z = r * dx;
        let (mut r_plus, mut z_plus) = (r, z);
        let mut x = scenario::truth_start();
        let dx_hat = fold_and_reset(&mut x, &mut r_plus, &mut z_plus).unwrap();
        let mut r_back = DMatrix::from_column_slice(ERROR_LEN, ERROR_LEN, r_plus.as_slice());
        let mut z_back = DVector::from_column_slice(z_plus.as_slice());
        let mut blocks = Vec::new();
        estimator_reset_inverse_blocks(dx_hat.as_slice(), &mut blocks);
        // The rate block, then the four rotation blocks.
        assert_eq!(blocks.len(), 5);
        let theta_body = Vector3::new(dx_hat[DX_THETA], dx_hat[DX_THETA + 1], dx_hat[DX_THETA + 2]);
        for (offset, m_inv) in &blocks {
            // The filter's M: the rate's A(δq(δθ̂))ᵀ, and I + ½[δθ̂×] in each rotation block.
            let m = if *offset == DX_OMEGA {
                Quaternion::from_rotation_vector(&theta_body)
                    .to_dcm()
                    .transpose()
            } else {
                let theta = Vector3::new(dx_hat[*offset], dx_hat[offset + 1], dx_hat[offset + 2]);
                Matrix3::identity() + skew(&theta) * 0.5
            };
            worst = worst.max((m * m_inv - Matrix3::identity()).amax());
        }
        undo_reset(&mut r_back, &mut z_back, dx_hat.as_slice(), &blocks, None).unwrap();
        let info = r.transpose() * r;
        let info_back = r_back.transpose() * &r_back;
        let vector = r.transpose() * z;
        let vector_back = r_back.transpose() * &z_back;
        let info_err =
            (DMatrix::from_column_slice(ERROR_LEN, ERROR_LEN, info.as_slice()) - info_back).amax()
                / info.amax();
        let vector_err =
            (DVector::from_column_slice(vector.as_slice()) - vector_back).amax() / vector.amax();
        worst = worst.max(info_err).max(vector_err);
    }
    println!("undo_reset after fold_and_reset: information recovered to {worst:.2e}");
    assert!(worst < RESET_INFO_REL_TOL, "{worst:e}");
}

// --- the estimator's scenario ----------------------------------------------------------------

fn priors() -> SqrtInfo {
    scenario::priors(GAUGE_PRIOR_DEG, 0.0)
}

/// The scenario with white noise of the filter's own sigmas on every measurement, seeded.
fn noisy_case(duration_s: f64, seed: u64) -> Case {
    let mut c = scenario::case(duration_s);
    let mut rng = SplitMix64::new(seed);
    scenario::add_noise(&mut c, || rng.normal());
    c
}

fn filter(c: &Case, outputs: &[f64], t0_s: f64, x0: &ReferenceState) -> FilterRun {
    run_filter(
        &c.environment,
        &c.coils,
        &c.config,
        &c.measurements,
        x0,
        &priors(),
        t0_s,
        outputs,
        true,
    )
    .unwrap()
}

fn attitude_errors_deg(x: &[[f64; STATE_LEN]], truth: &scenario::Truth) -> Vec<f64> {
    x.iter()
        .zip(&truth.x)
        .map(|(x, t)| {
            let q = ReferenceState::from_array("x", x).unwrap().q_body_gcrs;
            q.angle_to(&t.q_body_gcrs).to_degrees()
        })
        .collect()
}

fn rms(values: &[f64]) -> f64 {
    (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt()
}

fn assert_sigmas_no_larger(smoothed: &SmoothedRun, run: &FilterRun) {
    let mut worst = f64::NEG_INFINITY;
    for (s, f) in smoothed.sigma.iter().zip(&run.output_sigma) {
        for i in 0..ERROR_LEN {
            worst = worst.max(s[i] / f[i] - 1.0);
        }
    }
    println!("largest sigma_s / sigma_f - 1: {worst:.2e}");
    assert!(worst <= SIGMA_ROUNDING_REL, "{worst:e}");
}

#[test]
fn smoother_on_the_noisy_scenario() {
    let c = noisy_case(600.0, 304);
    let run = filter(
        &c,
        &c.truth.t_s,
        0.0,
        &perturbed_start(&scenario::truth_start()),
    );
    let smoothed = smooth_run(&run).unwrap();
    let n = c.truth.t_s.len();
    assert_eq!(smoothed.x.len(), n);
    assert_eq!(smoothed.t_s, run.output_t_s);
    let filter_error = attitude_errors_deg(&run.output_x, &c.truth);
    let smooth_error = attitude_errors_deg(&smoothed.x, &c.truth);
    let early = c.truth.t_s.iter().filter(|t| **t <= EARLY_ARC_S).count();
    let (f_all, s_all) = (rms(&filter_error), rms(&smooth_error));
    let (f_early, s_early) = (rms(&filter_error[..early]), rms(&smooth_error[..early]));
    let (f_late, s_late) = (rms(&filter_error[early..]), rms(&smooth_error[early..]));
    // The smoothed attitude error against its own 1-sigma (largest axis).
    let normalized: Vec<f64> = smooth_error
        .iter()
        .zip(&smoothed.sigma)
        .map(|(e, s)| {
            e.to_radians()
                / s[DX_THETA..DX_THETA + 3]
                    .iter()
                    .fold(0.0f64, |a, b| a.max(*b))
        })
        .collect();
    println!(
        "noisy scenario, {n} outputs, {} horizon crossings, {} rejected: RMS attitude error \
         filter {f_all:.3e} deg, smoother {s_all:.3e} deg; first {EARLY_ARC_S} s {f_early:.3e} \
         vs {s_early:.3e}; after {f_late:.3e} vs {s_late:.3e}; at 0 s {:.3e} vs {:.3e}; \
         smoothed error / sigma RMS {:.2}",
        c.truth.horizon_count,
        run.stats.measurements_rejected,
        filter_error[0],
        smooth_error[0],
        rms(&normalized)
    );
    println!("consistency RMS per state:");
    for (name, value) in ERROR_NAMES.iter().zip(&smoothed.consistency_rms) {
        println!("  {name:>20}: {value:.3}");
    }
    assert!(s_all < f_all, "{s_all} >= {f_all}");
    assert!(s_late < f_late, "{s_late} >= {f_late}");
    assert!(
        s_early * EARLY_IMPROVEMENT < f_early,
        "{s_early} vs {f_early}"
    );
    assert_sigmas_no_larger(&smoothed, &run);
    // The last epoch is the filter's own, bit for bit.
    assert_eq!(smoothed.x[n - 1], run.output_x[n - 1]);
    assert_eq!(smoothed.sigma[n - 1], run.output_sigma[n - 1]);
    assert!(smoothed.consistency[n - 1].iter().all(|v| v.is_nan()));
    // A ratio exists wherever the data after an epoch told something; the dynamic states
    // always learn from later data. (Unobservable directions, such as the horizon sensor's
    // rotation about its line of sight with few crossings, keep σ_f = σ_s and give NaN.)
    for (i, value) in smoothed.consistency_rms.iter().enumerate() {
        let (s0, f0) = (smoothed.sigma[0][i], run.output_sigma[0][i]);
        let learned = (f0 - s0) * (f0 + s0) > CONSISTENCY_MIN_VARIANCE_FRACTION * f0 * f0;
        assert_eq!(value.is_finite(), learned, "{}", ERROR_NAMES[i]);
    }
    // (The inertia error, pinned at the nominal here, is the rest of the dynamic block.)
    assert!(smoothed.consistency_rms[..DX_D_INERTIA]
        .iter()
        .all(|v| v.is_finite() && *v > 0.0));
}

#[test]
fn outputs_between_measurements_and_at_a_later_start() {
    let c = noisy_case(60.0, 305);
    let t0_s = 10.0;
    let outputs: Vec<f64> = (0..=100).map(|k| t0_s + 0.4 * k as f64).collect();
    let run = filter(&c, &outputs, t0_s, &perturbed_start(&c.truth.x[10]));
    let smoothed = smooth_run(&run).unwrap();
    assert_eq!(smoothed.t_s, outputs);
    assert_sigmas_no_larger(&smoothed, &run);
    // The output at the start is epoch 0 (after its measurements); the data run on to 60 s,
    // past the last output, so even there the smoother has more than the filter.
    assert_ne!(smoothed.x[0], run.output_x[0]);
    assert_ne!(smoothed.x[100], run.output_x[100]);
    // Between 1 Hz epochs the filter's sigma grows with the prediction; the smoothed one,
    // tied to the epochs either side, stays near theirs.
    let theta_z = |sigma: &[[f64; ERROR_LEN]], k: usize| sigma[k][DX_THETA + 2];
    let (s, f) = (&smoothed.sigma, &run.output_sigma);
    println!(
        "sigma theta_z at 20.0, 20.4, 20.8, 21.2 s: filter {:.3e} {:.3e} {:.3e}, smoother \
         {:.3e} {:.3e} {:.3e} {:.3e}",
        theta_z(f, 25),
        theta_z(f, 26),
        theta_z(f, 27),
        theta_z(s, 25),
        theta_z(s, 26),
        theta_z(s, 27),
        theta_z(s, 28)
    );
    assert!(theta_z(f, 26) > theta_z(f, 25));
    assert!(theta_z(s, 26) < theta_z(f, 26));
}

#[test]
fn a_run_without_process_noise_has_empty_starred_rows() {
    let mut c = noisy_case(60.0, 308);
    c.config.process_noise = ProcessNoise::default();
    let run = filter(
        &c,
        &c.truth.t_s,
        0.0,
        &perturbed_start(&scenario::truth_start()),
    );
    let record = run.record.as_ref().unwrap();
    assert!(record.noise_indices.is_empty() && record.starred.is_empty());
    let smoothed = smooth_run(&run).unwrap();
    assert_sigmas_no_larger(&smoothed, &run);
    assert_eq!(smoothed.x.last(), run.output_x.last());
    // Without noise the dynamic states are a deterministic function of the start: the
    // smoothed rate and attitude sigmas then come from all the data at every epoch.
    let early = smoothed.sigma[0][DX_THETA + 2] / run.output_sigma[0][DX_THETA + 2];
    println!("no process noise: smoothed / filter sigma theta_z at 0 s {early:.3}");
    assert!(early < 0.5);
}

fn first_error(result: Result<SmoothedRun, EstimatorError>) -> String {
    result.unwrap_err().to_string()
}

#[test]
fn refused_input_names_the_problem() {
    let c = noisy_case(20.0, 306);
    let run = filter(
        &c,
        &c.truth.t_s,
        0.0,
        &perturbed_start(&scenario::truth_start()),
    );
    let record = run.record.as_ref().unwrap();
    let final_r = SqrtInfo::from_row_slice(&run.final_r);
    let sigma = run.output_sigma.as_flattened();
    let states = run.output_x.as_flattened();
    let good = record.view();
    assert!(smooth_record(&good, &final_r, &run.output_t_s, states, Some(sigma), true).is_ok());
    let dx_hat_short = &good.dx_hat[..good.dx_hat.len() - ERROR_LEN];
    let message = first_error(smooth_record(
        &attrecon_core::estimator::RecordView {
            dx_hat: dx_hat_short,
            ..good
        },
        &final_r,
        &run.output_t_s,
        states,
        Some(sigma),
        true,
    ));
    assert!(message.contains("record_dx_hat holds"), "{message}");
    let message = first_error(smooth_record(
        &attrecon_core::estimator::RecordView {
            t_start_s: &good.t_start_s[1..],
            ..good
        },
        &final_r,
        &run.output_t_s,
        states,
        Some(sigma),
        true,
    ));
    assert!(message.contains("record_t_start_s"), "{message}");
    let message = first_error(smooth_record(
        &good,
        &final_r,
        &[0.0, 3.5],
        &states[..2 * STATE_LEN],
        None,
        false,
    ));
    assert!(message.contains("output_t_s[1] is 3.5 s"), "{message}");
    let message = first_error(smooth_record(
        &good,
        &final_r,
        &run.output_t_s,
        states,
        Some(&sigma[1..]),
        true,
    ));
    assert!(message.contains("filter sigmas hold"), "{message}");
    let message = first_error(smooth_record(
        &good,
        &final_r,
        &run.output_t_s,
        &states[1..],
        Some(sigma),
        true,
    ));
    assert!(message.contains("filter states hold"), "{message}");
    let bad_noise = [DX_N_D, ERROR_LEN];
    let message = first_error(smooth_record(
        &attrecon_core::estimator::RecordView {
            noise_indices: &bad_noise,
            ..good
        },
        &final_r,
        &run.output_t_s,
        states,
        None,
        false,
    ));
    assert!(
        message.contains(&format!("record_noise_indices[1] is {ERROR_LEN}")),
        "{message}"
    );
    let mut no_record = run.clone();
    no_record.record = None;
    let message = first_error(smooth_run(&no_record));
    assert!(message.contains("keep_record"), "{message}");
}

/// A record that does not fit together is refused with the part named, before any step: the
/// smoother's input check over what `smooth_record` may be handed from outside the filter.
#[test]
fn a_malformed_record_is_refused_with_its_part_named() {
    let c = noisy_case(120.0, 305);
    let run = filter(
        &c,
        &c.truth.t_s,
        0.0,
        &perturbed_start(&scenario::truth_start()),
    );
    let record = run.record.as_ref().expect("a kept record");
    let final_r = SqrtInfo::from_row_slice(&run.final_r);
    let check = |view: &RecordView<'_>, sigma: &[f64]| {
        smooth_record(
            view,
            &final_r,
            &run.output_t_s,
            run.output_x.as_flattened(),
            Some(sigma),
            false,
        )
        .map(|_| ())
        .unwrap_err()
        .to_string()
    };
    let sigma = run.output_sigma.as_flattened();
    let good = record.view();
    assert!(smooth_record(
        &good,
        &final_r,
        &run.output_t_s,
        run.output_x.as_flattened(),
        Some(sigma),
        false
    )
    .is_ok());

    let dx_short = &good.dx_hat[..good.dx_hat.len() - ERROR_LEN];
    let message = check(
        &RecordView {
            dx_hat: dx_short,
            ..good
        },
        sigma,
    );
    assert!(message.contains("record_dx_hat"), "{message}");

    let mut spans = good.noise_span_s.to_vec();
    spans[0] = f64::INFINITY;
    let message = check(
        &RecordView {
            noise_span_s: &spans,
            ..good
        },
        sigma,
    );
    assert!(
        message.contains("record_noise_span_s[0, 0] is inf"),
        "{message}"
    );

    let mut indices = good.noise_indices.to_vec();
    *indices.last_mut().unwrap() = ERROR_LEN + 7;
    let message = check(
        &RecordView {
            noise_indices: &indices,
            ..good
        },
        sigma,
    );
    assert!(message.contains("record_noise_indices"), "{message}");

    let starred_short = &good.starred[1..];
    let message = check(
        &RecordView {
            starred: starred_short,
            ..good
        },
        sigma,
    );
    assert!(message.contains("record_starred"), "{message}");

    let message = check(&good, &sigma[..sigma.len() - 1]);
    assert!(message.contains("filter sigmas"), "{message}");
}
