//! The SRIF updates as implemented against a covariance-form Kalman filter written here, on
//! linear test problems (a general Φ and G, and the filter's block structure with the noise
//! entering at the start of the step, also with the field-model error's decaying block); the
//! time update and the innovation against straightforward versions of themselves, bit for
//! bit; the innovation statistic against its covariance formula; the chi-square survival
//! function against numerical integration of the density; the fold-and-reset against its
//! definition; 1-sigma values against the full covariance.

mod common;

use attrecon_core::estimator::srif::{
    chi_square_quantile, chi_square_survival, fold_and_reset, innovation, sigmas_from_sqrt_info,
    sqrt_info_from_upper_triangle, srif_time_update, srif_time_update_general,
    srif_time_update_with_decay, upper_triangle_columns, TimeUpdateWork, UPPER_TRIANGLE_LEN,
};
use attrecon_core::estimator::state::*;
use attrecon_core::householder::{
    covariance_from_sqrt_info, solve_upper_triangular_in_place, srif_measurement_update,
    triangularize,
};
use attrecon_core::nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector3};
use common::SplitMix64;

/// SRIF and covariance Kalman filter agree on the state to this (relative to its norm): both
/// are exact in exact arithmetic, the difference is rounding over tens of updates.
const STATE_REL_TOL: f64 = 1e-10;
/// And on the covariance (relative to its largest element).
const COVARIANCE_REL_TOL: f64 = 1e-8;
/// The reset's information against the derivative of the fold's error map: the reset is
/// first order in the correction, and the rotation blocks' next term is of order
/// `|θ̂|² / 12`, 3e-5 for the test's corrections of 0.01 rad per axis (5.6e-5 measured; a
/// rate block left unturned misses by 3.3e-3).
const RESET_FIRST_ORDER_REL_TOL: f64 = 2e-4;

/// Symmetric positive definite, well conditioned.
fn spd(rng: &mut SplitMix64, n: usize) -> DMatrix<f64> {
    let a = rng.matrix(n, n);
    &a * a.transpose() + DMatrix::identity(n, n) * (n as f64)
}

/// Upper-triangular R with RᵀR = P^-1.
fn sqrt_info_of(p: &DMatrix<f64>) -> DMatrix<f64> {
    let info = p.clone().try_inverse().unwrap();
    // Cholesky gives L Lᵀ = info; R = Lᵀ is upper triangular with RᵀR = info.
    info.cholesky().unwrap().l().transpose()
}

fn covariance(r: &DMatrix<f64>) -> DMatrix<f64> {
    let n = r.nrows();
    let mut p = DMatrix::zeros(n, n);
    covariance_from_sqrt_info(r, &mut p).unwrap();
    p
}

fn solve(r: &DMatrix<f64>, z: &DVector<f64>) -> DVector<f64> {
    let mut x = z.clone();
    solve_upper_triangular_in_place(r, &mut x).unwrap();
    x
}

struct Comparison {
    state: f64,
    covariance: f64,
}

