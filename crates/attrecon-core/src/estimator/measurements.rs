//! The estimator's sensor models: predicted measurements and their analytic Jacobians with
//! respect to the error state (the perturbation is the filter's own `⊕`).
//!
//! Perturbation rules used throughout (`A_true = (I - [δθ x]) A_ref` for the attitude and each
//! misalignment): a body vector `v_body = A v_gcrs` moves by `[v_body x] δθ`, and a sensor
//! vector `v_s = A_s_body v_body` moves by `A_s_body [v_body x] δθ + [v_s x] δθ_s`.
//!
//! * Fine sun sensor: `s = A(q_sun ⊗ q_sun_nom) A(q) sun_gcrs`, `α = atan2(s_x, s_z)`,
//!   `β = atan2(s_y, s_z)`.
//! * Sighting: the sun sensor's angles of a point source in a sighting frame of known
//!   mounting, `s = A(q_frame_body) A(q) u_gcrs`; its Jacobian is on the attitude alone.
//! * Magnetometer: `y = A(q_mag ⊗ q_mag_nom) A(q) (B_gcrs + b_err_gcrs) + b_mag`, `B_gcrs`
//!   the model field (IGRF) and `b_err_gcrs` the estimated field-model error.
//! * Horizon crossing indicator: the smooth crossing function `g` of docs/models/estimator.md
//!   on the WGS-84 ellipsoid inflated by the CO2 height; the measurement is `0 = g + ν`. The
//!   height is the configured one plus the state's profile `bias + latitude cos 2φ`, φ the
//!   geocentric latitude of the line of sight's closest point to the Earth's centre (the
//!   tangent point near a crossing), so it moves with the line of sight.

// Unit symbols keep their case in names (`b_gcrs_nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use super::state::{
    ReferenceState, DX_B_ERR, DX_B_MAG, DX_CO2_HEIGHT, DX_THETA, DX_THETA_HOR, DX_THETA_MAG,
    DX_THETA_SUN, ERROR_LEN,
};
use crate::quaternion::{skew, Quaternion};
use nalgebra::{Matrix3, RowVector3, SMatrix, Vector2, Vector3};
use std::fmt;

/// WGS-84 semi-major axis (km).
pub const WGS84_A_KM: f64 = 6378.137;
/// WGS-84 semi-minor (polar) axis (km).
pub const WGS84_C_KM: f64 = 6356.752314245;

/// Below this sine of the angle between the horizon sensor's line of sight and the nadir (or
/// anti-nadir), the crossing function's gradient is undefined; a real crossing is ~60 deg
/// from the nadir at 740 km.
const MIN_NADIR_SINE: f64 = 1e-9;

/// Why a prediction has no meaning at this state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GeometryError {
    /// The Sun is behind the sun sensor's plane (`s_z <= 0`): the angles are undefined.
    SunBehindSensor { s_z: f64 },
    /// The spacecraft is inside the inflated ellipsoid (`|r'| <= 1`).
    InsideHorizon { scaled_distance: f64 },
    /// The horizon sensor looks straight at the nadir or the zenith.
    LineOfSightAlongVertical,
    /// A sighted source is behind its frame's plane (`s_z <= 0`).
    SourceBehindFrame { s_z: f64 },
}

impl fmt::Display for GeometryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GeometryError::SunBehindSensor { s_z } => write!(
                f,
                "the Sun is behind the sun sensor (boresight component {s_z}); expected a \
                 positive component along the boresight"
            ),
            GeometryError::InsideHorizon { scaled_distance } => write!(
                f,
                "the spacecraft is inside the infrared horizon (scaled distance \
                 {scaled_distance}); expected a scaled distance above 1"
            ),
            GeometryError::SourceBehindFrame { s_z } => write!(
                f,
                "the sighted source is behind its frame (boresight component {s_z}); expected \
                 a positive component along the boresight"
            ),
            GeometryError::LineOfSightAlongVertical => f.write_str(
                "the horizon sensor's line of sight is along the local vertical; expected it \
                 to be inclined to it",
            ),
        }
    }
}

