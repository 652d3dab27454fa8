//! The gyro estimator: a multiplicative extended Kalman filter (MEKF) that carries the attitude
//! with the rate gyro's readings (no dynamics model), updates it with the magnetometer and the
//! coarse sun sensors' photodiodes, and a Rauch-Tung-Striebel smoother over its record
//! (docs/models/gyro-estimator.md).
//!
//! The error state, in this order: the attitude error `dθ` (rad, body axes, `q_true =
//! dq(dθ) ⊗ q`), the gyro bias `b` (rad/s, gyro axes), the gyro matrix `E` (row-major, nine:
//! scale errors on its diagonal, misalignment off it; a reading is `(I + E) A_gb ω + b`), the
//! magnetometer's residual bias (nT, sensor axes), the field model's error (nT, GCRS, three
//! first-order Gauss-Markov states), the Earth's albedo's error (a Gauss-Markov state added
//! to the nominal albedo), and per photodiode its scale error (a fraction of the
//! nominal scale) and its offset (mA). Everything but the attitude is kept as
//! totals; the attitude error is folded into `q` after each update (the reset). Covariance
//! updates are in Joseph form, symmetrized.

#![allow(non_snake_case)] // unit suffixes (nT, mA) keep their case, as across the core

use crate::quaternion::{skew, Quaternion};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Index of the first parameter after the attitude error.
pub const ATTITUDE: usize = 3;
pub const BIAS: usize = 3;
pub const MATRIX: usize = 6;
pub const MAG_BIAS: usize = 15;
pub const FIELD: usize = 18;
pub const ALBEDO: usize = 21;
pub const CSS: usize = 22;

/// What the filter knows of the sensors, its priors (1 sigma) and its tuning.
#[derive(Clone, Debug)]
pub struct GyroFilterConfig {
    pub q_gyro_body: Quaternion,
    pub q_mag_body: Quaternion,
    /// The gyro's rate noise as a spectral density's square root (rad/s/√Hz).
    pub gyro_noise_rad_s_sqrt_s: f64,
    pub bias_random_walk_rad_s_per_sqrt_s: f64,
    pub bias_prior_rad_s: f64,
    pub scale_prior: f64,
    pub misalignment_prior_rad: f64,
    /// The magnetometer's noise, 1-sigma per axis.
    pub mag_sigma_nT: f64,
    pub mag_bias_prior_nT: f64,
    /// The magnetometer bias's random walk (a hard-iron bias that drifts with currents and
    /// temperature).
    pub mag_bias_random_walk_nT_per_sqrt_s: f64,
    /// The field model's error: each GCRS component's 1-sigma and correlation time.
    pub field_error_nT: f64,
    pub field_error_correlation_s: f64,
    pub css_normals_body: Vec<Vector3<f64>>,
    pub css_scale_mA: Vec<f64>,
    pub css_noise_mA: f64,
    pub css_scale_prior: f64,
    pub css_offset_prior_mA: f64,
    pub albedo_fraction: f64,
    /// The albedo's error about `albedo_fraction`: 1-sigma and correlation time.
    pub albedo_sigma: f64,
    pub albedo_correlation_s: f64,
    /// What the uniformly lit model misses, as a fraction of a face's full-view albedo term.
    pub albedo_error_fraction: f64,
    pub attitude_prior_rad: f64,
    /// The chi-square bound of a measurement block, as a tail probability.
    pub gate_probability: f64,
    /// Between gyro readings farther apart than this the rate is unknown: the attitude's
    /// variance grows by `gap_rate_sigma_rad_s² dt`.
    pub max_gyro_gap_s: f64,
    pub gap_rate_sigma_rad_s: f64,
}

/// The measurement epochs, in time order; NaN where a sensor has nothing.
pub struct GyroFilterInputs {
    pub gyro_t_s: Vec<f64>,
    pub gyro_rad_s: Vec<Vector3<f64>>,
    pub epoch_t_s: Vec<f64>,
    pub mag_nT: Vec<Vector3<f64>>,
    pub field_gcrs_nT: Vec<Vector3<f64>>,
    /// `(epoch, diode)` row-major.
    pub css_mA: Vec<f64>,
    pub sun_gcrs: Vec<Vector3<f64>>,
    pub lit_fraction: Vec<f64>,
    pub nadir_gcrs: Vec<Vector3<f64>>,
    /// `R/r`, the Earth's radius over the spacecraft's distance from its centre.
    pub earth_radius_ratio: Vec<f64>,
    /// `cos⁺ ζ`, ζ the Sun's zenith angle at the point below the spacecraft.
    pub sun_zenith_cos: Vec<f64>,
}

