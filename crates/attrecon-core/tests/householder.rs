//! Householder triangularization and the SRIF measurement update on seeded random arrays.

mod common;

use attrecon_core::householder::{
    covariance_from_sqrt_info, solve_upper_triangular_fixed, solve_upper_triangular_in_place,
    srif_measurement_update, srif_measurement_update_fixed, triangularize, triangularize_row_major,
    ROW_BLOCK,
};
use attrecon_core::nalgebra::{DMatrix, DVector, SMatrix, SVector};
use attrecon_core::LinalgError;
use common::SplitMix64;

/// Orthogonal transformations of arrays of a few dozen O(1) entries: errors of order
/// n * eps relative to the size of the quantities compared.
const REL_TOL: f64 = 1e-12;

/// (n states, p measurement rows): scalar, the paper's 22 error states with 1-3 rows, a big batch.
const SIZES: [(usize, usize); 6] = [(1, 1), (6, 1), (22, 1), (22, 3), (22, 40), (5, 0)];

fn rel_err(actual: &DMatrix<f64>, expected: &DMatrix<f64>) -> f64 {
    (actual - expected).norm() / expected.norm().max(f64::MIN_POSITIVE)
}

fn assert_upper_with_nonnegative_diagonal(r: &DMatrix<f64>) {
    for j in 0..r.ncols() {
        for i in j + 1..r.nrows() {
            assert_eq!(r[(i, j)], 0.0, "entry ({i}, {j}) below the diagonal");
        }
        if j < r.nrows() {
            assert!(r[(j, j)] >= 0.0, "negative diagonal at {j}");
        }
    }
}

struct Problem {
    r: DMatrix<f64>,
    z: DVector<f64>,
    h: DMatrix<f64>,
    y: DVector<f64>,
}

fn random_problem(rng: &mut SplitMix64, n: usize, p: usize) -> Problem {
    Problem {
        r: rng.sqrt_info(n),
        z: DVector::from_fn(n, |_, _| rng.normal()),
        h: rng.matrix(p, n),
        y: DVector::from_fn(p, |_, _| rng.normal()),
    }
}

#[test]
fn measurement_update_preserves_information_and_sum_of_squares() {
    let mut rng = SplitMix64::new(21);
    for (n, p) in SIZES {
        for _ in 0..20 {
            let before = random_problem(&mut rng, n, p);
            let (mut r, mut z, mut h, mut e) = (
                before.r.clone(),
                before.z.clone(),
                before.h.clone(),
                before.y.clone(),
            );
            let rss = srif_measurement_update(&mut r, &mut z, &mut h, &mut e).unwrap();
            assert_upper_with_nonnegative_diagonal(&r);
            assert!(h.iter().all(|x| *x == 0.0), "h must be left as zeros");

            let info = before.r.transpose() * &before.r + before.h.transpose() * &before.h;
            assert!(rel_err(&(r.transpose() * &r), &info) < REL_TOL);

            let info_vector = before.r.transpose() * &before.z + before.h.transpose() * &before.y;
            let info_vector_new = r.transpose() * &z;
            assert!(
                (info_vector_new - &info_vector).norm() <= REL_TOL * info_vector.norm().max(1.0)
            );

            let total_before = before.z.norm_squared() + before.y.norm_squared();
            let total_after = z.norm_squared() + e.norm_squared();
            assert!((total_after - total_before).abs() <= REL_TOL * total_before.max(1.0));
            assert!((rss - e.norm_squared()).abs() <= REL_TOL * rss.max(f64::MIN_POSITIVE));
        }
    }
}

