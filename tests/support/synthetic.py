"""Numpy references written apart from the core, and the synthetic world of the binding tests.

The quaternion algebra follows docs/conventions.md (scalar first, passive, A(p ⊗ q) = A(p) A(q))
without calling the core. The world is closed-form: a circular 740 km orbit at 69.8 deg, the
Sun 10 deg from the orbit plane, a centred dipole 10 deg off the axis of a uniformly rotating
Earth, and an ALEXIS-like spinner with the estimator's configuration, a truth start and priors
(docs/models/estimator.md gives the state's layout)."""

import numpy as np

from attrecon import _core

SPIN_RAD_S = 2 * np.pi / 50.0
MU_KM3_S2 = 398_600.4418
EARTH_RADIUS_KM = 6378.137
ORBIT_RADIUS_KM = EARTH_RADIUS_KM + 740.0
EARTH_RATE_RAD_S = 7.292115e-5
INCLINATION_RAD = np.radians(69.8)
# The default scenario's nominal inertia: diag(9, 10, 14) kg m^2, products of 0.1 kg m^2.
NOMINAL_INERTIA = np.array([[9.0, 0.1, 0.1], [0.1, 10.0, 0.1], [0.1, 0.1, 14.0]])
# The estimator's reference state (37 numbers) and error state (33).
N_ERROR = 33
N_STATE = 37
# Error-state offsets.
DX_OMEGA, DX_THETA, DX_N_D, DX_K_E, DX_D_INERTIA, DX_B_ERR = 0, 3, 6, 9, 10, 16
DX_THETA_MAG, DX_B_MAG, DX_THETA_SUN, DX_THETA_HOR, DX_CO2_HEIGHT = 19, 22, 25, 28, 31
# Reference-state offsets.
X_D_INERTIA, X_B_ERR, X_Q_MAG, X_B_MAG, X_Q_SUN, X_Q_HOR, X_CO2_HEIGHT = 11, 17, 20, 24, 27, 31, 35
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


# --- quaternion algebra ----------------------------------------------------------------------


def quat_mul(p, q):
    """p ⊗ q with A(p ⊗ q) = A(p) A(q): scalar pw qw - pv.qv, vector pw qv + qw pv - pv x qv;
    (4,) or (N, 4) each."""
    pw, pv = p[..., 0], p[..., 1:]
    qw, qv = q[..., 0], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, axis=-1)
    v = pw[..., None] * qv + qw[..., None] * pv - np.cross(pv, qv)
    return np.concatenate([w[..., None], v], axis=-1)


def conj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def attitude_matrix(q):
    """A(q) = (w^2 - v.v) I + 2 v v^T - 2 w [v x]: (3, 3) for a (4,) q, (N, 3, 3) for (N, 4)."""
    q = np.asarray(q, float)
    w, v = q[..., 0], q[..., 1:]
    skew = np.zeros((*q.shape[:-1], 3, 3))
    skew[..., 0, 1], skew[..., 0, 2] = -v[..., 2], v[..., 1]
    skew[..., 1, 0], skew[..., 1, 2] = v[..., 2], -v[..., 0]
    skew[..., 2, 0], skew[..., 2, 1] = -v[..., 1], v[..., 0]
    return (
        (w**2 - np.sum(v * v, axis=-1))[..., None, None] * np.eye(3)
        + 2.0 * v[..., :, None] * v[..., None, :]
        - 2.0 * w[..., None, None] * skew
    )


def from_rotvec(theta):
    angle = np.linalg.norm(theta)
    if angle == 0.0:
        return IDENTITY.copy()
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * theta / angle])


def to_rotvec(q):
    q = q if q[0] >= 0 else -q
    s = np.linalg.norm(q[1:])
    if s == 0.0:
        return np.zeros(3)
    return q[1:] * 2 * np.arctan2(s, q[0]) / s


def rotation_deg(angle_deg, axis):
    """The rotation by angle_deg about the direction of axis (normalized here)."""
    axis = np.asarray(axis, float)
    return from_rotvec(np.radians(angle_deg) * axis / np.linalg.norm(axis))


# --- the synthetic world ---------------------------------------------------------------------


def orbit(t_s):
    """Circular 740 km orbit: position (km) and velocity (km/s), GCRS, (N, 3) each."""
    n = np.sqrt(MU_KM3_S2 / ORBIT_RADIUS_KM**3)
    u = n * np.asarray(t_s, float)
    p = np.array([1.0, 0.0, 0.0])
    q = np.array([0.0, np.cos(INCLINATION_RAD), np.sin(INCLINATION_RAD)])
    r = ORBIT_RADIUS_KM * (np.cos(u)[:, None] * p + np.sin(u)[:, None] * q)
    v = ORBIT_RADIUS_KM * n * (-np.sin(u)[:, None] * p + np.cos(u)[:, None] * q)
    return r, v


