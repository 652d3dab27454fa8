//! The truth simulator's attitude dynamics: a rigid body under environmental and magnetic
//! torques, integrated with DOP853 and sampled at output times by its dense output.
//!
//! State `[q_body_gcrs (w, x, y, z), omega_body_rad_s]` (7 numbers):
//!
//! * `I dω/dt = -ω x (I ω) + Σ τ` (Euler's equations in body axes, full inertia tensor);
//! * `dq/dt = 1/2 Ω(ω) q` ([`Quaternion::derivative`], i.e. `dA/dt = -[ω x] A`).
//!
//! Torques (each can be switched off): gravity gradient, eddy currents, residual dipole,
//! aerodynamic, solar-pressure windmill and commanded coil dipoles, from [`crate::torques`],
//! with the environment (position, field, air velocity, density, lit fraction) interpolated
//! from an [`EnvironmentGrid`]. GCRS vectors are taken to body axes with `A(q) / |q|^2`, an
//! exact rotation even for the slightly non-unit `q` of a Runge-Kutta stage.
//!
//! The quaternion is renormalized between steps only ([`OdeSystem::project`]). The coil
//! dipole is piecewise constant: the integration stops at each switch time and restarts there,
//! so no step straddles a jump of the right-hand side.

// Unit symbols keep their case in names (`b_body_T`, `N_m`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use crate::integrator::{Dop853, Dop853Options, IntegrationError, IntegrationStats, OdeSystem};
use crate::interp::{EnvironmentGrid, EnvironmentSample, InterpError};
use crate::quaternion::{Quaternion, UNIT_NORM_TOLERANCE};
use crate::torques::{
    aerodynamic_torque_body_N_m, eddy_current_torque_body_N_m, gravity_gradient_torque_body_N_m,
    magnetic_dipole_torque_body_N_m, solar_windmill_torque_body_N_m, METRES_PER_KILOMETRE,
    TESLA_PER_NANOTESLA,
};
use nalgebra::{Matrix3, SVector, SymmetricEigen, Vector3};
use std::fmt;

/// `[q_w, q_x, q_y, q_z, ω_x, ω_y, ω_z]`: `q_body_gcrs` scalar first, ω in rad/s in body axes.
pub type AttitudeState = SVector<f64, 7>;

/// Largest asymmetry `|I_ij - I_ji|`, relative to the largest element, accepted in an inertia
/// tensor: rounding of a matrix written out to 12 digits, not a different tensor.
pub const INERTIA_SYMMETRY_TOLERANCE: f64 = 1e-12;

/// The torque terms' names, in the order the truth propagation reports them.
pub const TORQUE_NAMES: [&str; 6] = [
    "gravity_gradient",
    "eddy_current",
    "residual_dipole",
    "aerodynamic",
    "solar_pressure",
    "coil",
];

/// The truth parameters' names, as the binding's parameter dict and the scenario's truth
/// tables give them.
pub const TRUTH_PARAMETER_NAMES: [&str; 8] = [
    "inertia_body_kg_m2",
    "eddy_coefficient_N_m_s_T2",
    "residual_dipole_body_A_m2",
    "drag_coefficient",
    "area_m2",
    "centre_of_pressure_body_m",
    "windmill_torque_N_m",
    "torques",
];

/// Which torques act. All off is the free rigid body.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TorqueSelection {
    pub gravity_gradient: bool,
    pub eddy_current: bool,
    pub residual_dipole: bool,
    pub aerodynamic: bool,
    pub solar_pressure: bool,
    pub coil: bool,
}

impl TorqueSelection {
    pub const NONE: TorqueSelection = TorqueSelection {
        gravity_gradient: false,
        eddy_current: false,
        residual_dipole: false,
        aerodynamic: false,
        solar_pressure: false,
        coil: false,
    };

    pub const ALL: TorqueSelection = TorqueSelection {
        gravity_gradient: true,
        eddy_current: true,
        residual_dipole: true,
        aerodynamic: true,
        solar_pressure: true,
        coil: true,
    };

