//! Householder triangularization of square-root information arrays (Bierman 1977).
//!
//! A square-root information filter carries `[R | z]` with `R dx = z - v`, `v ~ N(0, I)`.
//! Every update stacks rows onto it and restores upper-triangular form with orthogonal
//! transformations, which leave the information `R^T R`, the information vector `R^T z` and
//! the total sum of squares unchanged.
//!
//! * [`triangularize`]: any stacked array, every row below the pivot touched: for an
//!   `m x n_cols` array, `2 sum_j (m - j)(n_cols - 1 - j)` multiply-adds. The reference for
//!   the structured forms.
//! * [`triangularize_row_major`]: the same on a row-major array, bit for bit, touching only
//!   the rows that are non-zero in the pivot's column, in register-held column blocks. Used
//!   for the time update; [`retriangularize_rows_fixed`], the same reflections in place on a
//!   few rows of a column-major factor, for the filter's reset.
//! * [`srif_measurement_update`]: `[R z; H y] -> [R' z'; 0 e]` with `R` already triangular.
//!   The reflection for column j only meets row j of `R` and the `p` measurement rows, so the
//!   cost is `(p + 1) n (n + 1)` multiply-adds, against `p n^2 + 2 n^3 / 3` for
//!   [`triangularize`] on the stacked `(n + p) x (n + 1)` array, which spends the `n^3` term
//!   on zeros below the diagonal of `R`. For the 33-state filter with 3 rows: ~4.5k vs ~27k.
//! * [`srif_measurement_update_fixed`]: the same for fixed sizes, bit for bit, without checked
//!   indexing and four columns at a time (the filter's updates).
//!
//! All keep the diagonal of the triangular factor non-negative (Parlett's choice of the
//! Householder vector avoids the cancellation this would otherwise cause), so the factor of a
//! full-rank array is unique and results compare directly. None allocates: they work on the
//! caller's matrices, which may be owned matrices or views into a larger array (the row-major
//! kernel on the caller's slice).

use nalgebra::{Dim, IsContiguous, Matrix, SMatrix, SVector, Storage, StorageMut, U1};
use std::fmt;

/// Why a linear-algebra call refused its input.
#[derive(Clone, Debug, PartialEq)]
pub enum LinalgError {
    /// An argument has the wrong shape; the sentence names it and the expected shape.
    Shape(String),
    /// The triangular factor has a zero or non-finite diagonal element at `index`: that state
    /// direction has no information, so no solution or covariance exists.
    Singular { index: usize },
}

impl fmt::Display for LinalgError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinalgError::Shape(sentence) => f.write_str(sentence),
            LinalgError::Singular { index } => write!(
                f,
                "the square-root information matrix has a zero or non-finite diagonal element \
                 at index {index}; that state has no information (give it a-priori rows)"
            ),
        }
    }
}

impl std::error::Error for LinalgError {}

/// Which build of the dispatched kernels (the `_with` functions) runs: the one compiled for
/// AVX2 where the CPU has it, else the portable one (the crate targets baseline x86-64, SSE2).
/// Both do the same multiplications and additions in the same order, so they give the same
/// numbers bit for bit. A value with AVX2 is made only by [`Simd::detect`] on a CPU that has
/// it, which is what makes calling the AVX2 build sound; detect once per run and pass it on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Simd {
    avx2: bool,
}

impl Simd {
    /// The portable build, on any CPU.
    pub const PORTABLE: Simd = Simd { avx2: false };

    /// The fastest build this CPU runs.
    pub fn detect() -> Simd {
        Simd { avx2: has_avx2() }
    }

    /// Whether the AVX2 build runs.
    pub fn is_avx2(self) -> bool {
        self.avx2
    }
}

impl Default for Simd {
    fn default() -> Self {
        Simd::detect()
    }
}

/// Whether the CPU has AVX2 (`false` off x86-64).
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// One Householder reflection `I - 2 u u^T / (u^T u)` that maps `[pivot, tail]` to
/// `[sigma, 0]`, `sigma = |[pivot, tail]|`. Only `u0` is kept: the rest of `u` is the tail
/// itself, still in place in the caller's array.
struct Reflector {
    sigma: f64,
    u0: f64,
    /// `-u^T u / 2 = sigma * u0` (negative): `H c = c + (u.c / denom) u`.
    denom: f64,
}

