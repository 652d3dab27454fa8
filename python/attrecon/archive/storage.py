"""Files of the archive: written whole and durably, named by their content, removed only when
the catalog no longer names them.

Every file is written under a temporary name in its final folder, flushed to the disk
(``fsync``), then renamed into place and its folder flushed too: a crash at any instant leaves
either the old state or the new one, never a half-written file under a final name. The files
are named by a hash of what they hold (or of what made them), so a file once in place never
changes; the catalog's transaction is the one step that makes a new file part of the archive,
and files it does not name are left-overs of an interrupted step, removed by
:func:`collect_garbage`.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from attrecon.errors import ArchiveError

# The process's umask, read once (setting it is the only way to read it): the files get the
# mode any other file of the user would.
_UMASK = os.umask(0o022)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK

#: What a temporary name in the archive looks like: a dot, the final name, a random part.
TEMPORARY_SUFFIX = ".part"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def key_of(*parts: object) -> str:
    """A hash of the parts' text: the identity of what a computation was made from."""
    digest = hashlib.sha256()
    for part in parts:
        digest.update(str(part).encode())
        digest.update(b"\x00")
    return digest.hexdigest()


def fsync_folder(folder: Path) -> None:
    handle = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(handle)
    finally:
        os.close(handle)


def fsync_file(path: Path) -> None:
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


def make_folder(folder: Path) -> None:
    """``folder`` and its parents (mode from the umask), each new one flushed in its parent."""
    missing = []
    probe = folder
    while not probe.exists():
        missing.append(probe)
        probe = probe.parent
    for path in reversed(missing):
        with contextlib.suppress(FileExistsError):
            path.mkdir()
        fsync_folder(path.parent)


def write_error(target: Path, exc: OSError) -> ArchiveError:
    reason = exc.strerror or str(exc)
    hint = " (the disk is full)" if exc.errno == errno.ENOSPC else ""
    return ArchiveError(f"cannot write {target}: {reason}{hint}; the archive is as it was")


def durable_write(target: Path, write: Callable[[Path], None]) -> None:
    """Make ``target`` whole or not at all: ``write(temporary)`` fills a temporary file beside
    it, which is flushed, given the user's mode and renamed into place; the folder is then
    flushed so that the rename survives a crash."""
    target = Path(target)
    make_folder(target.parent)
    temporary = target.parent / f".{target.name}.{os.urandom(6).hex()}{TEMPORARY_SUFFIX}"
    try:
        write(temporary)
        fsync_file(temporary)
        os.chmod(temporary, FILE_MODE)
        os.replace(temporary, target)
        fsync_folder(target.parent)
    except OSError as exc:
        raise write_error(target, exc) from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)


def fsync_tree(folder: Path) -> None:
    """Flush every file and folder under ``folder`` (a folder another writer filled)."""
    for root, _dirs, files in os.walk(folder):
        for name in files:
            fsync_file(Path(root) / name)
        fsync_folder(Path(root))


def place_folder(source: Path, target: Path) -> bool:
    """Rename the finished folder ``source`` to ``target`` (same file system) after flushing
    it. False when ``target`` exists already: a folder of the same name holds the same
    content (names are keys of what made them), and ``source`` is then removed."""
    fsync_tree(source)
    make_folder(target.parent)
    try:
        os.rename(source, target)
    except OSError as exc:
        if exc.errno in (errno.EEXIST, errno.ENOTEMPTY):
            shutil.rmtree(source, ignore_errors=True)
            return False
        raise write_error(target, exc) from exc
    fsync_folder(target.parent)
    return True


def remove(path: Path) -> None:
    """Remove a file or folder if it is there."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def collect_garbage(root: Path, folders: Iterable[str], referenced: set[str]) -> int:
    """Remove what lies in the archive's ``folders`` (relative to ``root``, searched two levels
    deep: ``folder/satellite/name``) that the catalog does not name: the files of an
    interrupted step and those a newer version replaced. Returns how many were removed."""
    removed = 0
    for folder in folders:
        base = root / folder
        if not base.is_dir():
            continue
        for entry in _entries(base):
            relative = entry.relative_to(root).as_posix()
            if relative not in referenced:
                remove(entry)
                removed += 1
    return removed


def _entries(base: Path) -> Iterator[Path]:
    for satellite in base.iterdir():
        if satellite.is_dir():
            yield from satellite.iterdir()
        else:
            yield satellite


class ArchiveLock:
    """One command at a time changes an archive: an exclusive ``flock`` on its lock file,
    released by the kernel when the process ends, however it ends."""

    def __init__(self, root: Path):
        self.path = root / "lock"
        self.handle = None

    def __enter__(self) -> ArchiveLock:
        try:
            self.handle = open(self.path, "a+")
        except OSError as exc:
            raise ArchiveError(
                f"cannot open the archive's lock {self.path}: {exc.strerror}"
            ) from exc
        try:
            fcntl.flock(self.handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.handle.close()
            raise ArchiveError(
                f"another attrecon command is changing the archive {self.path.parent} now; "
                "wait for it to finish"
            ) from None
        return self

    def __exit__(self, *exc) -> None:
        if self.handle is not None:
            fcntl.flock(self.handle.fileno(), fcntl.LOCK_UN)
            self.handle.close()


class NewFiles:
    """The files one step of a command adds, removed again if the step fails before its
    catalog transaction: a failed step leaves the folder as it was, not only the catalog.
    A file that was there before (the same content under the same name) is left alone."""

    def __init__(self):
        self.paths: list[Path] = []

    def __enter__(self) -> NewFiles:
        return self

    def add(self, target: Path, write: Callable[[Path], None]) -> None:
        target = Path(target)
        if target.exists():
            return
        self.paths.append(target)
        durable_write(target, write)

    def add_bytes(self, target: Path, data: bytes) -> None:
        self.add(target, lambda temporary: temporary.write_bytes(data))

    def __exit__(self, kind, value, traceback) -> None:
        if kind is not None:
            for path in reversed(self.paths):
                remove(path)
