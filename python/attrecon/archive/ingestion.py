"""``archive ingest``: telemetry files into the archive, once each, merged without duplicates.

Which satellite a file belongs to is decided by the file itself, checked against what the
archive knows of each satellite (docs/archive.md, "Which satellite a file is of"):

1. its span must have an orbit among the satellite's sources (an OEM covering each UTC day's
   rows, or an element set within 14 days of them);
2. its magnetometer's field magnitude, which does not depend on the attitude, must agree with
   IGRF-14 along that orbit: the rms of ``|B|_measured / |B|_IGRF - 1`` over up to
   ``FIELD_CHECK_READINGS`` readings must stay below the satellite's bound (3 % by default;
   a satellite's own readings agree to about 0.5 %, another orbit's differ by tens of
   percent over hours, by as little as 2 % over some passes). A file without magnetometer
   readings is identified by its span alone.

A named satellite the file fails is an error naming the reason (and the satellite it does fit,
if any); with no name, the one satellite the file fits is taken, and of several that fit, the
one whose orbit it fits ``CLEARLY_BEST_FACTOR`` times better than every other's. Every file of
one command is checked before any is written: a refused file leaves the archive as it was.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from attrecon.calibration.magnetometer import model_field_magnitude_nT
from attrecon.errors import ArchiveError, AttreconError
from attrecon.orbit import load_orbit
from attrecon.telemetry import read_telemetry
from attrecon.times import Time

from . import orbits
from .catalog import utc_now
from .layout import Archive
from .rows import Rows, arcs_of_day, day_labels, merge, read_rows, rows_of, write_rows
from .storage import NewFiles, sha256_file

#: Readings the field check compares, spread evenly over the file (enough for a 0.1 % rms).
FIELD_CHECK_READINGS = 300
#: Fewer magnetometer readings than this tell nothing about the orbit.
MIN_FIELD_CHECK_READINGS = 10
#: When a file fits several satellites' bounds, the one whose orbit it fits best is taken if
#: every other's rms is at least this many times its own. Along the right orbit the rms is the
#: readings' own error (noise, an uncalibrated bias, the field model's error: 0.3 - 1.1 % for
#: the default spacecraft's 15-minute passes); a wrong orbit adds the difference of its field,
#: which can stay within a few percent over a pass (2.2 % for one pass of two orbits 190 km and
#: 28 deg of inclination apart, 5 - 6 times the right orbit's rms).
CLEARLY_BEST_FACTOR = 2.0


@dataclass
class FileReport:
    path: Path
    satellite: str | None = None
    skipped: str | None = None
    rows_kept: int = 0
    added: int = 0
    duplicates: int = 0
    conflicts: int = 0
    rejected: Counter = field(default_factory=Counter)
    identity: str = ""
    span: tuple[int, int] = (0, 0)

    def line(self) -> str:
        if self.skipped:
            return f"{self.path}: {self.skipped}"
        first, last = (Time(t).utc_iso(0) for t in self.span)
        text = (
            f"{self.path}: {self.satellite}, {self.rows_kept} rows {first} .. {last}; "
            f"{self.added} new, {self.duplicates} duplicates"
        )
        if self.conflicts:
            text += f", {self.conflicts} conflicting (the archive's rows kept)"
        if self.rejected:
            text += "; dropped " + ", ".join(f"{n} {r}" for r, n in self.rejected.items())
        return text + f" [{self.identity}]"


@dataclass
class _Candidate:
    satellite: str
    rows: Rows | None = None
    rejected: Counter | None = None
    problem: str | None = None
    identity: str = ""
    agreement: float | None = None


def _field_agreement(telemetry, knowledge, orbit) -> float | None:
    """The rms relative difference of the readings' |B| from IGRF-14 along ``orbit``."""
    if not knowledge.magnetometer.available or len(telemetry.mag_time) < MIN_FIELD_CHECK_READINGS:
        return None
    count = len(telemetry.mag_time)
    pick = np.unique(np.linspace(0, count - 1, min(count, FIELD_CHECK_READINGS)).astype(int))
    readings = telemetry.mag_sensor_nT[pick]
    if knowledge.magnetometer.calibration is not None:
        readings = knowledge.magnetometer.calibration.apply(readings)
    model = model_field_magnitude_nT(orbit, Time(telemetry.mag_time.tai_ns[pick]))
    ratio = np.linalg.norm(readings, axis=1) / model - 1.0
    return float(np.sqrt(np.mean(ratio**2)))


