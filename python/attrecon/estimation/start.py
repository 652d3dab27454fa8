"""The deterministic start: an attitude and rate from the first usable data, before any
filtering, so the filter starts within a few degrees of the truth.

- With sun and magnetometer: TRIAD (Sun primary) at the first epoch with both, and again
  ``start_fix_separation_s`` later; the rate is the rotation between the two fixes over the
  time between them (their common errors, bias and misalignment, cancel in the difference).
  An epoch is a candidate only when its two readings agree with the models on the one thing
  that does not depend on the attitude, the angle between the Sun and the field
  (:func:`consistent_pairs`): a reading that a fault has changed (a stuck or saturated axis, a
  spike, a glint) would make a fix tens of degrees off.
- With no magnetometer: the Sun and the nadir direction that a pair of horizon crossings
  gives (at the middle of an Earth-in/Earth-out pair the line of sight lies in the plane of
  the spin axis and the nadir); the rate from the time between successive pairs.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from attrecon import _core
from attrecon.errors import TelemetryError
from attrecon.estimation.stream import HORIZON, MAG, SUN, MeasurementStream
from attrecon.rotations import conjugate, major_principal_axis, sensor_frame_from_line_of_sight
from attrecon.scenario import Knowledge

#: Measurements this close in time count as simultaneous [s].
SIMULTANEOUS_S = 1e-3
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Start:
    method: str
    t_s: float
    q_body_gcrs: np.ndarray
    omega_body_rad_s: np.ndarray
    rate_method: str


def sun_body_vector(alpha_rad, beta_rad, q_sun_body) -> np.ndarray:
    """Unit Sun vectors in the body frame from the two sensor angles (nominal mounting)."""
    s_sensor = np.column_stack([np.tan(alpha_rad), np.tan(beta_rad), np.ones_like(alpha_rad)])
    s_sensor /= np.linalg.norm(s_sensor, axis=1, keepdims=True)
    return _core.quat_rotate(conjugate(q_sun_body), s_sensor)


def _pairs_with_both(stream: MeasurementStream) -> tuple[np.ndarray, np.ndarray]:
    """The sun rows and the magnetometer rows of every epoch with both, in time order."""
    sun = stream.of_kind(SUN)
    mag = stream.of_kind(MAG)
    if len(sun) == 0 or len(mag) == 0:
        return sun[:0], mag[:0]
    t_mag = stream.t_s[mag]
    k = (
        np.clip(np.searchsorted(t_mag, stream.t_s[sun]), 1, len(mag) - 1)
        if len(mag) > 1
        else (np.zeros(len(sun), dtype=np.int64))
    )
    candidates = np.stack([np.maximum(k - 1, 0), k])
    gaps = np.abs(t_mag[candidates] - stream.t_s[sun])
    best = candidates[np.argmin(gaps, axis=0), np.arange(len(sun))]
    close = np.abs(t_mag[best] - stream.t_s[sun]) <= SIMULTANEOUS_S
    return sun[close], mag[best[close]]


def consistent_pairs(
    stream: MeasurementStream, knowledge: Knowledge, sun: np.ndarray, mag: np.ndarray
) -> np.ndarray:
    """Which (sun, magnetometer) row pairs agree with the models on the angle between the Sun
    and the field, to the gate's multiple of that angle's 1-sigma (the gate's probability, for
    one degree of freedom). The sigma takes what the knowledge allows of each: the sun
    sensor's noise and the two sensors' misalignment priors (per axis), and the field's
    direction through its magnitude, from the magnetometer's noise, its bias prior and the
    field model's error (about 0.8 deg, a 3.8 deg gate, for the default spacecraft on a
    25 000 nT field)."""
    if len(sun) == 0:
        return np.zeros(0, dtype=bool)
    s_body = sun_body_vector(
        stream.value[sun, 0], stream.value[sun, 1], knowledge.sun_sensor.q_sensor_body
    )
    m_body = _core.quat_rotate(conjugate(knowledge.magnetometer.q_sensor_body), stream.value[mag])
    b_model = stream.env[mag, :3]
    measured = _angle(s_body, m_body)
    modelled = _angle(stream.env[sun, :3], b_model)
    g = knowledge.ground
    field_nT = np.hypot.reduce(
        [
            knowledge.magnetometer.noise_nT,
            g.mag_bias_prior_sigma_nT,
            g.knobs["field_model_error_nT"],
        ]
    )
    sigma_rad = np.sqrt(
        np.radians(knowledge.sun_sensor.noise_deg) ** 2
        + np.radians(g.sun_misalignment_prior_deg) ** 2
        + np.radians(g.mag_misalignment_prior_deg) ** 2
        + (field_nT / np.linalg.norm(b_model, axis=1)) ** 2
    )
    gate = NormalDist().inv_cdf(0.5 + 0.5 * g.knobs["gate_probability"])
    return np.abs(measured - modelled) <= gate * sigma_rad


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The angle between the rows of two arrays of vectors [rad]."""
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.sum(u * v, axis=1))