def gcrs_to_itrs(t_s):
    """The Earth turning uniformly about GCRS z from 0.3 rad at t = 0: (N, 3, 3)."""
    angle = 0.3 + EARTH_RATE_RAD_S * np.asarray(t_s, float)
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros((len(angle), 3, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1], m[:, 2, 2] = c, s, -s, c, 1.0
    return m


def field_gcrs(t_s):
    """A centred dipole 10 deg from the ITRS z axis (30 000 nT at the equator), in GCRS (nT)."""
    r, _ = orbit(t_s)
    m = gcrs_to_itrs(t_s)
    r_itrs = np.einsum("nij,nj->ni", m, r)
    axis = -np.array([np.sin(np.radians(10)), 0.0, np.cos(np.radians(10))])
    dist = np.linalg.norm(r_itrs, axis=1, keepdims=True)
    r_hat = r_itrs / dist
    b_itrs = (3 * (r_hat @ axis)[:, None] * r_hat - axis) * 30_000.0 * (EARTH_RADIUS_KM / dist) ** 3
    return np.einsum("nji,nj->ni", m, b_itrs)


def sun_gcrs():
    """The Sun's direction, fixed: 10 deg from the orbit plane, 30 deg along it."""
    p = np.array([1.0, 0.0, 0.0])
    q = np.array([0.0, np.cos(INCLINATION_RAD), np.sin(INCLINATION_RAD)])
    beta, lam = np.radians(10.0), np.radians(30.0)
    s = np.cos(beta) * (np.cos(lam) * p + np.sin(lam) * q) + np.sin(beta) * np.cross(p, q)
    return s / np.linalg.norm(s)


def grid(t_end_s, step_s=10.0):
    """The estimator's environment grid columns up to past t_end_s (rates by a fine central
    difference)."""
    t = np.arange(int(np.ceil(t_end_s / step_s)) + 2) * step_s
    r, v = orbit(t)
    dt = 1e-3
    return {
        "grid_t0_s": 0.0,
        "grid_step_s": step_s,
        "r_gcrs_km": r,
        "v_gcrs_km_s": v,
        "b_gcrs_nT": field_gcrs(t),
        "b_rate_gcrs_nT_s": (field_gcrs(t + dt) - field_gcrs(t - dt)) / (2 * dt),
    }


# --- the estimator's spacecraft --------------------------------------------------------------


def state(
    q,
    omega,
    n_d=(0, 0, 0),
    k_e=0.0,
    q_mag=None,
    b_mag=(0, 0, 0),
    q_sun=None,
    q_hor=None,
    b_err=(0, 0, 0),
    d_inertia=(0, 0, 0, 0, 0, 0),
    co2_height=(0, 0),
):
    """The 37-number reference state; a mounting left out is aligned."""
    return np.concatenate(
        [
            omega,
            q,
            n_d,
            [k_e],
            d_inertia,
            b_err,
            IDENTITY if q_mag is None else q_mag,
            b_mag,
            IDENTITY if q_sun is None else q_sun,
            IDENTITY if q_hor is None else q_hor,
            co2_height,
        ]
    ).astype(float)


def mounting_from_line_of_sight(los):
    """q_sensor_body with sensor +z along the body direction los, sensor +x towards body +z."""
    z = np.asarray(los, float) / np.linalg.norm(los)
    x = np.array([0.0, 0.0, 1.0]) - z[2] * z
    x /= np.linalg.norm(x)
    return _core.dcm_to_quat(np.array([x, np.cross(z, x), z]))


def config(**changes):
    """The estimator's configuration with the field-model error off and the process noise at
    every time update (the spacecraft file's defaults differ); `changes` replace keys."""
    c = {
        "inertia_body_kg_m2": NOMINAL_INERTIA,
        "q_sun_body_nominal": [1.0, 0.0, 0.0, 0.0],
        "q_mag_body_nominal": from_rotvec(np.array([0.0, 0.0, 0.3])),
        "q_hor_body_nominal": mounting_from_line_of_sight([1.0, 0.0, 0.0]),
        "sun_sigma_rad": np.radians(0.02),
        "mag_sigma_nT": 70.0,
        "horizon_timing_sigma_s": 0.005,
        "co2_height_km": 40.0,
        "co2_height_error_km": 3.0,
        "disturbance_torque_random_walk_N_m_per_sqrt_s": 1e-9,
        "field_model_error_nT": 0.0,
        "process_noise_interval_s": 0.0,
        "field_model_error_noise_interval_s": 0.0,
    }
    c.update(changes)
    return c


def truth_start(
    offset_axis=(1.0, 0.4, 0.0),
    mag_axis=(0.3, -1.0, 0.2),
    sun_axis=(1.0, 1.0, 0.1),
    hor_axis=(-0.2, 0.5, 1.0),
):
    """Body +z 1.5 deg from the Sun (turned about offset_axis from alignment), spinning at
    2π/50 s with nutation, eddy currents, a small disturbance, a magnetometer bias, and the
    magnetometer, sun and horizon sensors misaligned by 0.5, 0.25 and 0.3 deg about the axes
    given (None: aligned). No inertia error, field-model error or CO2 height error."""
    sun = sun_gcrs()
    x_axis = np.cross(sun, [0.0, 0.0, 1.0])
    x_axis /= np.linalg.norm(x_axis)
    aligned = _core.dcm_to_quat(np.array([x_axis, np.cross(sun, x_axis), sun]))
    return state(
        quat_mul(rotation_deg(1.5, offset_axis), aligned),
        [0.002, -0.001, SPIN_RAD_S],
        [4e-8, -2.5e-8, 1e-8],
        2e4,
        rotation_deg(0.5, mag_axis),
        [120.0, -80.0, 200.0],
        rotation_deg(0.25, sun_axis),
        None if hor_axis is None else rotation_deg(0.3, hor_axis),
    )


def priors(misalignment_deg=0.01):
    """The a-priori square-root information: misalignment_deg on every misalignment (0.01 deg
    fixes the attitude gauge: a common rotation of the body and the sensors is otherwise seen
    only through the dynamics)."""
    return _core.a_priori_sqrt_info(
        {
            "omega_sigma_rad_s": 3e-4,
            "attitude_sigma_rad": np.radians(2.0),
            "n_d_sigma_N_m": 1e-6,
            "k_e_sigma_N_m_s_T2": 1e4,
            "mag_misalignment_sigma_rad": np.radians(misalignment_deg),
            "mag_bias_sigma_nT": [300.0, 300.0, 300.0],
            "sun_misalignment_sigma_rad": np.radians(misalignment_deg),
            "hor_misalignment_sigma_rad": np.radians(misalignment_deg),
        }
    )
