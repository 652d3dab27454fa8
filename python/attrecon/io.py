"""Writing output files whole or not at all.

Every product is written to a temporary file in the destination folder and moved into place
with an atomic rename, so an interrupted or failed run never leaves a half-written file under
the final name.

A folder of products is first written into a staging folder beside it (``.NAME.xxxxxxxx``,
``xxxxxxxx`` random). The run holds an exclusive ``flock`` on the lock file inside
(``.attrecon-staging.lock``, which also records its process id and host) until the staging
folder is gone. A run killed before it could remove the folder leaves it behind; the next run
into the same output removes it, but only when it is provably an abandoned one: its name is
``.NAME.`` and eight characters of the temporary-name alphabet, it holds the lock file, the
lock can be taken (the kernel releases it when its holder dies, however it died) and the
recorded process, when on this host, is no longer running. Anything else beside the output
is left alone.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pa_parquet

from attrecon import _core
from attrecon.errors import AttreconError

try:
    import fcntl
except ImportError:  # no flock (Windows): no staging folder is ever provably abandoned
    fcntl = None

# The process's umask, read once (setting it is the only way to read it): a temporary file is
# made private (0600), and a product should get the mode any other file would.
_UMASK = os.umask(0o022)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK


def _make_folder(folder: Path) -> None:
    """``folder`` and its parents, or an error naming the part of the path in the way."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        blocking = next((p for p in (folder, *folder.parents) if p.is_file()), folder)
        raise AttreconError(
            f"cannot create the folder {folder}: {blocking} is a file, not a folder"
        ) from exc
    except OSError as exc:
        raise AttreconError(f"cannot create the folder {folder}: {exc.strerror}") from exc


def _cannot_write(target: Path, exc: OSError) -> AttreconError:
    # The temporary name beside the target means nothing to the user; the target does.
    return AttreconError(f"cannot write {target}: {exc.strerror} (in {target.parent})")


#: The lock file inside a staging folder: it marks the folder as a staging folder of
#: attrecon's, and its holder's ``flock`` says that the run writing it is alive.
STAGING_LOCK = ".attrecon-staging.lock"
_STAGING_LOCK_PART = ".attrecon-staging.lock.part"
#: The characters of the random part of a temporary name (Python's tempfile).
_TEMPORARY_NAME = "[a-z0-9_]{8}"