impl std::error::Error for GeometryError {}

/// A predicted measurement of `P` components and its Jacobian.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction<const P: usize> {
    pub value: SMatrix<f64, P, 1>,
    pub jacobian: SMatrix<f64, P, ERROR_LEN>,
}

fn sensor_matrix(q_mis: &Quaternion, q_nominal: &Quaternion) -> Matrix3<f64> {
    q_mis.multiply(q_nominal).to_dcm()
}

/// The sun sensor's angles `[α, β] = [atan2(x, z), atan2(y, z)]` of a direction in sensor
/// axes (boresight +z); the sightings use the same convention.
fn angles(s: &Vector3<f64>) -> Vector2<f64> {
    Vector2::new(s.x.atan2(s.z), s.y.atan2(s.z))
}

/// `∂[α, β]/∂s` of [`angles`].
fn d_angles_d_direction(s: &Vector3<f64>) -> SMatrix<f64, 2, 3> {
    let xz = s.x * s.x + s.z * s.z;
    let yz = s.y * s.y + s.z * s.z;
    SMatrix::<f64, 2, 3>::new(
        s.z / xz,
        0.0,
        -s.x / xz, //
        0.0,
        s.z / yz,
        -s.y / yz,
    )
}

/// Fine sun sensor angles `[α, β]` (rad) and their Jacobian, for the Sun direction `sun_gcrs`
/// (unit, GCRS) and the nominal mounting `q_sun_body_nominal`.
pub fn sun_sensor_model(
    x: &ReferenceState,
    sun_gcrs: &Vector3<f64>,
    q_sun_body_nominal: &Quaternion,
) -> Result<Prediction<2>, GeometryError> {
    let a_sensor_body = sensor_matrix(&x.q_sun, q_sun_body_nominal);
    let s_body = x.q_body_gcrs.rotate(sun_gcrs);
    let s = a_sensor_body * s_body;
    if s.z.is_nan() || s.z <= 0.0 {
        return Err(GeometryError::SunBehindSensor { s_z: s.z });
    }
    let d_angles_ds = d_angles_d_direction(&s);
    let mut jacobian = SMatrix::<f64, 2, ERROR_LEN>::zeros();
    jacobian
        .fixed_view_mut::<2, 3>(0, DX_THETA)
        .copy_from(&(d_angles_ds * a_sensor_body * skew(&s_body)));
    jacobian
        .fixed_view_mut::<2, 3>(0, DX_THETA_SUN)
        .copy_from(&(d_angles_ds * skew(&s)));
    Ok(Prediction {
        value: angles(&s),
        jacobian,
    })
}

/// A point source's angles `[α, β]` (rad) in a sighting frame, for its apparent direction
/// `direction_gcrs` (unit, GCRS) and the frame's mounting `q_frame_body`, taken as known: the
/// Jacobian is `∂[α, β]/∂s A_frame_body [s_body x]` on the attitude error and zero elsewhere.
pub fn sighting_model(
    x: &ReferenceState,
    direction_gcrs: &Vector3<f64>,
    q_frame_body: &Quaternion,
) -> Result<Prediction<2>, GeometryError> {
    let a_frame_body = q_frame_body.to_dcm();
    let s_body = x.q_body_gcrs.rotate(direction_gcrs);
    let s = a_frame_body * s_body;
    if s.z.is_nan() || s.z <= 0.0 {
        return Err(GeometryError::SourceBehindFrame { s_z: s.z });
    }
    let d_angles_ds = d_angles_d_direction(&s);
    let mut jacobian = SMatrix::<f64, 2, ERROR_LEN>::zeros();
    jacobian
        .fixed_view_mut::<2, 3>(0, DX_THETA)
        .copy_from(&(d_angles_ds * a_frame_body * skew(&s_body)));
    Ok(Prediction {
        value: angles(&s),
        jacobian,
    })
}