/// `steps` time and measurement updates of a linear system by both filters; `time_update`
/// does the SRIF time update given (R, z, Φ, G, R_w).
fn compare_with_kalman<F>(
    rng: &mut SplitMix64,
    n: usize,
    steps: usize,
    phi_of: &dyn Fn(&mut SplitMix64) -> DMatrix<f64>,
    g_of: &dyn Fn(&DMatrix<f64>) -> DMatrix<f64>,
    mut time_update: F,
) -> Comparison
where
    F: FnMut(&mut DMatrix<f64>, &mut DVector<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
{
    let p0 = spd(rng, n);
    let m0 = DVector::from_fn(n, |_, _| rng.normal());
    let mut r = sqrt_info_of(&p0);
    let mut z = &r * &m0;
    let (mut x_kf, mut p_kf) = (m0.clone(), p0.clone());
    let mut x_true = &m0 + DVector::from_fn(n, |_, _| rng.normal());
    let mut worst = Comparison {
        state: 0.0,
        covariance: 0.0,
    };
    for _ in 0..steps {
        let phi = phi_of(rng);
        let g = g_of(&phi);
        let nw = g.ncols();
        let q_diag = DVector::from_fn(nw, |_, _| 0.01 + rng.uniform() * 0.2);
        let q = DMatrix::from_diagonal(&q_diag);
        let r_w = DMatrix::from_diagonal(&q_diag.map(|v| 1.0 / v.sqrt()));
        let w = DVector::from_fn(nw, |i, _| rng.normal() * q_diag[i].sqrt());
        x_true = &phi * &x_true + &g * w;

        time_update(&mut r, &mut z, &phi, &g, &r_w);
        x_kf = &phi * &x_kf;
        p_kf = &phi * &p_kf * phi.transpose() + &g * &q * g.transpose();

        let p = 2;
        let h = rng.matrix(p, n);
        let sigma = 0.3 + rng.uniform();
        let y = &h * &x_true + DVector::from_fn(p, |_, _| rng.normal() * sigma);
        let mut h_w = &h / sigma;
        let mut y_w = &y / sigma;
        srif_measurement_update(&mut r, &mut z, &mut h_w, &mut y_w).unwrap();
        let s = &h * &p_kf * h.transpose() + DMatrix::identity(p, p) * (sigma * sigma);
        let k = &p_kf * h.transpose() * s.try_inverse().unwrap();
        x_kf = &x_kf + &k * (&y - &h * &x_kf);
        p_kf = (DMatrix::identity(n, n) - &k * &h) * &p_kf;
        p_kf = (&p_kf + p_kf.transpose()) * 0.5;

        let x_srif = solve(&r, &z);
        let p_srif = covariance(&r);
        worst.state = worst.state.max((&x_srif - &x_kf).norm() / x_kf.norm());
        worst.covariance = worst.covariance.max((&p_srif - &p_kf).amax() / p_kf.amax());
    }
    worst
}

#[test]
fn general_time_update_agrees_with_a_covariance_kalman_filter() {
    let mut rng = SplitMix64::new(101);
    let n = 7;
    let mut work = TimeUpdateWork::new();
    let worst = compare_with_kalman(
        &mut rng,
        n,
        40,
        &|rng| DMatrix::identity(n, n) + rng.matrix(n, n) * 0.1,
        &|_| DMatrix::from_fn(n, 3, |i, j| ((i * 3 + j) as f64 * 0.37).sin()),
        |r, z, phi, g, r_w| {
            let z_w = DVector::zeros(r_w.nrows());
            srif_time_update_general(r, z, phi, g, r_w, &z_w, &mut work).unwrap();
            // Starred rows: [R_w* R_wx* z_w*] with R_w* upper triangular.
            let starred = work.starred();
            assert_eq!(starred.shape(), (3, 3 + n + 1));
            assert_eq!(starred[(1, 0)], 0.0);
        },
    );
    println!(
        "general Φ, G: SRIF vs KF state {:.2e}, covariance {:.2e}",
        worst.state, worst.covariance
    );
    assert!(worst.state < STATE_REL_TOL, "{:e}", worst.state);
    assert!(
        worst.covariance < COVARIANCE_REL_TOL,
        "{:e}",
        worst.covariance
    );
}

#[test]
fn time_update_with_a_decaying_block_agrees_with_a_covariance_kalman_filter() {
    // The field-model error's layout: n = 12, a 5-state dynamic block, a 3-state block
    // decaying by a random factor per step, then constants; noise on dynamic state 2 and on
    // the whole decaying block (as the filter does), then again with no noise on it.
    for noisy in [vec![2, 5, 6, 7], vec![2, 4]] {
        let mut rng = SplitMix64::new(104);
        let (n, d, t) = (12, 5, 3);
        let mut e = DMatrix::zeros(n, noisy.len());
        for (col, &i) in noisy.iter().enumerate() {
            e[(i, col)] = 1.0;
        }
        let e_for_g = e.clone();
        let mut work = TimeUpdateWork::new();
        let worst = compare_with_kalman(
            &mut rng,
            n,
            40,
            &|rng| {
                let mut phi = DMatrix::identity(n, n);
                let block = DMatrix::identity(d, d) + rng.matrix(d, d) * 0.2;
                phi.view_mut((0, 0), (d, d)).copy_from(&block);
                let decay = 0.5 + 0.5 * rng.uniform();
                for i in d..d + t {
                    phi[(i, i)] = decay;
                }
                phi
            },
            &|phi| phi * &e_for_g,
            |r, z, phi, _g, r_w| {
                let phi_dyn_inv = phi.view((0, 0), (d, d)).into_owned().try_inverse().unwrap();
                let decay: Vec<f64> = (d..d + t).map(|i| 1.0 / phi[(i, i)]).collect();
                let z_w = DVector::zeros(r_w.nrows());
                srif_time_update_with_decay(r, z, &phi_dyn_inv, &decay, &e, r_w, &z_w, &mut work)
                    .unwrap();
            },
        );
        println!(
            "structured Φ with a decaying block, noise on {noisy:?}: SRIF vs KF state {:.2e}, \
             covariance {:.2e}",
            worst.state, worst.covariance
        );
        assert!(worst.state < STATE_REL_TOL, "{:e}", worst.state);
        assert!(
            worst.covariance < COVARIANCE_REL_TOL,
            "{:e}",
            worst.covariance
        );
    }
}

#[test]
fn structured_time_update_agrees_with_a_covariance_kalman_filter() {
    // n = 12, a 5-state dynamic block, the rest constant; noise on dynamic states 2 and 4 and
    // on constant state 9, entering at the start of the step (G = Φ E), as the filter does.
    let mut rng = SplitMix64::new(102);
    let (n, d) = (12, 5);
    let noisy = [2, 4, 9];
    let mut e = DMatrix::zeros(n, noisy.len());
    for (col, &i) in noisy.iter().enumerate() {
        e[(i, col)] = 1.0;
    }
    let e_for_g = e.clone();
    let mut work = TimeUpdateWork::new();
    let worst = compare_with_kalman(
        &mut rng,
        n,
        40,
        &|rng| {
            let mut phi = DMatrix::identity(n, n);
            let block = DMatrix::identity(d, d) + rng.matrix(d, d) * 0.2;
            phi.view_mut((0, 0), (d, d)).copy_from(&block);
            phi
        },
        &|phi| phi * &e_for_g,
        |r, z, phi, _g, r_w| {
            let phi_dyn_inv = phi.view((0, 0), (d, d)).into_owned().try_inverse().unwrap();
            let z_w = DVector::zeros(r_w.nrows());
            srif_time_update(r, z, &phi_dyn_inv, &e, r_w, &z_w, &mut work).unwrap();
        },
    );
    println!(
        "structured Φ, G = Φ E: SRIF vs KF state {:.2e}, covariance {:.2e}",
        worst.state, worst.covariance
    );
    assert!(worst.state < STATE_REL_TOL, "{:e}", worst.state);
    assert!(
        worst.covariance < COVARIANCE_REL_TOL,
        "{:e}",
        worst.covariance
    );
}

/// `W = H R^-1` as first written: row by row, each entry a dot product along the row.
fn reference_whitened_rows<const P: usize>(
    r: &SqrtInfo,
    h: &SMatrix<f64, P, ERROR_LEN>,
) -> SMatrix<f64, P, ERROR_LEN> {
    let mut w = SMatrix::<f64, P, ERROR_LEN>::zeros();
    for row in 0..P {
        for j in 0..ERROR_LEN {
            let mut sum = h[(row, j)];
            for k in 0..j {
                sum -= w[(row, k)] * r[(k, j)];
            }
            w[(row, j)] = sum / r[(j, j)];
        }
    }
    w
}

/// The innovation from [`reference_whitened_rows`], as `innovation` forms it.
fn check_innovation_bits<const P: usize>(rng: &mut SplitMix64) {
    for _ in 0..10 {
        let r_dyn = rng.sqrt_info(ERROR_LEN);
        // The strictly lower triangle is never read.
        let r = SqrtInfo::from_fn(|i, j| if i > j { f64::NAN } else { r_dyn[(i, j)] });
        let z = ErrorVector::from_fn(|_, _| rng.normal());
        let h = SMatrix::<f64, P, ERROR_LEN>::from_fn(|_, _| rng.normal());
        let y = SVector::<f64, P>::from_fn(|_, _| rng.normal() * 3.0);
        let inn = innovation(&r, &z, &h, &y).unwrap();
        let w = reference_whitened_rows(&r, &h);
        let residual = y - w * z;
        let s = SMatrix::<f64, P, P>::identity() + w * w.transpose();
        let chi_square = residual.dot(&s.cholesky().unwrap().solve(&residual));
        assert_eq!(inn.residual, residual, "P = {P}");
        assert_eq!(inn.variance, s.diagonal(), "P = {P}");
        assert_eq!(inn.chi_square, chi_square, "P = {P}");
    }
}

#[test]
fn innovation_is_the_row_by_row_substitution_bit_for_bit() {
    let mut rng = SplitMix64::new(107);
    check_innovation_bits::<1>(&mut rng);
    check_innovation_bits::<2>(&mut rng);
    check_innovation_bits::<3>(&mut rng);
}

/// The time update as first written: the column-major array `[R_w 0 z_w; -R Φ⁻¹ G, R Φ⁻¹, z]`
/// of the active rows, entry by entry, reduced by `householder::triangularize`. Returns
/// `(R', z', starred rows)`.
fn reference_time_update(
    r: &DMatrix<f64>,
    z: &DVector<f64>,
    phi_dyn_inv: &DMatrix<f64>,
    decay: &[f64],
    phi_inv_g: &DMatrix<f64>,
    r_w: &DMatrix<f64>,
) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>) {
    let (n, d, nw) = (r.nrows(), phi_dyn_inv.nrows(), r_w.nrows());
    let decay_end = d + decay.len();
    let last_noisy_row = (0..n)
        .rev()
        .find(|&i| (0..nw).any(|j| phi_inv_g[(i, j)] != 0.0))
        .map_or(0, |i| i + 1);
    let active = decay_end.max(last_noisy_row);
    let mut a = DMatrix::zeros(nw + active, nw + n + 1);
    for i in 0..nw {
        for j in i..nw {
            a[(i, j)] = r_w[(i, j)];
        }
    }
    for i in 0..active {
        let row = nw + i;
        for j in 0..nw {
            for k in i..n {
                if phi_inv_g[(k, j)] != 0.0 {
                    a[(row, j)] -= r[(i, k)] * phi_inv_g[(k, j)];
                }
            }
        }
        for j in 0..d {
            let mut sum = 0.0;
            for k in i..d {
                sum += r[(i, k)] * phi_dyn_inv[(k, j)];
            }
            a[(row, nw + j)] = sum;
        }
        for j in d.max(i)..n {
            let scale = if j < decay_end { decay[j - d] } else { 1.0 };
            a[(row, nw + j)] = r[(i, j)] * scale;
        }
        a[(row, nw + n)] = z[i];
    }
    triangularize(&mut a, nw + active).unwrap();
    let (mut r_new, mut z_new) = (r.clone(), z.clone());
    for i in 0..active {
        for j in 0..n {
            r_new[(i, j)] = if j >= i { a[(nw + i, nw + j)] } else { 0.0 };
        }
        z_new[i] = a[(nw + i, nw + n)];
    }
    (r_new, z_new, a.rows(0, nw).into_owned())
}

