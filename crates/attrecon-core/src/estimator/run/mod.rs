//! The sequential driver: runs the filter over a sorted measurement stream and reports the
//! state and its 1-sigma at requested output times, a residual record for every measurement,
//! and (optionally) what a fixed-interval smoother needs from every time update.
//!
//! The filter's time axis is the union of the measurement epochs and the output times, with
//! gaps cut into pieces of at most `max_time_update_step_s`; each piece is one time update
//! (and one smoother record). Outputs between measurements thus come from the reference
//! propagated from the last update and the time-updated `R`, exactly as a separate prediction
//! would give, and the smoother later has a record at every output time. All measurements
//! with the same time stamp form one epoch: each is gated against the estimate so far and
//! applied, then the estimate is folded into the reference once.
//!
//! * this module: [`run_filter`] (the input checks, the filter's set-up, the output sigmas on
//!   a second thread, the products), the loop over the epochs, and the count of time updates
//!   the smoother record is reserved for;
//! * `stream`: the measurement stream and what becomes of each measurement;
//! * `assemble`: the stream assembled from each sensor's rows and the environment grid;
//! * `filter`: the filter between epochs and its measurement and time updates;
//! * `faults`: failed sensor spans, the Moon in the horizon sensor's line of sight, and the
//!   test of a lost filter, after which the run stops (the caller restarts it).
//!
//! The record itself is [`SmootherRecord`] (`estimator::record`). docs/models/estimator.md
//! ("Driver", "What is stored for the smoother") has the maths.

mod assemble;
mod faults;
mod filter;
mod stream;

// The propagation, the record and the rate-error mapping have modules of their own; their
// items stay reachable here.
pub use super::propagate::{propagate_from_epochs, propagate_states};
pub use super::record::SmootherRecord;
pub use super::state::rate_error_columns;
pub use assemble::{
    assemble_stream, SensorRows, SightingFrame, StreamColumns, StreamEnvironment, MOON_RADIUS_KM,
};
pub use faults::{FailedSpan, LostFilter};
pub use stream::{
    HorizonEdge, Measurement, MeasurementData, MeasurementKind, MeasurementStatus, MoonSight,
    ResidualRecord, UNIT_VECTOR_TOLERANCE,
};

use super::config::EstimatorConfig;
use super::dynamics::{
    check_output_times, CoilSchedule, FilterDynamics, FilterEnvironment, PropagationStats,
};
use super::offload::{Chunk, Offload};
use super::record::RecordRelabeling;
use super::relabeling::{BodyRelabeling, GeneratorCache, RelabelingParts};
use super::srif::{
    chi_square_quantile, fold_and_reset_relabeled_cached, sigmas_from_sqrt_info_with,
    sqrt_info_from_upper_triangle, upper_triangle_columns, TimeUpdateWork, UPPER_TRIANGLE_LEN,
};
use super::state::{
    ErrorVector, ReferenceState, SqrtInfo, DX_B_ERR, ERROR_LEN, FIELD_ERROR_LEN, STATE_LEN,
};
use super::EstimatorError;
use crate::householder::{self, LinalgError};
use faults::{moon_in_sight, FaultMonitor, Outcome};
use filter::{postfit, Filter, Lump, NoiseMatrix, Prediction};
use nalgebra::{Const, DMatrix, DVector, Dyn, Vector3};
use stream::{check_measurements, component_count, push_refused};

/// Counts of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunStats {
    pub epochs: usize,
    pub time_updates: usize,
    pub measurements_used: usize,
    pub measurements_rejected: usize,
    pub propagation: PropagationStats,
}

/// The filter's products.
#[derive(Clone, Debug, PartialEq)]
pub struct FilterRun {
    pub output_t_s: Vec<f64>,
    pub output_x: Vec<[f64; STATE_LEN]>,
    pub output_sigma: Vec<[f64; ERROR_LEN]>,
    pub residuals: Vec<ResidualRecord>,
    pub record: Option<SmootherRecord>,
    /// The filter at the end: time, reference and square-root information (z is zero).
    pub final_t_s: f64,
    pub final_x: [f64; STATE_LEN],
    pub final_r: Vec<f64>,
    pub stats: RunStats,
    /// The failed spans of the sensors, in order of their starts.
    pub failed_spans: Vec<FailedSpan>,
    /// Where the filter was lost, if it was: the run stopped there.
    pub lost: Option<LostFilter>,
}