#[test]
fn structured_update_agrees_with_general_triangularization() {
    let mut rng = SplitMix64::new(22);
    for (n, p) in SIZES {
        let prob = random_problem(&mut rng, n, p);
        // Stack [R z; H y] and reduce its n state columns the general way.
        let mut stacked = DMatrix::zeros(n + p, n + 1);
        stacked.view_mut((0, 0), (n, n)).copy_from(&prob.r);
        stacked.view_mut((0, n), (n, 1)).copy_from(&prob.z);
        stacked.view_mut((n, 0), (p, n)).copy_from(&prob.h);
        stacked.view_mut((n, n), (p, 1)).copy_from(&prob.y);
        triangularize(&mut stacked, n).unwrap();

        let Problem {
            mut r,
            mut z,
            mut h,
            y: mut e,
        } = prob;
        srif_measurement_update(&mut r, &mut z, &mut h, &mut e).unwrap();

        let general_r = stacked.view((0, 0), (n, n)).into_owned();
        let general_z = stacked.view((0, n), (n, 1)).into_owned();
        let general_e = stacked.view((n, n), (p, 1)).into_owned();
        assert!(
            rel_err(&r, &general_r) < REL_TOL,
            "R' differs at n={n}, p={p}"
        );
        let z_mat = DMatrix::from_column_slice(n, 1, z.as_slice());
        assert!(rel_err(&z_mat, &general_z) < REL_TOL);
        let e_mat = DMatrix::from_column_slice(p, 1, e.as_slice());
        if p > 0 {
            assert!(rel_err(&e_mat, &general_e) < REL_TOL);
        }
        assert!(stacked.view((n, 0), (p, n)).iter().all(|x| *x == 0.0));
    }
}

#[test]
fn general_triangularization_agrees_with_qr() {
    let mut rng = SplitMix64::new(23);
    for (m, n_cols) in [(40, 12), (13, 13), (7, 1), (100, 23)] {
        let a = rng.matrix(m, n_cols);
        let mut reduced = a.clone();
        triangularize(&mut reduced, n_cols).unwrap();
        assert_upper_with_nonnegative_diagonal(&reduced);
        let r = reduced.rows(0, n_cols).into_owned();
        assert!(rel_err(&(r.transpose() * &r), &(a.transpose() * &a)) < REL_TOL);

        // nalgebra's QR fixes the factor up to the sign of each row.
        let mut r_qr = a.clone().qr().r();
        for i in 0..n_cols {
            if r_qr[(i, i)] < 0.0 {
                r_qr.row_mut(i).neg_mut();
            }
        }
        assert!(
            rel_err(&r, &r_qr) < REL_TOL,
            "R differs from QR at ({m}, {n_cols})"
        );
    }
}

#[test]
fn partial_triangularization_keeps_the_gram_matrix() {
    let mut rng = SplitMix64::new(24);
    // Time-update shape: 3 process-noise + 6 state columns reduced, one right-hand side.
    for (m, n_state, n_cols) in [(15, 9, 10), (4, 6, 8), (9, 0, 3)] {
        let a = rng.matrix(m, n_cols);
        let mut reduced = a.clone();
        triangularize(&mut reduced, n_state).unwrap();
        assert!(
            rel_err(&(reduced.transpose() * &reduced), &(a.transpose() * &a)) < REL_TOL,
            "Gram matrix changed at ({m}, {n_state}, {n_cols})"
        );
        for j in 0..n_state.min(m) {
            assert!(reduced[(j, j)] >= 0.0);
            for i in j + 1..m {
                assert_eq!(reduced[(i, j)], 0.0);
            }
        }
    }
}

#[test]
fn row_major_triangularization_is_the_column_major_one_bit_for_bit() {
    let mut rng = SplitMix64::new(25);
    // Time-update shapes (noise rows on top, state rows below) and the reset's three rows;
    // entries are zeroed at random (whole rows of a column, scattered zeros, negative pivots)
    // so that the row skipping and the short reflections are exercised.
    for (m, n_state, n_cols) in [(25, 25, 40), (3, 3, 30), (3, 3, 5), (12, 9, 17), (6, 8, 9)] {
        for trial in 0..20 {
            let mut a = rng.matrix(m, n_cols);
            for v in a.iter_mut() {
                if rng.uniform() < 0.3 {
                    *v = 0.0;
                }
            }
            if trial % 2 == 0 {
                for j in 0..n_cols.min(m) {
                    let first_zero = j + 1 + (rng.uniform() * (m - j) as f64) as usize;
                    for i in first_zero.min(m)..m {
                        a[(i, j)] = 0.0;
                    }
                }
            }
            let stride = n_cols.next_multiple_of(ROW_BLOCK);
            let mut rows = vec![0.0; m * stride];
            for i in 0..m {
                for j in 0..n_cols {
                    rows[i * stride + j] = a[(i, j)];
                }
            }
            triangularize(&mut a, n_state).unwrap();
            let mut tail = vec![(0, 0.0); m];
            triangularize_row_major(&mut rows, m, stride, n_state, &mut tail).unwrap();
            for i in 0..m {
                for j in 0..stride {
                    let expected = if j < n_cols { a[(i, j)] } else { 0.0 };
                    assert_eq!(
                        rows[i * stride + j].to_bits(),
                        expected.to_bits(),
                        "entry ({i}, {j}) of the ({m}, {n_cols}) array, trial {trial}"
                    );
                }
            }
        }
    }
    let mut rows = vec![0.0; 2 * 12];
    let err = triangularize_row_major(&mut rows, 2, 12, 2, &mut [(0, 0.0); 2]).unwrap_err();
    assert!(matches!(err, LinalgError::Shape(_)), "{err}");
}

