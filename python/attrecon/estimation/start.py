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
- Without the Sun (an arc that begins in eclipse, or the Sun outside the sensor's field of
  view), when the Sun's first fix is more than ``MAG_HORIZON_WINDOW_S`` after the data begin
  or there is none: the magnetometer and the horizon crossings (:func:`start_mag_horizon`).
  The field turns in body axes about the spin axis, which gives that axis in body axes; its
  component along the spin axis is the same in both frames (but for the magnetometer's bias, a
  constant), so the spin axis in GCRS lies on a cone about each reading's model field, and the
  cones of readings along the orbit meet in two places; the horizon crossings, each a line of
  sight on the Earth's limb, choose between them. Each fix is then TRIAD with the spin axis
  primary and the field secondary.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from statistics import NormalDist

import numpy as np

from attrecon import _core
from attrecon.environment.earth import WGS84_A_KM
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


#: The no-Sun start looks at the data of this long from the first magnetometer reading [s]:
#: several spins, and the field's direction in GCRS turns by some 10 deg along the orbit;
#: longer, up to ``MAG_HORIZON_LONGEST_S``, until it holds ``MAG_HORIZON_CROSSINGS`` horizon
#: crossings (three turns; a slow spin needs more time for them).
MAG_HORIZON_WINDOW_S = 300.0
MAG_HORIZON_LONGEST_S = 1200.0
#: Windows are tried one after another over this much of the data from where the fix is
#: sought [s]: a fault in one window leaves the next; beyond an hour the search is the
#: restart's (each restart seeks on from where the filter was lost).
MAG_HORIZON_SEARCH_S = 3600.0
#: It needs this many horizon crossings in the window and consecutive readings this close [s].
MAG_HORIZON_CROSSINGS = 6
MAG_HORIZON_STEP_S = 2.0
#: The spin axis must lie this far from the field in body axes (the median over the readings),
#: or the field's turn tells little of it [rad].
MAG_HORIZON_MIN_CONE_RAD = np.radians(10.0)
#: The crossings of the chosen spin axis must fit the limb to this rms [rad]: the grid's
#: spacing and the spin axis's error from the field's own turn along the orbit.
MAG_HORIZON_LIMB_RMS_RAD = np.radians(3.0)
#: Spin-axis candidates, evenly spread on the sphere (1.4 deg apart); the 400 that fit the
#: field's cones best go to the limb.
_SPHERE = 20_000


def _fibonacci_sphere(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0**0.5) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _triad_matrices(b1, r1, b2, r2) -> np.ndarray:
    """``A`` (N, 3, 3) with ``A r1 = b1`` exactly and ``A r2`` as near ``b2`` as it can be, for
    rows of unit vectors (the numpy twin of ``_core.triad`` for many candidates at once)."""

    def frame(v1, v2):
        c = np.cross(v1, v2)
        c /= np.linalg.norm(c, axis=-1, keepdims=True)
        return np.stack([v1, c, np.cross(v1, c)], axis=-1)

    return frame(b1, b2) @ np.swapaxes(frame(r1, r2), -1, -2)


