"""Faults injected into the simulated telemetry, and the truth list of what they did.

A scenario's ``[[truth.faults]]`` tables (docs/scenarios.md) act on the fault-free telemetry
in five stages, and within a stage in the file's order:

1. values: ``mag_spike``, ``mag_stuck_axis``, ``mag_saturation``, ``mag_coil_offset`` and
   ``sun_glint`` change readings;
2. insertions: ``moon_in_horizon`` and ``spurious_horizon`` add horizon crossings;
3. removals: ``missed_crossing``, ``sun_dropout``, ``lost_frames`` and ``gap``;
4. ``time_jump`` moves time tags; the rows keep their place, so the file is out of order;
5. ``repeated_frames`` writes frames twice.

A *frame* is the rows that share one time tag (the sun and magnetometer samples of one
instant; a horizon crossing or a coil command alone, unless it falls on a sample's instant).
A fault's random choices come from its own child of the run's ``faults`` stream (child n for
the table ``truth.faults[n]``) and are made among the fault-free rows of its span, so that
no fault changes another's choices, nor any other draw of the run.

Every row a fault touched is listed in ``truth_faults.csv`` (docs/products.md): what the
telemetry holds and what it would hold without the fault.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv

from attrecon import _core
from attrecon.environment.moon import MOON_RADIUS_KM, moon_track
from attrecon.environment.table import EnvironmentTable
from attrecon.errors import ConfigError
from attrecon.io import atomic_path, csv_write_options
from attrecon.rotations import conjugate
from attrecon.scenario import Fault, Scenario
from attrecon.simulation.sensors import find_crossings, horizon_crossing_function
from attrecon.simulation.truth import Truth
from attrecon.telemetry import (
    ALL_COLUMNS,
    COLUMNS,
    KINDS,
    SPINNER_KINDS,
    TEXT_COLUMNS,
    VALUE_COLUMNS,
    Telemetry,
    telemetry_columns,
    telemetry_rows,
    write_telemetry_columns,
)
from attrecon.times import Time

#: The value columns a row carries, in the order of ``_Rows.values``.
VALUE_NAMES = (
    *VALUE_COLUMNS["sun"],
    *VALUE_COLUMNS["mag"],
    *VALUE_COLUMNS["coil"],
    *VALUE_COLUMNS["gyro"],
    *VALUE_COLUMNS["css"],
)
_SUN, _MAG, _COIL, _GYRO = slice(0, 2), slice(2, 5), slice(5, 8), slice(8, 11)
_CSS_DIODE, _CSS_CURRENT = 11, 12
#: The faults act on the spinner's sensors; their truth list carries those sensors' columns.
SPINNER_COLUMNS = COLUMNS[2:]
_KIND = {name: code for code, name in enumerate(KINDS)}
#: The kinds of the rows: the spinner's sensors, which the faults act on, and the gyro's and
#: the photodiodes', which they carry along; the sightings pass by them
#: (FaultedTelemetry.sightings).
_ROW_KINDS = (*SPINNER_KINDS, "gyro", "css")
#: The columns of the rows as written (a kind's group left out when it has no rows).
_ROW_COLUMNS = (*COLUMNS, *VALUE_COLUMNS["gyro"], *VALUE_COLUMNS["css"])
_STAGES = (
    ("mag_spike", "mag_stuck_axis", "mag_saturation", "mag_coil_offset", "sun_glint"),
    ("moon_in_horizon", "spurious_horizon"),
    ("missed_crossing", "sun_dropout", "lost_frames", "gap"),
    ("time_jump",),
    ("repeated_frames",),
)
#: Faults whose rows the CCSDS frames cannot carry: a frame's time tag is its place in the
#: stream, and a repeated frame is the ingest's own check (docs/telemetry.md).
TABLE_ONLY_FAULTS = ("time_jump", "repeated_frames")
#: The Moon search: the spin axis is screened every second, and where the Moon may lie on the
#: line of sight's cone the line of sight is sampled so finely that it moves a quarter of the
#: Moon's angular radius between samples; a chord across the disc shorter than that (a pass
#: within 1 % of the radius from the limb) can be missed.
MOON_SCREEN_STEP_S = 1.0
MOON_SAMPLES_PER_RADIUS = 4.0
TRUTH_FAULTS_FILE = "truth_faults.csv"
#: The columns of ``truth_faults.csv``: the fault, what it did, the row as written (for a
#: removed row, as it would have been), and the fault-free row's time and readings.
TRUE_COLUMNS = (
    "true_time_utc",
    *(f"true_{n}" for n in (*VALUE_COLUMNS["sun"], *VALUE_COLUMNS["mag"])),
)
FAULT_COLUMNS = (
    "fault_index",
    "fault",
    "action",
    "kind",
    "time_utc",
    "stop_utc",
    "rows",
    *SPINNER_COLUMNS,
    *TRUE_COLUMNS,
)


@dataclass(frozen=True)
class Trajectory:
    """The truth trajectory as the faults see it."""

    epoch: Time
    duration_s: float
    #: The body rates at the truth samples (their largest sets the Moon search's step).
    omega_body_rad_s: np.ndarray
    q_body_gcrs_at: Callable[[np.ndarray], np.ndarray]
    table: EnvironmentTable


@dataclass
class _Rows:
    """Telemetry rows in file order. ``origin`` is the fault-free row a row is (or copies),
    -1 for a row a fault made up; ``true_tai_ns`` its time before any time jump."""

    tai_ns: np.ndarray
    kind: np.ndarray
    values: np.ndarray
    earth_in: np.ndarray
    row_id: np.ndarray
    origin: np.ndarray
    true_tai_ns: np.ndarray

    @classmethod
    def of(cls, telemetry: Telemetry) -> _Rows:
        tai, columns = telemetry_rows(telemetry)
        kind = np.zeros(len(tai), dtype=np.int8)
        for name, code in _KIND.items():
            kind[columns["kind"] == name] = code
        absent = np.full(len(tai), np.nan)
        values = np.column_stack([columns.get(name, absent) for name in VALUE_NAMES]).reshape(
            -1, len(VALUE_NAMES)
        )
        ids = np.arange(len(tai))
        return cls(tai, kind, values, columns["horizon_edge"] == "in", ids, ids.copy(), tai)

    def __len__(self) -> int:
        return len(self.tai_ns)

    def take(self, index) -> _Rows:
        return _Rows(*(getattr(self, f)[index] for f in _ROW_FIELDS))

    def join(self, other: _Rows) -> _Rows:
        return _Rows(*(np.concatenate([getattr(self, f), getattr(other, f)]) for f in _ROW_FIELDS))

    def columns(self) -> dict[str, np.ndarray]:
        """The telemetry columns of these rows, as :func:`telemetry_columns` gives them."""
        kinds = np.array(KINDS, dtype=object)[self.kind]
        horizon = self.kind == _KIND["horizon"]
        edge = np.full(len(self), None, dtype=object)
        edge[horizon] = np.where(self.earth_in[horizon], "in", "out")
        columns = {"time_utc": _utc(self.tai_ns), "kind": kinds, "horizon_edge": edge}
        columns.update({name: self.values[:, i] for i, name in enumerate(VALUE_NAMES)})
        return {name: columns[name] for name in _ROW_COLUMNS}

    def telemetry(self) -> Telemetry:
        """The rows by sensor, in time order (as a reader without duplicate checks sees them)."""
        rows = self.take(np.argsort(self.tai_ns, kind="stable"))
        out = Telemetry.empty()
        for name in _ROW_KINDS:
            mine = rows.kind == _KIND[name]
            time, values = Time(rows.tai_ns[mine]), rows.values[mine]
            if name == "sun":
                out.sun_time, out.sun_alpha_deg, out.sun_beta_deg = time, *values[:, _SUN].T
            elif name == "mag":
                out.mag_time, out.mag_sensor_nT = time, values[:, _MAG]
            elif name == "horizon":
                out.horizon_time, out.horizon_earth_in = time, rows.earth_in[mine]
            elif name == "coil":
                out.coil_time, out.coil_dipole_body_A_m2 = time, values[:, _COIL]
            elif name == "gyro":
                out.gyro_time, out.gyro_rad_s = time, values[:, _GYRO]
            else:
                out.css_time = time
                out.css_diode = values[:, _CSS_DIODE].astype(np.int64)
                out.css_current_mA = values[:, _CSS_CURRENT]
        return out


_ROW_FIELDS = ("tai_ns", "kind", "values", "earth_in", "row_id", "origin", "true_tai_ns")


def _utc(tai_ns: np.ndarray) -> np.ndarray:
    return Time(tai_ns).utc_iso(6) if len(tai_ns) else np.zeros(0, dtype=str)


@dataclass
class _Log:
    """What the faults did: rows touched (by id, looked up in the final rows), rows removed
    (as they were), and spans removed (a count per kind)."""

    touched: list = field(default_factory=list)
    removed: list = field(default_factory=list)
    spans: list = field(default_factory=list)

    def touch(self, fault: Fault, action: str, ids: np.ndarray) -> None:
        self.touched.append((fault, action, np.asarray(ids)))

    def remove(self, fault: Fault, rows: _Rows) -> None:
        self.removed.append((fault, rows))

    def remove_span(self, fault: Fault, rows: _Rows) -> None:
        """Counts the fault-free rows: one a fault made up and another took never reached the
        telemetry."""
        for name, code in _KIND.items():
            count = int(np.sum((rows.kind == code) & (rows.origin >= 0)))
            if count:
                self.spans.append((fault, name, count))


@dataclass
class FaultedTelemetry:
    """The telemetry as written, and the truth list of the faults in it."""

    rows: _Rows
    truth_list: dict[str, np.ndarray]
    #: The sightings (Telemetry.sighting_*), which no fault touches.
    sightings: Telemetry | None = None

    @cached_property
    def telemetry(self) -> Telemetry:
        """The rows by sensor, in time order."""
        telemetry = self.rows.telemetry()
        if self.sightings is not None:
            for name in _SIGHTING_FIELDS:
                setattr(telemetry, name, getattr(self.sightings, name))
        return telemetry

    def columns(self) -> dict[str, np.ndarray]:
        """The rows as written: the faults' rows and the sightings merged in time order."""
        columns = self.rows.columns()
        if self.sightings is None or not len(self.sightings.sighting_time):
            return columns
        extra = telemetry_columns(self.sightings)
        for table, n in ((columns, len(self.rows)), (extra, len(self.sightings.sighting_time))):
            for name in ALL_COLUMNS:
                if name not in table:
                    table[name] = (
                        np.full(n, None, dtype=object)
                        if name in TEXT_COLUMNS
                        else np.full(n, np.nan)
                    )
        tai = np.concatenate([self.rows.tai_ns, self.sightings.sighting_time.tai_ns])
        order = np.argsort(tai, kind="stable")
        return {
            name: np.concatenate([np.asarray(columns[name], dtype=object), extra[name]])[order]
            if name in TEXT_COLUMNS
            else np.concatenate([columns[name], extra[name]])[order]
            for name in ALL_COLUMNS
        }

    def write(self, folder: Path, telemetry_format: str) -> None:
        write_telemetry_columns(folder / f"telemetry.{telemetry_format}", self.columns())
        _write_truth_list(folder / TRUTH_FAULTS_FILE, self.truth_list)


