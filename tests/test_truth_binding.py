"""The truth dynamics through the binding, attrecon._core.truth_propagate, against numpy
formulas written separately: invariants of the free body, eddy-current decay, each reported
torque at the output states, the coil schedule, the result's layout and refused input."""

import threading
import time

import numpy as np
import pytest

from attrecon import _core
from support.synthetic import (
    EARTH_RADIUS_KM,
    EARTH_RATE_RAD_S,
    MU_KM3_S2,
    NOMINAL_INERTIA,
    SPIN_RAD_S,
    attitude_matrix,
)

DAY_S = 86_400.0
TORQUES = (
    "gravity_gradient",
    "eddy_current",
    "residual_dipole",
    "aerodynamic",
    "solar_pressure",
    "coil",
)
# The core's torque formulas against numpy's: products of a few terms, a few ulps.
TORQUE_REL_TOL = 1e-12


def params(torques=TORQUES, inertia=NOMINAL_INERTIA, **changes):
    p = {
        "inertia_body_kg_m2": inertia,
        "eddy_coefficient_N_m_s_T2": 2.0e4,
        "residual_dipole_body_A_m2": [0.02, -0.01, 0.05],
        "drag_coefficient": 2.2,
        "area_m2": 0.8,
        "centre_of_pressure_body_m": [0.02, 0.01, 0.05],
        "windmill_torque_N_m": 2e-7,
        "torques": list(torques),
    }
    p.update(changes)
    return p


def environment(t_end_s, step_s=10.0, field=None):
    """Grid columns of a circular 745 km orbit at 69.8 deg with the Sun in its plane, a centred
    dipole field (or ``field(t) -> (M, 3)`` nT), a density varying along the orbit and a
    cylindrical shadow with a linear 60 km penumbra. Rates by a fine central difference."""
    t = np.arange(int(np.ceil(t_end_s / step_s)) + 1) * step_s
    radius_km = EARTH_RADIUS_KM + 745.0
    n_rad_s = np.sqrt(MU_KM3_S2 / radius_km**3)
    inc = np.radians(69.8)
    earth_rate = np.array([0.0, 0.0, EARTH_RATE_RAD_S])

    def sample(t):
        u = n_rad_s * t
        r_hat = np.stack([np.cos(u), np.sin(u) * np.cos(inc), np.sin(u) * np.sin(inc)], axis=1)
        r = radius_km * r_hat
        v = (
            radius_km
            * n_rad_s
            * np.stack([-np.sin(u), np.cos(u) * np.cos(inc), np.cos(u) * np.sin(inc)], axis=1)
        )
        v_air = v - np.cross(earth_rate, r)
        if field is None:
            m_hat = np.array([0.0, 0.0, -1.0])
            b = (3.0 * (r_hat @ m_hat)[:, None] * r_hat - m_hat) * (
                30_000.0 * (EARTH_RADIUS_KM / radius_km) ** 3
            )
        else:
            b = field(t)
        rho = 1e-13 * (1.0 + 0.3 * np.sin(u))
        along = r[:, 0]
        off_axis = np.linalg.norm(r[:, 1:], axis=1)
        lit = np.where(
            along > 0.0, 1.0, np.clip((off_axis - EARTH_RADIUS_KM) / 60.0 + 0.5, 0.0, 1.0)
        )
        return r, v, v_air, b, rho, lit

    dt = 1e-3
    r, v, v_air, b, rho, lit = sample(t)
    _, v_p, v_air_p, b_p, rho_p, _ = sample(t + dt)
    _, v_m, v_air_m, b_m, rho_m, _ = sample(t - dt)
    return {
        "grid_t0_s": 0.0,
        "grid_step_s": step_s,
        "r_gcrs_km": r,
        "v_gcrs_km_s": v,
        "a_gcrs_km_s2": (v_p - v_m) / (2 * dt),
        "v_air_gcrs_km_s": v_air,
        "v_air_rate_gcrs_km_s2": (v_air_p - v_air_m) / (2 * dt),
        "b_gcrs_nT": b,
        "b_rate_gcrs_nT_s": (b_p - b_m) / (2 * dt),
        "density_kg_m3": rho,
        "density_rate_kg_m3_s": (rho_p - rho_m) / (2 * dt),
        "illuminated_fraction": lit,
    }


def propagate(env, p, q0, omega0, out, **kwargs):
    return _core.truth_propagate(
        **env,
        params=p,
        q0_body_gcrs=q0,
        omega0_body_rad_s=omega0,
        output_t_s=out,
        **kwargs,
    )