impl Reflector {
    /// The reflection with vector `(u0, u)` on one column whose pivot-row entry is `top` and
    /// whose `P` other rows are `below` (a column of `[R | z]` over the new rows of `[H | y]`).
    #[inline(always)]
    fn apply_to_column<const P: usize>(&self, u: &[f64; P], top: &mut f64, below: &mut [f64; P]) {
        let mut dot = self.u0 * *top;
        for (u_i, b_i) in u.iter().zip(below.iter()) {
            dot += u_i * b_i;
        }
        let s = dot / self.denom;
        *top += s * self.u0;
        for (b_i, u_i) in below.iter_mut().zip(u.iter()) {
            *b_i += s * u_i;
        }
    }

    /// `None` when the column is already `[pivot >= 0, 0]` and there is nothing to do.
    fn new(pivot: f64, tail_sq: f64) -> Option<Reflector> {
        if tail_sq == 0.0 && pivot >= 0.0 {
            return None;
        }
        let sigma = (pivot * pivot + tail_sq).sqrt();
        // u0 = pivot - sigma, written without cancellation when pivot > 0 (Parlett).
        let u0 = if pivot <= 0.0 {
            pivot - sigma
        } else {
            -tail_sq / (pivot + sigma)
        };
        let denom = sigma * u0;
        // Zero only if tail_sq underflowed against pivot; the reflection is then the identity
        // to working precision.
        if denom == 0.0 {
            return None;
        }
        Some(Reflector { sigma, u0, denom })
    }
}

/// Triangularizes the first `n_state` columns of `a` in place by Householder reflections
/// applied from the left, carrying every later column (right-hand sides) along.
///
/// Overwrites `a`: on return `a[i][j] = 0` for `j < n_state` and `i > j`, the diagonal
/// `a[j][j]`, `j < min(m, n_state)`, is non-negative, and rows `n_state..m` of the columns
/// after `n_state` hold the residual block (for `[.. | z]` their squared norm is the residual
/// sum of squares).
///
/// Errors if `n_state` exceeds the number of columns.
pub fn triangularize<R, C, S>(
    a: &mut Matrix<f64, R, C, S>,
    n_state: usize,
) -> Result<(), LinalgError>
where
    R: Dim,
    C: Dim,
    S: StorageMut<f64, R, C> + IsContiguous,
{
    let (m, n_cols) = a.shape();
    if n_state > n_cols {
        return Err(LinalgError::Shape(format!(
            "n_state is {n_state} but the array has shape ({m}, {n_cols}); expected \
             n_state <= {n_cols}"
        )));
    }
    // Column-major storage: each column is a contiguous slice, so the loops below run over
    // slices without bounds checks (the time update spends most of its time here).
    // Rows past a column's last non-zero take no part in its reflection: the structured
    // arrays of the time update (noise columns reaching only part-way down) skip them.
    let data = a.as_mut_slice();
    for j in 0..n_state.min(m) {
        let (left, right) = data.split_at_mut((j + 1) * m);
        let column_j = &mut left[j * m..];
        let end = column_j[j + 1..]
            .iter()
            .rposition(|v| *v != 0.0)
            .map_or(j + 1, |i| j + 2 + i);
        let mut tail_sq = 0.0;
        for v in &column_j[j + 1..end] {
            tail_sq += v * v;
        }
        if let Some(refl) = Reflector::new(column_j[j], tail_sq) {
            let u_tail = &column_j[j + 1..end];
            for column_c in right.chunks_exact_mut(m) {
                let mut dot = refl.u0 * column_c[j];
                for (u_i, c_i) in u_tail.iter().zip(&column_c[j + 1..end]) {
                    dot += u_i * c_i;
                }
                let s = dot / refl.denom;
                column_c[j] += s * refl.u0;
                for (c_i, u_i) in column_c[j + 1..end].iter_mut().zip(u_tail) {
                    *c_i += s * u_i;
                }
            }
            column_j[j] = refl.sigma;
        }
        column_j[j + 1..end].fill(0.0);
    }
    Ok(())
}

