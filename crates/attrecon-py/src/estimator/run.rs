//! The forward filter's run as a Python object that stays in Rust: its outputs and residuals
//! are read-only numpy views of the run's own memory, and its smoother record never leaves the
//! core: `FilterRun.smooth()` consumes it.

use super::config::{estimator_config, reference_state};
use super::inputs::{filter_coils, filter_environment, measurement_stream};
use crate::convert::*;
use crate::errors::{estimator_error, EstimatorError};
use attrecon_core::estimator::state::{SqrtInfo, ERROR_LEN};
use attrecon_core::estimator::{
    run_filter, smooth_record, FailedSpan, FilterRun as CoreFilterRun, LostFilter, ResidualRecord,
    SmoothedRun, SmootherRecord,
};
use numpy::ndarray::{Array, Array1, Array2, Dimension};
use numpy::{Element, PyArray};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Mutex;

/// A read-only numpy view of `array`, which `owner` (a frozen Python object) keeps alive and
/// never changes.
fn view<'py, T: Element, D: Dimension>(
    array: &Array<T, D>,
    owner: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray<T, D>>> {
    // SAFETY: `owner` holds `array` for its whole life and, being frozen, never moves or
    // mutates it; the view is made read-only so Python cannot write through it either.
    let out = unsafe { PyArray::borrow_from_array(array, owner.clone()) };
    out.getattr("flags")?.setattr("writeable", false)?;
    Ok(out)
}

fn rows<const W: usize>(rows: Vec<[f64; W]>) -> Array2<f64> {
    let n = rows.len();
    Array2::from_shape_vec((n, W), rows.into_flattened()).expect("rows of W numbers")
}

/// One record per measurement component, as columns (`index` the measurement's position in
/// the stream, `kind` a `MeasurementKind` code, `status` a `MeasurementStatus` code; angles in
/// rad, the field in nT, `chi_square` and `prefit_whitened` without unit).
#[pyclass(module = "attrecon._core", frozen)]
pub(crate) struct Residuals {
    index: Array1<i64>,
    kind: Array1<i64>,
    component: Array1<i64>,
    status: Array1<i64>,
    t_s: Array1<f64>,
    sigma: Array1<f64>,
    prefit: Array1<f64>,
    postfit: Array1<f64>,
    prefit_whitened: Array1<f64>,
    innovation_sigma: Array1<f64>,
    chi_square: Array1<f64>,
    horizon_rate_rad_s: Array1<f64>,
}

impl Residuals {
    /// The columns of `records`, filled from the end while the records are released a chunk
    /// at a time, so a day's ~40 MB of residuals is not held twice.
    fn from_records(mut records: Vec<ResidualRecord>) -> Self {
        let n = records.len();
        let mut ints: [Vec<i64>; 4] = std::array::from_fn(|_| vec![0; n]);
        let mut floats: [Vec<f64>; 8] = std::array::from_fn(|_| vec![0.0; n]);
        const CHUNK: usize = 1 << 15;
        while !records.is_empty() {
            let start = records.len().saturating_sub(CHUNK);
            for (i, r) in records.iter().enumerate().skip(start) {
                let int_values = [
                    r.measurement_index as i64,
                    r.kind as i64,
                    i64::from(r.component),
                    r.status as i64,
                ];
                for (column, value) in ints.iter_mut().zip(int_values) {
                    column[i] = value;
                }
                let float_values = [
                    r.t_s,
                    r.sigma,
                    r.prefit,
                    r.postfit,
                    r.prefit_whitened,
                    r.innovation_sigma,
                    r.chi_square,
                    r.horizon_rate_rad_s,
                ];
                for (column, value) in floats.iter_mut().zip(float_values) {
                    column[i] = value;
                }
            }
            records.truncate(start);
            records.shrink_to_fit();
        }
        let [index, kind, component, status] = ints.map(Array1::from);
        let [t_s, sigma, prefit, postfit, prefit_whitened, innovation_sigma, chi_square, horizon_rate_rad_s] =
            floats.map(Array1::from);
        Self {
            index,
            kind,
            component,
            status,
            t_s,
            sigma,
            prefit,
            postfit,
            prefit_whitened,
            innovation_sigma,
            chi_square,
            horizon_rate_rad_s,
        }
    }
}

