"""The archive's telemetry rows: the reader's clean rows (raw magnetometer readings), kept per
satellite and UTC day in Parquet, merged without duplicates, cut into arcs.

A row is identified by its time (TAI nanoseconds) and kind; two rows with the same identity
are one measurement: the second is dropped and counted, as a duplicate when its values are
the same and as a conflict when they differ (the archive's row is kept, as the telemetry
reader keeps the first of two rows at one time).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pa_parquet

from attrecon.errors import ArchiveError
from attrecon.telemetry import KINDS, SPINNER_KINDS, Telemetry
from attrecon.times import Time

from .storage import sha256_bytes

VALUE_NAMES = (
    "sun_alpha_deg",
    "sun_beta_deg",
    "mag_x_nT",
    "mag_y_nT",
    "mag_z_nT",
    "coil_x_A_m2",
    "coil_y_A_m2",
    "coil_z_A_m2",
)
#: ``horizon_in``: 1 for an Earth-in crossing, 0 for Earth-out, -1 for rows of other kinds.
COLUMN_NAMES = ("tai_ns", "kind", *VALUE_NAMES, "horizon_in")
NS_PER_S = 10**9
#: One bit pattern for "no value", so that equal rows hash equal.
_NAN = np.float64(np.nan)


@dataclass
class Rows:
    """Rows in (time, kind) order, as columns."""

    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.columns["tai_ns"])

    @property
    def tai_ns(self) -> np.ndarray:
        return self.columns["tai_ns"]

    def take(self, index) -> Rows:
        return Rows({name: values[index] for name, values in self.columns.items()})

    def sha256(self) -> str:
        """A hash of the rows' content (times, kinds, every value)."""
        parts = []
        for name in COLUMN_NAMES:
            values = np.ascontiguousarray(self.columns[name])
            if values.dtype.kind == "f":
                values = np.where(np.isnan(values), _NAN, values)
            parts.append(values.tobytes())
        return sha256_bytes(b"".join(parts) + str(len(self)).encode())

    @classmethod
    def empty(cls) -> Rows:
        columns = {name: np.zeros(0) for name in VALUE_NAMES}
        columns["tai_ns"] = np.zeros(0, np.int64)
        columns["kind"] = np.zeros(0, np.int8)
        columns["horizon_in"] = np.zeros(0, np.int8)
        return cls(columns)

    @classmethod
    def concatenate(cls, parts: Iterable[Rows]) -> Rows:
        parts = list(parts)
        if not parts:
            return cls.empty()
        return cls({n: np.concatenate([p.columns[n] for p in parts]) for n in COLUMN_NAMES})


def _sorted(rows: Rows) -> Rows:
    return rows.take(np.lexsort((rows.columns["kind"], rows.tai_ns)))


def rows_of(telemetry: Telemetry) -> Rows:
    """The reader's clean rows as archive rows (time, kind order). Sightings, gyro rates and
    photodiode currents are not among them: the archive's day files carry the spinner's four
    sensor kinds only (docs/archive.md)."""
    blocks = []
    for code, kind in enumerate(SPINNER_KINDS):
        time = getattr(telemetry, f"{kind}_time")
        n = len(np.atleast_1d(time.tai_ns))
        block = {name: np.full(n, np.nan) for name in VALUE_NAMES}
        block["tai_ns"] = np.atleast_1d(time.tai_ns).astype(np.int64)
        block["kind"] = np.full(n, code, np.int8)
        block["horizon_in"] = np.full(n, -1, np.int8)
        if kind == "sun":
            block["sun_alpha_deg"] = np.asarray(telemetry.sun_alpha_deg, float)
            block["sun_beta_deg"] = np.asarray(telemetry.sun_beta_deg, float)
        elif kind == "mag":
            for i, a in enumerate("xyz"):
                block[f"mag_{a}_nT"] = np.asarray(telemetry.mag_sensor_nT[:, i], float)
        elif kind == "horizon":
            block["horizon_in"] = np.asarray(telemetry.horizon_earth_in).astype(np.int8)
        else:
            for i, a in enumerate("xyz"):
                block[f"coil_{a}_A_m2"] = np.asarray(telemetry.coil_dipole_body_A_m2[:, i], float)
        blocks.append(Rows(block))
    return _sorted(Rows.concatenate(blocks))


@dataclass(frozen=True)
class Merge:
    rows: Rows
    added: int
    duplicates: int
    conflicts: int