/// Columns per register-held block of [`triangularize_row_major`]; its arrays' row stride is a
/// multiple of it.
pub const ROW_BLOCK: usize = 8;

/// [`triangularize`] for a row-major `m x stride` array `a` (`a[i * stride + c]`): the same
/// reflections with every product and sum in the same order, so the same result bit for bit
/// (for finite input), at the cost of the non-zero rows only.
///
/// Each reflection involves only the rows below the pivot that are non-zero in its column
/// (rows of zeros are left alone by it anyway), and its row updates run over column blocks of
/// [`ROW_BLOCK`] with the block's `uᵀ A` held in registers across those rows: the columns
/// are short (at most `m` numbers), so column-by-column dot products and axpys spend as much
/// on loop set-up as on arithmetic. The blocks start at the one holding column `j + 1`; the
/// columns before `j` there are zero in every row involved and stay zero, and column `j` is
/// overwritten with its final value. `stride` must be a multiple of [`ROW_BLOCK`]; columns
/// past the array's logical width are carried like right-hand sides (zeros stay zero).
/// `tail` is scratch of at least `m` entries.
///
/// Errors if `n_state` exceeds `stride`, `stride` is not a multiple of [`ROW_BLOCK`], `a`
/// holds fewer than `m * stride` numbers or `tail` fewer than `m`.
pub fn triangularize_row_major(
    a: &mut [f64],
    m: usize,
    stride: usize,
    n_state: usize,
    tail: &mut [(usize, f64)],
) -> Result<(), LinalgError> {
    triangularize_row_major_with(Simd::PORTABLE, a, m, stride, n_state, tail)
}

/// [`triangularize_row_major`] run by the build `simd` selects (the same numbers, bit for
/// bit).
pub fn triangularize_row_major_with(
    simd: Simd,
    a: &mut [f64],
    m: usize,
    stride: usize,
    n_state: usize,
    tail: &mut [(usize, f64)],
) -> Result<(), LinalgError> {
    if n_state > stride
        || !stride.is_multiple_of(ROW_BLOCK)
        || a.len() < m * stride
        || tail.len() < m
    {
        return Err(LinalgError::Shape(format!(
            "the row-major array holds {} numbers as {m} rows of stride {stride}, n_state is \
             {n_state} and the scratch {} long; expected at least m * stride numbers, a stride \
             that is a multiple of {ROW_BLOCK}, n_state <= stride and at least m of scratch",
            a.len(),
            tail.len()
        )));
    }
    #[cfg(target_arch = "x86_64")]
    if simd.avx2 {
        // SAFETY: a `Simd` with `avx2` set is made only where the CPU has AVX2.
        unsafe { row_major_reflections_avx2(a, m, stride, n_state, tail) };
        return Ok(());
    }
    row_major_reflections(a, m, stride, n_state, tail);
    Ok(())
}

/// [`row_major_reflections`] compiled for AVX2: four numbers per instruction in the block
/// updates instead of SSE2's two, with the same multiplications and additions in the same
/// order (Rust fuses none into FMAs), so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn row_major_reflections_avx2(
    a: &mut [f64],
    m: usize,
    stride: usize,
    n_state: usize,
    tail: &mut [(usize, f64)],
) {
    row_major_reflections(a, m, stride, n_state, tail);
}

