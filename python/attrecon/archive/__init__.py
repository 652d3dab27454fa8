"""The ground station's archive (docs/archive.md): telemetry of several satellites kept in one
folder, reconstituted arc by arc with the constants' calibration carried across arcs, on
Dask, resumable after any interruption.

From Python::

    from attrecon.archive import init, ingest, run, status
    init("archive", "spacecraft.toml", ["orbit.tle"])
    ingest("archive", ["pass1.csv", "pass2.csv"])
    run("archive", workers=2)
    status("archive")["satellites"][0]["arcs"]
"""

from __future__ import annotations


def init(root, spacecraft, orbits, satellite=None, **settings) -> str:
    """Create the archive (if new) and add a satellite; returns its name."""
    from .layout import Archive

    Archive.create(root)
    with Archive(root, changing=True) as archive:
        return archive.add_satellite(satellite, spacecraft, list(orbits), **settings)


def add_orbit(root, satellite, files) -> list[str]:
    from .layout import Archive

    with Archive(root, changing=True) as archive:
        return archive.add_orbits(archive.catalog.satellite(satellite)["name"], list(files))


def ingest(root, files, satellite=None):
    from .ingestion import ingest as _ingest

    return _ingest(root, list(files), satellite)


def run(root, **options):
    from .runner import run as _run

    return _run(root, **options)


def status(root, satellite=None) -> dict:
    from .status_table import status as _status

    return _status(root, satellite)
