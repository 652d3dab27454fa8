"""Clock correlation: the spacecraft clock's readings to UTC.

The ground station's correlation table pairs readings of the on-board clock with the UTC of
the same instants and states the clock's drift at each. A CSV file, one entry a line:

``sclk_s``
    the on-board clock's reading, seconds (decimal, read exactly);
``utc``
    the UTC of that instant, ISO 8601;
``drift_s_per_s``
    the clock's rate error there: seconds of ground time elapsed per on-board second, minus
    one (``2e-6`` when the on-board clock loses 2 us a second).

Entries must increase in both clock and UTC. Between two entries the time is the cubic Hermite
interpolant of their UTC instants and rates (exact for a clock whose drift changes linearly);
before the first and after the last entry it follows that entry's rate. The interpolation runs
on TAI: the on-board clock counts uniform seconds, so a leap second between entries is one
more UTC second elapsed, and its label comes out as 23:59:60 through :class:`Time`.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from attrecon.errors import AttreconError, ConfigError
from attrecon.times import NS_PER_S, Time

COLUMNS = ("sclk_s", "utc", "drift_s_per_s")
#: A clock whose rate is off by more than this is no clock (or a drift given in ppm).
MAX_DRIFT_S_PER_S = 1e-3


@dataclass(frozen=True)
class ClockCorrelation:
    sclk_ns: np.ndarray
    """On-board clock readings of the entries, integer nanoseconds."""
    tai_ns: np.ndarray
    """The same instants as TAI nanoseconds (:class:`Time`)."""
    drift_s_per_s: np.ndarray
    source: str

    def time_of(self, coarse, fraction) -> Time:
        """The instants of on-board clock readings given as whole seconds (integers) and the
        fraction of a second (floats in [0, 1))."""
        coarse = np.asarray(coarse, dtype=np.int64)
        fraction = np.asarray(fraction, dtype=float)
        reading_ns = coarse * NS_PER_S
        k = np.searchsorted(self.sclk_ns, reading_ns, side="right") - 1
        inside = (k >= 0) & (k < len(self.sclk_ns) - 1)
        base = np.clip(k, 0, None)
        # Seconds since the entry, the fraction added apart to keep its precision.
        since_s = (reading_ns - self.sclk_ns[base]) / NS_PER_S + fraction
        rate = 1.0 + self.drift_s_per_s
        offset_s = since_s * rate[base]
        if inside.any():
            i = base[inside]
            h = (self.sclk_ns[i + 1] - self.sclk_ns[i]) / NS_PER_S
            y1 = (self.tai_ns[i + 1] - self.tai_ns[i]) / NS_PER_S
            x = since_s[inside] / h
            h10 = x * (1.0 - x) ** 2
            h01 = x * x * (3.0 - 2.0 * x)
            h11 = x * x * (x - 1.0)
            offset_s[inside] = h10 * h * rate[i] + h01 * y1 + h11 * h * rate[i + 1]
        return Time(self.tai_ns[base] + np.round(offset_s * NS_PER_S).astype(np.int64))


def read_clock_correlation(path: str | Path) -> ClockCorrelation:
    """The correlation table in the CSV file at ``path`` (lines starting with ``#`` skipped);
    ConfigError naming the line for a bad entry or entries out of order."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"the clock correlation table {path} does not exist")
    lines = [
        (number, line)
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise ConfigError(f"{path} holds no clock correlation entry")
    rows = csv.reader([line for _, line in lines])
    header = [name.strip() for name in next(rows)]
    if sorted(header) != sorted(COLUMNS):
        raise ConfigError(
            f"{path}, line {lines[0][0]}: the columns are {', '.join(header)}; a clock "
            f"correlation table has {', '.join(COLUMNS)}"
        )
    sclk_ns, tai_ns, drift = [], [], []
    for (number, _), cells in zip(lines[1:], rows, strict=True):
        where = f"{path}, line {number}"
        if len(cells) != len(COLUMNS):
            raise ConfigError(f"{where}: {len(cells)} fields, expected {len(COLUMNS)}")
        cell = dict(zip(header, (c.strip() for c in cells), strict=True))
        try:
            reading = Decimal(cell["sclk_s"])
            rate_error = float(cell["drift_s_per_s"])
        except (InvalidOperation, ValueError):
            raise ConfigError(
                f"{where}: sclk_s {cell['sclk_s']!r} and drift_s_per_s "
                f"{cell['drift_s_per_s']!r} must be numbers"
            ) from None
        if not reading.is_finite() or reading < 0:
            raise ConfigError(f"{where}: sclk_s {cell['sclk_s']} is not a clock reading")
        if not (np.isfinite(rate_error) and abs(rate_error) <= MAX_DRIFT_S_PER_S):
            raise ConfigError(
                f"{where}: drift_s_per_s {cell['drift_s_per_s']} is beyond "
                f"{MAX_DRIFT_S_PER_S:g}; it is in seconds per second (2 ppm is 2e-6)"
            )
        try:
            instant = int(Time.from_utc(cell["utc"]).tai_ns)
        except AttreconError as exc:
            raise ConfigError(f"{where}: utc {cell['utc']!r} is not a UTC time ({exc})") from exc
        if sclk_ns and not (int(reading * NS_PER_S) > sclk_ns[-1] and instant > tai_ns[-1]):
            raise ConfigError(
                f"{where}: the entry (sclk_s {cell['sclk_s']}, utc {cell['utc']}) does not "
                f"follow the one before it; entries must increase in both clock and UTC"
            )
        sclk_ns.append(int(reading * NS_PER_S))
        tai_ns.append(instant)
        drift.append(rate_error)
    if not sclk_ns:
        raise ConfigError(f"{path} holds no clock correlation entry, only its header")
    return ClockCorrelation(
        np.array(sclk_ns, dtype=np.int64),
        np.array(tai_ns, dtype=np.int64),
        np.array(drift),
        str(path),
    )


def write_clock_correlation(path: str | Path, clock: ClockCorrelation, comment: str) -> None:
    """The table as :func:`read_clock_correlation` reads it."""
    lines = [f"# {line}" for line in comment.splitlines()] + [",".join(COLUMNS)]
    utc = Time(clock.tai_ns).utc_iso(9)
    for reading, instant, rate_error in zip(clock.sclk_ns, utc, clock.drift_s_per_s, strict=True):
        whole, part = divmod(int(reading), NS_PER_S)
        lines.append(f"{whole}.{part:09d},{instant},{float(rate_error)!r}")
    Path(path).write_text("\n".join(lines) + "\n")
