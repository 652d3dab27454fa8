"""The measurement stream the filter reads: every usable measurement in time order, each with
the environment its model needs, evaluated once here (vectorized) so the sequential kernel
does only attitude work.

Per row: ``t_s`` (seconds since the arc's epoch), ``kind`` (0 sun, 1 magnetometer, 2 horizon),
``value`` (sun: α, β in rad; magnetometer: nT in sensor axes; horizon: +1 Earth-in, -1
Earth-out) and ``env`` (16 columns; sun: the apparent Sun direction from the spacecraft in
GCRS; magnetometer: the IGRF field in GCRS, nT; horizon: the position in ITRS, km, the GCRS ->
ITRS matrix, row-major, and the Moon's direction from the spacecraft in GCRS with its angular
radius in rad; the rest zeros).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attrecon import _core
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

    def part(self, rows: slice) -> MeasurementStream:
        """The measurements of ``rows`` (a slice of the time-ordered stream)."""
        return MeasurementStream(
            self.epoch, self.t_s[rows], self.kind[rows], self.value[rows], self.env[rows]
        )


def build_stream(
    telemetry: Telemetry,
    table: EnvironmentTable,
    use_sun: bool = True,
    use_mag: bool = True,
    use_horizon: bool = True,
) -> MeasurementStream:
    """The stream of the telemetry's usable rows, assembled in the core (each row's
    environment interpolated on the table's grid, the sensors merged in time order)."""
    epoch = table.epoch

    def rows(use: bool, time: Time, *values):
        if use and len(time):
            return (time.seconds_since(epoch), *values)
        return (np.zeros(0), *(np.zeros((0, *np.shape(v)[1:])) for v in values))

    sun_t_s, sun_angles_rad = rows(
        use_sun,
        telemetry.sun_time,
        np.radians(np.column_stack([telemetry.sun_alpha_deg, telemetry.sun_beta_deg])),
    )
    mag_t_s, mag_sensor_nT = rows(use_mag, telemetry.mag_time, telemetry.mag_sensor_nT)
    horizon_t_s, horizon_earth_in = rows(
        use_horizon, telemetry.horizon_time, telemetry.horizon_earth_in
    )
    t_s, kind, value, env = _core.measurement_stream(
        *table.stream_grid(),
        sun_t_s=sun_t_s,
        sun_angles_rad=sun_angles_rad,
        mag_t_s=mag_t_s,
        mag_sensor_nT=mag_sensor_nT,
        horizon_t_s=horizon_t_s,
        horizon_earth_in=horizon_earth_in,
        **table.moon_grid(),
    )
    return MeasurementStream(epoch, t_s, kind, value, env)
