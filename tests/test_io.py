"""Outputs are written whole or not at all, and the same whatever form their columns take."""

import numpy as np
import pyarrow as pa
import pytest

from attrecon.errors import AttreconError
from attrecon.io import atomic_path, check_output_folder, staged_folder, string_array, write_csv
from attrecon.products.solution import read_table


def test_a_failed_block_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.txt").write_text("old")
    with pytest.raises(RuntimeError), staged_folder(out) as staging:
        (staging / "a.txt").write_text("new")
        (staging / "b.txt").write_text("new")
        raise RuntimeError("the run failed half-way")
    assert (out / "a.txt").read_text() == "old"
    assert not (out / "b.txt").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging folder left


def test_a_finished_block_moves_everything_in(tmp_path):
    with staged_folder(tmp_path / "new" / "out") as staging:
        (staging / "a.txt").write_text("a")
    assert (tmp_path / "new" / "out" / "a.txt").read_text() == "a"


def test_atomic_file_and_bad_targets(tmp_path):
    target = tmp_path / "f.txt"
    with pytest.raises(ValueError), atomic_path(target) as temporary:
        temporary.write_text("partial")
        raise ValueError("interrupted")
    assert not target.exists() and list(tmp_path.iterdir()) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(AttreconError, match="not a folder"), staged_folder(tmp_path / "file"):
        pass


def test_byte_strings_become_the_same_arrow_strings_as_text():
    stamps = np.array(["1993-07-15T00:00:00.000000Z", "1993-07-15T00:00:01.000000Z"])
    padded = np.array(["sun", "", "horizon"])  # numpy pads the shorter ones with NULs
    for text in (stamps, padded, stamps[:0]):
        array = string_array(text.astype("S"))
        assert array.equals(pa.array(text.tolist(), type=pa.string()))


def test_csv_of_byte_strings_is_the_csv_of_text(tmp_path):
    # The writer takes S bytes, numpy text or Python strings; the file is the same.
    columns = {
        "time_utc": np.array(["1993-07-15T00:00:00Z", "1993-07-15T00:00:01Z"]),
        "t_s": np.array([-0.0, 1e-7]),
        "reason": np.array(["", "gate"], dtype=object),
        "used": np.array([True, False]),
        "count": np.array([3, -12]),
    }
    write_csv(tmp_path / "text.csv", columns)
    as_bytes = {**columns, "time_utc": columns["time_utc"].astype("S")}
    as_bytes["reason"] = columns["reason"].astype("S")
    write_csv(tmp_path / "bytes.csv", as_bytes)
    text = (tmp_path / "text.csv").read_text()
    assert text.splitlines() == [
        "time_utc,t_s,reason,used,count",
        "1993-07-15T00:00:00Z,-0.0,,true,3",
        "1993-07-15T00:00:01Z,1e-7,gate,false,-12",
    ]
    assert (tmp_path / "bytes.csv").read_text() == text


def test_csv_floats_read_back_to_the_same_numbers(tmp_path):
    # Shortest round-trip digits: every float comes back bit for bit (Python's parser and the
    # table reader), the non-finite ones as nan / inf.
    rng = np.random.default_rng(7)
    values = np.concatenate(
        [
            rng.normal(size=2000) * 10.0 ** rng.integers(-300, 300, size=2000),
            [0.0, -0.0, 5e-324, 1.7976931348623157e308, 0.1, 1 / 3, np.nan, np.inf, -np.inf],
        ]
    )
    path = tmp_path / "floats.csv"
    write_csv(path, {"value": values, "column_strided": np.column_stack([values, values])[:, 1]})
    lines = path.read_text().splitlines()
    assert lines[0] == "value,column_strided"
    back = np.array([float(line.split(",")[0]) for line in lines[1:]])
    finite = np.isfinite(values)
    assert np.array_equal(back[finite].view(np.int64), values[finite].view(np.int64))
    assert [line.split(",")[0] for line in lines[-3:]] == ["nan", "inf", "-inf"]
    table = read_table(path)
    np.testing.assert_array_equal(table["column_strided"][finite], values[finite])


def test_csv_refuses_a_value_that_would_break_the_format(tmp_path):
    with pytest.raises(ValueError, match="comma"):
        write_csv(tmp_path / "bad.csv", {"reason": np.array(["a,b"], dtype="S")})
    assert not (tmp_path / "bad.csv").exists()


