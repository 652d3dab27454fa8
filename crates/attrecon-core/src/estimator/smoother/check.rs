//! The smoother's checks of its input, made before any work: the record as a whole against
//! the output times and the filter's states and sigmas ([`check_record`]), and the final
//! information brought to triangular form ([`triangularize_info`]).

use super::estimator_steps::starred_row_count;
use super::input;
use crate::estimator::record::RecordView;
use crate::estimator::state::{
    ReferenceState, SqrtInfo, DYNAMIC_LEN, ERROR_LEN, ERROR_NAMES, KINEMATIC_LEN, STATE_LEN,
};
use crate::estimator::EstimatorError;
use crate::householder::{self, LinalgError};
use nalgebra::{DMatrix, DVector};

/// Brings `[r | z]` to upper-triangular form (a no-op, bit for bit, when it already is, with a
/// non-negative diagonal) and refuses a singular `r`.
pub(super) fn triangularize_info(
    r: &mut DMatrix<f64>,
    z: &mut DVector<f64>,
) -> Result<(), EstimatorError> {
    let n = r.nrows();
    if r.iter().chain(z.iter()).any(|v| !v.is_finite()) {
        return Err(EstimatorError::Input(
            "final_r or final_z holds a number that is not finite; expected finite numbers"
                .to_string(),
        ));
    }
    let mut array = DMatrix::zeros(n, n + 1);
    array.view_mut((0, 0), (n, n)).copy_from(r);
    array.column_mut(n).copy_from(z);
    householder::triangularize(&mut array, n)?;
    r.copy_from(&array.view((0, 0), (n, n)));
    z.copy_from(&array.column(n));
    if let Some(index) = (0..n).find(|&i| r[(i, i)] == 0.0) {
        return Err(EstimatorError::Linalg(LinalgError::Singular { index }));
    }
    Ok(())
}

/// Position of the first number that fails `ok`. The check runs over blocks of 256 without an
/// early exit inside a block, which the compiler vectorizes (a day's record is 30 million
/// numbers); only a block that fails is searched.
fn first_failing(values: &[f64], ok: impl Fn(f64) -> bool + Copy) -> Option<usize> {
    const BLOCK: usize = 256;
    values.chunks(BLOCK).enumerate().find_map(|(b, block)| {
        let all_ok = block.iter().fold(true, |all, v| all & ok(*v));
        (!all_ok).then(|| b * BLOCK + block.iter().position(|v| !ok(*v)).unwrap_or(0))
    })
}

