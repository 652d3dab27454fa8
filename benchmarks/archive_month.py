"""The archive over a month: the acceptance runs of ``attrecon archive`` and of the fault
handling on long arcs (docs/validation.md, "The archive over a month" and "Faults over a
month").

Usage::

    python benchmarks/archive_month.py [--runs archive faults] [--days 30] [--second-days 7]
        [--seeds 1 2] [--out DIR] [--workers N] [--batch 40] [--gap-days 2.25 4.75 7.0]

``archive``: ``--days`` days of the default scenario ``alexis`` (the first seed) and
``--second-days`` days of a second satellite (the second seed, another orbit: the variant
written to ``DIR/scenarios/alexis-b.toml``, 550 x 560 km at 97.6 deg) are simulated, each in
one ``attrecon simulate`` process. Each telemetry file is cut into pass files of 10 to 20
minutes (their lengths drawn at random), consecutive passes overlapping by up to a minute;
five percent of the passes are delivered a second time as the same bytes under another name
and two percent again as Parquet (the same rows, other bytes). Every file goes into one
archive in shuffled order, ``--batch`` files per ``archive ingest`` (none names its
satellite: the archive tells them apart). Then ``archive run`` and ``archive status``; each
done arc's smoothed products are scored against the simulator's truth with
``attrecon.products.evaluate`` (from 600 s after each arc's start, its default).

``faults``: the same days of ``alexis`` with the same seed (and so the same truth: faults never
change the other draws) with faults: the fault list of ``alexis-faults`` laid into every day
(its spans shifted by whole days; the Moon's crossings over the whole arc), less the
magnetometer's coil offset, whose coil pulse would change the truth, and ``--gap-days``: gaps
of 12 hours from those days (by default one inside a UTC day, which the arc's filter must
cross, one across a midnight and one from a midnight). The faulty telemetry goes through the
same cutting, ingest and run in an archive of its own (its one satellite known by the span of
its files alone, so that every faulty pass reaches the estimator; how many the default field
check would refuse is counted); each day's smoothed rms is compared with the same day's of the
``archive`` run.

Each part prints Markdown tables (the ingest's counts against those the files must give, the
run's times and the workers' peak memory, and a row per arc) and writes them with every figure
as ``DIR/archive.json`` and ``DIR/faults.json``. The simulations are kept in ``DIR/sim`` and
reused by a later run with the same scenario, seed and length; the archives are made anew.

The ground's orbit: the simulator hands the ground one element set at the arc's epoch, and
the archive takes an element set for no more than 14 days around its epoch (SGP4's error grows
beyond). For a longer arc the ground's element set is sampled every minute into a CCSDS OEM
(GCRF, UTC) over the arc, which the archive takes for every day it covers: the same orbit the
estimator would compute from the element set.
"""

from __future__ import annotations

import argparse
import filecmp
import itertools
import json
import os
import platform
import shutil
import subprocess
import sys
import time
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from attrecon import toml_writer
from attrecon.archive import ingest, init, run, status
from attrecon.archive.ingestion import _field_agreement
from attrecon.archive.layout import DEFAULT_FIELD_CHECK_FRACTION
from attrecon.archive.progress import RunProgress
from attrecon.errors import ArchiveError, AttreconError
from attrecon.estimation.run import ELEMENT_SET_WARN_DAYS
from attrecon.orbit import load_orbit
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution, read_table
from attrecon.scenario import load_knowledge
from attrecon.telemetry import read_telemetry, write_telemetry
from attrecon.times import Time