def _fix_sun_mag(stream, knowledge: Knowledge, i_sun: int, i_mag: int) -> np.ndarray:
    s_body = sun_body_vector(
        stream.value[i_sun : i_sun + 1, 0],
        stream.value[i_sun : i_sun + 1, 1],
        knowledge.sun_sensor.q_sensor_body,
    )[0]
    m_body = _core.quat_rotate(conjugate(knowledge.magnetometer.q_sensor_body), stream.value[i_mag])
    q, _ = _core.triad(s_body, stream.env[i_sun, :3], m_body, stream.env[i_mag, :3])
    return q


def start_sun_mag(stream: MeasurementStream, knowledge: Knowledge) -> Start | None:
    sun, mag = _pairs_with_both(stream)
    keep = consistent_pairs(stream, knowledge, sun, mag)
    sun, mag = sun[keep], mag[keep]
    if len(sun) == 0:
        return None
    separation = knowledge.ground.start_fix_separation_s
    times = stream.t_s[sun]
    # For each pair the first one at least the separation later; the start is the first pair
    # whose partner comes within three separations.
    later = np.searchsorted(times, times + separation)
    found = later < len(times)
    found[found] &= times[later[found]] <= times[found] + 3 * separation
    if not found.any():
        return None
    n = int(np.argmax(found))
    m = int(later[n])
    q0 = _fix_sun_mag(stream, knowledge, int(sun[n]), int(mag[n]))
    q1 = _fix_sun_mag(stream, knowledge, int(sun[m]), int(mag[m]))
    omega = _core.rate_from_fixes(q0, times[n], q1, times[m])
    return Start("TRIAD sun + magnetometer", float(times[n]), q0, omega, "two fixes")


def start_sun_horizon(stream: MeasurementStream, knowledge: Knowledge) -> Start | None:
    """Sun plus the nadir from a crossing pair; the spin rate from successive pairs."""
    horizon = stream.of_kind(HORIZON)
    sun = stream.of_kind(SUN)
    if len(horizon) < 4 or len(sun) == 0:
        return None
    q_hor_body = sensor_frame_from_line_of_sight(knowledge.horizon_sensor.line_of_sight_body)
    los_body = _core.quat_rotate(conjugate(q_hor_body), _Z)
    cone = np.arccos(np.clip(los_body[2], -1.0, 1.0))
    t_h = stream.t_s[horizon]
    earth_in = stream.value[horizon, 0] > 0
    pairs = [
        (horizon[k], horizon[k + 1])
        for k in range(len(horizon) - 1)
        if earth_in[k] and not earth_in[k + 1] and t_h[k + 1] - t_h[k] < 600.0
    ]
    for n in range(len(pairs) - 1):
        (a, b), (c, d) = pairs[n], pairs[n + 1]
        t_mid = 0.5 * (stream.t_s[a] + stream.t_s[b])
        period = 0.5 * (stream.t_s[c] + stream.t_s[d]) - t_mid
        if not 1.0 < period < 600.0:
            continue
        nearest = sun[np.argmin(np.abs(stream.t_s[sun] - t_mid))]
        if abs(stream.t_s[nearest] - t_mid) > 2.0:
            continue
        s_body = sun_body_vector(
            stream.value[nearest : nearest + 1, 0],
            stream.value[nearest : nearest + 1, 1],
            knowledge.sun_sensor.q_sensor_body,
        )[0]
        sun_gcrs = stream.env[nearest, :3]
        # Nadir at the middle time: -r, r_gcrs from the ITRS position and the matrix.
        m = stream.env[a, 3:12].reshape(3, 3)
        nadir = -(m.T @ stream.env[a, :3])
        nadir /= np.linalg.norm(nadir)
        # The line of sight at mid-pair: on its cone about the spin axis (≈ the Sun), on the
        # nadir's side.
        across = nadir - (nadir @ sun_gcrs) * sun_gcrs
        across /= np.linalg.norm(across)
        los_gcrs = np.cos(cone) * sun_gcrs + np.sin(cone) * across
        q, _ = _core.triad(s_body, sun_gcrs, los_body, los_gcrs)
        # The spin is about the axis of largest nominal inertia, not body +z: with the default
        # inertia 1.7 deg apart, a transverse rate of 4e-3 rad/s, four times the rate prior.
        omega = 2.0 * np.pi / period * major_principal_axis(knowledge.spacecraft.inertia_kg_m2)
        return Start(
            "sun + nadir from horizon crossings", float(t_mid), q, omega, "crossing period"
        )
    return None


def deterministic_start(stream: MeasurementStream, knowledge: Knowledge) -> Start:
    start = start_sun_mag(stream, knowledge) or start_sun_horizon(stream, knowledge)
    if start is None:
        raise TelemetryError(
            "no deterministic start: the telemetry has neither a sun and magnetometer reading at "
            "the same time (twice, a few seconds apart) nor two horizon crossing pairs with a "
            "sun reading"
        )
    return start