    /// Each torque's name (the truth table's `torque_<name>_body_N_m` columns) and its switch,
    /// in the order of [`TORQUE_NAMES`].
    pub fn switches(&mut self) -> [(&'static str, &mut bool); 6] {
        [
            (TORQUE_NAMES[0], &mut self.gravity_gradient),
            (TORQUE_NAMES[1], &mut self.eddy_current),
            (TORQUE_NAMES[2], &mut self.residual_dipole),
            (TORQUE_NAMES[3], &mut self.aerodynamic),
            (TORQUE_NAMES[4], &mut self.solar_pressure),
            (TORQUE_NAMES[5], &mut self.coil),
        ]
    }

    /// True when some torque reads the environment grid.
    pub fn needs_environment(&self) -> bool {
        self.gravity_gradient
            || self.eddy_current
            || self.residual_dipole
            || self.aerodynamic
            || self.solar_pressure
            || self.coil
    }
}

/// From `t_start_s` until the next segment's start, the coils' total dipole is
/// `dipole_body_A_m2`; before the first segment it is zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoilSegment {
    pub t_start_s: f64,
    pub dipole_body_A_m2: Vector3<f64>,
}

/// The spacecraft's truth parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthParameters {
    /// Inertia tensor about the centre of mass in body axes (kg m^2), products of inertia
    /// included; symmetric positive definite with principal moments obeying the triangle
    /// inequality (as every real body's do).
    pub inertia_body_kg_m2: Matrix3<f64>,
    /// Eddy-current factor k_e >= 0 (N m s / T^2).
    pub eddy_coefficient_N_m_s_T2: f64,
    pub residual_dipole_body_A_m2: Vector3<f64>,
    pub drag_coefficient: f64,
    /// Projected area facing the flow (m^2), taken as constant.
    pub area_m2: f64,
    /// Centre of pressure relative to the centre of mass (m).
    pub centre_of_pressure_body_m: Vector3<f64>,
    /// Solar-pressure windmill torque about body +z when fully sunlit (N m, either sign).
    pub windmill_torque_N_m: f64,
    /// Coil dipole segments, strictly increasing start times.
    pub coil_schedule: Vec<CoilSegment>,
    pub torques: TorqueSelection,
}

impl TruthParameters {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), TruthError> {
        let bad =
            |name: &'static str, message: String| Err(TruthError::Parameter { name, message });
        let inertia = &self.inertia_body_kg_m2;
        if inertia.iter().any(|v| !v.is_finite()) {
            return bad(
                "inertia_body_kg_m2",
                format!("inertia_body_kg_m2 is {inertia:?}; expected finite numbers"),
            );
        }
        let scale = inertia.amax();
        let asymmetry = (inertia - inertia.transpose()).amax();
        if asymmetry > INERTIA_SYMMETRY_TOLERANCE * scale {
            return bad(
                "inertia_body_kg_m2",
                format!(
                    "inertia_body_kg_m2 differs from its transpose by {asymmetry:e} kg m^2; \
                     expected a symmetric tensor"
                ),
            );
        }
        let mut moments = SymmetricEigen::new(symmetric(inertia)).eigenvalues;
        moments.as_mut_slice().sort_by(f64::total_cmp);
        if moments[0] <= 0.0 || moments[0].is_nan() {
            return bad(
                "inertia_body_kg_m2",
                format!(
                    "inertia_body_kg_m2 has principal moments {:?} kg m^2; expected all \
                     positive",
                    moments.as_slice()
                ),
            );
        }
        // A body's largest principal moment cannot exceed the sum of the other two; allow the
        // flat-plate limit and its rounding.
        if moments[2] > (moments[0] + moments[1]) * (1.0 + 1e-9) {
            return bad(
                "inertia_body_kg_m2",
                format!(
                    "inertia_body_kg_m2 has principal moments {:?} kg m^2; expected the \
                     largest to be at most the sum of the other two (a rigid body's are)",
                    moments.as_slice()
                ),
            );
        }
        let scalars = [
            (
                "eddy_coefficient_N_m_s_T2",
                self.eddy_coefficient_N_m_s_T2,
                true,
            ),
            ("drag_coefficient", self.drag_coefficient, true),
            ("area_m2", self.area_m2, true),
            ("windmill_torque_N_m", self.windmill_torque_N_m, false),
        ];
        for (name, value, non_negative) in scalars {
            if !value.is_finite() || (non_negative && value < 0.0) {
                let expected = if non_negative {
                    "a finite number >= 0"
                } else {
                    "a finite number"
                };
                return bad(name, format!("{name} is {value}; expected {expected}"));
            }
        }
        for (name, v) in [
            ("residual_dipole_body_A_m2", &self.residual_dipole_body_A_m2),
            ("centre_of_pressure_body_m", &self.centre_of_pressure_body_m),
        ] {
            if v.iter().any(|x| !x.is_finite()) {
                return bad(
                    name,
                    format!("{name} is {:?}; expected finite numbers", v.as_slice()),
                );
            }
        }
        let mut previous_s = f64::NEG_INFINITY;
        for (i, segment) in self.coil_schedule.iter().enumerate() {
            if !(segment.t_start_s.is_finite() && segment.t_start_s > previous_s) {
                return bad(
                    "coil_t_s",
                    format!(
                        "coil segment {i} starts at {} s; expected finite start times in \
                         strictly increasing order",
                        segment.t_start_s
                    ),
                );
            }
            if segment.dipole_body_A_m2.iter().any(|x| !x.is_finite()) {
                return bad(
                    "coil_dipole_body_A_m2",
                    format!(
                        "coil segment {i} has dipole {:?} A m^2; expected finite numbers",
                        segment.dipole_body_A_m2.as_slice()
                    ),
                );
            }
            previous_s = segment.t_start_s;
        }
        Ok(())
    }

    /// The commanded coil dipole at `t_s` (zero before the first segment or with the coils
    /// off); at a switch time the new segment's value.
    pub fn coil_dipole_at(&self, t_s: f64) -> Vector3<f64> {
        if !self.torques.coil {
            return Vector3::zeros();
        }
        let started = self
            .coil_schedule
            .partition_point(|segment| segment.t_start_s <= t_s);
        match started {
            0 => Vector3::zeros(),
            n => self.coil_schedule[n - 1].dipole_body_A_m2,
        }
    }
}