DAY_S = 86_400.0
#: Pass files: lengths drawn uniformly in this range [min], overlaps up to this [s].
PASS_MINUTES = (10.0, 20.0)
OVERLAP_S = 60.0
#: A pass holding fewer rows than this (at the edge of a gap) is joined to the one before.
MIN_PASS_ROWS = 120
#: Shares of the passes delivered again: the same bytes, and the same rows as Parquet.
AGAIN_SAME_BYTES = 0.05
AGAIN_AS_PARQUET = 0.02
#: The OEM's step [s] and how far it reaches beyond the telemetry [s].
OEM_STEP_S = 60.0
OEM_MARGIN_S = 600.0
#: The faults of alexis-faults that are not laid into the month: the coil offset needs a coil
#: pulse, which would change the truth's attitude.
LEFT_OUT_FAULTS = ("mag_coil_offset",)
GAP_HOURS = 12.0
#: Faults over a month pass when every day's smoothed rms is within this factor of the
#: fault-free day's.
FAULT_RATIO_TARGET = 1.5
#: A row's kind by the first letter of its ``kind`` cell (sun, mag, horizon, coil).
KIND_CODES = np.full(256, -1, dtype=np.int64)
KIND_CODES[[ord("s"), ord("m"), ord("h"), ord("c")]] = [0, 1, 2, 3]
SECOND_SATELLITE = """\
# A second satellite for the archive's month: the default spacecraft on another orbit.
[scenario]
extends = "alexis"
name = "alexis-b"
description = "The default spacecraft on a 550 x 560 km orbit at 97.6 deg"

[orbit]
satellite_number = 22700
international_designator = "93099A"
perigee_height_km = 550.0
apogee_height_km = 560.0
inclination_deg = 97.6
beta_deg = 25.0
"""


# ---- simulation ------------------------------------------------------------------------------


def arc_s(days: float) -> float:
    """The simulated arc's length: whole UTC days, less the last second (the simulator's
    sample at the end would make a last arc of one instant)."""
    return days * DAY_S - 1.0


def simulated(out: Path, scenario: str, seed: int, days: float) -> Path:
    """The folder of ``attrecon simulate`` for the scenario (an embedded name or a file), the
    seed and the length; reused when an earlier run made the same."""
    label = Path(scenario).stem if scenario.endswith(".toml") else scenario
    folder = out / "sim" / f"{label}-seed{seed}-{days:g}d"
    request = {
        "scenario": Path(scenario).read_text() if scenario.endswith(".toml") else scenario,
        "seed": seed,
        "duration_s": arc_s(days),
    }
    stamp = folder / "request.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == request:
        print(f"simulation {folder} reused", flush=True)
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    began = time.perf_counter()
    command = [
        sys.executable,
        "-m",
        "attrecon.cli",
        "simulate",
        "--scenario",
        scenario,
        "--duration",
        f"{arc_s(days):.0f}",
        "--seed",
        str(seed),
        "--out",
        str(folder),
    ]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    stamp.write_text(json.dumps(request))
    print(f"simulation {folder}: {time.perf_counter() - began:.0f} s", flush=True)
    return folder


def fault_scenario(out: Path, days: float, gap_days: list[float]) -> Path:
    """``alexis`` with the faults of ``alexis-faults`` in every day and the 12-hour gaps."""
    source = resources.files("attrecon") / "scenarios" / "alexis-faults.toml"
    faults = tomllib.loads(source.read_text())["truth"]["faults"]
    duration_s = arc_s(days)
    month = [{"kind": "moon_in_horizon", "start_s": 0.0, "stop_s": duration_s}]
    for day in range(int(np.ceil(days))):
        for fault in faults:
            if fault["kind"] in LEFT_OUT_FAULTS or fault["kind"] == "moon_in_horizon":
                continue
            moved = dict(fault)
            for key in ("start_s", "stop_s", "time_s"):
                if key in moved:
                    moved[key] = moved[key] + day * DAY_S
            if all(moved.get(k, 0.0) <= duration_s for k in ("start_s", "stop_s", "time_s")):
                month.append(moved)
    for start in gap_days:
        stop = min((start + GAP_HOURS / 24.0) * DAY_S, duration_s)
        month.append({"kind": "gap", "start_s": start * DAY_S, "stop_s": stop})
    text = toml_writer.dumps(
        {
            "scenario": {
                "extends": "alexis",
                # The default's name: the spacecraft file is the fault-free run's, byte for byte.
                "name": "alexis",
                "description": "alexis with the faults of alexis-faults in every day and "
                f"{len(gap_days)} gaps of {GAP_HOURS:g} h",
            },
            "truth": {"faults": month},
        }
    )
    path = out / "scenarios" / "alexis-month-faults.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("# Written by benchmarks/archive_month.py.\n" + text)
    return path


