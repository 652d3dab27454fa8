"""The estimator through the binding (attrecon._core.estimator_run and its helpers), against
numpy written separately: measurement Jacobians and the transition matrix against central
differences with the filter's ⊕, the SRIF time and measurement updates against a
covariance-form Kalman filter, the sensor models against numpy formulas, a noise-free closed
loop, gating, TRIAD, the result's layout, refused input and the released GIL."""

import threading
import time

import numpy as np
import pytest

from attrecon import _core
from support.synthetic import (
    DX_B_ERR,
    DX_B_MAG,
    DX_CO2_HEIGHT,
    DX_D_INERTIA,
    DX_K_E,
    DX_N_D,
    DX_OMEGA,
    DX_THETA,
    DX_THETA_HOR,
    DX_THETA_MAG,
    DX_THETA_SUN,
    N_ERROR,
    N_STATE,
    ORBIT_RADIUS_KM,
    SPIN_RAD_S,
    X_B_ERR,
    X_B_MAG,
    X_CO2_HEIGHT,
    X_D_INERTIA,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
    attitude_matrix,
    config,
    conj,
    field_gcrs,
    from_rotvec,
    grid,
    priors,
    quat_mul,
    state,
    sun_gcrs,
    to_rotvec,
    truth_start,
)

# Reference-state offsets of the four quaternions and their error offsets.
QUATERNION_BLOCKS = [
    (3, DX_THETA),
    (X_Q_MAG, DX_THETA_MAG),
    (X_Q_SUN, DX_THETA_SUN),
    (X_Q_HOR, DX_THETA_HOR),
]
# The rate's error is taken through the attitude error (see oplus), not added.
ADDITIVE_BLOCKS = [
    (7, DX_N_D, 3),
    (10, DX_K_E, 1),
    (X_D_INERTIA, DX_D_INERTIA, 6),
    (X_B_ERR, DX_B_ERR, 3),
    (X_B_MAG, DX_B_MAG, 3),
    (X_CO2_HEIGHT, DX_CO2_HEIGHT, 2),
]
# Typical error sizes: finite-difference steps and the common footing for comparing Jacobian
# elements of different units.
ERROR_SCALES = np.array(
    [1e-3] * 3
    + [1e-2] * 3
    + [1e-6] * 3
    + [1e4]
    + [1e-2] * 6
    + [5e1] * 3
    + [1e-2] * 3
    + [1e2] * 3
    + [1e-2] * 6
    + [3.0] * 2
)
FD_STEP_FRACTION = 1e-4
# Analytic Jacobians against central differences, relative to the largest scaled element of
# the row (measurements) or column (transition matrix).
JACOBIAN_REL_TOL = 1e-6
# The same for a transition over 10 s: its 1 s Runge-Kutta substeps leave about (|ω| h)⁵ / 120
# = 3e-7 of it per second at the default spin, a thousandth of what the linearization
# itself neglects (terms of the attitude error's order, 1e-3 rad).
TRANSITION_10_S_REL_TOL = 5e-6
# SRIF against the covariance Kalman filter: the same estimator in exact arithmetic.
STATE_REL_TOL = 1e-10
COVARIANCE_REL_TOL = 1e-8
# The binding's sensor models against the numpy formulas here: a few ulps of O(1) numbers.
MODEL_TOL = 1e-12
# The noise-free closed loop's attitude error over its last 100 s (deg): what the
# linearization leaves of the start's 0.05 deg offset, about the spin axis mostly (where
# only the 0.01 deg misalignment priors hold the phase); 1e-4 - 1.2e-4 deg measured, ten
# times below the filter's own transverse sigma of 2e-3 deg.
NOISE_FREE_ATTITUDE_DEG = 2e-4


def oplus(x, dx):
    """x ⊕ δx: q <- δq(δθ) ⊗ q for the four quaternions, ω <- A(δq(δθ)) (ω + δω) for the
    body rate (its error in the axes the attitude error leaves: unchanged by a rotation of
    the body frame), addition for the rest."""
    y = np.array(x, dtype=float)
    turn = attitude_matrix(from_rotvec(dx[DX_THETA : DX_THETA + 3]))
    y[0:3] = turn @ (y[0:3] + dx[DX_OMEGA : DX_OMEGA + 3])
    for xi, di in QUATERNION_BLOCKS:
        q = quat_mul(from_rotvec(dx[di : di + 3]), y[xi : xi + 4])
        y[xi : xi + 4] = q / np.linalg.norm(q)
    for xi, di, n in ADDITIVE_BLOCKS:
        y[xi : xi + n] += dx[di : di + n]
    return y


def ominus(x, x_ref):
    dx = np.zeros(N_ERROR)
    for xi, di in QUATERNION_BLOCKS:
        dx[di : di + 3] = to_rotvec(quat_mul(x[xi : xi + 4], conj(x_ref[xi : xi + 4])))
    for xi, di, n in ADDITIVE_BLOCKS:
        dx[di : di + n] = x[xi : xi + n] - x_ref[xi : xi + n]
    dq_body = quat_mul(x[3:7], conj(x_ref[3:7]))
    dx[DX_OMEGA : DX_OMEGA + 3] = attitude_matrix(dq_body).T @ x[0:3] - x_ref[0:3]
    return dx


