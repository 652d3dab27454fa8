"""Truth models of a rate gyro and of coarse sun sensors (photodiodes on the faces).

The gyro reads ``(I + E) A_gyro_body ω + b(t) + noise``: ``E`` holds each axis's scale error
on its diagonal and the axes' misalignment off it, ``b`` is a constant plus a random walk.
Each photodiode reads ``s_i (f cos⁺ θ_sun + albedo) + o_i + noise``: ``s_i`` its scale (the
current at normal incidence in full sunlight), ``f`` the lit fraction, ``θ_sun`` the angle
from its normal to the Sun, ``o_i`` its offset. The albedo is integrated over the sunlit
Earth cap the spacecraft sees, each point a Lambertian reflector: a finer model than the
estimator's, which takes the Earth as a point (docs/models/gyro-estimator.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attrecon import _core
from attrecon.environment.earth import WGS84_A_KM

#: The albedo integral's grid over the visible cap: rings from the sub-satellite point to the
#: horizon, points around each ring.
ALBEDO_RINGS = 12
ALBEDO_POINTS_PER_RING = 24
ALBEDO_PIECE = 500


@dataclass(frozen=True)
class GyroTruth:
    q_sensor_body: np.ndarray
    #: ``I + E``: scale errors on the diagonal, misalignment off it.
    matrix: np.ndarray
    bias_rad_s: np.ndarray
    bias_random_walk_rad_s_per_sqrt_s: float
    noise_rad_s: float
    quantization_rad_s: float

    @classmethod
    def draw(cls, rng, spec, truth_spec) -> GyroTruth:
        scale = rng.normal(0.0, truth_spec.scale_error_fraction, 3)
        off = rng.normal(0.0, np.radians(truth_spec.misalignment_deg), (3, 3))
        matrix = np.eye(3) + np.diag(scale) + (off - np.diag(np.diag(off)))
        return cls(
            q_sensor_body=spec.q_sensor_body,
            matrix=matrix,
            bias_rad_s=truth_spec.bias_rad_s,
            bias_random_walk_rad_s_per_sqrt_s=truth_spec.bias_random_walk_rad_s_per_sqrt_s,
            noise_rad_s=spec.noise_rad_s,
            quantization_rad_s=spec.quantization_rad_s,
        )

    def bias_at(self, rng, t_s: np.ndarray) -> np.ndarray:
        """The bias along the samples: the constant plus a random walk from the first."""
        steps = np.sqrt(np.diff(t_s, prepend=t_s[:1]))[:, None]
        walk = np.cumsum(
            rng.normal(0.0, self.bias_random_walk_rad_s_per_sqrt_s, (len(t_s), 3)) * steps,
            axis=0,
        )
        return self.bias_rad_s + walk

    def measure(self, rng_bias, rng_noise, t_s, omega_body_rad_s):
        """(readings in gyro axes, the bias along them)."""
        omega_gyro = _core.quat_rotate(self.q_sensor_body, omega_body_rad_s)
        bias = self.bias_at(rng_bias, t_s)
        reading = omega_gyro @ self.matrix.T + bias
        reading = reading + rng_noise.normal(0.0, self.noise_rad_s, reading.shape)
        if self.quantization_rad_s > 0.0:
            reading = np.round(reading / self.quantization_rad_s) * self.quantization_rad_s
        return reading, bias


def albedo_cosines(r_gcrs_km: np.ndarray, sun_gcrs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The visible Earth cap as a set of Lambertian patches: for each time, each patch's
    direction from the spacecraft (GCRS, unit) and its weight ``a⁻¹ dE/E_sun`` (the sunlight it
    reflects toward the spacecraft per unit albedo, as irradiance on a surface facing it)."""
    n = len(r_gcrs_km)
    distance = np.linalg.norm(r_gcrs_km, axis=1)
    up = r_gcrs_km / distance[:, None]
    helper = np.where(np.abs(up[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(up, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(up, e1)
    horizon = np.arccos(WGS84_A_KM / distance)
    ring = (np.arange(ALBEDO_RINGS) + 0.5) / ALBEDO_RINGS
    azimuth = 2.0 * np.pi * (np.arange(ALBEDO_POINTS_PER_RING) + 0.5) / ALBEDO_POINTS_PER_RING
    central = ring[None, :] * horizon[:, None]  # (n, rings)
    # Each patch's area on the sphere (km²): ring width times circumference share.
    d_central = horizon / ALBEDO_RINGS
    area = (WGS84_A_KM**2) * np.sin(central) * d_central[:, None] * (2 * np.pi)
    area = area / ALBEDO_POINTS_PER_RING
    c, s = np.cos(central)[:, :, None], np.sin(central)[:, :, None]
    ca, sa = np.cos(azimuth)[None, None, :], np.sin(azimuth)[None, None, :]
    normal = (
        c[..., None] * up[:, None, None, :]
        + (s * ca)[..., None] * e1[:, None, None, :]
        + (s * sa)[..., None] * e2[:, None, None, :]
    )  # (n, rings, points, 3)
    normal = normal.reshape(n, -1, 3)
    area = np.repeat(area, ALBEDO_POINTS_PER_RING, axis=1)
    to_patch = WGS84_A_KM * normal - r_gcrs_km[:, None, :]
    length = np.linalg.norm(to_patch, axis=2)
    u = to_patch / length[..., None]
    emission = np.clip(-np.sum(u * normal, axis=2), 0.0, None)
    solar = np.clip(np.sum(normal * sun_gcrs[:, None, :], axis=2), 0.0, None)
    # Radiance a E cos ζ / π, seen over the solid angle dA cos ε / d².
    weight = solar * emission * area / (np.pi * length**2)
    return u, weight


@dataclass(frozen=True)
class CssTruth:
    normals_body: np.ndarray
    scale_mA: np.ndarray
    offset_mA: np.ndarray
    albedo_fraction: float
    noise_mA: float
    quantization_mA: float

    @classmethod
    def draw(cls, rng, spec, truth_spec) -> CssTruth:
        n = len(spec.normals_body)
        return cls(
            normals_body=spec.normals_body,
            scale_mA=spec.scale_mA * (1.0 + rng.normal(0.0, truth_spec.scale_error_fraction, n)),
            offset_mA=rng.normal(0.0, truth_spec.offset_mA, n),
            albedo_fraction=truth_spec.albedo_fraction,
            noise_mA=spec.noise_mA,
            quantization_mA=spec.quantization_mA,
        )

    def currents(self, q_body_gcrs, sun_gcrs, illuminated_fraction, r_gcrs_km) -> np.ndarray:
        """Noise-free currents, (time, diode); in pieces that bound the albedo grid's memory."""
        out = np.empty((len(q_body_gcrs), len(self.normals_body)))
        for first in range(0, len(q_body_gcrs), ALBEDO_PIECE):
            piece = slice(first, first + ALBEDO_PIECE)
            out[piece] = self._currents(
                q_body_gcrs[piece], sun_gcrs[piece], illuminated_fraction[piece], r_gcrs_km[piece]
            )
        return out

    def _currents(self, q_body_gcrs, sun_gcrs, illuminated_fraction, r_gcrs_km) -> np.ndarray:
        sun_body = _core.quat_rotate(q_body_gcrs, sun_gcrs)
        direct = np.clip(sun_body @ self.normals_body.T, 0.0, None) * illuminated_fraction[:, None]
        u_gcrs, weight = albedo_cosines(r_gcrs_km, sun_gcrs)
        dcm = _core.quat_to_dcm(q_body_gcrs)
        u_body = np.einsum("nij,npj->npi", dcm, u_gcrs)
        facing = np.clip(np.einsum("npi,di->npd", u_body, self.normals_body), 0.0, None)
        albedo = self.albedo_fraction * np.einsum("np,npd->nd", weight, facing)
        return self.scale_mA * (direct + albedo) + self.offset_mA

    def measure(self, rng, q_body_gcrs, sun_gcrs, illuminated_fraction, r_gcrs_km):
        current = self.currents(q_body_gcrs, sun_gcrs, illuminated_fraction, r_gcrs_km)
        current = current + rng.normal(0.0, self.noise_mA, current.shape)
        if self.quantization_mA > 0.0:
            current = np.round(current / self.quantization_mA) * self.quantization_mA
        return current