def hermite(env, name, rate_name, t):
    """The cubic Hermite of a grid column ((M, 3) or (M,)) at times t, from the basis."""
    h = env["grid_step_s"]
    values, rates = np.asarray(env[name]), np.asarray(env[rate_name])
    if values.ndim == 1:
        return hermite(
            {**env, name: values[:, None], rate_name: rates[:, None]}, name, rate_name, t
        )[:, 0]
    x = (t - env["grid_t0_s"]) / h
    k = np.clip(np.floor(x).astype(int), 0, len(values) - 2)
    s = (x - k)[:, None]
    return (
        (2 * s**3 - 3 * s**2 + 1) * values[k]
        + (s**3 - 2 * s**2 + s) * h * rates[k]
        + (-2 * s**3 + 3 * s**2) * values[k + 1]
        + (s**3 - s**2) * h * rates[k + 1]
    )


@pytest.fixture(scope="module")
def short_run():
    # Into the shadow, which starts about 1940 s after the start.
    env = environment(2400.0)
    q0 = np.array([0.5, 0.5, -0.5, 0.5])
    out = np.arange(0.0, 2400.0, 3.0)
    result = propagate(env, params(), q0, [0.001, -0.002, SPIN_RAD_S], out)
    return env, out, result


def test_result_layout(short_run):
    _, out, result = short_run
    n = len(out)
    np.testing.assert_array_equal(result["t_s"], out)
    shapes = {"q_body_gcrs": (n, 4), "omega_body_rad_s": (n, 3)}
    shapes.update({f"torque_{name}_body_N_m": (n, 3) for name in TORQUES})
    for key, shape in shapes.items():
        array = result[key]
        assert array.shape == shape, key
        assert array.dtype == np.float64, key
        assert array.flags.c_contiguous, key
    q = result["q_body_gcrs"]
    assert np.all(q[:, 0] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-15)
    for key in ("steps_accepted", "steps_rejected", "derivative_evaluations"):
        assert isinstance(result[key], int) and result[key] >= 0
    assert result["steps_accepted"] > 0
    assert set(result) == set(shapes) | {
        "t_s",
        "steps_accepted",
        "steps_rejected",
        "derivative_evaluations",
    }


def test_reported_torques_are_the_formulas_at_the_output_states(short_run):
    env, out, result = short_run
    a = attitude_matrix(result["q_body_gcrs"])
    omega = result["omega_body_rad_s"]
    r_body_m = np.einsum("nij,nj->ni", a, hermite(env, "r_gcrs_km", "v_gcrs_km_s", out)) * 1e3
    b_body_T = np.einsum("nij,nj->ni", a, hermite(env, "b_gcrs_nT", "b_rate_gcrs_nT_s", out))
    b_body_T *= 1e-9
    v_body_m_s = (
        np.einsum("nij,nj->ni", a, hermite(env, "v_air_gcrs_km_s", "v_air_rate_gcrs_km_s2", out))
        * 1e3
    )
    rho = hermite(env, "density_kg_m3", "density_rate_kg_m3_s", out)
    grid_t_s = env["grid_t0_s"] + env["grid_step_s"] * np.arange(len(env["r_gcrs_km"]))
    lit = np.interp(out, grid_t_s, env["illuminated_fraction"])

    r = np.linalg.norm(r_body_m, axis=1, keepdims=True)
    n = r_body_m / r
    gg = 3 * 3.986004418e14 / r**3 * np.cross(n, n @ NOMINAL_INERTIA.T)
    eddy = 2.0e4 * np.cross(np.cross(omega, b_body_T), b_body_T)
    residual = np.cross([0.02, -0.01, 0.05], b_body_T)
    # F = -1/2 ρ C_d A |v| v with C_d = 2.2, A = 0.8 m^2.
    drag_per_m_s = 0.5 * rho * 2.2 * 0.8 * np.linalg.norm(v_body_m_s, axis=1)
    force = -drag_per_m_s[:, None] * v_body_m_s
    aero = np.cross([0.02, 0.01, 0.05], force)
    srp = np.zeros_like(gg)
    srp[:, 2] = lit * 2e-7
    for name, expected in [
        ("gravity_gradient", gg),
        ("eddy_current", eddy),
        ("residual_dipole", residual),
        ("aerodynamic", aero),
        ("solar_pressure", srp),
    ]:
        got = result[f"torque_{name}_body_N_m"]
        scale = np.linalg.norm(expected, axis=1)
        assert np.all(np.linalg.norm(got - expected, axis=1) <= TORQUE_REL_TOL * scale), name
    np.testing.assert_array_equal(result["torque_coil_body_N_m"], 0.0)
    # The orbit goes through the shadow: the windmill torque is seen on and off.
    assert srp[:, 2].max() == 2e-7 and srp[:, 2].min() == 0.0


