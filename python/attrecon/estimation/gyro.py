"""The gyro estimator's run (docs/models/gyro-estimator.md): the epochs of the magnetometer and
the photodiodes with the environment their models need, the deterministic start, and the
core's filter and smoother (``_core.gyro_filter_run``).

The attitude is carried by the gyro's readings, not by a dynamics model; the magnetometer
(against IGRF-14) and the photodiodes update it at each epoch where they have data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from attrecon import _core
from attrecon.environment.earth import WGS84_A_KM
from attrecon.environment.table import EnvironmentTable
from attrecon.errors import AttreconError
from attrecon.scenario import Knowledge
from attrecon.telemetry import Telemetry
from attrecon.times import Time

#: The chi-square gate's tail probability of a measurement block.
GATE_PROBABILITY = 1e-6
#: Gyro readings farther apart than this leave the rate unknown between them; the attitude's
#: variance then grows with this rate sigma.
MAX_GYRO_GAP_S = 3.0
GAP_RATE_SIGMA_RAD_S = 0.05
#: The start: a photodiode counts toward the sun vector when its current exceeds this
#: fraction of its scale, and the Sun must be at least this far from the field.
START_LIT_FRACTION = 0.05
START_MIN_SEPARATION_DEG = 20.0
#: The photodiodes' start is looked for over the arc's first this many seconds.
START_WINDOW_S = 900.0
#: Without one, the start is the field's direction and the angle about it that fits the
#: first 45 min best (the field's direction turns about 0.1 deg/s in GCRS; on SUCHAI-3's 2023
#: pass 15 min leave two angles 130 deg apart within 0.3 % of each other's cost), searched in
#: steps of ``START_SEARCH_STEP_DEG``; the summary gives the cost of the best other local
#: minimum over the grid beside the one chosen.
FIELD_START_WINDOW_S = 2700.0
START_SEARCH_STEP_DEG = 10.0


@dataclass
class GyroRun:
    """What the run gives the product writers."""

    epoch: Time
    knowledge: Knowledge
    epoch_t_s: np.ndarray
    result: dict
    start: dict
    state_names: list[str]
    state_units: list[str]
    telemetry: Telemetry
    #: summary.json's content, once the products are written.
    summary: dict = field(default_factory=dict)


def state_names(diodes: int) -> tuple[list[str], list[str]]:
    """The parameters after the attitude error, as parameters.csv names them, and units."""
    names = [f"b_gyro_{a}_rad_s" for a in "xyz"]
    units = ["rad/s"] * 3
    for i in "xyz":
        for j in "xyz":
            names.append(f"gyro_scale_{i}" if i == j else f"gyro_misalignment_{i}{j}")
            units.append("1" if i == j else "rad")
    names += [f"b_mag_{a}_nT" for a in "xyz"]
    units += ["nT"] * 3
    names += [f"field_error_{a}_gcrs_nT" for a in "xyz"]
    units += ["nT"] * 3
    names += ["albedo_error"]
    units += ["1"]
    names += [f"css_scale_error_{d + 1}" for d in range(diodes)]
    units += ["1"] * diodes
    names += [f"css_offset_{d + 1}_mA" for d in range(diodes)]
    units += ["mA"] * diodes
    return names, units


def _config(knowledge: Knowledge, diodes: int) -> dict:
    g, c, m = knowledge.gyro, knowledge.css, knowledge.magnetometer
    field_error = knowledge.ground.knobs.get("field_model_error_nT", 0.0)
    return {
        "q_gyro_body": g.q_sensor_body,
        "q_mag_body": m.q_sensor_body,
        # A reading's white noise and its step's (q²/12) at the gyro's rate as a density:
        # sigma / sqrt(rate).
        "gyro_noise_rad_s_sqrt_s": float(
            np.hypot(g.noise_rad_s, g.quantization_rad_s / np.sqrt(12))
        )
        / np.sqrt(g.rate_hz),
        "bias_random_walk_rad_s_per_sqrt_s": g.bias_random_walk_rad_s_per_sqrt_s,
        "bias_prior_rad_s": g.bias_prior_rad_s,
        "scale_prior": g.scale_prior_fraction,
        "misalignment_prior_rad": np.radians(g.misalignment_prior_deg),
        "mag_sigma_nT": float(np.hypot(m.noise_nT, m.quantization_nT / np.sqrt(12))),
        "mag_bias_prior_nT": knowledge.ground.mag_bias_prior_sigma_nT,
        "mag_bias_random_walk_nT_per_sqrt_s": knowledge.ground.knobs.get(
            "mag_bias_random_walk_nT_per_sqrt_s", 0.0
        ),
        "field_error_nT": field_error,
        "field_error_correlation_s": knowledge.ground.knobs.get(
            "field_model_error_correlation_s", 0.0
        ),
        "css_normals_body": c.normals_body[:diodes].reshape(-1, 3),
        "css_scale_mA": c.scale_mA[:diodes],
        "css_noise_mA": c.noise_mA,
        "css_scale_prior": c.scale_prior_fraction,
        "css_offset_prior_mA": c.offset_prior_mA,
        "albedo_fraction": c.albedo_fraction,
        "albedo_sigma": c.albedo_sigma,
        "albedo_correlation_s": c.albedo_correlation_s,
        "albedo_error_fraction": c.albedo_error_fraction,
        "attitude_prior_rad": np.radians(knowledge.ground.attitude_prior_deg),
        "gate_probability": GATE_PROBABILITY,
        "max_gyro_gap_s": MAX_GYRO_GAP_S,
        "gap_rate_sigma_rad_s": GAP_RATE_SIGMA_RAD_S,
    }


def _css_sun_body(knowledge: Knowledge, currents: np.ndarray) -> np.ndarray | None:
    """The Sun's direction in body axes from one epoch's photodiode currents (least squares of
    the lit diodes' cosines), or None when fewer than three diodes see it."""
    c = knowledge.css
    cosines = currents / c.scale_mA
    lit = np.isfinite(cosines) & (cosines > START_LIT_FRACTION)
    if lit.sum() < 3:
        return None
    normals = c.normals_body[lit]
    if np.linalg.matrix_rank(normals, tol=0.2) < 3:
        return None
    s, *_ = np.linalg.lstsq(normals, cosines[lit], rcond=None)
    norm = np.linalg.norm(s)
    return s / norm if norm > 0.3 else None


def _css_start(knowledge, epoch_t_s, mag, field, css, sun_gcrs, lit):
    """The first epoch in the start window with a field reading and a sun vector from the
    photodiodes well apart: TRIAD there, the field as the primary (the more accurate
    direction). None when there is none."""
    if css is None:
        return None
    q_mb = knowledge.magnetometer.q_sensor_body
    for k in np.flatnonzero(epoch_t_s <= epoch_t_s[0] + START_WINDOW_S):
        if not np.all(np.isfinite(mag[k])) or lit[k] < 0.99:
            continue
        sun_body = _css_sun_body(knowledge, css[k])
        if sun_body is None:
            continue
        b_body = _core.quat_rotate(_conjugate(q_mb), mag[k])
        b_body = b_body / np.linalg.norm(b_body)
        b_ref = field[k] / np.linalg.norm(field[k])
        if np.degrees(np.arccos(np.clip(b_body @ sun_body, -1, 1))) < START_MIN_SEPARATION_DEG:
            continue
        q = _core.triad(b_body, b_ref, sun_body, sun_gcrs[k])[0]
        return int(k), q, {"method": "TRIAD (field, photodiodes' sun vector)"}
    return None


def _across(v: np.ndarray) -> np.ndarray:
    helper = np.array([1.0, 0.0, 0.0]) if abs(v[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    across = np.cross(v, helper)
    return across / np.linalg.norm(across)


def _turned(q_ref: np.ndarray, axis_body: np.ndarray, angle_deg: float) -> np.ndarray:
    half = np.radians(angle_deg) / 2.0
    return _core.quat_multiply(np.concatenate([[np.cos(half)], np.sin(half) * axis_body]), q_ref)


def _field_start(knowledge, epoch_t_s, mag, field, run_window):
    """The field's direction at the first reading fixes two axes; the angle about it is the
    one of a grid whose filter run over the start window has the smallest sum of the
    magnetometer's normalized innovations squared over the first ``FIELD_START_WINDOW_S`` (the
    field's direction turns in GCRS along the orbit, and the gyro carries the attitude
    between)."""
    have = np.flatnonzero(np.all(np.isfinite(mag), axis=1))
    if len(have) == 0:
        raise AttreconError("the gyro estimator found no magnetometer reading to start from")
    k = int(have[0])
    q_mb = knowledge.magnetometer.q_sensor_body
    b_body = _core.quat_rotate(_conjugate(q_mb), mag[k])
    b_body = b_body / np.linalg.norm(b_body)
    b_ref = field[k] / np.linalg.norm(field[k])
    q_ref = _core.triad(b_body, b_ref, _across(b_body), _across(b_ref))[0]
    end = int(np.searchsorted(epoch_t_s, epoch_t_s[k] + FIELD_START_WINDOW_S, side="right"))
    angles = np.arange(0.0, 360.0, START_SEARCH_STEP_DEG)
    costs = []
    for angle in angles:
        blocks = run_window(k, end, _turned(q_ref, b_body, angle))["blocks"]
        # A rejected block counts at least at the gate's bound for three rows.
        nis = np.where(blocks["used"], blocks["nis"], np.maximum(blocks["nis"], 30.0))
        costs.append(float(np.sum(nis[blocks["sensor"] == 0])))
    best = int(np.argmin(costs))
    cost = np.array(costs)
    minima = np.flatnonzero((cost <= np.roll(cost, 1)) & (cost <= np.roll(cost, -1)))
    others = [m for m in minima if m != best]
    rival = min(others, key=lambda m: cost[m]) if others else None
    return (
        k,
        _turned(q_ref, b_body, angles[best]),
        {
            "method": "field direction, the angle about it searched over the start window",
            "search_step_deg": START_SEARCH_STEP_DEG,
            "window_s": float(epoch_t_s[end - 1] - epoch_t_s[k]),
            "angle_deg": float(angles[best]),
            "cost": costs[best],
            "rival_angle_deg": None if rival is None else float(angles[rival]),
            "rival_cost": None if rival is None else float(cost[rival]),
        },
    )


def _conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def run_gyro_filter(telemetry: Telemetry, orbit, knowledge: Knowledge, progress) -> GyroRun:
    """The gyro estimator over the whole telemetry: epochs, start, filter and smoother."""
    if len(telemetry.gyro_time) < 2:
        raise AttreconError(
            "ground.propagation = 'gyro' but the telemetry holds fewer than two gyro readings"
        )
    use_mag = knowledge.magnetometer.available and len(telemetry.mag_time) > 0
    use_css = knowledge.css.available and len(telemetry.css_time) > 0
    diodes = len(knowledge.css.normals_body) if use_css else 0
    stamps = []
    if use_mag:
        stamps.append(telemetry.mag_time.tai_ns)
    if use_css:
        stamps.append(telemetry.css_time.tai_ns)
    if not stamps:
        raise AttreconError("the gyro estimator needs magnetometer or photodiode readings")
    tai = np.unique(np.concatenate(stamps))
    epoch = Time(min(tai[0], telemetry.gyro_time.tai_ns[0]))
    last = Time(max(tai[-1], telemetry.gyro_time.tai_ns[-1]))
    table = EnvironmentTable.build(orbit, epoch, last + 1.0)
    progress.stage("gyro estimator: environment table built")
    epoch_t_s = (tai - epoch.tai_ns) / 1e9
    env = table.at(epoch_t_s)
    n = len(tai)
    mag = np.full((n, 3), np.nan)
    if use_mag:
        mag[np.searchsorted(tai, telemetry.mag_time.tai_ns)] = telemetry.mag_sensor_nT
    css = np.full((n, max(diodes, 0)), np.nan)
    unknown = 0
    if use_css:
        known = telemetry.css_diode <= diodes
        unknown = int(np.sum(~known))
        rows = np.searchsorted(tai, telemetry.css_time.tai_ns[known])
        css[rows, telemetry.css_diode[known] - 1] = telemetry.css_current_mA[known]
    distance = np.linalg.norm(env.r_gcrs_km, axis=1)
    nadir = -env.r_gcrs_km / distance[:, None]
    cos_zenith = np.clip(np.sum(-nadir * env.sun_gcrs, axis=1), 0.0, None)
    names, units = state_names(diodes)
    config = _config(knowledge, diodes)
    arrays = (
        (telemetry.gyro_time.tai_ns - epoch.tai_ns) / 1e9,
        telemetry.gyro_rad_s,
        epoch_t_s,
        mag,
        env.b_gcrs_nT,
        np.ascontiguousarray(css.reshape(-1)),
        env.sun_gcrs,
        env.illuminated_fraction,
        nadir,
        WGS84_A_KM / distance,
        cos_zenith,
    )
    x0 = np.zeros(3 + len(names))

    def run_window(first, end, q0):
        return _core.gyro_filter_run(config, *arrays, first, q0, x0, end_epoch=end, smoothing=False)

    found = _css_start(
        knowledge,
        epoch_t_s,
        mag,
        env.b_gcrs_nT,
        css if use_css else None,
        env.sun_gcrs,
        env.illuminated_fraction,
    )
    if found is None:
        found = _field_start(knowledge, epoch_t_s, mag, env.b_gcrs_nT, run_window)
    first, q0, start = found
    start["time_utc"] = (epoch + epoch_t_s[first]).utc_iso(6)
    start["t_s"] = float(epoch_t_s[first])
    start["q_body_gcrs"] = np.asarray(q0).tolist()
    result = _core.gyro_filter_run(config, *arrays, first, q0, x0)
    progress.stage("gyro estimator: filtered and smoothed")
    start["css_rows_of_unknown_diodes"] = unknown
    return GyroRun(epoch, knowledge, epoch_t_s, result, start, names, units, telemetry)