def small_rotation(rng, angle_rad):
    axis = rng.normal(size=3)
    return from_rotvec(axis / np.linalg.norm(axis) * angle_rad)


def random_state(rng):
    q = rng.normal(size=4)
    return state(
        q / np.linalg.norm(q),
        rng.normal(size=3) * 0.01 + [0, 0, SPIN_RAD_S],
        rng.normal(size=3) * 1e-7,
        2e4 * (1 + 0.3 * rng.normal()),
        small_rotation(rng, 0.02),
        rng.normal(size=3) * 100.0,
        small_rotation(rng, 0.02),
        small_rotation(rng, 0.02),
        rng.normal(size=3) * 50.0,
        rng.normal(size=6) * 0.05,
        rng.normal(size=2) * 3.0,
    )


def finite_differences(x, f):
    """Central differences of f along each error state, x ⊕ ±h e_j."""
    columns = []
    for j in range(N_ERROR):
        h = FD_STEP_FRACTION * ERROR_SCALES[j]
        dx = np.zeros(N_ERROR)
        dx[j] = h
        columns.append((np.asarray(f(oplus(x, dx))) - np.asarray(f(oplus(x, -dx)))) / (2 * h))
    return np.array(columns).T


def row_relative_error(analytic, fd):
    scaled_a, scaled_d = analytic * ERROR_SCALES, fd * ERROR_SCALES
    row_scale = np.max(np.abs(scaled_a), axis=1, keepdims=True)
    return float(np.max(np.abs(scaled_a - scaled_d) / row_scale))


# --- measurement models ------------------------------------------------------------------------


def test_sun_sensor_model_and_jacobian():
    rng = np.random.default_rng(20_260_701)
    c = config(q_sun_body_nominal=small_rotation(rng, 0.1))
    worst = 0.0
    for _ in range(20):
        x = random_state(rng)
        q_sun = x[X_Q_SUN : X_Q_SUN + 4]
        a_sensor_gcrs = attitude_matrix(quat_mul(quat_mul(q_sun, c["q_sun_body_nominal"]), x[3:7]))
        s_sensor = np.array([0.0, 0.0, 1.0]) + rng.normal(size=3) * 0.2
        s_sensor /= np.linalg.norm(s_sensor)
        sun = a_sensor_gcrs.T @ s_sensor
        y, h = _core.sun_sensor_model(x, sun, c)
        expected = [np.arctan2(s_sensor[0], s_sensor[2]), np.arctan2(s_sensor[1], s_sensor[2])]
        np.testing.assert_allclose(y, expected, rtol=0, atol=MODEL_TOL)
        assert h.shape == (2, N_ERROR)
        fd = finite_differences(x, lambda x, sun=sun: _core.sun_sensor_model(x, sun, c)[0])
        worst = max(worst, row_relative_error(h, fd))
    assert worst < JACOBIAN_REL_TOL, worst


def test_magnetometer_model_and_jacobian():
    rng = np.random.default_rng(20_260_702)
    c = config()
    worst = 0.0
    for _ in range(20):
        x = random_state(rng)
        b = rng.normal(size=3) * 25_000.0
        y, h = _core.magnetometer_model(x, b, c)
        a = attitude_matrix(
            quat_mul(quat_mul(x[X_Q_MAG : X_Q_MAG + 4], c["q_mag_body_nominal"]), x[3:7])
        )
        # The field-model error (GCRS) adds to the model field; its columns are that rotation.
        expected = a @ (b + x[X_B_ERR : X_B_ERR + 3]) + x[X_B_MAG : X_B_MAG + 3]
        np.testing.assert_allclose(y, expected, rtol=0, atol=MODEL_TOL * 1e5)
        np.testing.assert_allclose(h[:, DX_B_ERR : DX_B_ERR + 3], a, rtol=0, atol=1e-12)
        fd = finite_differences(x, lambda x, b=b: _core.magnetometer_model(x, b, c)[0])
        worst = max(worst, row_relative_error(h, fd))
    assert worst < JACOBIAN_REL_TOL, worst


def horizon_g(r_itrs, u_itrs, h_km):
    """g = angle(u', -r') - asin(1/|r'|) on the WGS-84 ellipsoid inflated by h (numpy)."""
    a_h, c_h = 6378.137 + h_km, 6356.752314245 + h_km
    r_s = r_itrs * np.array([1 / a_h, 1 / a_h, 1 / c_h])
    u_s = u_itrs * np.array([1.0, 1.0, a_h / c_h])
    u_s /= np.linalg.norm(u_s)
    rho = np.linalg.norm(r_s)
    angle = np.arctan2(np.linalg.norm(np.cross(u_s, -r_s)), -(u_s @ r_s))
    return angle - np.arcsin(1 / rho)


def co2_height_km(x, r_itrs, u_itrs, nominal_km=40.0):
    """The horizon's height for the state's profile: nominal + bias + latitude cos 2φ, φ the
    geocentric latitude of the line of sight's closest point to the Earth's centre."""
    closest = r_itrs - (r_itrs @ u_itrs) * u_itrs
    latitude = np.arctan2(closest[2], np.hypot(closest[0], closest[1]))
    bias, amplitude = x[X_CO2_HEIGHT : X_CO2_HEIGHT + 2]
    return nominal_km + bias + amplitude * np.cos(2 * latitude)


