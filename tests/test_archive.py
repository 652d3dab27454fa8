"""The archive (docs/archive.md): ingest once and without duplicates, two satellites told apart
by their telemetry, the run on a local Dask cluster of two workers, nothing recomputed that did
not change, the merged products, and bad input refused with the archive left as it was.

The data: three hours of the default scenario cut into three overlapping passes, in arcs of one
hour; a second satellite in another orbit plane (the dawn-dusk scenario)."""

from __future__ import annotations

import errno
import importlib
import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pa_parquet
import pytest

from attrecon.archive import ingest, init, run, status
from attrecon.archive import rows as archive_rows
from attrecon.cli import main
from attrecon.errors import ArchiveError
from attrecon.estimation.calibration import leave_one_out, read_calibration
from attrecon.orbit import load_orbit
from attrecon.pipeline import reconstitute
from attrecon.products.aem import read_aem
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import simulate
from attrecon.telemetry import read_telemetry
from attrecon.times import Time
from support.orbits import write_oem

pytestmark = pytest.mark.slow

#: Telemetry CSV read with its time stamps as the text they are.
_AS_WRITTEN = pa_csv.ConvertOptions(
    strings_can_be_null=True, column_types={"time_utc": pa.string(), "horizon_edge": pa.string()}
)
#: The passes, in minutes from the scenario's start: the first two overlap by ten minutes; the
#: second ends 90 s into the third hour, in eclipse.
PASSES = {"p1": (0, 70), "p2": (60, 121.5), "p3": (130, 180)}


def _cut(telemetry: Path, out: Path, first_min: float, last_min: float, shift_days=0.0) -> Path:
    """The rows of ``telemetry`` between two times (minutes from its first row), as a CSV
    file; ``shift_days`` moves every time stamp."""
    table = pa_csv.read_csv(telemetry, convert_options=_AS_WRITTEN)
    times = Time.from_utc(table.column("time_utc").to_numpy(zero_copy_only=False).astype(str))
    minutes = times.seconds_since(times[0]) / 60.0
    table = table.filter(pa.array((minutes >= first_min) & (minutes < last_min)))
    if shift_days:
        moved = Time.from_utc(table.column("time_utc").to_numpy(zero_copy_only=False).astype(str))
        stamps = (moved + shift_days * 86400.0).utc_iso(6).tolist()
        table = table.set_column(0, "time_utc", pa.array(stamps, pa.string()))
    pa_csv.write_csv(table, out)
    return out


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("archive-data")
    a, b = folder / "alexis", folder / "dawn"
    simulate(load_scenario("alexis"), a, duration_s=3 * 3600.0, seed=1)
    simulate(load_scenario("alexis-dawn-dusk"), b, duration_s=3600.0, seed=2)
    passes = {
        name: _cut(a / "telemetry.csv", folder / f"{name}.csv", *span)
        for name, span in PASSES.items()
    }
    passes["dawn"] = b / "telemetry.csv"
    return {"a": a, "b": b, **passes}


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """A local cluster of two worker processes listening on the loopback address only."""
    import logging

    from distributed import LocalCluster

    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        memory_limit="1GiB",
        local_directory=str(tmp_path_factory.mktemp("dask")),
        silence_logs=logging.ERROR,
    )
    yield cluster.scheduler_address
    cluster.close()


def _cli(capsys, *args) -> tuple[int, str, str]:
    code = main(["archive", *map(str, args)])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def _snapshot(root: Path) -> dict:
    """Every file of the archive by content, and the catalog's content (its file's bytes
    change when SQLite folds its log in, which changes nothing)."""
    files = {}
    for path in sorted(root.rglob("*")):
        name = path.relative_to(root).as_posix()
        if path.is_file() and not name.startswith("catalog.sqlite") and name != "lock":
            files[name] = path.read_bytes()
        elif path.is_symlink():
            files[name] = str(path.readlink()).encode()
    connection = sqlite3.connect(root / "catalog.sqlite")
    dump = list(connection.iterdump())
    connection.close()
    return {"files": files, "catalog": dump}


def _identities(path: Path) -> set[tuple[int, str]]:
    t = read_telemetry(path)
    out = set()
    for kind in ("sun", "mag", "horizon", "coil"):
        out |= {(int(x), kind) for x in getattr(t, f"{kind}_time").tai_ns}
    return out


