"""The telemetry format that reconstitution reads (docs/telemetry.md).

One time-ordered table, one row per sensor sample or event, a ``kind`` column saying which,
and value columns whose names carry their units:

=================  ===========================================================================
``time_utc``       ISO 8601 UTC with ``Z`` (microseconds or finer)
``kind``           ``sun``, ``mag``, ``horizon``, ``coil``, ``sighting``, ``gyro`` or ``css``
``sun_alpha_deg``  fine sun sensor angle ``atan2(s_x, s_z)`` in the sensor frame
``sun_beta_deg``   fine sun sensor angle ``atan2(s_y, s_z)``
``mag_x_nT`` ...   magnetometer reading, sensor axes
``horizon_edge``   ``in`` (Earth-in) or ``out`` (Earth-out) for a horizon crossing event
``coil_x_A_m2``..  commanded coil dipole in body axes, in force from this time on
``frame``          a sighting's frame: the name of a ``[sighting_frames.NAME]`` table
``ref_ra_deg``     the sighted source's ICRS right ascension and declination
``ref_dec_deg``
``sight_alpha_deg`` the source's angles in the frame, the sun sensor's convention (boresight
``sight_beta_deg``  the frame's +z)
``gyro_x_rad_s``.. gyro rates in the gyro's own axes
``css_diode``      the coarse sun sensor's photodiode (1 .. N, the spacecraft file's order)
``css_current_mA`` that photodiode's current
=================  ===========================================================================

The five sighting columns, the gyro's three and the photodiodes' two are there when the file
has rows of their kind, each group after the eleven of the spinner's sensors in the order
above (a file without such rows may leave them out).

Cells that do not apply to a row's kind are empty (CSV) or null (Parquet). The reader never
stops at a bad row: it drops it and counts it under a reason, so that a run can report what it
did not use; it fails only when nothing usable remains. The magnetometer's readings are raw:
the reader checks them against the spacecraft file's plausible range and then applies its
calibration, when it has one (``[magnetometer.calibration]``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pa_compute
import pyarrow.csv as pa_csv
import pyarrow.parquet as pa_parquet

from attrecon.calibration.magnetometer import DEFAULT_RAW_FIELD_RANGE_NT, MagnetometerCalibration
from attrecon.errors import TelemetryError
from attrecon.io import atomic_path, csv_write_options
from attrecon.times import Time, parse_utc_lenient, tai_ns_of_plain_utc

KINDS = ("sun", "mag", "horizon", "coil", "sighting", "gyro", "css")
#: The kinds of the spinner's sensors (fine sun sensor, magnetometer, horizon crossing
#: indicator, coils): the archive and the fault injection handle these.
SPINNER_KINDS = KINDS[:4]
VALUE_COLUMNS = {
    "sun": ("sun_alpha_deg", "sun_beta_deg"),
    "mag": ("mag_x_nT", "mag_y_nT", "mag_z_nT"),
    "coil": ("coil_x_A_m2", "coil_y_A_m2", "coil_z_A_m2"),
    "sighting": ("ref_ra_deg", "ref_dec_deg", "sight_alpha_deg", "sight_beta_deg"),
    "gyro": ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s"),
    "css": ("css_diode", "css_current_mA"),
}
#: The columns of a file of the spinner's sensors alone.
COLUMNS = (
    "time_utc",
    "kind",
    *VALUE_COLUMNS["sun"],
    *VALUE_COLUMNS["mag"],
    "horizon_edge",
    *VALUE_COLUMNS["coil"],
)
SIGHTING_COLUMNS = ("frame", *VALUE_COLUMNS["sighting"])
#: The column groups of the other kinds: each written after COLUMNS, in KINDS order, only when
#: the file has rows of its kind.
OPTIONAL_GROUPS = {
    "sighting": SIGHTING_COLUMNS,
    "gyro": VALUE_COLUMNS["gyro"],
    "css": VALUE_COLUMNS["css"],
}
OPTIONAL_COLUMNS = tuple(name for names in OPTIONAL_GROUPS.values() for name in names)
#: Every column the format knows, in the order they are written.
ALL_COLUMNS = (*COLUMNS, *OPTIONAL_COLUMNS)
#: The text columns.
TEXT_COLUMNS = ("time_utc", "kind", "horizon_edge", "frame")
#: Plausibility bounds: a reading outside them is corrupt, not a measurement. The raw
#: field's range is the spacecraft file's (``magnetometer.raw_field_range_nT``).
MAX_SUN_ANGLE_DEG = 90.0
MAX_COIL_DIPOLE_A_M2 = 1.0e3
#: A MEMS gyro's range is a few thousand deg/s: beyond 50 rad/s (2900 deg/s) a reading is
#: corrupt.
MAX_GYRO_RATE_RAD_S = 50.0
#: Photodiode numbers run 1 .. this; a current beyond ``MAX_CSS_CURRENT_MA`` in magnitude is
#: corrupt.
MAX_CSS_DIODE = 64
MAX_CSS_CURRENT_MA = 1.0e5


def _empty_time() -> Time:
    return Time(np.zeros(0, dtype=np.int64))


@dataclass
class Telemetry:
    """Clean, time-ordered measurements by sensor."""

    sun_time: Time
    sun_alpha_deg: np.ndarray
    sun_beta_deg: np.ndarray
    mag_time: Time
    mag_sensor_nT: np.ndarray
    horizon_time: Time
    horizon_earth_in: np.ndarray
    """True for an Earth-in crossing, False for Earth-out."""
    coil_time: Time
    coil_dipole_body_A_m2: np.ndarray
    rejected: Counter = field(default_factory=Counter)
    """Rows dropped, by reason."""
    reordered_rows: int = 0
    sighting_time: Time = field(default_factory=_empty_time)
    sighting_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=object))
    """The frame's name per sighting."""
    sighting_ref_ra_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sighting_ref_dec_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sighting_alpha_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sighting_beta_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gyro_time: Time = field(default_factory=_empty_time)
    gyro_rad_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """Gyro rates in the gyro's own axes."""
    css_time: Time = field(default_factory=_empty_time)
    css_diode: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """The photodiode of each reading, 1 .. N."""
    css_current_mA: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def empty(cls) -> Telemetry:
        none = Time(np.zeros(0, dtype=np.int64))
        return cls(
            none,
            np.zeros(0),
            np.zeros(0),
            none,
            np.zeros((0, 3)),
            none,
            np.zeros(0, dtype=bool),
            none,
            np.zeros((0, 3)),
        )

    def counts(self) -> dict[str, int]:
        """Rows by kind: the spinner's four always, the others' when there are any."""
        counts = {
            "sun": len(self.sun_time),
            "mag": len(self.mag_time),
            "horizon": len(self.horizon_time),
            "coil": len(self.coil_time),
        }
        for kind in OPTIONAL_GROUPS:
            if len(getattr(self, f"{kind}_time")):
                counts[kind] = len(getattr(self, f"{kind}_time"))
        return counts

    def span(self) -> tuple[Time, Time]:
        """First and last measurement time over all sensors."""
        times = (
            self.sun_time,
            self.mag_time,
            self.horizon_time,
            self.coil_time,
            self.sighting_time,
            self.gyro_time,
            self.css_time,
        )
        stamps = np.concatenate([t.tai_ns for t in times])
        if stamps.size == 0:
            raise TelemetryError("the telemetry holds no usable measurement")
        return Time(stamps.min()), Time(stamps.max())