_SIGHTING_FIELDS = (
    "sighting_time",
    "sighting_frame",
    "sighting_ref_ra_deg",
    "sighting_ref_dec_deg",
    "sighting_alpha_deg",
    "sighting_beta_deg",
)


def check_faults(scenario: Scenario, duration_s: float, packets: bool) -> None:
    """Refuse, before any work, faults outside the arc flown and faults packets cannot carry."""
    for fault in scenario.truth.faults:
        if fault.stop_s > duration_s:
            key = "time_s" if fault.instantaneous else "stop_s"
            raise ConfigError(
                f"{scenario.source}: truth.faults[{fault.index}].{key} = {fault.stop_s!r} is "
                f"beyond the arc's end at {duration_s:g} s"
            )
        if packets and fault.kind in TABLE_ONLY_FAULTS:
            raise ConfigError(
                f"{scenario.source}: {fault.name} changes the telemetry table's rows, which "
                f"the packets cannot carry; simulate this scenario without --packets"
            )


def inject_faults(
    scenario: Scenario,
    truth: Truth,
    telemetry: Telemetry,
    trajectory: Trajectory,
    rng: np.random.Generator,
) -> FaultedTelemetry:
    """The telemetry with the scenario's faults, and their truth list."""
    base = _Rows.of(telemetry)
    faults = scenario.truth.faults
    streams = rng.spawn(len(faults)) if faults else []
    context = _Context(scenario, truth, trajectory, base, next_id=len(base))
    rows, log = base, _Log()
    for stage in _STAGES:
        for fault in faults:
            if fault.kind in stage:
                rows = _ACTIONS[fault.kind](context, fault, streams[fault.index], rows, log)
    return FaultedTelemetry(rows, _truth_list(log, rows, base, trajectory.epoch))