def _arcs(root: Path, satellite="alexis") -> dict[str, dict]:
    report = status(root)
    entry = next(s for s in report["satellites"] if s["name"] == satellite)
    return {a["arc_id"]: a for a in entry["arcs"]}


# --------------------------------------------------------------------------------------------
# Ingest


def test_ingest_is_idempotent_and_merges_overlapping_passes(data, tmp_path, capsys):
    root = tmp_path / "archive"
    code, out, _ = _cli(
        capsys,
        "init",
        root,
        "--spacecraft",
        data["a"] / "spacecraft.toml",
        "--orbit",
        data["a"] / "orbit.tle",
        "--arc-hours",
        1,
    )
    assert code == 0 and "satellite alexis added" in out
    reports = ingest(root, [data["p1"], data["p2"]])
    overlap = _identities(data["p1"]) & _identities(data["p2"])
    assert len(overlap) > 0
    assert reports[0].duplicates == 0
    assert reports[1].duplicates == len(overlap)
    assert reports[1].added == len(_identities(data["p2"])) - len(overlap)
    report = status(root)["satellites"][0]
    assert report["rows"] == len(_identities(data["p1"]) | _identities(data["p2"]))
    assert [a["arc_id"] for a in report["arcs"]] == [
        "19930715T000000Z",
        "19930715T010000Z",
        "19930715T020000Z",
    ]

    before = _snapshot(root)
    code, out, _ = _cli(capsys, "ingest", root, data["p1"])
    assert code == 0 and "already in the archive" in out
    copy = tmp_path / "same-content-other-name.csv"
    copy.write_bytes(data["p2"].read_bytes())
    assert ingest(root, [copy])[0].skipped
    assert _snapshot(root) == before

    # A row of the overlap with another value: a conflict, the archive's row kept.
    table = pa_csv.read_csv(data["p1"], convert_options=_AS_WRITTEN)
    index = next(i for i, k in enumerate(table.column("kind").to_pylist()) if k == "sun" and i > 10)
    alpha = table.column("sun_alpha_deg").to_numpy(zero_copy_only=False).copy()
    kept_alpha = alpha[index]
    alpha[index] += 0.5
    table = table.set_column(2, "sun_alpha_deg", pa.array(alpha)).slice(index - 5, 20)
    changed = tmp_path / "changed.parquet"
    pa_parquet.write_table(table, changed)
    [report] = ingest(root, [changed])
    assert (report.conflicts, report.added) == (1, 0)
    assert report.duplicates == len(_identities(changed)) - 1
    stored = archive_rows.read_rows(
        next((root / "telemetry" / "alexis").glob("1993-07-15.*.parquet"))
    )
    t = int(Time.from_utc(table.column("time_utc")[5].as_py()).tai_ns)
    row = np.flatnonzero((stored.tai_ns == t) & (stored.columns["kind"] == 0))
    assert stored.columns["sun_alpha_deg"][row] == kept_alpha


def test_a_second_satellite_is_told_apart_by_its_telemetry(data, tmp_path, capsys):
    root = tmp_path / "archive"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], arc_hours=1)
    init(root, data["b"] / "spacecraft.toml", [data["b"] / "orbit.tle"], "dawn", arc_hours=1)
    # No satellite named: the file's |B| along each orbit decides.
    [report] = ingest(root, [data["dawn"]])
    assert report.satellite == "dawn"
    [report] = ingest(root, [data["p1"]])
    assert report.satellite == "alexis"
    before = _snapshot(root)
    code, _, err = _cli(capsys, "ingest", root, data["p2"], "--satellite", "dawn")
    assert code == 2
    assert "is not dawn's telemetry" in err and "IGRF-14" in err and "it fits alexis" in err
    assert _snapshot(root) == before
    names = [s["name"] for s in status(root)["satellites"]]
    assert names == ["alexis", "dawn"]


