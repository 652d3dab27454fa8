"""The ``attrecon`` command line.

Every command reports bad input as one sentence on standard error and exits with status 2;
no traceback reaches the terminal for an error the user can fix.
"""

from __future__ import annotations

import argparse
import os
import sys
import time as wallclock
import warnings
from pathlib import Path

import numpy as np

from attrecon import __version__
from attrecon.errors import AttreconError, AttreconWarning

EXIT_USAGE = 2
EXIT_INTERNAL = 70
#: Largest table the environment command writes (about 1.5 GB of CSV).
MAX_ENVIRONMENT_ROWS = 10_000_000
#: The longest span `environment` tabulates: the interpolation table beneath it has a node every
#: 10 s whatever the output step (a year is 3.2 million nodes, about half a minute).
MAX_ENVIRONMENT_SPAN_S = 366 * 86400.0


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="attrecon",
        description="Attitude reconstitution of a small spinning satellite.",
    )
    parser.add_argument("--version", action="version", version=f"attrecon {__version__}")
    parser.add_argument(
        "--eop",
        metavar="FINALS",
        help="IERS finals2000A file to use instead of the bundled Earth-orientation table",
    )
    commands = parser.add_subparsers(dest="command", required=True)

    env = commands.add_parser(
        "environment",
        help="tabulate orbit, sun, eclipse, field and density along an orbit",
        description="Write what the environment models predict along an orbit, as CSV.",
    )
    source = env.add_mutually_exclusive_group(required=True)
    source.add_argument("--tle", metavar="FILE", help="two-line element set(s) or a CCSDS OMM")
    source.add_argument("--oem", metavar="FILE", help="CCSDS orbit ephemeris message (KVN)")
    env.add_argument("--start", required=True, metavar="ISO", help="UTC start, ISO 8601")
    env.add_argument("--stop", required=True, metavar="ISO", help="UTC stop, ISO 8601")
    env.add_argument(
        "--step", type=float, default=10.0, metavar="SECONDS", help="output step (default 10)"
    )
    env.add_argument("--out", required=True, metavar="FILE.csv", help="CSV file to write")

    sim = commands.add_parser(
        "simulate",
        help="fly a scenario and write its telemetry, orbit, truth and spacecraft file",
        description="Simulate a scenario: truth attitude, sensor telemetry and the ground's "
        "knowledge, written into one folder.",
    )
    sim.add_argument(
        "--scenario",
        default="alexis",
        metavar="NAME|FILE",
        help="embedded scenario name or a TOML file (default alexis)",
    )
    length = sim.add_mutually_exclusive_group()
    length.add_argument("--orbits", type=float, metavar="N", help="length in orbits")
    length.add_argument("--duration", type=float, metavar="SECONDS", help="length in seconds")
    sim.add_argument("--seed", type=int, metavar="N", help="random seed (default 1)")
    sim.add_argument(
        "--format", choices=("csv", "parquet"), default="csv", help="telemetry file format"
    )
    sim.add_argument(
        "--packets",
        action="store_true",
        help="also write the telemetry as CCSDS space packets (the shipped XTCE example)",
    )
    sim.add_argument("--out", required=True, metavar="DIR", help="output folder")

    ing = commands.add_parser(
        "ingest",
        help="decode CCSDS space packets with an XTCE definition into the telemetry table",
        description="Decode space packets with an XTCE definition, map their parameters to the "
        "telemetry columns and their on-board times to UTC (docs/telemetry.md, From packets).",
    )
    ing.add_argument("packets", nargs="+", metavar="PACKETS", help="files of space packets")
    ing.add_argument("--xtce", required=True, metavar="DEFINITION.xml", help="XTCE definition")
    ing.add_argument("--map", required=True, metavar="MAP.toml", help="parameters to columns")
    ing.add_argument("--clock", required=True, metavar="CLOCK.csv", help="clock correlation table")
    ing.add_argument("--out", required=True, metavar="FILE", help="telemetry .csv or .parquet")

    rec = commands.add_parser(
        "reconstitute",
        help="reconstitute the attitude history from telemetry, an orbit and the spacecraft file",
        description="Run the deterministic start, the square-root information filter and the "
        "smoother over the telemetry, and write the attitude history and its records.",
    )
    rec.add_argument("telemetry", metavar="TELEMETRY", help="telemetry file (.csv or .parquet)")
    rec.add_argument(
        "--orbit", required=True, metavar="FILE", help="TLE file, CCSDS OMM or CCSDS OEM"
    )
    rec.add_argument(
        "--spacecraft",
        metavar="FILE.toml",
        help="what the ground knows (default: spacecraft.toml beside the telemetry)",
    )
    rec.add_argument("--no-smooth", action="store_true", help="forward filter only")
    rec.add_argument(
        "--aem-version",
        type=int,
        choices=(1, 2),
        default=2,
        help="CCSDS AEM version of attitude.aem (default 2)",
    )
    rec.add_argument(
        "--calibration-in",
        metavar="FILE.json",
        help="start the constant parameters from an earlier arc's calibration (aged to this arc)",
    )
    rec.add_argument(
        "--calibration-out",
        metavar="FILE.json",
        help="write what this arc knows of the constant parameters, for the next arc",
    )
    rec.add_argument(
        "--frame",
        default="body",
        metavar="NAME",
        help="also write the attitude tables and the AEM of this frame: sun, mag, hor or a "
        "sighting frame of the spacecraft file (default body: the body's alone)",
    )
    rec.add_argument("--out", required=True, metavar="DIR", help="output folder")

    cal = commands.add_parser(
        "calibrate-mag",
        help="magnetometer bias, scale and non-orthogonality from |B| against IGRF-14",
        description="Fit the magnetometer's bias and symmetric scale/non-orthogonality matrix "
        "to the raw readings' magnitude against IGRF-14 along the orbit, without the attitude "
        "(TWOSTEP), and write the calibration as a fragment of the spacecraft file.",
    )
    cal.add_argument("telemetry", metavar="TELEMETRY", help="telemetry file (.csv or .parquet)")
    cal.add_argument("--orbit", required=True, metavar="FILE", help="TLE file or CCSDS OEM")
    cal.add_argument(
        "--spacecraft",
        metavar="FILE.toml",
        help="raw range and noise (default: spacecraft.toml beside the telemetry, if any)",
    )
    cal.add_argument(
        "--noise-nT", type=float, metavar="NT", help="reading noise per axis, 1-sigma [nT]"
    )
    cal.add_argument(
        "--model",
        choices=("auto", "full", "diagonal", "bias"),
        default="auto",
        help="parameters to fit (default auto: the fullest model the data determine)",
    )
    cal.add_argument("--residuals", metavar="FILE.csv", help="also write the per-reading |B|")
    cal.add_argument("--out", required=True, metavar="FILE.toml", help="calibration to write")

    at = commands.add_parser(
        "attitude-at",
        help="attitude at requested times, propagated from the nearest solution epoch",
        description="Attitude and rate at any times inside a solution's span, propagated with "
        "the filter's dynamics from the solution epoch at or before each time.",
    )
    at.add_argument("solution", metavar="SOLUTION_DIR")
    when = at.add_mutually_exclusive_group(required=True)
    when.add_argument("--times", metavar="FILE", help="one ISO 8601 UTC time per line")
    when.add_argument("--step", type=float, metavar="SECONDS", help="every SECONDS over the span")
    at.add_argument(
        "--frame",
        default="body",
        metavar="NAME",
        help="the frame whose attitude to write: body (default), sun, mag, hor or a sighting "
        "frame of the solution's spacecraft file",
    )
    at.add_argument("--out", required=True, metavar="FILE.csv")

    rep = commands.add_parser(
        "report",
        help="one self-contained HTML page with the solution's figures and tables",
        description="Write an HTML report of a solution (figures embedded), with the errors "
        "against a simulator's truth when one is given.",
    )
    rep.add_argument("solution", metavar="SOLUTION_DIR")
    rep.add_argument("--truth", metavar="TRUTH_DIR", help="a simulator's output folder")
    rep.add_argument("--out", required=True, metavar="report.html")

    ev = commands.add_parser(
        "evaluate",
        help="compare a solution with a simulator's truth",
        description="Compare a reconstituted solution with the truth of a simulated arc.",
    )
    ev.add_argument("solution", metavar="SOLUTION_DIR")
    ev.add_argument("truth", metavar="TRUTH_DIR")
    ev.add_argument(
        "--after",
        type=float,
        default=600.0,
        metavar="SECONDS",
        help="statistics from this long after the start (default 600)",
    )
    ev.add_argument("--out", required=True, metavar="FILE.json")

    cmp = commands.add_parser(
        "compare",
        help="compare two attitude histories (solutions, tables, truths or AEMs)",
        description="The attitude and rate differences of A from B at the epochs they share. "
        "A and B are each a solution folder, a simulator's output folder, an attitude table "
        "(.csv, .parquet) or a CCSDS AEM (.aem).",
    )
    cmp.add_argument("a", metavar="A")
    cmp.add_argument("b", metavar="B")
    cmp.add_argument(
        "--after",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="statistics from this long after the later of the two starts (default 0)",
    )
    cmp.add_argument("--out", metavar="FILE.json", help="also write the figures as JSON")

    from attrecon.archive.commands import add_archive_parser

    add_archive_parser(commands)

    demo = commands.add_parser(
        "demo",
        help="run the main job on the embedded default scenario",
        description="Run on the embedded default (ALEXIS-like) scenario and print a summary.",
    )
    demo.add_argument("--out", default="out/demo", metavar="DIR", help="output folder")
    return parser


