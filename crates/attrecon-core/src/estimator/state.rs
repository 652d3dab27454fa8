//! The filter's state layout: the paper's 26-element reference state plus the 6-element
//! inertia error, the 3-element field-model error and the 2-element CO2 horizon height
//! profile (37 in all), and the 33-element error state the square-root information filter
//! works on. Every index into either vector is one
//! of the constants below; nothing else in the estimator spells a number.
//!
//! Reference state `x` (37):
//!
//! | offset | len | quantity | unit |
//! |---|---|---|---|
//! | [`X_OMEGA`] | 3 | `omega_body_rad_s`, body rate relative to GCRS, body axes | rad/s |
//! | [`X_Q_BODY_GCRS`] | 4 | `q_body_gcrs`, scalar first | |
//! | [`X_N_D`] | 3 | `n_d_body_N_m`, unmodelled disturbance torque, body axes | N m |
//! | [`X_K_E`] | 1 | `k_e_N_m_s_T2`, eddy-current factor | N m s / T^2 |
//! | [`X_D_INERTIA`] | 6 | `d_inertia_body_kg_m2`, inertia error xx yy zz xy xz yz, body axes | kg m^2 |
//! | [`X_B_ERR`] | 3 | `b_err_gcrs_nT`, field-model error (truth field minus the model's), GCRS | nT |
//! | [`X_Q_MAG`] | 4 | magnetometer misalignment `q_mag` | |
//! | [`X_B_MAG`] | 3 | `b_mag_nT`, magnetometer bias, sensor axes | nT |
//! | [`X_Q_SUN`] | 4 | fine sun sensor misalignment `q_sun` | |
//! | [`X_Q_HOR`] | 4 | horizon crossing indicator misalignment `q_hor` | |
//! | [`X_CO2_HEIGHT`] | 2 | `co2_height_bias_km`, `co2_height_latitude_km`: the infrared horizon's height is the configured one plus `bias + latitude cos 2φ`, φ the geocentric latitude of the tangent point | km |
//!
//! Error state `δx` (33): the same order with each quaternion replaced by a rotation vector
//! (rad). The attitude error is in body axes, `q_true = δq(δθ) ⊗ q_ref`; each misalignment
//! error is in its sensor's axes, `q_mis_true = δq(δθ_s) ⊗ q_mis_ref`, where the full sensor
//! orientation is `q_sensor_body = q_mis ⊗ q_sensor_body_nominal` (so `q_mis` starts at the
//! identity). The rate error is taken through the attitude error,
//! `ω_true = A(δq(δθ)) (ω_ref + δω)`: the inertial rate's error, in the reference's body
//! axes. A rotation of the body frame that the sensors cannot see (the body relabeled, the
//! sensors turned back with it) then leaves `δω` at zero wherever the reference sits, where
//! the body-axes difference `ω_true − ω_ref` would be `ω_ref × δθ` and move with every
//! correction of the rate (docs/design.md §29). The body-axes rate error the products report
//! is `δω + ω_ref × δθ` ([`rate_error_columns`]). The other elements are
//! additive.
//!
//! Only the first [`DYNAMIC_LEN`] error states (δω, δθ, δn_d, δk_e, δI) have dynamics (the
//! last three are constant, but the rate depends on them). The field-model error after them is a first-order Gauss-Markov process (transition
//! `exp(-dt/τ)` per axis; see [`super::config::FieldErrorModel`]); the calibration block after
//! that is constant between updates (or a slow random walk). The field-model error sits in the
//! paper's state between `k_e` and `q_mag` for that reason: a time update then reduces only
//! the rows where the transition or the noise is not the identity.

// Unit symbols keep their case in names (`N_m`, `nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use crate::quaternion::{skew, Quaternion, UNIT_NORM_TOLERANCE};
use nalgebra::{SMatrix, SVector, Vector3, Vector6};
use std::ops::AddAssign;

/// Length of the reference state.
pub const STATE_LEN: usize = 37;
/// Length of the error state.
pub const ERROR_LEN: usize = 33;
/// Error states with dynamics: δω, δθ, δn_d, δk_e, δI.
pub const DYNAMIC_LEN: usize = 16;
/// Rows of the transition matrix that are not trivial: δω and δθ (δn_d and δk_e are constant).
pub const KINEMATIC_LEN: usize = 6;