def _examine(archive: Archive, path: Path, satellite, orbits_read: dict) -> _Candidate:
    """Read ``path`` as ``satellite``'s telemetry and check that it is. ``orbits_read`` holds
    the orbit sources read so far by their stored path (content-named: a stored source never
    changes), so that each is parsed once per command: a month's OEM takes a second."""
    name = satellite["name"]
    candidate = _Candidate(name)
    knowledge = archive.knowledge(satellite)
    try:
        telemetry = read_telemetry(
            path, raw_field_range_nT=knowledge.magnetometer.raw_field_range_nT
        )
    except AttreconError as exc:
        raise ArchiveError(f"{path} cannot be ingested: {exc}") from exc
    candidate.rows = rows_of(telemetry)
    candidate.rejected = Counter(telemetry.rejected)
    sources = orbits.load_sources(archive.catalog, name)
    t = candidate.rows.tai_ns
    days = day_labels(t)
    for day in np.unique(days):
        inside = t[days == day]
        if orbits.choose(sources, int(inside[0]), int(inside[-1])) is None:
            candidate.problem = (
                f"its rows of {day.decode()} ({Time(int(inside[0])).utc_iso(0)} .. "
                f"{Time(int(inside[-1])).utc_iso(0)}) have no orbit among {name}'s sources "
                f"({orbits.coverage(sources)}); add element sets or an OEM for that span "
                f"with attrecon archive add-orbit {archive.root} --satellite {name} FILE"
            )
            return candidate
    bound = satellite["field_check_fraction"]
    if bound == 0:
        candidate.identity = "span only (field check off)"
        return candidate
    source, _ = orbits.choose(sources, int(t[0]), int(t[-1]))
    if source.path not in orbits_read:
        orbits_read[source.path] = load_orbit(archive.path(source.path))
    agreement = _field_agreement(telemetry, knowledge, orbits_read[source.path])
    candidate.agreement = agreement
    if agreement is None:
        candidate.identity = "span only (no magnetometer readings)"
    elif agreement > bound:
        candidate.problem = (
            f"its magnetometer's |B| differs from IGRF-14 along {name}'s orbit by "
            f"{100 * agreement:.1f} % rms (the bound is {100 * bound:g} %)"
        )
    else:
        candidate.identity = f"|B| within {100 * agreement:.2f} % rms of IGRF-14 on the orbit"
    return candidate


def _identify(archive: Archive, path: Path, named: str | None, orbits_read: dict) -> _Candidate:
    satellites = archive.catalog.satellites()
    if not satellites:
        raise ArchiveError(f"the archive {archive.root} has no satellite yet")
    if named is not None:
        satellite = archive.catalog.satellite(named)
        candidate = _examine(archive, path, satellite, orbits_read)
        if candidate.problem is None:
            return candidate
        others = [
            c.satellite
            for c in (
                _examine(archive, path, s, orbits_read) for s in satellites if s["name"] != named
            )
            if c.problem is None
        ]
        fits = f"; it fits {', '.join(others)}" if others else ""
        raise ArchiveError(f"{path} is not {named}'s telemetry: {candidate.problem}{fits}")
    candidates = [_examine(archive, path, s, orbits_read) for s in satellites]
    fitting = [c for c in candidates if c.problem is None]
    if len(fitting) == 1:
        return fitting[0]
    if not fitting:
        if len(candidates) == 1:
            c = candidates[0]
            raise ArchiveError(f"{path} is not {c.satellite}'s telemetry: {c.problem}")
        reasons = "; ".join(f"{c.satellite}: {c.problem}" for c in candidates)
        raise ArchiveError(f"{path} fits no satellite of the archive ({reasons})")
    # Several fit: the field check may still tell them apart.
    measured = sorted((c for c in fitting if c.agreement is not None), key=lambda c: c.agreement)
    if len(measured) == len(fitting):
        best, *others = measured
        if all(c.agreement >= CLEARLY_BEST_FACTOR * best.agreement for c in others):
            best.identity += "; " + ", ".join(
                f"{c.satellite}'s orbit {100 * c.agreement:.2f} %" for c in others
            )
            return best
    names = ", ".join(c.satellite for c in fitting)
    raise ArchiveError(
        f"{path} fits several satellites of the archive ({names})"
        + ("" if measured else " and has no magnetometer readings to tell them apart")
        + "; name one with --satellite"
    )