@dataclass
class _Context:
    scenario: Scenario
    truth: Truth
    trajectory: Trajectory
    #: The fault-free rows; a row's id is its index here.
    base: _Rows
    #: The id of the next row a fault makes (inserted rows, copies).
    next_id: int

    def t_s(self, tai_ns: np.ndarray) -> np.ndarray:
        return (tai_ns - self.trajectory.epoch.tai_ns) / 1e9

    def new_ids(self, n: int) -> np.ndarray:
        self.next_id += n
        return np.arange(self.next_id - n, self.next_id)

    def candidates(self, fault: Fault, kind: str | None) -> np.ndarray:
        """The fault-free rows the fault may strike (ids, in time order): those of its kind
        in its span, or for one given by ``time_s`` the first frame at or after it."""
        base = self.base
        t = self.t_s(base.tai_ns)
        mine = np.ones(len(base), dtype=bool) if kind is None else base.kind == _KIND[kind]
        if not fault.instantaneous:
            return base.row_id[mine & (t >= fault.start_s) & (t <= fault.stop_s)]
        later = mine & (t >= fault.start_s)
        if not later.any():
            return base.row_id[:0]
        first = base.tai_ns[later].min()
        return base.row_id[mine & (base.tai_ns == first)]

    def struck(self, fault: Fault, kind: str | None, rng, frames: bool = False) -> np.ndarray:
        """The candidates a fault strikes: each (or each frame) with its ``fraction``."""
        ids = self.candidates(fault, kind)
        if fault.instantaneous:
            return ids
        if not frames:
            return ids[rng.random(len(ids)) < fault.rate]
        tags, frame = np.unique(self.base.tai_ns[ids], return_inverse=True)
        return ids[(rng.random(len(tags)) < fault.rate)[frame]]


