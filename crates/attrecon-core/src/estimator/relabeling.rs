//! The motion of the error state that no measurement sees, and the fold's reset that keeps it
//! unseen. docs/models/estimator.md ("Fold and reset") and docs/design.md §40 have the maths
//! and the reasons.
//!
//! Relabel the body frame by a small rotation `ε` (body axes), turn every sensor mounting back
//! by it and the body-fixed quantities with it: the spacecraft and every reading stay as they
//! were. The reference changes as
//!
//! * attitude `A ← A(δq(ε)) A`, rate `ω ← A(δq(ε)) ω` (no change of the filter's rate error,
//!   which is taken through the attitude error);
//! * inertia `I ← A I Aᵀ`; the disturbance torque, which acts as `I₀⁻¹ n_d` (`I₀` the nominal
//!   inertia), `n_d ← I₀ A I₀⁻¹ n_d`; the eddy currents are isotropic;
//! * each mounting `A_sensor_body ← A_sensor_body Aᵀ`, the misalignment error `δθ_s = −S ε`
//!   (`S` the sensor-from-body rotation, nominal mounting and misalignment together),
//!
//! so the error state moves by `V(x) ε` ([`BodyRelabeling::generator`]). The measurement
//! Jacobians and the transition leave `V(x)` alone wherever the reference sits (commanded
//! coils, fixed in the structure, are the exception): only the misalignment and inertia priors
//! hold it. The fold's reset `δx⁻ = δx̂ + M δx⁺` must carry it too: what the data told about
//! `δx⁻` is blind along `V(x⁻)`, and after the fold it should be blind along `V(x⁺)`. The
//! first-order `M` does not do that, since `V` depends on the reference (the attitude's
//! correction, the mountings, the inertia): `M V(x⁺)` lies off every `V(x⁻) c` by terms of the
//! correction's size, each fold gives the information a sliver along the blind direction, and
//! over days the estimate walks along it (the spin phase, the misalignments and the products of
//! inertia together). The fold therefore uses
//!
//! ```text
//! M' = M (I + K Wᵀ),   K = M⁻¹ V(x⁻) c − V(x⁺),   Wᵀ = −S_sun(x⁺)ᵀ on the sun sensor's columns
//! ```
//!
//! `Wᵀ V(x⁺) = I`, so `M' V(x⁺) = V(x⁻) c`: the blind direction at the old reference becomes
//! the new reference's exactly, and `M' = M` on every deviation that leaves the sun sensor's
//! mounting alone. What the data told is blind along `V(x⁻)` and so is the same for any `c`;
//! what the priors told along it is not, and `c` is the one that changes the information least
//! ([`apply_relabeled_reset`]); `c = M_b`, the attitude's block of `M`, walks the estimate along
//! the strongly held directions across the spin axis instead. `W` is the sun sensor's because
//! its three rotations are seen against the other sensors: on the horizon sensor's columns the
//! change would reach its rotation about the line of sight, which nothing sees, and the
//! estimate would walk there. The sun sensor's columns are the last but one rotation block's,
//! so the reset's extra work is one 6-row triangularization where it made two of 3 rows.

// Unit symbols keep their case in names, as docs/conventions.md asks.
#![allow(non_snake_case)]

use super::config::EstimatorConfig;
use super::dynamics::INERTIA_PAIRS;
use super::srif::reset_block_inverse;
use super::state::{
    ReferenceState, SqrtInfo, DX_D_INERTIA, DX_N_D, DX_THETA, DX_THETA_HOR, DX_THETA_MAG,
    DX_THETA_SUN, ERROR_LEN, INERTIA_ERROR_LEN,
};
use super::EstimatorError;
use crate::householder::Simd;
use crate::quaternion::{skew, Quaternion, UNIT_NORM_TOLERANCE};
use nalgebra::{Matrix3, SMatrix, Vector3, Vector6};

/// `V(x)`: the error state's change per unit rotation of the body frame (rad, body axes).
pub type Generator = SMatrix<f64, ERROR_LEN, 3>;

