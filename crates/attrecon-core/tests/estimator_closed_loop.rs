//! The filter closed on a perfect model: a truth flown with the estimator's own dynamics makes
//! noise-free sun, magnetometer and horizon measurements with the estimator's own models; the
//! filter starts 1 deg and 1e-4 rad/s off and must converge to the truth. Also: a grossly wrong
//! measurement is rejected and recorded without touching anything else, measurements before
//! the start are recorded as such, the smoother record has one entry per time update, and
//! refused input. The filter's time over a day is a benchmark (`benches/day.rs`).

#![allow(non_snake_case)]

mod common;
#[path = "estimator_scenario.rs"]
mod scenario;

use attrecon_core::estimator::state::*;
use attrecon_core::estimator::{
    run_filter, EstimatorError, FilterRun, HorizonEdge, Measurement, MeasurementData,
    MeasurementKind, MeasurementStatus,
};
use scenario::{
    case, perturbed_start, Case, CONVERGED_ATTITUDE_DEG, GAUGE_PRIOR_DEG, MISALIGNMENT_PRIOR_DEG,
};

fn priors() -> SqrtInfo {
    scenario::priors(MISALIGNMENT_PRIOR_DEG, 0.0)
}

fn priors_with(misalignment_deg: f64) -> SqrtInfo {
    scenario::priors(misalignment_deg, 0.0)
}

fn attitude_error_deg(run: &FilterRun, truth: &scenario::Truth, i: usize) -> f64 {
    let x = ReferenceState::from_array("x", &run.output_x[i]).unwrap();
    x.q_body_gcrs.angle_to(&truth.x[i].q_body_gcrs).to_degrees()
}

fn run(c: &Case, measurements: &[Measurement], r0: &SqrtInfo, keep_record: bool) -> FilterRun {
    run_filter(
        &c.environment,
        &c.coils,
        &c.config,
        measurements,
        &perturbed_start(&scenario::truth_start()),
        r0,
        0.0,
        &c.truth.t_s,
        keep_record,
    )
    .unwrap()
}

#[test]
fn closed_loop_with_a_perfect_model_converges() {
    let c = case(2000.0);
    assert!(c.truth.horizon_count > 20, "{}", c.truth.horizon_count);
    let x0 = perturbed_start(&scenario::truth_start());
    let start_error_deg = x0
        .q_body_gcrs
        .angle_to(&c.truth.x[0].q_body_gcrs)
        .to_degrees();
    let start_rate_error = (x0.omega_body_rad_s - c.truth.x[0].omega_body_rad_s).norm();
    let result = run(
        &c,
        &c.truth.measurements,
        &priors_with(GAUGE_PRIOR_DEG),
        true,
    );
    let n = c.truth.t_s.len();
    assert_eq!(result.output_x.len(), n);
    let at = |t: usize| attitude_error_deg(&result, &c.truth, t);
    let final_error = at(n - 1);
    let worst_late = (n - 500..n).map(at).fold(0.0, f64::max);
    let x_end = ReferenceState::from_array("x", &result.output_x[n - 1]).unwrap();
    let rate_error = (x_end.omega_body_rad_s - c.truth.x[n - 1].omega_body_rad_s).norm();
    let sigma_att_deg = result.output_sigma[n - 1][DX_THETA..DX_THETA + 3]
        .iter()
        .fold(0.0f64, |a, s| a.max(*s))
        .to_degrees();
    println!(
        "closed loop: start {start_error_deg:.3} deg, {start_rate_error:.1e} rad/s off; \
         attitude error {:.3e} deg at 1 s, {:.3e} at 10 s, {:.3e} at 100 s, \
         {final_error:.3e} deg at the end (worst of the last 500 s {worst_late:.3e}); rate \
         error {rate_error:.2e} rad/s; filter 1-sigma {sigma_att_deg:.2e} deg; {} horizon \
         crossings; stats {:?}",
        at(1),
        at(10),
        at(100),
        c.truth.horizon_count,
        result.stats
    );
    assert!((start_error_deg - 1.0).abs() < 1e-9 && (start_rate_error - 1e-4).abs() < 1e-12);
    assert!(final_error < CONVERGED_ATTITUDE_DEG, "{final_error:e}");
    assert!(worst_late < CONVERGED_ATTITUDE_DEG, "{worst_late:e}");
    // Every measurement used; the postfits of the last epoch are at rounding level.
    assert!(result
        .residuals
        .iter()
        .all(|r| r.status == MeasurementStatus::Used));
    assert_eq!(
        result.stats.measurements_used,
        c.truth.measurements.len(),
        "all used"
    );
    let record = result.record.as_ref().unwrap();
    assert_eq!(record.len(), result.stats.time_updates);
    // The record was reserved exactly (no growth by doubling).
    assert_eq!(record.t_end_s.capacity(), record.len());
    assert_eq!(record.noise_indices, vec![DX_N_D, DX_N_D + 1, DX_N_D + 2]);
    assert_eq!(record.starred.len(), record.len() * 3 * (3 + ERROR_LEN + 1));
    println!(
        "smoother record: {} steps, {} bytes each",
        record.len(),
        record.bytes_per_step()
    );
}