#[test]
fn time_update_is_the_column_major_reference_bit_for_bit() {
    // The filter's shape (33 states, a 16-state dynamic block whose Φ⁻¹ rows after the six
    // kinematic ones are the identity's, 3 decaying states after it, noise on δω and on the
    // decaying block, or on the torque alone, or none: then the decaying rows below the
    // reduction are scaled in place), general ones (dense Φ, G and R_w; a dynamic block that
    // is not a whole number of blocks) and one without a dynamic block. The last number: Φ_d⁻¹'s
    // rows from there on are the identity's.
    let mut rng = SplitMix64::new(106);
    let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let mut work = TimeUpdateWork::new();
    let dense = None;
    for (n, d, t, noisy, general) in [
        (33, 16, 3, Some(vec![0, 1, 2, 16, 17, 18]), 6),
        (33, 16, 3, Some(vec![0, 1, 2, 16, 17, 18]), 16),
        (33, 16, 3, Some(vec![6, 7, 8]), 6),
        (33, 16, 3, Some(vec![]), 6),
        (33, 16, 0, Some(vec![0, 1, 2, 6, 7, 8]), 16),
        (9, 9, 0, dense.clone(), 9),
        (13, 10, 0, dense.clone(), 3),
        (6, 0, 2, Some(vec![0, 3]), 0),
    ] {
        for _ in 0..10 {
            let r = rng.sqrt_info(n);
            let z = DVector::from_fn(n, |_, _| rng.normal());
            let mut phi_dyn_inv = DMatrix::identity(d, d) + rng.matrix(d, d) * 0.2;
            for k in general..d {
                phi_dyn_inv.row_mut(k).fill(0.0);
                phi_dyn_inv[(k, k)] = 1.0;
            }
            let decay: Vec<f64> = (0..t).map(|_| 1.0 + rng.uniform()).collect();
            let (phi_inv_g, r_w) = if let Some(noisy) = &noisy {
                let mut e = DMatrix::zeros(n, noisy.len());
                for (col, &i) in noisy.iter().enumerate() {
                    e[(i, col)] = 1.0 + rng.uniform();
                }
                let diagonal = DVector::from_fn(noisy.len(), |_, _| 1.0 + rng.uniform());
                (e, DMatrix::from_diagonal(&diagonal))
            } else {
                (rng.matrix(n, 4), rng.sqrt_info(4))
            };
            let z_w = DVector::zeros(r_w.nrows());
            let (r_ref, z_ref, starred_ref) =
                reference_time_update(&r, &z, &phi_dyn_inv, &decay, &phi_inv_g, &r_w);
            let (mut r_new, mut z_new) = (r.clone(), z.clone());
            srif_time_update_with_decay(
                &mut r_new,
                &mut z_new,
                &phi_dyn_inv,
                &decay,
                &phi_inv_g,
                &r_w,
                &z_w,
                &mut work,
            )
            .unwrap();
            assert_eq!(bits(&r_new), bits(&r_ref), "R' at n = {n}, d = {d}");
            assert_eq!(z_new.as_slice(), z_ref.as_slice(), "z' at n = {n}, d = {d}");
            assert_eq!(bits(&work.starred().into_owned()), bits(&starred_ref));
            for i in 0..work.noise_len() {
                let row: Vec<f64> = starred_ref.row(i).iter().copied().collect();
                assert_eq!(work.starred_row(i), row.as_slice());
            }
        }
    }
}

