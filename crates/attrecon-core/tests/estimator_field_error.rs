//! The field-model error states closed on a truth whose field is the model plus a
//! Gauss-Markov error (50 nT per GCRS axis, 600 s correlation time), with white sensor noise
//! on every measurement. Over Monte Carlo runs of ten minutes, the filter that lumps the
//! field error into a white magnetometer noise is over-confident in the magnetometer bias
//! along the spin axis and in the spin phase; the filter that estimates the three states is
//! consistent there. The smoother over the second filter's record is checked on the same runs.

#![allow(non_snake_case)]

mod common;
#[path = "estimator_scenario.rs"]
mod scenario;

use attrecon_core::estimator::measurements::magnetometer_model;
use attrecon_core::estimator::state::*;
use attrecon_core::estimator::{
    run_filter, smooth_run, EstimatorConfig, FilterRun, Measurement, MeasurementData,
};
use attrecon_core::householder::covariance_from_sqrt_info;
use attrecon_core::nalgebra::{DMatrix, Vector3};
use common::SplitMix64;

/// The truth's field-model error: stationary 1-sigma per GCRS axis (nT) and correlation time.
const FIELD_ERROR_SIGMA_NT: f64 = 50.0;
const FIELD_ERROR_CORRELATION_S: f64 = 600.0;
/// The magnetometer's own white noise (nT) in the truth.
const MAG_WHITE_SIGMA_NT: f64 = 20.0;
const DURATION_S: f64 = 600.0;
/// Monte Carlo runs; each is ten minutes of 1 Hz data.
const RUNS: u64 = 24;
/// Outputs before this are left out of the time averages: the start transient.
const SETTLED_S: f64 = 120.0;
/// Misalignment priors that fix the attitude gauge (as in the closed-loop test).
const GAUGE_PRIOR_DEG: f64 = 0.01;

/// A mean of NEES/dof over 24 runs of chi-square variables has a sampling spread of ~0.3
/// (one dof) down to ~0.17 (three dof); time averages add some more. The consistent filter
/// must stay below this factor of 1 (not over-confident), the white-noise filter above it.
const CONSISTENT_FACTOR: f64 = 1.8;
/// And above this (not grossly conservative): the spin phase and one field-error axis come
/// out at ~0.54, the model's linearization and the weakly observable field error along the
/// spin axis leaving the filter somewhat cautious there.
const CONSERVATIVE_LOWER: f64 = 0.4;

/// The filter that lumps the field error into the magnetometer's white noise, and the one
/// that estimates it.
fn configs() -> (EstimatorConfig, EstimatorConfig) {
    let mut white = scenario::config();
    white.mag_sigma_nT = MAG_WHITE_SIGMA_NT.hypot(FIELD_ERROR_SIGMA_NT);
    let mut estimated = scenario::config();
    estimated.mag_sigma_nT = MAG_WHITE_SIGMA_NT;
    estimated.field_error_sigma_nT = FIELD_ERROR_SIGMA_NT;
    estimated.field_error_correlation_s = FIELD_ERROR_CORRELATION_S;
    (white, estimated)
}