/// The reflections of [`triangularize_row_major_with`] on checked arguments.
#[inline(always)]
fn row_major_reflections(
    a: &mut [f64],
    m: usize,
    stride: usize,
    n_state: usize,
    tail: &mut [(usize, f64)],
) {
    // The array as blocks of ROW_BLOCK columns: one bounds check per block access.
    let (blocks, _) = a[..m * stride].as_chunks_mut::<ROW_BLOCK>();
    let row_blocks = stride / ROW_BLOCK;
    for j in 0..n_state.min(m) {
        let (column_block, lane) = (j / ROW_BLOCK, j % ROW_BLOCK);
        // (first block of the row, its entry in column j) for the non-zero rows below the
        // pivot.
        let mut count = 0;
        let mut tail_sq = 0.0;
        for i in j + 1..m {
            let u = blocks[i * row_blocks + column_block][lane];
            if u != 0.0 {
                tail_sq += u * u;
                tail[count] = (i * row_blocks, u);
                count += 1;
            }
        }
        let tail = &tail[..count];
        let pivot_row = j * row_blocks;
        if let Some(refl) = Reflector::new(blocks[pivot_row + column_block][lane], tail_sq) {
            // Two blocks at a time: each column's sum down the rows is a chain of dependent
            // additions, so twice the independent chains keep the adder busy.
            let mut c = (j + 1) / ROW_BLOCK;
            while c + 1 < row_blocks {
                reflect_blocks::<2>(blocks, pivot_row, tail, c, &refl);
                c += 2;
            }
            if c < row_blocks {
                reflect_blocks::<1>(blocks, pivot_row, tail, c, &refl);
            }
            blocks[pivot_row + column_block][lane] = refl.sigma;
        }
        for &(row, _) in tail {
            blocks[row + column_block][lane] = 0.0;
        }
    }
}

/// Restores the upper-triangular form of the column-major `r` when its `COUNT` rows from
/// `first` alone have entries below the diagonal (in the columns `first..first + COUNT`): the
/// reflections [`triangularize_row_major`] makes of those rows, in place on the contiguous
/// pieces of `r`'s columns instead of a row-major copy (for the few rows of a reset's rotation
/// block, where the copy out and back cost more than the reflections). Each number is the
/// row-major kernel's, made by the same multiplications and additions in the same order, but
/// for the sign of a zero: the kernel leaves out the rows whose entry in the pivot's column is
/// zero, and here every reflection runs over all `COUNT` rows (a fixed length the loops unroll
/// for), those above its pivot with a zero in its vector: the products left out are zeros.
#[inline(always)]
pub fn retriangularize_rows_fixed<const N: usize, const COUNT: usize>(
    r: &mut SMatrix<f64, N, N>,
    first: usize,
) {
    let end = first + COUNT;
    assert!(end <= N, "rows {first}..{end} of a {N} x {N} matrix");
    let data = r.as_mut_slice();
    for p in 0..COUNT {
        let j = first + p;
        let (left, right) = data.split_at_mut((j + 1) * N);
        let column: &mut [f64; COUNT] = (&mut left[j * N + first..j * N + end])
            .try_into()
            .expect("COUNT rows");
        // The reflection's vector below the pivot, zeros at and above it.
        let mut u = [0.0; COUNT];
        u[p + 1..].copy_from_slice(&column[p + 1..]);
        let mut tail_sq = 0.0;
        for u_i in &u[p + 1..] {
            tail_sq += u_i * u_i;
        }
        if let Some(refl) = Reflector::new(column[p], tail_sq) {
            for other in right.chunks_exact_mut(N) {
                let v: &mut [f64; COUNT] = (&mut other[first..end]).try_into().expect("COUNT rows");
                let mut dot = refl.u0 * v[p];
                for (u_i, v_i) in u.iter().zip(v.iter()) {
                    dot += u_i * v_i;
                }
                let s = dot / refl.denom;
                v[p] += s * refl.u0;
                for (v_i, u_i) in v.iter_mut().zip(&u) {
                    *v_i += s * u_i;
                }
            }
            column[p] = refl.sigma;
        }
        column[p + 1..].fill(0.0);
    }
}

/// Applies `refl` to the `K` column blocks from `c` on of the pivot row and the `tail` rows.
#[inline(always)]
fn reflect_blocks<const K: usize>(
    blocks: &mut [[f64; ROW_BLOCK]],
    pivot_row: usize,
    tail: &[(usize, f64)],
    c: usize,
    refl: &Reflector,
) {
    // s = uᵀ A / denom for the blocks' columns, summed down the rows as `triangularize` sums
    // them.
    let mut s: [[f64; ROW_BLOCK]; K] =
        std::array::from_fn(|b| blocks[pivot_row + c + b].map(|v| refl.u0 * v));
    for &(row, u) in tail {
        for (s_b, v_b) in s.iter_mut().zip(&blocks[row + c..row + c + K]) {
            for (s_c, v_c) in s_b.iter_mut().zip(v_b) {
                *s_c += u * v_c;
            }
        }
    }
    let s = s.map(|s_b| s_b.map(|dot| dot / refl.denom));
    for (v_b, s_b) in blocks[pivot_row + c..pivot_row + c + K].iter_mut().zip(&s) {
        for (v, s_c) in v_b.iter_mut().zip(s_b) {
            *v += s_c * refl.u0;
        }
    }
    for &(row, u) in tail {
        for (v_b, s_b) in blocks[row + c..row + c + K].iter_mut().zip(&s) {
            for (v, s_c) in v_b.iter_mut().zip(s_b) {
                *v += s_c * u;
            }
        }
    }
}

