"""``attrecon archive VERB``: the subcommands' arguments and what each prints. The heavy
modules are imported when a verb runs, so that the command line starts fast."""

from __future__ import annotations

import argparse
import json
import sys

from attrecon.errors import ArchiveError

#: Times per chunk of ``archive attitude-at`` (about 40 MB of tables each).
ATTITUDE_AT_CHUNK = 100_000
#: The longest table ``archive attitude-at --step`` makes.
MAX_ATTITUDE_AT_ROWS = 50_000_000


def add_archive_parser(commands) -> None:
    archive = commands.add_parser(
        "archive",
        help="a ground station's archive: months of passes of several satellites, resumable",
        description="Keep a ground station's telemetry of several satellites, reconstitute it "
        "arc by arc with the calibration carried across arcs, on Dask (docs/archive.md).",
    )
    verbs = archive.add_subparsers(dest="verb", required=True)

    init = verbs.add_parser(
        "init",
        help="a new archive, or a satellite added to one",
        description="Create the archive DIR (or open it) and add a satellite with its "
        "spacecraft file and orbit sources.",
    )
    init.add_argument("dir", metavar="DIR")
    init.add_argument("--spacecraft", required=True, metavar="FILE.toml")
    init.add_argument(
        "--orbit",
        required=True,
        action="append",
        metavar="FILE",
        help="TLE file, CCSDS OMM or OEM (repeat for several)",
    )
    init.add_argument(
        "--satellite", metavar="NAME", help="the satellite's name (default: the spacecraft's)"
    )
    init.add_argument(
        "--arc-hours",
        type=int,
        default=24,
        metavar="H",
        help="arc length, a divisor of 24 (default 24: UTC days)",
    )
    init.add_argument(
        "--split-gap-hours",
        type=float,
        metavar="G",
        help="also split an arc where its telemetry has a gap longer than G hours",
    )
    init.add_argument(
        "--field-check-percent",
        type=float,
        default=3.0,
        metavar="P",
        help="bound on a file's |B| against IGRF-14 along the orbit that identifies it as this "
        "satellite's (default 3; 0: by its span only)",
    )

    add_orbit = verbs.add_parser(
        "add-orbit",
        help="add element sets or OEMs to a satellite",
        description="Add orbit sources (TLE, OMM, OEM) to a satellite of the archive.",
    )
    add_orbit.add_argument("dir", metavar="DIR")
    add_orbit.add_argument("--satellite", metavar="NAME")
    add_orbit.add_argument("files", nargs="+", metavar="FILE")

    ingest = verbs.add_parser(
        "ingest",
        help="add telemetry files (CSV or Parquet) to the archive",
        description="Ingest telemetry files: each once (by content), merged with what the "
        "archive holds, duplicates dropped and counted, each file checked to be the "
        "satellite's.",
    )
    ingest.add_argument("dir", metavar="DIR")
    ingest.add_argument("files", nargs="+", metavar="FILE")
    ingest.add_argument("--satellite", metavar="NAME")

    run = verbs.add_parser(
        "run",
        help="reconstitute the arcs that changed, and the merged products",
        description="The forward pass (calibration carried arc to arc, per satellite), then "
        "every arc's smoothed products with the leave-one-out calibration; only what changed.",
    )
    run.add_argument("dir", metavar="DIR")
    where = run.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="local Dask workers on 127.0.0.1 (default: one per core)",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, tcp://HOST:PORT or tls://HOST:PORT",
    )
    run.add_argument("--from", dest="first", metavar="DATE", help="only arcs from this UTC date")
    run.add_argument("--to", dest="last", metavar="DATE", help="only arcs before this UTC date")
    run.add_argument("--satellite", metavar="NAME")
    run.add_argument(
        "--loo-tolerance",
        type=float,
        metavar="X",
        help="smooth an arc again when its leave-one-out prior moved by more than X of its "
        "sigma (default 0.1; 0: whenever it moved)",
    )

    status = verbs.add_parser(
        "status",
        help="a table per satellite and arc",
        description="Per satellite and arc: span, rows, measurements used and rejected, the "
        "spin phase's sigma, the whitened residuals' rms per sensor, and the state.",
    )
    status.add_argument("dir", metavar="DIR")
    status.add_argument("--satellite", metavar="NAME")
    status.add_argument("--json", action="store_true", help="as JSON")

    at = verbs.add_parser(
        "attitude-at",
        help="attitude at requested times across a satellite's arcs",
        description="Attitude and rate at any times inside a satellite's done arcs, each from "
        "the arc holding it (as attrecon attitude-at).",
    )
    at.add_argument("dir", metavar="DIR")
    at.add_argument("--satellite", metavar="NAME")
    when = at.add_mutually_exclusive_group(required=True)
    when.add_argument("--times", metavar="FILE", help="one ISO 8601 UTC time per line")
    when.add_argument("--step", type=float, metavar="SECONDS", help="every SECONDS in each arc")
    at.add_argument("--out", required=True, metavar="FILE.csv")