fn symmetric(m: &Matrix3<f64>) -> Matrix3<f64> {
    (m + m.transpose()) * 0.5
}

/// Each torque term in body axes (N m); a term that is switched off is zero.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TorqueTerms {
    pub gravity_gradient_body_N_m: Vector3<f64>,
    pub eddy_current_body_N_m: Vector3<f64>,
    pub residual_dipole_body_N_m: Vector3<f64>,
    pub aerodynamic_body_N_m: Vector3<f64>,
    pub solar_pressure_body_N_m: Vector3<f64>,
    pub coil_body_N_m: Vector3<f64>,
}

impl TorqueTerms {
    pub fn total_body_N_m(&self) -> Vector3<f64> {
        self.gravity_gradient_body_N_m
            + self.eddy_current_body_N_m
            + self.residual_dipole_body_N_m
            + self.aerodynamic_body_N_m
            + self.solar_pressure_body_N_m
            + self.coil_body_N_m
    }
}

/// Why a truth propagation failed.
#[derive(Clone, Debug, PartialEq)]
pub enum TruthError {
    /// A bad parameter or initial state; `name` is the field or argument.
    Parameter {
        name: &'static str,
        message: String,
    },
    /// Output times out of order, before the start or outside the environment grid.
    OutputTimes(String),
    Environment(InterpError),
    Integration(IntegrationError<InterpError>),
}

impl fmt::Display for TruthError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TruthError::Parameter { message, .. } => f.write_str(message),
            TruthError::OutputTimes(message) => f.write_str(message),
            TruthError::Environment(e) => e.fmt(f),
            TruthError::Integration(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for TruthError {}

impl From<InterpError> for TruthError {
    fn from(e: InterpError) -> Self {
        TruthError::Environment(e)
    }
}

impl From<IntegrationError<InterpError>> for TruthError {
    fn from(e: IntegrationError<InterpError>) -> Self {
        TruthError::Integration(e)
    }
}

/// The torque and rigid-body model with validated parameters and the environment.
#[derive(Clone, Debug)]
pub struct TruthModel<'a> {
    params: &'a TruthParameters,
    environment: &'a EnvironmentGrid,
    inertia_body_kg_m2: Matrix3<f64>,
    inverse_inertia_body: Matrix3<f64>,
}