/// SRIF measurement update `[R z; H y] -> [R' z'; 0 e]`, exploiting that `R` is already
/// upper triangular; returns `|e|^2`, the residual sum of squares of the update.
///
/// `r` is `n x n`, `z` has `n` rows, `h` is `p x n` and `y` has `p` rows; `h` and `y` must
/// already be whitened (unit measurement noise). Overwrites all four: `r` and `z` become `R'`
/// and `z'`, `y` becomes the residual `e`, and `h` is left all zeros (it is the reflections'
/// scratch space). The strictly lower triangle of `r` is never read and is zero on return.
///
/// Afterwards `R'^T R' = R^T R + H^T H`, `R'^T z' = R^T z + H^T y` and
/// `|z'|^2 + |e|^2 = |z|^2 + |y|^2`, to rounding.
pub fn srif_measurement_update<N, P, SR, SZ, SH, SY>(
    r: &mut Matrix<f64, N, N, SR>,
    z: &mut Matrix<f64, N, U1, SZ>,
    h: &mut Matrix<f64, P, N, SH>,
    y: &mut Matrix<f64, P, U1, SY>,
) -> Result<f64, LinalgError>
where
    N: Dim,
    P: Dim,
    SR: StorageMut<f64, N, N>,
    SZ: StorageMut<f64, N, U1>,
    SH: StorageMut<f64, P, N>,
    SY: StorageMut<f64, P, U1>,
{
    let n = check_square("r", r)?;
    if z.nrows() != n {
        return Err(LinalgError::Shape(format!(
            "z has length {}; expected {n} (the size of r)",
            z.nrows()
        )));
    }
    let p = h.nrows();
    if h.ncols() != n {
        return Err(LinalgError::Shape(format!(
            "h has shape ({p}, {}); expected ({p}, {n}) (one column per state of r)",
            h.ncols()
        )));
    }
    if y.nrows() != p {
        return Err(LinalgError::Shape(format!(
            "y has length {}; expected {p} (one per row of h)",
            y.nrows()
        )));
    }

    for j in 0..n {
        // Rows j+1..n of column j of R are zero, so the reflection vector is (u0, h[:, j]).
        let mut tail_sq = 0.0;
        for i in 0..p {
            tail_sq += h[(i, j)] * h[(i, j)];
        }
        if let Some(refl) = Reflector::new(r[(j, j)], tail_sq) {
            for c in j + 1..n {
                let mut dot = refl.u0 * r[(j, c)];
                for i in 0..p {
                    dot += h[(i, j)] * h[(i, c)];
                }
                let s = dot / refl.denom;
                r[(j, c)] += s * refl.u0;
                for i in 0..p {
                    let u_i = h[(i, j)];
                    h[(i, c)] += s * u_i;
                }
            }
            let mut dot = refl.u0 * z[j];
            for i in 0..p {
                dot += h[(i, j)] * y[i];
            }
            let s = dot / refl.denom;
            z[j] += s * refl.u0;
            for i in 0..p {
                y[i] += s * h[(i, j)];
            }
            r[(j, j)] = refl.sigma;
        }
        for i in 0..p {
            h[(i, j)] = 0.0;
        }
        for i in j + 1..n {
            r[(i, j)] = 0.0;
        }
    }
    Ok(y.norm_squared())
}