pub const X_OMEGA: usize = 0;
pub const X_Q_BODY_GCRS: usize = 3;
pub const X_N_D: usize = 7;
pub const X_K_E: usize = 10;
pub const X_D_INERTIA: usize = 11;
pub const X_B_ERR: usize = 17;
pub const X_Q_MAG: usize = 20;
pub const X_B_MAG: usize = 24;
pub const X_Q_SUN: usize = 27;
pub const X_Q_HOR: usize = 31;
pub const X_CO2_HEIGHT: usize = 35;

pub const DX_OMEGA: usize = 0;
pub const DX_THETA: usize = 3;
pub const DX_N_D: usize = 6;
pub const DX_K_E: usize = 9;
/// The inertia error `δI` (xx, yy, zz, xy, xz, yz): the true inertia is the nominal plus it.
pub const DX_D_INERTIA: usize = 10;
/// Length of the inertia-error block.
pub const INERTIA_ERROR_LEN: usize = 6;
/// The field-model error block, right after the dynamic block: its noise then reaches only the
/// first 19 rows of `R` in a time update (its decay only scales its columns), and the
/// calibration block after it is left alone (see [`super::srif::srif_time_update_with_decay`]).
pub const DX_B_ERR: usize = 16;
pub const DX_THETA_MAG: usize = 19;
pub const DX_B_MAG: usize = 22;
pub const DX_THETA_SUN: usize = 25;
pub const DX_THETA_HOR: usize = 28;
/// The CO2 horizon's height profile (bias, latitude term), constant like the calibration
/// before it.
pub const DX_CO2_HEIGHT: usize = 31;
/// Length of the CO2 height block.
pub const CO2_HEIGHT_LEN: usize = 2;
/// Length of the field-model error block.
pub const FIELD_ERROR_LEN: usize = 3;

/// `(reference offset, error offset)` of the four quaternions, which take multiplicative errors.
pub const MULTIPLICATIVE_BLOCKS: [(usize, usize); 4] = [
    (X_Q_BODY_GCRS, DX_THETA),
    (X_Q_MAG, DX_THETA_MAG),
    (X_Q_SUN, DX_THETA_SUN),
    (X_Q_HOR, DX_THETA_HOR),
];

/// `(reference offset, error offset, length)` of the additive parts.
pub const ADDITIVE_BLOCKS: [(usize, usize, usize); 7] = [
    (X_OMEGA, DX_OMEGA, 3),
    (X_N_D, DX_N_D, 3),
    (X_K_E, DX_K_E, 1),
    (X_D_INERTIA, DX_D_INERTIA, INERTIA_ERROR_LEN),
    (X_B_MAG, DX_B_MAG, 3),
    (X_B_ERR, DX_B_ERR, FIELD_ERROR_LEN),
    (X_CO2_HEIGHT, DX_CO2_HEIGHT, CO2_HEIGHT_LEN),
];

/// Column names of the reference state, for tables.
pub const STATE_NAMES: [&str; STATE_LEN] = [
    "omega_x_body_rad_s",
    "omega_y_body_rad_s",
    "omega_z_body_rad_s",
    "q_w_body_gcrs",
    "q_x_body_gcrs",
    "q_y_body_gcrs",
    "q_z_body_gcrs",
    "n_d_x_body_N_m",
    "n_d_y_body_N_m",
    "n_d_z_body_N_m",
    "k_e_N_m_s_T2",
    "d_inertia_xx_body_kg_m2",
    "d_inertia_yy_body_kg_m2",
    "d_inertia_zz_body_kg_m2",
    "d_inertia_xy_body_kg_m2",
    "d_inertia_xz_body_kg_m2",
    "d_inertia_yz_body_kg_m2",
    "b_err_x_gcrs_nT",
    "b_err_y_gcrs_nT",
    "b_err_z_gcrs_nT",
    "q_w_mag",
    "q_x_mag",
    "q_y_mag",
    "q_z_mag",
    "b_mag_x_nT",
    "b_mag_y_nT",
    "b_mag_z_nT",
    "q_w_sun",
    "q_x_sun",
    "q_y_sun",
    "q_z_sun",
    "q_w_hor",
    "q_x_hor",
    "q_y_hor",
    "q_z_hor",
    "co2_height_bias_km",
    "co2_height_latitude_km",
];