def test_one_ingest_reads_each_orbit_source_once(data, tmp_path, monkeypatch):
    """The field check of every file needs the satellite's orbit: a command reads each stored
    source once, however many files it takes (a month's OEM takes a second to read)."""
    archive_ingest = importlib.import_module("attrecon.archive.ingestion")
    root = tmp_path / "archive"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], arc_hours=1)
    init(root, data["b"] / "spacecraft.toml", [data["b"] / "orbit.tle"], "dawn", arc_hours=1)
    read = []

    def counted(path, **kwargs):
        read.append(Path(path).name)
        return load_orbit(path, **kwargs)

    monkeypatch.setattr(archive_ingest, "load_orbit", counted)
    reports = ingest(root, [data["p1"], data["p2"], data["p3"], data["dawn"]])
    assert [r.satellite for r in reports] == ["alexis", "alexis", "alexis", "dawn"]
    assert len(read) == len(set(read)) == 2


def test_a_file_within_several_bounds_goes_to_the_orbit_it_fits_clearly_best(data, tmp_path):
    """A pass can fit another orbit's field within the bound (a wide bound here); the orbit
    it fits several times better takes it, and two orbits it fits alike leave it refused."""
    root = tmp_path / "archive"
    wide = {"arc_hours": 1, "field_check_fraction": 0.5}
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], **wide)
    init(root, data["b"] / "spacecraft.toml", [data["b"] / "orbit.tle"], "dawn", **wide)
    [report] = ingest(root, [data["p1"]])
    assert report.satellite == "alexis"
    assert "dawn's orbit" in report.identity
    [report] = ingest(root, [data["dawn"]])
    assert report.satellite == "dawn"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], "twin", **wide)
    with pytest.raises(ArchiveError, match="fits several satellites"):
        ingest(root, [data["p2"]])


def test_bad_input_is_refused_and_leaves_the_archive_as_it_was(data, tmp_path, capsys, monkeypatch):
    root = tmp_path / "archive"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], arc_hours=1)
    ingest(root, [data["p1"]])
    before = _snapshot(root)

    # A span with no orbit: 60 days after the element set's epoch.
    late = _cut(data["a"] / "telemetry.csv", tmp_path / "late.csv", 0, 30, shift_days=60)
    code, _, err = _cli(capsys, "ingest", root, data["p2"], late)
    assert code == 2 and "have no orbit" in err and "add-orbit" in err
    assert _snapshot(root) == before

    # A full disk while the day's file is written.
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(archive_rows.pa_parquet, "write_table", full)
        code, _, err = _cli(capsys, "ingest", root, data["p2"])
    assert code == 2 and "No space left on device" in err and "the disk is full" in err
    assert str(root / "telemetry" / "alexis") in err
    assert _snapshot(root) == before

    # Bad settings and names (an unreachable scheduler is given up on quickly here).
    from attrecon.archive import runner

    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 2)
    for args, message in (
        (("ingest", root, data["p2"], "--satellite", "nobody"), "has no satellite 'nobody'"),
        (("run", root, "--workers", 0), "at least 1"),
        (("run", root, "--from", "yesterday"), "not a UTC date"),
        (("run", root, "--scheduler", "tcp://127.0.0.1:9"), "cannot reach the scheduler"),
        (("run", root, "--scheduler", "tls://127.0.0.1:9"), "no CA and client certificate"),
        (("status", tmp_path / "nowhere"), "no archive"),
        (
            ("init", root, "--spacecraft", data["a"] / "spacecraft.toml", "--orbit", late),
            "has a satellite 'alexis' already",
        ),
    ):
        code, _, err = _cli(capsys, *args)
        assert code == 2 and message in err, (args, err)
    assert _snapshot(root)["files"] == before["files"]

    # A damaged catalog: one line naming it, nothing changed.
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    for path in root.iterdir():
        if path.is_file() and not path.name.startswith("catalog"):
            (damaged / path.name).write_bytes(path.read_bytes())
    (damaged / "catalog.sqlite").write_bytes(b"not a database " * 100)
    for args in (("status", damaged), ("ingest", damaged, data["p2"]), ("run", damaged)):
        code, _, err = _cli(capsys, *args)
        assert code == 2 and "catalog" in err and "damaged" in err, err
    assert (damaged / "catalog.sqlite").read_bytes() == b"not a database " * 100


# --------------------------------------------------------------------------------------------
# Runs


