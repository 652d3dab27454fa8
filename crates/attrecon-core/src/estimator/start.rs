//! The deterministic start: TRIAD from two vector pairs, the rate from two fixes, and the
//! a-priori information of every error state.
//!
//! TRIAD (Markley & Crassidis 2014, sec. 5.2) matches the primary vector exactly and uses the
//! secondary only for the rotation about it. With the Sun as the primary (0.02 deg) and the
//! field as the secondary (its direction known to ~0.1-0.3 deg), the attitude about the Sun
//! line is the weak axis. A failed magnetometer is the same call with the nadir direction (or
//! any other known pair) as the secondary.

// Unit symbols keep their case in names (`b_gcrs_nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use super::config::FIELD_ERROR_OFF_SIGMA_NT;
use super::state::{
    ErrorVector, SqrtInfo, CO2_HEIGHT_LEN, DX_B_ERR, DX_B_MAG, DX_CO2_HEIGHT, DX_D_INERTIA, DX_K_E,
    DX_N_D, DX_OMEGA, DX_THETA, DX_THETA_HOR, DX_THETA_MAG, DX_THETA_SUN, ERROR_LEN, ERROR_NAMES,
    INERTIA_ERROR_LEN,
};
use super::EstimatorError;
use crate::quaternion::{skew, Quaternion};
use nalgebra::{Matrix3, Vector2, Vector3, Vector6};

/// Smallest angle (rad) between the two vectors of each TRIAD pair: below 1 deg the rotation
/// about the primary is known only to (secondary error) / sin(angle), more than 60 times the
/// secondary's own error; wait for a better-placed pair instead.
pub const MIN_TRIAD_SEPARATION_RAD: f64 = 0.017_453_292_519_943_295;

/// The Sun direction in body axes from the fine sun sensor's angles (rad) through the nominal
/// mounting: `s_sensor ∝ (tan α, tan β, 1)`, `s_body = A(q_sun_body)ᵀ s_sensor`.
pub fn sun_body_from_angles(
    alpha_rad: f64,
    beta_rad: f64,
    q_sun_body: &Quaternion,
) -> Result<Vector3<f64>, EstimatorError> {
    let limit = std::f64::consts::FRAC_PI_2;
    if !(alpha_rad.abs() < limit && beta_rad.abs() < limit) {
        return Err(EstimatorError::Start(format!(
            "the sun sensor angles are alpha = {alpha_rad} rad, beta = {beta_rad} rad; \
             expected both inside (-pi/2, pi/2)"
        )));
    }
    let s_sensor = Vector3::new(alpha_rad.tan(), beta_rad.tan(), 1.0).normalize();
    Ok(q_sun_body.conjugate().rotate(&s_sensor))
}

/// The field in body axes from a magnetometer reading (nT, sensor axes) less a bias prior,
/// through the nominal mounting: `A(q_mag_body)ᵀ (y - b)`.
pub fn mag_body_from_reading(
    reading_nT: &Vector3<f64>,
    bias_prior_nT: &Vector3<f64>,
    q_mag_body: &Quaternion,
) -> Vector3<f64> {
    q_mag_body.conjugate().rotate(&(reading_nT - bias_prior_nT))
}

fn unit(name: &str, v: &Vector3<f64>) -> Result<Vector3<f64>, EstimatorError> {
    let norm = v.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return Err(EstimatorError::Start(format!(
            "{name} is {:?}; expected a finite non-zero vector",
            v.as_slice()
        )));
    }
    Ok(v / norm)
}

fn separation(name: &str, a: &Vector3<f64>, b: &Vector3<f64>) -> Result<(), EstimatorError> {
    let angle = a.cross(b).norm().atan2(a.dot(b));
    let allowed = MIN_TRIAD_SEPARATION_RAD..=std::f64::consts::PI - MIN_TRIAD_SEPARATION_RAD;
    if !allowed.contains(&angle) {
        return Err(EstimatorError::Start(format!(
            "the {name} vectors are {:.4} deg apart; expected at least {:.1} deg from parallel \
             or antiparallel for TRIAD",
            angle.to_degrees(),
            MIN_TRIAD_SEPARATION_RAD.to_degrees()
        )));
    }
    Ok(())
}