/// The rows where `K` can be non-zero, `(first, count)`: the attitude's, the torque's, the
/// inertia's and the three mountings' (`V` has no rate part).
pub const CORRECTION_ROWS: [(usize, usize); 6] = [
    (DX_THETA, 3),
    (DX_N_D, 3),
    (DX_D_INERTIA, INERTIA_ERROR_LEN),
    (DX_THETA_MAG, 3),
    (DX_THETA_SUN, 3),
    (DX_THETA_HOR, 3),
];

/// How many rows [`CORRECTION_ROWS`] holds.
pub const CORRECTION_ROW_COUNT: usize = 21;

/// Where the sun sensor's rows start in [`RelabelingReset::k_rows`].
const SUN_K_SLOT: usize = 15;

/// The rows of `R` that meet `K`'s rows in an upper-triangular `R` (all down to the horizon
/// sensor's).
pub const CORRECTED_ROWS: usize = DX_THETA_HOR + 3;

/// What the generator reads of a reference: the disturbance torque, the inertia error and the
/// three misalignments. The time update leaves them as they are; only a fold changes them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelabelingParts {
    pub n_d_body_N_m: Vector3<f64>,
    pub d_inertia_body_kg_m2: Vector6<f64>,
    pub q_mag: Quaternion,
    pub q_sun: Quaternion,
    pub q_hor: Quaternion,
}

fn block3(dx: &[f64], first: usize) -> Vector3<f64> {
    Vector3::new(dx[first], dx[first + 1], dx[first + 2])
}

impl RelabelingParts {
    /// The parts of `x`.
    pub fn of(x: &ReferenceState) -> Self {
        Self {
            n_d_body_N_m: x.n_d_body_N_m,
            d_inertia_body_kg_m2: x.d_inertia_body_kg_m2,
            q_mag: x.q_mag,
            q_sun: x.q_sun,
            q_hor: x.q_hor,
        }
    }

    /// The parts a fold of `dx_hat` (33 numbers) started from, given the parts it ended with:
    /// the additive ones less the correction, each misalignment `δq(θ̂)⁻¹ ⊗ q` (the smoother
    /// goes back through the folds so; it agrees with the filter's own to rounding).
    pub fn before_fold(&self, dx_hat: &[f64]) -> Self {
        let undo = |q: &Quaternion, first: usize| {
            let back = Quaternion::from_rotation_vector(&block3(dx_hat, first)).conjugate();
            let q = back.multiply(q);
            q.normalize().unwrap_or(q)
        };
        Self {
            n_d_body_N_m: self.n_d_body_N_m - block3(dx_hat, DX_N_D),
            d_inertia_body_kg_m2: self.d_inertia_body_kg_m2
                - Vector6::from_column_slice(&dx_hat[DX_D_INERTIA..DX_D_INERTIA + 6]),
            q_mag: undo(&self.q_mag, DX_THETA_MAG),
            q_sun: undo(&self.q_sun, DX_THETA_SUN),
            q_hor: undo(&self.q_hor, DX_THETA_HOR),
        }
    }

    /// A sentence naming the first part that is not finite or a misalignment that is not a
    /// unit quaternion; `None` when all are fine.
    pub fn problem(&self) -> Option<String> {
        let finite = self
            .n_d_body_N_m
            .iter()
            .chain(self.d_inertia_body_kg_m2.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Some(
                "the relabeling's disturbance torque or inertia error is not finite".to_string(),
            );
        }
        [
            ("q_mag", self.q_mag),
            ("q_sun", self.q_sun),
            ("q_hor", self.q_hor),
        ]
        .into_iter()
        .find(|(_, q)| !q.is_unit(UNIT_NORM_TOLERANCE))
        .map(|(name, q)| {
            format!(
                "the relabeling's misalignment {name} {:?} is not a unit quaternion",
                q.to_array()
            )
        })
    }
}

