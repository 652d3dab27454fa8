"""CCSDS Orbit Mean-Elements Messages (OMM, CCSDS 502.0-B-3) holding SGP4 element sets.

An OMM carries the same mean elements as a two-line element set, as named fields instead of
columns. The tracking network serves them in four layouts, and one file may hold many sets:

``KVN``
    ``KEY = VALUE`` lines, each message opening with ``CCSDS_OMM_VERS``; several messages may
    follow one another in one file. ``COMMENT`` lines and units in brackets are ignored.
``XML``
    an ``<ndm>`` (or a lone ``<omm>``) whose ``<segment>`` elements each hold one set, read by
    ``sgp4.omm.parse_xml``.
``JSON``
    a list of objects (or one object) with the OMM field names as keys.
``CSV``
    a header line of OMM field names, one set per row, read by ``sgp4.omm.parse_csv``.

Each set becomes an :class:`~attrecon.orbit.tle.ElementSet`, so an OMM and the TLE of the same
elements give identical SGP4 states (the same initialisation, WGS-72, the exact epoch). Fields
SGP4 needs are required (:data:`REQUIRED_FIELDS`); the others default as a TLE's blanks do.
Where the message states them, ``MEAN_ELEMENT_THEORY`` must be SGP4, ``REF_FRAME`` TEME,
``CENTER_NAME`` EARTH and ``TIME_SYSTEM`` UTC.
"""

from __future__ import annotations

import csv
import io
import json
import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
from sgp4 import omm as sgp4_omm

from attrecon.errors import AttreconError, TleError
from attrecon.orbit.tle import ElementSet
from attrecon.times import NS_PER_DAY, Time

#: The fields SGP4 needs: a set without one of them cannot be propagated.
REQUIRED_FIELDS = (
    "EPOCH",
    "MEAN_MOTION",
    "ECCENTRICITY",
    "INCLINATION",
    "RA_OF_ASC_NODE",
    "ARG_OF_PERICENTER",
    "MEAN_ANOMALY",
    "NORAD_CAT_ID",
    "BSTAR",
    "MEAN_MOTION_DOT",
    "MEAN_MOTION_DDOT",
)
#: Values a message must have where it states the field at all.
_STATED_VALUES = {
    "MEAN_ELEMENT_THEORY": ("SGP4",),
    "REF_FRAME": ("TEME",),
    "CENTER_NAME": ("EARTH",),
    "TIME_SYSTEM": ("UTC",),
}
_JD_UNIX_EPOCH = 2440587.5
_KVN_LINE = re.compile(r"^([A-Z][A-Z0-9_]*)\s*=\s*(.*?)\s*(?:\[[^\]]*\])?\s*$")
_OBJECT_ID = re.compile(r"^\d{2}(\d{2})-(\d{3}[A-Z]{0,3})$")


def omm_layout(text: str) -> str | None:
    """``"kvn"``, ``"xml"``, ``"json"`` or ``"csv"`` when ``text`` looks like an OMM in that
    layout, else None."""
    head = text.lstrip("\ufeff \t\r\n")[:4000]
    if head.startswith("CCSDS_OMM_VERS") or re.search(r"^\s*CCSDS_OMM_VERS\s*=", head, re.M):
        return "kvn"
    if head.startswith("<") and "<omm" in head.lower():
        return "xml"
    if head.startswith(("[", "{")) and '"NORAD_CAT_ID"' in head:
        return "json"
    first = head.splitlines()[0] if head else ""
    if "NORAD_CAT_ID" in first.split(",") and "EPOCH" in first.split(","):
        return "csv"
    return None


def parse_omm(text: str, source: str = "<text>") -> list[ElementSet]:
    """Every element set of an OMM file's text, in the order read."""
    layout = omm_layout(text)
    if layout is None:
        raise TleError(
            f"{source} is not an OMM in a layout this reader knows (KVN opening with "
            f"CCSDS_OMM_VERS, XML with <omm>, JSON objects or CSV with NORAD_CAT_ID and EPOCH)"
        )
    try:
        if layout == "kvn":
            records = _kvn_records(text, source)
        elif layout == "xml":
            records = [
                (fields, 0)
                for fields in sgp4_omm.parse_xml(io.StringIO(_without_namespaces(text, source)))
            ]
        elif layout == "json":
            records = _json_records(text, source)
        else:
            # Line numbers: the header is line 1 and each row one line.
            records = [
                (row, number)
                for number, row in enumerate(sgp4_omm.parse_csv(io.StringIO(text)), start=2)
            ]
    except (ElementTree.ParseError, csv.Error, AttributeError) as exc:
        raise TleError(f"{source} is not a readable OMM ({layout.upper()}): {exc}") from exc
    if not records:
        raise TleError(f"{source} holds no OMM element set")
    return [
        _element_set(fields, source, ordinal, line)
        for ordinal, (fields, line) in enumerate(records, start=1)
    ]