macro_rules! column_getters {
    ($type:ty; $($name:ident: $element:ty),* $(,)?) => {
        #[pymethods]
        impl $type {
            $(
                #[getter]
                fn $name<'py>(
                    slf: &Bound<'py, Self>,
                ) -> PyResult<Bound<'py, PyArray<$element, numpy::Ix1>>> {
                    view(&slf.get().$name, slf.as_any())
                }
            )*

            fn __len__(&self) -> usize {
                self.t_s.len()
            }
        }
    };
}

column_getters!(Residuals;
    index: i64, kind: i64, component: i64, status: i64, t_s: f64, sigma: f64, prefit: f64,
    postfit: f64, prefit_whitened: f64, innovation_sigma: f64, chi_square: f64,
    horizon_rate_rad_s: f64,
);

/// A forward filter run: the state and its 1-sigma at the output times, the final
/// information, the run's counts, the residuals and (when kept) the smoother record.
#[pyclass(module = "attrecon._core", frozen)]
pub(crate) struct FilterRun {
    t_s: Array1<f64>,
    x: Array2<f64>,
    sigma: Array2<f64>,
    final_t_s: f64,
    final_x: Array1<f64>,
    final_r: Array2<f64>,
    counts: [(&'static str, usize); 8],
    failed_spans: Vec<FailedSpan>,
    lost: Option<LostFilter>,
    residuals: Mutex<Option<Py<Residuals>>>,
    pub(crate) record: Mutex<Option<SmootherRecord>>,
}

#[pymethods]
impl FilterRun {
    /// Output times (K,), s since the arc's epoch.
    #[getter]
    fn t_s<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix1>>> {
        view(&slf.get().t_s, slf.as_any())
    }

    /// Reference state (K, 37) at the output times.
    #[getter]
    fn x<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix2>>> {
        view(&slf.get().x, slf.as_any())
    }

    /// 1-sigma of the error state (K, 33) at the output times.
    #[getter]
    fn sigma<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix2>>> {
        view(&slf.get().sigma, slf.as_any())
    }

    /// Time of the last measurement epoch (s).
    #[getter]
    fn final_t_s(&self) -> f64 {
        self.final_t_s
    }

    /// Reference state (37,) after the last epoch.
    #[getter]
    fn final_x<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix1>>> {
        view(&slf.get().final_x, slf.as_any())
    }

    /// Square-root information (33, 33) after the last epoch, about the error state with the
    /// rate error taken through the attitude error (docs/models/estimator.md).
    #[getter]
    fn final_r<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix2>>> {
        view(&slf.get().final_r, slf.as_any())
    }

    /// The run's counts: epochs, time_updates, measurements_used, measurements_rejected,
    /// steps_accepted, steps_rejected, derivative_evaluations, jacobian_evaluations.
    #[getter]
    fn counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        for (name, value) in self.counts {
            out.set_item(name, value)?;
        }
        Ok(out)
    }

    /// The sensors' failed spans, in order of their starts: a dict of columns, `kind` (a
    /// measurement kind code), `start_s`, `end_s` (the first rejection that opened it and the
    /// last measurement excluded in it), `reason` (the status code of those rejections: gate
    /// or edge), `measurements` (excluded in it) and `recovered` (false: the run ended, or
    /// stopped, inside it).
    #[getter]
    fn failed_spans<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let spans = &self.failed_spans;
        let out = PyDict::new(py);
        out.set_item(
            "kind",
            spans.iter().map(|s| s.kind as i64).collect::<Vec<_>>(),
        )?;
        out.set_item(
            "start_s",
            spans.iter().map(|s| s.start_s).collect::<Vec<_>>(),
        )?;
        out.set_item("end_s", spans.iter().map(|s| s.end_s).collect::<Vec<_>>())?;
        out.set_item(
            "reason",
            spans.iter().map(|s| s.reason as i64).collect::<Vec<_>>(),
        )?;
        out.set_item(
            "measurements",
            spans.iter().map(|s| s.measurements).collect::<Vec<_>>(),
        )?;
        out.set_item(
            "recovered",
            spans.iter().map(|s| s.recovered).collect::<Vec<_>>(),
        )?;
        Ok(out)
    }