def test_products_get_the_mode_of_any_new_file(tmp_path):
    import os
    import stat

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    write_csv(tmp_path / "product.csv", {"a": np.arange(3.0)})
    mode = stat.S_IMODE(os.stat(tmp_path / "product.csv").st_mode)
    assert mode == stat.S_IMODE(os.stat(plain).st_mode)


def test_a_rerun_into_a_folder_removes_the_earlier_runs_products_only(tmp_path):
    out = tmp_path / "out"
    with staged_folder(out, ("a.csv", "b.csv", "copy.*")) as staging:
        for name in ("a.csv", "b.csv", "copy.tle"):
            (staging / name).write_text("first")
    (out / "notes.txt").write_text("the user's")
    with staged_folder(out, ("a.csv", "b.csv", "copy.*")) as staging:
        (staging / "a.csv").write_text("second")
        (staging / "copy.oem").write_text("second")
    assert sorted(p.name for p in out.iterdir()) == ["a.csv", "copy.oem", "notes.txt"]
    assert (out / "a.csv").read_text() == "second"


def test_an_unwritable_place_is_named_as_the_user_gave_it(tmp_path, monkeypatch):
    # As root, file modes do not stop a write; a refusing temporary-file call stands in for a
    # read-only or pseudo file system. The message names the target, not the temporary name.
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkdtemp", refuse)
    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    target = tmp_path / "solution"
    for attempt in (
        lambda: check_output_folder(target),
        lambda: staged_folder(target).__enter__(),
        lambda: atomic_path(tmp_path / "out.csv").__enter__(),
    ):
        message = r"cannot write .*(solution|out\.csv): Permission denied"
        with pytest.raises(AttreconError, match=message):
            attempt()
    assert not target.exists()


def _hidden(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _run_and_kill_inside(out, ready=None):
    """A separate process that enters ``staged_folder(out)``, writes a product and is
    killed (SIGKILL: no clean-up of any kind runs), or with ``ready`` waits there until its
    standard input closes. Returns the process."""
    import subprocess
    import sys

    body = "import sys; sys.stdout.write('in\\n'); sys.stdout.flush(); sys.stdin.read()"
    if ready is None:
        body = "import os, signal; os.kill(os.getpid(), signal.SIGKILL)"
    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "from attrecon.io import staged_folder\n"
        f"with staged_folder(Path({str(out)!r})) as staging:\n"
        "    (staging / 'a.csv').write_text('partial')\n"
        f"    {body}\n"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )


def test_a_later_run_removes_the_staging_folder_a_killed_run_left(tmp_path):
    import signal

    out = tmp_path / "out"
    killed = _run_and_kill_inside(out)
    assert killed.wait(timeout=60) == -signal.SIGKILL
    left = _hidden(tmp_path)
    assert len(left) == 1 and left[0].startswith(".out.")
    check_output_folder(out)
    assert _hidden(tmp_path) == []
    killed = _run_and_kill_inside(out)
    killed.wait(timeout=60)
    with staged_folder(out) as staging:
        (staging / "a.csv").write_text("whole")
    assert _hidden(tmp_path) == []
    assert [p.name for p in out.iterdir()] == ["a.csv"]  # the lock file stays behind


def test_staging_folders_in_use_or_not_provably_attrecons_are_left(tmp_path):
    out = tmp_path / "out"
    running = _run_and_kill_inside(out, ready=True)
    try:
        assert running.stdout.readline() == "in\n"
        in_use = _hidden(tmp_path)
        # Look-alikes: no lock file (another program's, or a folder the user made), another
        # output's staging folder, a name that only starts like one.
        for name in (".out.abcd1234", ".out.b.abcd1234", ".out.abcd12345"):
            (tmp_path / name).mkdir()
        (tmp_path / ".out.abcd12345" / ".attrecon-staging.lock").write_text("1 nowhere\n")
        with staged_folder(out) as staging:
            (staging / "b.csv").write_text("b")
        assert _hidden(tmp_path) == sorted(
            [*in_use, ".out.abcd1234", ".out.b.abcd1234", ".out.abcd12345"]
        )
    finally:
        running.stdin.close()
        running.wait(timeout=60)
    assert running.returncode == 0
    assert _hidden(tmp_path) == sorted([".out.abcd1234", ".out.b.abcd1234", ".out.abcd12345"])