def test_run_on_two_local_workers_then_only_what_changed(data, tmp_path, scheduler, capsys):
    from distributed import Client

    with Client(scheduler) as client:
        workers = list(client.scheduler_info()["workers"])
    assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)

    root = tmp_path / "archive"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], arc_hours=1)
    ingest(root, [data["p1"], data["p2"]])
    report = run(root, scheduler=scheduler)
    arcs = _arcs(root)
    # The third arc holds 90 s of eclipse, too few horizon crossings for a start from the
    # magnetometer and the limb: no deterministic start, a failure with its reason; the others
    # are done.
    assert [a["state"] for a in arcs.values()] == ["done", "done", "failed"]
    assert "no deterministic start" in arcs["19930715T020000Z"]["reason"]
    assert (report.forward_computed, report.smoothed) == (2, 2)
    for arc in list(arcs.values())[:2]:
        assert arc["measurements_used"] > 0 and 0 < arc["sigma_spin_phase_deg"] < 1
        assert all(0.5 < arc["whitened_rms"][s] < 2 for s in ("sun", "mag", "horizon"))
        assert arc["peak_rss_mb"] < 1024
        # Each arc's summary: no fault on a clean simulated hour, the body phase's sigma.
        summary = json.loads((Path(arc["products"]) / "summary.json").read_text())
        assert arc["fault_handling"] == {
            name: len(events) for name, events in summary["fault_handling"].items()
        }
        assert arc["fault_handling"]["restarts"] == 0
        assert arc["body_phase_sigma_deg"] == summary["body_phase"]["sigma_deg"]

    # Each arc's products are reconstitute's, with the forward pass's calibration for the
    # next arc and the leave-one-out prior for the products.
    catalog = sqlite3.connect(root / "catalog.sqlite")
    rows = catalog.execute(
        "SELECT arc_id, input_path, forward_calibration_path, prior_path, product_path "
        "FROM arcs WHERE forward_error IS NULL ORDER BY first_tai_ns"
    ).fetchall()
    catalog.close()
    knowledge = load_knowledge(data["a"] / "spacecraft.toml")
    forward = [read_calibration(root / r[2]) for r in rows]
    assert forward[1].provenance["calibration_in"] == str(root / rows[0][2])
    expected = leave_one_out(forward, knowledge)
    for r, prior in zip(rows, expected, strict=True):
        stored = read_calibration(root / r[3]).posterior
        np.testing.assert_array_equal(stored.mean, prior.mean)
        np.testing.assert_array_equal(stored.sqrt_information, prior.sqrt_information)
    direct = tmp_path / "direct"
    reconstitute(
        root / rows[1][1],
        data["a"] / "orbit.tle",
        direct,
        spacecraft_path=data["a"] / "spacecraft.toml",
        calibration_in=root / rows[1][3],
    )
    for name in ("attitude.csv", "parameters.csv", "residuals.csv"):
        assert (direct / name).read_bytes() == (root / rows[1][4] / name).read_bytes()

    # The merged history: one AEM segment per done arc, each the arc's own.
    current = root / "products" / "alexis" / "current"
    segments = read_aem(current / "attitude.aem")
    assert len(segments) == 2
    for segment, r in zip(segments, rows, strict=True):
        [own] = read_aem(root / r[4] / "attitude.aem")
        np.testing.assert_array_equal(segment.q_body_ref, own.q_body_ref)
    assert (current / "report.html").read_text().count("data:image/png") == 3

    # Nothing changed: nothing recomputed, nothing rewritten.
    before = _snapshot(root)
    report = run(root, scheduler=scheduler)
    assert (report.forward_computed, report.smoothed) == (0, 0)
    assert _snapshot(root)["files"] == before["files"]

    # A new pass touches the last arc only: its forward pass and its products are made again,
    # and with a tolerance that ignores the other arcs' small change of prior, nothing else.
    ingest(root, [data["p3"]])
    report = run(root, scheduler=scheduler, loo_tolerance=10.0)
    assert (report.forward_computed, report.forward_reused) == (1, 2)
    assert (report.smoothed, report.smooth_kept) == (1, 2)
    after = _arcs(root)
    assert [a["state"] for a in after.values()] == ["done"] * 3
    for arc_id in list(arcs)[:2]:
        assert after[arc_id]["products"] == arcs[arc_id]["products"]
    # Exact leave-one-out: the other arcs' priors now hold the new arc's information.
    report = run(root, scheduler=scheduler, loo_tolerance=0.0)
    assert (report.forward_computed, report.smoothed, report.smooth_kept) == (0, 2, 1)
    code, out, _ = _cli(capsys, "status", root)
    assert code == 0 and out.count(" done") == 3

    # The attitude at any time across the arcs.
    out_csv = tmp_path / "at.csv"
    code, out, _ = _cli(capsys, "attitude-at", root, "--step", 600, "--out", out_csv)
    assert code == 0
    table = pa_csv.read_csv(out_csv)
    expected_rows = 0
    for arc in _arcs(root).values():
        t_s = pa_csv.read_csv(Path(arc["products"]) / "attitude.csv").column("t_s").to_numpy()
        expected_rows += int((t_s[-1] - t_s[0]) // 600) + 1
    assert table.num_rows == expected_rows
    times = tmp_path / "times.txt"
    times.write_text("1993-07-15T05:00:00Z\n")
    code, _, err = _cli(capsys, "attitude-at", root, "--times", times, "--out", out_csv)
    assert code == 2 and "in no arc's span" in err


def test_run_with_its_own_local_cluster_from_the_command_line(data, tmp_path, capsys):
    root = tmp_path / "archive"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], arc_hours=1)
    ingest(root, [data["p1"]])
    code, out, err = _cli(capsys, "run", root, "--workers", 1)
    assert code == 0, err
    assert "local cluster of 1 workers on tcp://127.0.0.1:" in out
    assert "forward 1/2 arcs" in err  # the plain progress lines off a terminal
    assert [a["state"] for a in _arcs(root).values()] == ["done", "done"]
    assert not any((root / "tmp").iterdir())
    json_code, out, _ = _cli(capsys, "status", root, "--json")
    assert json_code == 0 and json.loads(out)["satellites"][0]["arcs"][0]["state"] == "done"


