//! Writing named columns as CSV text, fast: the products of a day hold about ten million
//! numbers, and turning floats into text was the largest cost of writing them.
//!
//! The text is plain: a header line of the names, one line per row, values separated by
//! commas, no quoting (no value of ours holds a comma or a quote, and byte columns are
//! checked for them). Floats are written with the shortest digits that read back to the same
//! number (Ryū), `nan`, `inf` and `-inf` for the others; integers in decimal; booleans as
//! `true` / `false`; byte strings as they are, without their NUL padding.

use std::io::{self, Write};

/// One column's values; every column of a table has the same number of rows.
#[derive(Clone, Copy, Debug)]
pub enum Column<'a> {
    F64(&'a [f64]),
    I64(&'a [i64]),
    Bool(&'a [bool]),
    /// Fixed-width byte strings (numpy `S`): `data.len() = rows × width`, each right-padded
    /// with NUL bytes.
    Bytes {
        data: &'a [u8],
        width: usize,
    },
}

impl Column<'_> {
    fn len(&self) -> usize {
        match self {
            Column::F64(v) => v.len(),
            Column::I64(v) => v.len(),
            Column::Bool(v) => v.len(),
            Column::Bytes { data, width } => {
                if *width == 0 {
                    0
                } else {
                    data.len() / width
                }
            }
        }
    }

    /// Appends the text of `row` to `line`.
    fn push(&self, row: usize, line: &mut Vec<u8>, floats: &mut ryu::Buffer) {
        match self {
            Column::F64(v) => {
                let x = v[row];
                let text = if x.is_finite() {
                    floats.format_finite(x)
                } else if x.is_nan() {
                    "nan"
                } else if x > 0.0 {
                    "inf"
                } else {
                    "-inf"
                };
                line.extend_from_slice(text.as_bytes());
            }
            Column::I64(v) => {
                // Writing into a Vec cannot fail.
                let _ = write!(line, "{}", v[row]);
            }
            Column::Bool(v) => line.extend_from_slice(if v[row] { b"true" } else { b"false" }),
            Column::Bytes { data, width } => {
                let cell = &data[row * width..(row + 1) * width];
                let end = cell.iter().position(|b| *b == 0).unwrap_or(*width);
                line.extend_from_slice(&cell[..end]);
            }
        }
    }
}

/// Why a table cannot be written.
#[derive(Debug)]
pub enum CsvError {
    /// The columns do not fit together, or a name or string would break the format.
    Table(String),
    Io(io::Error),
}

impl std::fmt::Display for CsvError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CsvError::Table(message) => f.write_str(message),
            CsvError::Io(error) => write!(f, "{error}"),
        }
    }
}

impl std::error::Error for CsvError {}

impl From<io::Error> for CsvError {
    fn from(error: io::Error) -> Self {
        CsvError::Io(error)
    }
}

fn breaks_the_format(bytes: &[u8]) -> bool {
    bytes
        .iter()
        .any(|b| matches!(b, b',' | b'"' | b'\n' | b'\r'))
}

/// Writes the header and every row to `out` (buffer it: each value is a small write).
pub fn write_csv<W: Write>(
    out: &mut W,
    names: &[&str],
    columns: &[Column],
) -> Result<(), CsvError> {
    let rows = checked_rows(names, columns)?;
    out.write_all(names.join(",").as_bytes())?;
    out.write_all(b"\n")?;
    write_rows(out, columns, rows)
}

/// Writes every row without the header: the continuation of a table written in chunks (the
/// names are checked as for [`write_csv`]).
pub fn write_csv_rows<W: Write>(
    out: &mut W,
    names: &[&str],
    columns: &[Column],
) -> Result<(), CsvError> {
    let rows = checked_rows(names, columns)?;
    write_rows(out, columns, rows)
}

/// The number of rows, once the names and columns are known to make a well-formed table.
fn checked_rows(names: &[&str], columns: &[Column]) -> Result<usize, CsvError> {
    if names.len() != columns.len() {
        return Err(CsvError::Table(format!(
            "{} names for {} columns; expected one name per column",
            names.len(),
            columns.len()
        )));
    }
    let rows = columns.first().map_or(0, Column::len);
    for (name, column) in names.iter().zip(columns) {
        if column.len() != rows {
            return Err(CsvError::Table(format!(
                "column {name} has {} rows and the first column {rows}; expected the same",
                column.len()
            )));
        }
        if breaks_the_format(name.as_bytes()) {
            return Err(CsvError::Table(format!(
                "column name {name:?} holds a comma, quote or line break"
            )));
        }
        if let Column::Bytes { data, .. } = column {
            if breaks_the_format(data) {
                return Err(CsvError::Table(format!(
                    "column {name} holds a comma, quote or line break"
                )));
            }
        }
    }
    Ok(rows)
}

fn write_rows<W: Write>(out: &mut W, columns: &[Column], rows: usize) -> Result<(), CsvError> {
    // Each line is built in memory and written whole: one write per row, not per value.
    let mut floats = ryu::Buffer::new();
    let mut line = Vec::with_capacity(32 * columns.len());
    for row in 0..rows {
        line.clear();
        for (i, column) in columns.iter().enumerate() {
            if i > 0 {
                line.push(b',');
            }
            column.push(row, &mut line, &mut floats);
        }
        line.push(b'\n');
        out.write_all(&line)?;
    }
    Ok(())
}