impl Default for FilterRun {
    fn default() -> Self {
        Self {
            output_t_s: Vec::new(),
            output_x: Vec::new(),
            output_sigma: Vec::new(),
            residuals: Vec::new(),
            record: None,
            final_t_s: 0.0,
            final_x: [0.0; STATE_LEN],
            final_r: Vec::new(),
            stats: RunStats::default(),
            failed_spans: Vec::new(),
            lost: None,
        }
    }
}

/// Runs the filter from `(t0_s, x0, r0)` over `measurements` (sorted by time) and reports at
/// `output_t_s` (non-decreasing, none before `t0_s`).
///
/// * `r0`: any square-root information matrix of the a-priori error (`r0ᵀ r0` is the
///   information); it is triangularized first and must have full rank. The prior mean is
///   `x0` itself (z = 0).
/// * Measurements before `t0_s` are recorded with [`MeasurementStatus::BeforeStart`]; the
///   run ends at the later of the last measurement and the last output time, which must lie
///   inside the environment grid.
/// * `keep_record`: keep the [`SmootherRecord`] (about 1.7 kB per time update with the
///   default six noise inputs and lumps).
/// * A sensor whose measurements the gate rejects in a run is excluded until its residuals
///   are consistent again ([`FailedSpan`]); a crossing the Moon would give is dropped; when
///   every reporting sensor has been failed for `lost_filter_s`, the run stops and says so
///   ([`FilterRun::lost`]): the outputs and residuals then end there.
#[allow(clippy::too_many_arguments)]
pub fn run_filter(
    environment: &FilterEnvironment,
    coils: &CoilSchedule,
    config: &EstimatorConfig,
    measurements: &[Measurement],
    x0: &ReferenceState,
    r0: &SqrtInfo,
    t0_s: f64,
    output_t_s: &[f64],
    keep_record: bool,
) -> Result<FilterRun, EstimatorError> {
    let dynamics = FilterDynamics::new(config, environment, coils)?;
    let grid = environment.grid();
    if !grid.contains(t0_s) {
        return Err(EstimatorError::Input(format!(
            "the start time t0_s = {t0_s} s is outside the environment grid; expected {} <= \
             t0_s <= {} s",
            grid.t0_s(),
            grid.t_last_s()
        )));
    }
    check_output_times(output_t_s, t0_s)?;
    check_measurements(measurements)?;
    let t_end_s = output_t_s
        .last()
        .copied()
        .unwrap_or(t0_s)
        .max(measurements.last().map_or(t0_s, |m| m.t_s));
    if !grid.contains(t_end_s) {
        return Err(EstimatorError::Input(format!(
            "the run ends at {t_end_s} s (last measurement or output), after the environment \
             grid's end at {} s; expected every time inside the grid",
            grid.t_last_s()
        )));
    }
    if r0.iter().any(|v| !v.is_finite()) {
        return Err(EstimatorError::Input(format!(
            "r0 holds a number that is not finite; expected a finite ({ERROR_LEN}, \
             {ERROR_LEN}) matrix"
        )));
    }
    let mut r = *r0;
    householder::triangularize(&mut r, ERROR_LEN)?;
    rate_error_columns(&mut r, &x0.omega_body_rad_s, 1.0);
    if let Some(i) = (0..ERROR_LEN).find(|&i| r[(i, i)] == 0.0) {
        return Err(EstimatorError::Linalg(LinalgError::Singular { index: i }));
    }

    let field_noise = config.field_error().is_on().then_some((
        DX_B_ERR,
        FIELD_ERROR_LEN,
        config.field_error_sigma_nT,
    ));
    // Noise inputs in increasing state order (the field-model error's after k_e).
    let mut groups: Vec<(usize, usize, f64)> = config
        .process_noise
        .groups()
        .iter()
        .copied()
        .chain(field_noise)
        .filter(|(_, _, density)| *density > 0.0)
        .collect();
    groups.sort_by_key(|(first, _, _)| *first);
    let noise: Vec<(usize, f64)> = groups
        .into_iter()
        .flat_map(|(first, len, density)| (first..first + len).map(move |i| (i, density)))
        .collect();
    let nw = noise.len();
    let noise_lump: Vec<Lump> = noise
        .iter()
        .map(|(index, _)| {
            if (DX_B_ERR..DX_B_ERR + FIELD_ERROR_LEN).contains(index) {
                Lump::FieldError
            } else {
                Lump::Walks
            }
        })
        .collect();
    // Each time update with noise sets its columns (the inputs whose lump is due).
    let e = NoiseMatrix::zeros_generic(Const::<ERROR_LEN>, Dyn(nw));
    let mut gate = [0.0; 4];
    for (dof, bound) in gate.iter_mut().enumerate().skip(1) {
        *bound = chi_square_quantile(dof, config.gate_probability).ok_or_else(|| {
            EstimatorError::Config {
                name: "gate_probability",
                message: format!(
                    "gate_probability is {}; expected a probability strictly between 0 and 1",
                    config.gate_probability
                ),
            }
        })?;
    }
    let (q_sun, q_mag, q_hor) = config.mountings();
    let record = keep_record.then(|| {
        // Reserved exactly: growing by doubling would copy and briefly hold twice the record.
        let schedules: Vec<(f64, usize)> = [
            (Lump::Walks, config.process_noise_interval_s),
            (Lump::FieldError, config.field_error_noise_interval_s),
        ]
        .into_iter()
        .map(|(lump, interval_s)| {
            let inputs = noise_lump.iter().filter(|l| **l == lump).count();
            (interval_s, inputs)
        })
        .filter(|(_, inputs)| *inputs > 0)
        .collect();
        let (steps, starred_rows) = planned_time_updates(
            measurements,
            output_t_s,
            t0_s,
            config.max_time_update_step_s,
            &schedules,
        );
        let row_len = nw + ERROR_LEN + 1;
        SmootherRecord {
            noise_indices: noise.iter().map(|(i, _)| *i).collect(),
            t_start_s: Vec::with_capacity(steps),
            t_end_s: Vec::with_capacity(steps),
            phi_top: Vec::with_capacity(steps),
            phi_field: Vec::with_capacity(steps),
            noise_span_s: Vec::with_capacity(steps * nw),
            starred: Vec::with_capacity(starred_rows * row_len),
            dx_hat: Vec::with_capacity(steps),
            initial_dx_hat: [0.0; ERROR_LEN],
            relabeling_c: Vec::with_capacity(if config.relabeled_reset { steps } else { 0 }),
            relabeling: None,
        }
    });
    let relabeling = config
        .relabeled_reset
        .then(|| BodyRelabeling::from_config(config))
        .transpose()?;
    let mut monitor = FaultMonitor::new(config)?;
    let mut filter = Filter {
        dynamics,
        config,
        q_sun,
        q_mag,
        q_hor,
        gate,
        x: *x0,
        r,
        z: ErrorVector::zeros(),
        noise,
        e,
        r_w: DMatrix::zeros(nw, nw),
        z_w: DVector::zeros(nw),
        e_none: NoiseMatrix::zeros_generic(Const::<ERROR_LEN>, Dyn(0)),
        r_w_none: DMatrix::zeros(0, 0),
        z_w_none: DVector::zeros(0),
        noise_lump,
        noise_until_s: [f64::NEG_INFINITY; 2],
        input_span_s: vec![0.0; nw],
        work: TimeUpdateWork::new(),
        simd: householder::Simd::detect(),
        step_hint_s: None,
        relabeling,
        generators: GeneratorCache::default(),
        record,
        stats: RunStats::default(),
    };

    let mut run = FilterRun {
        output_t_s: Vec::with_capacity(output_t_s.len()),
        output_x: Vec::with_capacity(output_t_s.len()),
        output_sigma: Vec::with_capacity(output_t_s.len()),
        residuals: Vec::with_capacity(measurements.iter().map(|m| component_count(m.kind())).sum()),
        ..FilterRun::default()
    };
    let next = measurements.partition_point(|m| m.t_s < t0_s);
    for (index, m) in measurements[..next].iter().enumerate() {
        let components = component_count(m.kind());
        push_refused(
            &mut run.residuals,
            index,
            m,
            MeasurementStatus::BeforeStart,
            components,
        );
    }
    // The output sigmas are the row norms of R⁻¹, which nothing downstream in the recursion
    // reads: a second thread computes them from copies of R while the filter goes on.
    let mut sigmas = Vec::with_capacity(output_t_s.len());
    let mut sigma_error = None;
    let simd = filter.simd;
    let t_s = std::thread::scope(|scope| {
        let record_len = UPPER_TRIANGLE_LEN;
        let mut to_sigmas = Offload::spawn(scope, SIGMA_CHUNK, record_len, |chunk: &Chunk<_>| {
            for (omega_rad_s, r) in chunk.records() {
                // The products' rate sigma is the body-axes rate's.
                let mut r_body_rate = sqrt_info_from_upper_triangle(r);
                rate_error_columns(&mut r_body_rate, omega_rad_s, -1.0);
                match sigmas_from_sqrt_info_with(simd, &r_body_rate) {
                    Ok(sigma) => sigmas.push(std::array::from_fn(|i| sigma[i])),
                    Err(error) => {
                        sigma_error = Some(error);
                        return false;
                    }
                }
            }
            true
        });
        let t_s = run_epochs(
            &mut filter,
            &mut monitor,
            measurements,
            output_t_s,
            t0_s,
            next,
            &mut run,
            &mut to_sigmas,
        );
        to_sigmas.finish();
        t_s
    });
    // A sigma that failed belongs to an output before anything the filter did after it.
    if let Some(error) = sigma_error {
        return Err(error.into());
    }
    let t_s = t_s?;
    run.output_sigma = sigmas;
    run.final_t_s = t_s;
    run.final_x = filter.x.to_array();
    run.final_r = filter.r.transpose().iter().copied().collect();
    run.stats = filter.stats;
    run.record = filter.record.map(|record| SmootherRecord {
        relabeling: filter.relabeling.map(|generator| RecordRelabeling {
            generator,
            final_parts: RelabelingParts::of(&filter.x),
        }),
        ..record
    });
    run.failed_spans = monitor.finish();
    Ok(run)
}

