//! The fixed-interval smoother over the forward filter's record: Bierman's square-root
//! information smoother (1977, ch. X, p. 216), with the filter's reference resets undone on
//! the way back. docs/models/estimator.md ("Smoother") has the derivation.
//!
//! * this module: the entry points, [`smooth_record`] over a borrowed record and
//!   [`smooth_run`] over a [`FilterRun`], with the output thread;
//! * `sweep`: the backward sweep over any record that reads as steps, its array and its
//!   Householder kernel (the method, step by step, is in its documentation);
//! * `reset`: the filter's reference resets undone on the smoothed information;
//! * `estimator_steps`: the estimator's record as the sweep's steps;
//! * `linear`: a general linear record and its smoother ([`LinearRecord`], [`smooth_linear`]);
//! * `check`: the checks of a record and of the final information before any work;
//! * `outputs`: the smoothed state, sigmas and ratios at an output epoch;
//! * `consistency`: the filter-smoother consistency ratio and its RMS.

mod check;
mod consistency;
mod estimator_steps;
mod linear;
mod outputs;
mod reset;
mod sweep;

// The record view has a module of its own; it stays reachable here.
pub use super::record::RecordView;
pub use consistency::{consistency_ratio, ConsistencyRms, CONSISTENCY_MIN_VARIANCE_FRACTION};
pub use linear::{smooth_linear, LinearRecord, LinearSmoothed};
pub use reset::{estimator_reset_inverse_blocks, undo_reset};

use super::offload::{Chunk, Offload};
use super::run::FilterRun;
use super::state::{SqrtInfo, ERROR_LEN, STATE_LEN};
use super::EstimatorError;
use crate::householder;
use check::{check_record, triangularize_info};
use estimator_steps::EstimatorSteps;
use nalgebra::{DMatrix, DVector};
use outputs::{packed_info_len, smoothed_outputs, OutputEpoch, OUTPUT_CHUNK};
use sweep::sweep;

/// The smoother's products at the filter's output times.
#[derive(Clone, Debug, PartialEq)]
pub struct SmoothedRun {
    pub t_s: Vec<f64>,
    /// Smoothed state `x_f ⊕ δx̂_s`, `x_f` the filter's (quaternions with `w >= 0`).
    pub x: Vec<[f64; STATE_LEN]>,
    /// 1-sigma of the error states, `sqrt(diag(R_s⁻¹ R_s⁻ᵀ))`.
    pub sigma: Vec<[f64; ERROR_LEN]>,
    /// `(x_s − x_f) / sqrt(σ_f² − σ_s²)` per output and state (NaN where unresolved); empty
    /// when no filter sigmas were given.
    pub consistency: Vec<[f64; ERROR_LEN]>,
    /// RMS of `consistency` per state over the outputs (NaN without any ratio).
    pub consistency_rms: [f64; ERROR_LEN],
}

fn input(message: String) -> EstimatorError {
    EstimatorError::Input(message)
}

