//! The filter's model of the attitude dynamics and its variational equations.
//!
//! This is the estimator's own model, separate from the truth simulator by design (it shares
//! only the low-level helpers: quaternion algebra, the torque formulas, the integrator and the
//! grid interpolation):
//!
//! * `I dω/dt = -ω x (I ω) + τ_gg + τ_eddy + τ_coil + n_d`, with
//!   `τ_gg = 3 μ / |r|^3 n x (I n)`, `n = A r / |r|`; `τ_eddy = k_e (ω x b) x b`;
//!   `τ_coil = m_cmd x b`, `b = A B_gcrs` in tesla; `I` the nominal inertia from configuration
//!   plus the state's inertia error `δI`;
//! * `dq/dt = 1/2 Ω(ω) q`;
//! * n_d, k_e and δI constant between updates (random walks enter as process noise);
//! * the field-model error `b_err` decays as `exp(-dt/τ)` (its mean under the Gauss-Markov
//!   model); the torques keep using the model field from the grid, without `b_err`: the
//!   eddy and coil torques change by ~1e-3 of themselves for a 50 nT error on ~30 000 nT,
//!   far inside the disturbance walk, and leaving them out keeps the dynamic block
//!   independent of the field error.
//!
//! Linearized about the reference, the dynamic error block `[δω, δθ, δn_d, δk_e, δI]` obeys
//!
//! ```text
//! I dδω/dt = (-[ω x] I + [(I ω) x] + k_e (b bᵀ - |b|² I)) δω
//!          + (c ([n x] I - [(I n) x]) [n x] + k_e ((b·ω) I + b ωᵀ - 2 ω bᵀ) [b x] + [m x][b x]) δθ
//!          + δn_d + ((ω x b) x b) δk_e + Σ_k (c n x E_k n - ω x E_k ω - E_k dω/dt) δI_k,
//!                                                              c = 3 μ / |r|^3
//! dδθ/dt   = δω - ω x δθ
//! ```
//!
//! (`∂n/∂δθ = [n x]`, `∂b/∂δθ = [b x]` because `A_true = (I - [δθ x]) A_ref`; `E_k` the
//! symmetric basis matrix of inertia element k). The transition matrix Φ of this block has
//! the form `[[Φ_ω], [Φ_θ], [0 0 I 0 0], [0 0 0 1 0], [0 0 0 0 I]]`; only its top six rows are
//! integrated. The reference takes adaptive DOP853 steps (7 numbers, tolerances from the
//! configuration); over each step the top rows follow the linear variational equation by
//! classical Runge-Kutta in substeps of at most [`TRANSITION_SUBSTEP_S`], with the rate
//! Jacobian evaluated on the step's dense output (5 Jacobians a second instead of the 13
//! that integrating the 103 numbers together with DOP853 took). The
//! propagation stops at every coil switch and composes the pieces, so no integration step
//! straddles a jump of the commanded dipole. Here `δω` is the body-axes difference; the
//! transition is then expressed in the filter's rate error (state module) by
//! `to_invariant_rate_error`.

// Unit symbols keep their case in names (`b_body_T`, `N_m`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use super::config::FieldErrorModel;
use super::state::{
    DynamicTransition, ReferenceState, DYNAMIC_LEN, INERTIA_ERROR_LEN, KINEMATIC_LEN,
};
use super::{EstimatorConfig, EstimatorError};
use crate::integrator::{DenseOutput, Dop853, Dop853Options, IntegrationStats, OdeSystem};
use crate::interp::{HermiteColumn, InterpError, UniformGrid};
use crate::quaternion::{skew, Quaternion};
use crate::torques::{
    eddy_current_torque_body_N_m, gravity_gradient_torque_body_N_m,
    magnetic_dipole_torque_body_N_m, EARTH_MU_M3_S2, METRES_PER_KILOMETRE, TESLA_PER_NANOTESLA,
};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3, Vector6};
use std::ops::{AddAssign, SubAssign};

/// The time-only inputs of the filter dynamics on a uniform grid: position (its rate is the
/// velocity) and geomagnetic field (with its rate), both cubic Hermite as in
/// [`crate::interp`]; the velocity itself linearly between its nodes (it only scales the
/// horizon sensor's noise).
#[derive(Clone, Debug, PartialEq)]
pub struct FilterEnvironment {
    grid: UniformGrid,
    position: HermiteColumn<3>,
    field: HermiteColumn<3>,
    velocity_gcrs_km_s: Vec<[f64; 3]>,
}

/// The environment at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterEnvironmentSample {
    pub r_gcrs_km: Vector3<f64>,
    pub v_gcrs_km_s: Vector3<f64>,
    pub b_gcrs_nT: Vector3<f64>,
}