/// Outputs per hand-over to the sigma thread: 128 copies of R's upper triangle (575 kB), so
/// a day's 86 400 outputs take 675 hand-overs rather than one each. Each wakes the worker
/// through the kernel; at 32 a chunk the wake-ups cost the filter 4 % of its day.
const SIGMA_CHUNK: usize = 128;

/// The filter's loop over the epochs from measurement `next` on: time updates, measurement
/// updates and folds, and the outputs (their `R` to `to_sigmas`). Returns the time reached.
#[allow(clippy::too_many_arguments)]
fn run_epochs(
    filter: &mut Filter<'_>,
    monitor: &mut FaultMonitor,
    measurements: &[Measurement],
    output_t_s: &[f64],
    t0_s: f64,
    mut next: usize,
    run: &mut FilterRun,
    to_sigmas: &mut Offload<Vector3<f64>>,
) -> Result<f64, EstimatorError> {
    let max_step_s = filter.config.max_time_update_step_s;
    let mut t_s = t0_s;
    let mut next_output = 0;
    loop {
        let t_next_s = match (measurements.get(next), output_t_s.get(next_output)) {
            (None, None) => break,
            (Some(m), None) => m.t_s,
            (None, Some(&t)) => t,
            (Some(m), Some(&t)) => m.t_s.min(t),
        };
        let updated_in_time = t_next_s > t_s;
        if updated_in_time {
            let span_s = t_next_s - t_s;
            let pieces = (span_s / max_step_s).ceil().max(1.0) as usize;
            let start_s = t_s;
            for k in 1..=pieces {
                let end_s = if k == pieces {
                    t_next_s
                } else {
                    start_s + span_s * k as f64 / pieces as f64
                };
                filter.time_update(t_s, end_s)?;
                t_s = end_s;
            }
        }
        // The epoch: every measurement stamped t_s, then one fold into the reference.
        // A forward scan: the epoch holds a few measurements, and a binary search over the
        // whole remainder would miss the cache at every probe.
        let group_end = next
            + measurements[next..]
                .iter()
                .take_while(|m| m.t_s <= t_s)
                .count();
        if group_end > next {
            filter.stats.epochs += 1;
            let first_row = run.residuals.len();
            let mut any_used = false;
            for (index, m) in measurements.iter().enumerate().take(group_end).skip(next) {
                let kind = m.kind();
                if moon_in_sight(filter, m)? {
                    filter.stats.measurements_rejected += 1;
                    push_refused(&mut run.residuals, index, m, MeasurementStatus::Moon, 1);
                    continue;
                }
                let apply = !monitor.is_failed(kind);
                let residuals = &mut run.residuals;
                let assessed = match filter.predict(m)? {
                    Prediction::Sun(p) => (filter.update(index, m, &p, residuals, apply)?, 2),
                    Prediction::Magnetometer(p) => {
                        (filter.update(index, m, &p, residuals, apply)?, 3)
                    }
                    Prediction::Horizon(p) => (filter.update(index, m, &p, residuals, apply)?, 1),
                    Prediction::Sighting(p) => (filter.update(index, m, &p, residuals, apply)?, 2),
                    Prediction::Refused(status, components) => {
                        filter.stats.measurements_rejected += 1;
                        let wrong_edge = status == MeasurementStatus::RejectedEdge;
                        // Inside a span, a crossing against the prediction is the span's.
                        let shown = if wrong_edge && !apply {
                            MeasurementStatus::FailedSpan
                        } else {
                            status
                        };
                        push_refused(residuals, index, m, shown, components);
                        if wrong_edge {
                            monitor.record(kind, m.t_s, Outcome::WrongEdge);
                        }
                        continue;
                    }
                };
                let (assessment, dof) = assessed;
                any_used |= assessment.used;
                monitor.record(
                    kind,
                    m.t_s,
                    Outcome::Assessed {
                        chi_square: assessment.chi_square,
                        dof,
                        passed: assessment.passed,
                    },
                );
            }
            if any_used {
                let (dx_hat, relabeling_c) = fold_and_reset_relabeled_cached(
                    filter.simd,
                    &mut filter.x,
                    &mut filter.r,
                    &mut filter.z,
                    filter
                        .relabeling
                        .as_ref()
                        .map(|g| (g, &mut filter.generators)),
                )?;
                if let Some(record) = filter.record.as_mut() {
                    let dx: [f64; ERROR_LEN] = std::array::from_fn(|i| dx_hat[i]);
                    if updated_in_time {
                        if let Some(last) = record.dx_hat.last_mut() {
                            *last = dx;
                        }
                        if let (Some(last), Some(c)) =
                            (record.relabeling_c.last_mut(), relabeling_c)
                        {
                            *last = std::array::from_fn(|k| c[(k / 3, k % 3)]);
                        }
                    } else {
                        record.initial_dx_hat = dx;
                    }
                }
            }
            postfit(
                filter,
                &measurements[next..group_end],
                &mut run.residuals[first_row..],
            )?;
            next = group_end;
            if let Some(since_s) = monitor.lost(t_s) {
                run.lost = Some(LostFilter {
                    since_s,
                    detected_s: t_s,
                });
                return Ok(t_s);
            }
        }
        while next_output < output_t_s.len() && output_t_s[next_output] <= t_s {
            if to_sigmas
                .push(filter.x.omega_body_rad_s, upper_triangle_columns(&filter.r))
                .is_err()
            {
                // The sigma thread stopped at a singular R; its error is the run's.
                return Ok(t_s);
            }
            run.output_t_s.push(output_t_s[next_output]);
            run.output_x.push(filter.x.to_array());
            next_output += 1;
        }
    }
    Ok(t_s)
}

