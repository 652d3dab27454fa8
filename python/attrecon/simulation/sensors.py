"""Truth sensor models: what the hardware puts out, given the truth trajectory.

These produce measurements the way the sensors do: the fine sun sensor's two angles only when
the Sun is in its field of view and bright enough, the magnetometer's reading of the *true*
field (IGRF plus a smooth model error) through its own bias and misalignment, and the horizon
crossing indicator's Earth-in and Earth-out times found by root finding along the trajectory
on an infrared horizon whose height varies with latitude. The estimator's models of the same
sensors are separate code.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from attrecon import _core
from attrecon.environment.earth import WGS84_A_KM, WGS84_B_KM
from attrecon.rotations import (
    compose,
    conjugate,
    from_rotation_vector,
)

#: Root-finding tolerance for crossing times [s]: far below the 5 ms timing noise.
CROSSING_TOLERANCE_S = 1e-7
_Z = np.array([0.0, 0.0, 1.0])


def random_misalignment(rng: np.random.Generator, angle_deg: float) -> np.ndarray:
    """A small rotation of the given angle about a direction uniform on the sphere."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return from_rotation_vector(np.radians(angle_deg) * axis)


# --------------------------------------------------------------------------------------------
# Fine sun sensor


@dataclass(frozen=True)
class SunSensorTruth:
    q_sensor_body: np.ndarray
    field_of_view_half_deg: float
    noise_deg: float
    quantization_deg: float
    illumination_threshold: float

    def angles_deg(self, q_body_gcrs, sun_gcrs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free angles and the in-field-of-view mask."""
        s = _core.quat_rotate(compose(self.q_sensor_body, q_body_gcrs), sun_gcrs)
        alpha = np.degrees(np.arctan2(s[:, 0], s[:, 2]))
        beta = np.degrees(np.arctan2(s[:, 1], s[:, 2]))
        visible = (
            (s[:, 2] > 0.0)
            & (np.abs(alpha) <= self.field_of_view_half_deg)
            & (np.abs(beta) <= self.field_of_view_half_deg)
        )
        return alpha, beta, visible

    def measure(self, rng, q_body_gcrs, sun_gcrs, illuminated_fraction):
        """(valid mask, alpha_deg, beta_deg) as the sensor reports them."""
        alpha, beta, visible = self.angles_deg(q_body_gcrs, sun_gcrs)
        valid = visible & (illuminated_fraction >= self.illumination_threshold)
        alpha = alpha + rng.normal(0.0, self.noise_deg, alpha.shape)
        beta = beta + rng.normal(0.0, self.noise_deg, beta.shape)
        if self.quantization_deg > 0.0:
            alpha = np.round(alpha / self.quantization_deg) * self.quantization_deg
            beta = np.round(beta / self.quantization_deg) * self.quantization_deg
        return valid, alpha, beta


# --------------------------------------------------------------------------------------------
# Magnetometer


@dataclass(frozen=True)
class MagnetometerTruth:
    q_sensor_body: np.ndarray
    bias_nT: np.ndarray
    noise_nT: float
    quantization_nT: float

    def measure(self, rng, q_body_gcrs, b_true_gcrs_nT):
        reading = _core.quat_rotate(compose(self.q_sensor_body, q_body_gcrs), b_true_gcrs_nT)
        reading = reading + self.bias_nT + rng.normal(0.0, self.noise_nT, reading.shape)
        if self.quantization_nT > 0.0:
            reading = np.round(reading / self.quantization_nT) * self.quantization_nT
        return reading


# --------------------------------------------------------------------------------------------
# Horizon crossing indicator


def horizon_crossing_function(
    r_itrs_km, u_itrs, height_km, polar_radius_km: float = WGS84_B_KM
) -> np.ndarray:
    """``g = angle(u', -r') - asin(1/|r'|)`` on the WGS-84 ellipsoid inflated by
    ``height_km``: negative while the line of sight ``u`` sees the Earth, zero on the horizon.

    Scaling by ``S = diag(1, 1, a_h/c_h) / a_h`` turns the inflated ellipsoid into the unit
    sphere; an affine map keeps tangency, so g = 0 exactly where the real line of sight grazes
    the real (inflated) ellipsoid. ``polar_radius_km`` = ``WGS84_A_KM`` gives a spherical
    Earth (for checks against spherical-Earth formulas)."""
    a_h = WGS84_A_KM + np.asarray(height_km, dtype=float)
    c_h = polar_radius_km + np.asarray(height_km, dtype=float)
    scale = np.stack([np.ones_like(a_h), np.ones_like(a_h), a_h / c_h], axis=-1)
    r_scaled = r_itrs_km * scale / a_h[..., None]
    u_scaled = u_itrs * scale
    u_scaled = u_scaled / np.linalg.norm(u_scaled, axis=-1, keepdims=True)
    distance = np.linalg.norm(r_scaled, axis=-1)
    cos_nadir = -np.sum(u_scaled * r_scaled, axis=-1) / distance
    nadir_angle = np.arctan2(
        np.linalg.norm(np.cross(u_scaled, -r_scaled), axis=-1), cos_nadir * distance
    )
    return nadir_angle - np.arcsin(np.clip(1.0 / distance, -1.0, 1.0))


@dataclass(frozen=True)
class HorizonSensorTruth:
    q_sensor_body: np.ndarray
    timing_noise_s: float
    co2_height_km: float
    co2_height_latitude_variation_km: float
    trigger_delay_s: float
    polar_radius_km: float = WGS84_B_KM

    def co2_height_km_at(self, r_itrs_km, u_itrs) -> np.ndarray:
        """The truth infrared horizon: ``h0 + Δh cos(2 φ)``, φ the geocentric latitude of the
        line of sight's closest point to the Earth's centre (the tangent point, near a
        crossing)."""
        along = -np.sum(r_itrs_km * u_itrs, axis=-1, keepdims=True)
        closest = r_itrs_km + along * u_itrs
        latitude = np.arctan2(closest[..., 2], np.hypot(closest[..., 0], closest[..., 1]))
        return self.co2_height_km + self.co2_height_latitude_variation_km * np.cos(2 * latitude)

    def line_of_sight_gcrs(self, q_body_gcrs) -> np.ndarray:
        q_sensor_gcrs = compose(self.q_sensor_body, q_body_gcrs)
        return _core.quat_rotate(conjugate(q_sensor_gcrs), _Z)

    def line_of_sight(self, q_body_gcrs, gcrs_to_itrs) -> np.ndarray:
        u_gcrs = self.line_of_sight_gcrs(q_body_gcrs)
        return np.einsum("nij,nj->ni", gcrs_to_itrs, u_gcrs)

    def g(self, q_body_gcrs, r_gcrs_km, gcrs_to_itrs) -> np.ndarray:
        u_itrs = self.line_of_sight(q_body_gcrs, gcrs_to_itrs)
        r_itrs = np.einsum("nij,nj->ni", gcrs_to_itrs, r_gcrs_km)
        height = self.co2_height_km_at(r_itrs, u_itrs)
        return horizon_crossing_function(r_itrs, u_itrs, height, self.polar_radius_km)


def find_crossings(
    t_s: np.ndarray,
    g_samples: np.ndarray,
    g_at: Callable[[np.ndarray], np.ndarray],
    tolerance_s: float = CROSSING_TOLERANCE_S,
) -> tuple[np.ndarray, np.ndarray]:
    """Zero crossings of g along the samples, refined by the Illinois method on ``g_at``.

    Returns the crossing times and a mask that is True for Earth-in (g falling through zero).
    """
    low = np.flatnonzero(np.sign(g_samples[:-1]) * np.sign(g_samples[1:]) < 0)
    a, b = t_s[low].astype(float), t_s[low + 1].astype(float)
    fa, fb = g_samples[low].astype(float), g_samples[low + 1].astype(float)
    earth_in = fa > 0.0
    side = np.zeros(len(a), dtype=np.int8)
    for _ in range(60):
        active = (b - a) > tolerance_s
        if not active.any():
            break
        c = np.where(active, (a * fb - b * fa) / (fb - fa), a)
        fc = np.zeros_like(c)
        fc[active] = g_at(c[active])
        same_as_a = np.sign(fc) == np.sign(fa)
        # Illinois: halve the value kept at the end that stays, so the interval shrinks
        # from both sides.
        move_a = active & same_as_a
        move_b = active & ~same_as_a
        fb = np.where(move_a & (side == 1), fb / 2, fb)
        fa = np.where(move_b & (side == -1), fa / 2, fa)
        a, fa = np.where(move_a, c, a), np.where(move_a, fc, fa)
        b, fb = np.where(move_b, c, b), np.where(move_b, fc, fb)
        side = np.where(move_a, 1, np.where(move_b, -1, side)).astype(np.int8)
        exact = active & (fc == 0.0)
        a, b = np.where(exact, c, a), np.where(exact, c, b)
    return 0.5 * (a + b), earth_in
