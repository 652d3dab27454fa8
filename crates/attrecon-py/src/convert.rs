//! Shape checks and conversions between numpy arrays and the core's types, shared by every
//! binding module. Bad input becomes a `ValueError` subclass whose sentence names the bad shape
//! or value and what was expected.

use attrecon_core::nalgebra::Vector3;
use attrecon_core::quaternion::UNIT_NORM_TOLERANCE;
use attrecon_core::Quaternion;
use numpy::ndarray::{
    Array2, ArrayD, ArrayView1, ArrayView2, ArrayView3, ArrayViewD, Axis, Ix1, Ix2, Ix3, IxDyn,
};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayDyn, PyArrayLikeDyn};
use pyo3::prelude::*;

/// Any array-like of numbers, converted to float64 by numpy where needed.
pub(crate) type ArrayIn<'py> = PyArrayLikeDyn<'py, f64, AllowTypeChange>;

/// Python-style shape text, `(4,)` or `(5, 3)`, so messages read like numpy's.
pub(crate) fn fmt_shape(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => {
            let parts: Vec<String> = shape.iter().map(|n| n.to_string()).collect();
            format!("({})", parts.join(", "))
        }
    }
}

pub(crate) use crate::errors::input_error as value_error;

/// `(width,)` or `(N, width)` as an `(N, width)` view; the flag says it was a single item.
pub(crate) fn rows<'a>(
    name: &str,
    data: ArrayViewD<'a, f64>,
    width: usize,
    what: &str,
) -> PyResult<(ArrayView2<'a, f64>, bool)> {
    let shape = data.shape().to_vec();
    let bad = || {
        value_error(format!(
            "{name} has shape {}; expected ({width},) for one {what} or (N, {width}) for N of them",
            fmt_shape(&shape)
        ))
    };
    match shape.as_slice() {
        [w] if *w == width => {
            let single = data.into_dimensionality::<Ix1>().map_err(|_| bad())?;
            Ok((single.insert_axis(Axis(0)), true))
        }
        [_, w] if *w == width => Ok((data.into_dimensionality::<Ix2>().map_err(|_| bad())?, false)),
        _ => Err(bad()),
    }
}

/// `(3, 3)` or `(N, 3, 3)` as an `(N, 3, 3)` view; the flag says it was a single matrix.
pub(crate) fn matrices<'a>(
    name: &str,
    data: ArrayViewD<'a, f64>,
) -> PyResult<(ArrayView3<'a, f64>, bool)> {
    let shape = data.shape().to_vec();
    let bad = || {
        value_error(format!(
            "{name} has shape {}; expected (3, 3) for one rotation matrix or (N, 3, 3) for N of \
             them",
            fmt_shape(&shape)
        ))
    };
    match shape.as_slice() {
        [3, 3] => {
            let single = data.into_dimensionality::<Ix2>().map_err(|_| bad())?;
            Ok((single.insert_axis(Axis(0)), true))
        }
        [_, 3, 3] => Ok((data.into_dimensionality::<Ix3>().map_err(|_| bad())?, false)),
        _ => Err(bad()),
    }
}

pub(crate) fn matrix_2d<'a>(
    name: &str,
    data: ArrayViewD<'a, f64>,
    expected: &str,
) -> PyResult<ArrayView2<'a, f64>> {
    let shape = data.shape().to_vec();
    data.into_dimensionality::<Ix2>().map_err(|_| {
        value_error(format!(
            "{name} has shape {}; expected a 2-D array {expected}",
            fmt_shape(&shape)
        ))
    })
}

pub(crate) fn vector_1d<'a>(
    name: &str,
    data: ArrayViewD<'a, f64>,
    expected: &str,
) -> PyResult<ArrayView1<'a, f64>> {
    let shape = data.shape().to_vec();
    data.into_dimensionality::<Ix1>().map_err(|_| {
        value_error(format!(
            "{name} has shape {}; expected a 1-D array {expected}",
            fmt_shape(&shape)
        ))
    })
}

/// Number of output rows when pairing two stacks: equal lengths, or one of length 1.
pub(crate) fn paired_len(
    names: (&str, &str),
    len_a: usize,
    len_b: usize,
    what: &str,
) -> PyResult<usize> {
    match (len_a, len_b) {
        _ if len_a == len_b => Ok(len_a),
        (1, n) | (n, 1) => Ok(n),
        _ => Err(value_error(format!(
            "{} holds {len_a} {what} and {} holds {len_b}; expected the same number, or a \
             single one to pair with each",
            names.0, names.1
        ))),
    }
}