/// The number of time updates the driver will make (one per piece of each gap between
/// successive distinct event times, measurement epochs and outputs, after `t0_s`) and an
/// upper bound on the starred rows they keep: per schedule `(interval, inputs)` in
/// `schedules`, its inputs at each of its lumps, at most one per interval plus the pieces of
/// the long gaps, which may each start a lump.
fn planned_time_updates(
    measurements: &[Measurement],
    output_t_s: &[f64],
    t0_s: f64,
    max_step_s: f64,
    schedules: &[(f64, usize)],
) -> (usize, usize) {
    let mut times = measurements
        .iter()
        .map(|m| m.t_s)
        .filter(|t| *t >= t0_s)
        .peekable();
    let mut outputs = output_t_s.iter().copied().peekable();
    let (mut t_s, mut count, mut long_pieces) = (t0_s, 0, 0);
    loop {
        let next = match (times.peek(), outputs.peek()) {
            (None, None) => break,
            (Some(&a), None) => a,
            (None, Some(&b)) => b,
            (Some(&a), Some(&b)) => a.min(b),
        };
        if next > t_s {
            let pieces = ((next - t_s) / max_step_s).ceil().max(1.0) as usize;
            count += pieces;
            if pieces > 1 {
                long_pieces += pieces;
            }
            t_s = next;
        }
        while times.peek().is_some_and(|t| *t <= t_s) {
            times.next();
        }
        while outputs.peek().is_some_and(|t| *t <= t_s) {
            outputs.next();
        }
    }
    // Each schedule starts a lump at most once per interval or per long piece.
    let lumps = |interval_s: f64| {
        if interval_s > 0.0 {
            ((t_s - t0_s) / interval_s).ceil() as usize + 1 + long_pieces
        } else {
            count
        }
    };
    let rows = schedules
        .iter()
        .map(|(interval_s, inputs)| count.min(lumps(*interval_s)) * inputs)
        .sum();
    (count, rows)
}
