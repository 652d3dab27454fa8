"""Coverage-guided fuzzing of the telemetry reader with atheris (libFuzzer for Python).

Each input is one telemetry file: Parquet when it starts with Parquet's magic ``PAR1``, CSV
otherwise, as the reader itself decides by the file's suffix. The reader must return clean
measurements or raise a TelemetryError (an AttreconError): any other exception, and any
warning but an AttreconWarning (numpy computing with what is not a number, a library's guess
about a format; made errors here), is a finding, which libFuzzer saves as ``crash-*`` under
``-artifact_prefix``.

    .venv/bin/pip install -r benchmarks/fuzz/requirements.txt
    .venv/bin/python benchmarks/fuzz/fuzz_telemetry.py -max_total_time=600 -timeout=30 \\
        -artifact_prefix=/tmp/fuzz-telemetry/ /tmp/fuzz-telemetry/corpus \\
        benchmarks/fuzz/corpus/telemetry

libFuzzer adds what it finds to the first folder given, so the kept seeds come second.
``python benchmarks/fuzz/fuzz_telemetry.py FILE`` runs one input (a saved crash) once.
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

import atheris
import numpy as np

with atheris.instrument_imports(include=["attrecon"]):
    from attrecon.errors import AttreconError, AttreconWarning
    from attrecon.telemetry import read_telemetry

PARQUET_MAGIC = b"PAR1"
# One folder for the run: the input is written to the same two names again and again.
_FOLDER = Path(
    tempfile.mkdtemp(prefix="attrecon-fuzz-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
)


def check(data: bytes) -> None:
    path = _FOLDER / ("telemetry.parquet" if data.startswith(PARQUET_MAGIC) else "telemetry.csv")
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", AttreconWarning)
        try:
            telemetry = read_telemetry(path)
        except AttreconError:
            return
    # What comes back is usable as it is: sorted distinct times, finite values.
    for times, values in (
        (telemetry.sun_time, telemetry.sun_alpha_deg),
        (telemetry.sun_time, telemetry.sun_beta_deg),
        (telemetry.mag_time, telemetry.mag_sensor_nT),
        (telemetry.horizon_time, telemetry.horizon_earth_in),
        (telemetry.coil_time, telemetry.coil_dipole_body_A_m2),
    ):
        if len(times) != len(values) or not np.all(np.diff(times.tai_ns) > 0):
            raise AssertionError("times out of order or not one per value")
        if not np.all(np.isfinite(np.asarray(values, dtype=float))):
            raise AssertionError("a value that is not a finite number")


def main() -> None:
    atheris.Setup(sys.argv, check)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
