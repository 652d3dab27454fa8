//! The gyro estimator's run (`attrecon_core::gyro_filter`): the configuration dict and the
//! epochs' arrays in, the filter's and the smoother's estimates and every residual out.

#![allow(non_snake_case)]

use crate::convert::*;
use crate::errors::EstimatorError;
use attrecon_core::gyro_filter::{self, GyroFilterConfig, GyroFilterInputs};
use attrecon_core::nalgebra::{DVector, Vector3};
use attrecon_core::Quaternion;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn number(config: &Bound<'_, PyDict>, key: &str) -> PyResult<f64> {
    let value = config
        .get_item(key)?
        .ok_or_else(|| value_error(format!("config has no '{key}'")))?;
    value
        .extract::<f64>()
        .map_err(|_| value_error(format!("config['{key}'] is not a number")))
}

fn array<'py>(config: &Bound<'py, PyDict>, key: &str) -> PyResult<ArrayIn<'py>> {
    let value = config
        .get_item(key)?
        .ok_or_else(|| value_error(format!("config has no '{key}'")))?;
    param_array(key, &value)
}

fn quaternion(config: &Bound<'_, PyDict>, key: &str) -> PyResult<Quaternion> {
    let q = flat(key, &array(config, key)?, "a quaternion [w, x, y, z]")?;
    if q.len() != 4 {
        return Err(value_error(format!("config['{key}'] is not 4 numbers")));
    }
    Ok(Quaternion::new(q[0], q[1], q[2], q[3]))
}

fn vectors(name: &str, data: &ArrayIn<'_>) -> PyResult<Vec<Vector3<f64>>> {
    Ok(fixed_rows::<3>(name, data, "one row per epoch")?
        .into_iter()
        .map(|r| Vector3::new(r[0], r[1], r[2]))
        .collect())
}

fn config_of(config: &Bound<'_, PyDict>) -> PyResult<GyroFilterConfig> {
    let normals = vectors("css_normals_body", &array(config, "css_normals_body")?)?;
    let scale = flat(
        "css_scale_mA",
        &array(config, "css_scale_mA")?,
        "one per diode",
    )?;
    if scale.len() != normals.len() {
        return Err(value_error(format!(
            "config['css_scale_mA'] has {} values for {} diodes",
            scale.len(),
            normals.len()
        )));
    }
    Ok(GyroFilterConfig {
        q_gyro_body: quaternion(config, "q_gyro_body")?,
        q_mag_body: quaternion(config, "q_mag_body")?,
        gyro_noise_rad_s_sqrt_s: number(config, "gyro_noise_rad_s_sqrt_s")?,
        bias_random_walk_rad_s_per_sqrt_s: number(config, "bias_random_walk_rad_s_per_sqrt_s")?,
        bias_prior_rad_s: number(config, "bias_prior_rad_s")?,
        scale_prior: number(config, "scale_prior")?,
        misalignment_prior_rad: number(config, "misalignment_prior_rad")?,
        mag_sigma_nT: number(config, "mag_sigma_nT")?,
        mag_bias_prior_nT: number(config, "mag_bias_prior_nT")?,
        mag_bias_random_walk_nT_per_sqrt_s: number(config, "mag_bias_random_walk_nT_per_sqrt_s")?,
        field_error_nT: number(config, "field_error_nT")?,
        field_error_correlation_s: number(config, "field_error_correlation_s")?,
        css_normals_body: normals,
        css_scale_mA: scale,
        css_noise_mA: number(config, "css_noise_mA")?,
        css_scale_prior: number(config, "css_scale_prior")?,
        css_offset_prior_mA: number(config, "css_offset_prior_mA")?,
        albedo_fraction: number(config, "albedo_fraction")?,
        albedo_sigma: number(config, "albedo_sigma")?,
        albedo_correlation_s: number(config, "albedo_correlation_s")?,
        albedo_error_fraction: number(config, "albedo_error_fraction")?,
        attitude_prior_rad: number(config, "attitude_prior_rad")?,
        gate_probability: number(config, "gate_probability")?,
        max_gyro_gap_s: number(config, "max_gyro_gap_s")?,
        gap_rate_sigma_rad_s: number(config, "gap_rate_sigma_rad_s")?,
    })
}