impl FilterEnvironment {
    /// One row per point of `grid` in each column, all finite.
    pub fn new(
        grid: UniformGrid,
        r_gcrs_km: Vec<[f64; 3]>,
        v_gcrs_km_s: Vec<[f64; 3]>,
        b_gcrs_nT: Vec<[f64; 3]>,
        b_rate_gcrs_nT_s: Vec<[f64; 3]>,
    ) -> Result<Self, InterpError> {
        let position = HermiteColumn::new(
            &grid,
            ("r_gcrs_km", "v_gcrs_km_s"),
            r_gcrs_km,
            v_gcrs_km_s.clone(),
        )?;
        let field = HermiteColumn::new(
            &grid,
            ("b_gcrs_nT", "b_rate_gcrs_nT_s"),
            b_gcrs_nT,
            b_rate_gcrs_nT_s,
        )?;
        Ok(Self {
            grid,
            position,
            field,
            velocity_gcrs_km_s: v_gcrs_km_s,
        })
    }

    pub fn grid(&self) -> &UniformGrid {
        &self.grid
    }

    /// Position and field at `t_s` (what the torques need).
    pub fn position_field(&self, t_s: f64) -> Result<(Vector3<f64>, Vector3<f64>), InterpError> {
        let p = self.grid.locate(t_s)?;
        Ok((
            Vector3::from(self.position.at(&p)),
            Vector3::from(self.field.at(&p)),
        ))
    }

    /// Everything at `t_s`.
    pub fn sample(&self, t_s: f64) -> Result<FilterEnvironmentSample, InterpError> {
        let p = self.grid.locate(t_s)?;
        let (v0, v1) = (
            Vector3::from(self.velocity_gcrs_km_s[p.k]),
            Vector3::from(self.velocity_gcrs_km_s[p.k + 1]),
        );
        Ok(FilterEnvironmentSample {
            r_gcrs_km: Vector3::from(self.position.at(&p)),
            v_gcrs_km_s: v0 + (v1 - v0) * p.s,
            b_gcrs_nT: Vector3::from(self.field.at(&p)),
        })
    }
}

/// From `t_start_s` until the next command, the coils' total dipole is `dipole_body_A_m2`;
/// before the first command it is zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoilCommand {
    pub t_start_s: f64,
    pub dipole_body_A_m2: Vector3<f64>,
}

/// The commanded coil dipole schedule from telemetry: piecewise constant, strictly increasing
/// start times.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CoilSchedule {
    commands: Vec<CoilCommand>,
}

impl CoilSchedule {
    /// Checks that the start times are finite and strictly increasing and the dipoles finite.
    pub fn new(commands: Vec<CoilCommand>) -> Result<Self, EstimatorError> {
        let mut previous_s = f64::NEG_INFINITY;
        for (i, c) in commands.iter().enumerate() {
            if !(c.t_start_s.is_finite() && c.t_start_s > previous_s) {
                return Err(EstimatorError::Input(format!(
                    "coil_t_s[{i}] is {} s; expected finite switch times in strictly \
                     increasing order",
                    c.t_start_s
                )));
            }
            if c.dipole_body_A_m2.iter().any(|v| !v.is_finite()) {
                return Err(EstimatorError::Input(format!(
                    "coil_dipole_body_A_m2[{i}] is {:?} A m^2; expected finite numbers",
                    c.dipole_body_A_m2.as_slice()
                )));
            }
            previous_s = c.t_start_s;
        }
        Ok(Self { commands })
    }

    /// The dipole in force at `t_s` (at a switch time, the new one).
    pub fn dipole_at(&self, t_s: f64) -> Vector3<f64> {
        match self.commands.partition_point(|c| c.t_start_s <= t_s) {
            0 => Vector3::zeros(),
            n => self.commands[n - 1].dipole_body_A_m2,
        }
    }

    /// The first switch strictly after `t_s`, if any.
    pub fn next_switch_after(&self, t_s: f64) -> Option<f64> {
        let n = self.commands.partition_point(|c| c.t_start_s <= t_s);
        self.commands.get(n).map(|c| c.t_start_s)
    }
}

/// The partial derivatives of `dω/dt` (already multiplied by `I^-1`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateJacobian {
    pub d_omega: Matrix3<f64>,
    pub d_theta: Matrix3<f64>,
    /// With respect to k_e (the n_d derivative is `I^-1` itself).
    pub d_k_e: Vector3<f64>,
    /// With respect to the inertia error (xx, yy, zz, xy, xz, yz).
    pub d_inertia: SMatrix<f64, 3, INERTIA_ERROR_LEN>,
}

/// The (row, column) of inertia element `k` (xx, yy, zz, xy, xz, yz).
pub(crate) const INERTIA_PAIRS: [(usize, usize); INERTIA_ERROR_LEN] =
    [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];