/// Column names of the error state, for tables of 1-sigma values.
pub const ERROR_NAMES: [&str; ERROR_LEN] = [
    "omega_x_body_rad_s",
    "omega_y_body_rad_s",
    "omega_z_body_rad_s",
    "theta_x_body_rad",
    "theta_y_body_rad",
    "theta_z_body_rad",
    "n_d_x_body_N_m",
    "n_d_y_body_N_m",
    "n_d_z_body_N_m",
    "k_e_N_m_s_T2",
    "d_inertia_xx_body_kg_m2",
    "d_inertia_yy_body_kg_m2",
    "d_inertia_zz_body_kg_m2",
    "d_inertia_xy_body_kg_m2",
    "d_inertia_xz_body_kg_m2",
    "d_inertia_yz_body_kg_m2",
    "b_err_x_gcrs_nT",
    "b_err_y_gcrs_nT",
    "b_err_z_gcrs_nT",
    "theta_x_mag_rad",
    "theta_y_mag_rad",
    "theta_z_mag_rad",
    "b_mag_x_nT",
    "b_mag_y_nT",
    "b_mag_z_nT",
    "theta_x_sun_rad",
    "theta_y_sun_rad",
    "theta_z_sun_rad",
    "theta_x_hor_rad",
    "theta_y_hor_rad",
    "theta_z_hor_rad",
    "co2_height_bias_km",
    "co2_height_latitude_km",
];

/// An error-state vector.
pub type ErrorVector = SVector<f64, ERROR_LEN>;
/// A square-root information matrix over the error state (upper triangular).
pub type SqrtInfo = SMatrix<f64, ERROR_LEN, ERROR_LEN>;
/// The transition matrix of the dynamic block (δω, δθ, δn_d, δk_e).
pub type DynamicTransition = SMatrix<f64, DYNAMIC_LEN, DYNAMIC_LEN>;

/// The reference state, each element named with its frame and unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceState {
    pub omega_body_rad_s: Vector3<f64>,
    pub q_body_gcrs: Quaternion,
    pub n_d_body_N_m: Vector3<f64>,
    pub k_e_N_m_s_T2: f64,
    /// Inertia error (xx, yy, zz, xy, xz, yz), body axes: the inertia the dynamics use is the
    /// nominal plus it.
    pub d_inertia_body_kg_m2: Vector6<f64>,
    /// Magnetometer misalignment; `q_mag_body = q_mag ⊗ q_mag_body_nominal`.
    pub q_mag: Quaternion,
    /// Magnetometer bias in its own axes.
    pub b_mag_nT: Vector3<f64>,
    /// Sun sensor misalignment; `q_sun_body = q_sun ⊗ q_sun_body_nominal`.
    pub q_sun: Quaternion,
    /// Horizon sensor misalignment; `q_hor_body = q_hor ⊗ q_hor_body_nominal`.
    pub q_hor: Quaternion,
    /// Field-model error: the field at the spacecraft is `B_model + b_err`, GCRS components.
    pub b_err_gcrs_nT: Vector3<f64>,
    /// The infrared horizon's height error, constant part: the height is the configured
    /// `co2_height_km` plus this plus `co2_height_latitude_km cos 2φ`.
    pub co2_height_bias_km: f64,
    /// The amplitude of the height's latitude profile, `cos 2φ` at the tangent point.
    pub co2_height_latitude_km: f64,
}

/// Why a state vector was refused.
#[derive(Clone, Debug, PartialEq)]
pub struct StateError(pub String);

impl std::fmt::Display for StateError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for StateError {}

fn vector3_at(x: &[f64; STATE_LEN], i: usize) -> Vector3<f64> {
    Vector3::new(x[i], x[i + 1], x[i + 2])
}

fn quaternion_at(x: &[f64; STATE_LEN], i: usize) -> Quaternion {
    Quaternion::new(x[i], x[i + 1], x[i + 2], x[i + 3])
}

impl ReferenceState {
    /// A state with the given attitude and rate and every other element at its neutral value
    /// (no disturbance, no eddy currents, no misalignment, no bias, no field-model error).
    pub fn new(q_body_gcrs: Quaternion, omega_body_rad_s: Vector3<f64>) -> Self {
        Self {
            omega_body_rad_s,
            q_body_gcrs,
            n_d_body_N_m: Vector3::zeros(),
            k_e_N_m_s_T2: 0.0,
            d_inertia_body_kg_m2: Vector6::zeros(),
            q_mag: Quaternion::IDENTITY,
            b_mag_nT: Vector3::zeros(),
            q_sun: Quaternion::IDENTITY,
            q_hor: Quaternion::IDENTITY,
            b_err_gcrs_nT: Vector3::zeros(),
            co2_height_bias_km: 0.0,
            co2_height_latitude_km: 0.0,
        }
    }