#[test]
fn a_grossly_wrong_measurement_is_rejected_and_changes_nothing_else() {
    let c = case(300.0);
    let mut bad = c.truth.measurements.clone();
    let index = bad
        .iter()
        .position(|m| m.t_s == 200.0 && m.kind() == MeasurementKind::Magnetometer)
        .unwrap();
    if let MeasurementData::Magnetometer { reading_nT, .. } = &mut bad[index].data {
        reading_nT.x += 5_000.0;
    }
    let with_bad = run(&c, &bad, &priors(), false);
    let mut without: Vec<Measurement> = c.truth.measurements.clone();
    without.remove(index);
    let reference = run(&c, &without, &priors(), false);
    let rows: Vec<_> = with_bad
        .residuals
        .iter()
        .filter(|r| r.measurement_index == index)
        .collect();
    assert_eq!(rows.len(), 3);
    for r in &rows {
        assert_eq!(r.status, MeasurementStatus::RejectedGate);
        assert!(r.chi_square > 1e3, "{}", r.chi_square);
    }
    println!(
        "rejected: prefit {:.1} nT, whitened {:.1}, chi-square {:.3e}",
        rows[0].prefit, rows[0].prefit_whitened, rows[0].chi_square
    );
    assert_eq!(with_bad.stats.measurements_rejected, 1);
    // Everything else bit for bit as without the measurement.
    assert_eq!(with_bad.output_x, reference.output_x);
    assert_eq!(with_bad.output_sigma, reference.output_sigma);
    let others: Vec<_> = with_bad
        .residuals
        .iter()
        .filter(|r| r.measurement_index != index)
        .map(|r| (r.t_s, r.prefit, r.postfit))
        .collect();
    let expected: Vec<_> = reference
        .residuals
        .iter()
        .map(|r| (r.t_s, r.prefit, r.postfit))
        .collect();
    assert_eq!(others, expected);
}

#[test]
fn measurements_before_the_start_are_recorded_and_outputs_come_between_measurements() {
    let c = case(60.0);
    let outputs: Vec<f64> = (0..=120).map(|k| 10.0 + 0.4 * k as f64).collect();
    let result = run_filter(
        &c.environment,
        &c.coils,
        &c.config,
        &c.truth.measurements,
        &perturbed_start(&c.truth.x[10]),
        &priors(),
        10.0,
        &outputs,
        true,
    )
    .unwrap();
    let before = result
        .residuals
        .iter()
        .filter(|r| r.status == MeasurementStatus::BeforeStart)
        .count();
    let expected_before: usize = c
        .truth
        .measurements
        .iter()
        .filter(|m| m.t_s < 10.0)
        .map(|m| match m.kind() {
            MeasurementKind::Sun | MeasurementKind::Sighting => 2,
            MeasurementKind::Magnetometer => 3,
            MeasurementKind::Horizon => 1,
        })
        .sum();
    assert_eq!(before, expected_before);
    assert_eq!(result.output_t_s, outputs);
    // Output times at 0.4 s spacing fall between the 1 Hz epochs; each is a time update.
    let record = result.record.unwrap();
    assert!(record.t_end_s.windows(2).all(|w| w[1] > w[0]));
    for t in &outputs[1..] {
        assert!(record.t_end_s.contains(t), "{t}");
    }
    // Between measurements the state is propagated and the uncertainty grows.
    let i = 101; // 50.4 s, 0.4 s after the last epoch
    let sigma_theta = |k: usize| result.output_sigma[k][DX_THETA + 2];
    assert!(sigma_theta(i) > sigma_theta(i - 1));
}

