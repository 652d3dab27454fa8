//! One day at 1 Hz through the core alone, release build: the truth dynamics with every torque,
//! the filter on the estimator tests' noise-free scenario (without the smoother's record and
//! with 1 deg misalignment priors; with the record and the gauge fixed), and the smoother on
//! the same day with noise. Each is timed over a few runs and reported by its median
//! (benchmarks/README.md says how to run it and where its figures go).
//!
//! `cargo bench -p attrecon-core --bench day [-- RUNS]` (5 runs by default).

#![allow(non_snake_case)]

#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/estimator_scenario.rs"]
mod scenario;
#[path = "../tests/truth_scenario.rs"]
mod truth_scenario;

use attrecon_core::estimator::smoother::smooth_run;
use attrecon_core::estimator::state::ReferenceState;
use attrecon_core::estimator::{run_filter, FilterRun};
use attrecon_core::nalgebra::Vector3;
use attrecon_core::truth::TorqueSelection;
use common::SplitMix64;
use scenario::{
    perturbed_start, Case, CONVERGED_ATTITUDE_DEG, GAUGE_PRIOR_DEG, MISALIGNMENT_PRIOR_DEG,
};
use std::hint::black_box;
use std::time::Instant;
use truth_scenario::{nominal_inertia, orbit_environment, params, times, DAY_S, SPIN_RAD_S};

/// Median, minimum and maximum wall time (s) of `runs` calls of `f`, the median CPU time of
/// the process, and the last result.
fn timed<T>(runs: usize, mut f: impl FnMut() -> T) -> (Timing, T) {
    let mut wall = Vec::with_capacity(runs);
    let mut cpu = Vec::with_capacity(runs);
    let mut last = None;
    for _ in 0..runs {
        let cpu_before = cpu_s();
        let started = Instant::now();
        let out = black_box(f());
        wall.push(started.elapsed().as_secs_f64());
        if let (Some(before), Some(after)) = (cpu_before, cpu_s()) {
            cpu.push(after - before);
        }
        last = Some(out);
    }
    let wall_median = median(&mut wall); // sorts wall
    let timing = Timing {
        median: wall_median,
        min: wall[0],
        max: wall[runs - 1],
        cpu_median: (cpu.len() == runs).then(|| median(&mut cpu)),
        runs,
    };
    (timing, last.expect("at least one run"))
}

/// The median of values, which it sorts.
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let mid = values.len() / 2;
    if values.len() % 2 == 1 {
        values[mid]
    } else {
        0.5 * (values[mid - 1] + values[mid])
    }
}

/// The process's user and system CPU time (s) from /proc/self/stat (Linux, whose USER_HZ
/// there is 100 ticks a second), None elsewhere. On a shared machine it moves far less than
/// the wall time.
fn cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The fields after the command name, which is in parentheses: utime and stime are the
    // 12th and 13th of them.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(ticks as f64 / 100.0)
}

struct Timing {
    median: f64,
    min: f64,
    max: f64,
    cpu_median: Option<f64>,
    runs: usize,
}

impl std::fmt::Display for Timing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "median {:.3} s (min {:.3}, max {:.3}, {} runs)",
            self.median, self.min, self.max, self.runs
        )?;
        match self.cpu_median {
            Some(cpu) => write!(f, ", CPU {cpu:.2} s"),
            None => Ok(()),
        }
    }
}

