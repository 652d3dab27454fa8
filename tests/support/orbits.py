"""An orbit sampled into a CCSDS OEM, for the tests that read orbits from one."""

from pathlib import Path

import numpy as np

from attrecon.times import Time

OEM_STEP_S = 60.0


def write_oem(
    path: Path, orbit, first: Time, last: Time, name: str, object_id: str, step_s=OEM_STEP_S
) -> None:
    """``orbit`` sampled every ``step_s`` from ``first`` to ``last``, both included, as an OEM
    in GCRF."""
    times = Time(np.unique(np.append(Time.grid(first, last, step_s).tai_ns, last.tai_ns)))
    r, v = orbit.state_gcrs(times)
    stamps = [s.rstrip("Z") for s in times.utc_iso(6)]
    lines = [
        "CCSDS_OEM_VERS = 2.0",
        "CREATION_DATE = 2024-01-01T00:00:00",
        "ORIGINATOR = attrecon tests",
        "META_START",
        f"OBJECT_NAME = {name}",
        f"OBJECT_ID = {object_id}",
        "CENTER_NAME = EARTH",
        "REF_FRAME = GCRF",
        "TIME_SYSTEM = UTC",
        f"START_TIME = {stamps[0]}",
        f"STOP_TIME = {stamps[-1]}",
        "META_STOP",
        *(
            f"{s} {' '.join(f'{x:.9f}' for x in rr)} {' '.join(f'{x:.12f}' for x in vv)}"
            for s, rr, vv in zip(stamps, r, v, strict=True)
        ),
    ]
    path.write_text("\n".join(lines) + "\n")
