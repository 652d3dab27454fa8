//! A general linear record for the smoother ([`LinearRecord`]: general Φ and G, optional
//! resets with arbitrary 3 x 3 blocks) and its smoothed estimates ([`smooth_linear`]): for the
//! tests against a covariance-form smoother and for the binding's `srif_smooth`.

use super::check::triangularize_info;
use super::reset::{inverse_blocks, RelabelingUndo};
use super::sweep::{sweep, Steps};
use crate::estimator::EstimatorError;
use crate::householder;
use nalgebra::{DMatrix, DVector, Dyn, Matrix, Matrix3, Storage};

/// A linear system's forward record for [`smooth_linear`]: per step `Φ` (n x n, general),
/// `E = Φ⁻¹ G` and the starred rows of the SRIF time update, and optionally the reset at the
/// step's end (`x⁻ = dx_hat + M x⁺`, `M` the identity outside 3 x 3 blocks).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinearRecord {
    state_len: usize,
    noise_len: usize,
    /// Row-major n x n per step.
    phi: Vec<f64>,
    /// Row-major n x nw per step.
    e: Vec<f64>,
    /// Row-major nw x (nw + n + 1) per step.
    starred: Vec<f64>,
    dx_hat: Vec<f64>,
    /// Blocks of `M⁻¹` per step (inverted once here rather than in every sweep).
    blocks: Vec<Vec<(usize, Matrix3<f64>)>>,
}

impl LinearRecord {
    pub fn new(state_len: usize, noise_len: usize) -> Self {
        Self {
            state_len,
            noise_len,
            ..Self::default()
        }
    }

    pub fn len(&self) -> usize {
        self.blocks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }

    /// Appends a step `x_{k+1} = Φ (x_k + E w_k)` with the starred rows its time update left
    /// (`TimeUpdateWork::starred`), without a reset.
    pub fn push_step<S: Storage<f64, Dyn, Dyn>>(
        &mut self,
        phi: &DMatrix<f64>,
        phi_inv_g: &DMatrix<f64>,
        starred: &Matrix<f64, Dyn, Dyn, S>,
    ) -> Result<(), EstimatorError> {
        let (n, nw) = (self.state_len, self.noise_len);
        let bad = |what: &str, shape: (usize, usize), expected: (usize, usize)| {
            Err(EstimatorError::Input(format!(
                "{what} of step {} has shape {shape:?}; expected {expected:?}",
                self.len()
            )))
        };
        if phi.shape() != (n, n) {
            return bad("phi", phi.shape(), (n, n));
        }
        if phi_inv_g.shape() != (n, nw) {
            return bad("phi_inv_g", phi_inv_g.shape(), (n, nw));
        }
        if starred.shape() != (nw, nw + n + 1) {
            return bad("the starred rows", starred.shape(), (nw, nw + n + 1));
        }
        let finite = phi.iter().chain(phi_inv_g.iter()).chain(starred.iter());
        if finite.into_iter().any(|v| !v.is_finite()) {
            return Err(EstimatorError::Input(format!(
                "step {} holds a number that is not finite; expected finite phi, g and starred \
                 rows",
                self.len()
            )));
        }
        // nalgebra stores columns: the transpose's storage is the row-major order.
        self.phi.extend_from_slice(phi.transpose().as_slice());
        self.e.extend_from_slice(phi_inv_g.transpose().as_slice());
        for i in 0..nw {
            self.starred.extend(starred.row(i).iter());
        }
        self.dx_hat.extend(std::iter::repeat_n(0.0, n));
        self.blocks.push(Vec::new());
        Ok(())
    }

    /// [`LinearRecord::push_step`] for `x_{k+1} = Φ x_k + G w_k`: solves for `E = Φ⁻¹ G`.
    pub fn push_step_general<S: Storage<f64, Dyn, Dyn>>(
        &mut self,
        phi: &DMatrix<f64>,
        g: &DMatrix<f64>,
        starred: &Matrix<f64, Dyn, Dyn, S>,
    ) -> Result<(), EstimatorError> {
        let n = self.state_len;
        if phi.shape() != (n, n) || g.nrows() != n {
            return Err(EstimatorError::Input(format!(
                "phi ({}, {}) and g ({}, {}) of step {}; expected ({n}, {n}) and ({n}, nw)",
                phi.nrows(),
                phi.ncols(),
                g.nrows(),
                g.ncols(),
                self.len()
            )));
        }
        let e = phi.clone().lu().solve(g).ok_or_else(|| {
            EstimatorError::Input(format!(
                "phi of step {} is singular; expected an invertible transition matrix",
                self.len()
            ))
        })?;
        self.push_step(phi, &e, starred)
    }