/// A field of /proc/self/status in kB (Linux).
fn memory_kb(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn filter(c: &Case, misalignment_deg: f64, keep_record: bool) -> FilterRun {
    run_filter(
        &c.environment,
        &c.coils,
        &c.config,
        &c.measurements,
        &perturbed_start(&scenario::truth_start()),
        &scenario::priors(misalignment_deg, 0.0),
        0.0,
        &c.truth.t_s,
        keep_record,
    )
    .expect("the scenario's filter run")
}

fn attitude_errors_deg(
    x: &[[f64; attrecon_core::estimator::state::STATE_LEN]],
    c: &Case,
) -> Vec<f64> {
    x.iter()
        .zip(&c.truth.x)
        .map(|(x, t)| {
            let q = ReferenceState::from_array("x", x).unwrap().q_body_gcrs;
            q.angle_to(&t.q_body_gcrs).to_degrees()
        })
        .collect()
}

fn rms(values: &[f64]) -> f64 {
    (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt()
}

fn truth_day(runs: usize) {
    let env = orbit_environment(DAY_S);
    let p = params(nominal_inertia(), TorqueSelection::ALL);
    let q0 = SplitMix64::new(15).unit_quaternion();
    let omega0 = Vector3::new(0.0005, -0.0003, SPIN_RAD_S);
    let out = times(DAY_S, 1.0);
    let (timing, traj) = timed(runs, || truth_scenario::run(&env, &p, &q0, omega0, &out));
    println!(
        "truth_day: {timing}; 86 401 outputs, every torque; {:?}",
        traj.stats
    );
}

fn filter_day(runs: usize, c: &Case) {
    for (keep_record, misalignment_deg) in
        [(false, MISALIGNMENT_PRIOR_DEG), (true, GAUGE_PRIOR_DEG)]
    {
        let (timing, result) = timed(runs, || filter(c, misalignment_deg, keep_record));
        let stats = &result.stats;
        let final_error_deg = *attitude_errors_deg(&result.output_x, c).last().unwrap();
        println!(
            "filter_day (record {keep_record}, misalignment priors {misalignment_deg} deg): \
             {timing}; {:.2} us per epoch over {} epochs, {} time updates, {} integrator \
             steps, {} Jacobians; final attitude error {final_error_deg:.2e} deg",
            timing.median / stats.epochs as f64 * 1e6,
            stats.epochs,
            stats.time_updates,
            stats.propagation.steps_accepted,
            stats.propagation.jacobian_evaluations,
        );
        // The timed runs must be the working filter: even with the gauge fixed only by the
        // dynamics, a day of noise-free data converges.
        assert!(
            final_error_deg < CONVERGED_ATTITUDE_DEG,
            "{final_error_deg:e}"
        );
    }
}

fn smoother_day(runs: usize, c: &mut Case) {
    let mut rng = SplitMix64::new(307);
    scenario::add_noise(c, || rng.normal());
    let run = filter(c, GAUGE_PRIOR_DEG, true);
    let record = run.record.as_ref().expect("a kept record");
    // Peak resident memory from here on (writing 5 to clear_refs resets VmHWM on Linux).
    let _ = std::fs::write("/proc/self/clear_refs", "5");
    let rss_before_kb = memory_kb("VmRSS:");
    let (timing, smoothed) = timed(runs, || smooth_run(&run).expect("the smoother run"));
    let peak_kb = memory_kb("VmHWM:");
    println!(
        "smoother_day: {timing}; {:.2} us per time update over {}; record {:.1} MB; resident \
         before {rss_before_kb:?} kB, peak while smoothing {peak_kb:?} kB; attitude error RMS \
         filter {:.3e} deg, smoother {:.3e} deg",
        timing.median / record.len() as f64 * 1e6,
        record.len(),
        (record.len() * record.bytes_per_step()) as f64 / 1e6,
        rms(&attitude_errors_deg(&run.output_x, c)),
        rms(&attitude_errors_deg(&smoothed.x, c)),
    );
}

fn main() {
    // `cargo bench` passes `--bench`; a number among the arguments is the count of runs.
    let runs = std::env::args()
        .skip(1)
        .find_map(|a| a.parse::<usize>().ok())
        .unwrap_or(5)
        .max(1);
    truth_day(runs);
    let started = Instant::now();
    let mut c = scenario::case(DAY_S);
    println!(
        "the estimator's day: truth and {} measurements ({} horizon crossings) made in {:.1} s",
        c.measurements.len(),
        c.truth.horizon_count,
        started.elapsed().as_secs_f64()
    );
    filter_day(runs, &c);
    smoother_day(runs, &mut c);
}