/// One measurement component's residual.
#[derive(Clone, Debug)]
pub struct ResidualRow {
    pub epoch: usize,
    /// 0 magnetometer, 1 photodiode.
    pub sensor: u8,
    /// The axis (0, 1, 2) or the diode (0 .. N).
    pub component: usize,
    pub prefit: f64,
    pub postfit: f64,
    pub sigma: f64,
    pub innovation_sigma: f64,
    pub used: bool,
}

/// One measurement block's normalized innovation squared.
#[derive(Clone, Debug)]
pub struct BlockRow {
    pub epoch: usize,
    pub sensor: u8,
    pub dof: usize,
    pub nis: f64,
    pub used: bool,
}

/// The filter's and the smoother's estimates at each epoch from the start.
pub struct GyroFilterOutput {
    pub first_epoch: usize,
    pub q_filter: Vec<Quaternion>,
    pub x_filter: Vec<DVector<f64>>,
    pub p_filter: Vec<DMatrix<f64>>,
    pub q_smooth: Vec<Quaternion>,
    pub x_smooth: Vec<DVector<f64>>,
    pub p_smooth: Vec<DMatrix<f64>>,
    pub residuals: Vec<ResidualRow>,
    pub blocks: Vec<BlockRow>,
}

/// Why a run could not be made.
#[derive(Debug)]
pub enum GyroFilterError {
    Input(String),
    Singular(usize),
}

impl std::fmt::Display for GyroFilterError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GyroFilterError::Input(text) => write!(f, "{text}"),
            GyroFilterError::Singular(epoch) => write!(
                f,
                "the gyro filter's predicted covariance is not positive definite at epoch {epoch}"
            ),
        }
    }
}

impl std::error::Error for GyroFilterError {}

/// The size of the error state for `diodes` photodiodes.
pub fn state_size(diodes: usize) -> usize {
    CSS + 2 * diodes
}

/// The a-priori covariance's diagonal.
pub fn prior_variances(config: &GyroFilterConfig) -> DVector<f64> {
    let n = state_size(config.css_normals_body.len());
    let mut p = DVector::zeros(n);
    for i in 0..3 {
        p[i] = config.attitude_prior_rad.powi(2);
        p[BIAS + i] = config.bias_prior_rad_s.powi(2);
        p[MAG_BIAS + i] = config.mag_bias_prior_nT.powi(2);
        p[FIELD + i] = config.field_error_nT.powi(2);
    }
    p[ALBEDO] = config.albedo_sigma.powi(2);
    for i in 0..3 {
        for j in 0..3 {
            let sigma = if i == j {
                config.scale_prior
            } else {
                config.misalignment_prior_rad
            };
            p[MATRIX + 3 * i + j] = sigma * sigma;
        }
    }
    let diodes = config.css_normals_body.len();
    for d in 0..diodes {
        p[CSS + d] = config.css_scale_prior.powi(2);
        p[CSS + diodes + d] = config.css_offset_prior_mA.powi(2);
    }
    p
}

/// The gyro's matrix `I + E` from the state.
fn gyro_matrix(x: &DVector<f64>) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| x[MATRIX + 3 * i + j] + if i == j { 1.0 } else { 0.0 })
}

/// The gyro reading at `t` (linear between readings, the end readings held), and whether
/// readings lie within `max_gap` on both sides.
pub fn gyro_at(inputs: &GyroFilterInputs, t: f64, max_gap: f64) -> (Vector3<f64>, bool) {
    let times = &inputs.gyro_t_s;
    let k = times.partition_point(|&s| s <= t);
    if k == 0 {
        return (inputs.gyro_rad_s[0], times[0] - t <= max_gap);
    }
    if k == times.len() {
        return (inputs.gyro_rad_s[k - 1], t - times[k - 1] <= max_gap);
    }
    let (t0, t1) = (times[k - 1], times[k]);
    let f = (t - t0) / (t1 - t0);
    let rate = inputs.gyro_rad_s[k - 1] * (1.0 - f) + inputs.gyro_rad_s[k] * f;
    (rate, t1 - t0 <= max_gap)
}

