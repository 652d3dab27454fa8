"""The archive after kill -9: ``ingest`` and ``run`` killed at random moments (a seeded
generator, in subprocesses), the archive consistent after each kill, and the same commands run
again to completion giving the archive an uninterrupted sequence gives.

The products are compared bit for bit, except the CREATION_DATE line of the AEM files (the
wall-clock time they were written) and the report page's mention of the archive's folder."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pa_csv
import pytest

from attrecon.archive import init, status
from attrecon.archive.catalog import Catalog
from attrecon.times import Time

pytestmark = pytest.mark.slow

#: Kills wanted of each step of the sequence (a kill counts when the command was still
#: running): each kind of command is in it twice, so five and more of each.
KILLS_PER_STEP = 3
#: Attempts per step at most (one that finished before its kill is not a kill).
MAX_ATTEMPTS = 8
#: The kills fall this far into the uninterrupted command's time (a resumed command has less
#: left to do, so not far in).
KILL_AT = (0.05, 0.7)
SEED = 20261222


def _cut(telemetry: Path, out: Path, first_min: float, last_min: float) -> Path:
    """The rows of ``telemetry`` between two times (minutes from its first row)."""
    options = pa_csv.ConvertOptions(
        strings_can_be_null=True,
        column_types={"time_utc": pa.string(), "horizon_edge": pa.string()},
    )
    table = pa_csv.read_csv(telemetry, convert_options=options)
    times = Time.from_utc(table.column("time_utc").to_numpy(zero_copy_only=False).astype(str))
    minutes = times.seconds_since(times[0]) / 60.0
    pa_csv.write_csv(table.filter(pa.array((minutes >= first_min) & (minutes < last_min))), out)
    return out


@pytest.fixture(scope="module")
def passes(tmp_path_factory):
    from attrecon.scenario import load_scenario
    from attrecon.simulation.run import simulate

    folder = tmp_path_factory.mktemp("kill-data")
    simulate(load_scenario("alexis"), folder / "sim", duration_s=2 * 3600.0, seed=3)
    telemetry = folder / "sim" / "telemetry.csv"
    return {
        "sim": folder / "sim",
        "p1": _cut(telemetry, folder / "p1.csv", 0, 50),
        "p2": _cut(telemetry, folder / "p2.csv", 40, 80),
        "p3": _cut(telemetry, folder / "p3.csv", 80, 120),
    }


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    import logging

    from distributed import LocalCluster

    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        local_directory=str(tmp_path_factory.mktemp("dask")),
        silence_logs=logging.ERROR,
    )
    yield cluster.scheduler_address
    cluster.close()


def _commands(passes, scheduler) -> list[list[str]]:
    """The sequence. The runs use the test's cluster (a killed client leaves its running tasks
    to finish on the workers, writing what the catalog will not name)."""
    return [
        ["ingest", str(passes["p1"]), str(passes["p2"])],
        ["run", "--scheduler", scheduler],
        ["ingest", str(passes["p3"])],
        ["run", "--scheduler", scheduler],
    ]


def _start(root: Path, command: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "attrecon.cli", "archive", command[0], str(root), *command[1:]],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _finish(process: subprocess.Popen) -> None:
    out, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    assert "Traceback" not in out + err


def _consistent(root: Path) -> None:
    """The catalog reads, and every file and folder it names is there."""
    status(root)
    catalog = Catalog.open(root)
    try:
        missing = [p for p in catalog.referenced_paths() if not (root / p).exists()]
    finally:
        catalog.close()
    assert not missing, missing
    link = root / "products" / "alexis" / "current"
    assert not link.is_symlink() or link.resolve().is_dir()


def _products(root: Path) -> dict[str, bytes]:
    """Every arc's products and the merged ones, by arc and name."""
    out = {}
    for arc in status(root)["satellites"][0]["arcs"]:
        out[f"{arc['arc_id']}:state"] = arc["state"].encode()
        if arc["products"]:
            for path in sorted(Path(arc["products"]).iterdir()):
                out[f"{arc['arc_id']}/{path.name}"] = _content(path)
    for path in sorted((root / "products" / "alexis" / "current").iterdir()):
        if path.is_file():
            out[f"merged/{path.name}"] = _content(path).replace(str(root).encode(), b"ROOT")
    catalog = Catalog.open(root)
    try:
        for row in catalog.query("SELECT day, path, rows FROM partitions ORDER BY day"):
            out[f"partition/{row['day']}"] = f"{row['path']} {row['rows']}".encode()
        for row in catalog.query(
            "SELECT original_name, rows_added, duplicates, conflicts FROM telemetry_files "
            "ORDER BY original_name"
        ):
            out[f"file/{row[0]}"] = f"{row[1]} {row[2]} {row[3]}".encode()
    finally:
        catalog.close()
    return out


def _content(path: Path) -> bytes:
    data = path.read_bytes()
    if path.suffix == ".aem":
        data = b"\n".join(
            line for line in data.split(b"\n") if not line.startswith(b"CREATION_DATE")
        )
    return data


def test_killed_commands_resume_to_the_uninterrupted_result(passes, tmp_path, scheduler):
    commands = _commands(passes, scheduler)
    sim = passes["sim"]

    reference = tmp_path / "reference"
    init(reference, sim / "spacecraft.toml", [sim / "orbit.tle"], arc_hours=1)
    durations = []
    for command in commands:
        began = time.perf_counter()
        _finish(_start(reference, command))
        durations.append(time.perf_counter() - began)
    expected = _products(reference)
    assert sum(v == b"done" for k, v in expected.items() if k.endswith(":state")) >= 1

    root = tmp_path / "killed"
    init(root, sim / "spacecraft.toml", [sim / "orbit.tle"], arc_hours=1)
    rng = random.Random(SEED)
    kills = {"ingest": 0, "run": 0}
    for step, (command, duration) in enumerate(zip(commands, durations, strict=True)):
        killed = 0
        for attempt in range(MAX_ATTEMPTS):
            if killed == KILLS_PER_STEP:
                break
            attempted = command
            if step == 3 and attempt == 0:
                # Once, a run with its own local cluster: the kill of the process group takes
                # the workers down with it.
                attempted = ["run", "--workers", "1"]
            process = _start(root, attempted)
            time.sleep(rng.uniform(*KILL_AT) * duration)
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
                killed += 1
            process.communicate()
            _consistent(root)
        kills[command[0]] += killed
        _finish(_start(root, command))
        _consistent(root)
    assert kills == {"ingest": 2 * KILLS_PER_STEP, "run": 2 * KILLS_PER_STEP}
    assert _products(root) == expected