/// [`srif_measurement_update`] for fixed sizes (`n = N` states, `p = P` rows): the same
/// reflections with every product and sum in the same order, so the same result bit for bit,
/// without the generic version's checked indexing. `H` is copied into rows first, so that
/// the columns right of each pivot are reflected [`MEASUREMENT_LANES`] at a time, their sums
/// side by side (each column's over the `P` rows in order, as the generic version sums).
pub fn srif_measurement_update_fixed<const N: usize, const P: usize>(
    r: &mut SMatrix<f64, N, N>,
    z: &mut SVector<f64, N>,
    h: &mut SMatrix<f64, P, N>,
    y: &mut SVector<f64, P>,
) -> f64 {
    measurement_update_lanes(r, z, h, y)
}

/// [`srif_measurement_update_fixed`] run by the build `simd` selects (the same numbers, bit
/// for bit).
pub fn srif_measurement_update_fixed_with<const N: usize, const P: usize>(
    simd: Simd,
    r: &mut SMatrix<f64, N, N>,
    z: &mut SVector<f64, N>,
    h: &mut SMatrix<f64, P, N>,
    y: &mut SVector<f64, P>,
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if simd.avx2 {
        // SAFETY: a `Simd` with `avx2` set is made only where the CPU has AVX2.
        return unsafe { measurement_update_lanes_avx2(r, z, h, y) };
    }
    let _ = simd;
    measurement_update_lanes(r, z, h, y)
}

/// Columns reflected together in [`srif_measurement_update_fixed`].
pub const MEASUREMENT_LANES: usize = 4;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn measurement_update_lanes_avx2<const N: usize, const P: usize>(
    r: &mut SMatrix<f64, N, N>,
    z: &mut SVector<f64, N>,
    h: &mut SMatrix<f64, P, N>,
    y: &mut SVector<f64, P>,
) -> f64 {
    measurement_update_lanes(r, z, h, y)
}

#[inline(always)]
fn measurement_update_lanes<const N: usize, const P: usize>(
    r: &mut SMatrix<f64, N, N>,
    z: &mut SVector<f64, N>,
    h: &mut SMatrix<f64, P, N>,
    y: &mut SVector<f64, P>,
) -> f64 {
    const L: usize = MEASUREMENT_LANES;
    // H row by row: a row's entries in neighbouring columns side by side.
    let mut h_rows = [[0.0; N]; P];
    for (c, column) in h.as_slice().chunks_exact(P).enumerate() {
        for (row, value) in h_rows.iter_mut().zip(column) {
            row[c] = *value;
        }
    }
    let r_columns = r.as_mut_slice();
    let z = z.as_mut_slice();
    let y: &mut [f64; P] = y.as_mut_slice().try_into().unwrap();
    for j in 0..N {
        // Rows j+1..n of column j of R are zero, so the reflection vector is (u0, h[:, j]).
        let u: [f64; P] = std::array::from_fn(|i| h_rows[i][j]);
        let mut tail_sq = 0.0;
        for u_i in u.iter() {
            tail_sq += u_i * u_i;
        }
        let (left, right) = r_columns.split_at_mut((j + 1) * N);
        let column_j = &mut left[j * N..];
        if let Some(refl) = Reflector::new(column_j[j], tail_sq) {
            let mut c = j + 1;
            while c + L <= N {
                // Row j of R in columns c..c+L, and the rows of H there.
                let top: [f64; L] = std::array::from_fn(|l| right[(c + l - j - 1) * N + j]);
                let mut dot = top.map(|t| refl.u0 * t);
                for (u_i, row) in u.iter().zip(&h_rows) {
                    let below: &[f64; L] = row[c..c + L].try_into().unwrap();
                    for (d, b) in dot.iter_mut().zip(below) {
                        *d += u_i * b;
                    }
                }
                let s = dot.map(|d| d / refl.denom);
                for l in 0..L {
                    right[(c + l - j - 1) * N + j] = top[l] + s[l] * refl.u0;
                }
                for (u_i, row) in u.iter().zip(h_rows.iter_mut()) {
                    let below: &mut [f64; L] = (&mut row[c..c + L]).try_into().unwrap();
                    for (b, s_l) in below.iter_mut().zip(&s) {
                        *b += s_l * u_i;
                    }
                }
                c += L;
            }
            for c in c..N {
                let mut below: [f64; P] = std::array::from_fn(|i| h_rows[i][c]);
                refl.apply_to_column(&u, &mut right[(c - j - 1) * N + j], &mut below);
                for (row, b) in h_rows.iter_mut().zip(below) {
                    row[c] = b;
                }
            }
            refl.apply_to_column(&u, &mut z[j], y);
            column_j[j] = refl.sigma;
        }
        column_j[j + 1..].fill(0.0);
    }
    h.fill(0.0);
    y.iter().fold(0.0, |sum, e| sum + e * e)
}