/// The symmetric basis matrix `E_k` of inertia element `k`.
fn inertia_basis(k: usize) -> Matrix3<f64> {
    let (i, j) = INERTIA_PAIRS[k];
    let mut e = Matrix3::zeros();
    e[(i, j)] = 1.0;
    e[(j, i)] = 1.0;
    e
}

/// `E_k v` without forming `E_k`: `v_j` at row `i` and `v_i` at row `j`.
fn inertia_basis_times(k: usize, v: &Vector3<f64>) -> Vector3<f64> {
    let (i, j) = INERTIA_PAIRS[k];
    let mut out = Vector3::zeros();
    out[i] = v[j];
    out[j] = v[i];
    out
}

/// The inertia the dynamics use, the nominal plus the estimated error, with its inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyInertia {
    pub matrix_kg_m2: Matrix3<f64>,
    pub inverse: Matrix3<f64>,
}

impl BodyInertia {
    /// `None` if the sum is singular (an inertia error as large as the inertia).
    pub fn with_error(nominal_kg_m2: &Matrix3<f64>, error_kg_m2: &Vector6<f64>) -> Option<Self> {
        let matrix_kg_m2 = (0..INERTIA_ERROR_LEN)
            .fold(*nominal_kg_m2, |m, k| m + inertia_basis(k) * error_kg_m2[k]);
        let inverse = matrix_kg_m2.try_inverse()?;
        Some(Self {
            matrix_kg_m2,
            inverse,
        })
    }
}

/// The filter's dynamics: the nominal rigid body and the environment it flies through.
#[derive(Clone, Debug)]
pub struct FilterDynamics<'a> {
    environment: &'a FilterEnvironment,
    coils: &'a CoilSchedule,
    /// The nominal inertia; the estimated error adds to it ([`BodyInertia::with_error`]).
    inertia_body_kg_m2: Matrix3<f64>,
    /// Its inverse, which turns the disturbance torque into angular acceleration.
    nominal_inverse: Matrix3<f64>,
    options: Dop853Options,
    field_error: FieldErrorModel,
}

/// Counts of the work done by propagations.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PropagationStats {
    pub propagations: usize,
    pub steps_accepted: usize,
    pub steps_rejected: usize,
    /// Evaluations of the reference's right-hand side (the integrator's stages).
    pub derivative_evaluations: usize,
    /// Evaluations of the rate Jacobian for the transition matrix.
    pub jacobian_evaluations: usize,
}

impl PropagationStats {
    fn add(&mut self, s: &IntegrationStats) {
        self.steps_accepted += s.accepted_steps;
        self.steps_rejected += s.rejected_steps;
        self.derivative_evaluations += s.evaluations;
    }
}

impl<'a> FilterDynamics<'a> {
    /// Validates the configuration; the inertia must be invertible (it is positive definite).
    pub fn new(
        config: &EstimatorConfig,
        environment: &'a FilterEnvironment,
        coils: &'a CoilSchedule,
    ) -> Result<Self, EstimatorError> {
        config.validate()?;
        let inertia = (config.inertia_body_kg_m2 + config.inertia_body_kg_m2.transpose()) * 0.5;
        let nominal_inverse = inertia
            .try_inverse()
            .ok_or_else(|| EstimatorError::Config {
                name: "inertia_body_kg_m2",
                message: "inertia_body_kg_m2 is singular; expected an invertible tensor"
                    .to_string(),
            })?;
        let options = Dop853Options {
            rtol: config.integrator_rtol,
            atol: config.integrator_atol,
            ..Dop853Options::default()
        };
        Ok(Self {
            environment,
            coils,
            inertia_body_kg_m2: inertia,
            nominal_inverse,
            options,
            field_error: config.field_error(),
        })
    }

    pub fn environment(&self) -> &FilterEnvironment {
        self.environment
    }

    /// The field-model error process (its transition is not part of the dynamic block).
    pub fn field_error(&self) -> &FieldErrorModel {
        &self.field_error
    }

    pub fn inertia_body_kg_m2(&self) -> &Matrix3<f64> {
        &self.inertia_body_kg_m2
    }

    /// `∂ω̇/∂n_d`: the nominal inertia's inverse.
    pub fn disturbance_gain(&self) -> &Matrix3<f64> {
        &self.nominal_inverse
    }

    /// Replaces the integrator tolerances and step limits (the tests integrate with fixed
    /// steps to take clean finite differences).
    pub fn set_integrator_options(&mut self, options: Dop853Options) {
        self.options = options;
    }