/// Run the gyro filter and its smoother (`smoothing=False`: the filter alone, its values in
/// the smoothed arrays too) from `first_epoch` to the epoch before `end_epoch` (the last by
/// default). Returns a dict of arrays: per epoch from the start
/// `t_s`, `q_filter`, `q_smooth` `(K, 4)`, `x_filter`, `x_smooth` `(K, n)` (the parameters
/// after the three attitude-error slots, which are zero), `sigma_filter`, `sigma_smooth`
/// `(K, n)`, `omega_filter`, `omega_smooth` `(K, 3)` and their sigmas, and the residual rows
/// and block rows as columns.
#[pyfunction]
#[pyo3(signature = (config, gyro_t_s, gyro_rad_s, epoch_t_s, mag_nT, field_gcrs_nT, css_mA,
    sun_gcrs, lit_fraction, nadir_gcrs, earth_radius_ratio, sun_zenith_cos, first_epoch, q0_body_gcrs, x0, end_epoch=None,
    smoothing=true))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn gyro_filter_run<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyDict>,
    gyro_t_s: ArrayIn<'py>,
    gyro_rad_s: ArrayIn<'py>,
    epoch_t_s: ArrayIn<'py>,
    mag_nT: ArrayIn<'py>,
    field_gcrs_nT: ArrayIn<'py>,
    css_mA: ArrayIn<'py>,
    sun_gcrs: ArrayIn<'py>,
    lit_fraction: ArrayIn<'py>,
    nadir_gcrs: ArrayIn<'py>,
    earth_radius_ratio: ArrayIn<'py>,
    sun_zenith_cos: ArrayIn<'py>,
    first_epoch: usize,
    q0_body_gcrs: ArrayIn<'py>,
    x0: ArrayIn<'py>,
    end_epoch: Option<usize>,
    smoothing: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let config = config_of(config)?;
    let inputs = GyroFilterInputs {
        gyro_t_s: flat("gyro_t_s", &gyro_t_s, "one time per reading")?,
        gyro_rad_s: vectors("gyro_rad_s", &gyro_rad_s)?,
        epoch_t_s: flat("epoch_t_s", &epoch_t_s, "one time per epoch")?,
        mag_nT: vectors("mag_nT", &mag_nT)?,
        field_gcrs_nT: vectors("field_gcrs_nT", &field_gcrs_nT)?,
        css_mA: css_mA.as_array().iter().copied().collect(),
        sun_gcrs: vectors("sun_gcrs", &sun_gcrs)?,
        lit_fraction: flat("lit_fraction", &lit_fraction, "one per epoch")?,
        nadir_gcrs: vectors("nadir_gcrs", &nadir_gcrs)?,
        earth_radius_ratio: flat("earth_radius_ratio", &earth_radius_ratio, "one per epoch")?,
        sun_zenith_cos: flat("sun_zenith_cos", &sun_zenith_cos, "one per epoch")?,
    };
    let epochs = inputs.epoch_t_s.len();
    let diodes = config.css_normals_body.len();
    let same = [
        inputs.mag_nT.len(),
        inputs.field_gcrs_nT.len(),
        inputs.sun_gcrs.len(),
        inputs.lit_fraction.len(),
        inputs.nadir_gcrs.len(),
        inputs.earth_radius_ratio.len(),
        inputs.sun_zenith_cos.len(),
    ];
    if same.iter().any(|&len| len != epochs) || inputs.css_mA.len() != epochs * diodes {
        return Err(value_error(format!(
            "the epoch arrays disagree in length with epoch_t_s ({epochs} epochs, {diodes} diodes)"
        )));
    }
    if inputs.gyro_rad_s.len() != inputs.gyro_t_s.len() {
        return Err(value_error(
            "gyro_rad_s and gyro_t_s disagree in length".to_string(),
        ));
    }
    let q0 = flat("q0_body_gcrs", &q0_body_gcrs, "a quaternion")?;
    if q0.len() != 4 {
        return Err(value_error("q0_body_gcrs is not 4 numbers".to_string()));
    }
    let q0 = Quaternion::new(q0[0], q0[1], q0[2], q0[3]);
    let x0 = DVector::from_vec(flat("x0", &x0, "the initial state")?);
    let result = py
        .detach(|| {
            gyro_filter::run(
                &config,
                &inputs,
                first_epoch,
                end_epoch.unwrap_or(epochs),
                q0,
                x0,
                smoothing,
            )
        })
        .map_err(|e| EstimatorError::new_err(e.to_string()))?;

    let count = result.q_filter.len();
    let n = gyro_filter::state_size(diodes);
    let out = PyDict::new(py);
    let t = Array1::from_iter((0..count).map(|k| inputs.epoch_t_s[first_epoch + k]));
    out.set_item("t_s", t.into_pyarray(py))?;
    for (name, qs, xs, ps) in [
        (
            "filter",
            &result.q_filter,
            &result.x_filter,
            &result.p_filter,
        ),
        (
            "smooth",
            &result.q_smooth,
            &result.x_smooth,
            &result.p_smooth,
        ),
    ] {
        let q = Array2::from_shape_fn((count, 4), |(k, i)| qs[k].canonical().to_vector4()[i]);
        let x = Array2::from_shape_fn((count, n), |(k, i)| xs[k][i]);
        let sigma = Array2::from_shape_fn((count, n), |(k, i)| ps[k][(i, i)].max(0.0).sqrt());
        let mut omega = Array2::zeros((count, 3));
        let mut omega_sigma = Array2::zeros((count, 3));
        let mut covariance = Array3::zeros((count, 3, 3));
        for k in 0..count {
            let (reading, _) =
                gyro_filter::gyro_at(&inputs, inputs.epoch_t_s[first_epoch + k], f64::INFINITY);
            let (w, j) = gyro_filter::body_rate(&config, &xs[k], &reading);
            let block = ps[k].view((3, 3), (12, 12)).into_owned();
            let c = &j * block * j.transpose();
            for i in 0..3 {
                omega[(k, i)] = w[i];
                omega_sigma[(k, i)] = c[(i, i)].max(0.0).sqrt();
                for m in 0..3 {
                    covariance[(k, i, m)] = ps[k][(i, m)];
                }
            }
        }
        out.set_item(format!("q_{name}"), q.into_pyarray(py))?;
        out.set_item(format!("x_{name}"), x.into_pyarray(py))?;
        out.set_item(format!("sigma_{name}"), sigma.into_pyarray(py))?;
        out.set_item(format!("omega_{name}"), omega.into_pyarray(py))?;
        out.set_item(format!("sigma_omega_{name}"), omega_sigma.into_pyarray(py))?;
        out.set_item(
            format!("attitude_covariance_{name}"),
            covariance.into_pyarray(py),
        )?;
    }
    let rows = &result.residuals;
    let residuals = PyDict::new(py);
    residuals.set_item(
        "epoch",
        Array1::from_iter(rows.iter().map(|r| r.epoch as i64)).into_pyarray(py),
    )?;
    residuals.set_item(
        "sensor",
        Array1::from_iter(rows.iter().map(|r| r.sensor as i64)).into_pyarray(py),
    )?;
    residuals.set_item(
        "component",
        Array1::from_iter(rows.iter().map(|r| r.component as i64)).into_pyarray(py),
    )?;
    for (key, get) in [
        (
            "prefit",
            (|r| r.prefit) as fn(&gyro_filter::ResidualRow) -> f64,
        ),
        ("postfit", |r| r.postfit),
        ("sigma", |r| r.sigma),
        ("innovation_sigma", |r| r.innovation_sigma),
    ] {
        residuals.set_item(
            key,
            Array1::from_iter(rows.iter().map(get)).into_pyarray(py),
        )?;
    }
    residuals.set_item(
        "used",
        Array1::from_iter(rows.iter().map(|r| r.used)).into_pyarray(py),
    )?;
    out.set_item("residuals", residuals)?;
    let blocks = PyDict::new(py);
    let b = &result.blocks;
    blocks.set_item(
        "epoch",
        Array1::from_iter(b.iter().map(|r| r.epoch as i64)).into_pyarray(py),
    )?;
    blocks.set_item(
        "sensor",
        Array1::from_iter(b.iter().map(|r| r.sensor as i64)).into_pyarray(py),
    )?;
    blocks.set_item(
        "dof",
        Array1::from_iter(b.iter().map(|r| r.dof as i64)).into_pyarray(py),
    )?;
    blocks.set_item(
        "nis",
        Array1::from_iter(b.iter().map(|r| r.nis)).into_pyarray(py),
    )?;
    blocks.set_item(
        "used",
        Array1::from_iter(b.iter().map(|r| r.used)).into_pyarray(py),
    )?;
    out.set_item("blocks", blocks)?;
    Ok(out)
}