def _rotate_about(axis: np.ndarray, v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """``v`` turned by ``angle`` (rad, per row) about the unit ``axis`` (Rodrigues)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * (v @ axis)[:, None] * (1.0 - c)


def start_mag_horizon(stream: MeasurementStream, knowledge: Knowledge) -> Start | None:
    """No Sun: the first window of the data, one after another ``MAG_HORIZON_WINDOW_S`` apart
    for up to ``MAG_HORIZON_SEARCH_S``, that makes a fix (:func:`_mag_horizon_fix`): a window a
    fault falls in (a stuck axis, a burst of false crossings) fails the limb's test, and the
    next one is tried."""
    mag_t = stream.t_s[stream.of_kind(MAG)]
    if len(mag_t) == 0:
        return None
    for begin_s in np.arange(mag_t[0], mag_t[0] + MAG_HORIZON_SEARCH_S, MAG_HORIZON_WINDOW_S):
        first = int(np.searchsorted(stream.t_s, begin_s))
        if first >= len(stream.t_s):
            break
        fix = _mag_horizon_fix(stream.part(slice(first, None)), knowledge)
        if fix is not None:
            return fix
    return None


def _mag_horizon_fix(stream: MeasurementStream, knowledge: Knowledge) -> Start | None:
    """The fix of the data's first window: the spin axis in body axes from the field's turn, in
    GCRS from the field's cones and the limb, each fix TRIAD of spin axis and field (module
    docstring). The axis in GCRS is found on a grid over the sphere; then, with the attitudes
    it gives, the magnetometer's bias is taken out (the centre of the field's circle in body
    axes) and the axis found again on a fine grid about the first."""
    window = _MagHorizonWindow.of(stream, knowledge)
    if window is None:
        return None
    axis_body = window.spin_axis_body()
    if axis_body is None:
        return None
    sphere = _fibonacci_sphere(_SPHERE)
    cone = window.cone_misfit(sphere, axis_body)
    axis_gcrs = window.best_on_the_limb(sphere[np.argsort(cone)[:400]], axis_body)
    window = window.without_bias(window.attitudes(axis_body, axis_gcrs))
    axis_body = window.spin_axis_body(window.attitudes(axis_body, axis_gcrs))
    if axis_body is None:
        return None
    fine = _cap(axis_gcrs, np.radians(3.0), np.radians(0.1))
    total = window.cone_misfit(fine, axis_body) + window.limb_misfit(fine, axis_body)
    axis_gcrs = fine[int(np.argmin(total))]
    limb_rms = np.sqrt(np.mean(window.limb_residuals(axis_gcrs[None], axis_body) ** 2))
    if limb_rms > MAG_HORIZON_LIMB_RMS_RAD:
        return None
    t_m, b, r = window.t_s, window.unit_b, window.unit_r
    separation = knowledge.ground.start_fix_separation_s
    m = int(np.searchsorted(t_m, t_m[0] + separation))
    if m >= len(t_m) or t_m[m] > t_m[0] + 3 * separation:
        return None
    q0, _ = _core.triad(axis_body, axis_gcrs, b[0], r[0])
    # The spin axis moves little in GCRS over seconds: the same one serves the second fix.
    q1, _ = _core.triad(axis_body, axis_gcrs, b[m], r[m])
    omega = _core.rate_from_fixes(q0, t_m[0], q1, t_m[m])
    return Start(
        "spin axis from the field and horizon crossings, magnetometer",
        float(t_m[0]),
        q0,
        omega,
        "two fixes",
    )


@dataclass(frozen=True)
class _MagHorizonWindow:
    """The readings and crossings the no-Sun start works on, and their misfits to a spin axis
    (GCRS) given the spin axis in body axes."""

    t_s: np.ndarray  # magnetometer times
    b_nT: np.ndarray  # the field read, body axes (nominal mounting), less the bias found
    field_nT: np.ndarray  # the model field, GCRS
    steady: np.ndarray  # consecutive readings close enough to see the turn
    field_sigma_nT: float  # a reading's error but for the bias
    t_h: np.ndarray  # crossing times
    nearest: np.ndarray  # the reading nearest each crossing
    los_body: np.ndarray
    nadir: np.ndarray  # unit nadir at each crossing, GCRS
    limb: np.ndarray  # the CO2 limb's angle from the nadir [rad]
    limb_sigma: float

    @classmethod
    def of(cls, stream: MeasurementStream, knowledge: Knowledge) -> _MagHorizonWindow | None:
        mag = stream.of_kind(MAG)
        horizon = stream.of_kind(HORIZON)
        if len(mag) < 10:
            return None
        t0 = stream.t_s[mag[0]]
        t_h = stream.t_s[horizon]
        later = t_h[t_h >= t0]
        end = t0 + MAG_HORIZON_WINDOW_S
        if len(later) >= MAG_HORIZON_CROSSINGS:
            end = min(max(end, later[MAG_HORIZON_CROSSINGS - 1]), t0 + MAG_HORIZON_LONGEST_S)
        mag = mag[stream.t_s[mag] <= end]
        horizon = horizon[(t_h >= t0) & (t_h <= end)]
        t_m = stream.t_s[mag]
        steady = np.diff(t_m) <= MAG_HORIZON_STEP_S
        if len(horizon) < MAG_HORIZON_CROSSINGS or np.count_nonzero(steady) < 5:
            return None
        t_h = stream.t_s[horizon]
        nearest = np.clip(np.searchsorted(t_m, t_h), 1, len(t_m) - 1)
        nearest = np.where(t_h - t_m[nearest - 1] < t_m[nearest] - t_h, nearest - 1, nearest)
        to_itrs = stream.env[horizon, 3:12].reshape(-1, 3, 3)
        nadir = -np.einsum("kji,kj->ki", to_itrs, stream.env[horizon, :3])
        distance = np.linalg.norm(nadir, axis=1)
        sensor = knowledge.horizon_sensor
        limb_radius_km = WGS84_A_KM + sensor.co2_height_km
        q_hor_body = sensor_frame_from_line_of_sight(sensor.line_of_sight_body)
        g = knowledge.ground
        return cls(
            t_s=t_m,
            b_nT=_core.quat_rotate(
                conjugate(knowledge.magnetometer.q_sensor_body), stream.value[mag]
            ),
            field_nT=stream.env[mag, :3],
            steady=steady,
            field_sigma_nT=float(
                np.hypot(knowledge.magnetometer.noise_nT, g.knobs["field_model_error_nT"])
            ),
            t_h=t_h,
            nearest=nearest,
            los_body=_core.quat_rotate(conjugate(q_hor_body), _Z),
            nadir=nadir / distance[:, None],
            limb=np.arcsin(np.clip(limb_radius_km / distance, -1.0, 1.0)),
            # The Earth's flattening (21 km at the poles) and the CO2 height's prior, seen
            # from the orbit's distance: the limb angle's error on a sphere.
            limb_sigma=float(
                np.hypot(21.0, g.co2_height_bias_prior_km)
                / np.sqrt(np.median(distance) ** 2 - limb_radius_km**2)
            ),
        )

    @property
    def unit_b(self) -> np.ndarray:
        return self.b_nT / np.linalg.norm(self.b_nT, axis=1, keepdims=True)

    @property
    def unit_r(self) -> np.ndarray:
        return self.field_nT / np.linalg.norm(self.field_nT, axis=1, keepdims=True)

    def without_bias(self, attitudes: np.ndarray) -> _MagHorizonWindow:
        """The same window with the readings less their mean departure from the model field
        turned into body axes by ``attitudes``: the magnetometer's bias, which turns with the
        body, where the field turns about the spin axis."""
        bias = np.mean(self.b_nT - np.einsum("kij,kj->ki", attitudes, self.field_nT), axis=0)
        return replace(self, b_nT=self.b_nT - bias)

    def spin_axis_body(self, attitudes: np.ndarray | None = None) -> np.ndarray | None:
        """The direction the field's steps between readings leave out (inertial directions
        turn about the spin axis in body axes, backwards: ``b_k × b_k+1`` along ``-ω``; a bias
        fixed in the body cancels in a step); with ``attitudes`` (A per reading), the model
        field's own step along the orbit taken out first. None when the field lies too near
        the spin axis to show it (most of the time)."""
        steps = self.b_nT[1:] - self.b_nT[:-1]
        if attitudes is not None:
            steps -= np.einsum("kij,kj->ki", attitudes[:-1], self.field_nT[1:] - self.field_nT[:-1])
        steps = steps[self.steady]
        axis = np.linalg.eigh(steps.T @ steps)[1][:, 0]
        b = self.unit_b
        turn = np.cross(b[:-1][self.steady], b[1:][self.steady])
        if np.sum(turn @ axis) > 0.0:
            axis = -axis
        cone = np.arccos(np.clip(np.abs(b @ axis), 0.0, 1.0))
        return axis if np.median(cone) >= MAG_HORIZON_MIN_CONE_RAD else None

    def spin_rate(self, axis_body: np.ndarray) -> float:
        """The field's median turn rate across the spin axis [rad/s]."""
        b = self.unit_b
        a = _across(b[:-1][self.steady], axis_body)
        c = _across(b[1:][self.steady], axis_body)
        turn = np.arccos(np.clip(np.sum(a * c, axis=1), -1.0, 1.0))
        return float(np.median(turn / np.diff(self.t_s)[self.steady]))

    def attitudes(self, axis_body: np.ndarray, axis_gcrs: np.ndarray) -> np.ndarray:
        """``A`` per reading: TRIAD of the spin axis (primary) and the field."""
        n = len(self.t_s)
        return _triad_matrices(
            np.broadcast_to(axis_body, (n, 3)),
            np.broadcast_to(axis_gcrs, (n, 3)),
            self.unit_b,
            self.unit_r,
        )

    def cone_misfit(self, axes_gcrs: np.ndarray, axis_body: np.ndarray) -> np.ndarray:
        """Per candidate, the sum over readings of the squared departure (over its sigma) of
        ``h · B_model`` from ``a · b``, less its mean: the field's component along the spin
        axis is the same in both frames, but for the bias's, a constant."""
        departure = self.field_nT @ axes_gcrs.T - (self.b_nT @ axis_body)[:, None]
        departure -= departure.mean(axis=0)
        return np.sum((departure / self.field_sigma_nT) ** 2, axis=0)

    def limb_residuals(self, axes_gcrs: np.ndarray, axis_body: np.ndarray) -> np.ndarray:
        """Per candidate and crossing, the line of sight's angle from the nadir less the
        limb's [rad]; the attitude from the nearest reading, turned on by the spin."""
        los_then = _rotate_about(
            axis_body,
            np.tile(self.los_body, (len(self.t_h), 1)),
            self.spin_rate(axis_body) * (self.t_h - self.t_s[self.nearest]),
        )
        n_c, n_h = len(axes_gcrs), len(self.t_h)
        a = _triad_matrices(
            np.broadcast_to(axis_body, (n_c, n_h, 3)),
            np.broadcast_to(axes_gcrs[:, None, :], (n_c, n_h, 3)),
            np.broadcast_to(self.unit_b[self.nearest], (n_c, n_h, 3)),
            np.broadcast_to(self.unit_r[self.nearest], (n_c, n_h, 3)),
        )
        los_gcrs = np.einsum("chji,hj->chi", a, los_then)
        return np.arccos(np.clip(np.sum(los_gcrs * self.nadir, -1), -1.0, 1.0)) - self.limb

    def limb_misfit(self, axes_gcrs: np.ndarray, axis_body: np.ndarray) -> np.ndarray:
        return np.sum((self.limb_residuals(axes_gcrs, axis_body) / self.limb_sigma) ** 2, 1)

    def best_on_the_limb(self, axes_gcrs: np.ndarray, axis_body: np.ndarray) -> np.ndarray:
        return axes_gcrs[int(np.argmin(self.limb_misfit(axes_gcrs, axis_body)))]