    /// Where the filter was lost (every reporting sensor in a failed span for
    /// `lost_filter_s`), as `{"since_s", "detected_s"}`, or None; the run stopped at
    /// `detected_s`, its outputs and residuals end there.
    #[getter]
    fn lost<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.lost
            .map(|lost| {
                let out = PyDict::new(py);
                out.set_item("since_s", lost.since_s)?;
                out.set_item("detected_s", lost.detected_s)?;
                Ok(out)
            })
            .transpose()
    }

    /// Whether the smoother record is still held (kept by the run and not yet consumed).
    #[getter]
    fn has_record(&self) -> bool {
        self.record.lock().expect("record lock").is_some()
    }

    /// The residual columns, handed over once: the run lets go of them, so that they are freed
    /// as soon as the caller is done with them (a day's are ~40 MB).
    fn take_residuals(&self) -> PyResult<Py<Residuals>> {
        self.residuals
            .lock()
            .expect("residuals lock")
            .take()
            .ok_or_else(|| {
                EstimatorError::new_err(
                    "the residuals of this run were already taken; take_residuals() hands them \
                     over once"
                        .to_string(),
                )
            })
    }

    /// The fixed-interval smoother (Bierman's square-root information smoother) over the
    /// run's record, at the filter's output times. Consumes the record: a second call, or a
    /// run made without keep_record, raises EstimatorError. With consistency=False only the
    /// consistency ratios' RMS per state is kept. The GIL is released while smoothing.
    #[pyo3(signature = (consistency = true))]
    fn smooth<'py>(
        slf: &Bound<'py, Self>,
        consistency: bool,
    ) -> PyResult<Bound<'py, SmoothedFilterRun>> {
        let this = slf.get();
        let record = this
            .record
            .lock()
            .expect("record lock")
            .take()
            .ok_or_else(|| {
                EstimatorError::new_err(
                "this filter run holds no smoother record: it was made without keep_record, or \
                 smooth() consumed it already"
                    .to_string(),
            )
            })?;
        let final_r = SqrtInfo::from_fn(|i, j| this.final_r[[i, j]]);
        let smoothed = slf
            .py()
            .detach(|| {
                let smoothed = smooth_record(
                    &record.view(),
                    &final_r,
                    this.t_s.as_slice().expect("contiguous"),
                    this.x.as_slice().expect("contiguous"),
                    Some(this.sigma.as_slice().expect("contiguous")),
                    consistency,
                );
                drop(record);
                smoothed
            })
            .map_err(estimator_error)?;
        Bound::new(slf.py(), SmoothedFilterRun::new(smoothed, consistency))
    }
}

/// The smoothed solution at the filter's output times: `x` (K, 37) the filter's reference with
/// the smoothed error folded in, `sigma` (K, 33) its 1-sigma; `consistency` (K, 33) the ratio
/// (x_smoothed - x_filter) / sqrt(sigma_filter^2 - sigma_smoothed^2) per output and error
/// state, about N(0, 1) for a right model (NaN where the two sigmas agree to 1e-8 in variance;
/// None when smooth() was asked for the RMS only), and `consistency_rms` (33,) its RMS.
#[pyclass(module = "attrecon._core", frozen)]
pub(crate) struct SmoothedFilterRun {
    t_s: Array1<f64>,
    x: Array2<f64>,
    sigma: Array2<f64>,
    consistency: Option<Array2<f64>>,
    consistency_rms: Array1<f64>,
}