/// The body rate from a gyro reading with the state's bias and matrix, and the Jacobian of the
/// rate on the error state's bias and matrix (3 x 12).
pub fn body_rate(
    config: &GyroFilterConfig,
    x: &DVector<f64>,
    reading: &Vector3<f64>,
) -> (Vector3<f64>, DMatrix<f64>) {
    let m = gyro_matrix(x);
    let m_inv = m.try_inverse().unwrap_or_else(Matrix3::identity);
    let bias = Vector3::new(x[BIAS], x[BIAS + 1], x[BIAS + 2]);
    let corrected_gyro = m_inv * (reading - bias);
    let a_bg = config.q_gyro_body.to_dcm().transpose();
    let omega = a_bg * corrected_gyro;
    let lead = -(a_bg * m_inv);
    let mut jacobian = DMatrix::zeros(3, 12);
    for r in 0..3 {
        for c in 0..3 {
            jacobian[(r, c)] = lead[(r, c)];
            for j in 0..3 {
                // d(E w)_c / dE_cj = w_j.
                jacobian[(r, 3 + 3 * c + j)] = lead[(r, c)] * corrected_gyro[j];
            }
        }
    }
    (omega, jacobian)
}

/// Carry `q`, the state and the covariance from `t0` to `t1` over the gyro's readings (the
/// Gauss-Markov states' means decay toward zero); `phi` accumulates the transition matrix.
#[allow(clippy::too_many_arguments)]
fn propagate(
    config: &GyroFilterConfig,
    inputs: &GyroFilterInputs,
    t0: f64,
    t1: f64,
    q: &mut Quaternion,
    x: &mut DVector<f64>,
    p: &mut DMatrix<f64>,
    phi: &mut DMatrix<f64>,
) {
    let n = x.len();
    // Sub-steps end at every gyro reading between the epochs.
    let times = &inputs.gyro_t_s;
    let mut cuts = vec![t0];
    let first = times.partition_point(|&s| s <= t0);
    for &s in &times[first..] {
        if s >= t1 {
            break;
        }
        cuts.push(s);
    }
    cuts.push(t1);
    let density = config.gyro_noise_rad_s_sqrt_s.powi(2);
    let walk = config.bias_random_walk_rad_s_per_sqrt_s.powi(2);
    for pair in cuts.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let dt = b - a;
        if dt <= 0.0 {
            continue;
        }
        let (g0, near0) = gyro_at(inputs, a, config.max_gyro_gap_s);
        let (g1, near1) = gyro_at(inputs, b, config.max_gyro_gap_s);
        let (w0, j0) = body_rate(config, x, &g0);
        let (w1, _) = body_rate(config, x, &g1);
        // The rotation vector of the step: the trapezoid and its coning term.
        let step = (w0 + w1) * (0.5 * dt) + w0.cross(&w1) * (dt * dt / 12.0);
        let dq = Quaternion::from_rotation_vector(&step);
        *q = dq.multiply(q).normalize().unwrap_or(*q);
        let turn = dq.to_dcm();
        let half = Quaternion::from_rotation_vector(&(step * 0.5)).to_dcm();
        let mut f = DMatrix::<f64>::identity(n, n);
        for r in 0..3 {
            for c in 0..3 {
                f[(r, c)] = turn[(r, c)];
            }
        }
        let field_decay = decay(config.field_error_correlation_s, dt);
        for i in 0..3 {
            f[(FIELD + i, FIELD + i)] = field_decay;
        }
        let albedo_decay = decay(config.albedo_correlation_s, dt);
        f[(ALBEDO, ALBEDO)] = albedo_decay;
        for i in 0..3 {
            x[FIELD + i] *= field_decay;
        }
        x[ALBEDO] *= albedo_decay;
        // The rate's error through the bias and the matrix, over the step.
        let coupling = DMatrix::from_fn(3, 3, |r, c| half[(r, c)]) * &j0 * dt;
        for r in 0..3 {
            for c in 0..12 {
                f[(r, 3 + c)] = coupling[(r, c)];
            }
        }
        let mut new_p = &f * &*p * f.transpose();
        let gap_noise = if near0 && near1 {
            0.0
        } else {
            config.gap_rate_sigma_rad_s.powi(2) * dt
        };
        let field_noise = config.field_error_nT.powi(2) * (1.0 - field_decay * field_decay);
        new_p[(ALBEDO, ALBEDO)] +=
            config.albedo_sigma.powi(2) * (1.0 - albedo_decay * albedo_decay);
        for i in 0..3 {
            new_p[(i, i)] += (density + gap_noise) * dt;
            new_p[(BIAS + i, BIAS + i)] += walk * dt;
            new_p[(FIELD + i, FIELD + i)] += field_noise;
            new_p[(MAG_BIAS + i, MAG_BIAS + i)] +=
                config.mag_bias_random_walk_nT_per_sqrt_s.powi(2) * dt;
        }
        *p = symmetric(new_p);
        *phi = &f * &*phi;
    }
}