impl<'a> TruthModel<'a> {
    pub fn new(
        params: &'a TruthParameters,
        environment: &'a EnvironmentGrid,
    ) -> Result<Self, TruthError> {
        params.validate()?;
        let inertia_body_kg_m2 = symmetric(&params.inertia_body_kg_m2);
        // Positive definite was checked, so the inverse exists.
        let inverse_inertia_body =
            inertia_body_kg_m2
                .try_inverse()
                .ok_or_else(|| TruthError::Parameter {
                    name: "inertia_body_kg_m2",
                    message: "inertia_body_kg_m2 is singular; expected an invertible tensor"
                        .to_string(),
                })?;
        Ok(Self {
            params,
            environment,
            inertia_body_kg_m2,
            inverse_inertia_body,
        })
    }

    /// Every torque term at `t_s` for attitude `q_body_gcrs` (any non-zero norm), body rate
    /// and the given coil dipole.
    pub fn torques(
        &self,
        t_s: f64,
        q_body_gcrs: &Quaternion,
        omega_body_rad_s: &Vector3<f64>,
        coil_dipole_body_A_m2: &Vector3<f64>,
    ) -> Result<TorqueTerms, InterpError> {
        let on = self.params.torques;
        let mut terms = TorqueTerms::default();
        if !on.needs_environment() {
            return Ok(terms);
        }
        let env: EnvironmentSample = self.environment.sample(t_s)?;
        // A(q) scales vectors by |q|^2; dividing it out keeps the rotation exact in a stage.
        let to_body = 1.0 / q_body_gcrs.to_vector4().norm_squared();
        let rotate =
            |x_gcrs: &Vector3<f64>, unit: f64| q_body_gcrs.rotate(x_gcrs) * (to_body * unit);
        let p = self.params;
        if on.gravity_gradient {
            let r_body_m = rotate(&env.r_gcrs_km, METRES_PER_KILOMETRE);
            terms.gravity_gradient_body_N_m =
                gravity_gradient_torque_body_N_m(&r_body_m, &self.inertia_body_kg_m2);
        }
        if on.eddy_current || on.residual_dipole || on.coil {
            let b_body_T = rotate(&env.b_gcrs_nT, TESLA_PER_NANOTESLA);
            if on.eddy_current {
                terms.eddy_current_body_N_m = eddy_current_torque_body_N_m(
                    omega_body_rad_s,
                    &b_body_T,
                    p.eddy_coefficient_N_m_s_T2,
                );
            }
            if on.residual_dipole {
                terms.residual_dipole_body_N_m =
                    magnetic_dipole_torque_body_N_m(&p.residual_dipole_body_A_m2, &b_body_T);
            }
            if on.coil {
                terms.coil_body_N_m =
                    magnetic_dipole_torque_body_N_m(coil_dipole_body_A_m2, &b_body_T);
            }
        }
        if on.aerodynamic {
            let v_rel_body_m_s = rotate(&env.v_air_gcrs_km_s, METRES_PER_KILOMETRE);
            terms.aerodynamic_body_N_m = aerodynamic_torque_body_N_m(
                &v_rel_body_m_s,
                env.density_kg_m3,
                p.drag_coefficient,
                p.area_m2,
                &p.centre_of_pressure_body_m,
            );
        }
        if on.solar_pressure {
            terms.solar_pressure_body_N_m =
                solar_windmill_torque_body_N_m(env.illuminated_fraction, p.windmill_torque_N_m);
        }
        Ok(terms)
    }

    /// `dω/dt = I^-1 (τ - ω x I ω)` (rad/s^2) for a total torque in body axes.
    pub fn angular_acceleration_body_rad_s2(
        &self,
        omega_body_rad_s: &Vector3<f64>,
        torque_body_N_m: &Vector3<f64>,
    ) -> Vector3<f64> {
        let h_body = self.inertia_body_kg_m2 * omega_body_rad_s;
        self.inverse_inertia_body * (torque_body_N_m - omega_body_rad_s.cross(&h_body))
    }

    pub fn inertia_body_kg_m2(&self) -> &Matrix3<f64> {
        &self.inertia_body_kg_m2
    }
}

/// The model between two coil switches: the coil dipole is fixed.
struct Segment<'m, 'a> {
    model: &'m TruthModel<'a>,
    coil_dipole_body_A_m2: Vector3<f64>,
}