/// TRIAD: the attitude `q_body_gcrs` with `A primary_gcrs = primary_body` exactly and the
/// secondary in the plane the two body vectors span. The vectors need not be unit.
pub fn triad(
    primary_body: &Vector3<f64>,
    primary_gcrs: &Vector3<f64>,
    secondary_body: &Vector3<f64>,
    secondary_gcrs: &Vector3<f64>,
) -> Result<Quaternion, EstimatorError> {
    let b1 = unit("primary_body", primary_body)?;
    let r1 = unit("primary_gcrs", primary_gcrs)?;
    let b2 = unit("secondary_body", secondary_body)?;
    let r2 = unit("secondary_gcrs", secondary_gcrs)?;
    separation("body", &b1, &b2)?;
    separation("GCRS", &r1, &r2)?;
    let frame = |v1: &Vector3<f64>, v2: &Vector3<f64>| {
        let t2 = v1.cross(v2).normalize();
        Matrix3::from_columns(&[*v1, t2, v1.cross(&t2)])
    };
    // A maps the GCRS triad onto the body triad: A = T_body T_gcrsᵀ.
    let a = frame(&b1, &b2) * frame(&r1, &r2).transpose();
    Ok(Quaternion::from_dcm(&a))
}

/// The covariance (rad^2, body axes) of the TRIAD attitude error for unit-vector errors of
/// `sigma_primary_rad` and `sigma_secondary_rad` per axis normal to each vector. To first
/// order the error is `δθ = M1 n1 + M2 n2` with `M1 = -[b1 x] + b1 (b1·b2) cᵀ / |c|^2`,
/// `M2 = -b1 cᵀ / |c|^2`, `c = b1 x b2`.
pub fn triad_covariance_body_rad2(
    primary_body: &Vector3<f64>,
    secondary_body: &Vector3<f64>,
    sigma_primary_rad: f64,
    sigma_secondary_rad: f64,
) -> Result<Matrix3<f64>, EstimatorError> {
    let b1 = unit("primary_body", primary_body)?;
    let b2 = unit("secondary_body", secondary_body)?;
    separation("body", &b1, &b2)?;
    let c = b1.cross(&b2);
    let c_sq = c.norm_squared();
    let m1 = -skew(&b1) + b1 * c.transpose() * (b1.dot(&b2) / c_sq);
    let m2 = -b1 * c.transpose() / c_sq;
    let normal = |b: &Vector3<f64>| Matrix3::identity() - b * b.transpose();
    Ok(
        m1 * normal(&b1) * m1.transpose() * sigma_primary_rad.powi(2)
            + m2 * normal(&b2) * m2.transpose() * sigma_secondary_rad.powi(2),
    )
}

/// The body rate from two attitude fixes, `rotvec(q2 ⊗ q1^-1) / (t2 - t1)` (rad/s, body
/// axes): exact for a constant rate about a body-fixed axis; the turn between the fixes must
/// stay below half a revolution (25 s at the nominal spin).
pub fn rate_from_fixes(
    q1_body_gcrs: &Quaternion,
    t1_s: f64,
    q2_body_gcrs: &Quaternion,
    t2_s: f64,
) -> Result<Vector3<f64>, EstimatorError> {
    let dt_s = t2_s - t1_s;
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(EstimatorError::Start(format!(
            "the fixes are at t1 = {t1_s} s and t2 = {t2_s} s; expected t2 after t1"
        )));
    }
    Ok(q2_body_gcrs
        .multiply(&q1_body_gcrs.conjugate())
        .rotation_vector()
        / dt_s)
}

