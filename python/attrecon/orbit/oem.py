"""CCSDS Orbit Ephemeris Messages (OEM, CCSDS 502.0-B-3), KVN layout, as an orbit source.

Reading (:func:`parse_oem`, :func:`read_oem_file`)
    Versions 1.0, 2.0 and 3.0 of the keyword = value (KVN) layout: the header
    (``CCSDS_OEM_VERS``, ``CREATION_DATE``, ``ORIGINATOR`` and the version 3 keys), then one or
    more segments, each a ``META_START`` ... ``META_STOP`` block followed by data lines
    ``epoch x y z vx vy vz [ax ay az]`` (km, km/s, km/s^2). ``COMMENT`` lines are kept; covariance
    blocks (``COVARIANCE_START`` ... ``COVARIANCE_STOP``) are skipped. Epochs are read on the
    segment's ``TIME_SYSTEM``: UTC, TAI, TT or GPS (GPS = TAI - 19 s); any other raises. The XML
    layout is not read.

Orbit (:class:`OemOrbit`)
    ``state_gcrs(time)`` interpolates within the segment that holds the time, then rotates to
    GCRS. Interpolation is Hermite on position and velocity for every file, whatever its
    ``INTERPOLATION`` keyword says: an OEM always carries velocities, the Hermite polynomial
    matches them at the nodes, and the velocity returned is the derivative of the position
    returned, so the two never disagree. The file's ``INTERPOLATION_DEGREE`` d sets the number of
    nodes, ``max(2, ceil((d + 1) / 2))``, giving a polynomial of degree at least d (7 when the
    file states no degree). At a data epoch the data are returned exactly.

    Frames: ``GCRF`` and ``ICRF`` are taken as GCRS axes; ``EME2000`` (and ``J2000``, a common
    name for it) is rotated by ERFA's frame-bias matrix (about 23 mas, 0.8 m at 7000 km); an
    ITRF realisation (``ITRF2014``, ``ITRF-93``, ...) is rotated with
    :func:`attrecon.frames.itrs_to_gcrs` (realisations differ by centimetres; that is ignored).
    Any other frame raises.

    Segments: a time uses the last segment in the file whose usable span holds it. The usable
    span is ``USEABLE_START_TIME`` .. ``USEABLE_STOP_TIME`` (``START_TIME`` .. ``STOP_TIME`` when
    absent) clipped to the segment's first and last data epochs; a time in no segment raises.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attrecon.errors import OrbitError, TimeError
from attrecon.times import LABEL_YEARS, NS_PER_S, TT_MINUS_TAI_NS, Time

SUPPORTED_VERSIONS = ("1.0", "2.0", "3.0")
SUPPORTED_TIME_SYSTEMS = ("UTC", "TAI", "TT", "GPS")
#: Nodes used when a segment states no interpolation degree (a degree-7 Hermite polynomial).
DEFAULT_HERMITE_NODES = 4
_GPS_MINUS_TAI_NS = -19 * NS_PER_S
_REQUIRED_METADATA = (
    "OBJECT_NAME",
    "OBJECT_ID",
    "CENTER_NAME",
    "REF_FRAME",
    "TIME_SYSTEM",
    "START_TIME",
    "STOP_TIME",
)
_KEY_VALUE = re.compile(r"^([A-Z][A-Z0-9_]*)\s*=\s*(.*?)\s*$")
_EPOCH = re.compile(
    r"^(\d{4})-(?:(\d{2})-(\d{2})|(\d{3}))T(\d{2}):(\d{2}):(\d{2})(\.\d*)?Z?$",
)
_ITRF = re.compile(r"^ITRF(?:-?\d{2}|\d{4})?$")
_GCRS_FRAMES = ("GCRF", "ICRF")
_EME2000_FRAMES = ("EME2000", "J2000")


# --------------------------------------------------------------------------------------------
# Message


@dataclass(frozen=True)
class OemSegment:
    """One metadata block and its data lines, values as in the file (frame REF_FRAME)."""

    metadata: dict[str, str]
    comments: tuple[str, ...]
    epochs: Time
    r_km: np.ndarray
    v_km_s: np.ndarray
    #: Accelerations [km/s^2] where a data line gives them, NaN rows elsewhere; None if no line
    #: of the segment does.
    a_km_s2: np.ndarray | None
    #: File line of each data line.
    data_lines: np.ndarray
    meta_line: int

    @property
    def ref_frame(self) -> str:
        return self.metadata["REF_FRAME"]

    @property
    def time_system(self) -> str:
        return self.metadata["TIME_SYSTEM"]

    @property
    def center_name(self) -> str:
        return self.metadata["CENTER_NAME"]

    @property
    def object_name(self) -> str:
        return self.metadata["OBJECT_NAME"]


@dataclass(frozen=True)
class OemMessage:
    """A whole OEM: version, header keywords, header comments and segments in file order."""

    version: str
    header: dict[str, str]
    comments: tuple[str, ...]
    segments: tuple[OemSegment, ...]
    source: str


def _error(source: str, line_number: int, problem: str) -> OrbitError:
    return OrbitError(f"{source}, line {line_number}: {problem}")


def _epoch_labels_ns(texts: list[str]) -> np.ndarray:
    """Calendar labels (leap seconds not counted) as int64 ns since 2000-01-01T00:00:00."""
    out = np.empty(len(texts), dtype=np.int64)
    base = np.datetime64("2000-01-01T00:00:00", "ns")
    for i, text in enumerate(texts):
        found = _EPOCH.match(text)
        year, month, day, doy, hour, minute, second, fraction = found.groups()
        if doy is not None:
            date = np.datetime64(f"{year}-01-01", "D") + np.timedelta64(int(doy) - 1, "D")
        else:
            date = np.datetime64(f"{year}-{month}-{day}", "D")
        fraction_ns = int((fraction[1:] + "000000000")[:9]) if fraction else 0
        seconds = int(hour) * 3600 + int(minute) * 60 + int(second)
        out[i] = (
            (date.astype("datetime64[ns]") - base).astype(np.int64)
            + seconds * NS_PER_S
            + fraction_ns
        )
    return out


def _to_time(texts: list[str], time_system: str, where: str) -> Time:
    """Epoch strings on ``time_system`` as a Time."""
    try:
        if time_system == "UTC":
            return Time.from_utc([text.rstrip("Z") for text in texts])
        labels = _epoch_labels_ns(texts)
    except TimeError as exc:
        raise OrbitError(f"{where}: {exc}") from exc
    if time_system == "TAI":
        return Time(labels)
    if time_system == "TT":
        return Time(labels - TT_MINUS_TAI_NS)
    return Time(labels - _GPS_MINUS_TAI_NS)  # GPS


def _check_epoch_text(text: str, source: str, line_number: int, what: str) -> str:
    found = _EPOCH.match(text)
    if not found:
        raise _error(
            source,
            line_number,
            f"the {what} {text!r} is not a CCSDS epoch; expected YYYY-MM-DDThh:mm:ss[.d] or "
            f"YYYY-DDDThh:mm:ss[.d]",
        )
    month, day, doy = found.group(2), found.group(3), found.group(4)
    if not LABEL_YEARS[0] <= int(found.group(1)) <= LABEL_YEARS[1]:
        raise _error(
            source,
            line_number,
            f"the {what} {text!r} is outside the years attrecon's times cover "
            f"({LABEL_YEARS[0]}-{LABEL_YEARS[1]})",
        )
    if (doy is not None and not 1 <= int(doy) <= 366) or (
        doy is None and not (1 <= int(month) <= 12 and 1 <= int(day) <= 31)
    ):
        raise _error(source, line_number, f"the {what} {text!r} is not a valid date")
    return text


def parse_oem(text: str, source: str = "<text>") -> OemMessage:
    """Read an OEM in the KVN layout (see the module documentation)."""
    if text.lstrip().startswith("<"):
        raise OrbitError(
            f"{source} looks like an XML OEM; attrecon reads the KVN (keyword = value) layout"
        )
    lines = text.lstrip("\ufeff").splitlines()
    header: dict[str, str] = {}
    header_comments: list[str] = []
    segments: list[dict] = []
    state = "header"
    current: dict | None = None
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if line == "COMMENT" or line.startswith("COMMENT "):
            comment = line[len("COMMENT") :].strip()
            if state == "header":
                header_comments.append(comment)
            elif state in ("meta", "data") and current is not None:
                current["comments"].append(comment)
            continue
        if state == "covariance":
            if line == "COVARIANCE_STOP":
                state = "after_covariance"
            continue
        if line == "META_START":
            if state == "header" and "CCSDS_OEM_VERS" not in header:
                raise _error(source, number, "META_START comes before the CCSDS_OEM_VERS line")
            if state == "meta":
                raise _error(source, number, "META_START inside a metadata block (no META_STOP)")
            current = {
                "metadata": {},
                "comments": [],
                "epochs": [],
                "rows": [],
                "accel": [],
                "lines": [],
                "meta_line": number,
            }
            segments.append(current)
            state = "meta"
            continue
        if line == "META_STOP":
            if state != "meta":
                raise _error(source, number, "META_STOP without a META_START before it")
            _check_metadata(current, source)
            state = "data"
            continue
        if line == "COVARIANCE_START":
            if state not in ("data", "after_covariance"):
                raise _error(source, number, "COVARIANCE_START outside a segment's data")
            state = "covariance"
            continue
        if state in ("header", "meta"):
            found = _KEY_VALUE.match(line)
            if not found:
                raise _error(
                    source,
                    number,
                    f"expected KEYWORD = value in the {state} section, found {line!r}",
                )
            key, value = found.groups()
            if state == "header":
                if not header and key != "CCSDS_OEM_VERS":
                    raise _error(
                        source,
                        number,
                        f"an OEM begins with CCSDS_OEM_VERS = <version>, found {key}",
                    )
                if key == "CCSDS_OEM_VERS" and value not in SUPPORTED_VERSIONS:
                    raise _error(
                        source,
                        number,
                        f"CCSDS_OEM_VERS is {value}; attrecon reads versions "
                        f"{', '.join(SUPPORTED_VERSIONS)}",
                    )
                header[key] = value
            else:
                current["metadata"][key] = value
            continue
        if state == "after_covariance":
            raise _error(
                source,
                number,
                f"after COVARIANCE_STOP only META_START or the end of the file may follow, "
                f"found {line!r}",
            )
        # state == "data": one state vector
        fields = line.split()
        if len(fields) not in (7, 10):
            raise _error(
                source,
                number,
                f"a data line has {len(fields)} fields; expected 7 (epoch x y z vx vy vz) or 10 "
                f"(with ax ay az)",
            )
        epoch_text = _check_epoch_text(fields[0], source, number, "epoch")
        try:
            values = [float(x) for x in fields[1:]]
        except ValueError as exc:
            raise _error(
                source, number, f"a data line holds a value that is not a number: {exc}"
            ) from exc
        if not all(math.isfinite(x) for x in values):
            raise _error(source, number, "a data line holds a value that is not finite")
        current["epochs"].append(epoch_text)
        current["rows"].append(values[:6])
        current["accel"].append(values[6:9] if len(values) == 9 else [math.nan] * 3)
        current["lines"].append(number)
    if "CCSDS_OEM_VERS" not in header:
        raise OrbitError(f"{source} is not an OEM: it has no CCSDS_OEM_VERS line")
    if state in ("meta", "covariance"):
        raise OrbitError(
            f"{source} ends inside a {'metadata' if state == 'meta' else 'covariance'} block"
        )
    if not segments:
        raise OrbitError(f"{source} holds no segment (no META_START ... META_STOP block)")
    return OemMessage(
        version=header["CCSDS_OEM_VERS"],
        header=header,
        comments=tuple(header_comments),
        segments=tuple(_finish_segment(s, source) for s in segments),
        source=source,
    )


def _check_metadata(segment: dict, source: str) -> None:
    metadata, line = segment["metadata"], segment["meta_line"]
    missing = [key for key in _REQUIRED_METADATA if key not in metadata]
    if missing:
        raise _error(
            source,
            line,
            f"the metadata block lacks {', '.join(missing)} (required by CCSDS 502.0-B-3)",
        )
    system = metadata["TIME_SYSTEM"]
    if system not in SUPPORTED_TIME_SYSTEMS:
        raise _error(
            source,
            line,
            f"TIME_SYSTEM is {system}; attrecon reads {', '.join(SUPPORTED_TIME_SYSTEMS)}",
        )
    for key in ("START_TIME", "STOP_TIME", "USEABLE_START_TIME", "USEABLE_STOP_TIME"):
        if key in metadata:
            _check_epoch_text(metadata[key], source, line, key)
    degree = metadata.get("INTERPOLATION_DEGREE")
    if degree is not None and not (degree.isdigit() and int(degree) >= 1):
        raise _error(
            source,
            line,
            f"INTERPOLATION_DEGREE is {degree!r}; expected a positive whole number",
        )


def _finish_segment(segment: dict, source: str) -> OemSegment:
    metadata = segment["metadata"]
    where = f"{source}, segment at line {segment['meta_line']}"
    if not segment["epochs"]:
        raise _error(source, segment["meta_line"], "this segment has no data lines")
    epochs = _to_time(segment["epochs"], metadata["TIME_SYSTEM"], where)
    rows = np.array(segment["rows"], dtype=float)
    accel = np.array(segment["accel"], dtype=float)
    return OemSegment(
        metadata=dict(metadata),
        comments=tuple(segment["comments"]),
        epochs=epochs,
        r_km=np.ascontiguousarray(rows[:, :3]),
        v_km_s=np.ascontiguousarray(rows[:, 3:]),
        a_km_s2=None if np.isnan(accel).all() else accel,
        data_lines=np.array(segment["lines"], dtype=np.int64),
        meta_line=segment["meta_line"],
    )


def read_oem_file(path: str | Path) -> OemMessage:
    """Read the OEM (KVN) at ``path``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise OrbitError(f"{path} is not UTF-8/ASCII text (byte {exc.start})") from exc
    except OSError as exc:
        raise OrbitError(f"cannot read the OEM file {path}: {exc.strerror}") from exc
    return parse_oem(text, str(path))


