//! Column tables written as CSV by the core's writer, with the GIL released.

use crate::convert::value_error;
use attrecon_core::csv::{Column, CsvError};
use pyo3::prelude::*;

/// Writes named columns as CSV text to `path` (created or truncated): a header line, then one
/// line per row, floats in their shortest round-trip digits (`nan`, `inf`, `-inf`), integers
/// in decimal, booleans `true` / `false`, byte strings without their NUL padding. Each column
/// is a contiguous 1-D numpy array of float64, int64 or bool, or a 2-D uint8 array
/// (rows, width) holding fixed-width byte strings (numpy `S` viewed as bytes). The GIL is
/// released while writing. With `append`, the rows go after the file's end and no header is
/// written (a table written chunk by chunk).
#[pyfunction]
#[pyo3(signature = (path, names, columns, append = false))]
pub(crate) fn write_csv_columns(
    py: Python<'_>,
    path: std::path::PathBuf,
    names: Vec<String>,
    columns: Vec<Bound<'_, PyAny>>,
    append: bool,
) -> PyResult<()> {
    enum Held<'py> {
        F64(numpy::PyReadonlyArray1<'py, f64>),
        I64(numpy::PyReadonlyArray1<'py, i64>),
        Bool(numpy::PyReadonlyArray1<'py, bool>),
        Bytes(numpy::PyReadonlyArray2<'py, u8>),
    }
    let mut held = Vec::with_capacity(columns.len());
    for (name, column) in names.iter().zip(&columns) {
        let value = if let Ok(a) = column.extract::<numpy::PyReadonlyArray1<'_, f64>>() {
            Held::F64(a)
        } else if let Ok(a) = column.extract::<numpy::PyReadonlyArray1<'_, i64>>() {
            Held::I64(a)
        } else if let Ok(a) = column.extract::<numpy::PyReadonlyArray1<'_, bool>>() {
            Held::Bool(a)
        } else if let Ok(a) = column.extract::<numpy::PyReadonlyArray2<'_, u8>>() {
            Held::Bytes(a)
        } else {
            return Err(value_error(format!(
                "column {name} is not a 1-D float64, int64 or bool array or a 2-D uint8 array \
                 of byte strings"
            )));
        };
        held.push(value);
    }
    let contiguous = |name: &str| value_error(format!("column {name} is not contiguous in memory"));
    let mut views = Vec::with_capacity(held.len());
    for (name, value) in names.iter().zip(&held) {
        views.push(match value {
            Held::F64(a) => Column::F64(a.as_slice().map_err(|_| contiguous(name))?),
            Held::I64(a) => Column::I64(a.as_slice().map_err(|_| contiguous(name))?),
            Held::Bool(a) => Column::Bool(a.as_slice().map_err(|_| contiguous(name))?),
            Held::Bytes(a) => Column::Bytes {
                data: a.as_slice().map_err(|_| contiguous(name))?,
                width: a.as_array().ncols(),
            },
        });
    }
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let result = py.detach(|| -> Result<(), CsvError> {
        let file = if append {
            std::fs::OpenOptions::new().append(true).open(&path)?
        } else {
            std::fs::File::create(&path)?
        };
        let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
        if append {
            attrecon_core::csv::write_csv_rows(&mut out, &names, &views)?;
        } else {
            attrecon_core::csv::write_csv(&mut out, &names, &views)?;
        }
        std::io::Write::flush(&mut out)?;
        Ok(())
    });
    result.map_err(|e| match e {
        CsvError::Io(error) => {
            pyo3::exceptions::PyOSError::new_err(format!("{}: {error}", path.display()))
        }
        table => value_error(table.to_string()),
    })
}