/// [`srif_measurement_update_fixed`] against the generic update, bit for bit, with `P` rows:
/// random triangular R (some negative or zero pivots) and rows with zero columns; then
/// [`solve_upper_triangular_fixed`] against the generic solve on the result.
fn check_fixed_measurement_update<const P: usize>(rng: &mut SplitMix64) {
    const N: usize = 33;
    for trial in 0..20 {
        let mut r = SMatrix::<f64, N, N>::from_fn(|i, j| {
            if i <= j {
                rng.normal() * if i == j { 3.0 } else { 1.0 }
            } else {
                f64::NAN // never read
            }
        });
        if trial % 4 == 0 {
            r[(5, 5)] = 0.0;
        }
        let z = SVector::<f64, N>::from_fn(|_, _| rng.normal());
        let mut h = SMatrix::<f64, P, N>::from_fn(|_, _| rng.normal());
        for j in 0..N {
            if rng.uniform() < 0.2 {
                h.column_mut(j).fill(0.0);
            }
        }
        let y = SVector::<f64, P>::from_fn(|_, _| rng.normal());
        let (mut r_ref, mut z_ref, mut h_ref, mut y_ref) = (r, z, h, y);
        let rss_ref =
            srif_measurement_update(&mut r_ref, &mut z_ref, &mut h_ref, &mut y_ref).unwrap();
        let (mut r_new, mut z_new, mut h_new, mut y_new) = (r, z, h, y);
        let rss = srif_measurement_update_fixed(&mut r_new, &mut z_new, &mut h_new, &mut y_new);
        let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(r_new.as_slice()),
            bits(r_ref.as_slice()),
            "R', P = {P}"
        );
        assert_eq!(
            bits(z_new.as_slice()),
            bits(z_ref.as_slice()),
            "z', P = {P}"
        );
        assert_eq!(bits(y_new.as_slice()), bits(y_ref.as_slice()), "e, P = {P}");
        assert_eq!(h_new, SMatrix::<f64, P, N>::zeros());
        assert!(
            (rss - rss_ref).abs() <= 1e-15 * rss_ref,
            "{rss} vs {rss_ref}"
        );
        // And the back substitution on the updated factor.
        let (mut x_ref, mut x_new) = (z_ref, z_ref);
        let solved_ref = solve_upper_triangular_in_place(&r_ref, &mut x_ref);
        let solved = solve_upper_triangular_fixed(&r_ref, &mut x_new);
        assert_eq!(solved, solved_ref);
        assert_eq!(
            bits(x_new.as_slice()),
            bits(x_ref.as_slice()),
            "R'⁻¹ z', P = {P}"
        );
    }
}

#[test]
fn fixed_measurement_update_and_solve_are_the_generic_ones_bit_for_bit() {
    let mut rng = SplitMix64::new(26);
    check_fixed_measurement_update::<1>(&mut rng);
    check_fixed_measurement_update::<2>(&mut rng);
    check_fixed_measurement_update::<3>(&mut rng);
}

#[test]
fn triangularize_rejects_too_many_state_columns() {
    let mut a = DMatrix::<f64>::zeros(4, 3);
    let err = triangularize(&mut a, 4).unwrap_err();
    assert!(matches!(err, LinalgError::Shape(_)));
    assert!(err.to_string().contains("(4, 3)"), "{err}");
}

