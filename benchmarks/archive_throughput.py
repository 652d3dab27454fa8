"""attrecon archive: throughput in satellite-days per minute with 1 and 2 local workers.

Usage: ``python benchmarks/archive_throughput.py [--days N] [--workers 1 2] [--pin]``.

A few days of the default scenario (simulated once into the temporary folder and reused) are
ingested into a fresh archive with UTC-day arcs and run with each number of workers: the whole
run, the forward pass (sequential: one satellite) and the smoothing pass (parallel over arcs)
are timed apart, and the largest peak memory of a worker over the arcs is read from the
catalog. ``reconstitute_smooth_day`` (one smoothed day, the whole command) is timed in its own
process for the per-day cost. ``--pin`` also runs the smoothing with each worker held to one
core, which shows the archive's own scaling: unpinned, one worker's ``reconstitute`` already
uses the second core (the core's filter and smoother hand their outputs to a second thread).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DAY_S = 86_400.0
FOLDER = Path(tempfile.gettempdir()) / "attrecon-bench-archive"


def _days_of_telemetry(days: int) -> Path:
    from attrecon.scenario import load_scenario
    from attrecon.simulation.run import simulate

    sim = FOLDER / f"sim-{days}d"
    if not (sim / "telemetry.csv").is_file():
        simulate(load_scenario("alexis"), sim, duration_s=days * DAY_S, seed=1)
    return sim


def _pin_workers(client) -> None:
    """Each worker's threads held to one core of its own."""

    def pin(core: int) -> None:
        for task in os.listdir("/proc/self/task"):
            os.sched_setaffinity(int(task), {core})

    for core, worker in enumerate(sorted(client.scheduler_info()["workers"])):
        client.run(pin, core % os.cpu_count(), workers=[worker])


def _archive_run(sim: Path, workers: int, pin: bool) -> dict:
    from attrecon.archive import ingest, init, run, status
    from attrecon.archive import runner as archive_runner

    root = FOLDER / f"archive-{workers}{'-pinned' if pin else ''}"
    shutil.rmtree(root, ignore_errors=True)
    init(root, sim / "spacecraft.toml", [sim / "orbit.tle"])
    ingest(root, [sim / "telemetry.csv"])
    if pin:
        start = archive_runner.Compute.start

        def pinned_start(self):
            fresh = self.client is None
            client = start(self)
            if fresh:
                _pin_workers(client)
            return client

        archive_runner.Compute.start = pinned_start
    began = time.perf_counter()
    report = run(root, workers=workers)
    seconds = time.perf_counter() - began
    arcs = status(root)["satellites"][0]["arcs"]
    days = sum((time_of(a["last_utc"]) - time_of(a["first_utc"])) / DAY_S for a in arcs)
    done = [a for a in arcs if a["state"] == "done"]
    shutil.rmtree(root, ignore_errors=True)
    return {
        "workers": workers,
        "pinned": pin,
        "arcs": len(arcs),
        "done": len(done),
        "satellite_days": days,
        "seconds": seconds,
        "forward_s": report.forward_s,
        "smooth_s": report.smooth_s,
        "satellite_days_per_min": days / (seconds / 60.0),
        "forward_cpu_s_per_day": report.forward_cpu_s / days,
        "smooth_cpu_s_per_day": report.smooth_cpu_s / days,
        "peak_worker_mb": max(a["peak_rss_mb"] for a in done),
    }


def time_of(text: str) -> float:
    from attrecon.times import Time

    return float(Time.from_utc(text).tai_ns) / 1e9


def _reconstitute_day(sim: Path) -> float:
    """The whole ``reconstitute`` of one smoothed day, in its own process."""
    from attrecon.pipeline import reconstitute

    day = FOLDER / "one-day"
    if not (day / "telemetry.csv").is_file():
        from attrecon.scenario import load_scenario
        from attrecon.simulation.run import simulate

        simulate(load_scenario("alexis"), day, duration_s=DAY_S, seed=1)
    out = FOLDER / "one-day-solution"
    began = time.perf_counter()
    reconstitute(day / "telemetry.csv", day / "orbit.tle", out)
    seconds = time.perf_counter() - began
    shutil.rmtree(out, ignore_errors=True)
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=int, default=4)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--pin", action="store_true", help="also with each worker on one core")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, *rest = args.child.split(":")
        if kind == "day":
            cpu = time.process_time()
            seconds = _reconstitute_day(_days_of_telemetry(args.days))
            print(json.dumps({"seconds": seconds, "cpu_s": time.process_time() - cpu}))
        else:
            workers, pin = int(rest[0]), rest[1] == "1"
            print(json.dumps(_archive_run(_days_of_telemetry(args.days), workers, pin)))
        return
    _days_of_telemetry(args.days)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, python "
        f"{platform.python_version()}; {args.days} simulated days of alexis, UTC-day arcs; "
        f"load average {os.getloadavg()[0]:.1f} at the start"
    )

    def child(what: str) -> dict:
        out = subprocess.run(
            [sys.executable, __file__, "--days", str(args.days), "--child", what],
            capture_output=True,
            text=True,
            check=False,
        )
        if out.returncode != 0:
            sys.exit(f"{what} failed: {(out.stderr.strip().splitlines() or ['?'])[-1]}")
        return json.loads(out.stdout.strip().splitlines()[-1])

    day = child("day")
    print(
        f"reconstitute_smooth_day (one process, whole command): {day['seconds']:.2f} s, "
        f"{day['cpu_s']:.2f} s CPU"
    )
    rows = []
    for pin in (False, True) if args.pin else (False,):
        for workers in args.workers:
            rows.append(child(f"run:{workers}:{int(pin)}"))
    print(
        f"{'workers':>7} {'pinned':>6} {'run s':>7} {'forward s':>9} {'smooth s':>8} "
        f"{'sat-days/min':>12} {'s per day':>9} {'CPU s/day fwd':>13} {'smooth':>6} "
        f"{'peak MB':>7}"
    )
    for r in rows:
        print(
            f"{r['workers']:>7} {'yes' if r['pinned'] else 'no':>6} {r['seconds']:7.1f} "
            f"{r['forward_s']:9.1f} {r['smooth_s']:8.1f} {r['satellite_days_per_min']:12.2f} "
            f"{r['seconds'] / r['satellite_days']:9.2f} {r['forward_cpu_s_per_day']:13.2f} "
            f"{r['smooth_cpu_s_per_day']:6.2f} {r['peak_worker_mb']:7.0f}"
        )
    for pin in (False, True):
        chosen = {r["workers"]: r for r in rows if r["pinned"] == pin}
        if 1 in chosen and 2 in chosen:
            print(
                f"smoothing pass, 2 workers against 1{' (pinned)' if pin else ''}: "
                f"{chosen[1]['smooth_s'] / chosen[2]['smooth_s']:.2f}x"
            )


if __name__ == "__main__":
    main()