def test_a_write_error_during_a_run_leaves_the_catalog_consistent(
    data, tmp_path, scheduler, monkeypatch, capsys
):
    from attrecon.archive import runner

    root = tmp_path / "archive"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], arc_hours=1)
    ingest(root, [data["p1"]])

    def full(target, write):
        raise ArchiveError(f"cannot write {target}: No space left on device (the disk is full)")

    with monkeypatch.context() as m:
        m.setattr(runner, "durable_write", full)
        with pytest.raises(ArchiveError, match="No space left"):
            run(root, scheduler=scheduler)
    # The forward pass was committed arc by arc; no arc claims products it does not have.
    arcs = _arcs(root)
    assert all(a["state"] == "pending" and a["products"] is None for a in arcs.values())
    report = run(root, scheduler=scheduler)
    assert (report.forward_computed, report.smoothed) == (0, 2)
    assert all(a["state"] == "done" for a in _arcs(root).values())


def test_a_new_element_set_changes_only_the_arcs_it_serves(data, tmp_path, capsys):
    from attrecon.archive.layout import Archive
    from attrecon.archive.plan import satellite_plan

    root = tmp_path / "archive"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], arc_hours=1)
    ingest(root, [data["p1"], data["p2"]])

    def keys():
        with Archive(root) as archive:
            plan = satellite_plan(archive.catalog, archive.catalog.satellite("alexis"))
            return [a.inputs_key for a in plan.arcs]

    before = keys()
    scenario = load_scenario("alexis")
    # Ten days away: the arcs keep the set nearest them, and their keys.
    far = tmp_path / "far.tle"
    far.write_text("\n".join(scenario.orbit.tle_lines(scenario.epoch + 10 * 86400.0)) + "\n")
    code, out, _ = _cli(capsys, "add-orbit", root, far)
    assert code == 0 and "1 element sets of satellite" in out
    assert keys() == before
    # The same sets and one at 01:30, which serves the second arc from then on, and the third:
    # their keys change, the first arc's does not.
    near = tmp_path / "near.tle"
    near.write_text(
        (data["a"] / "orbit.tle").read_text()
        + "\n".join(scenario.orbit.tle_lines(scenario.epoch + 5400.0))
        + "\n"
    )
    code, out, _ = _cli(capsys, "add-orbit", root, near, near)
    assert code == 0 and out.count("element sets") == 1 and "already in the archive" in out
    after = keys()
    assert after[0] == before[0] and after[1] != before[1] and after[2] != before[2]