/// A Gauss-Markov state's decay over `dt` (1 when it does not decorrelate).
fn decay(correlation_s: f64, dt: f64) -> f64 {
    if correlation_s > 0.0 {
        (-dt / correlation_s).exp()
    } else {
        1.0
    }
}

/// The view factor from a small flat plate to a sphere of uniform radiance: the fraction of
/// what the plate would get facing a uniformly bright hemisphere, for a sphere of angular
/// radius `asin(ratio)` (`ratio = R/r`) whose centre lies at an angle with cosine `cos_tilt`
/// from the plate's normal. The whole sphere in view: `cos_tilt ratio²`; partly below the
/// plate's horizon: the closed form for the part above it.
pub fn sphere_view_factor(ratio: f64, cos_tilt: f64) -> f64 {
    let h = 1.0 / ratio;
    let x = (h * h - 1.0).max(0.0).sqrt();
    let c = cos_tilt.clamp(-1.0, 1.0);
    let s = (1.0 - c * c).sqrt();
    // The sphere's edge is at the plate's horizon where cos_tilt = ±ratio.
    if c >= ratio {
        return c * ratio * ratio;
    }
    if c <= -ratio {
        return 0.0;
    }
    let first = 0.5 - (x / (h * s)).min(1.0).asin() / std::f64::consts::PI;
    let cot = c / s;
    let second = (c * (-x * cot).clamp(-1.0, 1.0).acos()
        - x * (1.0 - h * h * c * c).max(0.0).sqrt())
        / (std::f64::consts::PI * h * h);
    (first + second).max(0.0)
}

fn symmetric(p: DMatrix<f64>) -> DMatrix<f64> {
    (&p + p.transpose()) * 0.5
}

/// Wilson-Hilferty's approximation of the chi-square quantile with tail `tail` for `dof`.
pub fn chi_square_bound(tail: f64, dof: usize) -> f64 {
    let z = normal_upper_quantile(tail);
    let k = dof as f64;
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + z * c.sqrt()).powi(3)
}

/// The standard normal's upper quantile, by bisection on the upper tail `erfc(z/√2)/2`.
fn normal_upper_quantile(tail: f64) -> f64 {
    let (mut low, mut high) = (0.0_f64, 40.0_f64);
    for _ in 0..200 {
        let mid = 0.5 * (low + high);
        if 0.5 * erfc(mid / std::f64::consts::SQRT_2) > tail {
            low = mid;
        } else {
            high = mid;
        }
    }
    0.5 * (low + high)
}

/// The complementary error function (Numerical Recipes' Chebyshev fit, relative error below
/// 1.2e-7).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// A measurement block's model at the estimate: predicted values, Jacobian on the error
/// state, 1-sigmas, and which rows are measured.
struct Block {
    sensor: u8,
    components: Vec<usize>,
    measured: Vec<f64>,
    predicted: Vec<f64>,
    h: DMatrix<f64>,
    sigma: Vec<f64>,
}