/// The generator's constants: the filter's nominal inertia and mountings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyRelabeling {
    inertia_kg_m2: Matrix3<f64>,
    inertia_inverse: Matrix3<f64>,
    q_sun_body: Quaternion,
    q_mag_body: Quaternion,
    q_hor_body: Quaternion,
}

impl BodyRelabeling {
    /// From the nominal inertia (its symmetric part, as the dynamics take it) and mountings.
    pub fn new(
        inertia_kg_m2: &Matrix3<f64>,
        q_sun_body: Quaternion,
        q_mag_body: Quaternion,
        q_hor_body: Quaternion,
    ) -> Result<Self, EstimatorError> {
        let inertia_kg_m2 = (inertia_kg_m2 + inertia_kg_m2.transpose()) * 0.5;
        let inertia_inverse = inertia_kg_m2
            .try_inverse()
            .filter(|m| m.iter().all(|v| v.is_finite()))
            .ok_or_else(|| EstimatorError::Config {
                name: "inertia_body_kg_m2",
                message: format!(
                    "the nominal inertia {:?} kg m^2 is singular; expected an invertible tensor",
                    inertia_kg_m2.as_slice()
                ),
            })?;
        let mut unit = [q_sun_body, q_mag_body, q_hor_body];
        for (q, name) in unit.iter_mut().zip(["sun", "mag", "hor"]) {
            *q = q
                .normalize()
                .filter(|_| q.is_unit(UNIT_NORM_TOLERANCE))
                .ok_or_else(|| {
                    EstimatorError::Input(format!(
                        "the nominal {name} mounting {:?} is not a unit quaternion",
                        q.to_array()
                    ))
                })?;
        }
        let [q_sun_body, q_mag_body, q_hor_body] = unit;
        Ok(Self {
            inertia_kg_m2,
            inertia_inverse,
            q_sun_body,
            q_mag_body,
            q_hor_body,
        })
    }

    /// From the filter's configuration.
    pub fn from_config(config: &EstimatorConfig) -> Result<Self, EstimatorError> {
        let (q_sun, q_mag, q_hor) = config.mountings();
        Self::new(&config.inertia_body_kg_m2, q_sun, q_mag, q_hor)
    }

    /// `V(x)` (module documentation): the attitude rows the identity, the torque's
    /// `I₀ [(I₀⁻¹ n_d)×]`, the inertia's `I [e_a×] − [e_a×] I` for axis `a` (`I` the nominal
    /// plus the error), each mounting's `−S`, zero elsewhere (the rate among them).
    pub fn generator(&self, parts: &RelabelingParts) -> Generator {
        let mut v = Generator::zeros();
        v.fixed_view_mut::<3, 3>(DX_THETA, 0)
            .copy_from(&Matrix3::identity());
        let acceleration = self.inertia_inverse * parts.n_d_body_N_m;
        v.fixed_view_mut::<3, 3>(DX_N_D, 0)
            .copy_from(&(self.inertia_kg_m2 * skew(&acceleration)));
        let mut inertia = self.inertia_kg_m2;
        for (&(i, j), d) in INERTIA_PAIRS.iter().zip(parts.d_inertia_body_kg_m2.iter()) {
            inertia[(i, j)] += d;
            if i != j {
                inertia[(j, i)] += d;
            }
        }
        for axis in 0..3 {
            let turn = skew(&Vector3::ith(axis, 1.0));
            let change = inertia * turn - turn * inertia;
            for (k, &(i, j)) in INERTIA_PAIRS.iter().enumerate() {
                v[(DX_D_INERTIA + k, axis)] = change[(i, j)];
            }
        }
        let mountings = [
            (DX_THETA_MAG, parts.q_mag, self.q_mag_body),
            (DX_THETA_SUN, parts.q_sun, self.q_sun_body),
            (DX_THETA_HOR, parts.q_hor, self.q_hor_body),
        ];
        for (first, q_mis, q_nominal) in mountings {
            let s = q_mis.multiply(&q_nominal).to_dcm();
            v.fixed_view_mut::<3, 3>(first, 0).copy_from(&(-s));
        }
        v
    }
}

