"""Orbit sources: SGP4 from two-line element sets or CCSDS OMMs, or a CCSDS OEM ephemeris.

Both kinds offer the same interface (:class:`Orbit`): ``state_gcrs(time, eop=None)`` returns
GCRS position [km] and velocity [km/s], and ``span`` is the (start, stop) pair of times the
source covers, or None when it is unbounded (SGP4). :func:`load_orbit` opens either from a file.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from attrecon.errors import AttreconError
from attrecon.orbit.oem import OemMessage, OemOrbit, OemSegment, parse_oem, read_oem_file
from attrecon.orbit.omm import omm_layout, parse_omm, read_omm_file
from attrecon.orbit.tle import (
    SGP4_ERROR_MEANINGS,
    ElementSet,
    TleOrbit,
    _select_satellite,
    parse_tles,
    read_tle_file,
    sgp4_minutes,
    tle_checksum,
)
from attrecon.times import Time

__all__ = [
    "SGP4_ERROR_MEANINGS",
    "ElementSet",
    "OemMessage",
    "OemOrbit",
    "OemSegment",
    "Orbit",
    "TleOrbit",
    "load_orbit",
    "orbit_object",
    "parse_oem",
    "parse_omm",
    "parse_tles",
    "read_oem_file",
    "read_omm_file",
    "read_tle_file",
    "sgp4_minutes",
    "tle_checksum",
]

_OEM_SUFFIXES = (".oem",)
_OMM_SUFFIXES = (".omm",)
_TLE_SUFFIXES = (".tle", ".3le", ".2le")


@runtime_checkable
class Orbit(Protocol):
    """What the rest of attrecon needs from an orbit source."""

    def state_gcrs(self, time: Time, eop=None) -> tuple[np.ndarray, np.ndarray]: ...

    @property
    def span(self) -> tuple[Time, Time] | None: ...


def load_orbit(path: str | Path, *, satnum: int | None = None) -> TleOrbit | OemOrbit:
    """Open a TLE file, a CCSDS OMM (KVN, XML, JSON or CSV) or a CCSDS OEM (KVN) as an orbit
    source.

    The content decides: a file whose first significant line starts with ``CCSDS_OEM_VERS`` is
    an OEM, one that :func:`~attrecon.orbit.omm.omm_layout` recognises an OMM, one with TLE
    lines (``1 ...`` / ``2 ...``) a TLE file; the extension (``.oem``, ``.omm``, ``.tle``,
    ``.3le``) is used only when the content says none of these. TLE and OMM element sets give a
    :class:`TleOrbit`; ``satnum`` picks one satellite from a file holding several.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise AttreconError(f"cannot read the orbit file {path}: {exc.strerror}") from exc
    kind = _sniff(text) or _by_suffix(path)
    if kind == "oem":
        if satnum is not None:
            raise AttreconError(f"{path} is an OEM; satnum= applies only to TLE files")
        return OemOrbit(parse_oem(text, str(path)))
    if kind == "omm":
        return TleOrbit(_select_satellite(parse_omm(text, str(path)), satnum, str(path)))
    if kind == "tle":
        return TleOrbit.from_file(path, satnum=satnum)
    raise AttreconError(
        f"{path} is neither a TLE file (lines '1 ...' and '2 ...'), nor a CCSDS OMM (KVN, XML, "
        f"JSON or CSV with the OMM field names), nor a CCSDS OEM in KVN layout (first line "
        f"CCSDS_OEM_VERS = ...)"
    )


#: A COSPAR international designator as CCSDS messages write it: launch year, launch number
#: of the year, piece (CCSDS 502.0-B-3 and 504.0-B-2 recommend it for OBJECT_ID).
_DESIGNATOR = re.compile(r"^(\d{4})-(\d{3})([A-Z]{1,3})$")
#: The same in a TLE's columns 10-17: two-digit year (57-99 for 1957-1999, 00-56 for
#: 2000-2056, the catalogue's convention), launch number, piece.
_TLE_DESIGNATOR = re.compile(r"^(\d{2})(\d{3})([A-Z]{1,3})$")


def orbit_object(orbit) -> dict[str, str | int | None]:
    """What the orbit source says of the object it follows, for product headers:
    ``object_name`` (the TLE's name line, the OEM's OBJECT_NAME), ``object_id`` (the
    international designator ``YYYY-NNNP`` of the TLE, the OEM's OBJECT_ID; else the TLE's
    catalogue number) and ``catalogue_number`` (TLE only); None where it says nothing."""
    sets = getattr(orbit, "element_sets", None)
    if sets:
        first = sets[0]
        found = _TLE_DESIGNATOR.match(first.international_designator.strip())
        designator = None
        if found:
            year, launch, piece = found.groups()
            century = "19" if int(year) >= 57 else "20"
            designator = f"{century}{year}-{launch}{piece}"
        return {
            "object_name": first.name or None,
            "object_id": designator or str(first.satnum),
            "catalogue_number": first.satnum,
        }
    message = getattr(orbit, "message", None)
    if message is not None and message.segments:
        metadata = message.segments[0].metadata
        return {
            "object_name": metadata.get("OBJECT_NAME") or None,
            "object_id": metadata.get("OBJECT_ID") or None,
            "catalogue_number": None,
        }
    return {"object_name": None, "object_id": None, "catalogue_number": None}


def _sniff(text: str) -> str | None:
    if omm_layout(text):
        return "omm"
    # The first few significant lines decide (a TLE file may open with a name line).
    significant = 0
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("CCSDS_OEM_VERS"):
            return "oem"
        if line.startswith("<"):
            return "oem" if "<oem" in text[:2000].lower() else None
        if raw.startswith(("1 ", "2 ")):
            return "tle"
        significant += 1
        if significant == 3:
            break
    return None


def _by_suffix(path: Path) -> str | None:
    suffix = path.suffix.lower()
    if suffix in _OEM_SUFFIXES:
        return "oem"
    if suffix in _OMM_SUFFIXES:
        return "omm"
    if suffix in _TLE_SUFFIXES:
        return "tle"
    return None
