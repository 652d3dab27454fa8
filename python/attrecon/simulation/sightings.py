"""Truth sightings: the catalogue's point sources as the spacecraft's sighting frames see them.

A sighting frame's boresight is its +z and its angles are the sun sensor's, ``α = atan2(s_x,
s_z)`` and ``β = atan2(s_y, s_z)``. A frame mounted across the spin axis sweeps a band of the
sky every spin; a source is reported once per pass, when it crosses the frame's y-z plane
(``α = 0``, the centre line of a slit across the scan) inside the field of view and clear of
the Earth's disc. The report carries the crossing's time and both angles with the frame's
noise, measured in the frame's truth mounting (its nominal one turned by the truth alignment
error); the source's catalogue direction is aberrated by the spacecraft's barycentric
velocity, as the Sun's is.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources

import numpy as np

from attrecon import _core
from attrecon.environment.earth import WGS84_A_KM
from attrecon.environment.sun import apparent_direction
from attrecon.environment.table import EnvironmentTable
from attrecon.rotations import compose
from attrecon.telemetry import Telemetry, off_boresight_deg

#: The catalogue shipped with the package (``data/stars/SOURCE.md``).
CATALOG_RESOURCE = ("data", "stars", "bright_stars.csv")
#: A line of sight that passes this close above the ellipsoid's equatorial radius is taken as
#: blocked by the Earth and its atmosphere [km].
EARTH_BLOCKING_HEIGHT_KM = 100.0
#: Bisection steps that bring a crossing's time from the 1 s bracket to below a nanosecond.
CROSSING_BISECTIONS = 32
#: Truth samples per block, to keep the (samples x sources) arrays small on long arcs.
BLOCK_SAMPLES = 3600


@dataclass(frozen=True)
class Catalog:
    """Point sources: names, ICRS right ascension and declination (deg), unit vectors."""

    names: np.ndarray
    ra_deg: np.ndarray
    dec_deg: np.ndarray
    v_mag: np.ndarray

    @property
    def u_icrs(self) -> np.ndarray:
        return radec_unit_vectors(self.ra_deg, self.dec_deg)


def radec_unit_vectors(ra_deg, dec_deg) -> np.ndarray:
    """(N, 3) ICRS unit vectors of right ascensions and declinations (deg)."""
    ra, dec = np.radians(ra_deg), np.radians(dec_deg)
    return np.column_stack([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)])


def load_catalog(magnitude_limit: float = 6.0) -> Catalog:
    """The shipped catalogue's sources no fainter than ``magnitude_limit``."""
    resource = resources.files("attrecon").joinpath(*CATALOG_RESOURCE)
    with resource.open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    v_mag = np.array([float(r["v_mag"]) for r in rows])
    keep = v_mag <= magnitude_limit
    return Catalog(
        names=np.array([r["name"] for r in rows], dtype=object)[keep],
        ra_deg=np.array([float(r["ra_deg"]) for r in rows])[keep],
        dec_deg=np.array([float(r["dec_deg"]) for r in rows])[keep],
        v_mag=v_mag[keep],
    )


@dataclass(frozen=True)
class SightingFrameTruth:
    name: str
    #: The truth mounting, ``x_frame = A(q) x_body``.
    q_frame_body: np.ndarray
    noise_deg: float
    field_of_view_half_deg: float


def _frame_vectors(q_frame_gcrs: np.ndarray, u_gcrs: np.ndarray) -> np.ndarray:
    """(T, S, 3) frame components of (T, S, 3) GCRS directions at attitudes (T, 4)."""
    a = _core.quat_to_dcm(q_frame_gcrs)
    return np.einsum("tij,tsj->tsi", a, u_gcrs)


def _apparent(table: EnvironmentTable, t_s: np.ndarray, u_icrs: np.ndarray) -> np.ndarray:
    """(T, S, 3) apparent directions of the sources at ``t_s``."""
    velocity = table.observer_velocity_bcrs_at(t_s)
    return apparent_direction(u_icrs[None, :, :], velocity[:, None, :])


def _clear_of_earth(r_gcrs_km: np.ndarray, u_gcrs: np.ndarray) -> np.ndarray:
    """Whether each line of sight (T, S, 3) from positions (T, 3) misses the Earth's disc."""
    distance = np.linalg.norm(r_gcrs_km, axis=1)
    nadir = -r_gcrs_km / distance[:, None]
    disc = np.arcsin((WGS84_A_KM + EARTH_BLOCKING_HEIGHT_KM) / distance)
    angle = np.arccos(np.clip(np.einsum("ti,tsi->ts", nadir, u_gcrs), -1.0, 1.0))
    return angle > disc[:, None]