    /// The total torque (N m) and `dω/dt` at `t_s` for attitude `q` (any non-zero norm:
    /// vectors are rotated with `A(q) / |q|^2`, an exact rotation inside a Runge-Kutta stage)
    /// and, when asked, the rate Jacobian, for the body inertia `inertia`.
    #[allow(clippy::too_many_arguments)]
    pub fn angular_acceleration(
        &self,
        inertia: &BodyInertia,
        t_s: f64,
        q_body_gcrs: &Quaternion,
        omega_body_rad_s: &Vector3<f64>,
        n_d_body_N_m: &Vector3<f64>,
        k_e_N_m_s_T2: f64,
        coil_dipole_body_A_m2: &Vector3<f64>,
        with_jacobian: bool,
    ) -> Result<(Vector3<f64>, Option<RateJacobian>), InterpError> {
        let (r_gcrs_km, b_gcrs_nT) = self.environment.position_field(t_s)?;
        let to_body = 1.0 / q_body_gcrs.to_vector4().norm_squared();
        let r_body_m = q_body_gcrs.rotate(&r_gcrs_km) * (to_body * METRES_PER_KILOMETRE);
        let b_body_T = q_body_gcrs.rotate(&b_gcrs_nT) * (to_body * TESLA_PER_NANOTESLA);
        let inv = &inertia.inverse;
        let inertia = &inertia.matrix_kg_m2;
        let omega = omega_body_rad_s;
        let h_body = inertia * omega;
        let torque = gravity_gradient_torque_body_N_m(&r_body_m, inertia)
            + eddy_current_torque_body_N_m(omega, &b_body_T, k_e_N_m_s_T2)
            + magnetic_dipole_torque_body_N_m(coil_dipole_body_A_m2, &b_body_T);
        // The modelled torques act on the estimated inertia; the disturbance torque, a random
        // walk standing for what is not modelled, on the nominal one. Through the estimated
        // inertia, the walk coupled into the inertia's scale (which no data see without coils)
        // and drove it off by 5 % over two orbits (docs/design.md §24).
        let omega_dot_modelled = inv * (torque - omega.cross(&h_body));
        let omega_dot = omega_dot_modelled + self.nominal_inverse * n_d_body_N_m;
        if !with_jacobian {
            return Ok((omega_dot, None));
        }
        let b = &b_body_T;
        let b_sq = b.norm_squared();
        let skew_b = skew(b);
        let d_omega = -skew(omega) * inertia
            + skew(&h_body)
            + (b * b.transpose() - Matrix3::identity() * b_sq) * k_e_N_m_s_T2;
        let r_m = r_body_m.norm();
        let mut d_theta = (Matrix3::identity() * b.dot(omega) + b * omega.transpose()
            - omega * b.transpose() * 2.0)
            * skew_b
            * k_e_N_m_s_T2
            + skew(coil_dipole_body_A_m2) * skew_b;
        let gravity = (r_m > 0.0).then(|| {
            let n = r_body_m / r_m;
            (n, 3.0 * EARTH_MU_M3_S2 / (r_m * r_m * r_m))
        });
        if let Some((n, c)) = gravity {
            let skew_n = skew(&n);
            d_theta += (skew_n * inertia - skew(&(inertia * n))) * skew_n * c;
        }
        let d_k_e = omega.cross(b).cross(b);
        // I ω̇_m = τ(I) − ω × I ω: ∂ω̇/∂I_k = I⁻¹ (c n × E_k n − ω × E_k ω − E_k ω̇_m).
        let mut d_inertia = SMatrix::<f64, 3, INERTIA_ERROR_LEN>::zeros();
        for k in 0..INERTIA_ERROR_LEN {
            let mut column = -omega.cross(&inertia_basis_times(k, omega))
                - inertia_basis_times(k, &omega_dot_modelled);
            if let Some((n, c)) = gravity {
                column += n.cross(&inertia_basis_times(k, &n)) * c;
            }
            d_inertia.set_column(k, &column);
        }
        let d_inertia = inv * d_inertia;
        Ok((
            omega_dot,
            Some(RateJacobian {
                d_omega: inv * d_omega,
                d_theta: inv * d_theta,
                d_k_e: inv * d_k_e,
                d_inertia,
            }),
        ))
    }

    /// Propagates the reference from `t0_s` to `t1_s >= t0_s` with the nonlinear dynamics
    /// only (no transition matrix).
    pub fn propagate(
        &self,
        x: &ReferenceState,
        t0_s: f64,
        t1_s: f64,
        stats: &mut PropagationStats,
    ) -> Result<ReferenceState, EstimatorError> {
        let mut hint = None;
        self.propagate_pieces(x, t0_s, t1_s, &mut hint, stats, false)
            .map(|(x, _)| x)
    }