# --------------------------------------------------------------------------------------------
# Writing


def telemetry_rows(telemetry: Telemetry) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The rows of all sensors merged in time order (stable: at equal times, KINDS order):
    their TAI nanoseconds, and every column but ``time_utc`` (an optional group only when
    there are rows of its kind)."""
    present = [kind for kind in OPTIONAL_GROUPS if len(getattr(telemetry, f"{kind}_time"))]
    columns = (*COLUMNS, *(name for kind in present for name in OPTIONAL_GROUPS[kind]))
    sightings = np.column_stack(
        [
            telemetry.sighting_ref_ra_deg,
            telemetry.sighting_ref_dec_deg,
            telemetry.sighting_alpha_deg,
            telemetry.sighting_beta_deg,
        ]
    ).reshape(-1, 4)
    blocks = []
    for kind, time, values in (
        (
            "sun",
            telemetry.sun_time,
            np.column_stack([telemetry.sun_alpha_deg, telemetry.sun_beta_deg]),
        ),
        ("mag", telemetry.mag_time, telemetry.mag_sensor_nT),
        ("horizon", telemetry.horizon_time, None),
        ("coil", telemetry.coil_time, telemetry.coil_dipole_body_A_m2),
        ("sighting", telemetry.sighting_time, sightings),
        ("gyro", telemetry.gyro_time, telemetry.gyro_rad_s),
        (
            "css",
            telemetry.css_time,
            np.column_stack([telemetry.css_diode, telemetry.css_current_mA]).reshape(-1, 2),
        ),
    ):
        n = len(np.atleast_1d(time.tai_ns))
        block = {name: np.full(n, np.nan) for name in columns if name not in TEXT_COLUMNS}
        block["tai_ns"] = np.atleast_1d(time.tai_ns)
        block["kind"] = np.full(n, kind, dtype=object)
        block["horizon_edge"] = np.full(n, None, dtype=object)
        if "frame" in columns:
            block["frame"] = np.full(n, None, dtype=object)
        if kind == "sighting":
            if n:
                block["frame"][:] = telemetry.sighting_frame
                for i, name in enumerate(VALUE_COLUMNS[kind]):
                    block[name] = np.asarray(values[:, i], dtype=float)
        elif kind == "horizon":
            block["horizon_edge"][:] = np.where(telemetry.horizon_earth_in, "in", "out")
        else:
            for i, name in enumerate(VALUE_COLUMNS[kind]):
                block[name] = np.asarray(values[:, i], dtype=float)
        blocks.append(block)
    merged = {name: np.concatenate([b[name] for b in blocks]) for name in blocks[0]}
    order = np.argsort(merged.pop("tai_ns"), kind="stable")
    tai = np.concatenate([b["tai_ns"] for b in blocks])[order]
    return tai, {name: merged[name][order] for name in columns[1:]}


def telemetry_columns(telemetry: Telemetry) -> dict[str, np.ndarray]:
    """The rows of all sensors merged in time order, as they are written."""
    tai, columns = telemetry_rows(telemetry)
    return {"time_utc": Time(tai).utc_iso(6) if len(tai) else np.zeros(0, dtype=str), **columns}


def _arrow_table(columns: dict[str, np.ndarray]) -> pa.Table:
    arrays = {}
    kinds = set(np.asarray(columns["kind"], dtype=object).tolist())
    # The sightings' group when the rows carry it (as telemetry_rows gives it); the gyro's and
    # the photodiodes' only when some row is of their kind.
    absent = {name for kind in ("gyro", "css") if kind not in kinds for name in VALUE_COLUMNS[kind]}
    for name in ALL_COLUMNS:
        if name in absent or name not in columns:
            continue
        values = columns[name]
        if name in TEXT_COLUMNS:
            arrays[name] = pa.array(list(values), type=pa.string())
        else:
            arrays[name] = pa.array(values, mask=np.isnan(values), type=pa.float64())
    return pa.table(arrays)


def write_telemetry(path: str | Path, telemetry: Telemetry) -> None:
    """Write as CSV (``.csv``) or Parquet (``.parquet``), chosen by the file's suffix."""
    write_telemetry_columns(path, telemetry_columns(telemetry))