/// Magnetometer reading (nT, sensor axes) and its Jacobian, for the model field `b_gcrs_nT`
/// (the state's field-model error is added to it).
pub fn magnetometer_model(
    x: &ReferenceState,
    b_gcrs_nT: &Vector3<f64>,
    q_mag_body_nominal: &Quaternion,
) -> Prediction<3> {
    let a_sensor_body = sensor_matrix(&x.q_mag, q_mag_body_nominal);
    let b_body_nT = x.q_body_gcrs.rotate(&(b_gcrs_nT + x.b_err_gcrs_nT));
    let b_sensor_nT = a_sensor_body * b_body_nT;
    let mut jacobian = SMatrix::<f64, 3, ERROR_LEN>::zeros();
    jacobian
        .fixed_view_mut::<3, 3>(0, DX_THETA)
        .copy_from(&(a_sensor_body * skew(&b_body_nT)));
    jacobian
        .fixed_view_mut::<3, 3>(0, DX_THETA_MAG)
        .copy_from(&skew(&b_sensor_nT));
    jacobian
        .fixed_view_mut::<3, 3>(0, DX_B_MAG)
        .copy_from(&Matrix3::identity());
    jacobian
        .fixed_view_mut::<3, 3>(0, DX_B_ERR)
        .copy_from(&(a_sensor_body * x.q_body_gcrs.to_dcm()));
    Prediction {
        value: b_sensor_nT + x.b_mag_nT,
        jacobian,
    }
}

/// Where the spacecraft is when a horizon crossing is reported, as Python computes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HorizonGeometry {
    pub r_itrs_km: Vector3<f64>,
    /// `x_itrs = gcrs_to_itrs x_gcrs` (precession, nutation, Earth rotation, polar motion).
    pub gcrs_to_itrs: Matrix3<f64>,
    /// Orbital velocity (km/s); it only enters the rate `dg/dt` that scales the timing noise,
    /// and zero is an acceptable stand-in (the orbital motion is ~1 % of that rate).
    pub v_gcrs_km_s: Vector3<f64>,
}

/// The horizon crossing function at a state, with everything its measurement update needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HorizonPrediction {
    /// `g` (rad): negative while the line of sight is on the Earth.
    pub g_rad: f64,
    /// `∂g/∂δx`.
    pub jacobian: SMatrix<f64, 1, ERROR_LEN>,
    /// `dg/dt` along the motion (spin and orbit) at this state (rad/s): negative at Earth-in.
    pub g_rate_rad_s: f64,
    /// `∂g/∂h` for the CO2 height h (rad/km).
    pub dg_dh_rad_per_km: f64,
}

impl HorizonPrediction {
    /// `σ_g = sqrt((|dg/dt| σ_t)^2 + (∂g/∂h σ_h)^2)` (rad).
    pub fn sigma_rad(&self, timing_sigma_s: f64, height_sigma_km: f64) -> f64 {
        (self.g_rate_rad_s * timing_sigma_s).hypot(self.dg_dh_rad_per_km * height_sigma_km)
    }
}