/// One Monte Carlo draw: the field error along the 1 Hz truth (exact discrete Gauss-Markov,
/// started stationary), and the noisy measurements it makes. Returns the truth states with
/// their field error and the measurements.
fn draw(
    truth: &scenario::Truth,
    config: &EstimatorConfig,
    seed: u64,
) -> (Vec<ReferenceState>, Vec<Measurement>) {
    let mut rng = SplitMix64::new(seed);
    let phi = (-1.0 / FIELD_ERROR_CORRELATION_S).exp();
    let step_sigma = FIELD_ERROR_SIGMA_NT * (1.0 - phi * phi).sqrt();
    let mut error = rng.vector3() * FIELD_ERROR_SIGMA_NT;
    let mut states = Vec::with_capacity(truth.x.len());
    for (k, x) in truth.x.iter().enumerate() {
        if k > 0 {
            error = error * phi + rng.vector3() * step_sigma;
        }
        states.push(ReferenceState {
            b_err_gcrs_nT: error,
            ..*x
        });
    }
    let mut measurements: Vec<Measurement> = truth
        .measurements
        .iter()
        .map(|m| {
            let mut m = *m;
            let k = (m.t_s.round() as usize).min(states.len() - 1);
            match &mut m.data {
                MeasurementData::Sun {
                    alpha_rad,
                    beta_rad,
                    ..
                } => {
                    *alpha_rad += config.sun_sigma_rad * rng.normal();
                    *beta_rad += config.sun_sigma_rad * rng.normal();
                }
                MeasurementData::Magnetometer {
                    reading_nT,
                    b_gcrs_nT,
                } => {
                    // The truth reads the model field plus the field error; the filter is
                    // given the model field only.
                    *reading_nT =
                        magnetometer_model(&states[k], b_gcrs_nT, &config.q_mag_body_nominal).value
                            + rng.vector3() * MAG_WHITE_SIGMA_NT;
                }
                MeasurementData::Horizon {
                    r_itrs_km,
                    gcrs_to_itrs,
                    ..
                } => {
                    m.t_s += config.horizon_timing_sigma_s * rng.normal();
                    *gcrs_to_itrs = scenario::gcrs_to_itrs(m.t_s);
                    *r_itrs_km = *gcrs_to_itrs * scenario::orbit(m.t_s).0;
                }
                MeasurementData::Sighting {
                    alpha_rad,
                    beta_rad,
                    sigma_rad,
                    ..
                } => {
                    *alpha_rad += *sigma_rad * rng.normal();
                    *beta_rad += *sigma_rad * rng.normal();
                }
            }
            m
        })
        .collect();
    measurements.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    (states, measurements)
}

/// Time- and run-averaged normalized squared errors per error state, and the 3-dof NEES of
/// the magnetometer bias at the end (full covariance from the final R).
#[derive(Default)]
struct Consistency {
    sum_sq: Vec<f64>,
    count: usize,
    bias_nees_sum: f64,
    runs: usize,
}

impl Consistency {
    fn add(&mut self, run: &FilterRun, truth: &[ReferenceState]) {
        if self.sum_sq.is_empty() {
            self.sum_sq = vec![0.0; ERROR_LEN];
        }
        for ((t, x), sigma) in run
            .output_t_s
            .iter()
            .zip(&run.output_x)
            .zip(&run.output_sigma)
        {
            if *t < SETTLED_S {
                continue;
            }
            let k = t.round() as usize;
            let estimate = ReferenceState::from_array("x", x).unwrap();
            let error = truth[k].minus(&estimate);
            for i in 0..ERROR_LEN {
                self.sum_sq[i] += (error[i] / sigma[i]).powi(2);
            }
            self.count += 1;
        }
        let estimate = ReferenceState::from_array("x", &run.final_x).unwrap();
        let k = run.final_t_s.round() as usize;
        let error = truth[k].minus(&estimate);
        let r = DMatrix::from_row_slice(ERROR_LEN, ERROR_LEN, &run.final_r);
        let mut p = DMatrix::zeros(ERROR_LEN, ERROR_LEN);
        covariance_from_sqrt_info(&r, &mut p).unwrap();
        let p_bias = p.view((DX_B_MAG, DX_B_MAG), (3, 3)).into_owned();
        let e_bias = error.fixed_rows::<3>(DX_B_MAG).into_owned();
        let e = attrecon_core::nalgebra::DVector::from_column_slice(e_bias.as_slice());
        self.bias_nees_sum += (e.transpose() * p_bias.try_inverse().unwrap() * &e)[0];
        self.runs += 1;
    }

    fn normalized(&self, i: usize) -> f64 {
        self.sum_sq[i] / self.count as f64
    }

    fn bias_nees(&self) -> f64 {
        self.bias_nees_sum / self.runs as f64
    }
}

fn inside(value: f64, expected: f64) -> bool {
    value < expected * CONSISTENT_FACTOR && value > expected * CONSERVATIVE_LOWER
}

