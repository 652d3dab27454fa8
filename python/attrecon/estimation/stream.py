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
from attrecon.estimation.layout import KIND_NAMES
from attrecon.telemetry import Telemetry
from attrecon.times import Time

SUN, MAG, HORIZON = (KIND_NAMES.index(name) for name in ("sun", "mag", "horizon"))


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
    # Per kind: times, values (n, <= 3) and environment (n, <= 12), placed into the sorted
    # stream once at the end (no per-kind (n, 12) arrays to concatenate and reorder).
    parts = []
    if use_sun and len(telemetry.sun_time):
        t = telemetry.sun_time.seconds_since(epoch)
        angles = np.radians(np.column_stack([telemetry.sun_alpha_deg, telemetry.sun_beta_deg]))
        parts.append((t, SUN, angles, table.sun_direction_at(t)))
    if use_mag and len(telemetry.mag_time):
        t = telemetry.mag_time.seconds_since(epoch)
        parts.append((t, MAG, telemetry.mag_sensor_nT.astype(float), table.field_at(t)))
    if use_horizon and len(telemetry.horizon_time):
        t = telemetry.horizon_time.seconds_since(epoch)
        r, _ = table.position_velocity(t)
        m = table.gcrs_to_itrs_at(t)
        env = np.concatenate([np.einsum("nij,nj->ni", m, r), m.reshape(len(t), 9)], axis=1)
        edge = np.where(telemetry.horizon_earth_in, 1.0, -1.0)[:, None]
        parts.append((t, HORIZON, edge, env))
    t_all = np.concatenate([np.zeros(0)] + [p[0] for p in parts])
    kind_all = np.concatenate(
        [np.zeros(0, np.int64)] + [np.full(len(p[0]), p[1], dtype=np.int64) for p in parts]
    )
    order = np.lexsort((kind_all, t_all))
    position = np.empty_like(order)
    position[order] = np.arange(len(order))
    value = np.zeros((len(order), 3))
    env = np.zeros((len(order), 12))
    start = 0
    for t, _, part_value, part_env in parts:
        rows = position[start : start + len(t)]
        value[rows, : part_value.shape[1]] = part_value
        env[rows, : part_env.shape[1]] = part_env
        start += len(t)
    return MeasurementStream(epoch, t_all[order], kind_all[order], value, env)
