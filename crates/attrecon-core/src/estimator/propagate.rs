//! Prediction without measurements: the reference propagated with the filter's dynamics from
//! one state to output times, with the transition matrix of the error state's dynamic block
//! ([`propagate_states`]) and the whole error state's built from it
//! ([`error_state_transition`]), and the state at any time from a set of solution epochs
//! ([`propagate_from_epochs`]). docs/models/estimator.md ("Dynamics and variational
//! equations", "Field-model error") has the maths.

use super::config::{EstimatorConfig, FieldErrorModel};
use super::dynamics::{
    check_output_times, CoilSchedule, FilterDynamics, FilterEnvironment, PropagationStats,
};
use super::state::{
    DynamicTransition, ReferenceState, DX_B_ERR, DYNAMIC_LEN, ERROR_LEN, FIELD_ERROR_LEN,
};
use super::EstimatorError;
use nalgebra::SMatrix;

/// The reference propagated from `(t0_s, x0)` to each of `output_t_s` (non-decreasing, none
/// before `t0_s`) with the filter dynamics, and the transition matrix of the whole error
/// state's dynamic block from `t0_s` to each ([`error_state_transition`] makes the whole
/// error state's).
pub fn propagate_states(
    environment: &FilterEnvironment,
    coils: &CoilSchedule,
    config: &EstimatorConfig,
    x0: &ReferenceState,
    t0_s: f64,
    output_t_s: &[f64],
) -> Result<Vec<(ReferenceState, DynamicTransition)>, EstimatorError> {
    let dynamics = FilterDynamics::new(config, environment, coils)?;
    check_output_times(output_t_s, t0_s)?;
    let mut out = Vec::with_capacity(output_t_s.len());
    let (mut x, mut t_s, mut phi) = (*x0, t0_s, DynamicTransition::identity());
    let mut hint = None;
    let mut stats = PropagationStats::default();
    for &t in output_t_s {
        if t > t_s {
            let (x_next, step_phi) =
                dynamics.propagate_with_transition(&x, t_s, t, &mut hint, &mut stats)?;
            x = x_next;
            phi = step_phi * phi;
            t_s = t;
        }
        out.push((x, phi));
    }
    Ok(out)
}

/// The whole error state's transition matrix over `dt_s` from its dynamic block `dynamic`
/// (as [`propagate_states`] gives it): `blockdiag(Φ_d, φ I, I)`, with the field-model error's
/// `φ = field.transition(dt_s)` (1 when it is off) and the identity on the calibration block.
pub fn error_state_transition(
    dynamic: &DynamicTransition,
    field: &FieldErrorModel,
    dt_s: f64,
) -> SMatrix<f64, ERROR_LEN, ERROR_LEN> {
    let mut phi = SMatrix::<f64, ERROR_LEN, ERROR_LEN>::identity();
    phi.fixed_view_mut::<DYNAMIC_LEN, DYNAMIC_LEN>(0, 0)
        .copy_from(dynamic);
    let phi_field = field.transition(dt_s);
    for i in DX_B_ERR..DX_B_ERR + FIELD_ERROR_LEN {
        phi[(i, i)] = phi_field;
    }
    phi
}

/// The state at each of `output_t_s` (non-decreasing), each propagated from the latest of
/// the solution epochs `(epoch_t_s[k], epoch_states[k])` (increasing times) at or before it:
/// the attitude at any time. Each epoch's outputs come from one integration's dense output,
/// and the epochs are shared between two threads (they are independent).
pub fn propagate_from_epochs(
    environment: &FilterEnvironment,
    coils: &CoilSchedule,
    config: &EstimatorConfig,
    epoch_t_s: &[f64],
    epoch_states: &[ReferenceState],
    output_t_s: &[f64],
) -> Result<Vec<ReferenceState>, EstimatorError> {
    let dynamics = FilterDynamics::new(config, environment, coils)?;
    if epoch_t_s.len() != epoch_states.len() || epoch_t_s.is_empty() {
        return Err(EstimatorError::Input(format!(
            "{} epoch times and {} epoch states; expected as many of each, at least one",
            epoch_t_s.len(),
            epoch_states.len()
        )));
    }
    let increasing = |k: usize| epoch_t_s[k] > epoch_t_s[k - 1] && epoch_t_s[k].is_finite();
    if let Some(k) = (1..epoch_t_s.len()).find(|&k| !increasing(k)) {
        return Err(EstimatorError::Input(format!(
            "epoch_t_s[{k}] = {} s does not follow {} s; expected increasing finite epoch times",
            epoch_t_s[k],
            epoch_t_s[k - 1]
        )));
    }
    if !epoch_t_s[0].is_finite() {
        return Err(EstimatorError::Input(format!(
            "epoch_t_s[0] is {} s; expected finite epoch times",
            epoch_t_s[0]
        )));
    }
    check_output_times(output_t_s, epoch_t_s[0])?;
    // The outputs by epoch: [start, end) of each epoch's run of outputs.
    let mut runs: Vec<(usize, usize, usize)> = Vec::new();
    let mut start = 0;
    while start < output_t_s.len() {
        let k = epoch_t_s.partition_point(|&t| t <= output_t_s[start]) - 1;
        let end = match epoch_t_s.get(k + 1) {
            Some(&next_epoch_s) => {
                start + output_t_s[start..].partition_point(|&t| t < next_epoch_s)
            }
            None => output_t_s.len(),
        };
        runs.push((k, start, end));
        start = end;
    }
    let propagate_runs = |runs: &[(usize, usize, usize)]| {
        let mut out = Vec::new();
        let mut stats = PropagationStats::default();
        for &(k, start, end) in runs {
            out.extend(dynamics.propagate_to_times(
                &epoch_states[k],
                epoch_t_s[k],
                &output_t_s[start..end],
                &mut stats,
            )?);
        }
        Ok::<_, EstimatorError>(out)
    };
    let (first_half, second_half) = runs.split_at(runs.len() / 2);
    let (first, rest) = std::thread::scope(|scope| {
        let second = scope.spawn(|| propagate_runs(second_half));
        let first = propagate_runs(first_half);
        let second = second
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (first, second)
    });
    let mut out = first?;
    out.extend(rest?);
    Ok(out)
}