/// Row i of a stack, reusing row 0 of a stack of one.
pub(crate) fn pick(len: usize, i: usize) -> usize {
    if len == 1 {
        0
    } else {
        i
    }
}

pub(crate) fn quat_row(rows: &ArrayView2<'_, f64>, i: usize) -> Quaternion {
    let i = pick(rows.nrows(), i);
    Quaternion::new(rows[[i, 0]], rows[[i, 1]], rows[[i, 2]], rows[[i, 3]])
}

/// Row i as a quaternion, refused unless unit: a non-unit quaternion would scale vectors.
pub(crate) fn unit_quat_row(
    name: &str,
    rows: &ArrayView2<'_, f64>,
    single: bool,
    i: usize,
) -> PyResult<Quaternion> {
    let q = quat_row(rows, i);
    if q.is_unit(UNIT_NORM_TOLERANCE) {
        return Ok(q);
    }
    let which = if single {
        name.to_string()
    } else {
        format!("{name}[{}]", pick(rows.nrows(), i))
    };
    Err(value_error(format!(
        "{which} has norm {:.9}; expected a unit quaternion (norm within {UNIT_NORM_TOLERANCE:e} of 1)",
        q.norm()
    )))
}

/// `(len, *item)` array, or `item` alone when the inputs were single items.
pub(crate) fn stacked_output<'py>(
    py: Python<'py>,
    values: Vec<f64>,
    len: usize,
    item: &[usize],
    single: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let mut shape = Vec::with_capacity(item.len() + 1);
    if !single {
        shape.push(len);
    }
    shape.extend_from_slice(item);
    let array = ArrayD::from_shape_vec(IxDyn(&shape), values)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))?;
    Ok(array.into_pyarray(py))
}

pub(crate) fn rows_to_array<const W: usize>(rows: &[[f64; W]]) -> PyResult<Array2<f64>> {
    let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    Array2::from_shape_vec((rows.len(), W), flat)
        .map_err(|e| value_error(format!("internal shape error building the result: {e}")))
}

/// An `(M, 3)` grid column as rows.
pub(crate) fn grid_vectors(name: &str, data: &ArrayIn<'_>) -> PyResult<Vec<[f64; 3]>> {
    fixed_rows::<3>(name, data, "one row per grid point")
}

/// An `(N, W)` array as rows; `what` completes "expected (N, W), ...".
pub(crate) fn fixed_rows<const W: usize>(
    name: &str,
    data: &ArrayIn<'_>,
    what: &str,
) -> PyResult<Vec<[f64; W]>> {
    let view = data.as_array();
    let shape = view.shape().to_vec();
    if shape.len() != 2 || shape[1] != W {
        return Err(value_error(format!(
            "{name} has shape {}; expected (M, {W}), {what}",
            fmt_shape(&shape)
        )));
    }
    if let Some(numbers) = view.as_slice() {
        // C-contiguous (numpy's usual layout): the rows are consecutive runs of W numbers.
        return Ok(numbers
            .chunks_exact(W)
            .map(|row| std::array::from_fn(|i| row[i]))
            .collect());
    }
    Ok(view
        .outer_iter()
        .map(|row| std::array::from_fn(|i| row[i]))
        .collect())
}

/// A 1-D array as a vector; `what` completes "expected ...".
pub(crate) fn flat(name: &str, data: &ArrayIn<'_>, what: &str) -> PyResult<Vec<f64>> {
    Ok(vector_1d(name, data.as_array(), what)?.to_vec())
}

pub(crate) fn fixed_vector3(name: &str, data: &ArrayIn<'_>) -> PyResult<Vector3<f64>> {
    let view = data.as_array();
    match view.shape() {
        [3] => Ok(Vector3::new(view[[0]], view[[1]], view[[2]])),
        shape => Err(value_error(format!(
            "{name} has shape {}; expected (3,)",
            fmt_shape(shape)
        ))),
    }
}

pub(crate) fn param_array<'py>(key: &str, value: &Bound<'py, PyAny>) -> PyResult<ArrayIn<'py>> {
    value.extract::<ArrayIn<'py>>().map_err(|_| {
        value_error(format!(
            "params['{key}'] is not an array of numbers; expected a float array"
        ))
    })
}