def _locate(rows: _Rows, ids: np.ndarray) -> np.ndarray:
    """Where the rows with these ids (all present) are now, in the ids' order."""
    sorter = np.argsort(rows.row_id)
    return sorter[np.searchsorted(rows.row_id, ids, sorter=sorter)]


def _in_span(context: _Context, rows: _Rows, fault: Fault) -> np.ndarray:
    t = context.t_s(rows.tai_ns)
    return (t >= fault.start_s) & (t <= fault.stop_s)


# --------------------------------------------------------------------------------------------
# Values


def _mag_spike(context, fault, rng, rows, log):
    ids = context.struck(fault, "mag", rng)
    direction = rng.normal(size=(len(ids), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return _change(rows, log, fault, ids, _MAG, lambda v: v + fault.size["size_nT"] * direction)


def _sun_glint(context, fault, rng, rows, log):
    ids = context.struck(fault, "sun", rng)
    phase = rng.uniform(0.0, 2.0 * np.pi, len(ids))
    offset = fault.size["offset_deg"] * np.column_stack([np.cos(phase), np.sin(phase)])
    return _change(rows, log, fault, ids, _SUN, lambda v: v + offset)


def _mag_stuck_axis(context, fault, rng, rows, log):
    ids = np.sort(context.candidates(fault, "mag"))
    axis = "xyz".index(fault.size["axis"])
    held = rows.values[_locate(rows, ids[:1]), _MAG.start + axis]

    def hold(v):
        v = v.copy()
        v[:, axis] = held
        return v

    return _change(rows, log, fault, ids[1:], _MAG, hold)


def _mag_saturation(context, fault, rng, rows, log):
    ids = context.candidates(fault, "mag")
    limit = fault.size["limit_nT"]
    beyond = np.any(np.abs(rows.values[_locate(rows, ids), _MAG]) > limit, axis=1)
    ids = ids[beyond]
    return _change(rows, log, fault, ids, _MAG, lambda v: np.clip(v, -limit, limit))


def _mag_coil_offset(context, fault, rng, rows, log):
    ids = context.candidates(fault, "mag")
    t = context.t_s(context.base.tai_ns[ids])
    on = np.zeros(len(ids), dtype=bool)
    for segment in context.scenario.coils:
        if np.any(segment.dipole_body_A_m2 != 0):
            on |= (t >= segment.start_s) & (t < segment.stop_s)
    return _change(rows, log, fault, ids[on], _MAG, lambda v: v + fault.size["offset_nT"])


def _change(rows: _Rows, log: _Log, fault: Fault, ids, columns: slice, change) -> _Rows:
    """Apply ``change`` to those columns of the rows with these ids (its arrays follow the
    ids' order). The value faults come first: every fault-free row is still there."""
    where = _locate(rows, ids)
    values = rows.values.copy()
    values[where, columns] = change(values[where, columns])
    log.touch(fault, "changed", ids)
    return replace(rows, values=values)


# --------------------------------------------------------------------------------------------
# Insertions


def _spurious_horizon(context, fault, rng, rows, log):
    width = fault.size["width_s"]
    if fault.instantaneous:
        t_in = np.array([fault.start_s])
    else:
        count = rng.poisson(fault.rate * (fault.stop_s - fault.start_s) / 3600.0)
        t_in = np.sort(rng.uniform(fault.start_s, max(fault.start_s, fault.stop_s - width), count))
    return _insert_pairs(context, fault, rows, log, t_in, t_in + width)


def _moon_in_horizon(context, fault, rng, rows, log):
    t_in, t_out = moon_crossings(context.truth, context.trajectory, fault.start_s, fault.stop_s)
    delay = context.truth.horizon_sensor.trigger_delay_s
    return _insert_pairs(context, fault, rows, log, t_in + delay, t_out + delay)


def _insert_pairs(context, fault, rows, log, t_in, t_out) -> _Rows:
    """Earth-in at each ``t_in``, Earth-out at each ``t_out``, among the rows in time order."""
    n = len(t_in)
    t = np.concatenate([t_in, t_out])
    ids = context.new_ids(2 * n)
    tai = (context.trajectory.epoch + t).tai_ns
    new = _Rows(
        tai_ns=tai,
        kind=np.full(2 * n, _KIND["horizon"], dtype=np.int8),
        values=np.full((2 * n, len(VALUE_NAMES)), np.nan),
        earth_in=np.arange(2 * n) < n,
        row_id=ids,
        origin=np.full(2 * n, -1),
        true_tai_ns=tai,
    )
    log.touch(fault, "inserted", ids)
    joined = rows.join(new)
    return joined.take(np.argsort(joined.tai_ns, kind="stable"))


def moon_crossings(
    truth: Truth, trajectory: Trajectory, start_s: float, stop_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """The times in ``[start_s, stop_s]`` at which the horizon sensor's line of sight enters
    and leaves the Moon's disc, seen from the spacecraft, while the Moon stands clear of the
    (CO2-inflated) Earth. Each entry is followed by its exit; a pass cut by the span's ends is
    left out."""
    sensor = truth.horizon_sensor
    table = trajectory.table
    los_body = _core.quat_rotate(conjugate(sensor.q_sensor_body), np.array([0.0, 0.0, 1.0]))
    cone = np.arccos(np.clip(los_body[2], -1.0, 1.0))

    moon_at = moon_track(trajectory.epoch, start_s, stop_s)

    def moon_from_spacecraft(t):
        r, _ = table.position_velocity(t)
        m = moon_at(t) - r
        distance = np.linalg.norm(m, axis=1)
        return m / distance[:, None], np.arcsin(MOON_RADIUS_KM / distance)

    # Screen: the line of sight lies on a cone about body +z; the Moon can be on it only
    # where its angle from body +z is within its radius of the cone's, with a margin for body
    # +z's own motion (the rate across the spin axis) between two screen samples.
    t = np.arange(start_s, stop_s, MOON_SCREEN_STEP_S)
    t = np.append(t, stop_s) if len(t) == 0 or t[-1] < stop_s else t
    z = _core.quat_rotate(conjugate(trajectory.q_body_gcrs_at(t)), np.array([0.0, 0.0, 1.0]))
    m, radius = moon_from_spacecraft(t)
    off_cone = np.abs(_angle(z, m) - cone)
    rates = trajectory.omega_body_rad_s
    drift = np.max(np.hypot(rates[:, 0], rates[:, 1])) * MOON_SCREEN_STEP_S
    near = off_cone < radius + 2.0 * drift
    if not near.any():
        return np.zeros(0), np.zeros(0)
    step = np.min(radius) / MOON_SAMPLES_PER_RADIUS / np.max(np.linalg.norm(rates, axis=1))

    def h_at(t):
        """Angle of the line of sight from the Moon's centre, less the Moon's radius."""
        m, radius = moon_from_spacecraft(t)
        u = sensor.line_of_sight_gcrs(trajectory.q_body_gcrs_at(t))
        return _angle(u, m) - radius

    entries, exits = [], []
    for first, last in _runs(near):
        a = max(start_s, t[first] - MOON_SCREEN_STEP_S)
        b = min(stop_s, t[last] + MOON_SCREEN_STEP_S)
        fine = np.append(np.arange(a, b, step), b)
        crossing, entering = find_crossings(fine, h_at(fine), h_at)
        # A pass: an entry followed by an exit (one begun before the window is cut off).
        pair = entering[:-1] & ~entering[1:]
        entries.append(crossing[:-1][pair])
        exits.append(crossing[1:][pair])
    t_in, t_out = np.concatenate(entries), np.concatenate(exits)
    # The Moon hidden behind the Earth: the direction to it meets the inflated ellipsoid.
    middle = 0.5 * (t_in + t_out)
    if len(middle):
        m, _ = moon_from_spacecraft(middle)
        r, _ = table.position_velocity(middle)
        to_itrs = table.gcrs_to_itrs_at(middle)
        r_itrs = np.einsum("nij,nj->ni", to_itrs, r)
        m_itrs = np.einsum("nij,nj->ni", to_itrs, m)
        height = sensor.co2_height_km_at(r_itrs, m_itrs)
        clear = horizon_crossing_function(r_itrs, m_itrs, height, sensor.polar_radius_km) > 0
        t_in, t_out = t_in[clear], t_out[clear]
    return t_in, t_out


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle between unit vectors, accurate near zero."""
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, axis=-1))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return list(zip(edges[::2], edges[1::2] - 1, strict=True))


# --------------------------------------------------------------------------------------------
# Removals


def _missed_crossing(context, fault, rng, rows, log):
    return _remove(rows, log, fault, np.isin(rows.row_id, context.struck(fault, "horizon", rng)))


def _lost_frames(context, fault, rng, rows, log):
    return _remove(rows, log, fault, np.isin(rows.row_id, context.struck(fault, None, rng, True)))


def _sun_dropout(context, fault, rng, rows, log):
    gone = _in_span(context, rows, fault) & (rows.kind == _KIND["sun"])
    return _remove(rows, log, fault, gone, span=True)


def _gap(context, fault, rng, rows, log):
    return _remove(rows, log, fault, _in_span(context, rows, fault), span=True)


def _remove(rows: _Rows, log: _Log, fault: Fault, gone: np.ndarray, span: bool = False) -> _Rows:
    if span:
        log.remove_span(fault, rows.take(gone))
    else:
        log.remove(fault, rows.take(gone))
    return rows.take(~gone)


# --------------------------------------------------------------------------------------------
# The table's own faults


def _time_jump(context, fault, rng, rows, log):
    moved = _in_span(context, rows, fault)
    tai = rows.tai_ns.copy()
    tai[moved] += round(fault.size["offset_s"] * 1e9)
    log.touch(fault, "retimed", rows.row_id[moved])
    return replace(rows, tai_ns=tai)


def _repeated_frames(context, fault, rng, rows, log):
    """Each struck frame's rows again, right after the frame's last row."""
    struck = context.struck(fault, None, rng, frames=True)
    where = np.flatnonzero(np.isin(rows.origin, struck) & (rows.origin == rows.row_id))
    if not len(where):
        return rows
    tags = context.base.tai_ns[rows.origin[where]]
    _, frame = np.unique(tags, return_inverse=True)
    last = np.zeros(frame.max() + 1, dtype=int)
    np.maximum.at(last, frame, where)
    copies = rows.take(where)
    copies.row_id = context.new_ids(len(where))
    log.touch(fault, "repeated", copies.row_id)
    # Sort keys: a row at its place, each copy just after its frame's last row.
    place = np.concatenate([np.arange(len(rows)), last[frame]])
    after = np.concatenate([np.zeros(len(rows)), 1.0 + np.arange(len(where))])
    joined = rows.join(copies)
    return joined.take(np.lexsort((after, place)))


_ACTIONS = {
    "mag_spike": _mag_spike,
    "mag_stuck_axis": _mag_stuck_axis,
    "mag_saturation": _mag_saturation,
    "mag_coil_offset": _mag_coil_offset,
    "sun_glint": _sun_glint,
    "moon_in_horizon": _moon_in_horizon,
    "spurious_horizon": _spurious_horizon,
    "missed_crossing": _missed_crossing,
    "sun_dropout": _sun_dropout,
    "lost_frames": _lost_frames,
    "gap": _gap,
    "time_jump": _time_jump,
    "repeated_frames": _repeated_frames,
}


# --------------------------------------------------------------------------------------------
# The truth list


def _truth_list(log: _Log, rows: _Rows, base: _Rows, epoch: Time) -> dict[str, np.ndarray]:
    """One line per row a fault touched that the telemetry holds, per row it removed, and
    per kind of row a span removal took; by fault, then by time."""
    blocks = [_lines(None, "", base.take(slice(0, 0)), base)]
    for fault, action, ids in log.touched:
        present = rows.take(np.flatnonzero(np.isin(rows.row_id, ids)))
        blocks.append(_lines(fault, action, present, base))
    for fault, removed in log.removed:
        blocks.append(_lines(fault, "removed", removed, base))
    for fault, kind, count in log.spans:
        blocks.append(_span_line(fault, kind, count, epoch))
    merged = {name: np.concatenate([b[name] for b in blocks]) for name in blocks[0]}
    order = np.lexsort((merged.pop("_tai"), merged["fault_index"]))
    return {name: merged[name][order] for name in FAULT_COLUMNS}


def _span_line(fault: Fault, kind: str, count: int, epoch: Time) -> dict:
    start, stop = (epoch + np.array([fault.start_s, fault.stop_s])).tai_ns
    line = {name: np.full(1, np.nan) for name in FAULT_COLUMNS}
    line.update(
        {name: np.full(1, None, dtype=object) for name in ("horizon_edge", *TRUE_COLUMNS[:1])}
    )
    line.update(
        fault_index=np.array([fault.index]),
        fault=np.array([fault.kind], dtype=object),
        action=np.array(["removed_span"], dtype=object),
        kind=np.array([kind], dtype=object),
        time_utc=_utc(np.array([start])).astype(object),
        stop_utc=_utc(np.array([stop])).astype(object),
        rows=np.array([count]),
        _tai=np.array([start]),
    )
    return line


def _lines(fault: Fault | None, action: str, rows: _Rows, base: _Rows) -> dict:
    n = len(rows)
    columns = rows.columns()
    true = rows.origin >= 0
    true_rows = base.take(rows.origin[true])
    lines = {
        "fault_index": np.full(n, -1 if fault is None else fault.index),
        "fault": np.full(n, "" if fault is None else fault.kind, dtype=object),
        "action": np.full(n, action, dtype=object),
        "kind": columns["kind"],
        "time_utc": columns["time_utc"].astype(object),
        "stop_utc": np.full(n, None, dtype=object),
        "rows": np.ones(n, dtype=np.int64),
        **{name: columns[name] for name in SPINNER_COLUMNS},
        "true_time_utc": _utc(rows.true_tai_ns).astype(object),
        "_tai": rows.tai_ns,
    }
    for name in TRUE_COLUMNS[1:]:
        value = np.full(n, np.nan)
        value[true] = true_rows.values[:, VALUE_NAMES.index(name.removeprefix("true_"))]
        lines[name] = value
    return lines


def _write_truth_list(path: Path, lines: dict[str, np.ndarray]) -> None:
    arrays = {}
    for name in FAULT_COLUMNS:
        values = lines[name]
        if values.dtype == object:
            arrays[name] = pa.array(list(values), type=pa.string())
        elif values.dtype.kind == "f":
            arrays[name] = pa.array(values, mask=np.isnan(values), type=pa.float64())
        else:
            arrays[name] = pa.array(values, type=pa.int64())
    with atomic_path(path) as temporary:
        pa_csv.write_csv(pa.table(arrays), temporary, csv_write_options())