#[test]
fn a_long_gap_is_cut_into_short_time_updates() {
    let c = case(100.0);
    let kept: Vec<Measurement> = c
        .truth
        .measurements
        .iter()
        .filter(|m| m.t_s <= 20.0 || m.t_s >= 80.0)
        .copied()
        .collect();
    let result = run_filter(
        &c.environment,
        &c.coils,
        &c.config,
        &kept,
        &perturbed_start(&scenario::truth_start()),
        &priors(),
        0.0,
        &[],
        true,
    )
    .unwrap();
    let record = result.record.unwrap();
    let longest = record
        .t_start_s
        .iter()
        .zip(&record.t_end_s)
        .map(|(a, b)| b - a)
        .fold(0.0, f64::max);
    assert!(longest <= c.config.max_time_update_step_s * (1.0 + 1e-12));
    // The 60 s gap (less any horizon crossings in it, which were dropped too) is 6 pieces.
    let in_gap = record
        .t_start_s
        .iter()
        .filter(|t| **t >= 20.0 && **t < 80.0)
        .count();
    assert_eq!(in_gap, 6);
}

#[test]
fn refused_input_names_the_problem() {
    let c = case(20.0);
    let call = |measurements: &[Measurement], outputs: &[f64], t0: f64| {
        run_filter(
            &c.environment,
            &c.coils,
            &c.config,
            measurements,
            &scenario::truth_start(),
            &priors(),
            t0,
            outputs,
            false,
        )
        .map(|_| ())
    };
    let mut unsorted = c.truth.measurements.clone();
    unsorted.swap(0, 5);
    let message = call(&unsorted, &[], 0.0).unwrap_err().to_string();
    assert!(message.contains("non-decreasing"), "{message}");
    let message = call(&c.truth.measurements, &[5.0, 1.0], 0.0)
        .unwrap_err()
        .to_string();
    assert!(message.contains("output_t_s[1]"), "{message}");
    let message = call(&c.truth.measurements, &[1e6], 0.0)
        .unwrap_err()
        .to_string();
    assert!(message.contains("after the environment grid"), "{message}");
    let mut not_unit = c.truth.measurements.clone();
    if let MeasurementData::Sun { sun_gcrs, .. } = &mut not_unit[0].data {
        *sun_gcrs *= 1.01;
    }
    let message = call(&not_unit, &[], 0.0).unwrap_err().to_string();
    assert!(message.contains("expected a unit vector"), "{message}");
    let mut config = c.config.clone();
    config.gate_probability = 1.0;
    let err = run_filter(
        &c.environment,
        &c.coils,
        &config,
        &c.truth.measurements,
        &scenario::truth_start(),
        &priors(),
        0.0,
        &[],
        false,
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            EstimatorError::Config {
                name: "gate_probability",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn edge_and_geometry_rejections_are_recorded_with_their_reason() {
    let c = case(600.0);
    let mut changed = c.truth.measurements.clone();
    let horizon = changed
        .iter()
        .position(|m| m.kind() == MeasurementKind::Horizon)
        .expect("the first 600 s have horizon crossings");
    if let MeasurementData::Horizon { edge, .. } = &mut changed[horizon].data {
        *edge = match edge {
            HorizonEdge::EarthIn => HorizonEdge::EarthOut,
            HorizonEdge::EarthOut => HorizonEdge::EarthIn,
        };
    }
    let sun = changed
        .iter()
        .position(|m| m.t_s == 50.0 && m.kind() == MeasurementKind::Sun)
        .unwrap();
    if let MeasurementData::Sun { sun_gcrs, .. } = &mut changed[sun].data {
        *sun_gcrs = -*sun_gcrs;
    }
    let result = run(&c, &changed, &priors(), false);
    let status_of = |index: usize| {
        let statuses: Vec<_> = result
            .residuals
            .iter()
            .filter(|r| r.measurement_index == index)
            .map(|r| r.status)
            .collect();
        statuses
    };
    assert_eq!(status_of(horizon), vec![MeasurementStatus::RejectedEdge]);
    assert_eq!(status_of(sun), vec![MeasurementStatus::RejectedGeometry; 2]);
    assert_eq!(result.stats.measurements_rejected, 2);
}