impl SmoothedFilterRun {
    fn new(run: SmoothedRun, consistency: bool) -> Self {
        Self {
            t_s: Array1::from(run.t_s),
            x: rows(run.x),
            sigma: rows(run.sigma),
            consistency: consistency.then(|| rows(run.consistency)),
            consistency_rms: Array1::from(run.consistency_rms.to_vec()),
        }
    }
}

#[pymethods]
impl SmoothedFilterRun {
    #[getter]
    fn t_s<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix1>>> {
        view(&slf.get().t_s, slf.as_any())
    }

    #[getter]
    fn x<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix2>>> {
        view(&slf.get().x, slf.as_any())
    }

    #[getter]
    fn sigma<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix2>>> {
        view(&slf.get().sigma, slf.as_any())
    }

    #[getter]
    fn consistency<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<Option<Bound<'py, PyArray<f64, numpy::Ix2>>>> {
        slf.get()
            .consistency
            .as_ref()
            .map(|c| view(c, slf.as_any()))
            .transpose()
    }

    #[getter]
    fn consistency_rms<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<Bound<'py, PyArray<f64, numpy::Ix1>>> {
        view(&slf.get().consistency_rms, slf.as_any())
    }
}

impl FilterRun {
    fn new(run: CoreFilterRun) -> (Self, Residuals) {
        let CoreFilterRun {
            output_t_s,
            output_x,
            output_sigma,
            residuals,
            record,
            final_t_s,
            final_x,
            final_r,
            stats,
            failed_spans,
            lost,
        } = run;
        let p = stats.propagation;
        let counts = [
            ("epochs", stats.epochs),
            ("time_updates", stats.time_updates),
            ("measurements_used", stats.measurements_used),
            ("measurements_rejected", stats.measurements_rejected),
            ("steps_accepted", p.steps_accepted),
            ("steps_rejected", p.steps_rejected),
            ("derivative_evaluations", p.derivative_evaluations),
            ("jacobian_evaluations", p.jacobian_evaluations),
        ];
        let run = Self {
            t_s: Array1::from(output_t_s),
            x: rows(output_x),
            sigma: rows(output_sigma),
            final_t_s,
            final_x: Array1::from(final_x.to_vec()),
            final_r: Array2::from_shape_vec((ERROR_LEN, ERROR_LEN), final_r)
                .expect("the final information is ERROR_LEN x ERROR_LEN"),
            counts,
            failed_spans,
            lost,
            residuals: Mutex::new(None),
            record: Mutex::new(record),
        };
        (run, Residuals::from_records(residuals))
    }
}

