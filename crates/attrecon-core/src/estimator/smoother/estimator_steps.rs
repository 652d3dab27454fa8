//! The estimator's record ([`RecordView`]) as the sweep's [`Steps`]: the dynamic block of Φ
//! from its six stored rows, the noise inputs that carried noise at each step, the field-model
//! error's decay and the filter's reset blocks, with the relabeled reset's part redone from the
//! reference's parts, which it recovers fold by fold on the way back. docs/models/estimator.md
//! ("What is stored for the smoother") has the layout.

use super::reset::{estimator_reset_inverse_blocks, RelabelingUndo};
use super::sweep::Steps;
use crate::estimator::record::RecordView;
use crate::estimator::relabeling::{BodyRelabeling, Generator, RelabelingParts, RelabelingReset};
use crate::estimator::state::{DX_B_ERR, DYNAMIC_LEN, ERROR_LEN, FIELD_ERROR_LEN, KINEMATIC_LEN};
use crate::estimator::EstimatorError;
use nalgebra::Matrix3;

/// The estimator's record as [`Steps`]: Φ = blockdiag(Φ_d, I) with Φ_d's last four rows
/// `[0 0 I 0; 0 0 0 1]`, E selecting the noise indices, and the filter's reset blocks.
pub(super) struct EstimatorSteps<'a> {
    record: RecordView<'a>,
    /// Where each step's starred rows start in `record.starred`, and where the last ends.
    starred_start: Vec<usize>,
    /// With the relabeled reset: its generator, the reference's parts after the fold of the
    /// step the sweep reaches next and their generator.
    relabeling: Option<(BodyRelabeling, RelabelingParts, Generator)>,
}

impl<'a> EstimatorSteps<'a> {
    pub(super) fn new(record: RecordView<'a>) -> Self {
        let row_len = record.noise_indices.len() + ERROR_LEN + 1;
        let steps = record.t_end_s.len();
        let mut starred_start = Vec::with_capacity(steps + 1);
        let mut next = 0;
        starred_start.push(next);
        for k in 0..steps {
            next += starred_row_count(&record, k) * row_len;
            starred_start.push(next);
        }
        let relabeling = record.relabeling.map(|r| {
            let v = r.generator.generator(&r.final_parts);
            (r.generator, r.final_parts, v)
        });
        Self {
            record,
            starred_start,
            relabeling,
        }
    }
}

/// How many noise inputs carried noise at step `k`: the starred rows the record keeps for it.
pub(super) fn starred_row_count(record: &RecordView<'_>, k: usize) -> usize {
    let nw = record.noise_indices.len();
    record.noise_span_s[k * nw..(k + 1) * nw]
        .iter()
        .filter(|span| **span > 0.0)
        .count()
}

impl Steps for EstimatorSteps<'_> {
    fn state_len(&self) -> usize {
        ERROR_LEN
    }

    fn noise_len(&self) -> usize {
        self.record.noise_indices.len()
    }

    fn dynamic_len(&self) -> usize {
        DYNAMIC_LEN
    }

    fn general_transition_rows(&self) -> usize {
        KINEMATIC_LEN
    }

    fn len(&self) -> usize {
        self.record.t_end_s.len()
    }

    fn transition(&self, k: usize, phi_dyn: &mut [f64]) {
        let top_len = KINEMATIC_LEN * DYNAMIC_LEN;
        phi_dyn[..top_len].copy_from_slice(&self.record.phi_top[k * top_len..(k + 1) * top_len]);
        phi_dyn[top_len..].fill(0.0);
        for i in KINEMATIC_LEN..DYNAMIC_LEN {
            phi_dyn[i * DYNAMIC_LEN + i] = 1.0;
        }
    }

    fn noise_entries(&self, k: usize, entries: &mut Vec<(usize, usize, f64)>) {
        entries.clear();
        let nw = self.record.noise_indices.len();
        let spans = &self.record.noise_span_s[k * nw..(k + 1) * nw];
        for (column, (&index, span)) in self.record.noise_indices.iter().zip(spans).enumerate() {
            if *span > 0.0 {
                entries.push((index, column, 1.0));
            }
        }
    }

    fn starred(&self, k: usize) -> &[f64] {
        &self.record.starred[self.starred_start[k]..self.starred_start[k + 1]]
    }

    fn starred_inputs(&self, k: usize, inputs: &mut Vec<usize>) {
        let nw = self.record.noise_indices.len();
        let spans = &self.record.noise_span_s[k * nw..(k + 1) * nw];
        inputs.clear();
        inputs.extend((0..nw).filter(|&j| spans[j] > 0.0));
    }

    fn reset(
        &mut self,
        k: usize,
        inverse_blocks: &mut Vec<(usize, Matrix3<f64>)>,
        relabeling: &mut Option<RelabelingUndo>,
    ) -> Result<&[f64], EstimatorError> {
        let dx_hat = &self.record.dx_hat[k * ERROR_LEN..(k + 1) * ERROR_LEN];
        estimator_reset_inverse_blocks(dx_hat, inverse_blocks);
        *relabeling = None;
        // A step without measurements had no fold.
        if let Some((generator, parts, v_after)) = self.relabeling.as_mut() {
            if dx_hat.iter().any(|v| *v != 0.0) {
                let before = parts.before_fold(dx_hat);
                let v_before = generator.generator(&before);
                let c = Matrix3::from_row_slice(&self.record.relabeling_c[9 * k..9 * k + 9]);
                *relabeling = Some(RelabelingUndo::new(RelabelingReset::with_inverse_blocks(
                    &v_before,
                    v_after,
                    inverse_blocks,
                    &c,
                ))?);
                (*parts, *v_after) = (before, v_before);
            }
        }
        Ok(dx_hat)
    }

    fn decay(&self, k: usize) -> Option<(usize, usize, f64)> {
        let phi = self.record.phi_field[k];
        (phi != 1.0).then_some((DX_B_ERR, FIELD_ERROR_LEN, phi))
    }
}