def test_horizon_model_and_jacobian():
    rng = np.random.default_rng(20_260_703)
    c = config()
    worst = 0.0
    tested = 0
    while tested < 20:
        x = random_state(rng)
        m = attitude_matrix(small_rotation(rng, 3.0))
        r_itrs = rng.normal(size=3)
        r_itrs *= ORBIT_RADIUS_KM / np.linalg.norm(r_itrs)
        try:
            y, h, sigma, rate = _core.horizon_model(x, r_itrs, m, c)
        except ValueError:
            continue
        tested += 1
        q_hor = x[X_Q_HOR : X_Q_HOR + 4]
        a_sensor_gcrs = attitude_matrix(quat_mul(quat_mul(q_hor, c["q_hor_body_nominal"]), x[3:7]))
        u_itrs = m @ (a_sensor_gcrs.T @ [0.0, 0.0, 1.0])
        h_km = co2_height_km(x, r_itrs, u_itrs)
        assert abs(y[0] - horizon_g(r_itrs, u_itrs, h_km)) < MODEL_TOL
        # sigma_g = sqrt((|dg/dt| σ_t)^2 + (∂g/∂h σ_h)^2) with ∂g/∂h from numpy here.
        dg_dh = (
            horizon_g(r_itrs, u_itrs, h_km + 0.001) - horizon_g(r_itrs, u_itrs, h_km - 0.001)
        ) / 0.002
        assert sigma == pytest.approx(np.hypot(rate * 0.005, dg_dh * 3.0), rel=1e-6)
        fd = finite_differences(x, lambda x, r=r_itrs, m=m: _core.horizon_model(x, r, m, c)[0])
        worst = max(worst, row_relative_error(h, fd))
    assert worst < JACOBIAN_REL_TOL, worst


# --- environment and transition matrix ---------------------------------------------------------


COILS = {"coil_t_s": [30.5, 95.25], "coil_dipole_body_A_m2": [[0, 0, 2.0], [0.5, -0.3, 0.0]]}


@pytest.mark.parametrize("field_error_correlation_s", [None, 500.0])
@pytest.mark.parametrize(("t0_s", "dt_s"), [(12.3, 1.0), (25.0, 10.0)])
def test_transition_matrix_matches_finite_differences(t0_s, dt_s, field_error_correlation_s):
    env = grid(200.0)
    x0 = truth_start()
    x0[X_B_ERR : X_B_ERR + 3] = [40.0, -25.0, 60.0]
    # Off (the default), or a 50 nT field-model error decaying over the given time.
    field = (
        {}
        if field_error_correlation_s is None
        else {
            "field_model_error_nT": 50.0,
            "field_model_error_correlation_s": field_error_correlation_s,
        }
    )
    # The finite-difference runs integrate tighter, so their error is far below the step.
    tight = config(integrator_rtol=1e-14, integrator_atol=1e-16, **field)
    result = _core.estimator_propagate(
        **env, config=config(**field), x0=x0, t0_s=t0_s, output_t_s=[t0_s + dt_s], **COILS
    )
    phi = result["phi"][0]
    end = _core.estimator_propagate(
        **env, config=tight, x0=x0, t0_s=t0_s, output_t_s=[t0_s + dt_s], **COILS
    )["x"][0]

    def propagate(x):
        out = _core.estimator_propagate(
            **env, config=tight, x0=x, t0_s=t0_s, output_t_s=[t0_s + dt_s], **COILS
        )
        return ominus(out["x"][0], end)

    fd = finite_differences(x0, propagate)
    scaled_a = phi / ERROR_SCALES[:, None] * ERROR_SCALES
    scaled_d = fd / ERROR_SCALES[:, None] * ERROR_SCALES
    column_scale = np.max(np.abs(scaled_a), axis=0)
    worst = np.max(np.abs(scaled_a - scaled_d) / column_scale)
    assert worst < (JACOBIAN_REL_TOL if dt_s <= 1.0 else TRANSITION_10_S_REL_TOL), worst
    decay = 1.0 if field_error_correlation_s is None else np.exp(-dt_s / field_error_correlation_s)
    field, calibration = slice(DX_B_ERR, DX_B_ERR + 3), slice(DX_B_ERR + 3, N_ERROR)
    x_field = slice(X_B_ERR, X_B_ERR + 3)
    np.testing.assert_allclose(phi[field, field], decay * np.eye(3), rtol=1e-15, atol=0)
    np.testing.assert_allclose(result["x"][0][x_field], decay * x0[x_field], rtol=1e-14)
    np.testing.assert_array_equal(phi[calibration, calibration], np.eye(N_ERROR - DX_B_ERR - 3))
    assert not phi[field, :DX_B_ERR].any() and not phi[field, calibration].any()
    assert not phi[:DX_B_ERR, field].any() and not phi[calibration, : DX_B_ERR + 3].any()


# --- SRIF against a covariance Kalman filter ---------------------------------------------------


