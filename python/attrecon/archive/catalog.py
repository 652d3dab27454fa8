"""The archive's catalog: one SQLite database (write-ahead log, full synchronous commits) that
names every file of the archive and holds what each arc was made from and what came of it.

A step that changes the archive first writes its new files under new names
(:mod:`attrecon.archive.storage`), then names them here in one transaction: the commit is the
instant the step takes effect, and a crash before it leaves the catalog, and so the archive,
as it was. The tables are described in docs/archive.md.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path

from attrecon.errors import ArchiveError

CATALOG_NAME = "catalog.sqlite"
FORMAT = "attrecon archive 1"

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE satellites (
    name TEXT PRIMARY KEY,
    spacecraft_path TEXT NOT NULL,
    spacecraft_sha256 TEXT NOT NULL,
    arc_hours INTEGER NOT NULL,
    split_gap_s REAL,
    field_check_fraction REAL NOT NULL,
    added_utc TEXT NOT NULL
);
CREATE TABLE orbit_sources (
    id INTEGER PRIMARY KEY,
    satellite TEXT NOT NULL REFERENCES satellites(name),
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('elements', 'oem')),
    satnum INTEGER,
    original_name TEXT NOT NULL,
    added_utc TEXT NOT NULL,
    UNIQUE (satellite, sha256)
);
CREATE TABLE element_sets (
    source_id INTEGER NOT NULL REFERENCES orbit_sources(id),
    epoch_tai_ns INTEGER NOT NULL,
    digest TEXT NOT NULL
);
CREATE INDEX element_sets_by_source ON element_sets (source_id, epoch_tai_ns);
CREATE TABLE oem_segments (
    source_id INTEGER NOT NULL REFERENCES orbit_sources(id),
    start_tai_ns INTEGER NOT NULL,
    stop_tai_ns INTEGER NOT NULL
);
CREATE TABLE telemetry_files (
    sha256 TEXT PRIMARY KEY,
    satellite TEXT NOT NULL REFERENCES satellites(name),
    original_name TEXT NOT NULL,
    ingested_utc TEXT NOT NULL,
    rows_kept INTEGER NOT NULL,
    rows_added INTEGER NOT NULL,
    duplicates INTEGER NOT NULL,
    conflicts INTEGER NOT NULL,
    rejected_json TEXT NOT NULL,
    identity TEXT NOT NULL,
    first_tai_ns INTEGER NOT NULL,
    last_tai_ns INTEGER NOT NULL
);
CREATE TABLE partitions (
    satellite TEXT NOT NULL REFERENCES satellites(name),
    day TEXT NOT NULL,
    path TEXT NOT NULL,
    rows INTEGER NOT NULL,
    PRIMARY KEY (satellite, day)
);
CREATE TABLE arcs (
    satellite TEXT NOT NULL REFERENCES satellites(name),
    arc_id TEXT NOT NULL,
    day TEXT NOT NULL,
    first_tai_ns INTEGER NOT NULL,
    last_tai_ns INTEGER NOT NULL,
    rows INTEGER NOT NULL,
    rows_sha256 TEXT NOT NULL,
    input_path TEXT,
    forward_key TEXT,
    forward_incoming_sha256 TEXT,
    forward_calibration_path TEXT,
    forward_calibration_sha256 TEXT,
    forward_error TEXT,
    smooth_inputs_key TEXT,
    smooth_basis TEXT,
    prior_path TEXT,
    product_path TEXT,
    smooth_error TEXT,
    smooth_error_key TEXT,
    results_json TEXT,
    updated_utc TEXT,
    PRIMARY KEY (satellite, arc_id)
);
CREATE TABLE merged (
    satellite TEXT PRIMARY KEY REFERENCES satellites(name),
    key TEXT NOT NULL,
    paths_json TEXT NOT NULL,
    updated_utc TEXT NOT NULL
);
CREATE TABLE runs (
    id INTEGER PRIMARY KEY,
    started_utc TEXT NOT NULL,
    finished_utc TEXT,
    compute TEXT NOT NULL,
    forward_computed INTEGER NOT NULL DEFAULT 0,
    smoothed INTEGER NOT NULL DEFAULT 0,
    failed INTEGER NOT NULL DEFAULT 0
);
"""


def utc_now() -> str:
    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _damaged(path: Path, exc: Exception) -> ArchiveError:
    return ArchiveError(
        f"the archive's catalog {path} is damaged ({exc}); nothing was changed. Restore it from "
        "a backup of the archive folder (the catalog names every other file in it)"
    )