def test_free_body_conserves_momentum_and_energy_for_a_day():
    env = environment(DAY_S, step_s=600.0)
    rng = np.random.default_rng(20_260_613)
    q0 = rng.normal(size=4)
    q0 /= np.linalg.norm(q0)
    omega0 = np.array([0.01, -0.006, SPIN_RAD_S])
    out = np.arange(0.0, DAY_S + 1.0, 1.0)
    result = propagate(env, params(torques=()), q0, omega0, out)
    omega = result["omega_body_rad_s"]
    h_body = omega @ NOMINAL_INERTIA.T
    h_gcrs = np.einsum("nji,nj->ni", attitude_matrix(result["q_body_gcrs"]), h_body)
    energy = 0.5 * np.sum(omega * h_body, axis=1)
    h_drift = np.max(np.linalg.norm(h_gcrs - h_gcrs[0], axis=1)) / np.linalg.norm(h_gcrs[0])
    e_drift = np.max(np.abs(energy - energy[0])) / energy[0]
    assert h_drift < 1e-10, h_drift
    assert e_drift < 1e-10, e_drift
    for name in TORQUES:
        np.testing.assert_array_equal(result[f"torque_{name}_body_N_m"], 0.0)


def test_eddy_current_decay_matches_the_averaged_rate():
    # |b| = 30 000 nT at 60 deg from the spin axis (GCRS z = body z at the start), two orbits.
    psi = np.radians(60.0)
    b = 30_000.0 * np.array([np.sin(psi), 0.0, np.cos(psi)])
    env = environment(12_000.0, field=lambda t: np.tile(b, (len(t), 1)))
    out = np.arange(0.0, 12_001.0, 10.0)
    inertia = np.diag([9.0, 10.0, 14.0])
    result = propagate(
        env,
        params(torques=["eddy_current"], inertia=inertia),
        [1, 0, 0, 0],
        [0, 0, SPIN_RAD_S],
        out,
    )
    omega_z = result["omega_body_rad_s"][:, 2]
    # dω_z/dt = -k_e |b_perp|^2 ω_z / I_zz with |b_perp| = |b| sin ψ held at its start value.
    rate_per_s = 2.0e4 * (30_000e-9 * np.sin(psi)) ** 2 / 14.0
    predicted = SPIN_RAD_S * (1 - np.exp(-rate_per_s * out[-1]))
    measured = SPIN_RAD_S - omega_z[-1]
    assert abs(measured / predicted - 1) < 0.05
    assert 0.005 < measured / SPIN_RAD_S < 0.02  # about 1 % in two orbits


def test_coil_schedule_switches_the_torque():
    env = environment(700.0)
    m1, m2 = np.array([0.0, 2.0, 0.0]), np.array([-1.5, 0.0, 0.5])
    out = np.arange(0.0, 601.0, 1.0)
    result = propagate(
        env,
        params(torques=["coil", "eddy_current"]),
        [1, 0, 0, 0],
        [0.001, 0, SPIN_RAD_S],
        out,
        coil_t_s=[100.0, 250.5, 400.0],
        coil_dipole_body_A_m2=[m1, m2, [0, 0, 0]],
    )
    dipole = np.zeros((len(out), 3))
    dipole[(out >= 100.0) & (out < 250.5)] = m1
    dipole[(out >= 250.5) & (out < 400.0)] = m2
    b_body_T = (
        np.einsum(
            "nij,nj->ni",
            attitude_matrix(result["q_body_gcrs"]),
            hermite(env, "b_gcrs_nT", "b_rate_gcrs_nT_s", out),
        )
        * 1e-9
    )
    expected = np.cross(dipole, b_body_T)
    got = result["torque_coil_body_N_m"]
    assert np.all(
        np.linalg.norm(got - expected, axis=1) <= TORQUE_REL_TOL * np.linalg.norm(expected, axis=1)
    )
    assert np.ptp(result["omega_body_rad_s"][:, 0]) > 1e-5


def test_the_gil_is_released_while_integrating():
    env = environment(DAY_S)
    out = np.arange(0.0, DAY_S + 1.0, 1.0)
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
        propagate(env, params(), [1, 0, 0, 0], [0, 0, SPIN_RAD_S], out)
        during = counter[0] - before
    finally:
        stop.set()
        worker.join()
    # Holding the GIL would freeze the counter for the whole call (~0.1 s).
    assert during > 1000, during


# --- refused input -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_env():
    return environment(100.0)