    /// From the 37 numbers in the order of the module table. Every number must be finite and
    /// each quaternion unit to [`UNIT_NORM_TOLERANCE`]; the quaternions are then normalized
    /// exactly. `name` is used in the error sentence.
    pub fn from_array(name: &str, x: &[f64; STATE_LEN]) -> Result<Self, StateError> {
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(StateError(format!(
                "{name}[{i}] ({}) is {}; expected finite numbers",
                STATE_NAMES[i], x[i]
            )));
        }
        let mut state = Self {
            omega_body_rad_s: vector3_at(x, X_OMEGA),
            q_body_gcrs: quaternion_at(x, X_Q_BODY_GCRS),
            n_d_body_N_m: vector3_at(x, X_N_D),
            k_e_N_m_s_T2: x[X_K_E],
            d_inertia_body_kg_m2: Vector6::from_column_slice(
                &x[X_D_INERTIA..X_D_INERTIA + INERTIA_ERROR_LEN],
            ),
            q_mag: quaternion_at(x, X_Q_MAG),
            b_mag_nT: vector3_at(x, X_B_MAG),
            q_sun: quaternion_at(x, X_Q_SUN),
            q_hor: quaternion_at(x, X_Q_HOR),
            b_err_gcrs_nT: vector3_at(x, X_B_ERR),
            co2_height_bias_km: x[X_CO2_HEIGHT],
            co2_height_latitude_km: x[X_CO2_HEIGHT + 1],
        };
        for (offset, _) in MULTIPLICATIVE_BLOCKS {
            let q = state.quaternion(offset);
            if !q.is_unit(UNIT_NORM_TOLERANCE) {
                return Err(StateError(format!(
                    "{name}[{offset}:{}] (the quaternion starting at {}) has norm {:.9}; \
                     expected a unit quaternion (norm within {UNIT_NORM_TOLERANCE:e} of 1)",
                    offset + 4,
                    STATE_NAMES[offset],
                    q.norm()
                )));
            }
            *state.quaternion_mut(offset) = q.normalize().unwrap_or(q);
        }
        Ok(state)
    }

    /// The 37 numbers, quaternions in the canonical sign `w >= 0`.
    pub fn to_array(&self) -> [f64; STATE_LEN] {
        let mut x = [0.0; STATE_LEN];
        x[X_OMEGA..X_OMEGA + 3].copy_from_slice(self.omega_body_rad_s.as_slice());
        x[X_N_D..X_N_D + 3].copy_from_slice(self.n_d_body_N_m.as_slice());
        x[X_K_E] = self.k_e_N_m_s_T2;
        x[X_D_INERTIA..X_D_INERTIA + INERTIA_ERROR_LEN]
            .copy_from_slice(self.d_inertia_body_kg_m2.as_slice());
        x[X_B_MAG..X_B_MAG + 3].copy_from_slice(self.b_mag_nT.as_slice());
        x[X_B_ERR..X_B_ERR + 3].copy_from_slice(self.b_err_gcrs_nT.as_slice());
        x[X_CO2_HEIGHT] = self.co2_height_bias_km;
        x[X_CO2_HEIGHT + 1] = self.co2_height_latitude_km;
        for (offset, _) in MULTIPLICATIVE_BLOCKS {
            x[offset..offset + 4].copy_from_slice(&self.quaternion(offset).canonical().to_array());
        }
        x
    }

    fn quaternion(&self, offset: usize) -> Quaternion {
        match offset {
            X_Q_BODY_GCRS => self.q_body_gcrs,
            X_Q_MAG => self.q_mag,
            X_Q_SUN => self.q_sun,
            _ => self.q_hor,
        }
    }

    fn quaternion_mut(&mut self, offset: usize) -> &mut Quaternion {
        match offset {
            X_Q_BODY_GCRS => &mut self.q_body_gcrs,
            X_Q_MAG => &mut self.q_mag,
            X_Q_SUN => &mut self.q_sun,
            _ => &mut self.q_hor,
        }
    }

    /// `x ⊕ δx`: the state whose error relative to `self` is `dx` (multiplicative for the four
    /// quaternions, `δq(δθ) ⊗ q`; the rate `A(δq(δθ)) (ω + δω)`; additive for the rest).
    pub fn plus(&self, dx: &ErrorVector) -> Self {
        let block = |i: usize| Vector3::new(dx[i], dx[i + 1], dx[i + 2]);
        let dq = Quaternion::from_rotation_vector(&block(DX_THETA));
        Self {
            omega_body_rad_s: dq.rotate(&(self.omega_body_rad_s + block(DX_OMEGA))),
            q_body_gcrs: self.q_body_gcrs.apply_error(&block(DX_THETA)),
            n_d_body_N_m: self.n_d_body_N_m + block(DX_N_D),
            k_e_N_m_s_T2: self.k_e_N_m_s_T2 + dx[DX_K_E],
            d_inertia_body_kg_m2: self.d_inertia_body_kg_m2
                + dx.fixed_rows::<INERTIA_ERROR_LEN>(DX_D_INERTIA),
            q_mag: self.q_mag.apply_error(&block(DX_THETA_MAG)),
            b_mag_nT: self.b_mag_nT + block(DX_B_MAG),
            q_sun: self.q_sun.apply_error(&block(DX_THETA_SUN)),
            q_hor: self.q_hor.apply_error(&block(DX_THETA_HOR)),
            b_err_gcrs_nT: self.b_err_gcrs_nT + block(DX_B_ERR),
            co2_height_bias_km: self.co2_height_bias_km + dx[DX_CO2_HEIGHT],
            co2_height_latitude_km: self.co2_height_latitude_km + dx[DX_CO2_HEIGHT + 1],
        }
    }

    /// `self ⊖ reference`: the error `δx` with `reference ⊕ δx = self` (rotation vectors of
    /// `q ⊗ q_ref^-1` for the quaternions, `A(δq)ᵀ ω − ω_ref` for the rate, differences for
    /// the rest).
    pub fn minus(&self, reference: &Self) -> ErrorVector {
        let mut dx = ErrorVector::zeros();
        let mut put = |i: usize, v: Vector3<f64>| dx.fixed_rows_mut::<3>(i).copy_from(&v);
        let dq_body = self
            .q_body_gcrs
            .multiply(&reference.q_body_gcrs.conjugate());
        put(
            DX_OMEGA,
            dq_body.conjugate().rotate(&self.omega_body_rad_s) - reference.omega_body_rad_s,
        );
        put(DX_N_D, self.n_d_body_N_m - reference.n_d_body_N_m);
        put(DX_B_MAG, self.b_mag_nT - reference.b_mag_nT);
        put(DX_B_ERR, self.b_err_gcrs_nT - reference.b_err_gcrs_nT);
        for (offset, error_offset) in MULTIPLICATIVE_BLOCKS {
            let dq = self
                .quaternion(offset)
                .multiply(&reference.quaternion(offset).conjugate());
            put(error_offset, dq.rotation_vector());
        }
        dx[DX_K_E] = self.k_e_N_m_s_T2 - reference.k_e_N_m_s_T2;
        dx.fixed_rows_mut::<INERTIA_ERROR_LEN>(DX_D_INERTIA)
            .copy_from(&(self.d_inertia_body_kg_m2 - reference.d_inertia_body_kg_m2));
        dx[DX_CO2_HEIGHT] = self.co2_height_bias_km - reference.co2_height_bias_km;
        dx[DX_CO2_HEIGHT + 1] = self.co2_height_latitude_km - reference.co2_height_latitude_km;
        dx
    }
}

/// Moves a square-root information matrix between the body-axes rate error `δω_b` and the
/// filter's `δω` (state module), `δω_b = δω + [ω x] δθ`: `sign` 1 takes `R` about
/// `[δω_b, δθ, ...]` to `R` about `[δω, δθ, ...]` (`R ← R (I + L)`), −1 back (`R (I − L)`).
/// `R` must be upper triangular: then only the attitude columns' first three rows change,
/// by the rate columns' (the only rows they fill) times `±[ω x]`, and `R` stays triangular.
/// Nothing below the diagonal is read.
pub fn rate_error_columns(r: &mut SqrtInfo, omega_rad_s: &Vector3<f64>, sign: f64) {
    let change = r.fixed_view::<3, 3>(DX_OMEGA, DX_OMEGA) * skew(omega_rad_s) * sign;
    r.fixed_view_mut::<3, 3>(DX_OMEGA, DX_THETA)
        .add_assign(&change);
}
