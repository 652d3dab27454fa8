"""The compiled core through its binding, attrecon._core, against independent numpy formulas."""

import numpy as np
import pytest

from attrecon import _core
from support.synthetic import attitude_matrix

SEED = 20_260_613
N_ROWS = 500
# Products and sums of a few O(1) float64 terms: a handful of ulps, with headroom.
ALGEBRA_TOL = 1e-13
# Householder on arrays of N(0, 1) entries, a few dozen wide: errors ~ n * eps relative.
LINALG_REL_TOL = 1e-12


@pytest.fixture
def rng():
    return np.random.default_rng(SEED)


def random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def upper_triangular(rng, n):
    """A square-root information matrix: upper triangular, diagonal kept away from zero."""
    r = np.triu(rng.normal(size=(n, n)))
    r[np.diag_indices(n)] = 1.0 + 3.0 * rng.uniform(size=n)
    return r


def rel_err(actual, expected):
    return np.linalg.norm(actual - expected) / max(np.linalg.norm(expected), 1e-300)


# --- quaternions -----------------------------------------------------------------------------


def test_product_composes_attitude_matrices(rng):
    p, q = random_quaternions(rng, N_ROWS), random_quaternions(rng, N_ROWS)
    pq = _core.quat_multiply(p, q)
    assert pq.shape == (N_ROWS, 4)
    expected = attitude_matrix(p) @ attitude_matrix(q)
    assert np.max(np.abs(attitude_matrix(pq) - expected)) < ALGEBRA_TOL


def test_single_quaternion_pairs_with_every_row(rng):
    p, q = random_quaternions(rng, 1)[0], random_quaternions(rng, 7)
    assert _core.quat_multiply(p, p).shape == (4,)
    paired = _core.quat_multiply(p, q)
    assert np.array_equal(paired, _core.quat_multiply(np.tile(p, (7, 1)), q))


def test_dcm_is_the_passive_formula(rng):
    q = random_quaternions(rng, N_ROWS)
    dcm = _core.quat_to_dcm(q)
    assert dcm.shape == (N_ROWS, 3, 3)
    assert np.max(np.abs(dcm - attitude_matrix(q))) < ALGEBRA_TOL
    assert _core.quat_to_dcm(q[0]).shape == (3, 3)


def test_frame_turned_about_z_sees_x_along_minus_y():
    # q_b_a for frame b turned +90 deg about z: the a-frame x axis lies along -y in b.
    half = np.pi / 4
    q_b_a = np.array([np.cos(half), 0.0, 0.0, np.sin(half)])
    x_b = _core.quat_rotate(q_b_a, np.array([1.0, 0.0, 0.0]))
    assert x_b.shape == (3,)
    assert np.allclose(x_b, [0.0, -1.0, 0.0], rtol=0.0, atol=ALGEBRA_TOL)


def test_rotate_is_matrix_times_vector(rng):
    q, v = random_quaternions(rng, N_ROWS), rng.normal(size=(N_ROWS, 3))
    expected = np.einsum("nij,nj->ni", attitude_matrix(q), v)
    assert np.max(np.abs(_core.quat_rotate(q, v) - expected)) < ALGEBRA_TOL
    one_vector = _core.quat_rotate(q, v[0])
    assert np.max(np.abs(one_vector - attitude_matrix(q) @ v[0])) < ALGEBRA_TOL


def test_dcm_round_trip_gives_canonical_sign(rng):
    q = random_quaternions(rng, N_ROWS)
    back = _core.dcm_to_quat(_core.quat_to_dcm(q))
    assert back.shape == (N_ROWS, 4)
    assert np.all(back[:, 0] >= 0.0)
    canonical = q * np.sign(q[:, :1])
    assert np.max(np.abs(back - canonical)) < ALGEBRA_TOL
    assert _core.dcm_to_quat(np.eye(3)).tolist() == [1.0, 0.0, 0.0, 0.0]