fn split(y: &AttitudeState) -> (Quaternion, Vector3<f64>) {
    (
        Quaternion::new(y[0], y[1], y[2], y[3]),
        Vector3::new(y[4], y[5], y[6]),
    )
}

fn join(q: &Quaternion, omega_body_rad_s: &Vector3<f64>) -> AttitudeState {
    let [w, x, y, z] = q.to_array();
    AttitudeState::from([
        w,
        x,
        y,
        z,
        omega_body_rad_s.x,
        omega_body_rad_s.y,
        omega_body_rad_s.z,
    ])
}

impl OdeSystem<7> for Segment<'_, '_> {
    type Error = InterpError;

    fn derivative(&self, t_s: f64, y: &AttitudeState) -> Result<AttitudeState, InterpError> {
        let (q, omega) = split(y);
        let torque = self
            .model
            .torques(t_s, &q, &omega, &self.coil_dipole_body_A_m2)?
            .total_body_N_m();
        let omega_dot = self.model.angular_acceleration_body_rad_s2(&omega, &torque);
        let q_dot = q.derivative(&omega);
        Ok(AttitudeState::from([
            q_dot[0],
            q_dot[1],
            q_dot[2],
            q_dot[3],
            omega_dot.x,
            omega_dot.y,
            omega_dot.z,
        ]))
    }

    fn project(&self, y: &mut AttitudeState) {
        let norm = y.fixed_rows::<4>(0).norm();
        if norm > 0.0 && norm.is_finite() {
            y.fixed_rows_mut::<4>(0).unscale_mut(norm);
        }
    }
}

/// The truth trajectory at the output times.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthTrajectory {
    /// Unit, canonical sign (`w >= 0`).
    pub q_body_gcrs: Vec<Quaternion>,
    pub omega_body_rad_s: Vec<Vector3<f64>>,
    pub torques: Vec<TorqueTerms>,
    pub stats: IntegrationStats,
}

/// Angular momentum in GCRS, `A^T I ω` (kg m^2/s): constant for the free rigid body.
pub fn angular_momentum_gcrs(
    q_body_gcrs: &Quaternion,
    omega_body_rad_s: &Vector3<f64>,
    inertia_body_kg_m2: &Matrix3<f64>,
) -> Vector3<f64> {
    q_body_gcrs.to_dcm().transpose() * (inertia_body_kg_m2 * omega_body_rad_s)
}

/// Rotational kinetic energy `ω . I ω / 2` (J).
pub fn rotational_energy_J(
    omega_body_rad_s: &Vector3<f64>,
    inertia_body_kg_m2: &Matrix3<f64>,
) -> f64 {
    0.5 * omega_body_rad_s.dot(&(inertia_body_kg_m2 * omega_body_rad_s))
}