def merge(existing: Rows, new: Rows) -> Merge:
    """``new`` merged into ``existing``: a row of ``new`` with the identity (time, kind) of a
    row already there is dropped, counted as a duplicate (same values) or a conflict."""
    both = Rows.concatenate([existing, new])
    origin = np.concatenate([np.zeros(len(existing), np.int8), np.ones(len(new), np.int8)])
    order = np.lexsort((origin, both.columns["kind"], both.tai_ns))
    both = both.take(order)
    same = np.zeros(len(both), dtype=bool)
    if len(both) > 1:
        same[1:] = (np.diff(both.tai_ns) == 0) & (np.diff(both.columns["kind"]) == 0)
    dropped = np.flatnonzero(same)
    kept_of = dropped - 1
    equal = np.ones(len(dropped), dtype=bool)
    for name in (*VALUE_NAMES, "horizon_in"):
        a, b = both.columns[name][dropped], both.columns[name][kept_of]
        if a.dtype.kind == "f":
            equal &= (a == b) | (np.isnan(a) & np.isnan(b))
        else:
            equal &= a == b
    merged = both.take(~same)
    return Merge(
        merged,
        added=len(merged) - len(existing),
        duplicates=int(equal.sum()),
        conflicts=int((~equal).sum()),
    )


# --------------------------------------------------------------------------------------------
# UTC days and arcs


def day_labels(tai_ns: np.ndarray) -> np.ndarray:
    """Each time's UTC day, ``YYYY-MM-DD`` as bytes."""
    return Time(np.asarray(tai_ns, np.int64)).utc_iso_bytes(0).astype("S10")


def day_bounds(day: str) -> tuple[int, int]:
    """The TAI nanoseconds of a UTC day's start and of the next day's (a leap second's day is
    a second longer)."""
    start = np.datetime64(day, "D")
    first = Time.from_utc(f"{start}T00:00:00Z")
    stop = Time.from_utc(f"{start + np.timedelta64(1, 'D')}T00:00:00Z")
    return int(first.tai_ns), int(stop.tai_ns)


def compact_utc(tai_ns: int) -> str:
    """``19930715T000000Z``: a time as a folder name."""
    return Time(int(tai_ns)).utc_iso(0).replace("-", "").replace(":", "")


@dataclass(frozen=True)
class ArcDefinition:
    arc_id: str
    day: str
    first_tai_ns: int
    last_tai_ns: int
    rows: int
    rows_sha256: str


def arcs_of_day(day: str, rows: Rows, arc_hours: int, split_gap_s: float | None):
    """The arcs of one day's rows: the day cut into cells of ``arc_hours`` from midnight, each
    cell's rows cut again where they have a gap longer than ``split_gap_s``. An arc is named by
    its cell's start, or with splitting by its first row's second."""
    start, stop = day_bounds(day)
    cell_ns = arc_hours * 3600 * NS_PER_S
    edges = [start + k * cell_ns for k in range(24 // arc_hours)] + [stop]
    arcs = []
    t = rows.tai_ns
    for lo, hi in itertools.pairwise(edges):
        index = np.flatnonzero((t >= lo) & (t < hi))
        if index.size == 0:
            continue
        pieces = [index]
        if split_gap_s is not None:
            breaks = np.flatnonzero(np.diff(t[index]) > split_gap_s * NS_PER_S) + 1
            pieces = np.split(index, breaks)
        for piece in pieces:
            part = rows.take(piece)
            first, last = int(part.tai_ns[0]), int(part.tai_ns[-1])
            arcs.append(
                ArcDefinition(
                    compact_utc(lo if split_gap_s is None else first - first % NS_PER_S),
                    day,
                    first,
                    last,
                    len(part),
                    part.sha256(),
                )
            )
    return arcs


# --------------------------------------------------------------------------------------------
# Files


def _table(rows: Rows) -> pa.Table:
    return pa.table({name: rows.columns[name] for name in COLUMN_NAMES})


def write_rows(target: Path, rows: Rows) -> None:
    """The rows as Parquet into ``target`` (a temporary file of :func:`durable_write`)."""
    pa_parquet.write_table(_table(rows), target)


def read_rows(path: Path) -> Rows:
    try:
        table = pa_parquet.read_table(path)
        columns = {name: table.column(name).to_numpy() for name in COLUMN_NAMES}
    except (pa.ArrowException, OSError, KeyError) as exc:
        raise ArchiveError(
            f"the archive's telemetry file {path} is damaged or missing ({exc}); restore the "
            "archive folder from a backup"
        ) from exc
    return Rows(columns)


def telemetry_table(rows: Rows) -> pa.Table:
    """The rows in the telemetry format of docs/telemetry.md (times to the nanosecond), the
    file ``reconstitute`` reads for an arc."""
    kinds = np.array(KINDS, dtype=object)[rows.columns["kind"]]
    edge = np.array(["out", "in", None], dtype=object)[rows.columns["horizon_in"]]
    arrays = {
        "time_utc": pa.array(Time(rows.tai_ns).utc_iso(9).tolist(), pa.string()),
        "kind": pa.array(kinds.tolist(), pa.string()),
    }
    for name in VALUE_NAMES[:5]:
        arrays[name] = pa.array(rows.columns[name], mask=np.isnan(rows.columns[name]))
    arrays["horizon_edge"] = pa.array(edge.tolist(), pa.string())
    for name in VALUE_NAMES[5:]:
        arrays[name] = pa.array(rows.columns[name], mask=np.isnan(rows.columns[name]))
    return pa.table(arrays)
