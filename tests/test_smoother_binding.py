"""The smoother through the binding: attrecon._core.srif_smooth on linear problems against a
Rauch-Tung-Striebel smoother written here in numpy (and its consistency ratios against the
unit normal), and FilterRun.smooth on a noisy closed-loop scenario (smoother
better than the filter, sigmas no larger, the last output the filter's own), its layout,
refused input and the released GIL."""

import threading
import time

import numpy as np
import pytest

from attrecon import _core
from support.synthetic import (
    N_ERROR,
    N_STATE,
    config,
    field_gcrs,
    from_rotvec,
    grid,
    priors,
    quat_mul,
    sun_gcrs,
    truth_start,
)

# Smoother against RTS: both exact in exact arithmetic, the difference is rounding over tens
# of steps (state relative to its norm, covariance relative to its largest element).
STATE_REL_TOL = 1e-10
COVARIANCE_REL_TOL = 1e-8
# P_s <= P_f exactly, so a smoothed sigma may exceed the filter's by rounding only.
SIGMA_ROUNDING_REL = 1e-9
# Consistency ratios are left out where sigma_f^2 - sigma_s^2 is below this fraction of
# sigma_f^2 (the binding's own rule; rounding of the variances is ~1e-14 relative).
CONSISTENCY_MIN_VARIANCE_FRACTION = 1e-8
# Mean square of the ratios within this many standard errors of 1 (estimated from
# independent runs); the standard error itself must be below the second bound to mean much.
CONSISTENCY_STANDARD_ERRORS = 4.0
CONSISTENCY_MAX_STANDARD_ERROR = 0.06
# On the noisy scenario: the early arc where the filter is still converging, and the factor
# by which the smoother must beat it there. Without horizon crossings the rotation about the
# spin axis rests on the magnetometer alone (smoothed 1-sigma ~0.023 deg over the arc, against
# the filter's ~0.09 deg early error), so about 3x is all there is to gain; 2x leaves room for
# the noise realization.
EARLY_ARC_S = 60.0
EARLY_IMPROVEMENT = 2.0


# --- linear problems ---------------------------------------------------------------------------


