"""The measurement stream the filter reads: every usable measurement in time order, each with
the environment its model needs, evaluated once here (vectorized) so the sequential kernel
does only attitude work.

Per row: ``t_s`` (seconds since the arc's epoch), ``kind`` (0 sun, 1 magnetometer, 2 horizon),
``value`` (sun: α, β in rad; magnetometer: nT in sensor axes; horizon: +1 Earth-in, -1
Earth-out) and ``env`` (sun: the apparent Sun direction from the spacecraft in GCRS;
magnetometer: the IGRF field in GCRS, nT; horizon: the position in ITRS, km, and the GCRS ->
ITRS matrix, row-major).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attrecon.environment.table import EnvironmentTable
from attrecon.telemetry import Telemetry
from attrecon.times import Time

SUN, MAG, HORIZON = 0, 1, 2
KIND_NAMES = {SUN: "sun", MAG: "mag", HORIZON: "horizon"}


@dataclass(frozen=True)
class MeasurementStream:
    epoch: Time
    t_s: np.ndarray
    kind: np.ndarray
    value: np.ndarray
    env: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def times(self) -> Time:
        return self.epoch + self.t_s

    def of_kind(self, kind: int) -> np.ndarray:
        return np.flatnonzero(self.kind == kind)


def build_stream(
    telemetry: Telemetry,
    table: EnvironmentTable,
    use_sun: bool = True,
    use_mag: bool = True,
    use_horizon: bool = True,
) -> MeasurementStream:
    epoch = table.epoch
    parts = []
    if use_sun and len(telemetry.sun_time):
        t = telemetry.sun_time.seconds_since(epoch)
        env = np.zeros((len(t), 12))
        env[:, :3] = table.sun_direction_at(t)
        value = np.zeros((len(t), 3))
        value[:, 0] = np.radians(telemetry.sun_alpha_deg)
        value[:, 1] = np.radians(telemetry.sun_beta_deg)
        parts.append((t, SUN, value, env))
    if use_mag and len(telemetry.mag_time):
        t = telemetry.mag_time.seconds_since(epoch)
        env = np.zeros((len(t), 12))
        env[:, :3] = table.field_at(t)
        parts.append((t, MAG, telemetry.mag_sensor_nT.astype(float), env))
    if use_horizon and len(telemetry.horizon_time):
        t = telemetry.horizon_time.seconds_since(epoch)
        r, _ = table.position_velocity(t)
        m = table.gcrs_to_itrs_at(t)
        env = np.zeros((len(t), 12))
        env[:, :3] = np.einsum("nij,nj->ni", m, r)
        env[:, 3:] = m.reshape(len(t), 9)
        value = np.zeros((len(t), 3))
        value[:, 0] = np.where(telemetry.horizon_earth_in, 1.0, -1.0)
        parts.append((t, HORIZON, value, env))
    if not parts:
        empty = np.zeros(0)
        return MeasurementStream(
            epoch, empty, np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 12))
        )
    t_s = np.concatenate([p[0] for p in parts])
    kind = np.concatenate([np.full(len(p[0]), p[1], dtype=np.int64) for p in parts])
    value = np.concatenate([p[2] for p in parts])
    env = np.concatenate([p[3] for p in parts])
    order = np.lexsort((kind, t_s))
    return MeasurementStream(
        epoch,
        np.ascontiguousarray(t_s[order]),
        np.ascontiguousarray(kind[order]),
        np.ascontiguousarray(value[order]),
        np.ascontiguousarray(env[order]),
    )