def write_telemetry_columns(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Write the rows of :func:`telemetry_columns` (or rows made from them), in their order."""
    path = Path(path)
    table = _arrow_table(columns)
    with atomic_path(path) as temporary:
        if path.suffix == ".parquet":
            pa_parquet.write_table(table, temporary)
        elif path.suffix == ".csv":
            pa_csv.write_csv(table, temporary, csv_write_options())
        else:
            raise TelemetryError(f"{path}: telemetry files end in .csv or .parquet")


# --------------------------------------------------------------------------------------------
# Reading


#: Arrow parses a CSV file's blocks on parallel threads: 1 MB blocks let both cores share a
#: day's 12 MB, where one 16 MB block took one core three times as long.
TELEMETRY_CSV_BLOCK_BYTES = 1 << 20


def _utf8_lines(data: bytes, rejected: Counter) -> bytes:
    """The file's bytes without the lines that are not UTF-8 text (each dropped and counted):
    the reader takes text columns as UTF-8, and one corrupt byte would refuse the file."""
    try:
        data.decode("utf-8")
        return data
    except UnicodeDecodeError:
        pass
    kept = []
    for line in data.split(b"\n"):
        try:
            line.decode("utf-8")
            kept.append(line)
        except UnicodeDecodeError:
            rejected["unreadable row (not UTF-8 text)"] += 1
    return b"\n".join(kept)


def _read_table(path: Path, rejected: Counter) -> pa.Table:
    if not path.is_file():
        raise TelemetryError(f"the telemetry file {path} does not exist")
    if path.suffix == ".parquet":
        try:
            table = pa_parquet.read_table(path)
            # The reader trusts the file's bytes: a column name or a text cell that is not
            # UTF-8 (a corrupt page) surfaces here, not later as a decoding failure.
            table.validate(full=True)
        except (pa.ArrowException, OSError, UnicodeDecodeError) as exc:
            raise TelemetryError(f"{path} is not a readable Parquet file: {exc}") from exc
        return table

    data = _utf8_lines(path.read_bytes(), rejected)

    def read(numbers: pa.DataType) -> tuple[pa.Table, Counter]:
        skipped: Counter = Counter()

        def skip(row) -> str:
            skipped["unreadable row (wrong number of fields)"] += 1
            return "skip"

        types = {name: pa.string() for name in ALL_COLUMNS}
        types.update({name: numbers for names in VALUE_COLUMNS.values() for name in names})
        table = pa_csv.read_csv(
            pa.BufferReader(data),
            read_options=pa_csv.ReadOptions(block_size=TELEMETRY_CSV_BLOCK_BYTES),
            parse_options=pa_csv.ParseOptions(invalid_row_handler=skip),
            convert_options=pa_csv.ConvertOptions(column_types=types, strings_can_be_null=True),
        )
        return table, skipped

    try:
        # The reader parses the numbers itself, twice as fast as text then a cast; one cell
        # that is not a number fails that, and then the value columns are read as text and
        # converted cell by cell (_fast_numbers).
        try:
            table, skipped = read(pa.float64())
        except pa.ArrowInvalid:
            table, skipped = read(pa.string())
    except pa.ArrowInvalid as exc:
        raise TelemetryError(f"{path} is not a readable telemetry CSV file: {exc}") from exc
    rejected.update(skipped)
    return table


def _numbers(table: pa.Table, name: str) -> np.ndarray:
    """A column as float64, NaN where the cell is empty or not a number."""
    column = table.column(name)
    if pa.types.is_floating(column.type) or pa.types.is_integer(column.type):
        return column.to_numpy(zero_copy_only=False).astype(float)
    text = np.array(column.to_pylist(), dtype=object)
    out = np.full(len(text), np.nan)
    for i, cell in enumerate(text):
        if cell is None or cell == "":
            continue
        try:
            out[i] = float(cell)
        except ValueError:
            out[i] = np.nan
    return out


def _fast_numbers(table: pa.Table, name: str) -> np.ndarray:
    column = table.column(name)
    if pa.types.is_string(column.type):
        try:
            return pa_compute.cast(column, pa.float64()).to_numpy(zero_copy_only=False)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            return _numbers(table, name)
    return _numbers(table, name)


#: The stamps Arrow's own parser reads exactly as the format means them: every other form
#: (a leap second, a space for the T, no Z, garbage) goes through the careful parser.
PLAIN_UTC_PATTERN = r"^\d{4}-\d\d-\d\dT\d\d:\d\d:[0-5]\d(\.\d{1,9})?Z$"


def _time_column(column: pa.ChunkedArray) -> tuple[np.ndarray, np.ndarray]:
    """TAI nanoseconds of the ``time_utc`` cells and the mask of those that could be read.
    Arrow parses the plain stamps (about five times faster than Python objects through
    numpy: 0.02 against 0.11 s for a day)."""
    if pa.types.is_timestamp(column.type):
        return _timestamp_column(column)
    if not pa.types.is_string(column.type):
        return parse_utc_lenient(np.array(column.to_pylist(), dtype=object))
    plain = pa_compute.match_substring_regex(column, PLAIN_UTC_PATTERN).fill_null(False)
    plain = plain.to_numpy(zero_copy_only=False)
    try:
        utc = pa_compute.cast(column.filter(plain), pa.timestamp("ns", "UTC"))
    except pa.ArrowInvalid:
        # A date that does not exist (February 30) among them: each stamp the careful way.
        return parse_utc_lenient(np.array(column.to_pylist(), dtype=object))
    tai_ns = np.zeros(len(column), dtype=np.int64)
    ok = np.zeros(len(column), dtype=bool)
    tai_ns[plain], ok[plain] = tai_ns_of_plain_utc(utc.to_numpy())
    if not plain.all():
        other = np.array(column.filter(~plain).to_pylist(), dtype=object)
        tai_ns[~plain], ok[~plain] = parse_utc_lenient(other)
    return tai_ns, ok


_NS_PER_UNIT = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}


def _timestamp_column(column: pa.ChunkedArray) -> tuple[np.ndarray, np.ndarray]:
    """A Parquet timestamp column: with a zone its cells are instants (stored in UTC
    whatever the zone); without one, UTC clock readings, as the text form's stamps are.
    Neither holds a leap second. Read as the stored integers in the column's unit, at full
    precision, not as Python datetimes (numpy warns about their zones)."""
    per_ns = _NS_PER_UNIT[column.type.unit]
    valid = pa_compute.is_valid(column).to_numpy(zero_copy_only=False)
    counts = pa_compute.cast(column, pa.int64()).fill_null(0).to_numpy(zero_copy_only=False)
    # A cell beyond datetime64[ns]'s span (years 1678 to 2262) is unreadable here.
    inside = valid & (np.abs(counts) < (2**63 - 1) // per_ns)
    labels = np.where(inside, counts * per_ns, np.iinfo(np.int64).min).view("datetime64[ns]")
    return tai_ns_of_plain_utc(labels)


#: A row with no other row this close on either side is taken for a corrupt time stamp: the
#: sensors sample every second, and one stray stamp would stretch the arc over the gap.
ISOLATED_ROW_S = 3600.0


def _isolated(tai_ns: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """The usable rows whose time has no other row's time within ``ISOLATED_ROW_S``."""
    times = np.unique(tai_ns[usable])
    if times.size < 2:
        return np.zeros(len(tai_ns), dtype=bool)
    gap = np.diff(times)
    before = np.concatenate(([np.iinfo(np.int64).max], gap))
    after = np.concatenate((gap, [np.iinfo(np.int64).max]))
    alone = times[np.minimum(before, after) > round(ISOLATED_ROW_S * 1e9)]
    return usable & np.isin(tai_ns, alone)


def _before_utc(column: pa.ChunkedArray, unread: np.ndarray) -> np.ndarray:
    """Among the ``unread`` stamps, those that start with a year before 1972: readable, but
    before the span the time scale covers (a different reason to report)."""
    early = np.zeros(len(unread), dtype=bool)
    if not unread.any():
        return early
    stamps = column.filter(pa.array(unread)).cast(pa.string()).to_pylist()
    years = [int(s[:4]) if s and s[:4].isdigit() and s[4:5] == "-" else 9999 for s in stamps]
    early[np.flatnonzero(unread)] = np.array(years) < 1972
    return early


def _codes(column: pa.ChunkedArray, values: tuple[str, ...]) -> np.ndarray:
    """Each cell's index in ``values``, -1 where it is none of them (or empty)."""
    index = pa_compute.index_in(column.cast(pa.string()), value_set=pa.array(values))
    return index.fill_null(-1).to_numpy(zero_copy_only=False)


def read_telemetry(
    path: str | Path,
    raw_field_range_nT: tuple[float, float] = DEFAULT_RAW_FIELD_RANGE_NT,
    mag_calibration: MagnetometerCalibration | None = None,
    sighting_fields_of_view_deg: dict[str, float] | None = None,
) -> Telemetry:
    """Read a telemetry file; bad rows are dropped and counted in ``Telemetry.rejected``.
    A magnetometer reading is kept when its components lie below the range's top and its
    |B| in ``[low, high)``; ``mag_calibration`` is then applied to the kept readings. A
    sighting is kept when its frame is one of ``sighting_fields_of_view_deg`` (the spacecraft
    file's frames by name, each with its field of view's half-width) and its angles lie
    inside that field of view; without the frames (None) every sighting is dropped and
    counted."""
    path = Path(path)
    rejected: Counter = Counter()
    table = _read_table(path, rejected)
    named = Counter(table.column_names)
    twice = [name for name in ALL_COLUMNS if named[name] > 1]
    if twice:
        raise TelemetryError(
            f"{path} has {named[twice[0]]} columns named {twice[0]}; each telemetry column "
            f"appears once ({', '.join(ALL_COLUMNS)})"
        )
    missing = [name for name in ("time_utc", "kind") if name not in table.column_names]
    if missing:
        raise TelemetryError(
            f"{path} has no {missing[0]} column; the telemetry columns are {', '.join(ALL_COLUMNS)}"
        )
    header = set(table.column_names)
    for name in ALL_COLUMNS:
        if name not in table.column_names:
            table = table.append_column(name, pa.nulls(table.num_rows, type=pa.string()))
    if table.num_rows == 0:
        raise TelemetryError(f"{path} holds no telemetry rows")

    tai_ns, time_ok = _time_column(table.column("time_utc"))
    kinds = _codes(table.column("kind"), KINDS)
    # Rows of a kind whose value columns the header lacks (a misspelt name): not a bad row
    # each, but a file that does not follow the format.
    needed = {
        **VALUE_COLUMNS,
        "horizon": ("horizon_edge",),
        "sighting": SIGHTING_COLUMNS,
    }
    for kind, names in needed.items():
        absent = [name for name in names if name not in header]
        if absent and np.any(kinds == KINDS.index(kind)):
            raise TelemetryError(
                f"{path} has {kind} rows but no {absent[0]} column (its header: "
                f"{', '.join(table.column_names[: len(header)])}); the telemetry columns are "
                f"{', '.join(ALL_COLUMNS)}"
            )
    known_kind = kinds >= 0
    early = _before_utc(table.column("time_utc"), ~time_ok)
    for reason, count in (
        ("unreadable time", int(np.sum(~time_ok & ~early))),
        ("time before 1972 (UTC with leap seconds begins then)", int(np.sum(early))),
        ("unknown kind", int(np.sum(time_ok & ~known_kind))),
    ):
        if count:
            rejected[reason] += count
    usable = time_ok & known_kind
    isolated = _isolated(tai_ns, usable)
    if isolated.any():
        rejected[f"isolated time (no other row within {ISOLATED_ROW_S / 3600:g} h)"] += int(
            isolated.sum()
        )
        usable &= ~isolated

    telemetry = Telemetry.empty()
    telemetry.rejected = rejected
    order_violations = int(np.sum(np.diff(tai_ns[usable]) < 0)) if usable.sum() > 1 else 0
    telemetry.reordered_rows = order_violations

    def select(kind: str, values: np.ndarray, valid: np.ndarray, reason: str | tuple):
        """The valid rows of ``kind``; the others counted under ``reason``, or under the first
        of ``reason``'s ``(passed, reason)`` pairs each fails."""
        rows = usable & (kinds == KINDS.index(kind))
        checks = ((valid, reason),) if isinstance(reason, str) else reason
        for passed, why in checks:
            bad = rows & ~passed
            if bad.any():
                rejected[f"{kind}: {why}"] += int(bad.sum())
            rows &= passed
        rows &= valid
        index = np.flatnonzero(rows)
        order = np.argsort(tai_ns[index], kind="stable")
        index = index[order]
        stamps = tai_ns[index]
        duplicate = np.zeros(len(index), dtype=bool)
        if len(index) > 1:
            duplicate[1:] = np.diff(stamps) == 0
        if duplicate.any():
            rejected[f"{kind}: duplicate time"] += int(duplicate.sum())
        index = index[~duplicate]
        return Time(tai_ns[index]), values[index]

    sun = np.column_stack([_fast_numbers(table, n) for n in VALUE_COLUMNS["sun"]])
    sun_ok = np.all(np.isfinite(sun), axis=1) & np.all(np.abs(sun) < MAX_SUN_ANGLE_DEG, axis=1)
    telemetry.sun_time, sun_values = select(
        "sun", sun, sun_ok, f"angle missing, not a number or beyond {MAX_SUN_ANGLE_DEG:g} deg"
    )
    telemetry.sun_alpha_deg, telemetry.sun_beta_deg = sun_values.T.copy()

    mag = np.column_stack([_fast_numbers(table, n) for n in VALUE_COLUMNS["mag"]])
    low_nT, high_nT = raw_field_range_nT
    # Each component first: a corrupt 1e200 would overflow the norm's squares.
    mag_ok = np.all(np.isfinite(mag) & (np.abs(mag) < high_nT), axis=1)
    norm = np.linalg.norm(mag[mag_ok], axis=1)
    mag_ok[mag_ok] = (norm >= low_nT) & (norm < high_nT)
    outside = f"beyond {high_nT:g} nT" if low_nT == 0.0 else f"outside {low_nT:g} .. {high_nT:g} nT"
    telemetry.mag_time, telemetry.mag_sensor_nT = select(
        "mag", mag, mag_ok, f"component missing, not a number or |B| {outside}"
    )
    if mag_calibration is not None:
        telemetry.mag_sensor_nT = mag_calibration.apply(telemetry.mag_sensor_nT)

    edges = _codes(table.column("horizon_edge"), ("in", "out"))
    telemetry.horizon_time, edge_values = select(
        "horizon", edges, edges >= 0, "horizon_edge is neither 'in' nor 'out'"
    )
    telemetry.horizon_earth_in = edge_values == 0

    coil = np.column_stack([_fast_numbers(table, n) for n in VALUE_COLUMNS["coil"]])
    coil_ok = np.all(np.isfinite(coil), axis=1) & np.all(
        np.abs(coil) <= MAX_COIL_DIPOLE_A_M2, axis=1
    )
    telemetry.coil_time, telemetry.coil_dipole_body_A_m2 = select(
        "coil", coil, coil_ok, "dipole missing, not a number or implausibly large"
    )
    if np.any(usable & (kinds == KINDS.index("sighting"))):
        _read_sightings(table, telemetry, select, sighting_fields_of_view_deg or {})

    gyro = np.column_stack([_fast_numbers(table, n) for n in VALUE_COLUMNS["gyro"]])
    gyro_ok = np.all(np.isfinite(gyro) & (np.abs(gyro) <= MAX_GYRO_RATE_RAD_S), axis=1)
    telemetry.gyro_time, telemetry.gyro_rad_s = select(
        "gyro", gyro, gyro_ok, f"rate missing, not a number or beyond {MAX_GYRO_RATE_RAD_S:g} rad/s"
    )

    diode = _fast_numbers(table, "css_diode")
    current = _fast_numbers(table, "css_current_mA")
    css_ok = (
        np.isfinite(diode)
        & (diode == np.round(diode))
        & (diode >= 1)
        & (diode <= MAX_CSS_DIODE)
        & np.isfinite(current)
        & (np.abs(current) <= MAX_CSS_CURRENT_MA)
    )
    rows = usable & (kinds == KINDS.index("css"))
    bad = rows & ~css_ok
    if bad.any():
        rejected[
            f"css: diode not a whole number in 1 .. {MAX_CSS_DIODE}, or current missing, "
            f"not a number or beyond {MAX_CSS_CURRENT_MA:g} mA"
        ] += int(bad.sum())
    index = np.flatnonzero(rows & css_ok)
    # Each photodiode is a sensor of its own: a duplicate is the same diode at the same time.
    index = index[np.lexsort((index, diode[index], tai_ns[index]))]
    duplicate = np.zeros(len(index), dtype=bool)
    if len(index) > 1:
        duplicate[1:] = (np.diff(tai_ns[index]) == 0) & (np.diff(diode[index]) == 0)
    if duplicate.any():
        rejected["css: duplicate time and diode"] += int(duplicate.sum())
    index = index[~duplicate]
    telemetry.css_time = Time(tai_ns[index])
    telemetry.css_diode = diode[index].astype(np.int64)
    telemetry.css_current_mA = current[index]

    if sum(telemetry.counts().values()) == 0:
        reasons = "; ".join(f"{n} {reason}" for reason, n in rejected.most_common())
        raise TelemetryError(f"{path} holds no usable measurement ({reasons or 'no rows'})")
    # Arrow's pool keeps the pages of the table just read for its own reuse; given back, they
    # serve the filter's buffers instead (40 MB off the peak of a day's run).
    del table
    pa.default_memory_pool().release_unused()
    return telemetry


def off_boresight_deg(alpha_deg: np.ndarray, beta_deg: np.ndarray) -> np.ndarray:
    """The angle from the boresight (+z) of the direction with the sun sensor's angles
    ``α = atan2(s_x, s_z)``, ``β = atan2(s_y, s_z)`` (both below 90 deg), deg."""
    tangents = np.hypot(np.tan(np.radians(alpha_deg)), np.tan(np.radians(beta_deg)))
    return np.degrees(np.arctan(tangents))


def _read_sightings(table: pa.Table, telemetry: Telemetry, select, frames: dict) -> None:
    """The sighting rows: a declared frame, a source direction and angles inside the frame's
    field of view (each failure dropped and counted under its reason)."""
    names = np.array(table.column("frame").cast(pa.string()).to_pylist(), dtype=object)
    values = np.column_stack([_fast_numbers(table, n) for n in VALUE_COLUMNS["sighting"]])
    ra, dec, alpha, beta = values.T
    declared = np.array([name in frames for name in names], dtype=bool)
    with np.errstate(invalid="ignore"):
        source_ok = (ra >= 0.0) & (ra < 360.0) & (np.abs(dec) <= 90.0)
        angles_ok = (np.abs(alpha) < MAX_SUN_ANGLE_DEG) & (np.abs(beta) < MAX_SUN_ANGLE_DEG)
    half_deg = np.array([frames.get(name, 0.0) for name in names], dtype=float)
    inside = np.zeros(len(names), dtype=bool)
    inside[angles_ok] = off_boresight_deg(alpha[angles_ok], beta[angles_ok]) <= half_deg[angles_ok]
    # Each row under its first failure, in this order.
    checks = (
        (declared, "frame not declared in the spacecraft file's [sighting_frames]"),
        (
            source_ok,
            "ref_ra_deg or ref_dec_deg missing, not a number or outside 0 .. 360, -90 .. 90 deg",
        ),
        (
            angles_ok,
            f"sight_alpha_deg or sight_beta_deg missing, not a number or beyond "
            f"{MAX_SUN_ANGLE_DEG:g} deg",
        ),
        (inside, "angles outside the frame's field of view"),
    )
    valid = declared & source_ok & angles_ok & inside
    rows = np.column_stack([values, np.arange(len(names))])
    telemetry.sighting_time, kept = select("sighting", rows, valid, checks)
    telemetry.sighting_ref_ra_deg, telemetry.sighting_ref_dec_deg = kept[:, 0], kept[:, 1]
    telemetry.sighting_alpha_deg, telemetry.sighting_beta_deg = kept[:, 2], kept[:, 3]
    telemetry.sighting_frame = names[kept[:, 4].astype(int)]