    /// The inertia the dynamics use at `x`: the nominal plus the state's error.
    fn inertia_of(&self, x: &ReferenceState) -> Result<BodyInertia, EstimatorError> {
        BodyInertia::with_error(&self.inertia_body_kg_m2, &x.d_inertia_body_kg_m2).ok_or_else(
            || {
                EstimatorError::Input(format!(
                    "the nominal inertia plus the estimated error {:?} kg m^2 is singular; \
                     expected a small inertia error",
                    x.d_inertia_body_kg_m2.as_slice()
                ))
            },
        )
    }

    /// The system of one piece between coil switches, from `state` at `t_s`, and its
    /// integrator (`hint` the step proposed by the previous one).
    fn piece<'d>(
        &'d self,
        inertia: BodyInertia,
        state: &ReferenceState,
        t_s: f64,
        hint: Option<f64>,
    ) -> Result<(PieceOde<'d, 'a>, Dop853<7>), EstimatorError> {
        let system = PieceOde {
            dynamics: self,
            inertia,
            n_d_body_N_m: state.n_d_body_N_m,
            k_e_N_m_s_T2: state.k_e_N_m_s_T2,
            coil_dipole_body_A_m2: self.coils.dipole_at(t_s),
        };
        let options = Dop853Options {
            initial_step_s: hint,
            ..self.options
        };
        let stepper = Dop853::new(&system, t_s, initial_reference(state), options)?;
        Ok((system, stepper))
    }

    /// The reference at each of `output_t_s` (non-decreasing, none before `t0_s`), from `x` at
    /// `t0_s` in one integration read by its dense output: many times within a few steps (the
    /// attitude at any time, at a payload's event rate) cost one integration, not one each.
    pub fn propagate_to_times(
        &self,
        x: &ReferenceState,
        t0_s: f64,
        output_t_s: &[f64],
        stats: &mut PropagationStats,
    ) -> Result<Vec<ReferenceState>, EstimatorError> {
        check_output_times(output_t_s, t0_s)?;
        let inertia = self.inertia_of(x)?;
        let at = |state: &ReferenceState, t_s: f64| ReferenceState {
            b_err_gcrs_nT: x.b_err_gcrs_nT * self.field_error.transition(t_s - t0_s),
            ..*state
        };
        let mut out = Vec::with_capacity(output_t_s.len());
        let mut next = output_t_s.partition_point(|&t| t <= t0_s);
        out.resize(next, *x);
        let t_end_s = output_t_s.last().copied().unwrap_or(t0_s);
        let (mut state, mut t_s, mut hint) = (*x, t0_s, None);
        while next < output_t_s.len() {
            // Stop at the next coil switch: the dipole jumps there.
            let piece_end_s = match self.coils.next_switch_after(t_s) {
                Some(switch_s) if switch_s < t_end_s => switch_s,
                _ => t_end_s,
            };
            let (system, mut stepper) = self.piece(inertia, &state, t_s, hint)?;
            while stepper.t_s() < piece_end_s {
                stepper.step(&system, piece_end_s)?;
                let step_end_s = stepper.t_s();
                if next < output_t_s.len() && output_t_s[next] <= step_end_s {
                    let dense = stepper.dense_output(&system)?;
                    while next < output_t_s.len() && output_t_s[next] <= step_end_s {
                        let t = output_t_s[next];
                        out.push(at(&finish_reference(&state, &dense.eval(t)), t));
                        next += 1;
                    }
                }
            }
            hint = stepper.next_step_s();
            stats.propagations += 1;
            stats.add(&stepper.stats());
            state = finish_reference(&state, stepper.y());
            t_s = piece_end_s;
        }
        Ok(out)
    }

    /// Propagates the reference from `t0_s` to `t1_s >= t0_s` together with the transition
    /// matrix of the dynamic error block. `step_hint_s` carries the integrator's proposed step
    /// from one call to the next (None the first time).
    pub fn propagate_with_transition(
        &self,
        x: &ReferenceState,
        t0_s: f64,
        t1_s: f64,
        step_hint_s: &mut Option<f64>,
        stats: &mut PropagationStats,
    ) -> Result<(ReferenceState, DynamicTransition), EstimatorError> {
        self.propagate_pieces(x, t0_s, t1_s, step_hint_s, stats, true)
    }

    fn propagate_pieces(
        &self,
        x: &ReferenceState,
        t0_s: f64,
        t1_s: f64,
        step_hint_s: &mut Option<f64>,
        stats: &mut PropagationStats,
        with_transition: bool,
    ) -> Result<(ReferenceState, DynamicTransition), EstimatorError> {
        if !(t1_s >= t0_s && t0_s.is_finite() && t1_s.is_finite()) {
            return Err(EstimatorError::Input(format!(
                "cannot propagate from {t0_s} s to {t1_s} s; expected finite times, the end \
                 not before the start"
            )));
        }
        let mut state = *x;
        let mut top = TransitionTop::identity();
        let mut t_s = t0_s;
        let inertia = self.inertia_of(x)?;
        while t_s < t1_s {
            // Stop at the next coil switch: the dipole jumps there.
            let piece_end_s = match self.coils.next_switch_after(t_s) {
                Some(switch_s) if switch_s < t1_s => switch_s,
                _ => t1_s,
            };
            let (system, mut stepper) = self.piece(inertia, &state, t_s, *step_hint_s)?;
            while stepper.t_s() < piece_end_s {
                stepper.step(&system, piece_end_s)?;
                if with_transition {
                    let dense = stepper.dense_output(&system)?;
                    top = system.transition_over_step(&dense, &top, stats)?;
                }
            }
            *step_hint_s = stepper.next_step_s();
            stats.propagations += 1;
            stats.add(&stepper.stats());
            state = finish_reference(&state, stepper.y());
            t_s = piece_end_s;
        }
        // One decay for the whole span: exp composes exactly across the pieces.
        state.b_err_gcrs_nT *= self.field_error.transition(t1_s - t0_s);
        if with_transition {
            top = to_invariant_rate_error(&top, &x.omega_body_rad_s, &state.omega_body_rad_s);
        }
        let mut phi = DynamicTransition::identity();
        phi.fixed_view_mut::<KINEMATIC_LEN, DYNAMIC_LEN>(0, 0)
            .copy_from(&top);
        Ok((state, phi))
    }
}

