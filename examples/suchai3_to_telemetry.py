"""Convert SUCHAI-3 on-board telemetry (SPEL, University of Chile) to attrecon's telemetry table.

Usage::

    python examples/suchai3_to_telemetry.py INPUT.csv OUTPUT.csv

INPUT.csv is the layout of the SPEL "Experimental-Attitude-Dataset" on-board computer tables
(one row a second): ``sat_index``, ``timestamp`` (Unix seconds), ``acc_x``, ``acc_y``,
``acc_z`` (despite the names, gyro rates in deg/s), ``mag_x``, ``mag_y``, ``mag_z`` (the
magnetometer, raw, in mG = 100 nT) and ``sun2``, ``sun3``, ``sun4`` (photodiode coarse sun
sensors, mA), the columns in any order.

OUTPUT.csv (or .parquet) is attrecon's telemetry table (docs/telemetry.md): per reading one
``mag`` row, ``mag_x_nT`` ... in the magnetometer's own axes, raw (uncalibrated: its bias is
about 110 000 nT, so the spacecraft file must widen ``magnetometer.raw_field_range_nT``; see
docs/suchai3.md), one ``gyro`` row, ``gyro_x_rad_s`` ... in the gyro's axes, and three ``css``
rows, photodiodes 1, 2 and 3 for the columns ``sun2``, ``sun3`` and ``sun4``
(``css_current_mA``).

The time stamps are Unix seconds, which count no leap second: each is the UTC second it names.
Rows are written in time order (the upstream tables join downlinks out of order); a row whose
time stamp is not a whole number of seconds is left out and counted, and a reading that is not
a number is written as an empty cell, for the telemetry reader to drop and count.
"""

from __future__ import annotations

import csv
import datetime
import sys
from pathlib import Path

import numpy as np

from attrecon.errors import AttreconError
from attrecon.telemetry import Telemetry, write_telemetry
from attrecon.times import Time

NT_PER_MG = 100.0
RAD_PER_DEG = np.pi / 180.0
MAG_COLUMNS = ("mag_x", "mag_y", "mag_z")
GYRO_COLUMNS = ("acc_x", "acc_y", "acc_z")
CSS_COLUMNS = ("sun2", "sun3", "sun4")
REQUIRED = ("sat_index", "timestamp", *GYRO_COLUMNS, *MAG_COLUMNS, *CSS_COLUMNS)


def _number(cell: str) -> float:
    try:
        return float(cell)
    except (TypeError, ValueError):
        return float("nan")


def _unix_utc(seconds: int) -> str:
    return datetime.datetime.fromtimestamp(seconds, datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def read_suchai3(path: Path) -> tuple[dict[str, np.ndarray], int]:
    """The table's columns in time order, and how many rows had no usable time stamp."""
    with path.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        missing = [name for name in REQUIRED if name not in (reader.fieldnames or ())]
        if missing:
            raise AttreconError(
                f"{path} has no {missing[0]} column; a SUCHAI-3 table has {', '.join(REQUIRED)}"
            )
        rows = list(reader)
    stamps = np.array([_number(row["timestamp"]) for row in rows])
    whole = np.isfinite(stamps) & (stamps == np.round(stamps)) & (stamps > 0)
    order = np.flatnonzero(whole)[np.argsort(stamps[whole], kind="stable")]
    columns = {name: np.array([_number(rows[i][name]) for i in order]) for name in REQUIRED}
    return columns, int(np.sum(~whole))


def convert(input_path: Path, output_path: Path) -> list[str]:
    """Write the telemetry table and its side file; the lines to print."""
    columns, unreadable = read_suchai3(input_path)
    if len(columns["timestamp"]) == 0:
        raise AttreconError(f"{input_path} holds no row with a readable time stamp")
    time = Time.from_utc([_unix_utc(int(s)) for s in columns["timestamp"]])
    telemetry = Telemetry.empty()
    telemetry.mag_time = time
    telemetry.mag_sensor_nT = NT_PER_MG * np.column_stack([columns[c] for c in MAG_COLUMNS])
    telemetry.gyro_time = time
    telemetry.gyro_rad_s = RAD_PER_DEG * np.column_stack([columns[c] for c in GYRO_COLUMNS])
    n = len(time)
    telemetry.css_time = Time(np.repeat(time.tai_ns, len(CSS_COLUMNS)))
    telemetry.css_diode = np.tile(np.arange(1, len(CSS_COLUMNS) + 1), n)
    telemetry.css_current_mA = np.column_stack([columns[c] for c in CSS_COLUMNS]).reshape(-1)
    write_telemetry(output_path, telemetry)
    lines = [
        f"wrote     {n} magnetometer, {n} gyro and {len(CSS_COLUMNS) * n} photodiode rows to "
        f"{output_path}, {time[0].utc_iso(0)} .. {time[-1].utc_iso(0)}",
    ]
    if unreadable:
        lines.append(f"skipped   {unreadable} rows without a whole-second time stamp")
    return lines


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.split("\n\n")[1].strip(), file=sys.stderr)
        return 2
    input_path, output_path = Path(argv[0]), Path(argv[1])
    try:
        if not input_path.is_file():
            raise AttreconError(f"the SUCHAI-3 table {input_path} does not exist")
        print("\n".join(convert(input_path, output_path)))
    except AttreconError as exc:
        print(f"suchai3_to_telemetry: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"suchai3_to_telemetry: error: {exc.strerror}: {exc.filename}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
