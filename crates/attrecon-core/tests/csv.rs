//! The CSV writer: the text of each column kind, and the tables it refuses.

use attrecon_core::csv::{write_csv, Column, CsvError};

fn text(names: &[&str], columns: &[Column]) -> Result<String, CsvError> {
    let mut out = Vec::new();
    write_csv(&mut out, names, columns)?;
    Ok(String::from_utf8(out).expect("the writer writes ASCII"))
}

#[test]
fn each_column_kind_has_its_text() {
    let floats = [0.1, -0.0, 1e21, f64::NAN, f64::NEG_INFINITY];
    let ints = [1, -2, 3, 40, 500];
    let flags = [true, false, true, false, true];
    // Width 3, NUL-padded.
    let bytes = b"ab\0cde\0\0\0x\0\0yz\0";
    let got = text(
        &["f", "i", "b", "s"],
        &[
            Column::F64(&floats),
            Column::I64(&ints),
            Column::Bool(&flags),
            Column::Bytes {
                data: bytes,
                width: 3,
            },
        ],
    )
    .unwrap();
    assert_eq!(
        got,
        "f,i,b,s\n0.1,1,true,ab\n-0.0,-2,false,cde\n1e21,3,true,\nnan,40,false,x\n-inf,500,true,yz\n"
    );
}

#[test]
fn floats_read_back_bit_for_bit() {
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let values: Vec<f64> = (0..5000)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            f64::from_bits(state)
        })
        .filter(|v| v.is_finite())
        .collect();
    let got = text(&["v"], &[Column::F64(&values)]).unwrap();
    for (line, value) in got.lines().skip(1).zip(&values) {
        assert_eq!(
            line.parse::<f64>().unwrap().to_bits(),
            value.to_bits(),
            "{line}"
        );
    }
}

#[test]
fn tables_that_would_break_the_format_are_refused() {
    let short = [1.0];
    let long = [1.0, 2.0];
    let err = text(&["a", "b"], &[Column::F64(&short), Column::F64(&long)]).unwrap_err();
    assert!(err.to_string().contains("column b has 2 rows"), "{err}");
    let err = text(&["a"], &[]).unwrap_err();
    assert!(err.to_string().contains("1 names for 0 columns"), "{err}");
    let err = text(&["a,b"], &[Column::F64(&short)]).unwrap_err();
    assert!(err.to_string().contains("comma"), "{err}");
    let err = text(
        &["s"],
        &[Column::Bytes {
            data: b"a\"",
            width: 2,
        }],
    )
    .unwrap_err();
    assert!(err.to_string().contains("quote"), "{err}");
}