/// The transition of the body-axes rate error `δω_b = ω_true - ω_ref` turned into that of
/// the filter's rate error `δω = A(δq)ᵀ ω_true - ω_ref` (state module): to first order
/// `δω_b = δω + [ω_ref x] δθ`, so `Φ = (I - L₁) Φ_b (I + L₀)` with `L` the block `[ω x]`
/// from δθ into δω, at the start's and the end's reference rates.
fn to_invariant_rate_error(
    top: &TransitionTop,
    omega_start_rad_s: &Vector3<f64>,
    omega_end_rad_s: &Vector3<f64>,
) -> TransitionTop {
    let mut out = *top;
    let by_omega = top.fixed_view::<KINEMATIC_LEN, 3>(0, 0) * skew(omega_start_rad_s);
    out.fixed_view_mut::<KINEMATIC_LEN, 3>(0, 3)
        .add_assign(&by_omega);
    let theta_rows = out.fixed_view::<3, DYNAMIC_LEN>(3, 0).into_owned();
    let correction = skew(omega_end_rad_s) * theta_rows;
    out.fixed_view_mut::<3, DYNAMIC_LEN>(0, 0)
        .sub_assign(&correction);
    out
}

/// Longest classical Runge-Kutta substep of the variational equation (s). Its local error is
/// about `(|ω| h)⁵ / 120` of the transition: 3e-7 at 0.126 rad/s, a thousandth of what the
/// linearization itself neglects (terms of the attitude error's order, 1e-3 rad). A 1 s time
/// update is then one substep: 3 Jacobians instead of the 5 of 0.5 s substeps.
pub const TRANSITION_SUBSTEP_S: f64 = 1.0;

/// The non-trivial rows `[Φ_ω; Φ_θ]` of the dynamic block's transition.
type TransitionTop = SMatrix<f64, KINEMATIC_LEN, DYNAMIC_LEN>;

/// The right-hand side between two coil switches, with n_d, k_e and the dipole held fixed:
/// the 7-element reference `[ω, q]`, and the variational equation along it.
struct PieceOde<'d, 'a> {
    dynamics: &'d FilterDynamics<'a>,
    inertia: BodyInertia,
    n_d_body_N_m: Vector3<f64>,
    k_e_N_m_s_T2: f64,
    coil_dipole_body_A_m2: Vector3<f64>,
}

impl PieceOde<'_, '_> {
    fn rates(
        &self,
        t_s: f64,
        q: &Quaternion,
        omega: &Vector3<f64>,
        with_jacobian: bool,
    ) -> Result<(Vector3<f64>, Option<RateJacobian>), InterpError> {
        self.dynamics.angular_acceleration(
            &self.inertia,
            t_s,
            q,
            omega,
            &self.n_d_body_N_m,
            self.k_e_N_m_s_T2,
            &self.coil_dipole_body_A_m2,
            with_jacobian,
        )
    }
}

fn quaternion_of<const N: usize>(y: &SVector<f64, N>) -> Quaternion {
    Quaternion::new(y[3], y[4], y[5], y[6])
}

fn omega_of<const N: usize>(y: &SVector<f64, N>) -> Vector3<f64> {
    Vector3::new(y[0], y[1], y[2])
}

/// Between steps only (never inside a stage), so the method keeps its order.
fn normalize_quaternion<const N: usize>(y: &mut SVector<f64, N>) {
    let norm = y.fixed_rows::<4>(3).norm();
    if norm > 0.0 && norm.is_finite() {
        y.fixed_rows_mut::<4>(3).unscale_mut(norm);
    }
}