/// Checks the record as a whole before any work; returns the epoch of each output time.
pub(super) fn check_record(
    record: &RecordView<'_>,
    final_r: &SqrtInfo,
    output_t_s: &[f64],
    filter_x: &[f64],
    filter_sigma: Option<&[f64]>,
) -> Result<Vec<usize>, EstimatorError> {
    let steps = record.t_end_s.len();
    let nw = record.noise_indices.len();
    for (i, &index) in record.noise_indices.iter().enumerate() {
        let previous = i.checked_sub(1).map(|p| record.noise_indices[p]);
        if index >= ERROR_LEN || previous.is_some_and(|p| p >= index) {
            return Err(input(format!(
                "record_noise_indices[{i}] is {index}; expected increasing error-state indices \
                 below {ERROR_LEN}"
            )));
        }
    }
    let lengths = [
        ("record_t_start_s", record.t_start_s.len(), 1),
        ("record_phi_field", record.phi_field.len(), 1),
        (
            "record_phi_top",
            record.phi_top.len(),
            KINEMATIC_LEN * DYNAMIC_LEN,
        ),
        ("record_noise_span_s", record.noise_span_s.len(), nw),
        ("record_dx_hat", record.dx_hat.len(), ERROR_LEN),
    ];
    for (name, len, per_step) in lengths {
        if len != steps * per_step {
            return Err(input(format!(
                "{name} holds {len} numbers; expected {per_step} per time update for the {steps} \
                 time updates of record_t_end_s ({})",
                steps * per_step
            )));
        }
    }
    if let Some(k) = record
        .noise_span_s
        .iter()
        .position(|span| !(*span >= 0.0 && span.is_finite()))
    {
        return Err(input(format!(
            "record_noise_span_s[{}, {}] is {}; expected a finite span >= 0 s",
            k / nw,
            k % nw,
            record.noise_span_s[k]
        )));
    }
    let rows: usize = (0..steps).map(|k| starred_row_count(record, k)).sum();
    let row_len = nw + ERROR_LEN + 1;
    if record.starred.len() != rows * row_len {
        return Err(input(format!(
            "record_starred holds {} numbers; expected {row_len} for each of the {rows} noise \
             inputs that carried noise at a time update (record_noise_span_s > 0) ({})",
            record.starred.len(),
            rows * row_len
        )));
    }
    for k in 0..steps {
        let (t0, t1) = (record.t_start_s[k], record.t_end_s[k]);
        let joined = k == 0 || t0 == record.t_end_s[k - 1];
        if !(t0.is_finite() && t1.is_finite() && t1 > t0 && joined) {
            return Err(input(format!(
                "time update {k} runs from {t0} s to {t1} s; expected finite times, each update \
                 starting where the previous one ended and ending after it starts"
            )));
        }
    }
    for (name, values) in [
        ("record_phi_top", record.phi_top),
        ("record_phi_field", record.phi_field),
        ("record_starred", record.starred),
        ("record_dx_hat", record.dx_hat),
    ] {
        if let Some(i) = first_failing(values, f64::is_finite) {
            return Err(input(format!(
                "{name} holds {} at flat index {i}; expected finite numbers",
                values[i]
            )));
        }
    }
    if record.relabeling.is_some() && record.relabeling_c.len() != 9 * steps {
        return Err(input(format!(
            "record_relabeling_c holds {} numbers; expected 9 per time update for the {steps} \
             time updates of record_t_end_s ({})",
            record.relabeling_c.len(),
            9 * steps
        )));
    }
    if let Some(i) = first_failing(record.relabeling_c, f64::is_finite) {
        return Err(input(format!(
            "record_relabeling_c holds {} at flat index {i}; expected finite numbers",
            record.relabeling_c[i]
        )));
    }
    if let Some(problem) = record.relabeling.and_then(|r| r.final_parts.problem()) {
        return Err(input(format!(
            "record_relabeling: {problem}; expected the parts of a filter's final reference"
        )));
    }
    if let Some(k) = record
        .phi_field
        .iter()
        .position(|p| !(*p > 0.0 && *p <= 1.0))
    {
        return Err(input(format!(
            "record_phi_field[{k}] is {}; expected a decay factor in (0, 1]",
            record.phi_field[k]
        )));
    }
    if filter_x.len() != output_t_s.len() * STATE_LEN {
        return Err(input(format!(
            "the filter states hold {} numbers; expected {} x {STATE_LEN} (one row per output \
             time)",
            filter_x.len(),
            output_t_s.len()
        )));
    }
    for (k, row) in filter_x.as_chunks::<STATE_LEN>().0.iter().enumerate() {
        // The row's name is only spelled out for the error sentence.
        if ReferenceState::from_array("", row).is_err() {
            ReferenceState::from_array(&format!("x[{k}]"), row)?;
        }
    }
    if final_r.iter().any(|v| !v.is_finite()) {
        return Err(input(format!(
            "final_r holds a number that is not finite; expected a finite ({ERROR_LEN}, \
             {ERROR_LEN}) matrix"
        )));
    }
    if let Some(sigma) = filter_sigma {
        if sigma.len() != output_t_s.len() * ERROR_LEN {
            return Err(input(format!(
                "the filter sigmas hold {} numbers; expected {} x {ERROR_LEN} (one row per \
                 output time)",
                sigma.len(),
                output_t_s.len()
            )));
        }
        if let Some(i) = first_failing(sigma, |s| s > 0.0 && s.is_finite()) {
            return Err(input(format!(
                "filter sigma [{}, {}] ({}) is {}; expected positive finite numbers",
                i / ERROR_LEN,
                i % ERROR_LEN,
                ERROR_NAMES[i % ERROR_LEN],
                sigma[i]
            )));
        }
    }
    let mut epochs = Vec::with_capacity(output_t_s.len());
    let mut previous = f64::NEG_INFINITY;
    for (i, &t) in output_t_s.iter().enumerate() {
        let epoch = if steps == 0 {
            // Without time updates every output is at the start.
            Some(0)
        } else if t == record.t_start_s[0] {
            Some(0)
        } else {
            record
                .t_end_s
                .binary_search_by(|probe| probe.total_cmp(&t))
                .ok()
                .map(|k| k + 1)
        };
        match epoch {
            Some(j) if t >= previous => epochs.push(j),
            _ => {
                return Err(input(format!(
                    "output_t_s[{i}] is {t} s, which is not an epoch of the record at or after \
                     {previous} s; expected the filter's output times (the start or the end of a \
                     time update, non-decreasing)"
                )))
            }
        }
        previous = t;
    }
    Ok(epochs)
}