#[test]
fn estimating_the_field_error_makes_the_magnetometer_states_consistent() {
    let environment = scenario::environment(DURATION_S + 20.0);
    let coils = scenario::coils();
    let (white, estimated) = configs();
    let truth = scenario::fly(
        &environment,
        &coils,
        &white,
        &scenario::truth_start(),
        DURATION_S,
    );
    let outputs: Vec<f64> = truth.t_s.iter().copied().step_by(10).collect();
    let mut without = Consistency::default();
    let mut with = Consistency::default();
    let mut smoothed_sum_sq = 0.0;
    let mut smoothed_count = 0usize;
    for seed in 0..RUNS {
        let (states, measurements) = draw(&truth, &estimated, 700 + seed);
        let mut start = states[0];
        // The filters start from the truth's calibration, 0.5 deg off in attitude, without
        // knowledge of the field error.
        start.q_body_gcrs = start
            .q_body_gcrs
            .apply_error(&(Vector3::new(0.6, -0.7, 0.4).normalize() * 0.5f64.to_radians()));
        start.b_err_gcrs_nT = Vector3::zeros();
        let run_white = run_filter(
            &environment,
            &coils,
            &white,
            &measurements,
            &start,
            &scenario::priors(GAUGE_PRIOR_DEG, 0.0),
            0.0,
            &outputs,
            false,
        )
        .unwrap();
        without.add(&run_white, &states);
        let run_estimated = run_filter(
            &environment,
            &coils,
            &estimated,
            &measurements,
            &start,
            &scenario::priors(GAUGE_PRIOR_DEG, FIELD_ERROR_SIGMA_NT),
            0.0,
            &outputs,
            true,
        )
        .unwrap();
        with.add(&run_estimated, &states);
        // The smoother over the record with the decaying block: its attitude phase error
        // against its own sigma.
        let smoothed = smooth_run(&run_estimated).unwrap();
        let rows = smoothed.x.iter().zip(&smoothed.sigma);
        for ((t, (x, sigma)), filter_sigma) in smoothed
            .t_s
            .iter()
            .zip(rows)
            .zip(&run_estimated.output_sigma)
        {
            let k = t.round() as usize;
            let estimate = ReferenceState::from_array("x", x).unwrap();
            let error = states[k].minus(&estimate);
            for i in [
                DX_THETA + 2,
                DX_B_MAG + 2,
                DX_B_ERR,
                DX_B_ERR + 1,
                DX_B_ERR + 2,
            ] {
                smoothed_sum_sq += (error[i] / sigma[i]).powi(2);
                smoothed_count += 1;
            }
            for (s, f) in sigma.iter().zip(filter_sigma) {
                assert!(*s <= f * (1.0 + 1e-9), "{s} > {f}");
            }
        }
    }
    let smoothed = smoothed_sum_sq / smoothed_count as f64;
    let names = [
        ("spin phase theta_z", DX_THETA + 2),
        ("mag bias z (spin axis)", DX_B_MAG + 2),
        ("mag bias x", DX_B_MAG),
        ("mag bias y", DX_B_MAG + 1),
    ];
    println!(
        "{RUNS} runs of {DURATION_S} s, field error {FIELD_ERROR_SIGMA_NT} nT / \
         {FIELD_ERROR_CORRELATION_S} s, white {MAG_WHITE_SIGMA_NT} nT; mean (error/sigma)^2 \
         after {SETTLED_S} s:"
    );
    for (name, i) in names {
        println!(
            "  {name:>24}: white-noise filter {:.2}, with field-error states {:.2}",
            without.normalized(i),
            with.normalized(i)
        );
    }
    for i in [DX_B_ERR, DX_B_ERR + 1, DX_B_ERR + 2] {
        println!("  {:>24}: {:.2}", ERROR_NAMES[i], with.normalized(i));
    }
    println!(
        "  mag bias NEES (3 dof) at the end: white-noise filter {:.2}, with field-error states \
         {:.2}; smoothed theta_z, b_mag_z, b_err (error/sigma)^2 {smoothed:.2}",
        without.bias_nees(),
        with.bias_nees()
    );
    // Without the states the bias along the spin axis and the spin phase are over-confident.
    assert!(without.normalized(DX_B_MAG + 2) > CONSISTENT_FACTOR);
    assert!(without.normalized(DX_THETA + 2) > CONSISTENT_FACTOR);
    assert!(without.bias_nees() > 3.0 * CONSISTENT_FACTOR);
    // With them, consistent on every magnetometer-related state.
    for i in [DX_THETA + 2, DX_B_MAG, DX_B_MAG + 1, DX_B_MAG + 2] {
        assert!(inside(with.normalized(i), 1.0), "{}", ERROR_NAMES[i]);
    }
    for i in [DX_B_ERR, DX_B_ERR + 1, DX_B_ERR + 2] {
        assert!(inside(with.normalized(i), 1.0), "{}", ERROR_NAMES[i]);
    }
    assert!(inside(with.bias_nees(), 3.0), "{}", with.bias_nees());
    assert!(inside(smoothed, 1.0), "{smoothed}");
}
