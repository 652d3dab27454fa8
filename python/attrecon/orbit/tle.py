"""Two-line element sets: reading, checking, SGP4 propagation and an orbit built from sets.

Reading
    :func:`parse_tles` (text) and :func:`read_tle_file` (a path) return every element set in
    the order read. An optional name line may precede line 1, either ``0 NAME`` or a plain name;
    blank lines and lines starting with ``#`` are skipped. Each line is checked for its length
    (69 columns; trailing whitespace is tolerated), its line number, the blank separator columns,
    every numeric field, the mod-10 checksum, and the two lines for the same satellite number. A
    bad line raises :class:`~attrecon.errors.TleError` whose message names the file and line,
    says what is wrong, and shows a column ruler and the expected layout above the line.

Propagation
    SGP4 of the ``sgp4`` package (Vallado's code) with WGS-72 constants, the constants the
    element sets are fitted with, in AFSPC operation mode ``'a'`` by default, the mode in which
    the 18th/19th Space Defense Squadron produces them. Vallado's verification output
    (tcppver.out) was produced in the improved mode ``'i'``; the modes differ only for a few
    deep-space cases. The TLE epoch is UTC and the time since epoch is counted in UTC (as SGP4
    users always do), so a leap second between epoch and time is not counted.

Orbit
    :class:`TleOrbit` follows one satellite through several element sets: each time uses the
    latest set whose epoch is at or before it; times before the first set use the first set. At
    the epoch of each new set the state jumps from the old set's prediction to the new one's,
    typically by well under a few km in low orbit (more across a manoeuvre between the sets).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sgp4.api import WGS72, Satrec

from attrecon.errors import AttreconError, OrbitError, TleError
from attrecon.times import NS_PER_DAY, Time

#: Minutes per day and the rev/day -> rad/min factor used by SGP4's element conversion.
_MINUTES_PER_DAY = 1440.0
_REV_PER_DAY_TO_RAD_PER_MIN = 2.0 * np.pi / _MINUTES_PER_DAY
_DEG_TO_RAD = np.pi / 180.0
#: Julian date of SGP4's epoch origin (1949-12-31T00:00 UTC).
_JD_SGP4_ORIGIN = 2433281.5
_JD_UNIX_EPOCH = 2440587.5
_LINE_COLUMNS = 69
OPSMODES = ("a", "i")

#: What each SGP4 error code means (Vallado's sgp4 documentation, in our words).
SGP4_ERROR_MEANINGS = {
    1: "the mean eccentricity left the range 0 <= e < 1 or the mean semi-major axis fell "
    "below 0.95 Earth radii",
    2: "the mean motion became negative",
    3: "the perturbed eccentricity left the range 0 <= e <= 1",
    4: "the semi-latus rectum became negative",
    5: "the epoch elements are sub-orbital (a code no longer produced)",
    6: "the orbit radius fell below one Earth radius: the satellite has decayed",
}


# --------------------------------------------------------------------------------------------
# Layout


@dataclass(frozen=True)
class _Field:
    name: str
    first: int  # 1-based column, inclusive
    last: int
    kind: str
    template: str

    def text(self, line: str) -> str:
        return line[self.first - 1 : self.last]


_LINE1_FIELDS = (
    _Field("line number", 1, 1, "line1", "1"),
    _Field("satellite number", 3, 7, "satnum", "NNNNN"),
    _Field("classification", 8, 8, "class", "C"),
    _Field("international designator", 10, 17, "text", "YYLLLPPP"),
    _Field("epoch year", 19, 20, "digits", "YY"),
    _Field("epoch day of year", 21, 32, "epochday", "DDD.DDDDDDDD"),
    _Field("first derivative of mean motion / 2 [rev/day^2]", 34, 43, "decimal", "+.NNNNNNNN"),
    _Field("second derivative of mean motion / 6 [rev/day^3]", 45, 52, "exponent", "+NNNNN-N"),
    _Field("BSTAR drag term [1/Earth radii]", 54, 61, "exponent", "+NNNNN-N"),
    _Field("ephemeris type", 63, 63, "digits_or_blank", "E"),
    _Field("element set number", 65, 68, "digits_or_blank", "NNNN"),
    _Field("checksum", 69, 69, "checksum", "K"),
)
_LINE2_FIELDS = (
    _Field("line number", 1, 1, "line2", "2"),
    _Field("satellite number", 3, 7, "satnum", "NNNNN"),
    _Field("inclination [deg]", 9, 16, "decimal", "III.IIII"),
    _Field("right ascension of the ascending node [deg]", 18, 25, "decimal", "OOO.OOOO"),
    _Field("eccentricity (decimal point assumed)", 27, 33, "digits", "EEEEEEE"),
    _Field("argument of perigee [deg]", 35, 42, "decimal", "WWW.WWWW"),
    _Field("mean anomaly [deg]", 44, 51, "decimal", "MMM.MMMM"),
    _Field("mean motion [rev/day]", 53, 63, "decimal", "NN.NNNNNNNN"),
    _Field("revolution number at epoch", 64, 68, "digits_or_blank", "RRRRR"),
    _Field("checksum", 69, 69, "checksum", "K"),
)
_BLANK_COLUMNS = {1: (2, 9, 18, 33, 44, 53, 62, 64), 2: (2, 8, 17, 26, 34, 43, 52)}


def _template(fields: Sequence[_Field]) -> str:
    chars = [" "] * _LINE_COLUMNS
    for field in fields:
        chars[field.first - 1 : field.last] = field.template
    return "".join(chars)


_TEMPLATES = {1: _template(_LINE1_FIELDS), 2: _template(_LINE2_FIELDS)}
_RULER = (
    "".join(str(c // 10) if c % 10 == 0 else " " for c in range(1, _LINE_COLUMNS + 1)).rstrip(),
    "".join(str(c % 10) for c in range(1, _LINE_COLUMNS + 1)),
)

_PATTERNS = {
    "digits": re.compile(r"^\d+$"),
    "digits_or_blank": re.compile(r"^ *\d*$"),
    "satnum": re.compile(r"^(?: *\d+|[A-HJ-NP-Z]\d{4})$"),
    "class": re.compile(r"^[A-Z ]$"),
    "text": re.compile(r"^[A-Z0-9 ]*$"),
    "epochday": re.compile(r"^ *\d{1,3}\.\d+$"),
    "decimal": re.compile(r"^ *[+-]?\d*\.\d+$"),
    "exponent": re.compile(r"^[ +-]\d{5}[ +-]\d$"),
}
_EXPECTED = {
    "digits": "digits only",
    "digits_or_blank": "digits (or blanks)",
    "satnum": "a number of up to five digits (or Alpha-5: a letter and four digits)",
    "class": "a letter (U, C or S) or a blank",
    "text": "letters, digits or blanks",
    "epochday": "a day of year with a decimal fraction, such as 179.78495062",
    "decimal": "a decimal number such as 98.7490",
    "exponent": "a signed five-digit mantissa with an assumed leading decimal point and a signed "
    "exponent digit, such as ' 28098-4' for 0.28098e-4",
}


def tle_checksum(line: str) -> int:
    """Mod-10 sum over columns 1-68: each digit counts its value, each '-' counts 1."""
    return sum(int(c) if c.isdigit() else (1 if c == "-" else 0) for c in line[:68]) % 10


def _bad_line(
    source: str,
    line_number: int,
    line: str,
    which: int,
    problem: str,
    columns: tuple[int, int] | None = None,
) -> TleError:
    """A TleError that shows the ruler and layout of line ``which`` above the line read."""
    shown = line.rstrip("\r\n")
    parts = [
        f"{source}, line {line_number}: {problem}.",
        f"A TLE line {which} has this layout (columns 1-69):",
        _RULER[0],
        _RULER[1],
        _TEMPLATES[which],
        shown,
    ]
    if columns is not None:
        first, last = columns
        parts.append(" " * (first - 1) + "^" * max(1, last - first + 1))
    return TleError("\n".join(parts))


# --------------------------------------------------------------------------------------------
# Element sets


@dataclass(frozen=True)
class ElementSet:
    """One two-line element set as read (angles in degrees, as in the TLE)."""

    satnum: int
    name: str | None
    classification: str
    international_designator: str
    epoch: Time
    ndot_over_2_rev_day2: float
    nddot_over_6_rev_day3: float
    bstar_per_earth_radius: float
    ephemeris_type: int
    element_number: int
    inclination_deg: float
    raan_deg: float
    eccentricity: float
    arg_perigee_deg: float
    mean_anomaly_deg: float
    mean_motion_rev_day: float
    revolution_number: int
    line1: str
    line2: str
    source: str
    line_number: int
    #: UTC Julian date of the epoch as (whole, fraction), for SGP4.
    epoch_jd: tuple[float, float]
    #: (start, stop, step) in minutes since epoch: the extras of Vallado's verification file,
    #: read only with ``verification_extras=True``.
    verification_span_min: tuple[float, float, float] | None = None

    @property
    def origin(self) -> str:
        """Where the set was read, for messages (an OMM in XML or JSON has no line)."""
        if self.line_number:
            return f"at line {self.line_number} of {self.source}"
        return f"in {self.source}"

    @property
    def label(self) -> str:
        """Satellite number and name for messages."""
        return f"{self.satnum} ({self.name})" if self.name else f"{self.satnum}"

    def satrec(self, opsmode: str = "a") -> Satrec:
        """A ``sgp4`` Satrec initialised from these elements (WGS-72)."""
        _check_opsmode(opsmode)
        sat = Satrec()
        jd_whole, jd_fraction = self.epoch_jd
        sat.sgp4init(
            WGS72,
            opsmode,
            self.satnum,
            # Summed in the order SGP4's own TLE reader uses: deep-space cases are that
            # sensitive (WIND, 23333, moves by 4 mm with the other order).
            (jd_whole + jd_fraction) - _JD_SGP4_ORIGIN,
            self.bstar_per_earth_radius,
            # As SGP4's own TLE reader converts them (unused by the propagation itself).
            self.ndot_over_2_rev_day2 / (_MINUTES_PER_DAY / (2.0 * np.pi) * _MINUTES_PER_DAY),
            self.nddot_over_6_rev_day3
            / (_MINUTES_PER_DAY / (2.0 * np.pi) * _MINUTES_PER_DAY * _MINUTES_PER_DAY),
            self.eccentricity,
            self.arg_perigee_deg * _DEG_TO_RAD,
            self.inclination_deg * _DEG_TO_RAD,
            self.mean_anomaly_deg * _DEG_TO_RAD,
            self.mean_motion_rev_day * _REV_PER_DAY_TO_RAD_PER_MIN,
            self.raan_deg * _DEG_TO_RAD,
        )
        # sgp4init takes the epoch as one float (about 1 us of rounding); keep the exact one.
        sat.jdsatepoch = jd_whole
        sat.jdsatepochF = jd_fraction
        return sat


def parse_tles(
    text: str,
    source: str = "<text>",
    *,
    verification_extras: bool = False,
    verify_checksum: bool = True,
) -> list[ElementSet]:
    """Every element set in ``text``, in the order read.

    ``verification_extras=True`` reads the start, stop and step minutes that Vallado's
    SGP4-VER.TLE appends to line 2 after column 69 (into ``verification_span_min``); otherwise
    anything after column 69 but whitespace is an error. ``verify_checksum=False`` skips the
    mod-10 check, for that file's hand-edited error cases (33333-33335), whose checksums were
    not updated.
    """
    lines = text.splitlines()
    sets: list[ElementSet] = []
    pending_name: tuple[str, int] | None = None
    index = 0
    while index < len(lines):
        raw = lines[index].rstrip("\r")
        number = index + 1
        index += 1
        stripped = raw.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if raw.startswith("1 "):
            line2_index = _next_significant(lines, index)
            if line2_index is None:
                raise _bad_line(
                    source,
                    number,
                    raw,
                    1,
                    "the text ends after this line 1; its line 2 is missing",
                )
            raw2 = lines[line2_index].rstrip("\r")
            if not raw2.startswith("2 "):
                raise _bad_line(
                    source,
                    line2_index + 1,
                    raw2,
                    2,
                    f"line 2 of the element set whose line 1 is line {number} was expected here",
                    (1, 2),
                )
            name = pending_name[0] if pending_name else None
            sets.append(
                _parse_pair(
                    raw,
                    raw2,
                    number,
                    line2_index + 1,
                    name,
                    source,
                    verification_extras,
                    verify_checksum,
                )
            )
            pending_name = None
            index = line2_index + 1
            continue
        if raw.startswith("2 "):
            raise _bad_line(source, number, raw, 2, "this line 2 has no line 1 before it", (1, 1))
        if pending_name is not None:
            raise _bad_line(
                source,
                number,
                raw,
                1,
                f"line 1 of an element set was expected after the name line "
                f"{pending_name[0]!r} (line {pending_name[1]}), found another line that is "
                f"neither a TLE line nor a comment",
                (1, 2),
            )
        name = stripped[2:].strip() if stripped.startswith("0 ") else stripped
        pending_name = (name, number)
    if pending_name is not None:
        raise TleError(
            f"{source}, line {pending_name[1]}: the name line {pending_name[0]!r} is not followed "
            f"by the two lines of an element set"
        )
    return sets


def read_tle_file(
    path: str | Path, *, verification_extras: bool = False, verify_checksum: bool = True
) -> list[ElementSet]:
    """Every element set in the file at ``path`` (see :func:`parse_tles`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii", errors="strict")
    except UnicodeDecodeError as exc:
        raise TleError(
            f"{path} is not plain ASCII text (byte {exc.start}); a TLE file holds ASCII lines"
        ) from exc
    except OSError as exc:
        raise TleError(f"cannot read the TLE file {path}: {exc.strerror}") from exc
    return parse_tles(
        text,
        str(path),
        verification_extras=verification_extras,
        verify_checksum=verify_checksum,
    )


def _next_significant(lines: list[str], index: int) -> int | None:
    while index < len(lines):
        stripped = lines[index].strip()
        if stripped and not stripped.startswith("#"):
            return index
        index += 1
    return None


def _check_line(
    line: str,
    which: int,
    number: int,
    source: str,
    extras_allowed: bool,
    verify_checksum: bool,
) -> tuple[str, str]:
    """(the 69 columns, the text after them) after the layout and checksum checks."""
    body = line.rstrip()
    if len(body) < _LINE_COLUMNS:
        raise _bad_line(
            source,
            number,
            line,
            which,
            f"the line is {len(body)} characters long; a TLE line has {_LINE_COLUMNS} columns "
            f"(truncated?)",
            (len(body) + 1, _LINE_COLUMNS),
        )
    columns, extra = body[:_LINE_COLUMNS], body[_LINE_COLUMNS:]
    if extra and not extras_allowed:
        raise _bad_line(
            source,
            number,
            line,
            which,
            f"the line has {len(body)} characters; a TLE line ends at column {_LINE_COLUMNS} "
            f"and only whitespace may follow",
            (_LINE_COLUMNS + 1, len(body)),
        )
    for column in _BLANK_COLUMNS[which]:
        if columns[column - 1] != " ":
            raise _bad_line(
                source,
                number,
                line,
                which,
                f"column {column} holds {columns[column - 1]!r} where the layout has a blank "
                f"(are the fields shifted?)",
                (column, column),
            )
    for field in _LINE1_FIELDS if which == 1 else _LINE2_FIELDS:
        text = field.text(columns)
        if field.kind in ("line1", "line2"):
            if text != str(which):
                raise _bad_line(
                    source,
                    number,
                    line,
                    which,
                    f"the line number in column 1 is {text!r}; line {which} was expected",
                    (1, 1),
                )
            continue
        if field.kind == "checksum":
            if not text.isdigit():
                raise _bad_line(
                    source,
                    number,
                    line,
                    which,
                    f"the checksum in column 69 is {text!r}; a digit was expected",
                    (69, 69),
                )
            continue
        if not _PATTERNS[field.kind].match(text):
            raise _bad_line(
                source,
                number,
                line,
                which,
                f"the {field.name} in columns {field.first}-{field.last} reads {text!r}; "
                f"expected {_EXPECTED[field.kind]}",
                (field.first, field.last),
            )
    if verify_checksum:
        computed = tle_checksum(columns)
        if computed != int(columns[68]):
            raise _bad_line(
                source,
                number,
                line,
                which,
                f"the checksum is {computed}, the line's last digit says {columns[68]} (sum of "
                f"the digits in columns 1-68, each '-' counting 1, modulo 10)",
                (69, 69),
            )
    return columns, extra


def _satnum(text: str) -> int:
    text = text.strip()
    if text[0].isalpha():
        # Alpha-5: A=10 .. Z=33 with I and O skipped.
        letters = "ABCDEFGHJKLMNPQRSTUVWXYZ"
        return (letters.index(text[0]) + 10) * 10000 + int(text[1:])
    return int(text)


def _exponent_value(text: str) -> float:
    sign = -1.0 if text[0] == "-" else 1.0
    exponent = int(text[7]) * (-1 if text[6] == "-" else 1)
    return sign * float("0." + text[1:6]) * 10.0**exponent


def _int_or_zero(text: str) -> int:
    text = text.strip()
    return int(text) if text else 0


def _parse_pair(
    line1: str,
    line2: str,
    number1: int,
    number2: int,
    name: str | None,
    source: str,
    verification_extras: bool,
    verify_checksum: bool,
) -> ElementSet:
    c1, _ = _check_line(line1, 1, number1, source, False, verify_checksum)
    c2, extra = _check_line(line2, 2, number2, source, verification_extras, verify_checksum)
    satnum1, satnum2 = _satnum(c1[2:7]), _satnum(c2[2:7])
    if satnum1 != satnum2:
        raise _bad_line(
            source,
            number2,
            line2,
            2,
            f"line 2 is for satellite {c2[2:7].strip()} but its line 1 (line {number1}) is for "
            f"satellite {c1[2:7].strip()}",
            (3, 7),
        )

    year2 = int(c1[18:20])
    year = 2000 + year2 if year2 < 57 else 1900 + year2
    day_text = c1[20:32].strip()
    day_whole_text, _, day_digits = day_text.partition(".")
    day_whole = int(day_whole_text)
    days_in_year = 366 if (year % 4 == 0 and (year % 100 != 0 or year % 400 == 0)) else 365
    day_value = float(day_text)
    if not 1.0 <= day_value < days_in_year + 1:
        raise _bad_line(
            source,
            number1,
            line1,
            1,
            f"the epoch day of year is {day_text}; {year} has days 1 to {days_in_year}.99999999",
            (21, 32),
        )
    # The fraction of the day in nanoseconds, rounded in integers (8 decimals of a day are
    # steps of 864 us, so the usual epoch is exact).
    scale = 10 ** len(day_digits)
    fraction_ns = (2 * int(day_digits) * NS_PER_DAY + scale) // (2 * scale)
    day_start = np.datetime64(f"{year}-01-01", "D") + np.timedelta64(day_whole - 1, "D")
    label = day_start.astype("datetime64[ns]") + np.timedelta64(int(fraction_ns), "ns")
    epoch = Time.from_utc(label)
    jd_whole = _JD_UNIX_EPOCH + float(day_start.astype(np.int64))
    jd_fraction = fraction_ns / NS_PER_DAY

    values = {
        "inclination_deg": (float(c2[8:16]), 0.0, 180.0, (9, 16)),
        "raan_deg": (float(c2[17:25]), 0.0, 360.0, (18, 25)),
        "arg_perigee_deg": (float(c2[34:42]), 0.0, 360.0, (35, 42)),
        "mean_anomaly_deg": (float(c2[43:51]), 0.0, 360.0, (44, 51)),
    }
    for key, (value, low, high, columns) in values.items():
        if not low <= value <= high:
            raise _bad_line(
                source,
                number2,
                line2,
                2,
                f"the {key.removesuffix('_deg').replace('_', ' ')} is {value} deg; expected "
                f"{low:g} to {high:g} deg",
                columns,
            )
    mean_motion = float(c2[52:63])
    if not mean_motion > 0.0:
        raise _bad_line(
            source,
            number2,
            line2,
            2,
            f"the mean motion is {mean_motion} rev/day; it must be positive",
            (53, 63),
        )

    span = None
    if verification_extras:
        try:
            numbers = [float(x) for x in extra.split()]
        except ValueError:
            numbers = []
        if len(numbers) != 3:
            raise _bad_line(
                source,
                number2,
                line2,
                2,
                f"the verification extras after column 69 read {extra.strip()!r}; expected "
                f"three numbers: start, stop and step in minutes since epoch",
                (70, max(70, len(line2.rstrip()))),
            )
        span = (numbers[0], numbers[1], numbers[2])

    return ElementSet(
        satnum=satnum1,
        name=name,
        classification=c1[7],
        international_designator=c1[9:17].strip(),
        epoch=epoch,
        ndot_over_2_rev_day2=float(c1[33:43]),
        nddot_over_6_rev_day3=_exponent_value(c1[44:52]),
        bstar_per_earth_radius=_exponent_value(c1[53:61]),
        ephemeris_type=_int_or_zero(c1[62]),
        element_number=_int_or_zero(c1[64:68]),
        inclination_deg=values["inclination_deg"][0],
        raan_deg=values["raan_deg"][0],
        eccentricity=float("0." + c2[26:33]),
        arg_perigee_deg=values["arg_perigee_deg"][0],
        mean_anomaly_deg=values["mean_anomaly_deg"][0],
        mean_motion_rev_day=mean_motion,
        revolution_number=_int_or_zero(c2[63:68]),
        line1=c1,
        line2=c2,
        source=source,
        line_number=number1,
        epoch_jd=(jd_whole, jd_fraction),
        verification_span_min=span,
    )


# --------------------------------------------------------------------------------------------
# SGP4


def _check_opsmode(opsmode: str) -> None:
    if opsmode not in OPSMODES:
        raise OrbitError(
            f"the SGP4 operation mode must be 'a' (AFSPC) or 'i' (improved), got {opsmode!r}"
        )


def _run(sat: Satrec, jd_whole: np.ndarray, jd_fraction: np.ndarray):
    status, r, v = sat.sgp4_array(
        np.ascontiguousarray(jd_whole, dtype=float), np.ascontiguousarray(jd_fraction, dtype=float)
    )
    status = status.astype(np.int64)
    failed = status != 0
    r[failed] = np.nan
    v[failed] = np.nan
    return r, v, status


def sgp4_minutes(
    element_set: ElementSet, tsince_min, opsmode: str = "a"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SGP4 at ``tsince_min`` minutes since the element set's epoch (scalar or (N,)).

    Returns (r_teme_km, v_teme_km_s, status): shapes (N, 3), (N, 3), (N,); ``status`` is 0 or
    the SGP4 error code (1-6, :data:`SGP4_ERROR_MEANINGS`), and failed rows are NaN. This is the
    time axis of Vallado's verification output.
    """
    _check_opsmode(opsmode)
    minutes = np.atleast_1d(np.asarray(tsince_min, dtype=float))
    if minutes.ndim != 1 or not np.isfinite(minutes).all():
        raise OrbitError(
            f"tsince_min must be finite minutes, a scalar or a 1-D array; got shape {minutes.shape}"
        )
    sat = element_set.satrec(opsmode)
    # Whole days and the fraction apart, so long spans keep the fraction's precision.
    whole, fraction = np.divmod(minutes / _MINUTES_PER_DAY, 1.0)
    return _run(sat, sat.jdsatepoch + whole, sat.jdsatepochF + fraction)


def _time_rows(time: Time) -> Time:
    if not isinstance(time, Time):
        raise AttreconError(f"expected an attrecon Time, got {type(time).__name__}")
    return Time(np.atleast_1d(time.tai_ns))


class TleOrbit:
    """The orbit of one satellite from one or more element sets, propagated with SGP4.

    Rule: the state at time t comes from the latest set whose epoch is at or before t; a time
    before the first epoch uses the first set. Sets with equal epochs: the one read last wins.
    Expect a jump at each set's epoch, the difference between the two sets' predictions there
    (in low orbit usually below a few km; larger across a manoeuvre).
    """

    def __init__(self, element_sets: Iterable[ElementSet], *, opsmode: str = "a"):
        _check_opsmode(opsmode)
        sets = list(element_sets)
        if not sets:
            raise OrbitError("a TleOrbit needs at least one element set, got none")
        satnums = sorted({s.satnum for s in sets})
        if len(satnums) > 1:
            raise OrbitError(
                f"a TleOrbit follows one satellite, but the element sets are for satellites "
                f"{', '.join(map(str, satnums))}; select one (for example with satnum=)"
            )
        epochs = np.array([int(s.epoch.tai_ns) for s in sets], dtype=np.int64)
        order = np.argsort(epochs, kind="stable")
        # Keep, for each epoch, the set read last.
        keep = []
        for position, index in enumerate(order):
            if position + 1 < len(order) and epochs[order[position + 1]] == epochs[index]:
                continue
            keep.append(index)
        self._sets = tuple(sets[i] for i in keep)
        self._epochs_ns = epochs[keep]
        self.opsmode = opsmode
        self._satrecs = [s.satrec(opsmode) for s in self._sets]

    # ---- constructors ----------------------------------------------------------------------

    @classmethod
    def from_file(
        cls, path: str | Path, *, satnum: int | None = None, opsmode: str = "a"
    ) -> TleOrbit:
        """All element sets of one satellite from a TLE file (``satnum`` picks one satellite
        when the file holds several)."""
        sets = read_tle_file(path)
        return cls(_select_satellite(sets, satnum, str(path)), opsmode=opsmode)

    @classmethod
    def from_text(
        cls, text: str, *, satnum: int | None = None, opsmode: str = "a", source: str = "<text>"
    ) -> TleOrbit:
        """As :meth:`from_file`, from TLE text."""
        sets = parse_tles(text, source)
        return cls(_select_satellite(sets, satnum, source), opsmode=opsmode)

    # ---- properties ------------------------------------------------------------------------

    @property
    def element_sets(self) -> tuple[ElementSet, ...]:
        """The sets in epoch order (duplicates of an epoch removed)."""
        return self._sets

    @property
    def epochs(self) -> Time:
        return Time(self._epochs_ns.copy())

    @property
    def satnum(self) -> int:
        return self._sets[0].satnum

    @property
    def span(self) -> None:
        """None: SGP4 evaluates at any time (its accuracy degrades away from the epochs)."""
        return None

    # ---- evaluation ------------------------------------------------------------------------

    def set_index(self, time: Time) -> np.ndarray:
        """Index into :attr:`element_sets` of the set that serves each time, shape (N,)."""
        t = _time_rows(time)
        index = np.searchsorted(self._epochs_ns, t.tai_ns, side="right") - 1
        return np.clip(index, 0, None)

    def state_teme_status(self, time: Time) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(r_teme_km (N, 3), v_teme_km_s (N, 3), status (N,)) with status 0 or the SGP4 error
        code, failed rows NaN; never raises for an SGP4 failure."""
        t = _time_rows(time)
        index = self.set_index(t)
        jd_whole, jd_fraction = t.utc_jd()
        jd_whole = np.atleast_1d(jd_whole)
        jd_fraction = np.atleast_1d(jd_fraction)
        count = t.shape[0]
        r = np.empty((count, 3))
        v = np.empty((count, 3))
        status = np.zeros(count, dtype=np.int64)
        for k in np.unique(index):
            rows = index == k
            r[rows], v[rows], status[rows] = _run(
                self._satrecs[k], jd_whole[rows], jd_fraction[rows]
            )
        return r, v, status

    def state_teme(self, time: Time) -> tuple[np.ndarray, np.ndarray]:
        """TEME position [km] and velocity [km/s]: (3,) each for a scalar time, else (N, 3).
        Raises OrbitError if SGP4 fails at any of the times."""
        r, v, status = self.state_teme_status(time)
        self._raise_on_failure(_time_rows(time), status)
        if time.is_scalar:
            return r[0], v[0]
        return r, v

    def state_gcrs(self, time: Time, eop=None) -> tuple[np.ndarray, np.ndarray]:
        """GCRS position [km] and velocity [km/s] (TEME rotated by :func:`frames.teme_to_gcrs`;
        ``eop`` as there)."""
        from attrecon import frames

        r, v = self.state_teme(time)
        return frames.teme_to_gcrs(time, r, v, eop=eop)

    def _raise_on_failure(self, t: Time, status: np.ndarray) -> None:
        failed = np.flatnonzero(status)
        if failed.size == 0:
            return
        first = int(failed[0])
        element_set = self._sets[int(self.set_index(t[first])[0])]
        code = int(status[first])
        minutes = (t[first] - element_set.epoch) / 60.0
        more = (
            f" SGP4 failed at {failed.size - 1} more of the {status.size} times."
            if failed.size > 1
            else ""
        )
        raise OrbitError(
            f"SGP4 failed for satellite {element_set.label} at {t[first].utc_iso()}, "
            f"{minutes:.3f} min from the epoch {element_set.epoch.utc_iso()} of the element set "
            f"{element_set.origin}: error {code}, "
            f"{SGP4_ERROR_MEANINGS.get(code, 'an unknown error code')}.{more}"
        )


def _select_satellite(sets: list[ElementSet], satnum: int | None, source: str):
    if not sets:
        raise TleError(f"{source} holds no element sets")
    if satnum is None:
        return sets
    chosen = [s for s in sets if s.satnum == satnum]
    if not chosen:
        found = ", ".join(str(n) for n in sorted({s.satnum for s in sets}))
        raise TleError(f"{source} holds no element set for satellite {satnum}; it has {found}")
    return chosen
