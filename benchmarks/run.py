"""attrecon benchmarks: wall time (median of repeated runs) and peak memory.

Usage: ``python benchmarks/run.py [NAME ...] [--repeat N] [--against DIR]`` (``make bench``
runs them all). Each benchmark runs in a fresh subprocess so its peak resident memory is its own.
``--against DIR`` takes another checkout with its own ``.venv`` built and alternates its runs
with this build's, so that both see the same hour of a shared machine.
Results print as a table; copy them into benchmarks/README.md with the machine they ran on.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DAY_S = 86_400.0


def _alexis_orbit(folder: Path):
    from attrecon.orbit import load_orbit
    from attrecon.scenario import load_scenario

    scenario = load_scenario("alexis")
    line1, line2 = scenario.orbit.tle_lines(scenario.epoch)
    path = folder / "alexis.tle"
    path.write_text(f"{line1}\n{line2}\n")
    return scenario.epoch, load_orbit(path)


def bench_environment_day(folder: Path) -> dict:
    """The environment table for one day, sampled at 1 Hz (86 401 epochs)."""
    from attrecon.environment.table import EnvironmentTable
    from attrecon.times import Time

    start, orbit = _alexis_orbit(folder)
    stop = start + DAY_S
    began = time.perf_counter()
    table = EnvironmentTable.build(orbit, start, stop)
    built = time.perf_counter()
    times = Time.grid(start, stop, 1.0)
    table.at(times.seconds_since(start))
    done = time.perf_counter()
    return {"seconds": done - began, "build_s": built - began, "sample_s": done - built}


def bench_environment_day_csv(folder: Path) -> dict:
    """``attrecon environment`` for one day at 1 Hz, CSV written (the whole command)."""
    from attrecon.cli import main
    from attrecon.scenario import load_scenario

    scenario = load_scenario("alexis")
    _alexis_orbit(folder)
    start = scenario.epoch
    began = time.perf_counter()
    code = main(
        [
            "environment",
            "--tle",
            str(folder / "alexis.tle"),
            "--start",
            start.utc_iso(),
            "--stop",
            (start + DAY_S).utc_iso(),
            "--step",
            "1",
            "--out",
            str(folder / "env.csv"),
        ]
    )
    if code != 0:
        raise RuntimeError("the environment command failed")
    return {"seconds": time.perf_counter() - began}


def bench_simulate_day(folder: Path) -> dict:
    """``attrecon simulate`` for one day of the default scenario, every output written."""
    from attrecon.scenario import load_scenario
    from attrecon.simulation.run import simulate

    scenario = load_scenario("alexis")
    began = time.perf_counter()
    simulate(scenario, folder / "sim", duration_s=DAY_S, seed=1)
    return {"seconds": time.perf_counter() - began}


_DAY_TELEMETRY = Path(tempfile.gettempdir()) / "attrecon-bench-day"


def _day_of_telemetry() -> Path:
    """One simulated day of the default scenario, made once and reused by the runs."""
    from attrecon.scenario import load_scenario
    from attrecon.simulation.run import simulate

    if not (_DAY_TELEMETRY / "telemetry.csv").is_file():
        simulate(load_scenario("alexis"), _DAY_TELEMETRY, duration_s=DAY_S, seed=1)
    return _DAY_TELEMETRY


def bench_reconstitute_day(folder: Path, smooth: bool = False) -> dict:
    """``reconstitute`` for one day of 1 Hz telemetry: reading, environment, start, filter
    (and smoother), every product written."""
    from attrecon.pipeline import reconstitute

    sim = _day_of_telemetry()
    began = time.perf_counter()
    run = reconstitute(sim / "telemetry.csv", sim / "orbit.tle", folder / "rec", smooth=smooth)
    seconds = time.perf_counter() - began
    epochs = run.filter_result.counts["epochs"]
    return {"seconds": seconds, "epochs": epochs, "us_per_epoch": 1e6 * seconds / epochs}


def bench_estimate_smooth_day(folder: Path) -> dict:
    """What ``reconstitute`` computes for one day of 1 Hz telemetry: the environment table,
    the measurement stream, the start, the filter and the smoother. The telemetry is read
    before the clock starts and no product is written (``reconstitute_smooth_day`` times the
    whole command). ``python_s`` is the time outside the core's calls (the Earth-orientation
    table's reading, the field model's synthesis, the measurement stream's assembly, the
    filter, the smoother): the rest of the environment table, the start and the glue around
    them."""
    from attrecon import _core
    from attrecon.estimation.run import run_filter
    from attrecon.orbit import load_orbit
    from attrecon.progress import Progress
    from attrecon.scenario import load_knowledge
    from attrecon.telemetry import read_telemetry

    # The time inside the core's calls (the smoother's is timed below).
    core_s = 0.0
    originals = {
        name: getattr(_core, name)
        for name in (
            "fixed_width_columns",
            "field_synthesis",
            "measurement_stream",
            "estimator_run",
        )
    }

    def timed(function):
        def call(*args, **kwargs):
            nonlocal core_s
            began = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                core_s += time.perf_counter() - began

        return call

    for name, function in originals.items():
        setattr(_core, name, timed(function))

    sim = _day_of_telemetry()
    knowledge = load_knowledge(sim / "spacecraft.toml")
    orbit = load_orbit(sim / "orbit.tle")
    telemetry = read_telemetry(sim / "telemetry.csv")
    began = time.perf_counter()
    run = run_filter(telemetry, orbit, knowledge, Progress(enabled=False), keep_record=True)
    filtered = time.perf_counter()
    run.filter_result.smooth(consistency=False)
    seconds = time.perf_counter() - began
    core_s += seconds - (filtered - began)
    for name, function in originals.items():
        setattr(_core, name, function)
    epochs = run.filter_result.counts["epochs"]
    return {
        "seconds": seconds,
        "filter_s": filtered - began,
        "smoother_s": seconds - (filtered - began),
        "python_s": seconds - core_s,
        "us_per_epoch": 1e6 * seconds / epochs,
    }


_ORBIT_SOLUTION = Path(tempfile.gettempdir()) / "attrecon-bench-orbit"

#: attitude-at's rate in the benchmark: a payload's event times come far faster than 1 Hz.
ATTITUDE_AT_STEP_S = 0.01


def _orbit_solution() -> Path:
    """One orbit of the default scenario, simulated and reconstituted once and reused."""
    from attrecon.pipeline import reconstitute
    from attrecon.scenario import load_scenario
    from attrecon.simulation.run import simulate

    solution = _ORBIT_SOLUTION / "rec"
    if not (solution / "summary.json").is_file():
        scenario = load_scenario("alexis")
        sim = _ORBIT_SOLUTION / "sim"
        simulate(scenario, sim, duration_s=scenario.period_s, seed=1)
        reconstitute(sim / "telemetry.csv", sim / "orbit.tle", solution)
    return solution


def bench_attitude_at_orbit(folder: Path) -> dict:
    """``attrecon attitude-at`` every 10 ms over one orbit's solution (about 600 000 times),
    the CSV written."""
    from attrecon.cli import main

    solution = _orbit_solution()
    out = folder / "attitude_at.csv"
    began = time.perf_counter()
    code = main(
        ["attitude-at", str(solution), "--step", str(ATTITUDE_AT_STEP_S), "--out", str(out)]
    )
    seconds = time.perf_counter() - began
    if code != 0:
        raise RuntimeError("the attitude-at command failed")
    with out.open("rb") as f:
        times = sum(1 for _ in f) - 1
    return {"seconds": seconds, "times": times, "us_per_time": 1e6 * seconds / times}


BENCHMARKS = {
    "environment_day": bench_environment_day,
    "environment_day_csv": bench_environment_day_csv,
    "simulate_day": bench_simulate_day,
    "reconstitute_day": bench_reconstitute_day,
    "reconstitute_smooth_day": lambda folder: bench_reconstitute_day(folder, smooth=True),
    "estimate_smooth_day": bench_estimate_smooth_day,
    "attitude_at_orbit": bench_attitude_at_orbit,
}


def _run_one(name: str) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        result = BENCHMARKS[name](Path(folder))
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return result


def _prepare(names) -> None:
    # In a child: a process's peak RSS carries over fork and exec, so simulating the day here
    # would set every later benchmark's figure.
    if any(name.startswith(("reconstitute", "estimate", "attitude_at")) for name in names):
        subprocess.run([sys.executable, __file__, "--prepare"], check=True)


def _commit(folder: Path) -> str:
    """The checkout's commit, for the table's header ("?" outside git)."""
    out = subprocess.run(
        ["git", "-C", str(folder), "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
        check=False,
    )
    return out.stdout.strip() or "?"


def _child(python: str, script: str, name: str) -> dict:
    out = subprocess.run(
        [python, script, "--child", name], capture_output=True, text=True, check=False
    )
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["no message"])[-1]
        sys.exit(f"{name} failed with {script}: {last}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=", ".join(BENCHMARKS))
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--against",
        type=Path,
        metavar="DIR",
        help="another attrecon checkout with its .venv built; its runs alternate with these",
    )
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--prepare", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.prepare:
        _day_of_telemetry()
        _orbit_solution()
        return
    if args.child:
        print(json.dumps(_run_one(args.child)))
        return
    names = args.names or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark {unknown[0]}; choose from {', '.join(BENCHMARKS)}")
    here = Path(__file__).resolve().parent.parent
    builds = [("this", sys.executable, __file__, here)]
    if args.against is not None:
        other = args.against.resolve()
        python, script = other / ".venv" / "bin" / "python", other / "benchmarks" / "run.py"
        if not python.is_file() or not script.is_file():
            parser.error(f"--against {args.against}: expected {python} and {script}")
        builds.append(("against", str(python), str(script), other))
    _prepare(names)
    print(
        f"machine: {platform.machine()}, {platform.processor() or platform.platform()}, "
        f"python {platform.python_version()}"
    )
    for label, _, _, folder in builds:
        print(f"build {label}: {folder} at {_commit(folder)}")
    print(f"{'benchmark':<32} {'median s':>9} {'min s':>8} {'max s':>8} {'peak MB':>8}  runs")
    for name in names:
        runs = {label: [] for label, *_ in builds}
        for i in range(args.repeat):
            # Alternate which build goes first, so that neither always runs in the other's wake.
            for label, python, script, _ in builds if i % 2 == 0 else builds[::-1]:
                runs[label].append(_child(python, script, name))
        for label, build_runs in runs.items():
            row = name if len(builds) == 1 else f"{name} ({label})"
            seconds = [r["seconds"] for r in build_runs]
            peak = max(r["peak_rss_mb"] for r in build_runs)
            extra = {
                key: statistics.median(r[key] for r in build_runs)
                for key in build_runs[0]
                if key not in ("seconds", "peak_rss_mb")
            }
            detail = ", ".join(f"{k} {v:.3f}" for k, v in extra.items())
            print(
                f"{row:<32} {statistics.median(seconds):9.3f} {min(seconds):8.3f} "
                f"{max(seconds):8.3f} {peak:8.0f}  {len(build_runs)}"
                + (f"  ({detail})" if detail else "")
            )


if __name__ == "__main__":
    main()