/// Smooths the filter's record and reports at `output_t_s`, which must be epochs of the record
/// (the filter's own output times are). `final_r` is the filter's final square-root
/// information (its z is zero). `filter_x` is the filter's state at the same outputs
/// (row-major K x 37): the reference at each output epoch (z = 0 after every fold), about
/// which the smoothed error is read, so `x_s = x_f ⊕ δx̂_s`. With `filter_sigma` (the filter's
/// 1-sigma there, K x 33) also the consistency ratios.
///
/// The record is checked as a whole first; the sweep then reads it in place and needs `O(1)`
/// memory besides the outputs. `per_epoch_consistency` keeps the ratios of every output
/// (`K x 33` numbers); without it only their RMS per state is kept.
pub fn smooth_record(
    record: &RecordView<'_>,
    final_r: &SqrtInfo,
    output_t_s: &[f64],
    filter_x: &[f64],
    filter_sigma: Option<&[f64]>,
    per_epoch_consistency: bool,
) -> Result<SmoothedRun, EstimatorError> {
    let epoch_of = check_record(record, final_r, output_t_s, filter_x, filter_sigma)?;
    let mut r = DMatrix::from_column_slice(ERROR_LEN, ERROR_LEN, final_r.as_slice());
    let mut z = DVector::zeros(ERROR_LEN);
    triangularize_info(&mut r, &mut z)?;
    let count = output_t_s.len();
    let mut out = SmoothedRun {
        t_s: output_t_s.to_vec(),
        x: vec![[0.0; STATE_LEN]; count],
        sigma: vec![[0.0; ERROR_LEN]; count],
        consistency: if filter_sigma.is_some() && per_epoch_consistency {
            vec![[f64::NAN; ERROR_LEN]; count]
        } else {
            Vec::new()
        },
        consistency_rms: [f64::NAN; ERROR_LEN],
    };
    let mut rms = ConsistencyRms::new(ERROR_LEN);
    let mut steps = EstimatorSteps::new(*record);
    let x_rows = filter_x.as_chunks::<STATE_LEN>().0;
    // The smoothed outputs (δx̂, sigmas, x ⊕ δx̂, the ratios) are read off each output epoch's
    // [R | z] and feed nothing back into the sweep: a second thread makes them from copies
    // while the sweep goes on. It takes the epochs in the sweep's order, so the ratios' sums
    // add up as before.
    let mut output_error = None;
    let record_len = packed_info_len(ERROR_LEN);
    let simd = householder::Simd::detect();
    let sweep_result = std::thread::scope(|scope| {
        let consume = |chunk: &Chunk<std::ops::Range<usize>>| {
            for (outputs, info) in chunk.records() {
                let epoch = OutputEpoch {
                    outputs: outputs.clone(),
                    info,
                    simd,
                };
                if let Err(error) = smoothed_outputs(
                    &epoch,
                    x_rows,
                    filter_sigma,
                    &mut out.x,
                    &mut out.sigma,
                    &mut out.consistency,
                    &mut rms,
                ) {
                    output_error = Some(error);
                    return false;
                }
            }
            true
        };
        let mut to_outputs = Offload::spawn(scope, OUTPUT_CHUNK, record_len, consume);
        // Outputs are filled from the back as the sweep passes their epochs.
        let mut pending = count;
        let result = sweep(&mut steps, &r, &z, |epoch, info| {
            if pending == 0 || epoch_of[pending - 1] != epoch {
                return Ok(());
            }
            let mut first = pending;
            while first > 0 && epoch_of[first - 1] == epoch {
                first -= 1;
            }
            let outputs = first..pending;
            pending = first;
            to_outputs
                .push(outputs, info.upper_info_rows())
                .map_err(|_| input("the smoother's output thread stopped".to_string()))
        });
        to_outputs.finish();
        result
    });
    // The output thread's error is about an epoch the sweep had passed before anything else.
    if let Some(error) = output_error {
        return Err(error);
    }
    sweep_result?;
    if filter_sigma.is_some() {
        let values = rms.rms();
        out.consistency_rms = std::array::from_fn(|s| values[s]);
    }
    Ok(out)
}

/// Smooths a [`FilterRun`] made with `keep_record`, at its output times, with the consistency
/// ratios against its output sigmas.
pub fn smooth_run(run: &FilterRun) -> Result<SmoothedRun, EstimatorError> {
    let record = run.record.as_ref().ok_or_else(|| {
        input(
            "the filter run has no smoother record; expected a run made with keep_record"
                .to_string(),
        )
    })?;
    if run.final_r.len() != ERROR_LEN * ERROR_LEN {
        return Err(input(format!(
            "final_r holds {} numbers; expected {ERROR_LEN} x {ERROR_LEN}",
            run.final_r.len()
        )));
    }
    let final_r = SqrtInfo::from_row_slice(&run.final_r);
    smooth_record(
        &record.view(),
        &final_r,
        &run.output_t_s,
        run.output_x.as_flattened(),
        Some(run.output_sigma.as_flattened()),
        true,
    )
}