    /// Sets the reset at the end of the last step: `x⁻ = dx_hat + M x⁺`, `M` the identity
    /// outside `blocks` (first index, 3 x 3 block; disjoint, invertible).
    pub fn set_reset(
        &mut self,
        dx_hat: &DVector<f64>,
        blocks: &[(usize, Matrix3<f64>)],
    ) -> Result<(), EstimatorError> {
        let n = self.state_len;
        let k = self.len().checked_sub(1).ok_or_else(|| {
            EstimatorError::Input("set_reset before any step; expected a step first".to_string())
        })?;
        if dx_hat.len() != n || dx_hat.iter().any(|v| !v.is_finite()) {
            return Err(EstimatorError::Input(format!(
                "dx_hat has length {} or a non-finite number; expected {n} finite numbers",
                dx_hat.len()
            )));
        }
        let mut used = vec![false; n];
        for (offset, _) in blocks {
            let range = *offset..offset + 3;
            if range.end > n || used[range.clone()].iter().any(|u| *u) {
                return Err(EstimatorError::Input(format!(
                    "the reset block at {offset} is outside the {n} states or overlaps another; \
                     expected disjoint 3 x 3 blocks"
                )));
            }
            used[range].fill(true);
        }
        let inverse = inverse_blocks(blocks, n)?;
        self.dx_hat[k * n..(k + 1) * n].copy_from_slice(dx_hat.as_slice());
        self.blocks[k] = inverse;
        Ok(())
    }
}

// On a shared reference: the linear record's resets are stored whole, so the sweep only reads it.
impl Steps for &LinearRecord {
    fn state_len(&self) -> usize {
        self.state_len
    }

    fn noise_len(&self) -> usize {
        self.noise_len
    }

    fn dynamic_len(&self) -> usize {
        self.state_len
    }

    fn len(&self) -> usize {
        self.blocks.len()
    }

    fn transition(&self, k: usize, phi_dyn: &mut [f64]) {
        let size = self.state_len * self.state_len;
        phi_dyn.copy_from_slice(&self.phi[k * size..(k + 1) * size]);
    }

    fn noise_entries(&self, k: usize, entries: &mut Vec<(usize, usize, f64)>) {
        let nw = self.noise_len;
        let size = self.state_len * nw;
        entries.clear();
        for (at, &value) in self.e[k * size..(k + 1) * size].iter().enumerate() {
            if value != 0.0 {
                entries.push((at / nw, at % nw, value));
            }
        }
    }

    fn starred(&self, k: usize) -> &[f64] {
        let size = self.noise_len * (self.noise_len + self.state_len + 1);
        &self.starred[k * size..(k + 1) * size]
    }

    fn starred_inputs(&self, _k: usize, inputs: &mut Vec<usize>) {
        inputs.clear();
        inputs.extend(0..self.noise_len);
    }

    fn reset(
        &mut self,
        k: usize,
        inverse_blocks: &mut Vec<(usize, Matrix3<f64>)>,
        relabeling: &mut Option<RelabelingUndo>,
    ) -> Result<&[f64], EstimatorError> {
        inverse_blocks.clear();
        inverse_blocks.extend_from_slice(&self.blocks[k]);
        *relabeling = None;
        Ok(&self.dx_hat[k * self.state_len..(k + 1) * self.state_len])
    }
}

/// Smoothed estimates and covariances of a linear record, one per epoch `0 ..= N`.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearSmoothed {
    pub x: Vec<DVector<f64>>,
    pub covariance: Vec<DMatrix<f64>>,
}

/// Smooths a [`LinearRecord`] from the filter's final `[R | z]` (at epoch N, after its reset).
/// Epoch `j`'s estimate is about the error after that epoch's reset.
pub fn smooth_linear(
    record: &LinearRecord,
    final_r: &DMatrix<f64>,
    final_z: &DVector<f64>,
) -> Result<LinearSmoothed, EstimatorError> {
    let n = record.state_len;
    if final_r.shape() != (n, n) || final_z.len() != n {
        return Err(EstimatorError::Input(format!(
            "final_r has shape {:?} and final_z length {}; expected ({n}, {n}) and {n}",
            final_r.shape(),
            final_z.len()
        )));
    }
    let mut r = final_r.clone();
    let mut z = final_z.clone();
    triangularize_info(&mut r, &mut z)?;
    let epochs = record.len() + 1;
    let mut out = LinearSmoothed {
        x: vec![DVector::zeros(n); epochs],
        covariance: vec![DMatrix::zeros(n, n); epochs],
    };
    let mut steps = record;
    sweep(&mut steps, &r, &z, |j, array| {
        let (r, mut x) = array.to_parts();
        householder::solve_upper_triangular_in_place(&r, &mut x)?;
        householder::covariance_from_sqrt_info(&r, &mut out.covariance[j])?;
        out.x[j] = x;
        Ok(())
    })?;
    Ok(out)
}