def test_srif_updates_agree_with_a_covariance_kalman_filter():
    rng = np.random.default_rng(20_260_704)
    n, nw, p = 6, 2, 2
    a = rng.normal(size=(n, n))
    p_kf = a @ a.T + n * np.eye(n)
    x_kf = rng.normal(size=n)
    r = np.linalg.cholesky(np.linalg.inv(p_kf)).T
    z = r @ x_kf
    x_true = x_kf + rng.normal(size=n)
    worst_x = worst_p = 0.0
    for _ in range(30):
        phi = np.eye(n) + 0.1 * rng.normal(size=(n, n))
        g = rng.normal(size=(n, nw))
        q = np.diag(0.01 + 0.2 * rng.random(nw))
        x_true = phi @ x_true + g @ (np.sqrt(np.diag(q)) * rng.normal(size=nw))
        r, z, starred = _core.srif_time_update(r, z, phi, g, np.diag(1 / np.sqrt(np.diag(q))))
        assert starred.shape == (nw, nw + n + 1)
        x_kf = phi @ x_kf
        p_kf = phi @ p_kf @ phi.T + g @ q @ g.T

        h = rng.normal(size=(p, n))
        sigma = 0.3 + rng.random()
        y = h @ x_true + sigma * rng.normal(size=p)
        r, z, _ = _core.srif_measurement_update(r, z, h / sigma, y / sigma)
        s = h @ p_kf @ h.T + sigma**2 * np.eye(p)
        k = p_kf @ h.T @ np.linalg.inv(s)
        x_kf = x_kf + k @ (y - h @ x_kf)
        p_kf = (np.eye(n) - k @ h) @ p_kf
        p_kf = 0.5 * (p_kf + p_kf.T)

        x_srif = _core.srif_solve(r, z)
        p_srif = _core.srif_covariance(r)
        worst_x = max(worst_x, np.linalg.norm(x_srif - x_kf) / np.linalg.norm(x_kf))
        worst_p = max(worst_p, np.max(np.abs(p_srif - p_kf)) / np.max(np.abs(p_kf)))
    assert worst_x < STATE_REL_TOL, worst_x
    assert worst_p < COVARIANCE_REL_TOL, worst_p


# --- the filter through the binding ------------------------------------------------------------


def sensor_measurements(t, x, c):
    """Noise-free sun and magnetometer measurements of truth states x (N, 26) in numpy, as the
    binding's arrays (sun and mag rows at each time, sun first)."""
    n = len(t)
    a_body = attitude_matrix(x[:, 3:7])
    q_sun_full = quat_mul(x[:, X_Q_SUN : X_Q_SUN + 4], np.asarray(c["q_sun_body_nominal"], float))
    q_mag_full = quat_mul(x[:, X_Q_MAG : X_Q_MAG + 4], np.asarray(c["q_mag_body_nominal"], float))
    sun = sun_gcrs()
    s = np.einsum("nij,njk,k->ni", attitude_matrix(q_sun_full), a_body, sun)
    b = field_gcrs(t)
    bias = x[:, X_B_MAG : X_B_MAG + 3]
    y_mag = np.einsum("nij,njk,nk->ni", attitude_matrix(q_mag_full), a_body, b) + bias
    meas_t = np.repeat(t, 2)
    kind = np.tile([0, 1], n)
    value = np.zeros((2 * n, 3))
    value[0::2, 0] = np.arctan2(s[:, 0], s[:, 2])
    value[0::2, 1] = np.arctan2(s[:, 1], s[:, 2])
    value[1::2] = y_mag
    env = np.zeros((2 * n, 12))
    env[0::2, :3] = sun
    env[1::2, :3] = b
    return meas_t, kind, value, env


# An inertia element that is not estimated is pinned with this prior (the core's
# INERTIA_ERROR_OFF_SIGMA_KG_M2): tiny against any torque, and R0 stays finite.
INERTIA_OFF_SIGMA_KG_M2 = 1e-9


# Priors of the paper's states, beside which the optional ones are tested.
PRIOR_BASE = {
    "omega_sigma_rad_s": 3e-4,
    "attitude_sigma_rad": 0.03,
    "n_d_sigma_N_m": 1e-6,
    "k_e_sigma_N_m_s_T2": 1e4,
    "mag_misalignment_sigma_rad": 0.01,
    "mag_bias_sigma_nT": 300.0,
    "sun_misalignment_sigma_rad": 0.01,
    "hor_misalignment_sigma_rad": 0.01,
}