/// Integrates the truth attitude from `(t0_s, q0_body_gcrs, omega0_body_rad_s)` to the last of
/// `output_t_s` (non-decreasing, none before `t0_s`, all inside the environment grid) and
/// returns the state and the torque terms at every output time.
///
/// `q0_body_gcrs` must be unit to [`UNIT_NORM_TOLERANCE`] (it is then normalized exactly). The
/// outputs at `t0_s` are the initial state itself. The integration stops and restarts
/// at every coil switch inside the span.
pub fn propagate(
    environment: &EnvironmentGrid,
    params: &TruthParameters,
    t0_s: f64,
    q0_body_gcrs: &Quaternion,
    omega0_body_rad_s: &Vector3<f64>,
    output_t_s: &[f64],
    options: &Dop853Options,
) -> Result<TruthTrajectory, TruthError> {
    let model = TruthModel::new(params, environment)?;
    options
        .validate()
        .map_err(|e| TruthError::Integration(IntegrationError::Options(e)))?;
    if !q0_body_gcrs.is_unit(UNIT_NORM_TOLERANCE) {
        return Err(TruthError::Parameter {
            name: "q0_body_gcrs",
            message: format!(
                "q0_body_gcrs has norm {:.9}; expected a unit quaternion (norm within \
                 {UNIT_NORM_TOLERANCE:e} of 1)",
                q0_body_gcrs.norm()
            ),
        });
    }
    if omega0_body_rad_s.iter().any(|v| !v.is_finite()) {
        return Err(TruthError::Parameter {
            name: "omega0_body_rad_s",
            message: format!(
                "omega0_body_rad_s is {:?}; expected finite numbers",
                omega0_body_rad_s.as_slice()
            ),
        });
    }
    check_output_times(environment, t0_s, output_t_s)?;

    let q0 = q0_body_gcrs.normalize().unwrap_or(*q0_body_gcrs);
    let y0 = join(&q0, omega0_body_rad_s);
    let n = output_t_s.len();
    let mut states: Vec<AttitudeState> = Vec::with_capacity(n);
    let mut next = 0;
    while next < n && output_t_s[next] == t0_s {
        states.push(y0);
        next += 1;
    }
    let mut stats = IntegrationStats::default();
    if next < n {
        let t_end_s = output_t_s[n - 1];
        // Segment ends: each coil switch strictly inside the span, then the end.
        let mut ends: Vec<f64> = if params.torques.coil {
            params
                .coil_schedule
                .iter()
                .map(|s| s.t_start_s)
                .filter(|&t| t > t0_s && t < t_end_s)
                .collect()
        } else {
            Vec::new()
        };
        ends.push(t_end_s);
        let mut stepper: Option<Dop853<7>> = None;
        let mut segment_start_s = t0_s;
        for &segment_end_s in &ends {
            let segment = Segment {
                model: &model,
                coil_dipole_body_A_m2: params.coil_dipole_at(segment_start_s),
            };
            let stepper = match stepper.as_mut() {
                Some(s) => {
                    s.restart(&segment)?;
                    s
                }
                None => stepper.insert(Dop853::new(&segment, t0_s, y0, *options)?),
            };
            while stepper.t_s() < segment_end_s {
                stepper.step(&segment, segment_end_s)?;
                let t_step_end_s = stepper.t_s();
                if next < n && output_t_s[next] <= t_step_end_s {
                    let dense = stepper.dense_output(&segment)?;
                    while next < n && output_t_s[next] <= t_step_end_s {
                        states.push(dense.eval(output_t_s[next]));
                        next += 1;
                    }
                }
            }
            segment_start_s = segment_end_s;
        }
        if let Some(s) = stepper {
            stats = s.stats();
        }
    }

    let mut trajectory = TruthTrajectory {
        q_body_gcrs: Vec::with_capacity(n),
        omega_body_rad_s: Vec::with_capacity(n),
        torques: Vec::with_capacity(n),
        stats,
    };
    for (t_s, y) in output_t_s.iter().zip(&states) {
        let (q, omega) = split(y);
        // The dense output is the raw Runge-Kutta polynomial; its norm is off by ~rtol.
        let q = q.normalize().unwrap_or(q).canonical();
        let terms = model.torques(*t_s, &q, &omega, &params.coil_dipole_at(*t_s))?;
        trajectory.q_body_gcrs.push(q);
        trajectory.omega_body_rad_s.push(omega);
        trajectory.torques.push(terms);
    }
    Ok(trajectory)
}

fn check_output_times(
    environment: &EnvironmentGrid,
    t0_s: f64,
    output_t_s: &[f64],
) -> Result<(), TruthError> {
    let grid = environment.grid();
    if !grid.contains(t0_s) {
        return Err(TruthError::OutputTimes(format!(
            "the start time {t0_s} s is outside the environment grid; expected {} <= t <= {} s",
            grid.t0_s(),
            grid.t_last_s()
        )));
    }
    let mut previous_s = t0_s;
    for (i, &t_s) in output_t_s.iter().enumerate() {
        if t_s.is_nan() || t_s < previous_s {
            return Err(TruthError::OutputTimes(format!(
                "output time [{i}] is {t_s} s, before {previous_s} s; expected non-decreasing \
                 output times, none before the start {t0_s} s"
            )));
        }
        previous_s = t_s;
    }
    if let Some(&last) = output_t_s.last() {
        if !grid.contains(last) {
            return Err(TruthError::OutputTimes(format!(
                "the last output time {last} s is outside the environment grid; expected \
                 {} <= t <= {} s",
                grid.t0_s(),
                grid.t_last_s()
            )));
        }
    }
    Ok(())
}