def _load_orbit(path: str):
    from attrecon.orbit import load_orbit

    if not Path(path).is_file():
        raise AttreconError(f"the orbit file {path} does not exist")
    return load_orbit(path)


def _environment_table(orbit, start, stop, step_s: float, out: Path) -> list[str]:
    from attrecon.environment.table import EnvironmentTable
    from attrecon.io import write_csv
    from attrecon.products.environment import environment_columns, summary_lines
    from attrecon.times import Time

    if not np.isfinite(step_s) or step_s <= 0:
        raise AttreconError(f"--step must be a positive number of seconds, got {step_s}")
    if stop.tai_ns <= start.tai_ns:
        raise AttreconError(f"--stop {stop.utc_iso()} must be after --start {start.utc_iso()}")
    if stop - start > MAX_ENVIRONMENT_SPAN_S:
        raise AttreconError(
            f"the span {start.utc_iso(0)} .. {stop.utc_iso(0)} is {(stop - start) / 86400:.0f} "
            f"days, more than {MAX_ENVIRONMENT_SPAN_S / 86400:g}; tabulate it a year at a time"
        )
    rows = int((stop - start) // step_s) + 1
    if rows > MAX_ENVIRONMENT_ROWS:
        raise AttreconError(
            f"the table would have {rows:,} rows, more than {MAX_ENVIRONMENT_ROWS:,}; "
            f"use a larger --step or a shorter span"
        )
    table = EnvironmentTable.build(orbit, start, stop)
    times = Time.grid(start, stop, step_s)
    sample = table.at(times.seconds_since(start))
    write_csv(out, environment_columns(times, sample))
    return summary_lines(times, sample)


def _command_environment(args) -> None:
    from attrecon.times import Time

    start = Time.from_utc(args.start)
    stop = Time.from_utc(args.stop)
    orbit = _load_orbit(args.tle or args.oem)
    began = wallclock.perf_counter()
    lines = _environment_table(orbit, start, stop, args.step, Path(args.out))
    print("\n".join(lines))
    print(f"wrote     {args.out} in {wallclock.perf_counter() - began:.2f} s")


def _command_simulate(args) -> None:
    from attrecon.progress import Progress
    from attrecon.scenario import load_scenario
    from attrecon.simulation.run import simulate

    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        duration = args.duration
    elif args.orbits is not None:
        if not (np.isfinite(args.orbits) and args.orbits > 0):
            raise AttreconError(f"--orbits must be a positive number, got {args.orbits}")
        duration = args.orbits * scenario.period_s
    else:
        duration = scenario.duration_s or scenario.orbits * scenario.period_s
    seed = (
        args.seed if args.seed is not None else (scenario.seed if scenario.seed is not None else 1)
    )
    if seed < 0:
        raise AttreconError(f"--seed must be zero or positive, got {seed}")
    result = simulate(
        scenario,
        args.out,
        duration_s=duration,
        seed=seed,
        telemetry_format=args.format,
        progress=Progress(enabled=True),
        packets=args.packets,
    )
    print("\n".join(result.summary_lines()))


def _command_ingest(args) -> None:
    from attrecon.ingest import ingest

    result = ingest(args.packets, args.xtce, args.map, args.clock, args.out)
    print("\n".join(result.summary_lines()))
    print(f"wrote     {args.out}")


def _command_reconstitute(args) -> None:
    from attrecon.pipeline import reconstitute
    from attrecon.progress import Progress

    run = reconstitute(
        args.telemetry,
        args.orbit,
        args.out,
        spacecraft_path=args.spacecraft,
        smooth=not args.no_smooth,
        progress=Progress(enabled=True),
        aem_version=args.aem_version,
        calibration_in=args.calibration_in,
        calibration_out=args.calibration_out,
        frame=args.frame,
    )
    for line in _solution_lines(run.summary):
        print(line)


def _solution_lines(summary: dict) -> list[str]:
    start = summary["start"]
    lines = [f"start     {start['method']} at {start['time_utc']}"]
    for sensor, counts in summary["measurements"].items():
        if counts["available"]:
            line = f"{sensor:<9} {counts['used']} used, {counts['rejected']} rejected"
            reasons = {r: n for r, n in counts.get("by_reason", {}).items() if r != "before start"}
            if reasons:
                line += " (" + ", ".join(f"{r} {n}" for r, n in reasons.items()) + ")"
            lines.append(line)
    handling = summary.get("fault_handling", {})
    for span in handling.get("failed_spans", []):
        lines.append(
            f"failed    {span['sensor']} {span['start_utc']} .. {span['end_utc']}: "
            f"{span['measurements_excluded']} excluded"
        )
    for entry in handling.get("restarts", []):
        lines.append(f"restart   at {entry['time_utc']}, lost since {entry['lost_since_utc']}")
    for entry in handling.get("reinitializations", []):
        lines.append(f"reinit    at {entry['time_utc']}, after a gap of {entry['gap_s']:.0f} s")
    for reason, count in summary["telemetry_rows_rejected"].items():
        lines.append(f"dropped   {count} telemetry rows: {reason}")
    return lines


def _command_calibrate_mag(args) -> None:
    from attrecon import __version__
    from attrecon.calibration.magnetometer import calibration_toml
    from attrecon.calibration.telemetry_fit import calibrate_telemetry, residual_columns
    from attrecon.io import atomic_path, write_csv

    run = calibrate_telemetry(
        args.telemetry, args.orbit, args.spacecraft, noise_nT=args.noise_nT, model=args.model
    )
    text = calibration_toml(
        run.fit,
        {
            "software": f"attrecon {__version__}",
            "telemetry": str(args.telemetry),
            "orbit": str(args.orbit),
            "span_utc": [run.times[0].utc_iso(0), run.times[-1].utc_iso(0)],
        },
    )
    if args.residuals:
        write_csv(args.residuals, residual_columns(run))
    with atomic_path(args.out) as temporary:
        temporary.write_text(text)
    print("\n".join(run.summary_lines()))
    print(f"wrote     {args.out}" + (f" and {args.residuals}" if args.residuals else ""))


#: Times per chunk of ``attitude-at`` (about 40 MB of tables each).
ATTITUDE_AT_CHUNK = 100_000
#: The longest table ``attitude-at --step`` makes: a day at 500 Hz, about 15 GB of CSV.
MAX_ATTITUDE_AT_ROWS = 50_000_000


def _command_attitude_at(args) -> None:
    import numpy as np

    from attrecon.io import append_csv, atomic_path
    from attrecon.products.attitude_at import (
        AttitudePropagator,
        attitude_at_columns,
        read_times_file,
    )
    from attrecon.products.solution import Solution
    from attrecon.times import Time

    solution = Solution.load(args.solution)
    if args.times:
        times = read_times_file(args.times)
    else:
        if not np.isfinite(args.step) or args.step <= 0:
            raise AttreconError(f"--step must be a positive number of seconds, got {args.step}")
        span_s = float(solution.t_s[-1] - solution.t_s[0])
        rows = int(span_s / args.step) + 1
        if rows > MAX_ATTITUDE_AT_ROWS:
            raise AttreconError(
                f"--step {args.step:g} s over the solution's {span_s:.0f} s would be {rows:,} "
                f"rows, more than {MAX_ATTITUDE_AT_ROWS:,}; give a longer step or --times"
            )
        times = Time.grid(
            solution.epoch + float(solution.t_s[0]),
            solution.epoch + float(solution.t_s[-1]),
            args.step,
        )
    frame = None
    if args.frame != "body":
        from attrecon.products.frame_output import (
            frame_columns,
            frame_mounting,
            parameter_misalignment,
        )
        from attrecon.products.solution import SPACECRAFT_COPY
        from attrecon.scenario import load_knowledge

        knowledge = load_knowledge(Path(args.solution) / SPACECRAFT_COPY)
        frame = frame_mounting(
            knowledge,
            args.frame,
            parameter_misalignment(solution.parameters),
            solution.summary.get("body_from_sighting_frame"),
        )
    propagator = AttitudePropagator(solution)
    propagator.check_span(times)
    # In chunks: a day at a payload's event rate is millions of rows.
    with atomic_path(args.out) as temporary:
        for first in range(0, len(times), ATTITUDE_AT_CHUNK):
            chunk = times[first : first + ATTITUDE_AT_CHUNK]
            columns = attitude_at_columns(chunk, *propagator.at(chunk))
            if frame is not None:
                columns = frame_columns(args.frame, columns, frame)
            append_csv(temporary, columns, header=first == 0)
    print(f"wrote     {len(times)} attitudes to {args.out}")


def _command_report(args) -> None:
    from attrecon.products.report import make_report

    path = make_report(args.solution, args.out, truth_dir=args.truth)
    print(f"wrote     {path} (figures in {path.parent / (path.stem + '_figures')})")


def _command_evaluate(args) -> None:
    import json

    from attrecon.io import atomic_path
    from attrecon.products.evaluate import Truth, evaluate
    from attrecon.products.solution import Solution

    if args.after < 0 or not np.isfinite(args.after):
        raise AttreconError(f"--after must be a non-negative number of seconds, got {args.after}")
    metrics = evaluate(Solution.load(args.solution), Truth.load(args.truth), after_s=args.after)
    lines = _metric_lines(metrics)
    with atomic_path(args.out) as temporary:
        temporary.write_text(json.dumps(metrics, indent=2) + "\n")
    for line in lines:
        print(line)


def _command_compare(args) -> None:
    import json

    from attrecon.io import atomic_path
    from attrecon.products.compare import compare, load_history

    if args.after < 0 or not np.isfinite(args.after):
        raise AttreconError(f"--after must be a non-negative number of seconds, got {args.after}")
    result = compare(load_history(args.a), load_history(args.b), after_s=args.after)
    if args.out:
        with atomic_path(args.out) as temporary:
            temporary.write_text(json.dumps(result, indent=2) + "\n")
    print(f"epochs    {result['epochs']} in common, {result['first_utc']} .. {result['last_utc']}")
    for label, key in (
        ("attitude", "attitude_difference_deg"),
        ("spin axis", "spin_axis_difference_deg"),
        ("phase", "spin_phase_difference_deg"),
    ):
        v = result[key]
        print(f"{label:<9} rms {v['rms']:.4f}  p99 {v['p99']:.4f}  max {v['max']:.4f} deg")
    rate = result["rate_difference_rel"]
    if rate is not None:
        print(f"rate      rms {rate['rms']:.2e}  max {rate['max']:.2e} of B's rate")


def _metric_lines(m: dict) -> list[str]:
    att = m["attitude_error_deg"]
    if "spin_axis_error_deg" not in m:  # the gyro estimator's figures
        lines = [
            f"first fix {m['init_error_deg']:.3f} deg from the truth",
            f"attitude  rms {att['rms']:.4f}  p99 {att['p99']:.4f}  max {att['max']:.4f} deg "
            f"(after {m['after_s']:.0f} s)",
            "mag bias  error " + ", ".join(f"{v:+.1f}" for v in m["mag_bias_error_nT"]) + " nT",
        ]
        if "gyro_bias_error_rad_s" in m:
            lines.append(
                "gyro bias error "
                + ", ".join(f"{v * 1e3:+.3f}" for v in m["gyro_bias_error_rad_s"])
                + " mrad/s"
            )
        return [
            *lines,
            f"3-sigma   {m['fraction_outside_3sigma']:.4f} of epochs outside; mean NEES "
            f"{m['nees_mean']:.2f} (3 when consistent)",
        ]
    return [
        f"first fix {m['init_error_deg']:.3f} deg from the truth",
        f"attitude  rms {att['rms']:.4f}  p99 {att['p99']:.4f}  max {att['max']:.4f} deg "
        f"(after {m['after_s']:.0f} s)",
        f"spin axis rms {m['spin_axis_error_deg']['rms']:.4f} deg; spin phase rms "
        f"{m['spin_phase_error_deg']['rms']:.4f} deg",
        "rate      max relative error after 560 s "
        + (
            f"{m['rate_error_rel_max_after_560s']:.2e}"
            if m["rate_error_rel_max_after_560s"] is not None
            else "n/a (the solution ends before)"
        ),
        "mag bias  error " + ", ".join(f"{v:+.1f}" for v in m["mag_bias_error_nT"]) + " nT",
        f"eddy      relative error {m['eddy_factor_rel_error']:+.3f}",
        f"3-sigma   {m['fraction_outside_3sigma']:.4f} of epochs outside; mean NEES "
        f"{m['nees_mean']:.2f} (3 when consistent)",
    ]


def _command_demo(args) -> None:
    """One orbit of the default scenario: simulate, reconstitute, evaluate."""
    import json

    from attrecon.io import atomic_path
    from attrecon.pipeline import reconstitute
    from attrecon.products.evaluate import Truth, evaluate
    from attrecon.products.solution import Solution
    from attrecon.progress import Progress
    from attrecon.scenario import DEFAULT_SCENARIO, load_scenario
    from attrecon.simulation.run import simulate

    scenario = load_scenario(DEFAULT_SCENARIO)
    out = Path(args.out)
    print(f"attrecon demo: scenario {scenario.name}: {scenario.description}")
    progress = Progress(enabled=True)
    began = wallclock.perf_counter()
    result = simulate(
        scenario, out / "simulation", duration_s=scenario.period_s, seed=1, progress=progress
    )
    print("\n".join(result.summary_lines()))
    sim = out / "simulation"
    run = reconstitute(
        sim / "telemetry.csv", sim / "orbit.tle", out / "solution", progress=progress
    )
    print("\n".join(_solution_lines(run.summary)))
    metrics = evaluate(Solution.load(out / "solution"), Truth.load(sim))
    with atomic_path(out / "evaluation.json") as temporary:
        temporary.write_text(json.dumps(metrics, indent=2) + "\n")
    print("\n".join(_metric_lines(metrics)))
    print(
        f"wrote     {sim}, {out / 'solution'} and {out / 'evaluation.json'} in "
        f"{wallclock.perf_counter() - began:.1f} s"
    )


def _command_archive(args) -> None:
    from attrecon.archive.commands import archive_command

    archive_command(args)


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    warnings.simplefilter("default", AttreconWarning)
    warnings.formatwarning = lambda message, category, *rest: f"attrecon: warning: {message}\n"
    try:
        if getattr(args, "out", None) is not None and not str(args.out).strip():
            raise AttreconError("--out is empty; give a file or folder name")
        if args.eop:
            from attrecon.times import use_earth_orientation_file

            if not Path(args.eop).is_file():
                what = "is a folder" if Path(args.eop).is_dir() else "does not exist"
                raise AttreconError(f"the Earth-orientation file {args.eop} {what}")
            use_earth_orientation_file(args.eop)
        commands = {
            "environment": _command_environment,
            "simulate": _command_simulate,
            "ingest": _command_ingest,
            "reconstitute": _command_reconstitute,
            "calibrate-mag": _command_calibrate_mag,
            "evaluate": _command_evaluate,
            "compare": _command_compare,
            "attitude-at": _command_attitude_at,
            "report": _command_report,
            "demo": _command_demo,
            "archive": _command_archive,
        }
        commands[args.command](args)
    except AttreconError as exc:
        print(f"attrecon: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"attrecon: error: {exc.strerror or exc}: {exc.filename or ''}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("attrecon: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not bad input: one line, unless debugging
        if os.environ.get("ATTRECON_DEBUG"):
            raise
        print(
            f"attrecon: internal error: {type(exc).__name__}: {exc} (set ATTRECON_DEBUG=1 for "
            f"the traceback, and please report it)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    return 0


if __name__ == "__main__":
    sys.exit(main())