fn mag_block(
    config: &GyroFilterConfig,
    inputs: &GyroFilterInputs,
    k: usize,
    q: &Quaternion,
    x: &DVector<f64>,
) -> Option<Block> {
    let m = inputs.mag_nT[k];
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let n = x.len();
    let field_error = Vector3::new(x[FIELD], x[FIELD + 1], x[FIELD + 2]);
    let b_body = q.rotate(&(inputs.field_gcrs_nT[k] + field_error));
    let a_mb = config.q_mag_body.to_dcm();
    let bias = Vector3::new(x[MAG_BIAS], x[MAG_BIAS + 1], x[MAG_BIAS + 2]);
    let predicted = a_mb * b_body + bias;
    let h_att = a_mb * skew(&b_body);
    let h_field = a_mb * q.to_dcm();
    let mut h = DMatrix::zeros(3, n);
    for r in 0..3 {
        for c in 0..3 {
            h[(r, c)] = h_att[(r, c)];
            h[(r, FIELD + c)] = h_field[(r, c)];
        }
        h[(r, MAG_BIAS + r)] = 1.0;
    }
    Some(Block {
        sensor: 0,
        components: vec![0, 1, 2],
        measured: m.iter().copied().collect(),
        predicted: predicted.iter().copied().collect(),
        h,
        sigma: vec![config.mag_sigma_nT; 3],
    })
}

fn css_block(
    config: &GyroFilterConfig,
    inputs: &GyroFilterInputs,
    k: usize,
    q: &Quaternion,
    x: &DVector<f64>,
) -> Option<Block> {
    let diodes = config.css_normals_body.len();
    if diodes == 0 {
        return None;
    }
    let n = x.len();
    let sun_body = q.rotate(&inputs.sun_gcrs[k]);
    let nadir_body = q.rotate(&inputs.nadir_gcrs[k]);
    let lit = inputs.lit_fraction[k];
    let ratio = inputs.earth_radius_ratio[k];
    // The Earth's reflected sunlight on a face, the Earth uniformly lit as below the
    // spacecraft: the albedo times the Sun's zenith cosine there times the view factor.
    let albedo_fraction = config.albedo_fraction + x[ALBEDO];
    let albedo = albedo_fraction * inputs.sun_zenith_cos[k];
    let mut rows = Vec::new();
    for d in 0..diodes {
        let value = inputs.css_mA[k * diodes + d];
        if value.is_finite() {
            rows.push((d, value));
        }
    }
    if rows.is_empty() {
        return None;
    }
    let mut h = DMatrix::zeros(rows.len(), n);
    let mut predicted = Vec::with_capacity(rows.len());
    let mut sigma = Vec::with_capacity(rows.len());
    for (r, &(d, _)) in rows.iter().enumerate() {
        let normal = config.css_normals_body[d];
        let scale = config.css_scale_mA[d] * (1.0 + x[CSS + d]);
        let cos_sun = normal.dot(&sun_body);
        let cos_earth = normal.dot(&nadir_body);
        let view = sphere_view_factor(ratio, cos_earth);
        let light = lit * cos_sun.max(0.0) + albedo * view;
        predicted.push(scale * light + x[CSS + diodes + d]);
        // d(n · A v)/d(dθ) = n^T [A v ×], for the Sun's and the nadir's directions.
        let sun_slope = if cos_sun > 0.0 { scale * lit } else { 0.0 };
        let step = 1e-6;
        let view_slope = (sphere_view_factor(ratio, cos_earth + step)
            - sphere_view_factor(ratio, cos_earth - step))
            / (2.0 * step);
        let row = normal.transpose() * skew(&sun_body) * sun_slope
            + normal.transpose() * skew(&nadir_body) * (scale * albedo * view_slope);
        for c in 0..3 {
            h[(r, c)] = row[c];
        }
        h[(r, CSS + d)] = config.css_scale_mA[d] * light;
        h[(r, ALBEDO)] = scale * inputs.sun_zenith_cos[k] * view;
        h[(r, CSS + diodes + d)] = 1.0;
        // The model takes the Earth's visible cap as lit like the point below: its error (the
        // terminator across the cap) grows as the root of the face's share of a full view,
        // and is a fifth of that with the point below in the dark (only the cap's lit rim).
        let share = (view / (ratio * ratio)).clamp(0.0, 1.0);
        let night = if inputs.sun_zenith_cos[k] > 0.0 {
            1.0
        } else {
            0.2
        };
        let albedo_error = config.albedo_error_fraction
            * scale
            * albedo_fraction.max(0.0)
            * ratio
            * ratio
            * share.sqrt()
            * night;
        sigma.push((config.css_noise_mA.powi(2) + albedo_error.powi(2)).sqrt());
    }
    Some(Block {
        sensor: 1,
        components: rows.iter().map(|&(d, _)| d).collect(),
        measured: rows.iter().map(|&(_, v)| v).collect(),
        predicted,
        h,
        sigma,
    })
}

