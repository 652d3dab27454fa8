//! Numbers read from a plain table of fixed-width fields (`attrecon_core::fixed_width`).

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

/// The numbers of `fields` (byte ranges `(start, end)` of a line, end exclusive) on every line
/// of `data` whose field number `required` is not blank, one float64 array per field; None
/// unless every line has one width, ends in `\n`, is printable ASCII and holds one plain
/// number (`[+-]digits[.digits]`) in each field, in which case the caller reads the text line
/// by line.
#[pyfunction]
pub(crate) fn fixed_width_columns<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyBytes>,
    fields: Vec<(usize, usize)>,
    required: usize,
) -> Option<Vec<Bound<'py, PyArray1<f64>>>> {
    let columns =
        attrecon_core::fixed_width::fixed_width_columns(data.as_bytes(), &fields, required)?;
    Some(
        columns
            .into_iter()
            .map(|column| Array1::from(column).into_pyarray(py))
            .collect(),
    )
}