def ground_orbit(sim: Path, days: float, form: str) -> Path:
    """The orbit source the archive gets: the simulator's element set, or (beyond the 14 days
    an element set serves) that element set sampled into an OEM over the arc."""
    if form == "tle" or (form == "auto" and days <= ELEMENT_SET_WARN_DAYS):
        return sim / "orbit.tle"
    path = sim / "ground.oem"
    if path.is_file():
        return path
    orbit = load_orbit(sim / "orbit.tle")
    epoch = orbit.epochs[0]
    t_s = np.arange(-OEM_MARGIN_S, days * DAY_S + OEM_MARGIN_S + 1e-9, OEM_STEP_S)
    times = epoch + t_s
    r, v = orbit.state_gcrs(times)
    stamps = [s.rstrip("Z") for s in times.utc_iso(6)]
    name = (sim / "orbit.tle").read_text().splitlines()[0].strip()
    lines = [
        "CCSDS_OEM_VERS = 2.0",
        f"CREATION_DATE = {stamps[0]}",
        "ORIGINATOR = benchmarks/archive_month.py (the ground's element set, sampled)",
        "META_START",
        f"OBJECT_NAME = {name}",
        f"OBJECT_ID = {orbit.element_sets[0].satnum}",
        "CENTER_NAME = EARTH",
        "REF_FRAME = GCRF",
        "TIME_SYSTEM = UTC",
        f"START_TIME = {stamps[0]}",
        f"STOP_TIME = {stamps[-1]}",
        "INTERPOLATION = HERMITE",
        "INTERPOLATION_DEGREE = 7",
        "META_STOP",
        *(
            f"{s} {' '.join(f'{x:.6f}' for x in rr)} {' '.join(f'{x:.9f}' for x in vv)}"
            for s, rr, vv in zip(stamps, r, v, strict=True)
        ),
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


# ---- pass files ------------------------------------------------------------------------------


class Lines:
    """A telemetry CSV file's bytes and, per row, where its line lies, its time and kind."""

    def __init__(self, path: Path):
        self.data = np.fromfile(path, dtype=np.uint8)
        newlines = np.flatnonzero(self.data == ord("\n"))
        self.header = self.data[: newlines[0] + 1].tobytes()
        self.start = newlines[:-1] + 1
        self.end = newlines[1:] + 1
        self.t_us = np.empty(len(self.start), dtype=np.int64)
        for first in range(0, len(self.start), 1 << 18):
            starts = self.start[first : first + (1 << 18)]
            stamps = self.data[starts[:, None] + np.arange(26)].view("S26").ravel()
            self.t_us[first : first + len(starts)] = stamps.astype("datetime64[us]").astype(
                np.int64
            )
        self.kind = KIND_CODES[self.data[self.start + 28]]
        # Rows a time jump moved stay in their place in the file: pass boundaries follow the
        # latest time seen so far.
        self.reach_us = np.maximum.accumulate(self.t_us)

    def __len__(self) -> int:
        return len(self.start)

    def text(self, first: int, stop: int) -> bytes:
        return self.header + self.data[self.start[first] : self.end[stop - 1]].tobytes()

    def line(self, i: int) -> bytes:
        return self.data[self.start[i] : self.end[i]].tobytes()


def cut_passes(lines: Lines, rng) -> list[tuple[int, int]]:
    """Row ranges ``[first, stop)`` of consecutive passes, each overlapping the one before by
    up to ``OVERLAP_S``."""
    t0, t1 = int(lines.reach_us[0]), int(lines.reach_us[-1])
    bounds = [t0]
    while bounds[-1] <= t1:
        bounds.append(bounds[-1] + int(rng.uniform(*PASS_MINUTES) * 60e6))
    cuts = np.searchsorted(lines.reach_us, bounds, side="left")
    cuts[-1] = len(lines)
    kept = [0]
    for cut in cuts[1:]:
        if cut - kept[-1] >= MIN_PASS_ROWS:
            kept.append(int(cut))
    if kept[-1] != len(lines):
        # A short tail joins the pass before it.
        if len(kept) > 1:
            kept[-1] = len(lines)
        else:
            kept.append(len(lines))
    passes = []
    for first, stop in itertools.pairwise(kept):
        if passes:
            overlap_us = int(rng.uniform(0.0, OVERLAP_S) * 1e6)
            back = np.searchsorted(lines.reach_us, lines.t_us[first] - overlap_us, side="left")
            first = int(max(back, passes[-1][0] + 1))
        passes.append((first, stop))
    return passes


def deliveries(sim: Path, folder: Path, name: str, rng) -> tuple[list[dict], Lines]:
    """The pass files of one satellite's telemetry and the second deliveries of some."""
    lines = Lines(sim / "telemetry.csv")
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob(f"{name}-*"):
        old.unlink()
    files = []
    for n, (first, stop) in enumerate(cut_passes(lines, rng)):
        path = folder / f"{name}-{n:05d}.csv"
        path.write_bytes(lines.text(first, stop))
        files.append(
            {"id": (name, n), "path": path, "rows": (first, stop), "satellite": name, "again": None}
        )
    again = []
    for original in files:
        draw = rng.uniform()
        if draw < AGAIN_SAME_BYTES:
            copy = original["path"].with_name(original["path"].stem + "-again.csv")
            shutil.copyfile(original["path"], copy)
            again.append({**original, "path": copy, "again": "same bytes"})
        elif draw < AGAIN_SAME_BYTES + AGAIN_AS_PARQUET:
            copy = original["path"].with_suffix(".parquet")
            write_telemetry(copy, read_telemetry(original["path"]))
            again.append({**original, "path": copy, "again": "parquet"})
    return files + again, lines


def ingest_order(files: list[dict], rng) -> list[dict]:
    """Shuffled, each second delivery after its first."""
    firsts = [f for f in files if f["again"] is None]
    order = [firsts[i] for i in rng.permutation(len(firsts))]
    for copy in (f for f in files if f["again"] is not None):
        place = next(i for i, f in enumerate(order) if f["again"] is None and f["id"] == copy["id"])
        order.insert(int(rng.integers(place + 1, len(order) + 1)), copy)
    return order


def expected_counts(order: list[dict], lines: dict[str, Lines]) -> dict[str, dict]:
    """What the archive must count, per satellite, from the files alone: the rows it keeps
    (one per time and kind), and among the rows of the later files the duplicates (the same
    line as the row kept) and conflicts (another line at the same time and kind). Within a
    file the reader keeps the first row of a time and kind; the same bytes again are skipped
    whole."""
    out = {}
    for name, table in lines.items():
        kept: dict[int, int] = {}
        duplicates = conflicts = 0
        keys = table.t_us * 4 + table.kind
        for f in (f for f in order if f["satellite"] == name):
            if f["again"] == "same bytes":
                continue
            first, stop = f["rows"]
            rows = np.arange(first, stop)
            _, where = np.unique(keys[rows], return_index=True)
            rows = rows[np.sort(where)]
            new = []
            for i, key in zip(rows, keys[rows], strict=True):
                j = kept.get(int(key))
                if j is None:
                    new.append((int(key), int(i)))
                elif j == i or table.line(j) == table.line(int(i)):
                    duplicates += 1
                else:
                    conflicts += 1
            kept.update(new)
        out[name] = {"rows": len(kept), "duplicates": duplicates, "conflicts": conflicts}
    return out


def field_check_verdicts(folder: Path, spacecraft: Path, orbit_path: Path) -> dict:
    """How many of the pass files the archive's default field check would refuse (their |B|
    against IGRF-14 along the orbit, the magnetometer's faults included)."""
    knowledge = load_knowledge(spacecraft)
    orbit = load_orbit(orbit_path)
    agreements = []
    for path in sorted(folder.glob("*.csv")):
        if not path.stem.endswith("-again"):
            agreement = _field_agreement(read_telemetry(path), knowledge, orbit)
            agreements.append(0.0 if agreement is None else agreement)
    agreements = np.array(agreements)
    refused = agreements > DEFAULT_FIELD_CHECK_FRACTION
    return {
        "files": len(agreements),
        "bound": DEFAULT_FIELD_CHECK_FRACTION,
        "refused": int(refused.sum()),
        "refused_rms": sorted(agreements[refused].tolist()),
        "median_rms": float(np.median(agreements)) if len(agreements) else None,
    }


# ---- the archive -----------------------------------------------------------------------------


def build_archive(root: Path, satellites: list[dict], batch: int, rng, workers) -> dict:
    """Init, ingest in shuffled batches, run; the counts and times of each step."""
    shutil.rmtree(root, ignore_errors=True)
    for s in satellites:
        init(
            root,
            s["sim"] / "spacecraft.toml",
            [s["orbit"]],
            satellite=s["name"],
            **s.get("settings", {}),
        )
    files, lines = [], {}
    for s in satellites:
        delivered, lines[s["name"]] = deliveries(
            s["sim"], root.parent / f"{root.name}-passes", s["name"], rng
        )
        files += delivered
    order = ingest_order(files, rng)
    expected = expected_counts(order, lines)
    began = time.perf_counter()
    identified = {"right": 0, "wrong": 0, "skipped": 0}
    refused = []
    for first in range(0, len(order), batch):
        chunk = order[first : first + batch]
        try:
            reports = list(zip(chunk, ingest(root, [f["path"] for f in chunk]), strict=True))
        except ArchiveError:
            # One command takes all its files or none: each file alone, the refused set aside.
            reports = []
            for f in chunk:
                try:
                    reports += [(f, r) for r in ingest(root, [f["path"]])]
                except ArchiveError as exc:
                    refused.append({"path": str(f["path"]), "reason": str(exc)})
        for f, report in reports:
            if report.skipped:
                identified["skipped"] += 1
            elif report.satellite == f["satellite"]:
                identified["right"] += 1
            else:
                identified["wrong"] += 1
        done = min(first + batch, len(order))
        print(f"ingested  {done} of {len(order)} files", file=sys.stderr, flush=True)
    ingest_s = time.perf_counter() - began
    load_before = os.getloadavg()
    report = run(root, workers=workers, progress=RunProgress(enabled=True))
    return {
        "files": {
            "passes": sum(f["again"] is None for f in files),
            "again_same_bytes": sum(f["again"] == "same bytes" for f in files),
            "again_parquet": sum(f["again"] == "parquet" for f in files),
            **identified,
            "refused": refused,
        },
        "expected": expected,
        "ingest_s": ingest_s,
        "run": {
            "elapsed_s": report.elapsed_s,
            "forward_s": report.forward_s,
            "smooth_s": report.smooth_s,
            "forward_cpu_s": report.forward_cpu_s,
            "smooth_cpu_s": report.smooth_cpu_s,
            "peak_rss_mb": report.peak_rss_mb,
            "failed": report.failed,
            "warnings": report.warnings,
            "compute": report.compute,
            "load_before": load_before,
            "load_after": os.getloadavg(),
        },
    }


def carried_phase(products: str | None) -> list[dict]:
    """The forward pass's calibration at each arc's end (the merged ``calibration.csv``): the
    sun sensor's and the magnetometer's misalignments about their +z, which both mountings put
    along body +z, with their sigmas [deg]. A rotation of the body and every sensor together
    about the spin axis changes no reading: their common part is the body phase the arcs
    carry."""
    if products is None or not (Path(products) / "calibration.csv").is_file():
        return []
    table = read_table(Path(products) / "calibration.csv")
    out = []
    for i, arc in enumerate(table["arc_id"].astype(str)):
        row = {"arc_id": str(arc)}
        for sensor in ("sun", "mag"):
            row[f"theta_z_{sensor}_deg"] = float(np.degrees(table[f"theta_z_{sensor}_rad"][i]))
            row[f"sigma_theta_z_{sensor}_deg"] = float(
                np.degrees(table[f"sigma_theta_z_{sensor}_rad"][i])
            )
        out.append(row)
    return out


def _figures(solution: Solution, truth: Truth, keep: np.ndarray) -> dict:
    """``evaluate``'s figures of a solution against the truth's epochs ``keep``."""
    chosen = Truth(
        truth.times[keep], truth.q_body_gcrs[keep], truth.omega_body_rad_s[keep], truth.parameters
    )
    try:
        figures = evaluate(solution, chosen)
    except AttreconError as exc:
        return {"error": str(exc)}
    return {
        "rms_deg": figures["attitude_error_deg"]["rms"],
        "p99_deg": figures["attitude_error_deg"]["p99"],
        "outside_3sigma": figures["fraction_outside_3sigma"],
        "nees_mean": figures["nees_mean"],
        "phase_error_deg": (figures["body_phase"] or {}).get("constant_error_deg"),
        "epochs": figures["epochs"],
    }


def scored(root: Path, sims: dict[str, Path], gaps_ns: list[tuple[int, int]]) -> list[dict]:
    """The status of every satellite, each done arc scored against its truth; an arc that
    holds one of ``gaps_ns`` (TAI ns) also without the epochs inside it, where the products
    hold the propagation from before the gap (with its sigma), not an estimate from data."""
    out = []
    for s in status(root)["satellites"]:
        truth = Truth.load(sims[s["name"]])
        t = truth.times.tai_ns
        in_gap = np.zeros(len(t), dtype=bool)
        for first, last in gaps_ns:
            in_gap |= (t >= first) & (t <= last)
        arcs = []
        for a in s["arcs"]:
            row = {k: a[k] for k in a if k not in ("products",)}
            row["day"] = f"{a['arc_id'][:4]}-{a['arc_id'][4:6]}-{a['arc_id'][6:8]}"
            if a["state"] == "done":
                solution = Solution.load(a["products"])
                first = Time.from_utc(a["first_utc"]).tai_ns - 10**9
                last = Time.from_utc(a["last_utc"]).tai_ns + 10**9
                inside = (t >= first) & (t <= last)
                row["evaluation"] = _figures(solution, truth, inside)
                if (inside & in_gap).any():
                    row["evaluation_outside_gaps"] = _figures(solution, truth, inside & ~in_gap)
            arcs.append(row)
        out.append(
            {
                **{k: s[k] for k in s if k != "arcs"},
                "arcs": arcs,
                "carried": carried_phase(s["products"]),
            }
        )
    return out


# ---- tables ----------------------------------------------------------------------------------


def _f(value, digits: str = ".3f") -> str:
    return "–" if value is None else format(value, digits)


def ingest_table(result: dict, satellites: list[dict]) -> list[str]:
    f = result["files"]
    out = [
        f"Files: {f['passes']} passes, {f['again_same_bytes']} delivered again as the same "
        f"bytes, {f['again_parquet']} again as Parquet; {f['right']} identified as their "
        f"satellite, {f['wrong']} as another, {f['skipped']} skipped as already in the "
        f"archive, {len(f['refused'])} refused; ingest {result['ingest_s']:.0f} s.",
        "",
        "| satellite | days | rows | expected | duplicates | expected | conflicts | expected |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in satellites:
        e = result["expected"][s["name"]]
        out.append(
            f"| {s['name']} | {s['days']:g} | {s['rows']} | {e['rows']} | {s['duplicates']} | "
            f"{e['duplicates']} | {s['conflicts']} | {e['conflicts']} |"
        )
    return out


def run_table(result: dict, satellites: list[dict]) -> list[str]:
    r = result["run"]
    peaks = [a["peak_rss_mb"] for s in satellites for a in s["arcs"] if a["peak_rss_mb"]]
    days = sum(s["days"] for s in satellites)
    out = [
        f"Run: {r['compute']}; {r['elapsed_s']:.0f} s in all (forward pass "
        f"{r['forward_s']:.0f} s, smoothing {r['smooth_s']:.0f} s), "
        f"{days / (r['elapsed_s'] / 60):.2f} satellite-days per minute; the tasks' CPU "
        f"{r['forward_cpu_s'] / days:.1f} s per day forward, {r['smooth_cpu_s'] / days:.1f} s "
        f"smoothing; load average {r['load_before'][0]:.1f} before, {r['load_after'][0]:.1f} "
        "after.",
        f"Peak memory of a worker: {_f(max(peaks, default=None), '.0f')} MB over the arcs "
        f"(the run's own figure {r['peak_rss_mb']:.0f} MB).",
    ]
    for s in satellites:
        arc_peaks = [a["peak_rss_mb"] for a in s["arcs"] if a["peak_rss_mb"]]
        if arc_peaks:
            out.append(
                f"{s['name']}: first five arcs {', '.join(f'{p:.0f}' for p in arc_peaks[:5])}"
                f" MB; last five {', '.join(f'{p:.0f}' for p in arc_peaks[-5:])} MB."
            )
    if r["failed"]:
        out.append(f"Failed: {len(r['failed'])}: " + "; ".join(r["failed"][:5]))
    return out


def compared_rms(arc: dict) -> float | None:
    """The figure a faulty day is compared with the fault-free day by: its rms outside the
    12-hour gaps when it holds one, else its rms."""
    figures = arc.get("evaluation_outside_gaps") or arc.get("evaluation") or {}
    return figures.get("rms_deg")


def arcs_table(satellites: list[dict], reference: dict | None = None) -> list[str]:
    head = (
        "| satellite | day | rows | used | rejected | rms deg | p99 | outside 3σ | "
        "body phase σ | phase error | σ spin | spans / restarts / reinit. | peak MB | state |"
    )
    rule = "|---" * 14 + "|"
    if reference is not None:
        head = head.replace("| rms deg |", "| rms deg | outside the gaps | fault-free | ratio |")
        rule += "---|---|---|"
    out = [head, rule]
    for s in satellites:
        for a in s["arcs"]:
            e = a.get("evaluation") or {}
            handling = a["fault_handling"] or {}
            counts = " / ".join(
                str(handling.get(k, 0)) for k in ("failed_spans", "restarts", "reinitializations")
            )
            rejected = None
            if a["measurements_rejected"] is not None:
                rejected = a["measurements_rejected"] + (a["telemetry_rows_rejected"] or 0)
            rms = _f(e.get("rms_deg"))
            if reference is not None:
                base = reference.get(a["day"])
                mine = compared_rms(a)
                ratio = None if base is None or mine is None else mine / base
                outside = (a.get("evaluation_outside_gaps") or {}).get("rms_deg")
                rms += f" | {_f(outside)} | {_f(base)} | {_f(ratio, '.2f')}"
            state = a["state"] + (f": {a['reason']}" if a["reason"] else "")
            out.append(
                f"| {s['name']} | {a['day']} | {a['rows']} | {_f(a['measurements_used'], 'd')} "
                f"| {_f(rejected, 'd')} | {rms} | {_f(e.get('p99_deg'))} | "
                f"{_f(e.get('outside_3sigma'), '.4f')} | {_f(a['body_phase_sigma_deg'])} | "
                f"{_f(e.get('phase_error_deg'), '+.3f')} | {_f(a['sigma_spin_phase_deg'])} | "
                f"{counts} | {_f(a['peak_rss_mb'], '.0f')} | {state[:80]} |"
            )
    return out


def carried_table(satellites: list[dict]) -> list[str]:
    out = [
        "| satellite | arc | θz sun deg | σ | θz mag deg | σ |",
        "|---|---|---|---|---|---|",
    ]
    for s in satellites:
        for c in s["carried"]:
            out.append(
                f"| {s['name']} | {c['arc_id'][:8]} | {c['theta_z_sun_deg']:+.3f} | "
                f"{c['sigma_theta_z_sun_deg']:.3f} | {c['theta_z_mag_deg']:+.3f} | "
                f"{c['sigma_theta_z_mag_deg']:.3f} |"
            )
    return out


# ---- the two parts ---------------------------------------------------------------------------


def archive_part(args, out: Path) -> dict:
    rng = np.random.default_rng(args.seeds[0])
    second = out / "scenarios" / "alexis-b.toml"
    second.parent.mkdir(parents=True, exist_ok=True)
    second.write_text(SECOND_SATELLITE)
    specs = [("alexis", "alexis", args.seeds[0], args.days)]
    if args.second_days > 0:
        specs.append(("alexis-b", str(second), args.seeds[1], args.second_days))
    satellites = []
    for name, scenario, seed, days in specs:
        sim = simulated(out, scenario, seed, days)
        orbit = ground_orbit(sim, days, args.orbit_form)
        satellites.append({"name": name, "sim": sim, "orbit": orbit, "seed": seed, "days": days})
    result = build_archive(out / "archive", satellites, args.batch, rng, args.workers)
    return _finish(result, satellites, out / "archive")


def faults_part(args, out: Path) -> dict:
    rng = np.random.default_rng(args.seeds[0] + 1000)
    scenario = fault_scenario(out, args.days, args.gap_days)
    sim = simulated(out, str(scenario), args.seeds[0], args.days)
    clean = simulated(out, "alexis", args.seeds[0], args.days)
    same_truth = filecmp.cmp(sim / "truth.csv", clean / "truth.csv", shallow=False)
    same_knowledge = filecmp.cmp(sim / "spacecraft.toml", clean / "spacecraft.toml", shallow=False)
    satellites = [
        {
            "name": "alexis",
            "sim": sim,
            "orbit": ground_orbit(sim, args.days, args.orbit_form),
            "seed": args.seeds[0],
            "days": args.days,
            # One satellite: known by the span alone, so that every faulty pass reaches the
            # estimator (the field check's verdict on them is counted below).
            "settings": {"field_check_fraction": 0.0},
        }
    ]
    result = build_archive(out / "archive-faults", satellites, args.batch, rng, args.workers)
    result["field_check"] = field_check_verdicts(
        out / "archive-faults-passes", sim / "spacecraft.toml", satellites[0]["orbit"]
    )
    result["same_truth_as_fault_free"] = same_truth
    result["same_spacecraft_file"] = same_knowledge
    epoch = Time.from_utc(
        tomllib.loads((sim / "scenario.toml").read_text())["scenario"]["epoch_utc"]
    )
    gaps_ns = [
        (
            int((epoch + day * DAY_S).tai_ns),
            int((epoch + min((day + GAP_HOURS / 24.0) * DAY_S, arc_s(args.days))).tai_ns),
        )
        for day in args.gap_days
    ]
    return _finish(result, satellites, out / "archive-faults", gaps_ns)


def _finish(result: dict, satellites: list[dict], root: Path, gaps_ns=()) -> dict:
    sims = {s["name"]: s["sim"] for s in satellites}
    scores = scored(root, sims, list(gaps_ns))
    for entry in scores:
        spec = next(s for s in satellites if s["name"] == entry["name"])
        entry.update(days=spec["days"], seed=spec["seed"], sim=str(spec["sim"]))
    result["satellites"] = scores
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", choices=("archive", "faults"), default=None)
    parser.add_argument("--days", type=float, default=30.0, help="days of the first satellite")
    parser.add_argument("--second-days", type=float, default=7.0, help="days of the second")
    parser.add_argument("--seeds", type=int, nargs=2, default=[1, 2], metavar=("S1", "S2"))
    parser.add_argument("--out", type=Path, default=Path("/tmp/attrecon-month"))
    parser.add_argument("--workers", type=int, default=None, help="default: one per core")
    parser.add_argument("--batch", type=int, default=40, help="files per archive ingest")
    parser.add_argument(
        "--gap-days", type=float, nargs="*", default=[2.25, 4.75, 7.0], help="12-hour gaps"
    )
    parser.add_argument("--orbit-form", choices=("auto", "tle", "oem"), default="auto")
    args = parser.parse_args()
    runs = args.runs or ["archive", "faults"]
    args.out.mkdir(parents=True, exist_ok=True)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, python "
        f"{platform.python_version()}; load average {os.getloadavg()[0]:.1f} at the start",
        flush=True,
    )
    if "archive" in runs:
        result = archive_part(args, args.out)
        (args.out / "archive.json").write_text(json.dumps(result, indent=1, default=str))
        sats = result["satellites"]
        print("\n".join(["", *ingest_table(result, sats), "", *run_table(result, sats)]))
        print("\n".join(["", *arcs_table(sats)]))
        print("\n".join(["", *carried_table(sats)]), flush=True)
    if "faults" in runs:
        result = faults_part(args, args.out)
        reference = None
        archive_json = args.out / "archive.json"
        if archive_json.is_file():
            clean = json.loads(archive_json.read_text())["satellites"][0]
            if clean["seed"] == args.seeds[0] and clean["days"] == args.days:
                reference = {
                    a["day"]: (a.get("evaluation") or {}).get("rms_deg") for a in clean["arcs"]
                }
        result["reference"] = reference
        (args.out / "faults.json").write_text(json.dumps(result, indent=1, default=str))
        sats = result["satellites"]
        check = result["field_check"]
        print(
            f"\nfault-free run's truth the same: {result['same_truth_as_fault_free']}; "
            f"spacecraft file the same: {result['same_spacecraft_file']}; the default field "
            f"check ({100 * check['bound']:g} %) would refuse {check['refused']} of "
            f"{check['files']} pass files (rms "
            + ", ".join(f"{100 * r:.1f}" for r in check["refused_rms"][:12])
            + f" %; the median file {100 * (check['median_rms'] or 0):.2f} %)"
        )
        print("\n".join(["", *ingest_table(result, sats), "", *run_table(result, sats)]))
        print("\n".join(["", *arcs_table(sats, reference or {})]))
        print("\n".join(["", *carried_table(sats)]))
        if reference:
            ratios = [
                compared_rms(a) / reference[a["day"]]
                for a in sats[0]["arcs"]
                if compared_rms(a) is not None and reference.get(a["day"])
            ]
            within = sum(r <= FAULT_RATIO_TARGET for r in ratios)
            print(
                f"\n{within} of {len(ratios)} scored days within {FAULT_RATIO_TARGET}x of the "
                f"fault-free day's rms (max {max(ratios, default=float('nan')):.2f}x)"
            )


if __name__ == "__main__":
    main()