/// 1-sigma priors of the error state by group.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PriorSigmas {
    pub omega_rad_s: Vector3<f64>,
    pub attitude_rad: Vector3<f64>,
    pub n_d_N_m: Vector3<f64>,
    pub k_e_N_m_s_T2: f64,
    pub mag_misalignment_rad: Vector3<f64>,
    pub mag_bias_nT: Vector3<f64>,
    pub sun_misalignment_rad: Vector3<f64>,
    pub hor_misalignment_rad: Vector3<f64>,
    /// Field-model error per GCRS axis (nT), normally the process's stationary sigma
    /// `field_error_sigma_nT`; 0 means the field error is off and the states get
    /// [`FIELD_ERROR_OFF_SIGMA_NT`].
    pub field_error_nT: f64,
    /// Inertia error (xx, yy, zz, xy, xz, yz), kg m²; a zero pins that element at the nominal
    /// with [`INERTIA_ERROR_OFF_SIGMA_KG_M2`].
    pub inertia_kg_m2: Vector6<f64>,
    /// The CO2 horizon height profile (bias, latitude term), km; a zero pins that term at
    /// zero with [`CO2_HEIGHT_OFF_SIGMA_KM`].
    pub co2_height_km: Vector2<f64>,
}

/// The prior 1-sigma of an inertia element that is not estimated: tiny against any torque's
/// effect, while `R0` stays finite and invertible.
pub const INERTIA_ERROR_OFF_SIGMA_KG_M2: f64 = 1e-9;

/// The prior 1-sigma of a CO2 height term that is not estimated (km): a millimetre.
pub const CO2_HEIGHT_OFF_SIGMA_KM: f64 = 1e-6;

impl PriorSigmas {
    /// The values in error-state order.
    pub fn to_error_vector(&self) -> ErrorVector {
        let mut s = ErrorVector::zeros();
        for (offset, v) in [
            (DX_OMEGA, &self.omega_rad_s),
            (DX_THETA, &self.attitude_rad),
            (DX_N_D, &self.n_d_N_m),
            (DX_THETA_MAG, &self.mag_misalignment_rad),
            (DX_B_MAG, &self.mag_bias_nT),
            (DX_THETA_SUN, &self.sun_misalignment_rad),
            (DX_THETA_HOR, &self.hor_misalignment_rad),
        ] {
            s.fixed_rows_mut::<3>(offset).copy_from(v);
        }
        s[DX_K_E] = self.k_e_N_m_s_T2;
        let field = if self.field_error_nT == 0.0 {
            FIELD_ERROR_OFF_SIGMA_NT
        } else {
            self.field_error_nT
        };
        s.fixed_rows_mut::<3>(DX_B_ERR).fill(field);
        s.fixed_rows_mut::<INERTIA_ERROR_LEN>(DX_D_INERTIA)
            .copy_from(&self.inertia_kg_m2.map(|v| {
                if v == 0.0 {
                    INERTIA_ERROR_OFF_SIGMA_KG_M2
                } else {
                    v
                }
            }));
        s.fixed_rows_mut::<CO2_HEIGHT_LEN>(DX_CO2_HEIGHT)
            .copy_from(&self.co2_height_km.map(
                |v| {
                    if v == 0.0 {
                        CO2_HEIGHT_OFF_SIGMA_KM
                    } else {
                        v
                    }
                },
            ));
        s
    }
}

/// The a-priori square-root information matrix `R0 = diag(1 / σ)` from the 1-sigma of every
/// error state (all positive and finite: an element without a prior has no information and
/// the first solve would fail).
pub fn a_priori_sqrt_info(sigmas: &ErrorVector) -> Result<SqrtInfo, EstimatorError> {
    if let Some(i) = (0..ERROR_LEN).find(|&i| !(sigmas[i] > 0.0 && sigmas[i].is_finite())) {
        return Err(EstimatorError::Start(format!(
            "the prior sigma of {} (error state {i}) is {}; expected a positive finite number",
            ERROR_NAMES[i], sigmas[i]
        )));
    }
    Ok(SqrtInfo::from_diagonal(&sigmas.map(|s| 1.0 / s)))
}