def _lock_staging(staging: Path) -> int:
    """Take the staging folder's lock and mark the folder with it; the lock file appears
    under its name only once locked, so no other run can find it unlocked while in use."""
    part = staging / _STAGING_LOCK_PART
    handle = os.open(part, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        if fcntl is not None:
            fcntl.flock(handle, fcntl.LOCK_EX)
        os.write(handle, f"{os.getpid()} {socket.gethostname()}\n".encode())
        os.rename(part, staging / STAGING_LOCK)
    except OSError:
        os.close(handle)
        raise
    return handle


def _process_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, and belongs to someone else
        return True
    return True


def _take_if_abandoned(folder: Path) -> int | None:
    """The lock of ``folder`` taken, if the folder is a staging folder whose run is gone;
    otherwise None (not marked, a running run's, or no locking here)."""
    if fcntl is None or folder.is_symlink() or not folder.is_dir():
        return None
    try:
        handle = os.open(folder / STAGING_LOCK, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        pid, _, host = os.read(handle, 512).decode("ascii", "replace").strip().partition(" ")
        if host == socket.gethostname() and pid.isdigit() and _process_running(int(pid)):
            raise BlockingIOError  # alive after all (a lock the file system does not keep)
    except OSError:
        os.close(handle)
        return None
    return handle


def remove_abandoned_staging(out_dir: str | Path) -> list[Path]:
    """Remove the staging folders of ``out_dir`` that runs killed mid-write left beside it
    (see the module documentation for what counts as abandoned); returns those removed."""
    out_dir = Path(out_dir)
    pattern = re.compile(re.escape(f".{out_dir.name}.") + _TEMPORARY_NAME)
    removed = []
    try:
        entries = list(os.scandir(out_dir.parent))
    except OSError:
        return removed
    for entry in entries:
        if not pattern.fullmatch(entry.name):
            continue
        folder = Path(entry.path)
        handle = _take_if_abandoned(folder)
        if handle is None:
            continue
        try:
            shutil.rmtree(folder, ignore_errors=True)
        finally:
            os.close(handle)
        removed.append(folder)
    return removed


def _staging_folder(out_dir: Path) -> tuple[Path, int]:
    """A new folder beside ``out_dir`` (empty but for its lock file) and the lock's handle,
    or an error naming ``out_dir``. Abandoned staging folders of ``out_dir`` go first."""
    if out_dir.exists() and not out_dir.is_dir():
        raise AttreconError(f"the output {out_dir} exists and is not a folder")
    _make_folder(out_dir.parent)
    remove_abandoned_staging(out_dir)
    try:
        staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    except OSError as exc:
        raise _cannot_write(out_dir, exc) from exc
    try:
        return staging, _lock_staging(staging)
    except OSError as exc:
        shutil.rmtree(staging, ignore_errors=True)
        raise _cannot_write(out_dir, exc) from exc


def _release_staging(staging: Path, lock: int) -> None:
    """Remove the staging folder, then let go of its lock."""
    try:
        shutil.rmtree(staging, ignore_errors=True)
    finally:
        os.close(lock)


def check_output_folder(out_dir: str | Path) -> None:
    """Fails now, with the reason, if :func:`staged_folder` could not write ``out_dir``
    later: for commands that compute for a while before they write."""
    _release_staging(*_staging_folder(Path(out_dir)))


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``; it replaces ``path`` only if the block succeeds."""
    target = Path(path)
    if target.is_dir():
        raise AttreconError(f"the output {target} is a folder; give a file name")
    parent = target.parent
    _make_folder(parent)
    try:
        handle, temporary = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=parent)
    except OSError as exc:
        raise _cannot_write(target, exc) from exc
    os.close(handle)
    try:
        yield Path(temporary)
        os.chmod(temporary, _FILE_MODE)
        os.replace(temporary, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)


@contextlib.contextmanager
def staged_folder(out_dir: str | Path, products: tuple[str, ...] = ()) -> Iterator[Path]:
    """A staging folder beside ``out_dir``: what the block writes into it moves into
    ``out_dir`` (each file by an atomic rename) only when the whole block has succeeded, so a
    failed run leaves ``out_dir`` as it was. Files in ``out_dir`` matching one of the
    ``products`` patterns that this run did not write are then removed: they are an earlier
    run's, and a later command would read them as this one's. Other files are left alone."""
    out_dir = Path(out_dir)
    staging, lock = _staging_folder(out_dir)
    try:
        yield staging
        out_dir.mkdir(exist_ok=True)
        written = set()
        for item in staging.iterdir():
            if item.name == STAGING_LOCK:
                continue
            written.add(item.name)
            with atomic_path(out_dir / item.name) as temporary:
                shutil.move(str(item), temporary)
        for pattern in products:
            for stale in out_dir.glob(pattern):
                if stale.name not in written and stale.is_file():
                    stale.unlink()
    finally:
        _release_staging(staging, lock)


def csv_write_options() -> pa_csv.WriteOptions:
    """Plain CSV: no quotes (no value of ours holds a comma), full float precision."""
    return pa_csv.WriteOptions(quoting_style="none", quoting_header="none")


def string_array(values: np.ndarray) -> pa.Array:
    """Fixed-width ASCII bytes (numpy ``S``, NUL-padded) as an Arrow string array. When every
    string fills the width (time stamps) the bytes are the array's data as they are;
    otherwise the padding is squeezed out. Either way no Python string is made: converting
    numpy's 4-byte-a-character ``U`` arrays or object arrays costs more than writing them."""
    values = np.ascontiguousarray(values)
    width = values.dtype.itemsize
    chars = values.view(np.uint8).reshape(len(values), width)
    lengths = np.char.str_len(values)
    if np.all(lengths == width):
        data = chars.reshape(-1)
    else:
        data = chars[np.arange(width) < lengths[:, None]]
    # Arrow's string offsets are int32: past 2 GiB of text, the large type.
    large = data.size >= 2**31
    offsets = np.zeros(len(values) + 1, dtype=np.int64 if large else np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return pa.Array.from_buffers(
        pa.large_string() if large else pa.string(),
        len(values),
        [None, pa.py_buffer(offsets), pa.py_buffer(data)],
    )


def _arrow_column(values) -> pa.Array:
    if isinstance(values, pa.Array | pa.ChunkedArray):
        return values
    values = np.asarray(values)
    if values.dtype.kind == "S":
        return string_array(values)
    # A contiguous numeric array becomes an Arrow array without a copy; a strided one (a
    # column of a 2-D array) is copied once, here.
    return pa.array(values)


def table_from_columns(columns: dict[str, np.ndarray]) -> pa.Table:
    """Named columns (numpy arrays, ``S`` bytes for strings where speed matters, or Arrow
    arrays) as an Arrow table, in their order."""
    return pa.table({name: _arrow_column(values) for name, values in columns.items()})


def _csv_column(values) -> np.ndarray:
    """A column as the core's CSV writer takes it: contiguous float64, int64 or bool, or
    fixed-width ASCII bytes viewed as a (rows, width) uint8 array."""
    values = np.asarray(values)
    kind = values.dtype.kind
    if kind == "f":
        return np.ascontiguousarray(values, dtype=np.float64)
    if kind in "iu":
        return np.ascontiguousarray(values, dtype=np.int64)
    if kind == "b":
        return np.ascontiguousarray(values)
    if kind != "S":
        values = values.astype("S")
    values = np.ascontiguousarray(values)
    if values.size == 0:
        return np.zeros((0, 1), np.uint8)
    return values.view(np.uint8).reshape(len(values), values.dtype.itemsize)


def write_csv(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Write named columns as CSV: a header line, floats in their shortest round-trip digits
    (the core's writer, which formats a day's ten million numbers about three times faster
    than Arrow's)."""
    names = list(columns)
    arrays = [_csv_column(columns[name]) for name in names]
    with atomic_path(path) as temporary:
        _core.write_csv_columns(str(temporary), names, arrays)


def append_csv(path: str | Path, columns: dict[str, np.ndarray], header: bool) -> None:
    """Append rows to a CSV file being written (the header line with the first rows): for
    tables made chunk by chunk inside one :func:`atomic_path`."""
    names = list(columns)
    arrays = [_csv_column(columns[name]) for name in names]
    _core.write_csv_columns(str(path), names, arrays, append=not header)


def write_parquet(path: str | Path, columns: dict[str, np.ndarray] | pa.Table) -> None:
    table = columns if isinstance(columns, pa.Table) else table_from_columns(columns)
    # Dictionary encoding finds nothing to share in series of distinct floats and time stamps:
    # without it a day's attitude table is written four times faster and 20 % smaller.
    with atomic_path(path) as temporary:
        pa_parquet.write_table(table, temporary, use_dictionary=False)