class Catalog:
    """An open catalog. Reads anywhere; changes inside :meth:`transaction` only."""

    def __init__(self, connection: sqlite3.Connection, path: Path):
        self.connection = connection
        self.path = path

    @classmethod
    def create(cls, root: Path, software: str) -> Catalog:
        path = root / CATALOG_NAME
        catalog = cls._connect(path)
        with catalog.transaction():
            for statement in SCHEMA.split(";"):
                if statement.strip():
                    catalog.connection.execute(statement)
            catalog.connection.executemany(
                "INSERT INTO meta VALUES (?, ?)",
                [("format", FORMAT), ("created_utc", utc_now()), ("software", software)],
            )
        return catalog

    @classmethod
    def open(cls, root: Path) -> Catalog:
        path = root / CATALOG_NAME
        if not root.is_dir():
            raise ArchiveError(f"there is no archive at {root} (no such folder)")
        if not path.is_file():
            raise ArchiveError(
                f"{root} is not an archive (it has no {CATALOG_NAME}); make one with "
                "attrecon archive init"
            )
        catalog = cls._connect(path)
        try:
            check = catalog.connection.execute("PRAGMA quick_check").fetchone()[0]
            if check != "ok":
                raise _damaged(path, RuntimeError(check))
            row = catalog.connection.execute(
                "SELECT value FROM meta WHERE key = 'format'"
            ).fetchone()
        except sqlite3.DatabaseError as exc:
            catalog.close()
            raise _damaged(path, exc) from exc
        if row is None or row[0] != FORMAT:
            catalog.close()
            raise ArchiveError(
                f"{path} is a catalog of format {row[0] if row else 'unknown'!r}; this version "
                f"reads {FORMAT!r}"
            )
        return catalog

    @classmethod
    def _connect(cls, path: Path) -> Catalog:
        try:
            connection = sqlite3.connect(path, isolation_level=None, timeout=30.0)
            connection.row_factory = sqlite3.Row
            # WAL: readers (status) never block the one writer; FULL: a commit is on the disk
            # when it returns, so a step reported done stays done after a power cut.
            connection.execute("PRAGMA journal_mode = WAL")
            connection.execute("PRAGMA synchronous = FULL")
            connection.execute("PRAGMA foreign_keys = ON")
        except sqlite3.DatabaseError as exc:
            raise _damaged(path, exc) from exc
        return cls(connection, path)

    def close(self) -> None:
        self.connection.close()

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """All or nothing: the changes made in the block are committed together at its end,
        or none of them if it fails."""
        try:
            self.connection.execute("BEGIN IMMEDIATE")
        except sqlite3.DatabaseError as exc:
            raise self._error(exc) from exc
        try:
            yield self.connection
        except BaseException:
            self.connection.execute("ROLLBACK")
            raise
        try:
            self.connection.execute("COMMIT")
        except sqlite3.DatabaseError as exc:
            with contextlib.suppress(sqlite3.DatabaseError):
                self.connection.execute("ROLLBACK")
            raise self._error(exc) from exc

    def _error(self, exc: sqlite3.DatabaseError) -> ArchiveError:
        if "full" in str(exc):
            return ArchiveError(
                f"cannot write the catalog {self.path}: {exc} (the disk is full); the archive "
                "is as it was"
            )
        return _damaged(self.path, exc)

    def query(self, sql: str, parameters=()) -> list[sqlite3.Row]:
        try:
            return self.connection.execute(sql, parameters).fetchall()
        except sqlite3.DatabaseError as exc:
            raise _damaged(self.path, exc) from exc

    def one(self, sql: str, parameters=()) -> sqlite3.Row | None:
        rows = self.query(sql, parameters)
        return rows[0] if rows else None

    # ---- what the catalog names --------------------------------------------------------------

    def satellite(self, name: str | None) -> sqlite3.Row:
        """The satellite ``name``, or the only one when ``name`` is None."""
        rows = self.query("SELECT * FROM satellites ORDER BY name")
        if not rows:
            raise ArchiveError(f"the archive {self.path.parent} has no satellite yet")
        if name is None:
            if len(rows) > 1:
                names = ", ".join(r["name"] for r in rows)
                raise ArchiveError(f"the archive holds several satellites ({names}); name one")
            return rows[0]
        for row in rows:
            if row["name"] == name:
                return row
        names = ", ".join(r["name"] for r in rows)
        raise ArchiveError(f"the archive has no satellite {name!r} (it has {names})")

    def satellites(self) -> list[sqlite3.Row]:
        return self.query("SELECT * FROM satellites ORDER BY name")

    def referenced_paths(self) -> set[str]:
        """Every file and folder the catalog names, relative to the archive."""
        paths: set[str] = set()
        for sql in (
            "SELECT spacecraft_path FROM satellites",
            "SELECT path FROM orbit_sources",
            "SELECT path FROM partitions",
            "SELECT input_path FROM arcs",
            "SELECT forward_calibration_path FROM arcs",
            "SELECT prior_path FROM arcs",
            "SELECT product_path FROM arcs",
        ):
            paths.update(row[0] for row in self.query(sql) if row[0])
        for row in self.query("SELECT paths_json FROM merged"):
            paths.update(json.loads(row[0]))
        return paths
