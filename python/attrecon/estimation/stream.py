"""The measurement stream the filter reads: every usable measurement in time order, each with
the environment its model needs, evaluated once here (vectorized) so the sequential kernel
does only attitude work.

Per row: ``t_s`` (seconds since the arc's epoch), ``kind`` (0 sun, 1 magnetometer, 2 horizon,
3 sighting), ``value`` (sun: α, β in rad; magnetometer: nT in sensor axes; horizon: +1
Earth-in, -1 Earth-out; sighting: α, β in rad and the frame's index among the spacecraft
file's sighting frames) and ``env`` (16 columns; sun: the apparent Sun direction from the
spacecraft in GCRS; magnetometer: the IGRF field in GCRS, nT; horizon: the position in ITRS,
km, the GCRS -> ITRS matrix, row-major, and the Moon's direction from the spacecraft in GCRS
with its angular radius in rad; sighting: the source's apparent direction in GCRS, the frame's
``q_frame_body`` and the angles' 1-sigma in rad; the rest zeros).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attrecon import _core
from attrecon.environment.table import EnvironmentTable
from attrecon.estimation.layout import KIND_NAMES
from attrecon.telemetry import Telemetry
from attrecon.times import Time

SUN, MAG, HORIZON, SIGHTING = (
    KIND_NAMES.index(name) for name in ("sun", "mag", "horizon", "sighting")
)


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
    sighting_frames: dict | None = None,
) -> MeasurementStream:
    """The stream of the telemetry's usable rows, assembled in the core (each row's
    environment interpolated on the table's grid, the sensors merged in time order); the
    sightings with ``sighting_frames`` (the spacecraft file's, by name), none without."""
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
        **_sighting_rows(telemetry, epoch, sighting_frames),
    )
    return MeasurementStream(epoch, t_s, kind, value, env)


def _sighting_rows(telemetry: Telemetry, epoch: Time, frames: dict | None) -> dict:
    """The core's sighting arguments (none without frames or sightings)."""
    if not frames or not len(telemetry.sighting_time):
        return {}
    names = list(frames)
    index = {name: i for i, name in enumerate(names)}
    ra, dec = np.radians(telemetry.sighting_ref_ra_deg), np.radians(telemetry.sighting_ref_dec_deg)
    return {
        "sighting_t_s": telemetry.sighting_time.seconds_since(epoch),
        "sighting_angles_rad": np.radians(
            np.column_stack([telemetry.sighting_alpha_deg, telemetry.sighting_beta_deg])
        ),
        "sighting_source_icrs": np.column_stack(
            [np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)]
        ),
        "sighting_frame": np.array([index[f] for f in telemetry.sighting_frame], dtype=float),
        "sighting_frame_q_body": np.array([frames[n].q_frame_body for n in names], dtype=float),
        "sighting_frame_sigma_rad": np.radians([frames[n].noise_deg for n in names]),
    }