def truth_sightings(
    frames: list[SightingFrameTruth],
    catalog: Catalog,
    table: EnvironmentTable,
    t_s: np.ndarray,
    q_body_gcrs: np.ndarray,
    attitude_at,
    rng: np.random.Generator,
) -> Telemetry:
    """The sightings of every frame over the truth samples ``t_s`` (s since the table's epoch,
    increasing) with attitudes ``q_body_gcrs``; ``attitude_at(t_s)`` interpolates the truth
    attitude between them (the crossings' times are found on it)."""
    u_icrs = catalog.u_icrs
    found = []  # (time s, frame index, source index, alpha deg, beta deg)
    for index, frame in enumerate(frames):
        half_rad = np.radians(frame.field_of_view_half_deg)
        for first in range(0, len(t_s) - 1, BLOCK_SAMPLES):
            block = slice(first, min(first + BLOCK_SAMPLES + 1, len(t_s)))
            t_block = t_s[block]
            q_frame = compose(frame.q_frame_body, q_body_gcrs[block])
            s = _frame_vectors(q_frame, _apparent(table, t_block, u_icrs))
            # A crossing of the y-z plane in front of the frame, near the field of view.
            ahead = (s[:-1, :, 2] > 0.0) & (s[1:, :, 2] > 0.0)
            crosses = ahead & (np.sign(s[:-1, :, 0]) != np.sign(s[1:, :, 0]))
            near = np.abs(np.arctan2(s[:-1, :, 1], s[:-1, :, 2])) < half_rad + 0.1
            k, source = np.nonzero(crosses & near)
            if not len(k):
                continue
            low, high = t_block[k], t_block[k + 1]
            sign_low = np.sign(s[k, source, 0])
            for _ in range(CROSSING_BISECTIONS):
                middle = 0.5 * (low + high)
                x = _source_in_frame(frame, table, attitude_at, middle, u_icrs[source])[:, 0]
                same = np.sign(x) == sign_low
                low = np.where(same, middle, low)
                high = np.where(same, high, middle)
            t_cross = 0.5 * (low + high)
            vectors = _source_in_frame(frame, table, attitude_at, t_cross, u_icrs[source])
            r_gcrs_km, _ = table.position_velocity(t_cross)
            u_gcrs = _apparent(table, t_cross, u_icrs[source])[np.arange(len(source)), 0]
            clear = _clear_of_earth(r_gcrs_km, u_gcrs[:, None, :])[:, 0]
            alpha = np.degrees(np.arctan2(vectors[:, 0], vectors[:, 2]))
            beta = np.degrees(np.arctan2(vectors[:, 1], vectors[:, 2]))
            alpha = alpha + frame.noise_deg * rng.normal(size=len(alpha))
            beta = beta + frame.noise_deg * rng.normal(size=len(beta))
            seen = clear & (off_boresight_deg(alpha, beta) <= frame.field_of_view_half_deg)
            found.append(
                np.column_stack([t_cross, np.full(len(k), index), source, alpha, beta])[seen]
            )
    rows = np.concatenate(found) if found else np.zeros((0, 5))
    rows = rows[np.argsort(rows[:, 0], kind="stable")]
    telemetry = Telemetry.empty()
    telemetry.sighting_time = table.epoch + rows[:, 0]
    names = np.array([f.name for f in frames], dtype=object)
    telemetry.sighting_frame = names[rows[:, 1].astype(int)] if len(rows) else names[:0]
    source = rows[:, 2].astype(int)
    telemetry.sighting_ref_ra_deg = catalog.ra_deg[source]
    telemetry.sighting_ref_dec_deg = catalog.dec_deg[source]
    telemetry.sighting_alpha_deg = rows[:, 3]
    telemetry.sighting_beta_deg = rows[:, 4]
    return telemetry


def _source_in_frame(frame, table, attitude_at, t_s, u_icrs) -> np.ndarray:
    """(N, 3) frame components of one source per time."""
    q_frame = compose(frame.q_frame_body, attitude_at(t_s))
    u_gcrs = apparent_direction(u_icrs, table.observer_velocity_bcrs_at(t_s))
    return _frame_vectors(q_frame, u_gcrs[:, None, :])[:, 0]