def archive_command(args: argparse.Namespace) -> None:
    {
        "init": _init,
        "add-orbit": _add_orbit,
        "ingest": _ingest,
        "run": _run,
        "status": _status,
        "attitude-at": _attitude_at,
    }[args.verb](args)


def _init(args) -> None:
    from .layout import Archive

    if args.field_check_percent is None or not 0 <= args.field_check_percent < 100:
        raise ArchiveError(
            f"--field-check-percent must be 0 up to below 100, got {args.field_check_percent}"
        )
    Archive.create(args.dir)
    with Archive(args.dir, changing=True) as archive:
        name = archive.add_satellite(
            args.satellite,
            args.spacecraft,
            args.orbit,
            arc_hours=args.arc_hours,
            split_gap_s=None if args.split_gap_hours is None else args.split_gap_hours * 3600,
            field_check_fraction=args.field_check_percent / 100,
        )
        count = len(archive.catalog.satellites())
    print(f"archive   {archive.root}: satellite {name} added ({count} in the archive)")


def _add_orbit(args) -> None:
    from .layout import Archive

    with Archive(args.dir, changing=True) as archive:
        name = archive.catalog.satellite(args.satellite)["name"]
        lines = archive.add_orbits(name, args.files)
    print("\n".join(lines))


def _ingest(args) -> None:
    from .ingestion import ingest

    for report in ingest(args.dir, args.files, args.satellite):
        print(report.line())


def _run(args) -> None:
    from .progress import RunProgress
    from .runner import DEFAULT_LOO_TOLERANCE, run

    report = run(
        args.dir,
        workers=args.workers,
        scheduler=args.scheduler,
        first=args.first,
        last=args.last,
        satellite=args.satellite,
        loo_tolerance=DEFAULT_LOO_TOLERANCE if args.loo_tolerance is None else args.loo_tolerance,
        progress=RunProgress(enabled=True),
    )
    print("\n".join(report.lines()))
    print(f"done      in {report.elapsed_s:.1f} s")


def _status(args) -> None:
    from .status_table import render, status

    report = status(args.dir, args.satellite)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        from rich.console import Console

        render(report, Console(file=sys.stdout, width=None if sys.stdout.isatty() else 160))


def _attitude_at(args) -> None:
    import numpy as np

    from attrecon.io import append_csv, atomic_path
    from attrecon.products.attitude_at import ArcsPropagator, attitude_at_columns, read_times_file
    from attrecon.products.solution import Solution
    from attrecon.times import Time

    from .layout import Archive
    from .plan import arc_states, satellite_plan

    with Archive(args.dir) as archive:
        satellite = archive.catalog.satellite(args.satellite)
        plan = satellite_plan(archive.catalog, satellite)
        arc_states(plan)
        folders = [archive.path(a.row["product_path"]) for a in plan.arcs if a.state == "done"]
    if not folders:
        raise ArchiveError(f"{satellite['name']} has no done arc yet: run attrecon archive run")
    propagator = ArcsPropagator(folders)
    if args.times:
        times = read_times_file(args.times)
    else:
        if not np.isfinite(args.step) or args.step <= 0:
            raise ArchiveError(f"--step must be a positive number of seconds, got {args.step}")
        spans = []
        for folder in folders:
            s = Solution.load(folder)
            spans.append((s.epoch + float(s.t_s[0]), s.epoch + float(s.t_s[-1])))
        rows = sum(int((b - a) / args.step) + 1 for a, b in spans)
        if rows > MAX_ATTITUDE_AT_ROWS:
            raise ArchiveError(
                f"--step {args.step:g} s over the arcs would be {rows:,} rows, more than "
                f"{MAX_ATTITUDE_AT_ROWS:,}; give a longer step or --times"
            )
        times = Time(np.concatenate([Time.grid(a, b, args.step).tai_ns for a, b in spans]))
    propagator.check_span(times)
    with atomic_path(args.out) as temporary:
        for first in range(0, len(times), ATTITUDE_AT_CHUNK):
            chunk = times[first : first + ATTITUDE_AT_CHUNK]
            append_csv(temporary, attitude_at_columns(chunk, *propagator.at(chunk)), first == 0)
    print(f"wrote     {len(times)} attitudes from {len(folders)} arcs to {args.out}")