# --------------------------------------------------------------------------------------------
# Interpolation


def hermite_nodes(interpolation_degree: int | None) -> int:
    """Nodes of the Hermite interpolant for a stated degree: a polynomial of degree 2n-1 >= d."""
    if interpolation_degree is None:
        return DEFAULT_HERMITE_NODES
    return max(2, math.ceil((interpolation_degree + 1) / 2))


def hermite_interpolate(
    node_t_s: np.ndarray,
    node_r: np.ndarray,
    node_v: np.ndarray,
    query_t_s: np.ndarray,
    nodes: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Hermite interpolation of positions with their velocities (derivatives) on ``nodes``
    neighbouring nodes around each query time; returns the position and its derivative.

    Newton's divided differences on doubled nodes, evaluated by Horner's rule; times are scaled
    to the window so the table stays well conditioned.
    """
    count = node_t_s.shape[0]
    nodes = min(nodes, count)
    cell = np.clip(np.searchsorted(node_t_s, query_t_s, side="right") - 1, 0, count - 2)
    start = np.clip(cell - (nodes // 2 - 1), 0, count - nodes)
    window = start[:, None] + np.arange(nodes)[None, :]
    t_window = node_t_s[window]
    t0 = t_window[:, :1]
    scale = t_window[:, -1:] - t0
    z = np.repeat((t_window - t0) / scale, 2, axis=1)  # (Q, 2n) doubled nodes
    x = ((query_t_s[:, None] - t0) / scale)[:, 0]
    f = np.repeat(node_r[window], 2, axis=1)  # (Q, 2n, 3)
    derivative = node_v[window] * scale[:, :, None]
    coef = f.copy()
    size = 2 * nodes
    for order in range(1, size):
        numerator = coef[:, order:] - coef[:, order - 1 : -1]
        denominator = (z[:, order:] - z[:, : size - order])[:, :, None]
        if order == 1:
            # Equal doubled nodes (odd positions) take the derivative instead.
            new = np.empty_like(numerator)
            even = np.arange(size - 1) % 2 == 0  # positions 1, 3, ... of the full table
            new[:, even] = derivative
            new[:, ~even] = numerator[:, ~even] / denominator[:, ~even]
        else:
            new = numerator / denominator
        coef[:, order:] = new
    p = coef[:, -1].copy()
    dp = np.zeros_like(p)
    for k in range(size - 2, -1, -1):
        dx = (x - z[:, k])[:, None]
        dp = dp * dx + p
        p = p * dx + coef[:, k]
    return p, dp / scale


# --------------------------------------------------------------------------------------------
# Orbit


@dataclass(frozen=True)
class _PreparedSegment:
    frame: str  # "gcrs", "eme2000" or "itrs"
    node_ns: np.ndarray
    r_km: np.ndarray
    v_km_s: np.ndarray
    nodes: int
    usable_ns: tuple[int, int]
    label: str


class OemOrbit:
    """An orbit from an OEM: ``state_gcrs(time)`` and ``span`` like :class:`TleOrbit`.

    ``require_earth_center`` (default True) refuses segments whose CENTER_NAME is not EARTH,
    since GCRS is geocentric; pass False to interpolate other messages (for example the CCSDS
    examples, centred on Mars) in their own frame with :meth:`state_native`.
    """

    def __init__(self, message: OemMessage, *, require_earth_center: bool = True):
        self.message = message
        self._segments = tuple(
            _prepare(segment, message.source, require_earth_center) for segment in message.segments
        )

    @classmethod
    def from_file(cls, path: str | Path, *, require_earth_center: bool = True) -> OemOrbit:
        return cls(read_oem_file(path), require_earth_center=require_earth_center)

    @property
    def span(self) -> tuple[Time, Time]:
        """(earliest usable start, latest usable stop); gaps between segments may lie inside."""
        start = min(s.usable_ns[0] for s in self._segments)
        stop = max(s.usable_ns[1] for s in self._segments)
        return Time(np.int64(start)), Time(np.int64(stop))

    @property
    def segment_spans(self) -> list[tuple[Time, Time]]:
        """The usable span of each segment, in file order."""
        return [
            (Time(np.int64(s.usable_ns[0])), Time(np.int64(s.usable_ns[1]))) for s in self._segments
        ]

    def segment_index(self, time: Time) -> np.ndarray:
        """Index of the segment serving each time (the last one in the file that holds it);
        raises OrbitError if some time is in no segment."""
        t = _rows(time)
        index = np.full(t.shape[0], -1, dtype=np.int64)
        for k in range(len(self._segments) - 1, -1, -1):
            low, high = self._segments[k].usable_ns
            free = (index < 0) & (t.tai_ns >= low) & (t.tai_ns <= high)
            index[free] = k
        missing = np.flatnonzero(index < 0)
        if missing.size:
            spans = "; ".join(f"{a.utc_iso(3)} to {b.utc_iso(3)}" for a, b in self.segment_spans)
            raise OrbitError(
                f"{t[int(missing[0])].utc_iso()} is outside every usable span of "
                f"{self.message.source} ({spans})"
                + (f"; so are {missing.size - 1} more of the times" if missing.size > 1 else "")
            )
        return index

    def state_native(self, time: Time) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated position [km] and velocity [km/s] in each segment's own REF_FRAME (the
        file's values exactly at data epochs)."""
        t = _rows(time)
        r, v, _ = self._interpolate(t)
        return (r[0], v[0]) if time.is_scalar else (r, v)

    def state_gcrs(self, time: Time, eop=None) -> tuple[np.ndarray, np.ndarray]:
        """GCRS position [km] and velocity [km/s]; ``eop`` (see :mod:`attrecon.frames`) matters
        only for ITRF segments."""
        from attrecon import frames

        t = _rows(time)
        r, v, index = self._interpolate(t)
        for k in np.unique(index):
            rows = index == k
            frame = self._segments[k].frame
            if frame == "eme2000":
                bias = frames.eme2000_to_gcrs_matrix()
                r[rows] = r[rows] @ bias.T
                v[rows] = v[rows] @ bias.T
            elif frame == "itrs":
                eop_rows = None
                if eop is not None:
                    eop_rows = tuple(
                        np.broadcast_to(np.asarray(e, dtype=float), (t.shape[0],))[rows]
                        for e in eop
                    )
                r[rows], v[rows] = frames.itrs_to_gcrs(t[rows], r[rows], v[rows], eop=eop_rows)
        return (r[0], v[0]) if time.is_scalar else (r, v)

    def _interpolate(self, t: Time):
        index = self.segment_index(t)
        r = np.empty((t.shape[0], 3))
        v = np.empty((t.shape[0], 3))
        for k in np.unique(index):
            rows = np.flatnonzero(index == k)
            segment = self._segments[k]
            query_ns = t.tai_ns[rows]
            origin = segment.node_ns[0]
            rr, vv = hermite_interpolate(
                (segment.node_ns - origin) / NS_PER_S,
                segment.r_km,
                segment.v_km_s,
                (query_ns - origin) / NS_PER_S,
                segment.nodes,
            )
            # At a data epoch hand back the data themselves, not a rounded polynomial value.
            hit = np.searchsorted(segment.node_ns, query_ns)
            hit = np.clip(hit, 0, segment.node_ns.shape[0] - 1)
            exact = segment.node_ns[hit] == query_ns
            rr[exact] = segment.r_km[hit[exact]]
            vv[exact] = segment.v_km_s[hit[exact]]
            r[rows], v[rows] = rr, vv
        return r, v, index


def _rows(time: Time) -> Time:
    if not isinstance(time, Time):
        raise OrbitError(f"expected an attrecon Time, got {type(time).__name__}")
    return Time(np.atleast_1d(time.tai_ns))


def _frame_kind(name: str) -> str | None:
    if name in _GCRS_FRAMES:
        return "gcrs"
    if name in _EME2000_FRAMES:
        return "eme2000"
    if _ITRF.match(name):
        return "itrs"
    return None


def _prepare(segment: OemSegment, source: str, require_earth_center: bool) -> _PreparedSegment:
    label = f"{source}, segment at line {segment.meta_line}"
    frame = _frame_kind(segment.ref_frame)
    if frame is None:
        raise OrbitError(
            f"{label}: REF_FRAME is {segment.ref_frame}; attrecon uses GCRF, ICRF, EME2000 "
            f"(or J2000) and ITRF frames (ITRF2014, ITRF-93, ...)"
        )
    center = segment.center_name.upper()
    if center != "EARTH" and (require_earth_center or frame == "itrs"):
        raise OrbitError(
            f"{label}: CENTER_NAME is {segment.center_name}; an orbit source for GCRS must be "
            f"centred on EARTH"
        )
    node_ns = segment.epochs.tai_ns
    r, v = segment.r_km, segment.v_km_s
    step = np.diff(node_ns)
    if (step < 0).any():
        bad = int(np.flatnonzero(step < 0)[0]) + 1
        raise OrbitError(
            f"{label}: the epoch at line {segment.data_lines[bad]} is earlier than the one "
            f"before it; data epochs must increase"
        )
    repeated = np.flatnonzero(step == 0) + 1
    for i in repeated:
        if not (np.array_equal(r[i], r[i - 1]) and np.array_equal(v[i], v[i - 1])):
            raise OrbitError(
                f"{label}: lines {segment.data_lines[i - 1]} and {segment.data_lines[i]} give "
                f"different states at the same epoch"
            )
    keep = np.ones(node_ns.shape[0], dtype=bool)
    keep[repeated] = False  # an exact repeat adds nothing (and would break the interpolation)
    node_ns, r, v = node_ns[keep], r[keep], v[keep]
    if node_ns.shape[0] < 2:
        raise OrbitError(
            f"{label}: the segment has one distinct data epoch; interpolation needs at least two"
        )
    metadata = segment.metadata
    system = segment.time_system
    start_text = metadata.get("USEABLE_START_TIME", metadata["START_TIME"])
    stop_text = metadata.get("USEABLE_STOP_TIME", metadata["STOP_TIME"])
    limits = _to_time([start_text, stop_text], system, label).tai_ns
    low = max(int(limits[0]), int(node_ns[0]))
    high = min(int(limits[1]), int(node_ns[-1]))
    if low > high:
        raise OrbitError(
            f"{label}: the usable span {start_text} .. {stop_text} holds none of the data "
            f"epochs ({segment.epochs[0].utc_iso(3)} .. {segment.epochs[-1].utc_iso(3)} UTC)"
        )
    degree = metadata.get("INTERPOLATION_DEGREE")
    return _PreparedSegment(
        frame=frame,
        node_ns=node_ns,
        r_km=r,
        v_km_s=v,
        nodes=hermite_nodes(None if degree is None else int(degree)),
        usable_ns=(low, high),
        label=label,
    )
