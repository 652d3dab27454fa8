//! Reading numbers from a text table of fixed-width fields (the IERS finals2000A file), fast:
//! the bundled table is 20 000 lines, and reading it was the largest cost of a command's
//! first call into the Earth's orientation.
//!
//! Only the plain case is read: every line the same width, ending in `\n`, printable ASCII,
//! each field spaces around one number. Anything else returns `None`, and the caller reads the
//! file line by line (which also names a bad line). A number is read as Rust's `f64` parse
//! reads it, the correctly rounded value of the decimal, which is what Python's `float` gives.

/// The numbers of `fields` (byte ranges of a line, end exclusive) on every line of `data`
/// whose `required` field is not blank; `None` unless the table is plain (see the module).
pub fn fixed_width_columns(
    data: &[u8],
    fields: &[(usize, usize)],
    required: usize,
) -> Option<Vec<Vec<f64>>> {
    let width = data.iter().position(|&b| b == b'\n')? + 1;
    let widest = fields.iter().map(|&(_, end)| end).max()?;
    let &(blank_start, blank_end) = fields.get(required)?;
    if widest >= width
        || fields.iter().any(|(start, end)| start > end)
        || !data.len().is_multiple_of(width)
    {
        return None;
    }
    let mut columns = vec![Vec::with_capacity(data.len() / width); fields.len()];
    for line in data.chunks_exact(width) {
        let (text, end) = line.split_at(width - 1);
        if end != b"\n" || !text.iter().all(|b| (b' '..=b'~').contains(b)) {
            return None;
        }
        if text[blank_start..blank_end].iter().all(|&b| b == b' ') {
            continue; // a future day without a prediction
        }
        for (column, &(start, stop)) in columns.iter_mut().zip(fields) {
            column.push(number(&text[start..stop])?);
        }
    }
    Some(columns)
}

/// Spaces, then `[+-]digits[.digits]`, then spaces.
fn number(field: &[u8]) -> Option<f64> {
    let text = std::str::from_utf8(field).ok()?.trim_matches(' ');
    let plain = text
        .bytes()
        .enumerate()
        .all(|(i, b)| b.is_ascii_digit() || b == b'.' || (i == 0 && (b == b'-' || b == b'+')));
    if !plain || !text.bytes().any(|b| b.is_ascii_digit()) {
        return None;
    }
    text.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    const FIELDS: [(usize, usize); 2] = [(0, 6), (7, 12)];

    #[test]
    fn plain_tables_are_read_and_blank_required_fields_skipped() {
        let data = b"  1.50 -0.25\n -2.00      \n+3.125 10.  \n";
        let columns = fixed_width_columns(data, &FIELDS, 1).unwrap();
        assert_eq!(columns, vec![vec![1.5, 3.125], vec![-0.25, 10.0]]);
    }

    #[test]
    fn anything_else_is_left_to_the_line_by_line_reading() {
        for data in [
            &b"  1.50 -0.25\n -2.00  1.0\n"[..], // a shorter line
            b"  1.50 -0.2x\n",                   // not a number
            b"  1.50 - 0.2\n",                   // a space inside
            b"  1.50 \x0c0.25\n",                // a control character
            b"  1.50 0.2\xc3\xa9\n",             // not ASCII
            b"  1.50 -0.25",                     // no newline
            b"  1.50 1e-05\n",                   // an exponent
        ] {
            assert_eq!(fixed_width_columns(data, &FIELDS, 1), None, "{data:?}");
        }
    }

    #[test]
    fn numbers_read_as_the_decimal_rounded() {
        let data = b"0.1000 0.3  \n";
        let columns = fixed_width_columns(data, &FIELDS, 0).unwrap();
        assert_eq!(columns[0][0].to_bits(), 0.1f64.to_bits());
        assert_eq!(columns[1][0].to_bits(), 0.3f64.to_bits());
    }
}