def test_inertia_error_prior():
    sigmas = [0.09, 0.1, 0.14, 0.001, 0.0, 0.001]
    base = PRIOR_BASE
    r0 = _core.a_priori_sqrt_info({**base, "inertia_sigma_kg_m2": sigmas})
    expected = [1.0 / s if s else 1.0 / INERTIA_OFF_SIGMA_KG_M2 for s in sigmas]
    block = slice(DX_D_INERTIA, DX_D_INERTIA + 6)
    np.testing.assert_allclose(np.diag(r0)[block], expected, rtol=1e-15)
    # Left out: every element pinned at the nominal, the rest of R0 unchanged.
    default = _core.a_priori_sqrt_info(base)
    np.testing.assert_allclose(np.diag(default)[block], 1.0 / INERTIA_OFF_SIGMA_KG_M2)
    np.testing.assert_array_equal(np.delete(np.diag(default), block), np.delete(np.diag(r0), block))
    with pytest.raises(ValueError, match=r"inertia_sigma_kg_m2'\] holds -0.1"):
        _core.a_priori_sqrt_info({**base, "inertia_sigma_kg_m2": [0.1, -0.1, 0, 0, 0, 0]})
    with pytest.raises(ValueError, match=r"inertia_sigma_kg_m2'\] has shape \[3\]"):
        _core.a_priori_sqrt_info({**base, "inertia_sigma_kg_m2": [0.1, 0.1, 0.1]})


# A CO2 height term that is not estimated is pinned with this prior (the core's
# CO2_HEIGHT_OFF_SIGMA_KM): a millimetre.
CO2_HEIGHT_OFF_SIGMA_KM = 1e-6


def test_co2_height_profile_prior():
    block = slice(DX_CO2_HEIGHT, DX_CO2_HEIGHT + 2)
    r0 = _core.a_priori_sqrt_info(
        {**PRIOR_BASE, "co2_height_bias_sigma_km": 3.0, "co2_height_latitude_sigma_km": 5.0}
    )
    np.testing.assert_allclose(np.diag(r0)[block], [1 / 3.0, 1 / 5.0], rtol=1e-15)
    # Left out or zero: pinned at zero, the rest of R0 unchanged.
    default = _core.a_priori_sqrt_info(PRIOR_BASE)
    half = _core.a_priori_sqrt_info({**PRIOR_BASE, "co2_height_bias_sigma_km": 3.0})
    np.testing.assert_allclose(np.diag(default)[block], 1.0 / CO2_HEIGHT_OFF_SIGMA_KM)
    np.testing.assert_allclose(np.diag(half)[block], [1 / 3.0, 1.0 / CO2_HEIGHT_OFF_SIGMA_KM])
    np.testing.assert_array_equal(np.delete(np.diag(default), block), np.delete(np.diag(r0), block))
    with pytest.raises(ValueError, match=r"co2_height_latitude_sigma_km'\] is -1"):
        _core.a_priori_sqrt_info({**PRIOR_BASE, "co2_height_latitude_sigma_km": -1.0})
    with pytest.raises(ValueError, match=r"co2_height_bias_sigma_km'\] is not a number"):
        _core.a_priori_sqrt_info({**PRIOR_BASE, "co2_height_bias_sigma_km": "3 km"})


def perturbed(x):
    x = np.array(x)
    dx = np.zeros(N_ERROR)
    dx[DX_THETA : DX_THETA + 3] = (
        np.radians(1.0) * np.array([0.6, -0.7, 0.4]) / np.linalg.norm([0.6, -0.7, 0.4])
    )
    dx[DX_OMEGA : DX_OMEGA + 3] = (
        1e-4 * np.array([-0.3, 0.8, 0.5]) / np.linalg.norm([-0.3, 0.8, 0.5])
    )
    return oplus(x, dx)


@pytest.fixture(scope="module")
def scenario():
    duration_s = 600.0
    env = grid(duration_s + 20.0)
    t = np.arange(0.0, duration_s + 1.0, 1.0)
    c = config()
    truth = _core.estimator_propagate(
        **env,
        config=config(integrator_rtol=1e-13),
        x0=truth_start(),
        t0_s=0.0,
        output_t_s=t,
        **COILS,
    )["x"]
    return env, t, c, truth, sensor_measurements(t, truth, c)


def run(scenario, meas, misalignment_deg=0.01, **kwargs):
    env, t, c, _, _ = scenario
    meas_t, kind, value, meas_env = meas
    return _core.estimator_run(
        **env,
        config=c,
        meas_t_s=meas_t,
        meas_kind=kind,
        meas_value=value,
        meas_env=meas_env,
        x0=perturbed(truth_start()),
        r0=priors(misalignment_deg),
        t0_s=0.0,
        output_t_s=t,
        **COILS,
        **kwargs,
    )