impl OdeSystem<7> for PieceOde<'_, '_> {
    type Error = InterpError;

    fn derivative(&self, t_s: f64, y: &SVector<f64, 7>) -> Result<SVector<f64, 7>, InterpError> {
        let (q, omega) = (quaternion_of(y), omega_of(y));
        let (omega_dot, _) = self.rates(t_s, &q, &omega, false)?;
        let mut f = SVector::<f64, 7>::zeros();
        f.fixed_rows_mut::<3>(0).copy_from(&omega_dot);
        f.fixed_rows_mut::<4>(3).copy_from(&q.derivative(&omega));
        Ok(f)
    }

    fn project(&self, y: &mut SVector<f64, 7>) {
        normalize_quaternion(y);
    }
}

impl PieceOde<'_, '_> {
    /// `d/dt [Φ_ω; Φ_θ]` at one point of the reference, for the rows `top`:
    /// `Φ_ω' = J_ω Φ_ω + J_θ Φ_θ + I₀⁻¹ Φ_n + (dω̇/dk_e) Φ_k + (dω̇/dI) Φ_I` (Φ_n, Φ_k, Φ_I the
    /// constant identity rows of δn_d, δk_e and δI) and `Φ_θ' = Φ_ω − ω × Φ_θ`.
    fn variational_rate(
        &self,
        j: &RateJacobian,
        omega: &Vector3<f64>,
        top: &TransitionTop,
    ) -> TransitionTop {
        let (jw, jt) = (&j.d_omega, &j.d_theta);
        let (wx, wy, wz) = (omega.x, omega.y, omega.z);
        let mut rate = TransitionTop::zeros();
        // Column by column, `J_ω Φ_ω + J_θ Φ_θ` with each product summed left to right as
        // nalgebra's 3x3 by 3 product does; plain arrays let the loop run without copies.
        for (out, p) in rate
            .as_mut_slice()
            .chunks_exact_mut(KINEMATIC_LEN)
            .zip(top.as_slice().chunks_exact(KINEMATIC_LEN))
        {
            for i in 0..3 {
                let by_omega = jw[(i, 0)] * p[0] + jw[(i, 1)] * p[1] + jw[(i, 2)] * p[2];
                let by_theta = jt[(i, 0)] * p[3] + jt[(i, 1)] * p[4] + jt[(i, 2)] * p[5];
                out[i] = by_omega + by_theta;
            }
            out[3] = p[0] - (wy * p[5] - wz * p[4]);
            out[4] = p[1] - (wz * p[3] - wx * p[5]);
            out[5] = p[2] - (wx * p[4] - wy * p[3]);
        }
        // The constant states' forcing only touches their own columns.
        rate.fixed_view_mut::<3, 3>(0, DX_N_D_LOCAL)
            .add_assign(self.dynamics.disturbance_gain());
        rate.fixed_view_mut::<3, 1>(0, DX_K_E_LOCAL)
            .add_assign(&j.d_k_e);
        rate.fixed_view_mut::<3, INERTIA_ERROR_LEN>(0, DX_D_INERTIA_LOCAL)
            .add_assign(&j.d_inertia);
        rate
    }

    /// The rate Jacobian and the rate at time `t_s` of the step's dense output.
    fn jacobian_on(
        &self,
        dense: &DenseOutput<7>,
        t_s: f64,
        stats: &mut PropagationStats,
    ) -> Result<(RateJacobian, Vector3<f64>), InterpError> {
        let y = dense.eval(t_s);
        let (q, omega) = (quaternion_of(&y), omega_of(&y));
        let (_, jacobian) = self.rates(t_s, &q, &omega, true)?;
        stats.jacobian_evaluations += 1;
        let Some(j) = jacobian else {
            unreachable!("angular_acceleration returns the Jacobian when asked for it")
        };
        Ok((j, omega))
    }