/// Solves `R x = z` by back substitution for upper-triangular `r` (the strictly lower
/// triangle is not read). Overwrites `x`: it holds `z` on entry and the solution on return.
pub fn solve_upper_triangular_in_place<N, SR, SX>(
    r: &Matrix<f64, N, N, SR>,
    x: &mut Matrix<f64, N, U1, SX>,
) -> Result<(), LinalgError>
where
    N: Dim,
    SR: Storage<f64, N, N>,
    SX: StorageMut<f64, N, U1>,
{
    let n = check_square("r", r)?;
    if x.nrows() != n {
        return Err(LinalgError::Shape(format!(
            "z has length {}; expected {n} (the size of r)",
            x.nrows()
        )));
    }
    check_diagonal(r)?;
    // Column-oriented: walks the storage of r contiguously.
    for j in (0..n).rev() {
        x[j] /= r[(j, j)];
        let x_j = x[j];
        for i in 0..j {
            x[i] -= r[(i, j)] * x_j;
        }
    }
    Ok(())
}

/// [`solve_upper_triangular_in_place`] for a fixed size: the same operations in the same
/// order (bit for bit), over the columns of `r` as slices.
pub fn solve_upper_triangular_fixed<const N: usize>(
    r: &SMatrix<f64, N, N>,
    x: &mut SVector<f64, N>,
) -> Result<(), LinalgError> {
    check_diagonal(r)?;
    let x = x.as_mut_slice();
    for (j, column) in r.as_slice().chunks_exact(N).enumerate().rev() {
        x[j] /= column[j];
        let x_j = x[j];
        for (x_i, r_ij) in x[..j].iter_mut().zip(&column[..j]) {
            *x_i -= r_ij * x_j;
        }
    }
    Ok(())
}

/// The covariance `P = R^-1 R^-T` of a square-root information matrix `r` (upper
/// triangular; the strictly lower triangle is not read), written into `p`, which must be
/// `n x n` and is entirely overwritten. `r` is not modified. The square roots of the diagonal
/// of `P` are the 1-sigma values of the state.
pub fn covariance_from_sqrt_info<N, SR, SP>(
    r: &Matrix<f64, N, N, SR>,
    p: &mut Matrix<f64, N, N, SP>,
) -> Result<(), LinalgError>
where
    N: Dim,
    SR: Storage<f64, N, N>,
    SP: StorageMut<f64, N, N>,
{
    let n = check_square("r", r)?;
    if p.shape() != (n, n) {
        return Err(LinalgError::Shape(format!(
            "the covariance buffer has shape ({}, {}); expected ({n}, {n}) like r",
            p.nrows(),
            p.ncols()
        )));
    }
    check_diagonal(r)?;
    // U = R^-1 into the upper triangle of p, one column at a time.
    p.fill(0.0);
    for j in 0..n {
        p[(j, j)] = 1.0 / r[(j, j)];
        for i in (0..j).rev() {
            let mut sum = 0.0;
            for k in i + 1..=j {
                sum += r[(i, k)] * p[(k, j)];
            }
            p[(i, j)] = -sum / r[(i, i)];
        }
    }
    // P = U U^T in place: entry (i, j), j >= i, needs U[i, k] and U[j, k] for k >= j only,
    // which rows i.. and columns j.. still hold when taken in this order.
    for i in 0..n {
        for j in i..n {
            let mut sum = 0.0;
            for k in j..n {
                sum += p[(i, k)] * p[(j, k)];
            }
            p[(i, j)] = sum;
            p[(j, i)] = sum;
        }
    }
    Ok(())
}