def test_principal_angle_deg(rng):
    q = random_quaternions(rng, N_ROWS)
    axis = rng.normal(size=(N_ROWS, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle_rad = rng.uniform(0.0, np.pi, size=N_ROWS)
    dq = np.column_stack([np.cos(angle_rad / 2), np.sin(angle_rad / 2)[:, None] * axis])
    q_b = _core.quat_multiply(dq, q)
    angle_deg = _core.quat_angle_deg(q_b, -q)
    assert angle_deg.shape == (N_ROWS,)
    assert np.max(np.abs(angle_deg - np.degrees(angle_rad))) < 1e-11
    single = _core.quat_angle_deg(q[0], q[0])
    assert isinstance(single, float)
    assert single == 0.0


# --- Householder and the SRIF update --------------------------------------------------------


def test_triangularize_matches_numpy_qr(rng):
    m, n_state = 40, 12
    a = rng.normal(size=(m, n_state + 1))
    a_before = a.copy()
    out = _core.householder_triangularize(a, n_state)
    assert np.array_equal(a, a_before), "the input must not be modified"
    assert out.shape == a.shape
    r, z = out[:n_state, :n_state], out[:n_state, n_state]
    assert np.array_equal(np.tril(r, -1), np.zeros_like(r))
    assert np.all(np.diag(r) >= 0.0)
    assert np.all(out[n_state:, :n_state] == 0.0)

    h, y = a[:, :n_state], a[:, n_state]
    r_qr = np.linalg.qr(h, mode="r")
    assert rel_err(r.T @ r, r_qr.T @ r_qr) < LINALG_REL_TOL
    assert rel_err(r.T @ z, h.T @ y) < LINALG_REL_TOL
    # Residual rows carry exactly the least-squares residual sum of squares.
    x_ls, *_ = np.linalg.lstsq(h, y, rcond=None)
    rss = np.sum((h @ x_ls - y) ** 2)
    assert abs(np.sum(out[n_state:, n_state] ** 2) - rss) < LINALG_REL_TOL * rss


@pytest.mark.parametrize(("n", "p"), [(1, 1), (6, 2), (22, 3), (22, 40)])
def test_measurement_update_identities(rng, n, p):
    r, z = upper_triangular(rng, n), rng.normal(size=n)
    h, y = rng.normal(size=(p, n)), rng.normal(size=p)
    inputs = [x.copy() for x in (r, z, h, y)]
    r_new, z_new, e = _core.srif_measurement_update(r, z, h, y)
    for before, after in zip(inputs, (r, z, h, y), strict=True):
        assert np.array_equal(before, after), "the inputs must not be modified"
    assert (r_new.shape, z_new.shape, e.shape) == ((n, n), (n,), (p,))
    assert np.array_equal(np.tril(r_new, -1), np.zeros((n, n)))
    assert np.all(np.diag(r_new) >= 0.0)

    assert rel_err(r_new.T @ r_new, r.T @ r + h.T @ h) < LINALG_REL_TOL
    assert rel_err(r_new.T @ z_new, r.T @ z + h.T @ y) < LINALG_REL_TOL
    total = z @ z + y @ y
    assert abs(z_new @ z_new + e @ e - total) < LINALG_REL_TOL * total

    # The structured update is the general triangularization of the stacked array.
    stacked = np.block([[r, z[:, None]], [h, y[:, None]]])
    general = _core.householder_triangularize(stacked, n)
    assert rel_err(r_new, general[:n, :n]) < LINALG_REL_TOL
    assert rel_err(z_new, general[:n, n]) < LINALG_REL_TOL
    assert rel_err(e, general[n:, n]) < LINALG_REL_TOL


def test_solve_and_covariance(rng):
    n = 22
    r, z = upper_triangular(rng, n), rng.normal(size=n)
    x = _core.srif_solve(r, z)
    assert rel_err(x, np.linalg.solve(r, z)) < LINALG_REL_TOL
    p = _core.srif_covariance(r)
    r_inv = np.linalg.inv(r)
    assert rel_err(p, r_inv @ r_inv.T) < LINALG_REL_TOL
    assert np.array_equal(p, p.T)


# --- bad input ---------------------------------------------------------------------------------

Q1 = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: _core.quat_multiply(np.zeros((5, 3)), Q1),
            r"p has shape \(5, 3\); expected \(4,\)",
        ),
        (
            lambda: _core.quat_multiply(np.tile(Q1, (5, 1)), np.tile(Q1, (3, 1))),
            "p holds 5 quaternions and q holds 3",
        ),
        (lambda: _core.quat_to_dcm(np.zeros((2, 2, 4))), r"q has shape \(2, 2, 4\)"),
        (lambda: _core.dcm_to_quat(np.zeros((4, 3))), r"m has shape \(4, 3\); expected \(3, 3\)"),
        (lambda: _core.quat_rotate(Q1, np.zeros(4)), r"v has shape \(4,\); expected \(3,\)"),
        (lambda: _core.householder_triangularize(np.zeros(5), 1), r"a has shape \(5,\)"),
        (lambda: _core.householder_triangularize(np.zeros((5, 3)), 4), r"n_state is 4"),
        (lambda: _core.householder_triangularize(np.zeros((5, 3)), -1), r"n_state is -1"),
        (
            lambda: _core.srif_measurement_update(
                np.eye(3), np.zeros(3), np.zeros((2, 4)), np.zeros(2)
            ),
            r"h has shape \(2, 4\); expected \(2, 3\)",
        ),
        (
            lambda: _core.srif_measurement_update(
                np.eye(3), np.zeros((3, 1)), np.zeros((2, 3)), np.zeros(2)
            ),
            r"z has shape \(3, 1\); expected a 1-D array",
        ),
        (lambda: _core.srif_solve(np.eye(3), np.zeros(2)), r"z has length 2; expected 3"),
    ],
)
def test_bad_shape_raises_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_non_unit_quaternion_and_non_rotation_are_refused():
    with pytest.raises(ValueError, match=r"q\[1\] has norm 2\.0"):
        _core.quat_to_dcm(np.array([Q1, 2.0 * Q1]))
    with pytest.raises(ValueError, match="not a rotation matrix"):
        _core.dcm_to_quat(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="no information"):
        _core.srif_covariance(np.diag([1.0, 0.0, 1.0]))