def _cap(centre: np.ndarray, radius_rad: float, step_rad: float) -> np.ndarray:
    """Unit vectors on a square grid of ``step_rad`` within ``radius_rad`` of ``centre``."""
    u = np.cross(centre, _Z if abs(centre[2]) < 0.9 else np.array([1.0, 0.0, 0.0]))
    u /= np.linalg.norm(u)
    v = np.cross(centre, u)
    k = np.arange(-radius_rad, radius_rad + step_rad / 2, step_rad)
    x, y = np.meshgrid(k, k)
    inside = x**2 + y**2 <= radius_rad**2
    points = centre + x[inside, None] * u + y[inside, None] * v
    return points / np.linalg.norm(points, axis=1, keepdims=True)


def _across(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The rows of ``v`` projected across the unit ``axis``, normalized."""
    p = v - (v @ axis)[:, None] * axis
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def deterministic_start(stream: MeasurementStream, knowledge: Knowledge) -> Start:
    """The first fix the data allow: with the Sun when there is one, and before it (the arc
    begins in eclipse, or the Sun comes into the sensor's view later) from the magnetometer
    and the limb when those make one earlier."""
    start = start_sun_mag(stream, knowledge) or start_sun_horizon(stream, knowledge)
    if len(stream.t_s) and (start is None or start.t_s > stream.t_s[0] + MAG_HORIZON_WINDOW_S):
        before = len(stream.t_s) if start is None else int(np.searchsorted(stream.t_s, start.t_s))
        start = start_mag_horizon(stream.part(slice(0, before)), knowledge) or start
    if start is None:
        raise TelemetryError(
            "no deterministic start: the telemetry has neither a sun and magnetometer reading at "
            "the same time (twice, a few seconds apart), nor two horizon crossing pairs with a "
            f"sun reading, nor {MAG_HORIZON_CROSSINGS} horizon crossings and steady magnetometer "
            f"readings within {MAG_HORIZON_LONGEST_S:g} s that fix the spin axis (sought over "
            f"the first {MAG_HORIZON_SEARCH_S:g} s of the data)"
        )
    return start