def read_omm_file(path: str | Path) -> list[ElementSet]:
    """Every element set of the OMM file at ``path`` (see :func:`parse_omm`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise TleError(f"{path} is not UTF-8 text (byte {exc.start}); an OMM is text") from exc
    except OSError as exc:
        raise AttreconError(f"cannot read the OMM file {path}: {exc.strerror}") from exc
    return parse_omm(text, str(path))


# --------------------------------------------------------------------------------------------
# Layouts


def _kvn_records(text: str, source: str) -> list[tuple[dict, int]]:
    records: list[tuple[dict, int]] = []
    fields: dict | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("COMMENT"):
            continue
        match = _KVN_LINE.match(line)
        if not match:
            raise TleError(f"{source}, line {number}: {line!r} is not a KEY = VALUE line")
        key, value = match.groups()
        if key == "CCSDS_OMM_VERS":
            fields = {}
            records.append((fields, number))
        elif fields is None:
            raise TleError(f"{source}, line {number}: the message must open with CCSDS_OMM_VERS")
        if key in fields:
            raise TleError(f"{source}, line {number}: {key} is given twice in one message")
        fields[key] = value
    return records


def _json_records(text: str, source: str) -> list[tuple[dict, int]]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TleError(f"{source} is not readable JSON: {exc}") from exc
    data = [data] if isinstance(data, dict) else data
    if not isinstance(data, list) or not all(isinstance(item, dict) for item in data):
        raise TleError(f"{source}: an OMM in JSON is a list of objects with the OMM field names")
    # Numbers as the text a KVN or CSV file would hold (repr is the shortest exact form).
    return [
        ({k: v if isinstance(v, str) else repr(v) for k, v in item.items() if v is not None}, 0)
        for item in data
    ]


def _without_namespaces(text: str, source: str) -> str:
    """The XML with namespace prefixes and declarations removed: ``sgp4.omm.parse_xml`` finds
    elements by their plain names, and a default namespace would hide them."""
    root = ElementTree.fromstring(text)
    for element in root.iter():
        if isinstance(element.tag, str) and element.tag.startswith("{"):
            element.tag = element.tag.split("}", 1)[1]
    if not root.findall(".//segment"):
        raise TleError(f"{source}: the OMM XML has no <segment> element")
    return ElementTree.tostring(root, encoding="unicode")


# --------------------------------------------------------------------------------------------
# Fields to an element set


def _element_set(fields: dict, source: str, ordinal: int, line: int) -> ElementSet:
    fields = {key: ("" if value is None else str(value).strip()) for key, value in fields.items()}
    name = fields.get("OBJECT_NAME") or None
    where = f"{source}, line {line}" if line else f"{source}, element set {ordinal}"
    label = f"{where} ({name})" if name else where
    missing = [key for key in REQUIRED_FIELDS if not fields.get(key)]
    if missing:
        raise TleError(
            f"{label}: the OMM lacks {', '.join(missing)}; SGP4 needs {', '.join(REQUIRED_FIELDS)}"
        )
    for key, allowed in _STATED_VALUES.items():
        value = fields.get(key, "").upper()
        if value and value not in allowed:
            raise TleError(f"{label}: {key} is {value}; this reader takes {allowed[0]} only")

    def number(key: str, low: float = -np.inf, high: float = np.inf) -> float:
        try:
            value = float(fields[key])
        except ValueError:
            raise TleError(f"{label}: {key} reads {fields[key]!r}, not a number") from None
        if not (np.isfinite(value) and low <= value <= high):
            raise TleError(f"{label}: {key} is {value:g}; expected {low:g} to {high:g}")
        return value

    def integer(key: str, default: int = 0) -> int:
        text = fields.get(key, "")
        if not text:
            return default
        try:
            return int(text)
        except ValueError:
            raise TleError(f"{label}: {key} reads {text!r}, not a whole number") from None

    try:
        epoch = Time.from_utc(fields["EPOCH"])
    except AttreconError as exc:
        raise TleError(f"{label}: the EPOCH {fields['EPOCH']!r} is not a UTC time ({exc})") from exc
    # SGP4's epoch as the TLE reader gives it: the Julian date of 0 h UTC and the day's fraction.
    label_ns = int(epoch.utc_datetime64().astype("datetime64[ns]").astype(np.int64))
    day, in_day_ns = divmod(label_ns, NS_PER_DAY)
    mean_motion = number("MEAN_MOTION", 0.0)
    if mean_motion <= 0.0:
        raise TleError(f"{label}: MEAN_MOTION is {mean_motion:g} rev/day; it must be positive")
    satnum = integer("NORAD_CAT_ID")
    object_id = fields.get("OBJECT_ID", "")
    designator = _OBJECT_ID.match(object_id)
    return ElementSet(
        satnum=satnum,
        name=name,
        classification=(fields.get("CLASSIFICATION_TYPE") or "U")[:1],
        international_designator="".join(designator.groups()) if designator else object_id,
        epoch=epoch,
        ndot_over_2_rev_day2=number("MEAN_MOTION_DOT"),
        nddot_over_6_rev_day3=number("MEAN_MOTION_DDOT"),
        bstar_per_earth_radius=number("BSTAR"),
        ephemeris_type=integer("EPHEMERIS_TYPE"),
        element_number=integer("ELEMENT_SET_NO"),
        inclination_deg=number("INCLINATION", 0.0, 180.0),
        raan_deg=number("RA_OF_ASC_NODE", 0.0, 360.0),
        eccentricity=number("ECCENTRICITY", 0.0, 0.999999),
        arg_perigee_deg=number("ARG_OF_PERICENTER", 0.0, 360.0),
        mean_anomaly_deg=number("MEAN_ANOMALY", 0.0, 360.0),
        mean_motion_rev_day=mean_motion,
        revolution_number=integer("REV_AT_EPOCH"),
        line1="",
        line2="",
        source=where if not line else source,
        line_number=line,
        epoch_jd=(_JD_UNIX_EPOCH + float(day), in_day_ns / NS_PER_DAY),
    )