/// Update with one block (Joseph form); returns whether it was used.
#[allow(clippy::too_many_arguments)]
fn update(
    config: &GyroFilterConfig,
    inputs: &GyroFilterInputs,
    k: usize,
    block: Block,
    q: &mut Quaternion,
    x: &mut DVector<f64>,
    p: &mut DMatrix<f64>,
    residuals: &mut Vec<ResidualRow>,
    blocks: &mut Vec<BlockRow>,
) {
    let m = block.measured.len();
    let n = x.len();
    let innovation = DVector::from_fn(m, |i, _| block.measured[i] - block.predicted[i]);
    let r = DMatrix::from_diagonal(&DVector::from_fn(m, |i, _| block.sigma[i].powi(2)));
    let ph = &*p * block.h.transpose();
    let s = &block.h * &ph + &r;
    let Some(cholesky) = s.clone().cholesky() else {
        return;
    };
    let nis = innovation.dot(&cholesky.solve(&innovation));
    let used = nis <= chi_square_bound(config.gate_probability, m);
    blocks.push(BlockRow {
        epoch: k,
        sensor: block.sensor,
        dof: m,
        nis,
        used,
    });
    let mut postfit = innovation.clone();
    if used {
        let gain = cholesky.solve(&ph.transpose()).transpose();
        let dx = &gain * &innovation;
        let i_kh = DMatrix::<f64>::identity(n, n) - &gain * &block.h;
        *p = symmetric(&i_kh * &*p * i_kh.transpose() + &gain * &r * gain.transpose());
        let dtheta = Vector3::new(dx[0], dx[1], dx[2]);
        *q = q.apply_error(&dtheta);
        for i in ATTITUDE..n {
            x[i] += dx[i];
        }
        let after = match block.sensor {
            0 => mag_block(config, inputs, k, q, x),
            _ => css_block(config, inputs, k, q, x),
        };
        if let Some(after) = after {
            postfit = DVector::from_fn(m, |i, _| after.measured[i] - after.predicted[i]);
        }
    }
    for i in 0..m {
        residuals.push(ResidualRow {
            epoch: k,
            sensor: block.sensor,
            component: block.components[i],
            prefit: innovation[i],
            postfit: postfit[i],
            sigma: block.sigma[i],
            innovation_sigma: s[(i, i)].sqrt(),
            used,
        });
    }
}