def test_an_oem_serves_the_arcs_it_covers(data, tmp_path, scheduler):
    """An OEM as a satellite's orbit source: indexed by its segments, chosen for the arcs
    inside them, and passed to the arc's reconstitution."""
    root = tmp_path / "archive"
    first, last = read_telemetry(data["p1"]).span()
    oem = tmp_path / "alexis.oem"
    write_oem(
        oem, load_orbit(data["a"] / "orbit.tle"), first - 600.0, last + 600.0, "ALEXIS", "1993-026A"
    )
    init(root, data["a"] / "spacecraft.toml", [oem], arc_hours=1)
    [report] = ingest(root, [data["p1"]])
    assert report.satellite == "alexis" and "IGRF-14" in report.identity
    assert status(root)["satellites"][0]["orbit_sources"] == [f"oem: {oem}"]
    run(root, scheduler=scheduler)
    arcs = _arcs(root)
    assert [a["state"] for a in arcs.values()] == ["done", "done"]
    for arc in arcs.values():
        assert (Path(arc["products"]) / "input_orbit.oem").read_bytes() == oem.read_bytes()


def test_a_run_limited_in_time_processes_only_its_arcs(data, tmp_path, scheduler):
    root = tmp_path / "archive"
    init(root, data["a"] / "spacecraft.toml", [data["a"] / "orbit.tle"], arc_hours=1)
    ingest(root, [data["p1"], data["p2"]])
    first, second, third = _arcs(root)
    report = run(root, scheduler=scheduler, last="1993-07-15T01:00:00Z")
    assert (report.forward_computed, report.smoothed) == (1, 1)
    arcs = _arcs(root)
    assert arcs[first]["products"] is not None and arcs[second]["products"] is None
    assert arcs[first]["reason"] == "other arcs' forward pass is not run yet"
    # From 01:00: the forward pass goes on from the first arc's calibration; only the arcs
    # from then on are smoothed, and the first one waits for a run that includes it.
    report = run(root, scheduler=scheduler, first="1993-07-15T01:00:00Z")
    assert (report.forward_computed, report.forward_reused, report.smoothed) == (1, 1, 1)
    arcs = _arcs(root)
    assert [arcs[a]["state"] for a in (first, second, third)] == ["pending", "done", "failed"]
    assert arcs[first]["reason"] == "another arc changed the calibration"
    # The second arc's prior was made from the whole forward pass already: only the first's
    # changed.
    report = run(root, scheduler=scheduler, loo_tolerance=0.0)
    assert (report.forward_computed, report.smoothed, report.smooth_kept) == (0, 1, 1)
    assert [a["state"] for a in _arcs(root).values()] == ["done", "done", "failed"]


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="Linux's /proc")
def test_a_workers_peak_memory_is_its_own_not_its_parents():
    """The peak memory a task reports is its worker process's: a worker started by a command
    that holds a lot (here 400 MB) reports what it used itself."""
    held = np.ones(50_000_000)
    code = "from attrecon.archive.tasks import _peak_rss_mb; print(_peak_rss_mb())"
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert held.sum() == 50_000_000
    assert float(child.stdout) < 300.0


def test_files_get_the_users_umask(data, tmp_path):
    import os
    import stat
    import subprocess
    import sys

    root = tmp_path / "archive"

    def command(*args):
        subprocess.run(
            [sys.executable, "-m", "attrecon.cli", "archive", *map(str, args)],
            check=True,
            capture_output=True,
            preexec_fn=lambda: os.umask(0o027),
        )

    command(
        "init",
        root,
        "--spacecraft",
        data["a"] / "spacecraft.toml",
        "--orbit",
        data["a"] / "orbit.tle",
    )
    command("ingest", root, data["p1"])
    paths = [root, *root.rglob("*")]
    assert len(paths) > 8
    for path in paths:
        mode = stat.S_IMODE(path.lstat().st_mode)
        if path.is_symlink():
            continue
        assert mode == (0o750 if path.is_dir() else 0o640), (path, oct(mode))


def test_the_packages_functions_are_not_shadowed_by_its_modules():
    """``attrecon.archive.ingest`` and ``.status`` stay the functions once the modules behind
    them are loaded (a module named like a function of its package replaces it on loading)."""
    import importlib

    import attrecon.archive as archive_package

    for module in ("ingestion", "status_table", "runner"):
        importlib.import_module(f"attrecon.archive.{module}")
    for name in ("init", "add_orbit", "ingest", "run", "status"):
        function = getattr(archive_package, name)
        assert callable(function) and function.__module__ == "attrecon.archive", name