def ingest(root, files: list[Path], satellite: str | None = None) -> list[FileReport]:
    """Ingest telemetry files (CSV or Parquet, docs/telemetry.md). Every file is read and
    identified first; then the day files they touch are rewritten and the catalog updated in
    one transaction."""
    reports: list[FileReport] = []
    with Archive(root, changing=True) as archive:
        catalog = archive.catalog
        seen: dict[str, FileReport] = {}
        orbits_read: dict = {}
        accepted: list[tuple[FileReport, Rows, str]] = []
        for path in map(Path, files):
            report = FileReport(path)
            reports.append(report)
            if not path.is_file():
                raise ArchiveError(f"the telemetry file {path} does not exist")
            sha = sha256_file(path)
            known = catalog.one("SELECT * FROM telemetry_files WHERE sha256 = ?", (sha,))
            if known is not None:
                if satellite is not None and known["satellite"] != satellite:
                    raise ArchiveError(
                        f"{path} is already in the archive as {known['satellite']}'s telemetry "
                        f"(ingested from {known['original_name']} on {known['ingested_utc']})"
                    )
                report.skipped = (
                    f"already in the archive ({known['satellite']}, from "
                    f"{known['original_name']} on {known['ingested_utc']}): nothing changed"
                )
                continue
            if sha in seen:
                report.skipped = f"the same content as {seen[sha].path}: skipped"
                continue
            candidate = _identify(archive, path, satellite, orbits_read)
            report.satellite = candidate.satellite
            report.rows_kept = len(candidate.rows)
            report.rejected = candidate.rejected
            report.identity = candidate.identity
            report.span = (int(candidate.rows.tai_ns[0]), int(candidate.rows.tai_ns[-1]))
            seen[sha] = report
            accepted.append((report, candidate.rows, sha))
        if accepted:
            _commit(archive, accepted)
    return reports


def _commit(archive: Archive, accepted) -> None:
    catalog = archive.catalog
    days: dict[tuple[str, str], Rows] = {}
    for report, rows, _sha in accepted:
        labels = day_labels(rows.tai_ns)
        for day in np.unique(labels):
            key = (report.satellite, day.decode())
            if key not in days:
                stored = catalog.one(
                    "SELECT path FROM partitions WHERE satellite = ? AND day = ?", key
                )
                days[key] = read_rows(archive.path(stored["path"])) if stored else Rows.empty()
            merged = merge(days[key], rows.take(labels == day))
            days[key] = merged.rows
            report.added += merged.added
            report.duplicates += merged.duplicates
            report.conflicts += merged.conflicts
    settings = {s["name"]: s for s in catalog.satellites()}
    with NewFiles() as new, catalog.transaction() as db:
        for (name, day), rows in days.items():
            relative = f"telemetry/{name}/{day}.{rows.sha256()[:16]}.parquet"
            new.add(
                archive.path(relative), lambda temporary, rows=rows: write_rows(temporary, rows)
            )
            db.execute(
                "INSERT INTO partitions VALUES (?, ?, ?, ?) ON CONFLICT (satellite, day) DO "
                "UPDATE SET path = excluded.path, rows = excluded.rows",
                (name, day, relative, len(rows)),
            )
            _update_arcs(db, name, day, rows, settings[name])
        for report, _rows, sha in accepted:
            db.execute(
                "INSERT INTO telemetry_files VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    sha,
                    report.satellite,
                    str(report.path),
                    utc_now(),
                    report.rows_kept,
                    report.added,
                    report.duplicates,
                    report.conflicts,
                    json.dumps(dict(report.rejected), sort_keys=True),
                    report.identity,
                    report.span[0],
                    report.span[1],
                ),
            )
    archive.collect_garbage()


def _update_arcs(db, name: str, day: str, rows: Rows, satellite) -> None:
    """The day's arcs after its rows changed: new ones added, those whose rows changed
    redefined (their results stay until a run replaces them), those gone removed."""
    arcs = arcs_of_day(day, rows, satellite["arc_hours"], satellite["split_gap_s"])
    ids = [a.arc_id for a in arcs]
    db.execute(
        f"DELETE FROM arcs WHERE satellite = ? AND day = ? AND arc_id NOT IN "
        f"({', '.join('?' * len(ids))})",
        (name, day, *ids),
    )
    for a in arcs:
        db.execute(
            "INSERT INTO arcs (satellite, arc_id, day, first_tai_ns, last_tai_ns, rows, "
            "rows_sha256) VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (satellite, arc_id) DO UPDATE "
            "SET first_tai_ns = excluded.first_tai_ns, last_tai_ns = excluded.last_tai_ns, "
            "rows = excluded.rows, rows_sha256 = excluded.rows_sha256",
            (name, a.arc_id, day, a.first_tai_ns, a.last_tai_ns, a.rows, a.rows_sha256),
        )