/// The generator of the parts a fold last ended with. Only a fold changes the parts, so the
/// next fold starts from them and takes `V(x⁻)` from here instead of computing it again; parts
/// that differ from the kept ones (a reference set from outside) are computed anew.
#[derive(Clone, Debug, Default)]
pub struct GeneratorCache {
    kept: Option<(RelabelingParts, Generator)>,
}

impl GeneratorCache {
    /// `V` of `parts`: the kept one when they are the kept parts, else `relabeling`'s.
    pub fn generator(&self, relabeling: &BodyRelabeling, parts: &RelabelingParts) -> Generator {
        match &self.kept {
            Some((kept_parts, v)) if kept_parts == parts => *v,
            _ => relabeling.generator(parts),
        }
    }

    /// Keeps `v`, the generator of `parts`.
    pub fn keep(&mut self, parts: RelabelingParts, v: Generator) {
        self.kept = Some((parts, v));
    }
}

/// The relabeled reset's change for one fold: `K` on its [`CORRECTION_ROWS`] and the sun
/// sensor's rotation after the fold, `S_sun(x⁺)` (`Wᵀ = −S_sun(x⁺)ᵀ` on its columns).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelabelingReset {
    /// `K`'s rows in the order of [`CORRECTION_ROWS`]: `(row, its three numbers)`.
    pub k_rows: [(usize, [f64; 3]); CORRECTION_ROW_COUNT],
    /// `S_sun(x⁺)`.
    pub s_sun_after: Matrix3<f64>,
}

/// `M⁻¹ V(x⁻)` for the fold of `dx_hat`: `V(x⁻)` with each rotation block taken through the
/// inverse of the first-order reset's (the torque's and the inertia's blocks of `M` are the
/// identity, and `V` has no rate part).
fn reset_inverse_times(v_before: &Generator, dx_hat: &[f64]) -> Generator {
    let mut b = *v_before;
    for (first, count) in CORRECTION_ROWS {
        if count == 3 && first != DX_N_D {
            let m_inv = reset_block_inverse(&block3(dx_hat, first));
            let block = m_inv * v_before.fixed_view::<3, 3>(first, 0);
            b.fixed_view_mut::<3, 3>(first, 0).copy_from(&block);
        }
    }
    b
}

/// [`CORRECTED_ROWS`] padded to a multiple of four.
const PADDED_ROWS: usize = CORRECTED_ROWS.next_multiple_of(4);

/// `R [G₁ G₂]` on the rows of `R` that meet the generators' non-zero rows ([`CORRECTED_ROWS`]),
/// for `G₁` and `G₂` non-zero in [`CORRECTION_ROWS`] only and `R` upper triangular but inside
/// those blocks (zero below them): six columns, `R G₁`'s then `R G₂`'s. Four rows at a time,
/// their 24 sums held in registers across the columns of `R` (contiguous in its storage), each
/// sum over the columns upwards.
#[inline(always)]
fn sqrt_info_times(r: &SqrtInfo, g1: &Generator, g2: &Generator) -> [[f64; PADDED_ROWS]; 6] {
    let mut out = [[0.0; PADDED_ROWS]; 6];
    let data = r.as_slice();
    for first_row in (0..PADDED_ROWS).step_by(4) {
        let mut sums = [[0.0; 4]; 6];
        for (first, count) in CORRECTION_ROWS {
            // The block's columns have entries down to its last row only.
            if first + count <= first_row {
                continue;
            }
            for j in first..first + count {
                let start = j * ERROR_LEN + first_row;
                let rows: &[f64; 4] = data[start..start + 4].try_into().expect("four rows");
                let g = [
                    g1[(j, 0)],
                    g1[(j, 1)],
                    g1[(j, 2)],
                    g2[(j, 0)],
                    g2[(j, 1)],
                    g2[(j, 2)],
                ];
                for (sums_c, g_j) in sums.iter_mut().zip(g) {
                    for (sum, r_ij) in sums_c.iter_mut().zip(rows) {
                        *sum += r_ij * g_j;
                    }
                }
            }
        }
        for (out_c, sums_c) in out.iter_mut().zip(sums) {
            out_c[first_row..first_row + 4].copy_from_slice(&sums_c);
        }
    }
    out
}