/// The horizon crossing function `g = angle(u', -r') - asin(1/|r'|)` in ITRS, scaled by
/// `S = diag(1, 1, a_h/c_h)` (`r' = S r / a_h`, `u' = S u / |S u|`, `a_h = a + h`,
/// `c_h = c + h`), for `u` the line of sight (sensor +z of `q_hor ⊗ q_hor_body_nominal`) and
/// `h = co2_height_km + bias + latitude cos 2φ` from the state's CO2 height profile.
pub fn horizon_model(
    x: &ReferenceState,
    geometry: &HorizonGeometry,
    q_hor_body_nominal: &Quaternion,
    co2_height_km: f64,
) -> Result<HorizonPrediction, GeometryError> {
    let a_body_gcrs = x.q_body_gcrs.to_dcm();
    let a_sensor_body = sensor_matrix(&x.q_hor, q_hor_body_nominal);
    let m = &geometry.gcrs_to_itrs;
    // Sensor +z in body axes: the third row of A_sensor_body.
    let u_body = a_sensor_body.row(2).transpose();
    let u_gcrs = a_body_gcrs.transpose() * u_body;
    let u = m * u_gcrs;
    let r = &geometry.r_itrs_km;

    // The tangent point p = r + (-r·u) u and cos 2φ = 1 - 2 p_z² / |p|² (no pole singularity).
    let along_km = -r.dot(&u);
    let tangent = r + u * along_km;
    let tangent_sq = tangent.norm_squared();
    let cos_2lat = 1.0 - 2.0 * tangent.z * tangent.z / tangent_sq;
    let height_km = co2_height_km + x.co2_height_bias_km + x.co2_height_latitude_km * cos_2lat;
    let a_h = WGS84_A_KM + height_km;
    let c_h = WGS84_C_KM + height_km;
    let k = a_h / c_h;
    let r_scaled = Vector3::new(r.x / a_h, r.y / a_h, r.z / c_h);
    let rho = r_scaled.norm();
    if rho.is_nan() || rho <= 1.0 {
        return Err(GeometryError::InsideHorizon {
            scaled_distance: rho,
        });
    }
    let su = Vector3::new(u.x, u.y, k * u.z);
    let su_norm = su.norm();
    let u_scaled = su / su_norm;
    let n = -r_scaled / rho;
    let cos_t = u_scaled.dot(&n);
    let sin_t = u_scaled.cross(&n).norm();
    if sin_t.is_nan() || sin_t <= MIN_NADIR_SINE {
        return Err(GeometryError::LineOfSightAlongVertical);
    }
    let g_rad = sin_t.atan2(cos_t) - (1.0 / rho).asin();

    // ∂θ/∂u' on the unit sphere, and through u' = S u / |S u| to the raw ITRS u.
    let away_from_nadir = n - u_scaled * cos_t;
    let dg_du_scaled: RowVector3<f64> = -away_from_nadir.transpose() / sin_t;
    let dg_du_at_height =
        RowVector3::new(dg_du_scaled.x, dg_du_scaled.y, dg_du_scaled.z * k) / su_norm;

    // ∂g/∂r' and from it ∂g/∂r (ITRS) and the height sensitivity.
    let toward_los = u_scaled - n * cos_t;
    let dg_dr_scaled: RowVector3<f64> =
        toward_los.transpose() / (rho * sin_t) - n.transpose() / (rho * (rho * rho - 1.0).sqrt());
    let dg_dr = RowVector3::new(
        dg_dr_scaled.x / a_h,
        dg_dr_scaled.y / a_h,
        dg_dr_scaled.z / c_h,
    );
    let dr_scaled_dh = Vector3::new(-r.x / (a_h * a_h), -r.y / (a_h * a_h), -r.z / (c_h * c_h));
    let dk_dh = (c_h - a_h) / (c_h * c_h);
    let dg_dk = dg_du_scaled.z * u.z / su_norm;
    let dg_dh_rad_per_km = (dg_dr_scaled * dr_scaled_dh)[0] + dg_dk * dk_dh;

    // The height follows the tangent point as u turns: ∂cos2φ/∂p = -4 p_z (|p|² e_z - p_z p)ᵀ
    // / |p|⁴ and ∂p/∂u = (-r·u) I - u rᵀ.
    let dcos_dp = (Vector3::z() * tangent_sq - tangent * tangent.z).transpose()
        * (-4.0 * tangent.z / (tangent_sq * tangent_sq));
    let dp_du = Matrix3::identity() * along_km - u * r.transpose();
    let dg_du = dg_du_at_height + dcos_dp * dp_du * (dg_dh_rad_per_km * x.co2_height_latitude_km);
    let dg_du_gcrs = dg_du * m;
    // u_gcrs = A^T u_body: ∂/∂δθ = -A^T [u_body x]; ∂u_body/∂δθ_hor = -A_sb^T [e_z x].
    let dg_du_body = dg_du_gcrs * a_body_gcrs.transpose();
    let mut jacobian = SMatrix::<f64, 1, ERROR_LEN>::zeros();
    jacobian
        .fixed_view_mut::<1, 3>(0, DX_THETA)
        .copy_from(&(-dg_du_body * skew(&u_body)));
    jacobian
        .fixed_view_mut::<1, 3>(0, DX_THETA_HOR)
        .copy_from(&(-dg_du_body * a_sensor_body.transpose() * skew(&Vector3::z())));
    jacobian[DX_CO2_HEIGHT] = dg_dh_rad_per_km;
    jacobian[DX_CO2_HEIGHT + 1] = dg_dh_rad_per_km * cos_2lat;

    // dg/dt: the line of sight turns with the body (du_gcrs/dt = A^T (ω x u_body)) and the
    // spacecraft moves, the tangent point with it (∂p/∂r = I - u uᵀ). Earth rotation turns u
    // and r together about the ITRS z axis, which commutes with S and keeps the latitude, so
    // it leaves g unchanged and is left out.
    let dp_dr = Matrix3::identity() - u * u.transpose();
    let dg_dr = dg_dr + dcos_dp * dp_dr * (dg_dh_rad_per_km * x.co2_height_latitude_km);
    let du_gcrs_dt = a_body_gcrs.transpose() * x.omega_body_rad_s.cross(&u_body);
    let g_rate_rad_s = (dg_du_gcrs * du_gcrs_dt)[0] + (dg_dr * (m * geometry.v_gcrs_km_s))[0];
    Ok(HorizonPrediction {
        g_rad,
        jacobian,
        g_rate_rad_s,
        dg_dh_rad_per_km,
    })
}

