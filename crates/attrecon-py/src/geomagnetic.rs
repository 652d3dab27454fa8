//! The geomagnetic field model's synthesis (`attrecon_core::geomagnetic`) over numpy arrays.

// Unit symbols keep their case in names, as docs/conventions.md asks.
#![allow(non_snake_case)]

use crate::convert::*;
use attrecon_core::geomagnetic::{self, field_spherical, Coefficients, Points, SynthesisError};
use numpy::ndarray::Array1;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// The field (nT) at N points as the tuple `(b_r, b_theta, b_phi)` of spherical components,
/// or with `potential=True` the potential V (nT km), from one interval's packed coefficients
/// (`(n, m)` at `n (n + 1) / 2 + m`; start values in nT and slopes in nT/yr) and the points'
/// radius (km), cos and sin of colatitude and east longitude, and time since the interval's
/// start (years; N of them or one for all). The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (
    nmax, reference_radius_km, g_start_nT, g_slope_nT_yr, h_start_nT, h_slope_nT_yr,
    radius_km, cos_colatitude, sin_colatitude, cos_longitude, sin_longitude, dt_yr,
    potential = false
))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn field_synthesis<'py>(
    py: Python<'py>,
    nmax: usize,
    reference_radius_km: f64,
    g_start_nT: ArrayIn<'py>,
    g_slope_nT_yr: ArrayIn<'py>,
    h_start_nT: ArrayIn<'py>,
    h_slope_nT_yr: ArrayIn<'py>,
    radius_km: ArrayIn<'py>,
    cos_colatitude: ArrayIn<'py>,
    sin_colatitude: ArrayIn<'py>,
    cos_longitude: ArrayIn<'py>,
    sin_longitude: ArrayIn<'py>,
    dt_yr: ArrayIn<'py>,
    potential: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let packed = "(L,), packed by degree and order";
    let per_point = "(N,), one per point";
    let [g_start, g_slope, h_start, h_slope] = [
        ("g_start_nT", &g_start_nT),
        ("g_slope_nT_yr", &g_slope_nT_yr),
        ("h_start_nT", &h_start_nT),
        ("h_slope_nT_yr", &h_slope_nT_yr),
    ]
    .map(|(name, data)| flat(name, data, packed));
    let [radius, cos_t, sin_t, cos_p, sin_p, dt] = [
        ("radius_km", &radius_km),
        ("cos_colatitude", &cos_colatitude),
        ("sin_colatitude", &sin_colatitude),
        ("cos_longitude", &cos_longitude),
        ("sin_longitude", &sin_longitude),
        ("dt_yr", &dt_yr),
    ]
    .map(|(name, data)| flat(name, data, per_point));
    let (g_start, g_slope, h_start, h_slope) = (g_start?, g_slope?, h_start?, h_slope?);
    let (radius, cos_t, sin_t, cos_p, sin_p, dt) = (radius?, cos_t?, sin_t?, cos_p?, sin_p?, dt?);
    let coefficients = Coefficients {
        nmax,
        reference_radius_km,
        g_start_nT: &g_start,
        g_slope_nT_yr: &g_slope,
        h_start_nT: &h_start,
        h_slope_nT_yr: &h_slope,
    };
    let points = Points {
        radius_km: &radius,
        cos_colatitude: &cos_t,
        sin_colatitude: &sin_t,
        cos_longitude: &cos_p,
        sin_longitude: &sin_p,
        dt_yr: &dt,
    };
    let error = |e: SynthesisError| value_error(e.to_string());
    if potential {
        let v = py
            .detach(|| geomagnetic::potential(&coefficients, &points))
            .map_err(error)?;
        return Ok(Array1::from(v).into_pyarray(py).into_any());
    }
    let field = py
        .detach(|| field_spherical(&coefficients, &points))
        .map_err(error)?;
    let columns = [field.b_r_nT, field.b_theta_nT, field.b_phi_nT]
        .map(|column| Array1::from(column).into_pyarray(py));
    Ok(PyTuple::new(py, columns)?.into_any())
}
