//! The smoother record: what the forward filter keeps of every time update for the
//! fixed-interval smoother, owned as the filter writes it ([`SmootherRecord`]) and borrowed as
//! the smoother reads it ([`RecordView`], which also reads numpy's buffers in place).
//! docs/models/estimator.md ("What is stored for the smoother") has the layout and its maths.

use super::relabeling::{BodyRelabeling, RelabelingParts};
use super::state::{DYNAMIC_LEN, ERROR_LEN, KINEMATIC_LEN};

/// What the smoother needs to redo the filter's relabeled resets (estimator::relabeling): the
/// generator's constants and the reference's parts after the last fold. Only a fold changes
/// those parts, so the smoother recovers the parts before each fold on its way back
/// ([`RelabelingParts::before_fold`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordRelabeling {
    pub generator: BodyRelabeling,
    pub final_parts: RelabelingParts,
}

/// What the smoother needs, per time update from `t_start_s[k]` to `t_end_s[k]`
/// (`x_{k+1} = Φ_k (x_k + E w_k)`, `E` selecting `noise_indices`):
///
/// * `phi_top[k]`: rows δω, δθ of the dynamic-block Φ, row-major (6 x 10); the other rows
///   are `[0 0 I 0; 0 0 0 1]` and the calibration block the identity;
/// * `phi_field[k]`: the field-model error's transition `exp(-dt/τ)` (1 when off), the same
///   on its three axes: Φ's diagonal block after the dynamic one is `phi_field[k] I`;
/// * `noise_span_s[k * nw + j]`: the span whose process noise entered through input `j` at
///   step `k` (s; 0 where the input's lump was not due, see
///   [`EstimatorConfig::process_noise_interval_s`] and
///   [`EstimatorConfig::field_error_noise_interval_s`]); `E`'s column `j` is zero then;
/// * `starred`: for each step, in order, the rows `[R_w* | R_wx* | z_w*]` (`nw + 33 + 1`
///   numbers each, row-major) of the noise inputs that carried noise there, in input order;
///   an input without noise that step would have the row `[e_j | 0 | 0]`, which is not kept,
///   and a step without noise has none (its `w_k` is empty).
///   The field-model error's noise inputs are scaled so that `E` stays a selection:
///   `w = Φ⁻¹ G w_true`, variance `σ² (1 − φ_span²) / φ²` (`φ` the step's decay, `φ_span`
///   the span's);
/// * `dx_hat[k]`: the correction folded into the reference at `t_end_s[k]` (zero when there
///   was no measurement). The starred rows refer to the error about the reference before that
///   correction; the smoothed error at `t_end_s[k]` about the reference after it maps back
///   through `δx⁻ = J⁻¹ δx⁺ + dx_hat` (the reset Jacobian of docs/models/estimator.md). The
///   reference itself is not kept: at an output epoch it is the filter's output state, which
///   is all the smoother reads it for;
/// * `relabeling`: where the filter's folds used the relabeled reset, what the smoother needs
///   to redo it (`M` above is then `M (I + K Wᵀ)`), and `relabeling_c[k]` the blind
///   direction's change of coordinates of the fold at `t_end_s[k]` (row-major; the identity
///   without a fold; empty without the relabeled reset).
///
/// [`EstimatorConfig::process_noise_interval_s`]: super::EstimatorConfig::process_noise_interval_s
/// [`EstimatorConfig::field_error_noise_interval_s`]: super::EstimatorConfig::field_error_noise_interval_s
#[derive(Clone, Debug, PartialEq)]
pub struct SmootherRecord {
    pub noise_indices: Vec<usize>,
    pub t_start_s: Vec<f64>,
    pub t_end_s: Vec<f64>,
    pub phi_top: Vec<[f64; KINEMATIC_LEN * DYNAMIC_LEN]>,
    pub phi_field: Vec<f64>,
    pub noise_span_s: Vec<f64>,
    pub starred: Vec<f64>,
    pub dx_hat: Vec<[f64; ERROR_LEN]>,
    /// The correction at the start time (measurements at `t0_s`).
    pub initial_dx_hat: [f64; ERROR_LEN],
    pub relabeling_c: Vec<[f64; 9]>,
    pub relabeling: Option<RecordRelabeling>,
}

impl SmootherRecord {
    pub fn len(&self) -> usize {
        self.t_end_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_end_s.is_empty()
    }

    /// Bytes held per time update (for memory budgets), on average over the record.
    pub fn bytes_per_step(&self) -> usize {
        let steps = self.len().max(1);
        8 * (3 + self.noise_indices.len() + KINEMATIC_LEN * DYNAMIC_LEN + ERROR_LEN)
            + 8 * (self.starred.len() + self.relabeling_c.as_flattened().len()) / steps
    }
}

/// The forward record as borrowed slices (row-major, time-major: what
/// `estimator_run(..., keep_record=True)` returns as `record_*` arrays), so the smoother can
/// read numpy's buffers without a copy. Layout per time update `k`: `phi_top` 6 x 16,
/// `phi_field` 1, `noise_span_s` `nw` (one per noise input), `dx_hat` 33, and `starred`
/// `nw + 33 + 1` numbers for each noise input with a positive span (see [`SmootherRecord`]);
/// `relabeling_c` 9 (when `relabeling` is given); `relabeling` as the record's.
#[derive(Clone, Copy, Debug)]
pub struct RecordView<'a> {
    pub noise_indices: &'a [usize],
    pub t_start_s: &'a [f64],
    pub t_end_s: &'a [f64],
    pub phi_top: &'a [f64],
    pub phi_field: &'a [f64],
    pub noise_span_s: &'a [f64],
    pub starred: &'a [f64],
    pub dx_hat: &'a [f64],
    pub relabeling_c: &'a [f64],
    pub relabeling: Option<RecordRelabeling>,
}

impl SmootherRecord {
    /// The record as the smoother reads it.
    pub fn view(&self) -> RecordView<'_> {
        RecordView {
            noise_indices: &self.noise_indices,
            t_start_s: &self.t_start_s,
            t_end_s: &self.t_end_s,
            phi_top: self.phi_top.as_flattened(),
            phi_field: &self.phi_field,
            noise_span_s: &self.noise_span_s,
            starred: &self.starred,
            dx_hat: self.dx_hat.as_flattened(),
            relabeling_c: self.relabeling_c.as_flattened(),
            relabeling: self.relabeling,
        }
    }
}