fn check_square<N: Dim, S: Storage<f64, N, N>>(
    name: &str,
    m: &Matrix<f64, N, N, S>,
) -> Result<usize, LinalgError> {
    let (rows, cols) = m.shape();
    if rows == cols {
        Ok(rows)
    } else {
        Err(LinalgError::Shape(format!(
            "{name} has shape ({rows}, {cols}); expected a square (n, n) matrix"
        )))
    }
}

fn check_diagonal<N: Dim, S: Storage<f64, N, N>>(
    r: &Matrix<f64, N, N, S>,
) -> Result<(), LinalgError> {
    match (0..r.nrows()).find(|&i| r[(i, i)] == 0.0 || !r[(i, i)].is_finite()) {
        Some(index) => Err(LinalgError::Singular { index }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Matrix1x2, Matrix2, Vector1, Vector2};

    /// Uniform numbers in [-0.5, 0.5) from a fixed seed (the tests' inputs).
    fn uniform(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    fn bits(values: &[f64]) -> Vec<u64> {
        values.iter().map(|v| v.to_bits()).collect()
    }

    /// The AVX2 build of the row-major triangularization gives the portable one's numbers bit
    /// for bit, on arrays of the time update's and the reset's shapes with zero runs in the
    /// columns (the skipped rows).
    #[test]
    fn the_avx2_row_major_triangularization_is_the_portable_one_bit_for_bit() {
        if !has_avx2() {
            // Only one build exists on this CPU: there is nothing to compare.
            eprintln!("no AVX2 on this CPU: the AVX2 build is not compared");
            return;
        }
        let mut seed = 5u64;
        for (m, n_cols, n_state) in [(25usize, 40usize, 25), (19, 34, 19), (3, 31, 3), (7, 12, 5)] {
            let stride = n_cols.next_multiple_of(ROW_BLOCK);
            let mut a = vec![0.0; m * stride];
            for (i, row) in a.chunks_exact_mut(stride).enumerate() {
                for (j, v) in row[..n_cols].iter_mut().enumerate() {
                    // Zeros left of a row's start and in every third entry.
                    if j + 2 >= i && (i * 7 + j) % 3 != 0 {
                        *v = uniform(&mut seed);
                    }
                }
            }
            let mut portable = a.clone();
            let mut tail = vec![(0, 0.0); m];
            triangularize_row_major_with(
                Simd::PORTABLE,
                &mut portable,
                m,
                stride,
                n_state,
                &mut tail,
            )
            .unwrap();
            triangularize_row_major_with(Simd::detect(), &mut a, m, stride, n_state, &mut tail)
                .unwrap();
            assert_eq!(bits(&a), bits(&portable), "({m}, {n_cols})");
        }
    }

    #[test]
    fn reflector_fixes_sign_of_a_lone_negative_pivot() {
        let mut a = DMatrix::from_row_slice(2, 3, &[-2.0, 1.0, 3.0, 0.0, 4.0, 5.0]);
        triangularize(&mut a, 2).unwrap();
        assert_eq!(
            a.row(0).iter().copied().collect::<Vec<_>>(),
            [2.0, -1.0, -3.0]
        );
        assert_eq!(
            a.row(1).iter().copied().collect::<Vec<_>>(),
            [0.0, 4.0, 5.0]
        );
    }

    #[test]
    fn works_on_fixed_size_views() {
        let mut r = Matrix2::new(2.0, 1.0, 0.0, 3.0);
        let mut z = Vector2::new(1.0, -1.0);
        let mut h = Matrix1x2::new(0.5, -0.25);
        let mut y = Vector1::new(0.75);
        let rss = srif_measurement_update(&mut r, &mut z, &mut h, &mut y).unwrap();
        assert!((rss - y[0] * y[0]).abs() < 1e-15);
        assert!(r[(0, 0)] > 0.0 && r[(1, 1)] > 0.0 && r[(1, 0)] == 0.0);
    }

    #[test]
    fn singular_diagonal_is_reported() {
        let r = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.0, 0.0]);
        let mut x = DVector::from_vec(vec![1.0, 1.0]);
        assert_eq!(
            solve_upper_triangular_in_place(&r, &mut x),
            Err(LinalgError::Singular { index: 1 })
        );
        assert_eq!(x.as_slice(), [1.0, 1.0], "x must be untouched on error");
    }
}
