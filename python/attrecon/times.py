"""Time: one type for scalars and arrays, TAI in integer nanoseconds.

A :class:`Time` holds TAI as int64 nanoseconds since 2000-01-01T00:00:00 TAI. That covers
1708-2292 at 1 ns resolution, so the arithmetic of the filter (differences of a few days) is
exact, and no float of "seconds since 1970" ever carries an epoch.

UTC exists only at the edges (ISO 8601 in and out). Leap seconds come from the IERS
``Leap_Second.dat`` shipped by astropy-iers-data (its expiry date is checked); UT1-UTC and
polar motion from the IERS ``finals2000A.all`` table shipped by the same package, never
downloaded. A user-supplied finals file may replace it (:func:`use_earth_orientation_file`).

Supported span: UTC from 1972-01-01 (integer leap seconds begin). UT1 and polar motion from
the table's first day (1973-01-02); earlier times raise :class:`EarthOrientationRangeError`.
Past the table's last day the last values are held, with an :class:`AttreconWarning`.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import erfa
import numpy as np

from attrecon import _core
from attrecon.errors import AttreconWarning, EarthOrientationRangeError, TimeError
from attrecon.textfiles import read_text

NS_PER_S = 1_000_000_000
NS_PER_DAY = 86_400 * NS_PER_S
#: Julian date of the TAI epoch of :class:`Time` (2000-01-01T00:00:00 on the TAI scale).
JD_TAI_EPOCH = 2451544.5
MJD_TAI_EPOCH = 51544.0
TT_MINUS_TAI_NS = 32_184_000_000
_UTC_EPOCH_DT64 = np.datetime64("2000-01-01T00:00:00", "ns")
_FIRST_UTC_DT64 = np.datetime64("1972-01-01T00:00:00", "ns")
ARCSEC_TO_RAD = np.pi / (180.0 * 3600.0)


# --------------------------------------------------------------------------------------------
# Leap seconds


@dataclass(frozen=True)
class LeapSecondTable:
    """TAI-UTC steps: ``utc_label_ns[k]`` is the UTC label (ns since 2000-01-01, leap seconds
    not counted) from which ``tai_minus_utc_s[k]`` holds."""

    utc_label_ns: np.ndarray
    tai_minus_utc_s: np.ndarray
    expires: np.datetime64

    @property
    def tai_ns(self) -> np.ndarray:
        """The TAI instants at which each step takes effect."""
        return self.utc_label_ns + self.tai_minus_utc_s * NS_PER_S


def _iers_data_dir() -> Path:
    import astropy_iers_data

    return Path(astropy_iers_data.__file__).parent / "data"


@lru_cache(maxsize=1)
def leap_seconds() -> LeapSecondTable:
    """The leap-second table from the IERS Leap_Second.dat shipped by astropy-iers-data."""
    path = _iers_data_dir() / "Leap_Second.dat"
    mjd, dat = [], []
    expires = None
    months = {
        name: number
        for number, name in enumerate(
            (
                "january",
                "february",
                "march",
                "april",
                "may",
                "june",
                "july",
                "august",
                "september",
                "october",
                "november",
                "december",
            ),
            start=1,
        )
    }
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            found = re.search(r"expires on\s+(\d+)\s+(\w+)\s+(\d{4})", line, re.IGNORECASE)
            if found:
                day, month, year = found.groups()
                expires = np.datetime64(f"{year}-{months[month.lower()]:02d}-{int(day):02d}")
            continue
        fields = line.split()
        if len(fields) == 5:
            mjd.append(float(fields[0]))
            dat.append(int(fields[4]))
    utc_label_ns = np.round((np.array(mjd) - MJD_TAI_EPOCH) * NS_PER_DAY).astype(np.int64)
    if expires is None:
        expires = np.datetime64("2000-01-01")
    return LeapSecondTable(utc_label_ns, np.array(dat, dtype=np.int64), expires)


def _tai_minus_utc_for_label(utc_label_ns: np.ndarray) -> np.ndarray:
    table = leap_seconds()
    index = np.searchsorted(table.utc_label_ns, utc_label_ns, side="right") - 1
    return table.tai_minus_utc_s[np.clip(index, 0, None)]


# --------------------------------------------------------------------------------------------
# Earth orientation


@dataclass(frozen=True)
class EarthOrientationTable:
    """Daily UT1-TAI and polar motion. UT1-TAI is continuous across leap seconds (UT1-UTC is
    not), so it is the quantity interpolated."""

    mjd_utc: np.ndarray
    ut1_minus_tai_s: np.ndarray
    xp_arcsec: np.ndarray
    yp_arcsec: np.ndarray
    source: str


#: UT1-UTC is kept within 0.9 s by leap seconds; a larger value is a corrupt row.
MAX_UT1_MINUS_UTC_S = 1.0


#: The finals2000A columns read (0-based, end exclusive): MJD, PM-x, PM-y, UT1-UTC.
_FINALS_COLUMNS = ((7, 15), (18, 27), (37, 46), (58, 68))


def _finals_fixed_width(data: bytes) -> tuple[np.ndarray, ...] | None:
    """The four columns of a finals file whose lines all have one width, read by the core in
    one pass (the bundled table's 20 000 lines in a few ms instead of 50); None for anything
    but a plain table (lines of other widths, a field that is not a plain number, a character
    that is not printable ASCII), which the line-by-line reading then reads or reports. The
    rows are the ones that reading takes."""
    columns = _core.fixed_width_columns(data, list(_FINALS_COLUMNS), len(_FINALS_COLUMNS) - 1)
    return None if columns is None else tuple(columns)


def _parse_finals(path: Path) -> EarthOrientationTable:
    try:
        columns = _finals_fixed_width(path.read_bytes())
    except OSError:
        columns = None  # the reading below names the problem
    if columns is not None:
        return _earth_orientation_table(path, *columns)
    text = read_text(path)
    mjd, xp, yp, dut1 = [], [], [], []
    for line_number, line in enumerate(text.splitlines(), start=1):
        if len(line) < 68 or not line[58:68].strip():
            continue  # a future day without prediction
        try:
            mjd.append(float(line[7:15]))
            xp.append(float(line[18:27]))
            yp.append(float(line[37:46]))
            dut1.append(float(line[58:68]))
        except ValueError as exc:
            raise TimeError(
                f"{path}:{line_number}: not an IERS finals2000A row (MJD in columns 8-15, "
                f"PM-x 19-27, PM-y 38-46, UT1-UTC 59-68): {line[:70]!r}"
            ) from exc
    return _earth_orientation_table(path, np.array(mjd), np.array(xp), np.array(yp), np.array(dut1))


def _earth_orientation_table(
    path: Path, mjd_utc: np.ndarray, xp: np.ndarray, yp: np.ndarray, dut1: np.ndarray
) -> EarthOrientationTable:
    """The table from the finals columns, checked: daily rows in order, UT1-UTC plausible."""
    if len(mjd_utc) < 2:
        raise TimeError(f"{path} holds fewer than two Earth-orientation rows")
    # The daily rows in order, and UT1-UTC within the 0.9 s that leap seconds keep it to.
    back = np.flatnonzero(np.diff(mjd_utc) <= 0)
    if back.size:
        raise TimeError(
            f"{path}: the day MJD {mjd_utc[back[0] + 1]:g} follows MJD {mjd_utc[back[0]]:g}; "
            "expected the daily rows in increasing order"
        )
    wild = np.flatnonzero(np.abs(dut1) > MAX_UT1_MINUS_UTC_S)
    if wild.size:
        raise TimeError(
            f"{path}: UT1-UTC is {dut1[wild[0]]:g} s on MJD {mjd_utc[wild[0]]:g}; leap seconds "
            f"keep it within {MAX_UT1_MINUS_UTC_S:g} s"
        )
    label_ns = np.round((mjd_utc - MJD_TAI_EPOCH) * NS_PER_DAY).astype(np.int64)
    ut1_minus_tai = dut1 - _tai_minus_utc_for_label(label_ns)
    return EarthOrientationTable(mjd_utc, ut1_minus_tai, xp, yp, str(path))


_eop_override: EarthOrientationTable | None = None


@lru_cache(maxsize=1)
def _bundled_eop() -> EarthOrientationTable:
    return _parse_finals(_iers_data_dir() / "finals2000A.all")


def earth_orientation() -> EarthOrientationTable:
    """The Earth-orientation table in use: the user's finals file if set, else the bundled one."""
    return _eop_override if _eop_override is not None else _bundled_eop()


def use_earth_orientation_file(path: str | Path | None) -> None:
    """Use an IERS finals2000A file (for example a newer one) instead of the bundled table;
    ``None`` returns to the bundled table."""
    global _eop_override
    _eop_override = None if path is None else _parse_finals(Path(path))


# --------------------------------------------------------------------------------------------
# Time


_ISO_PATTERN = re.compile(
    r"^\s*(\d{4})-(\d{2})-(\d{2})[T ](\d{2}):(\d{2}):(\d{2}(?:\.\d*)?)\s*Z?\s*$"
    r"|^\s*(\d{4})-(\d{3})[T ](\d{2}):(\d{2}):(\d{2}(?:\.\d*)?)\s*Z?\s*$"
    r"|^\s*(\d{4})-(\d{2})-(\d{2})\s*$"
)


def _parse_one_iso(text: str) -> tuple[np.datetime64, bool]:
    """One ISO 8601 UTC string -> (label as datetime64[ns], is it inside a leap second)."""
    found = _ISO_PATTERN.match(text)
    if not found:
        raise TimeError(
            f"cannot read {text!r} as a UTC time; expected ISO 8601 such as "
            f"'1993-07-15T00:00:00Z' or day-of-year '1993-196T00:00:00Z'"
        )
    try:
        return _labels_from_groups(text, found.groups())
    except ValueError as exc:
        raise TimeError(f"{text!r} is not a valid calendar date and time") from exc


#: The years a UTC label can hold: numpy's datetime64[ns] spans 1678-2262 and wraps around
#: silently beyond (9999-01-01 would read as 1815).
LABEL_YEARS = (1678, 2261)


def _labels_from_groups(text: str, g: tuple) -> tuple[np.datetime64, bool]:
    year = int(next(part for part in (g[0], g[6], g[11]) if part is not None))
    if not LABEL_YEARS[0] <= year <= LABEL_YEARS[1]:
        raise TimeError(
            f"{text!r}: the year {year} is outside the years attrecon's times cover "
            f"({LABEL_YEARS[0]}-{LABEL_YEARS[1]})"
        )
    if g[0] is not None:
        day = np.datetime64(f"{g[0]}-{g[1]}-{g[2]}", "D")
        hour, minute, second = int(g[3]), int(g[4]), g[5]
        if f"{g[0]}-{g[1]}-{g[2]}" != str(day):
            raise TimeError(f"{text!r} is not a calendar date")
    elif g[6] is not None:
        doy = int(g[7])
        day = np.datetime64(f"{g[6]}-01-01", "D") + np.timedelta64(doy - 1, "D")
        if not 1 <= doy <= 366 or str(day)[:4] != g[6]:
            raise TimeError(f"{text!r}: day of year {doy} does not exist in {g[6]}")
        hour, minute, second = int(g[8]), int(g[9]), g[10]
    else:
        day = np.datetime64(f"{g[11]}-{g[12]}-{g[13]}", "D")
        hour, minute, second = 0, 0, "0"
    whole, _, fraction = second.partition(".")
    seconds = int(whole)
    if hour > 23 or minute > 59 or seconds > 60 or (seconds == 60 and (hour, minute) != (23, 59)):
        raise TimeError(f"{text!r} is not a valid time of day")
    fraction_ns = int((fraction + "000000000")[:9]) if fraction else 0
    leap = seconds == 60
    label = (
        day.astype("datetime64[ns]")
        + np.timedelta64(hour * 3600 + minute * 60 + min(seconds, 59), "s")
        + np.timedelta64(fraction_ns, "ns")
    )
    return label, leap


def _as_string_array(values) -> np.ndarray:
    return np.atleast_1d(np.asarray(values, dtype=object)).astype(str)


class Time:
    """Instants on the TAI scale, as int64 nanoseconds since 2000-01-01T00:00:00 TAI.

    Build one with :meth:`from_utc` (ISO 8601 strings, numpy datetime64 or datetime values
    taken as UTC), :meth:`from_tai_ns` or :meth:`from_utc_jd`. Scalars and 1-D arrays share the
    type: ``Time.from_utc("1993-07-15T00:00:00Z")`` is 0-d, a list gives shape (N,).
    """

    __slots__ = ("tai_ns",)

    def __init__(self, tai_ns):
        array = np.asarray(tai_ns)
        if array.dtype.kind not in "iu":
            raise TimeError(f"TAI nanoseconds must be integers, got dtype {array.dtype}")
        if array.ndim > 1:
            raise TimeError(f"a Time holds a scalar or a 1-D array, got shape {array.shape}")
        self.tai_ns = array.astype(np.int64, copy=False)

    # ---- constructors ----------------------------------------------------------------------

    @classmethod
    def from_tai_ns(cls, tai_ns) -> Time:
        return cls(tai_ns)

    @classmethod
    def from_utc(cls, values) -> Time:
        """UTC instants from ISO 8601 strings (``Z`` optional, ``23:59:60`` accepted inside a
        leap second, day-of-year form accepted), numpy datetime64 or ``datetime`` values."""
        if isinstance(values, Time):
            return values
        scalar = np.ndim(values) == 0
        array = np.asarray(values)
        if array.dtype.kind == "M":
            labels = array.astype("datetime64[ns]").reshape(-1)
            leap = np.zeros(labels.shape, dtype=bool)
        else:
            strings = _as_string_array(values).reshape(-1)
            if array.dtype.kind == "O" and strings.size and _looks_like_datetime(array):
                labels = np.asarray(values, dtype="datetime64[ns]").reshape(-1)
                leap = np.zeros(labels.shape, dtype=bool)
            else:
                labels, leap = _parse_iso_array(strings)
        time = cls._from_utc_labels(labels, leap)
        return cls(time.tai_ns[0]) if scalar else time

    @classmethod
    def _from_utc_labels(cls, labels: np.ndarray, leap: np.ndarray) -> Time:
        if np.isnat(labels).any():
            raise TimeError("a UTC time is NaT (not a time)")
        early = labels < _FIRST_UTC_DT64
        if early.any():
            raise TimeError(
                f"UTC {labels[early][0]} is before 1972-01-01, where UTC with integer leap "
                f"seconds begins; attrecon does not handle earlier times"
            )
        label_ns = (labels - _UTC_EPOCH_DT64).astype(np.int64)
        tai = label_ns + _tai_minus_utc_for_label(label_ns) * NS_PER_S + leap * NS_PER_S
        _warn_if_past_leap_second_expiry(labels)
        return cls(tai)

    @classmethod
    def from_utc_jd(cls, jd1, jd2=0.0) -> Time:
        """From a two-part UTC Julian date (ERFA's quasi-JD; leap-second days not special)."""
        jd1 = np.asarray(jd1, dtype=float)
        jd2 = np.asarray(jd2, dtype=float)
        whole = np.floor(jd1 - JD_TAI_EPOCH) + np.floor(jd2)
        fraction = (jd1 - JD_TAI_EPOCH - np.floor(jd1 - JD_TAI_EPOCH)) + (jd2 - np.floor(jd2))
        label_ns = whole.astype(np.int64) * NS_PER_DAY + np.round(fraction * NS_PER_DAY).astype(
            np.int64
        )
        labels = _UTC_EPOCH_DT64 + np.atleast_1d(label_ns).astype("timedelta64[ns]")
        time = cls._from_utc_labels(labels, np.zeros(labels.shape, dtype=bool))
        return cls(time.tai_ns[0]) if np.ndim(label_ns) == 0 else time

    @classmethod
    def grid(cls, start: Time, stop: Time, step_s: float) -> Time:
        """Times from ``start`` to ``stop`` inclusive (when it falls on the grid) every
        ``step_s`` seconds."""
        if step_s <= 0 or not np.isfinite(step_s):
            raise TimeError(f"the step must be a positive number of seconds, got {step_s}")
        span_ns = int(stop.tai_ns) - int(start.tai_ns)
        if span_ns < 0:
            raise TimeError(
                f"the stop time {stop.utc_iso()} is before the start time {start.utc_iso()}"
            )
        step_ns = round(step_s * NS_PER_S)
        count = span_ns // step_ns + 1
        return cls(int(start.tai_ns) + step_ns * np.arange(count, dtype=np.int64))

    # ---- array behaviour -------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, ...]:
        return self.tai_ns.shape

    @property
    def is_scalar(self) -> bool:
        return self.tai_ns.ndim == 0

    def __len__(self) -> int:
        if self.is_scalar:
            raise TypeError("a scalar Time has no length")
        return len(self.tai_ns)

    def __getitem__(self, index) -> Time:
        return Time(self.tai_ns[index])

    def __add__(self, seconds) -> Time:
        offset_ns = np.round(np.asarray(seconds, dtype=float) * NS_PER_S).astype(np.int64)
        return Time(self.tai_ns + offset_ns)

    def __sub__(self, other):
        if isinstance(other, Time):
            return (self.tai_ns - other.tai_ns) / NS_PER_S
        return self + (-np.asarray(other, dtype=float))

    def __eq__(self, other) -> bool:
        return isinstance(other, Time) and np.array_equal(self.tai_ns, other.tai_ns)

    def __hash__(self) -> int:
        return hash(self.tai_ns.tobytes())

    def __repr__(self) -> str:
        if self.is_scalar:
            return f"Time({self.utc_iso()!r})"
        if len(self) == 0:
            return "Time([])"
        return f"Time([{self[0].utc_iso()} .. {self[-1].utc_iso()}], n={len(self)})"

    def seconds_since(self, epoch: Time) -> np.ndarray:
        """Float seconds since ``epoch``: the kernel's time axis (``t_s``)."""
        return (self.tai_ns - epoch.tai_ns) / NS_PER_S

    # ---- scales ----------------------------------------------------------------------------

    def _utc_labels_ns(self) -> tuple[np.ndarray, np.ndarray]:
        """UTC label ns since 2000-01-01 (leap seconds not counted) and the in-leap-second mask."""
        table = leap_seconds()
        tai = np.atleast_1d(self.tai_ns)
        steps_tai = table.tai_ns
        index = np.clip(np.searchsorted(steps_tai, tai, side="right") - 1, 0, None)
        label = tai - table.tai_minus_utc_s[index] * NS_PER_S
        next_index = np.minimum(index + 1, len(steps_tai) - 1)
        in_leap = (index + 1 < len(steps_tai)) & (tai >= steps_tai[next_index] - NS_PER_S)
        # Inside a leap second the label stays at 23:59:59.x (it is printed as 23:59:60.x).
        label = np.where(in_leap, tai - table.tai_minus_utc_s[next_index] * NS_PER_S, label)
        return label, in_leap

    def utc_datetime64(self) -> np.ndarray:
        """UTC as numpy datetime64[ns] (a leap second reads as the 59th second repeated)."""
        label, _ = self._utc_labels_ns()
        out = _UTC_EPOCH_DT64 + label.astype("timedelta64[ns]")
        return out[0] if self.is_scalar else out

    def utc_iso(self, decimals: int = 6):
        """ISO 8601 UTC strings with ``Z`` (``23:59:60`` inside a leap second)."""
        text = self.utc_iso_bytes(decimals).astype(str)
        return str(text[0]) if self.is_scalar else text

    def utc_iso_bytes(self, decimals: int = 6) -> np.ndarray:
        """The strings of :meth:`utc_iso` as a 1-D array of fixed-width ASCII bytes (numpy
        ``S``, one byte a character): what the writers hand to Arrow without a conversion."""
        if decimals not in (0, 3, 6, 9):
            raise TimeError(f"decimals must be 0, 3, 6 or 9, got {decimals}")
        label, in_leap = self._utc_labels_ns()
        step = 10 ** (9 - decimals)
        rounded = np.floor_divide(label + step // 2, step) * step
        return _iso_bytes(rounded, in_leap, decimals)

    def _split_jd(self, offset_ns: np.ndarray | int, base: np.ndarray | None = None):
        ns = (self.tai_ns if base is None else base) + offset_ns
        days = np.floor_divide(ns, NS_PER_DAY)
        jd1 = JD_TAI_EPOCH + days.astype(float)
        jd2 = (ns - days * NS_PER_DAY) / NS_PER_DAY
        return jd1, jd2

    def tai_jd(self):
        """Two-part Julian date on the TAI scale."""
        return self._split_jd(0)

    def tt_jd(self):
        """Two-part Julian date on the TT scale (TT = TAI + 32.184 s)."""
        return self._split_jd(TT_MINUS_TAI_NS)

    def tdb_jd(self):
        """Two-part Julian date on the TDB scale (geocentric TDB-TT from ERFA ``dtdb``)."""
        jd1, jd2 = self.tt_jd()
        return jd1, jd2 + erfa.dtdb(jd1, jd2, 0.0, 0.0, 0.0, 0.0) / 86_400.0

    def utc_jd(self):
        """Two-part UTC quasi Julian date, as ERFA and SGP4 take it."""
        label, _ = self._utc_labels_ns()
        jd1, jd2 = self._split_jd(0, base=label)
        if self.is_scalar:
            return jd1[0], jd2[0]
        return jd1, jd2

    def decimal_year(self) -> np.ndarray:
        """UTC calendar year with fraction (what field models' secular variation uses)."""
        years = _decimal_year_of_labels(np.atleast_1d(self.utc_datetime64()))
        return years[0] if self.is_scalar else years

    # ---- Earth orientation -----------------------------------------------------------------

    def earth_orientation(self):
        """(UT1-TAI in s, x_p in rad, y_p in rad) interpolated linearly in the IERS table."""
        table = earth_orientation()
        label, _ = self._utc_labels_ns()
        mjd = MJD_TAI_EPOCH + label / NS_PER_DAY
        if (mjd < table.mjd_utc[0]).any():
            first = Time(np.atleast_1d(self.tai_ns)[np.argmax(mjd < table.mjd_utc[0])])
            raise EarthOrientationRangeError(
                f"UTC {first.utc_iso()} is before the first day of the Earth-orientation "
                f"table ({_mjd_iso(table.mjd_utc[0])}, {table.source})"
            )
        if (mjd > table.mjd_utc[-1]).any():
            warnings.warn(
                f"times after {_mjd_iso(table.mjd_utc[-1])}, the end of the Earth-orientation "
                f"table ({table.source}), use its last UT1-UTC and polar motion; supply a newer "
                f"finals2000A file for better values",
                AttreconWarning,
                stacklevel=2,
            )
        ut1_tai = np.interp(mjd, table.mjd_utc, table.ut1_minus_tai_s)
        xp = np.interp(mjd, table.mjd_utc, table.xp_arcsec) * ARCSEC_TO_RAD
        yp = np.interp(mjd, table.mjd_utc, table.yp_arcsec) * ARCSEC_TO_RAD
        if self.is_scalar:
            return ut1_tai[0], xp[0], yp[0]
        return ut1_tai, xp, yp

    def ut1_jd(self):
        """Two-part Julian date on the UT1 scale."""
        ut1_tai, _, _ = self.earth_orientation()
        offset = np.round(np.asarray(ut1_tai) * NS_PER_S).astype(np.int64)
        return self._split_jd(offset)


def _decimal_year_of_labels(labels: np.ndarray) -> np.ndarray:
    """Calendar year with the fraction of the year elapsed, of datetime64 clock labels."""
    labels = labels.astype("datetime64[ns]")
    year_start = labels.astype("datetime64[Y]")
    next_year = year_start + np.timedelta64(1, "Y")
    fraction = (labels - year_start.astype("datetime64[ns]")) / (
        next_year.astype("datetime64[ns]") - year_start.astype("datetime64[ns]")
    )
    return year_start.astype(np.int64) + 1970 + fraction


def decimal_year_of_calendar(values) -> np.ndarray:
    """Decimal years of calendar dates and times: ISO 8601 strings (the forms
    :meth:`Time.from_utc` reads), numpy datetime64 or ``datetime``/``date`` values, taken as
    UTC clock readings. No leap-second table is involved, so any date from 1678 to 2261 is
    read, 1972 or not: for models whose time argument is the calendar year (the field model
    spans 1900-2030). Returns a 1-D array."""
    array = np.asarray(values)
    if array.dtype.kind == "M":
        labels = array.astype("datetime64[ns]").reshape(-1)
    else:
        strings = _as_string_array(values).reshape(-1)
        if array.dtype.kind == "O" and strings.size and _looks_like_datetime(array):
            labels = np.asarray(values, dtype="datetime64[ns]").reshape(-1)
        else:
            labels, _ = _parse_iso_array(strings)
    if np.isnat(labels).any():
        raise TimeError("a date is NaT (not a time)")
    return _decimal_year_of_labels(labels)


def _iso_bytes(label_ns: np.ndarray, in_leap: np.ndarray, decimals: int) -> np.ndarray:
    """``YYYY-MM-DDTHH:MM:SS[.fff…]Z`` of UTC labels (ns since 2000-01-01, already rounded to
    ``decimals``), the seconds printed as 60 inside a leap second. Built digit by digit in a
    byte array: through numpy's datetime_as_string and string concatenation, the stamps of a
    day's products took most of a second. Only the few distinct days go through numpy's
    calendar."""
    days = np.floor_divide(label_ns, NS_PER_DAY)
    width = 20 + (decimals + 1 if decimals else 0)
    out = np.empty((len(label_ns), width), dtype=np.uint8)
    if len(label_ns) == 0:
        return out.view(f"S{width}").reshape(0)
    first = days.min()
    calendar = np.datetime_as_string(
        _UTC_EPOCH_DT64.astype("datetime64[D]") + np.arange(first, days.max() + 1), unit="D"
    )
    out[:, :10] = calendar.astype("S10").view(np.uint8).reshape(-1, 10)[days - first]
    out[:, 10] = ord("T")
    out[:, 13] = out[:, 16] = ord(":")
    if decimals:
        out[:, 19] = ord(".")
    out[:, -1] = ord("Z")
    ns_of_day = label_ns - days * NS_PER_DAY
    seconds = (ns_of_day // NS_PER_S).astype(np.int32)
    fields = [
        (11, 2, seconds // 3600),
        (14, 2, seconds // 60 % 60),
        # Inside a leap second the label stays at 23:59:59; one rounded up past the leap
        # second's end is midnight.
        (17, 2, np.where(in_leap & (seconds == 86_399), 60, seconds % 60)),
        (20, decimals, (ns_of_day % NS_PER_S // 10 ** (9 - decimals)).astype(np.int32)),
    ]
    for position, digits, value in fields:
        for k in reversed(range(digits)):  # last digit first
            value, digit = np.divmod(value, 10)
            out[:, position + k] = digit + ord("0")
    return out.view(f"S{width}").reshape(-1)


def _numpy_labels(text: np.ndarray) -> np.ndarray:
    """numpy's C parser on stamps taken for plain ones; a ValueError for any it would read
    with a time zone (it shifts those to UTC with a warning, and the format has none), so
    that the careful parser refuses them."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        try:
            return text.astype("datetime64[ns]")
        except UserWarning as exc:
            raise ValueError(f"a time zone in a stamp: {exc}") from exc


def _plain_years(stripped: np.ndarray) -> np.ndarray:
    """Which stamps begin with a year numpy's parser reads without wrapping around (the
    strings compare as text: a four-digit year first)."""
    first, last = LABEL_YEARS
    return (stripped >= str(first)) & (stripped < str(last + 1))


def _looks_like_datetime(array: np.ndarray) -> bool:
    import datetime

    first = array.reshape(-1)[0]
    return isinstance(first, datetime.datetime | datetime.date | np.datetime64)


def _parse_iso_array(strings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fast path through numpy's C parser; the careful parser for the rest (leap seconds,
    day-of-year, bad strings, where it gives the message)."""
    stripped = np.char.strip(np.char.rstrip(np.char.strip(strings), "Z"))
    simple = np.char.str_len(stripped) >= 19
    simple &= np.char.find(stripped, ":60") < 0
    simple &= _plain_years(stripped)
    # numpy would shift a "+hh:mm" offset to UTC (with a warning); the format has none.
    simple &= np.char.find(stripped, "+") < 0
    labels = np.empty(strings.shape, dtype="datetime64[ns]")
    leap = np.zeros(strings.shape, dtype=bool)
    if simple.all():
        try:
            labels[:] = _numpy_labels(stripped)
            # numpy accepts some forms the standard does not (e.g. a bare year): check the
            # shape of the strings it took.
            dashes = np.char.count(stripped, "-") == 2
            if dashes.all():
                return labels, leap
        except ValueError:
            pass
    for i, text in enumerate(strings):
        labels[i], leap[i] = _parse_one_iso(str(text))
    return labels, leap


def parse_utc_labels(values) -> tuple[np.ndarray, np.ndarray]:
    """UTC clock labels (``datetime64[ns]``, leap seconds not counted) of ISO 8601 strings in
    the forms :meth:`Time.from_utc` reads, and the mask of those inside a leap second (second
    60). No leap-second table is involved: for labels on other scales (TAI) and for calendar
    dates before 1972."""
    return _parse_iso_array(_as_string_array(values).reshape(-1))


def parse_utc_lenient(values) -> tuple[np.ndarray, np.ndarray]:
    """TAI nanoseconds of UTC strings, with a mask of those that could be read (the others
    get 0). For telemetry, where a bad time stamp drops its row instead of the whole file.
    numpy's C parser takes blocks of ordinary stamps; a block it refuses is split, and only
    small blocks go through the careful parser element by element."""
    strings = np.asarray(values, dtype=object).reshape(-1)
    labels = np.zeros(len(strings), dtype="datetime64[ns]")
    leap = np.zeros(len(strings), dtype=bool)
    ok = np.zeros(len(strings), dtype=bool)
    pending = [(0, len(strings))]
    while pending:
        first, stop = pending.pop()
        if stop - first <= 32:
            for i in range(first, stop):
                if isinstance(strings[i], str):
                    try:
                        labels[i], leap[i] = _parse_one_iso(strings[i])
                        ok[i] = labels[i] >= _FIRST_UTC_DT64
                    except TimeError:
                        pass
            continue
        block = strings[first:stop]
        try:
            text = np.char.strip(np.char.rstrip(np.char.strip(block.astype(str)), "Z"))
            if not (
                np.all(np.char.count(text, "-") == 2)
                and np.all(np.char.str_len(text) >= 19)
                and np.all(np.char.find(text, ":60") < 0)
                and np.all(_plain_years(text))
                and np.all(np.char.find(text, "+") < 0)
            ):
                raise ValueError("not the plain form")
            parsed = _numpy_labels(text)
            if (parsed < _FIRST_UTC_DT64).any():
                raise ValueError("before 1972")
            labels[first:stop] = parsed
            ok[first:stop] = True
        except (ValueError, TypeError):
            middle = (first + stop) // 2
            pending += [(first, middle), (middle, stop)]
    tai = np.zeros(len(strings), dtype=np.int64)
    if ok.any():
        tai[ok] = Time._from_utc_labels(labels[ok], leap[ok]).tai_ns
    return tai, ok


def tai_ns_of_plain_utc(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TAI nanoseconds of UTC labels (``datetime64[ns]``, none inside a leap second) with a mask
    of those UTC covers (1972 on); the others get 0. For stamps another parser has read."""
    labels = np.asarray(labels, dtype="datetime64[ns]")
    ok = labels >= _FIRST_UTC_DT64
    tai = np.zeros(len(labels), dtype=np.int64)
    if ok.any():
        tai[ok] = Time._from_utc_labels(labels[ok], np.zeros(int(ok.sum()), dtype=bool)).tai_ns
    return tai, ok


def _mjd_iso(mjd: float) -> str:
    return str(np.datetime64("1858-11-17", "D") + np.timedelta64(int(mjd), "D"))


def _warn_if_past_leap_second_expiry(labels: np.ndarray) -> None:
    expires = leap_seconds().expires.astype("datetime64[ns]")
    if labels.size and labels.max() > expires:
        warnings.warn(
            f"UTC times after {leap_seconds().expires}, the expiry of the bundled leap-second "
            f"table, assume no further leap second",
            AttreconWarning,
            stacklevel=3,
        )