def linear_problem(seed, n=6, nw=2, p=2, steps=40):
    """A random linear system run through the binding's SRIF (and its smoother) and through a
    covariance Kalman filter and RTS smoother in numpy. Every fifth epoch has no measurement."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    p0 = a @ a.T + n * np.eye(n)
    m0 = rng.normal(size=n)
    x_true = m0 + np.linalg.cholesky(p0) @ rng.normal(size=n)
    r = np.linalg.cholesky(np.linalg.inv(p0)).T
    z = r @ m0
    x_f, p_f = m0.copy(), p0.copy()
    filtered, predicted, phis, gs, starreds, srif = [], [], [], [], [], []
    for j in range(steps + 1):
        if j > 0:
            phi = 0.8 * np.eye(n) + 0.3 / np.sqrt(n) * rng.normal(size=(n, n))
            g = rng.normal(size=(n, nw))
            q = 0.01 + 0.2 * rng.random(nw)
            x_true = phi @ x_true + g @ (np.sqrt(q) * rng.normal(size=nw))
            r, z, starred = _core.srif_time_update(r, z, phi, g, np.diag(1 / np.sqrt(q)))
            phis.append(phi)
            gs.append(g)
            starreds.append(starred)
            x_f = phi @ x_f
            p_f = phi @ p_f @ phi.T + g @ np.diag(q) @ g.T
            predicted.append((x_f, p_f))
        if j % 5 != 3:
            h = rng.normal(size=(p, n))
            sigma = 0.3 + rng.random()
            y = h @ x_true + sigma * rng.normal(size=p)
            r, z, _ = _core.srif_measurement_update(r, z, h / sigma, y / sigma)
            s = h @ p_f @ h.T + sigma**2 * np.eye(p)
            k = p_f @ h.T @ np.linalg.inv(s)
            x_f = x_f + k @ (y - h @ x_f)
            p_f = (np.eye(n) - k @ h) @ p_f
            p_f = 0.5 * (p_f + p_f.T)
        filtered.append((x_f, p_f))
        srif.append((_core.srif_solve(r, z), np.sqrt(np.diag(_core.srif_covariance(r)))))
    x_s, p_s = _core.srif_smooth(np.array(phis), np.array(gs), np.array(starreds), r, z)
    rts_x, rts_p = [filtered[-1][0]], [filtered[-1][1]]
    for k in range(steps - 1, -1, -1):
        (x_k, p_k), (x_p, p_p) = filtered[k], predicted[k]
        gain = p_k @ phis[k].T @ np.linalg.inv(p_p)
        rts_x.append(x_k + gain @ (rts_x[-1] - x_p))
        rts_p.append(p_k + gain @ (rts_p[-1] - p_p) @ gain.T)
    return x_s, p_s, np.array(rts_x[::-1]), np.array(rts_p[::-1]), srif


def test_linear_smoother_equals_rts():
    x_s, p_s, rts_x, rts_p, srif = linear_problem(20_260_801, n=7, steps=60)
    assert x_s.shape == (61, 7) and p_s.shape == (61, 7, 7)
    state = np.max(np.linalg.norm(x_s - rts_x, axis=1) / np.linalg.norm(rts_x, axis=1))
    cov = np.max(np.max(np.abs(p_s - rts_p), axis=(1, 2)) / np.max(np.abs(rts_p), axis=(1, 2)))
    print(f"srif_smooth vs numpy RTS: state {state:.2e}, covariance {cov:.2e}")
    assert state < STATE_REL_TOL, state
    assert cov < COVARIANCE_REL_TOL, cov
    # The last epoch is the filter's own; the smoother is nowhere less certain.
    np.testing.assert_array_equal(x_s[-1], srif[-1][0])
    sigma_s = np.sqrt(np.einsum("kii->ki", p_s))
    sigma_f = np.array([s for _, s in srif])
    assert np.all(sigma_s <= sigma_f * (1 + SIGMA_ROUNDING_REL))


def test_consistency_ratios_are_unit_normal_on_an_exact_linear_model():
    runs, n = 120, 4
    mean_squares = []
    for run in range(runs):
        x_s, p_s, _, _, srif = linear_problem(20_260_900 + run, n=n, steps=30)
        x_f = np.array([x for x, _ in srif])
        sigma_f = np.array([s for _, s in srif])
        sigma_s = np.sqrt(np.einsum("kii->ki", p_s))
        variance = (sigma_f - sigma_s) * (sigma_f + sigma_s)
        resolved = variance > CONSISTENCY_MIN_VARIANCE_FRACTION * sigma_f**2
        ratio = np.where(resolved, (x_s - x_f) / np.sqrt(np.where(resolved, variance, 1.0)), 0.0)
        assert not resolved[-1].any()
        mean_squares.append(np.sum(ratio**2, axis=0) / np.sum(resolved, axis=0))
    mean_squares = np.array(mean_squares)
    mean = mean_squares.mean(axis=0)
    standard_error = mean_squares.std(axis=0, ddof=1) / np.sqrt(runs)
    print(f"consistency RMS per state {np.sqrt(mean)} (mean square +- {standard_error})")
    assert np.all(standard_error < CONSISTENCY_MAX_STANDARD_ERROR), standard_error
    assert np.all(np.abs(mean - 1) < CONSISTENCY_STANDARD_ERRORS * standard_error), mean


def test_srif_smooth_refuses_shapes_that_do_not_fit():
    n, nw = 3, 1
    phi, g = np.eye(n)[None], np.ones((1, n, nw))
    starred = np.ones((1, nw, nw + n + 1))
    with pytest.raises(ValueError, match=r"starred has shape \(1, 1, 4\); expected \(1, 1, 5\)"):
        _core.srif_smooth(phi, g, starred[:, :, :-1], np.eye(n))
    with pytest.raises(ValueError, match=r"g has shape \(2, 3, 1\)"):
        _core.srif_smooth(phi, np.ones((2, n, nw)), starred, np.eye(n))
    with pytest.raises(ValueError, match="singular"):
        _core.srif_smooth(np.zeros((1, n, n)), g, starred, np.eye(n))


# --- the estimator on a noisy scenario ---------------------------------------------------------


# The smoother's scenario turns the start and the sensors about other axes than the estimator
# tests' (and leaves the horizon sensor aligned: no crossing is measured here).
SMOOTHER_START_AXES = {
    "offset_axis": (0.8, 0.6, 0.0),
    "mag_axis": (0.28, -0.96, 0.0),
    "sun_axis": (0.6, 0.8, 0.0),
    "hor_axis": None,
}


@pytest.fixture(scope="module")
def scenario():
    """600 s of 1 Hz sun and magnetometer data with white noise of the filter's own sigmas,
    made with the filter's own models on a truth flown with its own dynamics; the filter
    starts 1 deg and 1e-4 rad/s off."""
    duration_s = 600.0
    env = grid(duration_s + 20.0)
    t = np.arange(0.0, duration_s + 1.0)
    c = config()
    truth = _core.estimator_propagate(
        **env,
        config=config(integrator_rtol=1e-13),
        x0=truth_start(**SMOOTHER_START_AXES),
        t0_s=0.0,
        output_t_s=t,
    )["x"]
    rng = np.random.default_rng(20_260_802)
    sun, field = sun_gcrs(), field_gcrs(t)
    value = np.zeros((2 * len(t), 3))
    env_rows = np.zeros((2 * len(t), 12))
    for k, x in enumerate(truth):
        angles, _ = _core.sun_sensor_model(x, sun, c)
        reading, _ = _core.magnetometer_model(x, field[k], c)
        value[2 * k, :2] = angles + c["sun_sigma_rad"] * rng.normal(size=2)
        value[2 * k + 1] = reading + c["mag_sigma_nT"] * rng.normal(size=3)
        env_rows[2 * k, :3], env_rows[2 * k + 1, :3] = sun, field[k]
    x0 = truth_start(**SMOOTHER_START_AXES)
    x0[3:7] = quat_mul(from_rotvec(np.radians(1.0) * np.array([0.6, -0.7, 0.4]) / 1.0296), x0[3:7])
    x0[0:3] += 1e-4 * np.array([-0.3, 0.8, 0.5]) / np.linalg.norm([-0.3, 0.8, 0.5])

    def filter_run(keep_record=True):
        return _core.estimator_run(
            **env,
            config=c,
            meas_t_s=np.repeat(t, 2),
            meas_kind=np.tile([0, 1], len(t)),
            meas_value=value,
            meas_env=env_rows,
            x0=x0,
            r0=priors(),
            t0_s=0.0,
            output_t_s=t,
            keep_record=keep_record,
        )

    # smooth() consumes a run's record, so each test makes the runs it smooths.
    return t, truth, filter_run


def test_smoother_on_the_noisy_scenario(scenario):
    t, truth, filter_run = scenario
    run = filter_run()
    smoothed = run.smooth()
    shapes = {
        "t_s": (len(t),),
        "x": (len(t), N_STATE),
        "sigma": (len(t), N_ERROR),
        "consistency": (len(t), N_ERROR),
        "consistency_rms": (N_ERROR,),
    }
    for key, shape in shapes.items():
        array = getattr(smoothed, key)
        assert array.shape == shape, key
        assert array.dtype == np.float64 and array.flags.c_contiguous, key
        assert not array.flags.writeable, key
    np.testing.assert_array_equal(smoothed.t_s, run.t_s)
    assert not run.has_record

    filter_error = _core.quat_angle_deg(run.x[:, 3:7], truth[:, 3:7])
    smooth_error = _core.quat_angle_deg(smoothed.x[:, 3:7], truth[:, 3:7])
    early = t <= EARLY_ARC_S

    def rms(v):
        return float(np.sqrt(np.mean(v**2)))

    print(
        f"attitude error RMS: filter {rms(filter_error):.3e} deg, smoother "
        f"{rms(smooth_error):.3e} deg; first {EARLY_ARC_S:.0f} s {rms(filter_error[early]):.3e} "
        f"vs {rms(smooth_error[early]):.3e}; consistency RMS {smoothed.consistency_rms}"
    )
    assert rms(smooth_error) < rms(filter_error)
    assert rms(smooth_error[~early]) < rms(filter_error[~early])
    assert rms(smooth_error[early]) * EARLY_IMPROVEMENT < rms(filter_error[early])
    assert np.all(smoothed.sigma <= run.sigma * (1 + SIGMA_ROUNDING_REL))
    # The last output is the filter's own, bit for bit, and has no consistency ratio.
    np.testing.assert_array_equal(smoothed.x[-1], run.x[-1])
    np.testing.assert_array_equal(smoothed.sigma[-1], run.sigma[-1])
    assert np.all(np.isnan(smoothed.consistency[-1]))
    # The dynamic states always learn from later data, so their ratios exist.
    assert np.all(np.isfinite(smoothed.consistency_rms[:10]))
    # Quaternions stay unit and canonical (w >= 0).
    for offset in (3, 20, 27, 31):
        q = smoothed.x[:, offset : offset + 4]
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-12)
        assert np.all(q[:, 0] >= 0)


def test_smoothing_consumes_the_record(scenario):
    _, _, filter_run = scenario
    run = filter_run()
    assert run.has_record
    run.smooth(consistency=False)
    assert not run.has_record
    with pytest.raises(_core.EstimatorError, match="consumed it already"):
        run.smooth()
    # The filter's own products stay readable after the smoother has run.
    assert run.x.shape[1] == N_STATE


def test_a_run_without_its_record_is_refused(scenario):
    _, _, filter_run = scenario
    without = filter_run(keep_record=False)
    assert not without.has_record
    with pytest.raises(_core.EstimatorError, match="without keep_record"):
        without.smooth()


def test_the_gil_is_released_while_smoothing(scenario):
    _, _, filter_run = scenario
    runs = [filter_run() for _ in range(3)]
    stamps = []
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            stamps.append(time.perf_counter())

    worker = threading.Thread(target=spin)
    worker.start()
    calls = []
    try:
        time.sleep(0.01)
        for run in runs:
            started = time.perf_counter()
            run.smooth()
            calls.append((started, time.perf_counter()))
    finally:
        stop.set()
        worker.join()
    stamps = np.array(stamps)
    # Holding the GIL keeps the other thread out of every call (no stamp can fall inside one);
    # released, it runs inside most of them, unless the operating system gives it no time
    # slice (a loaded two-core machine), so one call with a stamp inside is the proof.
    inside = [np.any((stamps > start) & (stamps < end)) for start, end in calls]
    print(f"FilterRun.smooth: the other thread ran inside {sum(inside)} of {len(calls)} calls")
    assert any(inside)