    /// `top` carried over one accepted reference step (the span of `dense`) by classical
    /// Runge-Kutta on the linear variational equation: equal substeps of at most
    /// [`TRANSITION_SUBSTEP_S`], the Jacobian at each substep's ends and middle.
    fn transition_over_step(
        &self,
        dense: &DenseOutput<7>,
        top: &TransitionTop,
        stats: &mut PropagationStats,
    ) -> Result<TransitionTop, InterpError> {
        let (t_a, t_b) = (dense.t_start_s(), dense.t_end_s());
        let substeps = ((t_b - t_a) / TRANSITION_SUBSTEP_S).ceil().max(1.0) as usize;
        let h = (t_b - t_a) / substeps as f64;
        let mut phi = *top;
        let mut start = self.jacobian_on(dense, t_a, stats)?;
        for k in 0..substeps {
            let t_s = t_a + h * k as f64;
            let middle = self.jacobian_on(dense, t_s + 0.5 * h, stats)?;
            let end_t_s = if k + 1 == substeps { t_b } else { t_s + h };
            let end = self.jacobian_on(dense, end_t_s, stats)?;
            let k1 = self.variational_rate(&start.0, &start.1, &phi);
            let k2 = self.variational_rate(&middle.0, &middle.1, &(phi + k1 * (0.5 * h)));
            let k3 = self.variational_rate(&middle.0, &middle.1, &(phi + k2 * (0.5 * h)));
            let k4 = self.variational_rate(&end.0, &end.1, &(phi + k3 * h));
            phi += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
            start = end;
        }
        Ok(phi)
    }
}

// Error-state offsets inside the dynamic block (the same as the global ones, which start at 0).
const DX_N_D_LOCAL: usize = super::state::DX_N_D;
const DX_K_E_LOCAL: usize = super::state::DX_K_E;
const DX_D_INERTIA_LOCAL: usize = super::state::DX_D_INERTIA;

fn initial_reference(x: &ReferenceState) -> SVector<f64, 7> {
    let mut y = SVector::<f64, 7>::zeros();
    y.fixed_rows_mut::<3>(0).copy_from(&x.omega_body_rad_s);
    y.fixed_rows_mut::<4>(3)
        .copy_from(&x.q_body_gcrs.to_vector4());
    y
}

fn finish_reference(x: &ReferenceState, y: &SVector<f64, 7>) -> ReferenceState {
    let q = quaternion_of(y);
    ReferenceState {
        omega_body_rad_s: omega_of(y),
        q_body_gcrs: q.normalize().unwrap_or(q),
        ..*x
    }
}

/// An error unless `output_t_s` is non-decreasing, finite and none before `t0_s`.
pub fn check_output_times(output_t_s: &[f64], t0_s: f64) -> Result<(), EstimatorError> {
    let mut previous_s = t0_s;
    for (i, &t) in output_t_s.iter().enumerate() {
        if !(t >= previous_s && t.is_finite()) {
            return Err(EstimatorError::Input(format!(
                "output_t_s[{i}] is {t} s, before {previous_s} s; expected non-decreasing \
                 finite times, none before t0_s = {t0_s} s"
            )));
        }
        previous_s = t;
    }
    Ok(())
}

/// `Φ^-1` of a dynamic-block transition matrix, from its structure
/// `[[Φ_11, Φ_12], [0, I]]` (Φ_11 the 6 x 6 kinematic block): `[[Φ_11^-1, -Φ_11^-1 Φ_12],
/// [0, I]]`. `None` if Φ_11 is singular (it never is for a finite step: det Φ = exp ∫ tr F).
///
/// One Gauss-Jordan pass with partial pivoting on `[Φ_11 | I | Φ_12]` gives both blocks. It
/// replaces nalgebra's generic LU inverse and a product, whose 12 kB of code missed the
/// instruction cache on every time update; the results agree to rounding.
pub fn invert_dynamic_transition(phi: &DynamicTransition) -> Option<DynamicTransition> {
    const N: usize = KINEMATIC_LEN;
    const WIDTH: usize = N + DYNAMIC_LEN;
    // Row-major augmented rows: Φ_11, then the identity, then Φ_12.
    let mut rows = [[0.0f64; WIDTH]; N];
    for (i, row) in rows.iter_mut().enumerate() {
        for j in 0..N {
            row[j] = phi[(i, j)];
        }
        row[N + i] = 1.0;
        for j in N..DYNAMIC_LEN {
            row[N + j] = phi[(i, j)];
        }
    }
    for k in 0..N {
        let pivot_row = (k..N)
            .max_by(|&a, &b| rows[a][k].abs().total_cmp(&rows[b][k].abs()))
            .unwrap_or(k);
        rows.swap(k, pivot_row);
        let pivot = rows[k][k];
        if !(pivot != 0.0 && pivot.is_finite()) {
            return None;
        }
        let scale = 1.0 / pivot;
        let pivot_values = rows[k].map(|v| v * scale);
        rows[k] = pivot_values;
        for (i, row) in rows.iter_mut().enumerate() {
            let factor = row[k];
            if i != k && factor != 0.0 {
                for (v, p) in row.iter_mut().zip(&pivot_values) {
                    *v -= factor * p;
                }
            }
        }
    }
    let mut inv = DynamicTransition::identity();
    for (i, row) in rows.iter().enumerate() {
        for j in 0..N {
            inv[(i, j)] = row[N + j];
        }
        for j in N..DYNAMIC_LEN {
            inv[(i, j)] = -row[N + j];
        }
    }
    Some(inv)
}