/// Runs the attitude filter (square-root information EKF over the 37-element reference state:
/// the paper's 26, the inertia error, the field-model error and the CO2 horizon height
/// profile) from a start state to the end of the data.
///
/// Environment grid t_k = grid_t0_s + k grid_step_s: r_gcrs_km (M, 3) with its rate
/// v_gcrs_km_s, b_gcrs_nT (M, 3) with b_rate_gcrs_nT_s (cubic Hermite).
///
/// config: a dict with inertia_body_kg_m2 (3, 3), q_sun_body_nominal, q_mag_body_nominal,
/// q_hor_body_nominal (4,) (sensor +z is the sun sensor's boresight and the horizon sensor's
/// line of sight), sun_sigma_rad, mag_sigma_nT (white noise), horizon_timing_sigma_s,
/// co2_height_km, and any of the tuning knobs of schema()["estimator_knobs"] (each at its
/// default when absent).
///
/// Measurements, sorted by meas_t_s (N,): meas_kind (N,) codes of
/// schema()["measurement_kinds"]; meas_value (N, 3): sun alpha, beta (rad), mag reading (nT,
/// sensor axes), horizon +1 Earth-in / -1 Earth-out in column 0; meas_env (N, 12): sun_gcrs
/// (unit) or b_gcrs_nT in 0..3, or for a horizon crossing r_itrs_km in 0..3 and the
/// GCRS->ITRS matrix row-major in 3..12, and in an (N, 16) array the Moon's direction (unit)
/// and angular radius (rad) in 12..16 (zeros: not known). Measurements with the same time are
/// one epoch.
///
/// x0 (37,) reference state at t0_s (the prior mean), r0 (33, 33) its square-root
/// information about the error with the body-axes rate difference, as sigma is reported.
/// output_t_s (K,) non-decreasing, none before t0_s. Coil schedule as in truth_propagate.
/// keep_record: keep what the smoother needs (about 1.5 kB per time update) inside the run.
///
/// Returns a FilterRun. Raises InputError or ConfigError for bad input, EstimatorError when
/// the filter cannot complete. The GIL is released while the filter runs.
#[pyfunction]
#[pyo3(signature = (
    grid_t0_s, grid_step_s, r_gcrs_km, v_gcrs_km_s, b_gcrs_nT, b_rate_gcrs_nT_s, config,
    meas_t_s, meas_kind, meas_value, meas_env, x0, r0, t0_s, output_t_s,
    coil_t_s = None, coil_dipole_body_A_m2 = None, keep_record = false
))]
#[allow(clippy::too_many_arguments, non_snake_case)]
pub(crate) fn estimator_run<'py>(
    py: Python<'py>,
    grid_t0_s: f64,
    grid_step_s: f64,
    r_gcrs_km: ArrayIn<'py>,
    v_gcrs_km_s: ArrayIn<'py>,
    b_gcrs_nT: ArrayIn<'py>,
    b_rate_gcrs_nT_s: ArrayIn<'py>,
    config: &Bound<'py, PyDict>,
    meas_t_s: ArrayIn<'py>,
    meas_kind: ArrayIn<'py>,
    meas_value: ArrayIn<'py>,
    meas_env: ArrayIn<'py>,
    x0: ArrayIn<'py>,
    r0: ArrayIn<'py>,
    t0_s: f64,
    output_t_s: ArrayIn<'py>,
    coil_t_s: Option<ArrayIn<'py>>,
    coil_dipole_body_A_m2: Option<ArrayIn<'py>>,
    keep_record: bool,
) -> PyResult<Bound<'py, FilterRun>> {
    let environment = filter_environment(
        grid_t0_s,
        grid_step_s,
        &r_gcrs_km,
        &v_gcrs_km_s,
        &b_gcrs_nT,
        &b_rate_gcrs_nT_s,
    )?;
    let config = estimator_config(config)?;
    let measurements = measurement_stream(&meas_t_s, &meas_kind, &meas_value, &meas_env)?;
    let x0 = reference_state("x0", &x0)?;
    let r0_view = matrix_2d("r0", r0.as_array(), &format!("({ERROR_LEN}, {ERROR_LEN})"))?;
    if r0_view.shape() != [ERROR_LEN, ERROR_LEN] {
        return Err(value_error(format!(
            "r0 has shape {}; expected ({ERROR_LEN}, {ERROR_LEN}), the square-root \
             information of the error state",
            fmt_shape(r0_view.shape())
        )));
    }
    let r0 = SqrtInfo::from_fn(|i, j| r0_view[[i, j]]);
    let outputs = flat("output_t_s", &output_t_s, "(K,) of output times in s")?;
    let coils = filter_coils(coil_t_s.as_ref(), coil_dipole_body_A_m2.as_ref())?;

    // Everything the filter reads is owned here, so Python threads can run meanwhile; the
    // results become arrays without a copy (a day with the record is ~150 MB).
    let (run, residuals) = py
        .detach(|| {
            run_filter(
                &environment,
                &coils,
                &config,
                &measurements,
                &x0,
                &r0,
                t0_s,
                &outputs,
                keep_record,
            )
            .map(FilterRun::new)
        })
        .map_err(estimator_error)?;
    *run.residuals.lock().expect("residuals lock") = Some(Py::new(py, residuals)?);
    Bound::new(py, run)
}