def call(env, p=None, q0=(1, 0, 0, 0), omega0=(0, 0, SPIN_RAD_S), out=(0.0, 10.0), **kwargs):
    return propagate(env, params() if p is None else p, q0, omega0, out, **kwargs)


@pytest.mark.parametrize(
    ("p", "match"),
    [
        ({k: v for k, v in params().items() if k != "area_m2"}, "missing the key 'area_m2'"),
        ({**params(), "mass_kg": 113.0}, "unknown key 'mass_kg'"),
        (params(torques=["gravity_gradient", "magic"]), "unknown torque 'magic'"),
        ({**params(), "torques": "coil"}, r"params\['torques'\] is a single string"),
        (params(inertia=np.eye(2)), r"inertia_body_kg_m2'\] has shape \(2, 2\)"),
        (params(eddy_coefficient_N_m_s_T2=-1.0), "eddy_coefficient_N_m_s_T2 is -1"),
        (params(eddy_coefficient_N_m_s_T2="big"), "eddy_coefficient_N_m_s_T2'] is not a number"),
        (params(inertia=NOMINAL_INERTIA + np.triu(np.ones((3, 3)), 1)), "symmetric"),
        (params(inertia=np.diag([1.0, 2.0, 14.0])), "at most the sum of the other two"),
        (params(inertia=np.diag([9.0, -10.0, 14.0])), "expected all positive"),
        (params(centre_of_pressure_body_m=[0.0, 0.0]), r"centre_of_pressure_body_m'\] has shape"),
        (params(residual_dipole_body_A_m2=[0, np.nan, 0]), "residual_dipole_body_A_m2 is"),
    ],
)
def test_bad_parameters_raise_value_error(small_env, p, match):
    with pytest.raises(ValueError, match=match):
        call(small_env, p)


def test_bad_states_times_and_tolerances_raise_value_error(small_env):
    with pytest.raises(ValueError, match="q0_body_gcrs has norm"):
        call(small_env, q0=(1.0, 0.01, 0, 0))
    with pytest.raises(ValueError, match=r"q0_body_gcrs has shape \(3,\)"):
        call(small_env, q0=(1.0, 0, 0))
    with pytest.raises(ValueError, match=r"omega0_body_rad_s has shape"):
        call(small_env, omega0=(0.0, 0.1))
    with pytest.raises(ValueError, match="before"):
        call(small_env, out=(0.0, 20.0, 10.0))
    with pytest.raises(ValueError, match="outside the environment grid"):
        call(small_env, out=(0.0, 150.0))
    with pytest.raises(ValueError, match="output_t_s is empty"):
        call(small_env, out=np.zeros(0))
    with pytest.raises(ValueError, match="rtol"):
        call(small_env, rtol=0.0)
    with pytest.raises(ValueError, match="atol"):
        call(small_env, atol=-1.0)


def test_bad_coil_schedules_raise_value_error(small_env):
    with pytest.raises(ValueError, match="does not name 'coil'"):
        call(
            small_env,
            params(torques=["eddy_current"]),
            coil_t_s=[5.0],
            coil_dipole_body_A_m2=[[0, 0, 1.0]],
        )
    with pytest.raises(ValueError, match="both or neither"):
        call(small_env, coil_t_s=[5.0])
    with pytest.raises(ValueError, match=r"expected \(2, 3\)"):
        call(small_env, coil_t_s=[5.0, 6.0], coil_dipole_body_A_m2=[[0, 0, 1.0]])
    with pytest.raises(ValueError, match="strictly increasing"):
        call(small_env, coil_t_s=[6.0, 5.0], coil_dipole_body_A_m2=np.zeros((2, 3)))


def test_bad_environment_columns_raise_value_error(small_env):
    with pytest.raises(ValueError, match=r"b_gcrs_nT has shape \(11,\)"):
        call({**small_env, "b_gcrs_nT": small_env["b_gcrs_nT"][:, 0]})
    with pytest.raises(ValueError, match="density_kg_m3 has 10 rows; expected 11"):
        call({**small_env, "density_kg_m3": small_env["density_kg_m3"][:-1]})
    lit = small_env["illuminated_fraction"].copy()
    lit[3] = 1.5
    with pytest.raises(ValueError, match=r"illuminated_fraction\[3\] is 1.5"):
        call({**small_env, "illuminated_fraction": lit})
    b = small_env["b_gcrs_nT"].copy()
    b[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"b_gcrs_nT\[2\] is not finite"):
        call({**small_env, "b_gcrs_nT": b})
    with pytest.raises(ValueError, match="step_s = 0"):
        call({**small_env, "grid_step_s": 0.0})