#[test]
fn measurement_update_rejects_mismatched_shapes() {
    let mut r = DMatrix::<f64>::identity(3, 3);
    let mut z = DVector::<f64>::zeros(3);
    let mut h = DMatrix::<f64>::zeros(2, 4);
    let mut y = DVector::<f64>::zeros(2);
    let err = srif_measurement_update(&mut r, &mut z, &mut h, &mut y).unwrap_err();
    assert!(
        err.to_string()
            .contains("h has shape (2, 4); expected (2, 3)"),
        "{err}"
    );
    assert_eq!(r, DMatrix::identity(3, 3), "nothing is touched on error");

    let mut h = DMatrix::<f64>::zeros(2, 3);
    let mut y = DVector::<f64>::zeros(1);
    let err = srif_measurement_update(&mut r, &mut z, &mut h, &mut y).unwrap_err();
    assert!(
        err.to_string().contains("y has length 1; expected 2"),
        "{err}"
    );

    let mut r_wide = DMatrix::<f64>::zeros(3, 4);
    let mut y = DVector::<f64>::zeros(2);
    let err = srif_measurement_update(&mut r_wide, &mut z, &mut h, &mut y).unwrap_err();
    assert!(err.to_string().contains("r has shape (3, 4)"), "{err}");
}

#[test]
fn sequential_updates_reproduce_batch_least_squares() {
    let mut rng = SplitMix64::new(25);
    let n = 22;
    // No a-priori information at all: R starts as zeros and the data alone fill it.
    let mut r = DMatrix::zeros(n, n);
    let mut z = DVector::zeros(n);
    let x_true = DVector::from_fn(n, |_, _| rng.normal());
    let mut rss_total = 0.0;
    let (mut h_rows, mut y_all) = (Vec::new(), Vec::new());
    for batch in 0..30 {
        let p = 1 + batch % 3;
        let h = rng.matrix(p, n);
        let y = &h * &x_true + DVector::from_fn(p, |_, _| rng.normal());
        h_rows.extend(h.row_iter().map(|row| row.into_owned()));
        y_all.extend(y.iter().copied());
        let (mut h_work, mut e) = (h.clone(), y.clone());
        rss_total += srif_measurement_update(&mut r, &mut z, &mut h_work, &mut e).unwrap();
    }
    let h_all = DMatrix::from_rows(&h_rows);
    let y_all = DVector::from_vec(y_all);
    let mut x_hat = z.clone();
    solve_upper_triangular_in_place(&r, &mut x_hat).unwrap();

    // Batch solution by nalgebra's own QR of the full data.
    let qr = h_all.clone().qr();
    let qty = qr.q().transpose() * &y_all;
    let x_batch = qr.r().solve_upper_triangular(&qty).unwrap();
    assert!((&x_hat - &x_batch).norm() <= 1e-10 * x_batch.norm());

    // Sum of squares is invariant and z starts at zero, so |y|^2 = |z'|^2 + sum |e|^2; the
    // fitted part |z'|^2 = |R x_hat|^2 is what the batch fit explains, so sum |e|^2 is the
    // batch RSS.
    let batch_rss = (&h_all * &x_batch - &y_all).norm_squared();
    assert!((rss_total - batch_rss).abs() <= 1e-10 * batch_rss);
}

#[test]
fn solve_and_covariance() {
    let mut rng = SplitMix64::new(26);
    for n in [1, 3, 22] {
        let r = rng.sqrt_info(n);
        let x_true = DVector::from_fn(n, |_, _| rng.normal());
        let mut x = &r * &x_true;
        solve_upper_triangular_in_place(&r, &mut x).unwrap();
        assert!((&x - &x_true).norm() <= REL_TOL * x_true.norm() * (n as f64));

        let mut p = DMatrix::from_element(n, n, f64::NAN);
        covariance_from_sqrt_info(&r, &mut p).unwrap();
        assert_eq!(p, p.transpose(), "covariance must be exactly symmetric");
        let identity = DMatrix::<f64>::identity(n, n);
        assert!(rel_err(&(&p * r.transpose() * &r), &identity) < 1e-10);
        let r_inv = r.clone().try_inverse().unwrap();
        assert!(rel_err(&p, &(&r_inv * r_inv.transpose())) < REL_TOL);
    }
    let singular = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
    let mut p = DMatrix::zeros(2, 2);
    assert_eq!(
        covariance_from_sqrt_info(&singular, &mut p),
        Err(LinalgError::Singular { index: 1 })
    );
}