/// The filter's relabeled reset for the fold of `dx_hat` (33 numbers), on `r` the fold's
/// `R⁻ M` (its information about `δx⁺` under the plain reset, triangular but inside the
/// rotation blocks it has multiplied): `R ← R (I + K Wᵀ)` row by row, each row `i` of
/// [`CORRECTED_ROWS`] gaining `(R_i K) Wᵀ` in the sun sensor's columns (the horizon sensor's
/// rows gain entries there). `c` is the one that changes `R` least,
/// `min |R (M⁻¹ V(x⁻) c − V(x⁺))|` (least squares by the 3 x 3 normal equations): what the data
/// told is blind along `V(x⁻)` and the same for any `c`, and what the priors told along the
/// blind direction is carried with the least change. Returns `c`, which the smoother needs to
/// redo the reset; `None` when the information along `V(x⁻)` is singular or not finite. `simd`
/// picks the build of the products (the same numbers either way).
pub fn apply_relabeled_reset(
    simd: Simd,
    r: &mut SqrtInfo,
    v_before: &Generator,
    v_after: &Generator,
    dx_hat: &[f64],
) -> Option<Matrix3<f64>> {
    #[cfg(target_arch = "x86_64")]
    if simd.is_avx2() {
        // SAFETY: a `Simd` that says AVX2 is made only where the CPU has AVX2.
        return unsafe { apply_relabeled_reset_avx2(r, v_before, v_after, dx_hat) };
    }
    let _ = simd;
    apply_relabeled_reset_portable(r, v_before, v_after, dx_hat)
}

/// [`apply_relabeled_reset_portable`] compiled for AVX2 (the same operations in the same
/// order: the same numbers, bit for bit).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn apply_relabeled_reset_avx2(
    r: &mut SqrtInfo,
    v_before: &Generator,
    v_after: &Generator,
    dx_hat: &[f64],
) -> Option<Matrix3<f64>> {
    apply_relabeled_reset_portable(r, v_before, v_after, dx_hat)
}

#[inline(always)]
fn apply_relabeled_reset_portable(
    r: &mut SqrtInfo,
    v_before: &Generator,
    v_after: &Generator,
    dx_hat: &[f64],
) -> Option<Matrix3<f64>> {
    let b = reset_inverse_times(v_before, dx_hat);
    // A = R B in the first three columns, Y = R V(x⁺) in the last three.
    let products = sqrt_info_times(r, &b, v_after);
    // Aᵀ A and Aᵀ Y, their 18 sums side by side (each over the rows upwards).
    let (mut normal, mut right) = (Matrix3::zeros(), Matrix3::zeros());
    let row = |i: usize, first: usize| {
        Vector3::new(
            products[first][i],
            products[first + 1][i],
            products[first + 2][i],
        )
    };
    for (a, y) in (0..CORRECTED_ROWS).map(|i| (row(i, 0), row(i, 3))) {
        normal += a * a.transpose();
        right += a * y.transpose();
    }
    let c = normal.cholesky()?.solve(&right);
    if !c.iter().all(|v| v.is_finite()) {
        return None;
    }
    // R K = A c − Y on the corrected rows, and Wᵀ = −S_sun(x⁺)ᵀ, V(x⁺)'s sun block transposed:
    // the sun sensor's columns gain (A c − Y) Wᵀ = A (c Wᵀ) − Y Wᵀ.
    let w_t = v_after.fixed_view::<3, 3>(DX_THETA_SUN, 0).transpose();
    let (through_a, through_y) = (c * w_t, w_t);
    for col in 0..3 {
        let column = &mut r.as_mut_slice()[(DX_THETA_SUN + col) * ERROR_LEN..];
        for k in 0..3 {
            let (a_k, y_k) = (through_a[(k, col)], through_y[(k, col)]);
            let (a, y) = (&products[k], &products[3 + k]);
            for (i, value) in column[..CORRECTED_ROWS].iter_mut().enumerate() {
                *value += a[i] * a_k - y[i] * y_k;
            }
        }
    }
    Some(c)
}