#[test]
fn innovation_statistic_matches_its_covariance_formula() {
    let mut rng = SplitMix64::new(103);
    for _ in 0..20 {
        let r_dyn = rng.sqrt_info(ERROR_LEN);
        let r = SqrtInfo::from_fn(|i, j| r_dyn[(i, j)]);
        let z = ErrorVector::from_fn(|_, _| rng.normal());
        let h = SMatrix::<f64, 2, ERROR_LEN>::from_fn(|_, _| rng.normal());
        let y = SVector::<f64, 2>::from_fn(|_, _| rng.normal() * 3.0);
        let inn = innovation(&r, &z, &h, &y).unwrap();
        let p = covariance(&r_dyn);
        let x_hat = solve(&r_dyn, &DVector::from_column_slice(z.as_slice()));
        let h_dyn = DMatrix::from_fn(2, ERROR_LEN, |i, j| h[(i, j)]);
        let d = DVector::from_column_slice(y.as_slice()) - &h_dyn * x_hat;
        let s = DMatrix::identity(2, 2) + &h_dyn * p * h_dyn.transpose();
        let chi = (d.transpose() * s.clone().try_inverse().unwrap() * &d)[0];
        assert!(
            (inn.chi_square - chi).abs() < 1e-10 * chi,
            "{} vs {chi}",
            inn.chi_square
        );
        for i in 0..2 {
            assert!((inn.residual[i] - d[i]).abs() < 1e-10 * d.amax());
            assert!((inn.variance[i] - s[(i, i)]).abs() < 1e-10 * s[(i, i)]);
        }
    }
}

