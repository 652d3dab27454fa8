"""The archive folder: where each kind of file lives, the satellites and their orbit sources.

::

    ARCHIVE/
      catalog.sqlite            the catalog (and its -wal, -shm while open)
      lock                      held by the command changing the archive
      spacecraft/NAME/          the satellites' spacecraft files, named by content
      orbits/NAME/              their orbit sources (TLE, OMM, OEM), named by content
      telemetry/NAME/           the rows, one Parquet file per UTC day, named by content
      inputs/NAME/              each arc's telemetry file for reconstitute, named by content
      calibration/NAME/         the forward pass's calibrations and the leave-one-out priors
      arcs/NAME/                each arc's reconstitute products, one folder per version
      products/NAME/            the merged history: AEM, report, calibration table
      tmp/                      work in progress; emptied by the next command
"""

from __future__ import annotations

import os
from pathlib import Path

from attrecon import __version__
from attrecon.errors import ArchiveError, AttreconError
from attrecon.scenario import load_knowledge

from . import orbits
from .catalog import Catalog, utc_now
from .storage import ArchiveLock, NewFiles, collect_garbage, make_folder, remove, sha256_file

SOFTWARE = f"attrecon {__version__}"
#: The folders whose content the catalog names (files it does not name are left-overs).
MANAGED = ("spacecraft", "orbits", "telemetry", "inputs", "calibration", "arcs", "products")
ARC_HOURS = (1, 2, 3, 4, 6, 8, 12, 24)
#: Gaps shorter than this are no reason to split an arc [s].
MIN_SPLIT_GAP_S = 60.0
#: The default bound of the field check: the file's |B| against IGRF-14 along the orbit.
DEFAULT_FIELD_CHECK_FRACTION = 0.03
_NAME_CHARACTERS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")