impl RelabelingReset {
    /// For the fold of `dx_hat` (33 numbers) from the reference with generator `v_before` to
    /// the one with `v_after`, the blind direction's coordinates taken through `c`:
    /// `K = M⁻¹ V(x⁻) c − V(x⁺)`, `M` the first-order reset ([`reset_block`] in each rotation
    /// block, the identity on the torque and the inertia).
    pub fn new(
        v_before: &Generator,
        v_after: &Generator,
        dx_hat: &[f64],
        c: &Matrix3<f64>,
    ) -> Self {
        let inverse_blocks = [DX_THETA, DX_THETA_MAG, DX_THETA_SUN, DX_THETA_HOR]
            .map(|first| (first, reset_block_inverse(&block3(dx_hat, first))));
        Self::with_inverse_blocks(v_before, v_after, &inverse_blocks, c)
    }

    /// [`RelabelingReset::new`] from the blocks of `M⁻¹` (first index, 3 x 3 block) where `M`
    /// is not the identity, as the smoother has them already: a rotation block without a
    /// correction is the identity's.
    pub fn with_inverse_blocks(
        v_before: &Generator,
        v_after: &Generator,
        inverse_blocks: &[(usize, Matrix3<f64>)],
        c: &Matrix3<f64>,
    ) -> Self {
        // K on its rows only, block by block (the rows of M⁻¹ V(x⁻) as reset_inverse_times
        // makes them).
        let mut k_rows = [(0, [0.0; 3]); CORRECTION_ROW_COUNT];
        let mut slots = k_rows.iter_mut();
        for (first, count) in CORRECTION_ROWS {
            // The torque's and the inertia's blocks of M are the identity.
            let turned = inverse_blocks
                .iter()
                .find(|(offset, _)| *offset == first && count == 3 && first != DX_N_D)
                .map(|(_, m_inv)| m_inv * v_before.fixed_view::<3, 3>(first, 0));
            for r in 0..count {
                let b_row = match &turned {
                    Some(block) => block.row(r).into_owned(),
                    None => v_before.row(first + r).into_owned(),
                };
                let k = b_row * c - v_after.row(first + r);
                *slots.next().expect("CORRECTION_ROW_COUNT rows") = (first + r, [k[0], k[1], k[2]]);
            }
        }
        Self {
            k_rows,
            s_sun_after: -v_after.fixed_view::<3, 3>(DX_THETA_SUN, 0).into_owned(),
        }
    }

    /// The smoother's side, `R ← R (I + K Wᵀ)⁻¹ = R − (R K) C⁻¹ Wᵀ` with `C = I + Wᵀ K`
    /// (Woodbury): the matrix `−C⁻¹ Wᵀ` on the sun sensor's columns, which each row's `R_i K`
    /// is multiplied by and added there (smoother::reset). `None` if `C` is singular (a
    /// correction of order one radian).
    pub fn undo_matrix(&self) -> Option<Matrix3<f64>> {
        let k_sun = Matrix3::from_fn(|i, c| {
            let (row, values) = self.k_rows[SUN_K_SLOT + i];
            debug_assert_eq!(row, DX_THETA_SUN + i);
            values[c]
        });
        let w_t = -self.s_sun_after.transpose();
        let c = Matrix3::identity() + w_t * k_sun;
        c.try_inverse()
            .filter(|m| m.iter().all(|v| v.is_finite()))
            .map(|c_inv| -(c_inv * w_t))
    }
}