/// The angle (rad) between the horizon sensor's line of sight (sensor +z of `q_hor ⊗
/// q_hor_body_nominal`) and a direction `target_gcrs` (unit), and its Jacobian: how far the
/// line of sight passes from the Moon's centre at a crossing's time. The line of sight
/// `u = Aᵀ A_sbᵀ e_z` turns by `−Aᵀ [u_body×] δθ` and `−Aᵀ A_sbᵀ [e_z×] δθ_hor`; the angle
/// changes by `−eᵀ δu`, `e` the unit tangent from `u` toward the target (any tangent when the
/// two coincide, where the angle's gradient has no direction).
pub fn line_of_sight_angle_model(
    x: &ReferenceState,
    target_gcrs: &Vector3<f64>,
    q_hor_body_nominal: &Quaternion,
) -> Prediction<1> {
    let a_body_gcrs = x.q_body_gcrs.to_dcm();
    let a_sensor_body = sensor_matrix(&x.q_hor, q_hor_body_nominal);
    let u_body = a_sensor_body.row(2).transpose();
    let u = a_body_gcrs.transpose() * u_body;
    let across = target_gcrs - u * u.dot(target_gcrs);
    let sine = across.norm();
    let angle = sine.atan2(u.dot(target_gcrs));
    let toward = if sine > MIN_NADIR_SINE {
        across / sine
    } else {
        // Any unit vector perpendicular to u.
        let other = if u.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        u.cross(&other).normalize()
    };
    // ∂angle/∂u_gcrs = −eᵀ, and through u_gcrs = Aᵀ u_body.
    let d_angle_du_body = -toward.transpose() * a_body_gcrs.transpose();
    let mut jacobian = SMatrix::<f64, 1, ERROR_LEN>::zeros();
    jacobian
        .fixed_view_mut::<1, 3>(0, DX_THETA)
        .copy_from(&(-d_angle_du_body * skew(&u_body)));
    jacobian
        .fixed_view_mut::<1, 3>(0, DX_THETA_HOR)
        .copy_from(&(-d_angle_du_body * a_sensor_body.transpose() * skew(&Vector3::z())));
    Prediction {
        value: SMatrix::<f64, 1, 1>::new(angle),
        jacobian,
    }
}