def skew3(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def test_reported_rate_sigma_is_the_body_axes_rates(scenario):
    # The filter works on the rate error δω = A(δq)ᵀ ω_true − ω_ref; the product's rate is in
    # body axes, whose error is δω + [ω x] δθ: its sigma carries the attitude's part.
    result = run(scenario, scenario[4])
    r = result.final_r
    p_filter = np.linalg.inv(r.T @ r)
    t = np.eye(N_ERROR)
    t[DX_OMEGA : DX_OMEGA + 3, DX_THETA : DX_THETA + 3] = skew3(result.final_x[0:3])
    p_body = t @ p_filter @ t.T
    sigma = result.sigma[-1]
    np.testing.assert_allclose(sigma, np.sqrt(np.diag(p_body)), rtol=COVARIANCE_REL_TOL)
    # ω x δθ at 0.126 rad/s moves the transverse sigmas by tens of percent here.
    sigma_filter = np.sqrt(np.diag(p_filter))
    assert np.all(np.abs(sigma[0:2] / sigma_filter[0:2] - 1.0) > 0.1)


RESIDUAL_COLUMNS = (
    "index",
    "t_s",
    "kind",
    "component",
    "sigma",
    "prefit",
    "postfit",
    "prefit_whitened",
    "innovation_sigma",
    "chi_square",
    "status",
    "horizon_rate_rad_s",
)


def test_closed_loop_converges_and_reports_its_layout(scenario):
    _, t, _, truth, meas = scenario
    result = run(scenario, meas, keep_record=True)
    n, rows = len(t), 5 * len(t)
    shapes = {
        "t_s": (n,),
        "x": (n, N_STATE),
        "sigma": (n, N_ERROR),
        "final_x": (N_STATE,),
        "final_r": (N_ERROR, N_ERROR),
    }
    for key in (
        "res_index",
        "res_t_s",
        "res_kind",
        "res_component",
        "res_sigma",
        "res_prefit",
        "res_postfit",
        "res_prefit_whitened",
        "res_innovation_sigma",
        "res_chi_square",
        "res_status",
        "res_horizon_rate_rad_s",
    ):
        shapes[key] = (rows,)
    steps = result.counts["time_updates"]
    shapes.update(
        {
            "record_t_start_s": (steps,),
            "record_t_end_s": (steps,),
            "record_phi_top": (steps, 6, 16),
            "record_phi_field": (steps,),
            "record_noise_span_s": (steps, 3),
            "record_starred": (3 * steps, 3 + N_ERROR + 1),
            "record_dx_hat": (steps, N_ERROR),
            "record_initial_dx_hat": (N_ERROR,),
            "record_relabeling_c": (steps, 3, 3),
            "record_noise_indices": (3,),
        }
    )
    arrays = {
        **{key: getattr(result, key) for key in ("t_s", "x", "sigma", "final_x", "final_r")},
        **_core.filter_record(result),
    }
    residuals = result.take_residuals()
    arrays.update({f"res_{name}": getattr(residuals, name) for name in RESIDUAL_COLUMNS})
    for key, shape in shapes.items():
        assert arrays[key].shape == shape, key
        assert arrays[key].flags.c_contiguous, key
        # The run's own arrays are read-only views; the record's are copies for this check.
        assert key.startswith("record_") or not arrays[key].flags.writeable, key
    np.testing.assert_array_equal(arrays["record_noise_indices"], [6, 7, 8])
    # The field-model error is off here: its transition is 1.
    np.testing.assert_array_equal(arrays["record_phi_field"], 1.0)
    assert np.all(residuals.status == 0)
    assert (
        result.counts["measurements_used"] == 2 * n and result.counts["measurements_rejected"] == 0
    )
    np.testing.assert_array_equal(residuals.kind[:5], [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(residuals.component[:5], [0, 1, 0, 1, 2])
    # Attitude error against the truth (the truth's own integration is tighter).
    q_est, q_true = result.x[:, 3:7], truth[:, 3:7]
    error_deg = _core.quat_angle_deg(q_est, q_true)
    assert error_deg[0] < 1.0
    assert np.max(error_deg[-100:]) < NOISE_FREE_ATTITUDE_DEG, np.max(error_deg[-100:])
    # The sigma of every element is positive; noise-free postfits are tiny against sigma.
    assert np.all(result.sigma > 0)
    late = residuals.t_s > 300
    assert np.max(np.abs(residuals.postfit[late] / residuals.sigma[late])) < 1e-2


# 10 s lumps over 1 s updates leave nine quiet updates in ten (fewer where a gap's pieces
# each start a lump).
QUIET_UPDATE_FRACTION = (0.8, 0.95)
# Lumped against per-update noise: the attitude within 2 % of its sigma, the sigmas within
# 10 % (measured 0.2 % and 2.5 % for the filter, 0.02 % and 7.4 % for the smoother).
LUMPED_ATTITUDE_SIGMAS = 0.02
LUMPED_SIGMA_RTOL = 0.1
# The smoother is never less certain than the filter, up to rounding.
SIGMA_ROUNDING = 1e-9


def test_process_noise_in_lumps_covers_the_arc_and_the_smoother_reads_it(scenario):
    env, t, c, _, meas = scenario

    def run_with(walks_interval_s, field_interval_s):
        return _core.estimator_run(
            **env,
            config={
                **c,
                "field_model_error_nT": 50.0,
                "process_noise_interval_s": walks_interval_s,
                "field_model_error_noise_interval_s": field_interval_s,
            },
            meas_t_s=meas[0],
            meas_kind=meas[1],
            meas_value=meas[2],
            meas_env=meas[3],
            x0=perturbed(truth_start()),
            r0=priors(0.01),
            t0_s=0.0,
            output_t_s=t,
            keep_record=True,
            **COILS,
        )

    every, lumped, mixed = run_with(0.0, 0.0), run_with(10.0, 10.0), run_with(2.0, 10.0)
    # Inputs: the three torque walks, then the three field-model error axes.
    every_record, lumped_record, mixed_record = (
        _core.filter_record(r) for r in (every, lumped, mixed)
    )
    np.testing.assert_array_equal(every_record["record_noise_indices"], [6, 7, 8, 16, 17, 18])
    step_s = every_record["record_t_end_s"] - every_record["record_t_start_s"]
    np.testing.assert_array_equal(
        every_record["record_noise_span_s"], np.repeat(step_s[:, None], 6, 1)
    )
    start, end = lumped_record["record_t_start_s"], lumped_record["record_t_end_s"]
    span = lumped_record["record_noise_span_s"][:, 0]
    np.testing.assert_array_equal(
        lumped_record["record_noise_span_s"], np.repeat(span[:, None], 6, 1)
    )
    noisy = span > 0
    # A lump at the first update and at every first update of a new 10 s span: the 1 s updates
    # between carry none, and the lumps cover the whole arc without overlap.
    assert noisy[0] and QUIET_UPDATE_FRACTION[0] < np.mean(~noisy) < QUIET_UPDATE_FRACTION[1]
    np.testing.assert_allclose(np.diff(start[noisy]), span[noisy][:-1], atol=1e-6)
    assert start[noisy][-1] + span[noisy][-1] >= end[-1]
    np.testing.assert_array_equal(span[noisy], np.maximum(10.0, (end - start)[noisy]))
    assert lumped_record["record_starred"].shape == (6 * noisy.sum(), 6 + N_ERROR + 1)
    # Two schedules: the walks every 2 s, the field error every 10 s, each covering the arc.
    walks, field = (
        mixed_record["record_noise_span_s"][:, 0],
        mixed_record["record_noise_span_s"][:, 3],
    )
    for lump_span, interval_s in ((walks, 2.0), (field, 10.0)):
        due = lump_span > 0
        np.testing.assert_array_equal(lump_span[due], np.maximum(interval_s, step_s[due]))
        np.testing.assert_allclose(np.diff(start[due]), lump_span[due][:-1], atol=1e-6)
    assert np.sum(field > 0) < 0.3 * np.sum(walks > 0)
    # The record keeps the starred rows of the inputs that carried noise. At a step where only
    # the walks' lump was due the rows kept are zero in the field inputs' noise columns, so
    # the field inputs' rows left out ([e_j | 0 | 0]) are coupled to nothing.
    starred = mixed_record["record_starred"]
    rows_per_step = 3 * (walks > 0) + 3 * (field > 0)
    assert starred.shape == (rows_per_step.sum(), 6 + N_ERROR + 1)
    first_row = np.concatenate([[0], np.cumsum(rows_per_step)[:-1]])
    walks_only = (walks > 0) & ~(field > 0)
    kept = np.concatenate([np.arange(row, row + 3) for row in first_row[walks_only]])
    np.testing.assert_array_equal(starred[kept][:, 3:6], 0.0)
    assert np.all(np.abs(starred[kept][:, 6:]).max(axis=1) > 0)
    # The same model to a small part of its uncertainty: filter and smoother within 2 % of a
    # sigma of the run with noise at every update and their sigmas within 10 % (measured: 0.2 %
    # and 2.5 % for the filter, 0.02 % and 7.4 % for the smoother; the walks are slow against a
    # 10 s span), and the smoother never less certain than the filter.
    smoothed = {id(r): r.smooth() for r in (every, lumped, mixed)}
    for run in (lumped, mixed):
        for a, b in ((every, run), (smoothed[id(every)], smoothed[id(run)])):
            difference_deg = _core.quat_angle_deg(a.x[:, 3:7], b.x[:, 3:7])
            sigma_deg = np.degrees(np.linalg.norm(a.sigma[:, 3:6], axis=1))
            assert np.max(difference_deg / sigma_deg) < LUMPED_ATTITUDE_SIGMAS
            np.testing.assert_allclose(b.sigma[:, 3:6], a.sigma[:, 3:6], rtol=LUMPED_SIGMA_RTOL)
        assert np.all(smoothed[id(run)].sigma[:, :6] <= run.sigma[:, :6] * (1 + SIGMA_ROUNDING))


def test_a_grossly_wrong_measurement_is_rejected_and_the_rest_unaffected(scenario):
    meas_t, kind, value, env = scenario[4]
    bad_row = int(np.flatnonzero((meas_t == 200.0) & (kind == 1))[0])
    bad_value = value.copy()
    bad_value[bad_row, 0] += 5_000.0
    with_bad = run(scenario, (meas_t, kind, bad_value, env), misalignment_deg=1.0)
    keep = np.arange(len(meas_t)) != bad_row
    without = run(
        scenario, (meas_t[keep], kind[keep], value[keep], env[keep]), misalignment_deg=1.0
    )
    bad_residuals, good_residuals = with_bad.take_residuals(), without.take_residuals()
    rows = bad_residuals.index == bad_row
    assert rows.sum() == 3
    np.testing.assert_array_equal(bad_residuals.status[rows], 1)
    assert np.all(bad_residuals.chi_square[rows] > 1e3)
    assert with_bad.counts["measurements_rejected"] == 1
    np.testing.assert_array_equal(with_bad.x, without.x)
    np.testing.assert_array_equal(with_bad.sigma, without.sigma)
    np.testing.assert_array_equal(bad_residuals.postfit[~rows], good_residuals.postfit)


def test_triad_and_rate_from_fixes():
    rng = np.random.default_rng(20_260_705)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    a = attitude_matrix(q)
    sun = sun_gcrs()
    b = np.array([0.2, -0.5, 0.8]) * 25_000.0
    q_got, cov = _core.triad(a @ sun, sun, a @ b, b)
    assert cov is None
    assert _core.quat_angle_deg(q_got, q) < 1e-10
    q_got, cov = _core.triad(a @ sun, sun, a @ b, b, np.radians(0.02), np.radians(0.2))
    assert cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(cov) > 0)
    omega = np.array([0.003, -0.002, SPIN_RAD_S])
    q2 = quat_mul(from_rotvec(omega * 4.0), q)
    np.testing.assert_allclose(_core.rate_from_fixes(q, 1.0, q2, 5.0), omega, atol=1e-14)
    with pytest.raises(ValueError, match="deg apart"):
        _core.triad(sun, sun, sun * 2, b)


def test_layout_names():
    layout = _core.schema()
    assert len(layout["state_names"]) == N_STATE and len(layout["error_names"]) == N_ERROR
    field_names = ["b_err_x_gcrs_nT", "b_err_y_gcrs_nT", "b_err_z_gcrs_nT"]
    assert layout["state_names"][X_B_ERR : X_B_ERR + 3] == field_names
    assert layout["error_names"][DX_B_ERR : DX_B_ERR + 3] == field_names
    assert layout["state_names"][3] == "q_w_body_gcrs"
    assert layout["error_names"][DX_B_MAG] == "b_mag_x_nT"
    assert layout["rejection_reasons"][:2] == ["", "gate"]
    assert layout["measurement_kinds"] == ["sun", "mag", "horizon", "sighting"]


def test_the_gil_is_released_while_the_filter_runs(scenario):
    counter = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            counter[0] += 1

    worker = threading.Thread(target=spin)
    worker.start()
    try:
        time.sleep(0.01)
        before = counter[0]
        run(scenario, scenario[4])
        during = counter[0] - before
    finally:
        stop.set()
        worker.join()
    # Holding the GIL would freeze the counter for the whole call.
    assert during > 1000, during


# --- refused input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"mass_kg": 113.0}, "unknown key 'mass_kg'"),
        ({"sun_sigma_rad": -1.0}, "sun_sigma_rad is -1"),
        ({"sun_sigma_rad": "small"}, r"config\['sun_sigma_rad'\] is not a number"),
        ({"q_mag_body_nominal": [1.0, 0.1, 0.0, 0.0]}, "q_mag_body_nominal has norm"),
        ({"q_hor_body_nominal": [1.0, 0.0, 0.0]}, r"q_hor_body_nominal'\] has shape \(3,\)"),
        ({"gate_probability": 1.0}, "gate_probability is 1"),
        ({"inertia_body_kg_m2": np.eye(2)}, r"inertia_body_kg_m2'\] has shape \(2, 2\)"),
        ({"inertia_body_kg_m2": np.diag([1.0, -2.0, 3.0])}, "expected all positive"),
    ],
)
def test_bad_config_raises_value_error(changes, match):
    with pytest.raises(ValueError, match=match):
        _core.magnetometer_model(truth_start(), [1.0, 2.0, 3.0], config(**changes))