/// Run the filter from epoch `first` (attitude `q0` there, parameters `x0`) up to the epoch
/// before `end`, then, with `smoothing`, the smoother back.
pub fn run(
    config: &GyroFilterConfig,
    inputs: &GyroFilterInputs,
    first: usize,
    end: usize,
    q0: Quaternion,
    x0: DVector<f64>,
    smoothing: bool,
) -> Result<GyroFilterOutput, GyroFilterError> {
    let n = state_size(config.css_normals_body.len());
    if x0.len() != n {
        return Err(GyroFilterError::Input(format!(
            "the initial state has {} elements; expected {n}",
            x0.len()
        )));
    }
    if inputs.gyro_t_s.is_empty() {
        return Err(GyroFilterError::Input(
            "the gyro filter needs gyro readings".to_string(),
        ));
    }
    let epochs = end.min(inputs.epoch_t_s.len());
    if first >= epochs {
        return Err(GyroFilterError::Input(format!(
            "the start epoch {first} is not before the end epoch {epochs}"
        )));
    }
    let mut q = q0;
    let mut x = x0;
    let mut p = DMatrix::from_diagonal(&prior_variances(config));
    let mut out = GyroFilterOutput {
        first_epoch: first,
        q_filter: Vec::new(),
        x_filter: Vec::new(),
        p_filter: Vec::new(),
        q_smooth: Vec::new(),
        x_smooth: Vec::new(),
        p_smooth: Vec::new(),
        residuals: Vec::new(),
        blocks: Vec::new(),
    };
    // The record the smoother reads: the transition into each epoch and the prediction there.
    let mut transitions: Vec<DMatrix<f64>> = Vec::new();
    let mut q_predicted: Vec<Quaternion> = Vec::new();
    let mut p_predicted: Vec<DMatrix<f64>> = Vec::new();
    let mut x_predicted: Vec<DVector<f64>> = Vec::new();
    for k in first..epochs {
        if k > first {
            let mut phi = DMatrix::<f64>::identity(n, n);
            propagate(
                config,
                inputs,
                inputs.epoch_t_s[k - 1],
                inputs.epoch_t_s[k],
                &mut q,
                &mut x,
                &mut p,
                &mut phi,
            );
            transitions.push(phi);
            q_predicted.push(q);
            p_predicted.push(p.clone());
            x_predicted.push(x.clone());
        }
        if let Some(block) = mag_block(config, inputs, k, &q, &x) {
            update(
                config,
                inputs,
                k,
                block,
                &mut q,
                &mut x,
                &mut p,
                &mut out.residuals,
                &mut out.blocks,
            );
        }
        if let Some(block) = css_block(config, inputs, k, &q, &x) {
            update(
                config,
                inputs,
                k,
                block,
                &mut q,
                &mut x,
                &mut p,
                &mut out.residuals,
                &mut out.blocks,
            );
        }
        out.q_filter.push(q);
        out.x_filter.push(x.clone());
        out.p_filter.push(p.clone());
    }
    if smoothing {
        smooth(
            &mut out,
            &transitions,
            &q_predicted,
            &x_predicted,
            &p_predicted,
        )?;
    } else {
        out.q_smooth = out.q_filter.clone();
        out.x_smooth = out.x_filter.clone();
        out.p_smooth = out.p_filter.clone();
    }
    Ok(out)
}

/// Rauch-Tung-Striebel on the error state: each epoch's correction is the gain times the
/// next epoch's smoothed estimate less its prediction.
fn smooth(
    out: &mut GyroFilterOutput,
    transitions: &[DMatrix<f64>],
    q_predicted: &[Quaternion],
    x_predicted: &[DVector<f64>],
    p_predicted: &[DMatrix<f64>],
) -> Result<(), GyroFilterError> {
    let count = out.q_filter.len();
    let n = out.x_filter[0].len();
    let mut q_s = vec![out.q_filter[count - 1]; count];
    let mut x_s = vec![out.x_filter[count - 1].clone(); count];
    let mut p_s = vec![out.p_filter[count - 1].clone(); count];
    for k in (0..count - 1).rev() {
        let predicted = &p_predicted[k];
        let Some(cholesky) = predicted.clone().cholesky() else {
            return Err(GyroFilterError::Singular(out.first_epoch + k + 1));
        };
        // C = P_k Φᵀ P_pred⁻¹, from P_pred C ᵀ = Φ P_k.
        let gain = cholesky
            .solve(&(&transitions[k] * &out.p_filter[k]))
            .transpose();
        let attitude = q_s[k + 1]
            .multiply(&q_predicted[k].conjugate())
            .rotation_vector();
        let mut difference = &x_s[k + 1] - &x_predicted[k];
        for i in 0..3 {
            difference[i] = attitude[i];
        }
        let correction = &gain * difference;
        q_s[k] =
            out.q_filter[k].apply_error(&Vector3::new(correction[0], correction[1], correction[2]));
        let mut x = out.x_filter[k].clone();
        for i in ATTITUDE..n {
            x[i] += correction[i];
        }
        x_s[k] = x;
        p_s[k] = symmetric(&out.p_filter[k] + &gain * (&p_s[k + 1] - predicted) * gain.transpose());
    }
    out.q_smooth = q_s;
    out.x_smooth = x_s;
    out.p_smooth = p_s;
    Ok(())
}
