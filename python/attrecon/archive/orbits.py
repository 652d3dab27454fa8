"""A satellite's orbit sources in the archive: element-set files (TLE, OMM) and OEMs, indexed
by what each covers, and the choice of one source for each arc.

An arc's orbit is one stored source file, passed to ``reconstitute`` as it is:

- an OEM whose segments cover the arc's telemetry (of several, the one added last);
- otherwise the element-set file with a set nearest the arc (ties: the one added last).

What the arc's products depend on is then the OEM's content, or only the element sets that
serve the arc (the latest at or before its first row and those inside it, five minutes either
side: SGP4 takes the latest set at or before each time, and the environment table reaches 30 s
beyond the rows). The arc's orbit key is a hash of those, so a new element-set file that does
not change an arc's sets does not make it recompute.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attrecon.errors import ArchiveError, AttreconError
from attrecon.estimation.run import ELEMENT_SET_WARN_DAYS
from attrecon.orbit import OemOrbit, load_orbit
from attrecon.times import Time

from .storage import key_of, sha256_bytes

NS_PER_DAY = 86_400 * 10**9
#: The environment table reaches 30 s beyond the arc's first and last rows: the sets serving
#: this much either side count in the arc's key (more only makes the key safer).
SET_MARGIN_NS = 300 * 10**9
#: The farthest an element set's epoch may lie from a telemetry file's span for the span to
#: count as having an orbit (the estimator warns beyond it: SGP4 is then tens of km off).
MAX_ELEMENT_SET_DISTANCE_NS = int(ELEMENT_SET_WARN_DAYS * NS_PER_DAY)


@dataclass(frozen=True)
class OrbitIndex:
    """What a source covers: its kind, its satellite number (element sets), its sets' epochs
    and digests, its OEM segments' spans."""

    kind: str
    satnum: int | None
    epochs_ns: np.ndarray
    digests: tuple[str, ...]
    segments_ns: tuple[tuple[int, int], ...]


def _set_digest(element_set) -> str:
    if element_set.line1:
        return sha256_bytes(f"{element_set.line1}\n{element_set.line2}".encode())
    # An OMM's set has no lines: its numbers as read.
    fields = {
        f.name: getattr(element_set, f.name)
        for f in dataclasses.fields(element_set)
        if f.name not in ("name", "source", "line_number", "line1", "line2", "epoch")
    }
    return sha256_bytes(repr(sorted(fields.items())).encode())


def index_orbit(path: Path) -> OrbitIndex:
    """Read an orbit file (any form ``reconstitute`` reads) and index it; a file that does
    not read is a clear error naming it."""
    try:
        orbit = load_orbit(path)
    except AttreconError as exc:
        raise ArchiveError(f"the orbit file {path} cannot be used: {exc}") from exc
    if isinstance(orbit, OemOrbit):
        segments = tuple((int(a.tai_ns), int(b.tai_ns)) for a, b in orbit.segment_spans)
        return OrbitIndex("oem", None, np.zeros(0, np.int64), (), segments)
    sets = orbit.element_sets
    return OrbitIndex(
        "elements",
        int(orbit.satnum),
        np.array([int(s.epoch.tai_ns) for s in sets], dtype=np.int64),
        tuple(_set_digest(s) for s in sets),
        (),
    )


@dataclass(frozen=True)
class OrbitSource:
    id: int
    path: str
    sha256: str
    index: OrbitIndex


def load_sources(catalog, satellite: str) -> list[OrbitSource]:
    sources = []
    for row in catalog.query(
        "SELECT * FROM orbit_sources WHERE satellite = ? ORDER BY id", (satellite,)
    ):
        sets = catalog.query(
            "SELECT epoch_tai_ns, digest FROM element_sets WHERE source_id = ? "
            "ORDER BY epoch_tai_ns",
            (row["id"],),
        )
        segments = catalog.query(
            "SELECT start_tai_ns, stop_tai_ns FROM oem_segments WHERE source_id = ? "
            "ORDER BY start_tai_ns",
            (row["id"],),
        )
        index = OrbitIndex(
            row["kind"],
            row["satnum"],
            np.array([s[0] for s in sets], dtype=np.int64),
            tuple(s[1] for s in sets),
            tuple((s[0], s[1]) for s in segments),
        )
        sources.append(OrbitSource(row["id"], row["path"], row["sha256"], index))
    return sources


def _covers(segments: tuple[tuple[int, int], ...], first_ns: int, last_ns: int) -> bool:
    reach = first_ns
    for start, stop in sorted(segments):
        if start > reach:
            break
        reach = max(reach, stop)
        if reach >= last_ns:
            return True
    return False


def _distance_ns(epochs_ns: np.ndarray, first_ns: int, last_ns: int) -> int:
    if epochs_ns.size == 0:
        return np.iinfo(np.int64).max
    return int(np.min(np.maximum(np.maximum(first_ns - epochs_ns, epochs_ns - last_ns), 0)))


def choose(
    sources: list[OrbitSource], first_ns: int, last_ns: int
) -> tuple[OrbitSource, str] | None:
    """The source for a span and the span's orbit key; None when no source covers it (an OEM
    covering it, or an element set within the allowed distance)."""
    oems = [
        s
        for s in sources
        if s.index.kind == "oem" and _covers(s.index.segments_ns, first_ns, last_ns)
    ]
    if oems:
        chosen = oems[-1]
        return chosen, key_of("oem", chosen.sha256)
    elements = [s for s in sources if s.index.kind == "elements"]
    if not elements:
        return None
    distances = [_distance_ns(s.index.epochs_ns, first_ns, last_ns) for s in elements]
    best = min(distances)
    if best > MAX_ELEMENT_SET_DISTANCE_NS:
        return None
    chosen = [s for s, d in zip(elements, distances, strict=True) if d == best][-1]
    epochs = chosen.index.epochs_ns
    early, late = first_ns - SET_MARGIN_NS, last_ns + SET_MARGIN_NS
    serving = max(int(np.searchsorted(epochs, early, side="right")) - 1, 0)
    inside = np.flatnonzero((epochs > early) & (epochs <= late))
    used = sorted({serving, *inside.tolist()})
    return chosen, key_of("elements", *(chosen.index.digests[i] for i in used))


def coverage(sources: list[OrbitSource]) -> str:
    """What the sources cover, for messages."""
    parts = []
    for s in sources:
        if s.index.kind == "oem":
            for a, b in s.index.segments_ns:
                parts.append(f"OEM {Time(a).utc_iso(0)} .. {Time(b).utc_iso(0)}")
        elif s.index.epochs_ns.size:
            e = s.index.epochs_ns
            parts.append(
                f"element sets {Time(int(e.min())).utc_iso(0)} .. {Time(int(e.max())).utc_iso(0)}"
            )
    return "; ".join(parts) or "nothing"