def test_missing_config_key_is_named():
    c = config()
    del c["co2_height_km"]
    with pytest.raises(ValueError, match="missing the key 'co2_height_km'"):
        _core.sun_sensor_model(truth_start(), sun_gcrs(), c)


def test_bad_measurements_and_states_raise_value_error(scenario):
    meas_t, kind, value, env = scenario[4]
    bad_kind = kind.astype(float)
    bad_kind[3] = 0.5
    with pytest.raises(ValueError, match=r"meas_kind\[3\] is 0.5"):
        run(scenario, (meas_t, bad_kind, value, env))
    horizon_kind = kind.copy()
    horizon_kind[1] = 2
    with pytest.raises(ValueError, match=r"meas_value\[1, 0\] is .* expected \+1"):
        run(scenario, (meas_t, horizon_kind, value, env))
    unsorted = meas_t.copy()
    unsorted[[0, 10]] = unsorted[[10, 0]]
    with pytest.raises(ValueError, match="non-decreasing"):
        run(scenario, (unsorted, kind, value, env))
    with pytest.raises(ValueError, match=r"meas_env has shape \(1202, 3\)"):
        run(scenario, (meas_t, kind, value, env[:, :3]))
    with pytest.raises(ValueError, match="x has shape"):
        _core.sun_sensor_model(np.zeros(25), sun_gcrs(), config())
    x = truth_start()
    x[X_Q_MAG] = 2.0
    with pytest.raises(ValueError, match=r"x\[20:24\].* has norm"):
        _core.sun_sensor_model(x, sun_gcrs(), config())
    with pytest.raises(ValueError, match="Sun is behind the sun sensor"):
        _core.sun_sensor_model(truth_start(), -sun_gcrs(), config())
    with pytest.raises(ValueError, match="missing the key 'attitude_sigma_rad'"):
        _core.a_priori_sqrt_info({"omega_sigma_rad_s": 1.0})