/// `P(X > x)` by Simpson's rule on the density from x to x + 400 (the tail beyond is below
/// e^-200), in a variable that removes the square-root singularity of dof 1.
fn survival_by_quadrature(dof: usize, x: f64) -> f64 {
    let k = dof as f64;
    let log_norm = -(0.5 * k) * 2f64.ln() - ln_gamma_half_integer(dof);
    // x = t^2: the density times dx/dt = 2 t is smooth in t.
    let density_t = |t: f64| {
        let v = t * t;
        2.0 * t * ((0.5 * k - 1.0) * v.ln() - 0.5 * v + log_norm).exp()
    };
    let (a, b) = (x.sqrt(), (x + 400.0).sqrt());
    let n = 20_000;
    let h = (b - a) / n as f64;
    let mut sum = density_t(a) + density_t(b);
    for i in 1..n {
        sum += density_t(a + h * i as f64) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * h / 3.0
}

/// ln Γ(k/2) for integer k >= 1 by the recurrence from Γ(1/2) = √π and Γ(1) = 1.
fn ln_gamma_half_integer(k: usize) -> f64 {
    let mut value = if k % 2 == 1 {
        0.5 * std::f64::consts::PI.ln()
    } else {
        0.0
    };
    let mut a = if k % 2 == 1 { 0.5 } else { 1.0 };
    while a < 0.5 * k as f64 - 1e-9 {
        value += a.ln();
        a += 1.0;
    }
    value
}

#[test]
fn chi_square_survival_matches_quadrature_and_quantile_inverts_it() {
    for dof in 1..=4 {
        for &x in &[0.5, 2.0, 8.0, 18.0, 30.0, 50.0] {
            let closed = chi_square_survival(dof, x);
            let quadrature = survival_by_quadrature(dof, x);
            assert!(
                (closed - quadrature).abs() < 1e-9 * quadrature,
                "dof {dof}, x {x}: {closed:e} vs {quadrature:e}"
            );
        }
    }
    // Two degrees of freedom have the closed-form quantile -2 ln(1 - p).
    let p = 1.0 - 1e-6;
    let q2 = chi_square_quantile(2, p).unwrap();
    assert!((q2 + 2.0 * (1e-6f64).ln()).abs() < 1e-9 * q2);
    for dof in 1..=3 {
        let q = chi_square_quantile(dof, p).unwrap();
        let tail = chi_square_survival(dof, q);
        println!("chi-square quantile, dof {dof}, p = 1 - 1e-6: {q:.6}");
        assert!((tail / 1e-6 - 1.0).abs() < 1e-9, "{tail:e}");
    }
    assert!(chi_square_quantile(0, 0.5).is_none());
    assert!(chi_square_quantile(1, 1.0).is_none());
}

#[test]
fn fold_and_reset_moves_the_reference_and_applies_the_reset_jacobian() {
    let mut rng = SplitMix64::new(104);
    let r_dyn = rng.sqrt_info(ERROR_LEN);
    let r0 = SqrtInfo::from_fn(|i, j| r_dyn[(i, j)] * 100.0);
    let dx_wanted = ErrorVector::from_fn(|_, _| rng.normal() * 0.01);
    let mut z = r0 * dx_wanted;
    let mut r = r0;
    let x0 = ReferenceState::new(rng.unit_quaternion(), Vector3::new(0.0, 0.0, 0.1));
    let mut x = x0;
    let dx_hat = fold_and_reset(&mut x, &mut r, &mut z).unwrap();
    assert!((dx_hat - dx_wanted).amax() < 1e-12);
    assert_eq!(z, ErrorVector::zeros());
    assert!((x.minus(&x0) - dx_wanted).amax() < 1e-12);
    // RᵀR after = Mᵀ (RᵀR before) M, M = ∂δx⁻/∂δx⁺ the derivative of the error about the
    // old reference with respect to the error about the new one, by central differences of
    // δx⁻ = (x ⊕ δx⁺) ⊖ x0 (the rotation blocks' ½[θ̂ x], and the rate's turn with the
    // attitude correction).
    let step = 1e-6;
    let mut m = SqrtInfo::zeros();
    for k in 0..ERROR_LEN {
        let mut dx = ErrorVector::zeros();
        dx[k] = step;
        let ahead = x.plus(&dx).minus(&x0);
        let behind = x.plus(&(-dx)).minus(&x0);
        m.set_column(k, &((ahead - behind) / (2.0 * step)));
    }
    let expected = m.transpose() * r0.transpose() * r0 * m;
    let got = r.transpose() * r;
    println!(
        "fold_and_reset against the fold's derivative: {:.1e}",
        (got - expected).amax() / expected.amax()
    );
    assert!(
        (got - expected).amax() < RESET_FIRST_ORDER_REL_TOL * expected.amax(),
        "{:e}",
        (got - expected).amax() / expected.amax()
    );
    for i in 0..ERROR_LEN {
        assert!(r[(i, i)] > 0.0);
        for j in 0..i {
            assert_eq!(r[(i, j)], 0.0);
        }
    }
}

/// The blocked kernel against the full covariance on triangular matrices whose rows span many
/// orders of magnitude (as the filter's do), with NaN below the diagonal, which must not be read.
#[test]
fn sigmas_match_the_covariance_on_badly_scaled_matrices() {
    let mut rng = SplitMix64::new(106);
    for _ in 0..20 {
        let scale: Vec<f64> = (0..ERROR_LEN)
            .map(|_| 10f64.powf(rng.uniform() * 8.0 - 2.0))
            .collect();
        let r_dyn = DMatrix::from_fn(ERROR_LEN, ERROR_LEN, |i, j| {
            if i == j {
                scale[i] * (0.5 + rng.uniform())
            } else if i < j {
                scale[i] * rng.normal()
            } else {
                0.0
            }
        });
        let r = SqrtInfo::from_fn(|i, j| if i > j { f64::NAN } else { r_dyn[(i, j)] });
        let sigma = sigmas_from_sqrt_info(&r).unwrap();
        let p = covariance(&r_dyn);
        for i in 0..ERROR_LEN {
            let expected = p[(i, i)].sqrt();
            assert!(
                (sigma[i] - expected).abs() < 1e-12 * expected,
                "state {i}: {} against {expected}",
                sigma[i]
            );
        }
    }
}

#[test]
fn sigmas_are_the_root_diagonal_of_the_covariance() {
    let mut rng = SplitMix64::new(105);
    let r_dyn = rng.sqrt_info(ERROR_LEN);
    let r = SqrtInfo::from_fn(|i, j| r_dyn[(i, j)]);
    let sigma = sigmas_from_sqrt_info(&r).unwrap();
    let p = covariance(&r_dyn);
    for i in 0..ERROR_LEN {
        assert!((sigma[i] - p[(i, i)].sqrt()).abs() < 1e-13 * sigma[i]);
    }
}

/// The AVX2 build of the sigmas gives the portable build's numbers bit for bit.
#[test]
fn the_avx2_sigmas_are_the_portable_sigmas_bit_for_bit() {
    use attrecon_core::estimator::srif::sigmas_from_sqrt_info_with;
    use attrecon_core::householder::Simd;
    if !Simd::detect().is_avx2() {
        // Only one build exists on this CPU: there is nothing to compare.
        eprintln!("no AVX2 on this CPU: the AVX2 build is not compared");
        return;
    }
    let mut rng = SplitMix64::new(106);
    for _ in 0..20 {
        let r_dyn = rng.sqrt_info(ERROR_LEN);
        let r = SqrtInfo::from_fn(|i, j| r_dyn[(i, j)]);
        let portable = sigmas_from_sqrt_info_with(Simd::PORTABLE, &r).unwrap();
        let avx2 = sigmas_from_sqrt_info_with(Simd::detect(), &r).unwrap();
        let bits = |s: &ErrorVector| s.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&avx2), bits(&portable));
    }
}

/// The upper triangle handed to the sigma thread gives back the matrix, bit for bit, whatever
/// lies below the diagonal.
#[test]
fn the_upper_triangle_round_trips() {
    let mut rng = SplitMix64::new(107);
    let r_dyn = rng.sqrt_info(ERROR_LEN);
    let r = SqrtInfo::from_fn(|i, j| r_dyn[(i, j)]);
    let mut polluted = r;
    for j in 0..ERROR_LEN {
        for i in j + 1..ERROR_LEN {
            polluted[(i, j)] = f64::NAN;
        }
    }
    let packed: Vec<f64> = upper_triangle_columns(&polluted)
        .flatten()
        .copied()
        .collect();
    assert_eq!(packed.len(), UPPER_TRIANGLE_LEN);
    assert_eq!(sqrt_info_from_upper_triangle(&packed), r);
}