class Archive:
    """An archive folder with its catalog open. Use as a context manager; ``changing=True``
    takes the archive's lock and clears what an interrupted command left."""

    def __init__(self, root: str | Path, changing: bool = False):
        self.root = Path(root).absolute()
        self.changing = changing
        self._lock = ArchiveLock(self.root) if changing else None
        self.catalog: Catalog | None = None

    def __enter__(self) -> Archive:
        if self._lock is not None:
            if not (self.root / "catalog.sqlite").is_file():
                Catalog.open(self.root)  # the clear error
            self._lock.__enter__()
        try:
            self.catalog = Catalog.open(self.root)
            if self.changing:
                self.collect_garbage()
        except BaseException:
            if self._lock is not None:
                self._lock.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self.catalog is not None:
            self.catalog.close()
        if self._lock is not None:
            self._lock.__exit__(*exc)

    @classmethod
    def create(cls, root: str | Path) -> None:
        root = Path(root).absolute()
        if (root / "catalog.sqlite").exists():
            return
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            raise ArchiveError(
                f"{root} exists and is not an empty folder; give a new folder for the archive"
            )
        try:
            make_folder(root)
            # The catalog is made under a temporary name and renamed: a crash leaves either
            # no archive or a whole one.
            staging = root / f".catalog.{os.urandom(6).hex()}.part"
            make_folder(staging)
            Catalog.create(staging, SOFTWARE).close()
            os.replace(staging / "catalog.sqlite", root / "catalog.sqlite")
            remove(staging)
        except OSError as exc:
            raise ArchiveError(f"cannot create the archive {root}: {exc.strerror}") from exc

    def path(self, relative: str) -> Path:
        return self.root / relative

    def relative(self, path: Path) -> str:
        return Path(path).relative_to(self.root).as_posix()

    def collect_garbage(self) -> int:
        """Remove the files no catalog entry names and the work folder's content."""
        referenced = self.catalog.referenced_paths()
        # The merged products' link is pointed before the catalog names its version: what it
        # points to stays until the catalog has moved on.
        for link in self.root.glob("products/*/current"):
            if link.is_symlink():
                referenced.add(f"products/{link.parent.name}/{os.readlink(link)}")
        removed = collect_garbage(self.root, MANAGED, referenced)
        tmp = self.root / "tmp"
        if tmp.is_dir():
            for entry in tmp.iterdir():
                remove(entry)
        for entry in self.root.glob(".*.part"):
            remove(entry)
        return removed

    def tmp(self, name: str) -> Path:
        folder = self.root / "tmp" / name
        make_folder(folder)
        return folder

    # ---- satellites and orbits -----------------------------------------------------------------

    def add_satellite(
        self,
        name: str | None,
        spacecraft: Path,
        orbit_files: list[Path],
        arc_hours: int = 24,
        split_gap_s: float | None = None,
        field_check_fraction: float = DEFAULT_FIELD_CHECK_FRACTION,
    ) -> str:
        spacecraft = Path(spacecraft)
        if not spacecraft.is_file():
            raise ArchiveError(f"the spacecraft file {spacecraft} does not exist")
        try:
            knowledge = load_knowledge(spacecraft)
        except AttreconError as exc:
            raise ArchiveError(f"the spacecraft file {spacecraft} cannot be used: {exc}") from exc
        name = name or knowledge.name
        if not name or not set(name) <= _NAME_CHARACTERS or name.startswith("."):
            raise ArchiveError(
                f"the satellite name {name!r} must be letters, digits, '-', '_' or '.' (it "
                "names folders)"
            )
        if arc_hours not in ARC_HOURS:
            raise ArchiveError(
                f"--arc-hours must divide a day: one of {', '.join(map(str, ARC_HOURS))}; got "
                f"{arc_hours}"
            )
        if split_gap_s is not None and not split_gap_s >= MIN_SPLIT_GAP_S:
            raise ArchiveError(
                f"--split-gap-hours must be at least {MIN_SPLIT_GAP_S / 3600:g} h; got "
                f"{split_gap_s / 3600:g}"
            )
        if not 0.0 <= field_check_fraction < 1.0:
            raise ArchiveError(
                f"--field-check-percent must be 0 (off) up to below 100; got "
                f"{100 * field_check_fraction:g}"
            )
        if not orbit_files:
            raise ArchiveError("a satellite needs at least one orbit source (--orbit FILE)")
        if self.catalog.one("SELECT name FROM satellites WHERE name = ?", (name,)):
            raise ArchiveError(f"the archive has a satellite {name!r} already")
        sha = sha256_file(spacecraft)
        stored = f"spacecraft/{name}/{sha[:16]}.toml"
        prepared = [self._prepare_orbit(name, path) for path in orbit_files]
        self._check_satnums(name, prepared)
        with NewFiles() as new, self.catalog.transaction() as db:
            new.add_bytes(self.path(stored), spacecraft.read_bytes())
            db.execute(
                "INSERT INTO satellites VALUES (?, ?, ?, ?, ?, ?, ?)",
                (name, stored, sha, arc_hours, split_gap_s, field_check_fraction, utc_now()),
            )
            for item in prepared:
                new.add_bytes(self.path(item[0]), Path(item[2]).read_bytes())
                self._insert_orbit(db, name, *item)
        return name

    def add_orbits(self, name: str, orbit_files: list[Path]) -> list[str]:
        """Add orbit sources to a satellite; a file already there is skipped. Returns a line
        per file."""
        self.catalog.satellite(name)
        known = {
            row["sha256"]
            for row in self.catalog.query(
                "SELECT sha256 FROM orbit_sources WHERE satellite = ?", (name,)
            )
        }
        lines, prepared = [], []
        for path in orbit_files:
            item = self._prepare_orbit(name, path)
            if item[1] in known or any(item[1] == p[1] for p in prepared):
                lines.append(f"{path}: already in the archive")
                continue
            prepared.append(item)
            lines.append(f"{path}: {_describe(item[3])}")
        self._check_satnums(name, prepared)
        with NewFiles() as new, self.catalog.transaction() as db:
            for item in prepared:
                new.add_bytes(self.path(item[0]), Path(item[2]).read_bytes())
                self._insert_orbit(db, name, *item)
        return lines

    def _prepare_orbit(self, name: str, path: Path):
        path = Path(path)
        if not path.is_file():
            raise ArchiveError(f"the orbit file {path} does not exist")
        index = orbits.index_orbit(path)
        sha = sha256_file(path)
        suffix = "".join(path.suffixes[-1:]).lower() or ".txt"
        stored = f"orbits/{name}/{sha[:16]}{suffix}"
        return stored, sha, path, index

    def _check_satnums(self, name: str, prepared) -> None:
        rows = self.catalog.query(
            "SELECT DISTINCT satnum FROM orbit_sources WHERE satellite = ? AND satnum IS NOT NULL",
            (name,),
        )
        numbers = {r[0] for r in rows} | {p[3].satnum for p in prepared if p[3].satnum is not None}
        if len(numbers) > 1:
            raise ArchiveError(
                f"the element sets given for {name} are of satellites "
                f"{', '.join(map(str, sorted(numbers)))}: a satellite's orbit sources follow "
                "one satellite number"
            )

    @staticmethod
    def _insert_orbit(db, name, stored, sha, path, index) -> None:
        cursor = db.execute(
            "INSERT INTO orbit_sources (satellite, path, sha256, kind, satnum, original_name, "
            "added_utc) VALUES (?, ?, ?, ?, ?, ?, ?)",
            (name, stored, sha, index.kind, index.satnum, str(path), utc_now()),
        )
        source = cursor.lastrowid
        db.executemany(
            "INSERT INTO element_sets VALUES (?, ?, ?)",
            [(source, int(e), d) for e, d in zip(index.epochs_ns, index.digests, strict=True)],
        )
        db.executemany(
            "INSERT INTO oem_segments VALUES (?, ?, ?)",
            [(source, a, b) for a, b in index.segments_ns],
        )

    def knowledge(self, satellite_row):
        return load_knowledge(self.path(satellite_row["spacecraft_path"]))


def _describe(index: orbits.OrbitIndex) -> str:
    from attrecon.times import Time

    if index.kind == "oem":
        a, b = index.segments_ns[0][0], index.segments_ns[-1][1]
        return (
            f"OEM, {len(index.segments_ns)} segments, {Time(a).utc_iso(0)} .. {Time(b).utc_iso(0)}"
        )
    e = index.epochs_ns
    return (
        f"{len(e)} element sets of satellite {index.satnum}, epochs "
        f"{Time(int(e.min())).utc_iso(0)} .. {Time(int(e.max())).utc_iso(0)}"
    )
