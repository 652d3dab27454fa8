"""Outputs are written whole or not at all, and the same whatever form their columns take."""

import numpy as np
import pyarrow as pa
import pytest

from attrecon.errors import AttreconError
from attrecon.io import atomic_path, staged_folder, string_array, table_from_columns, write_csv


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


def test_csv_of_byte_strings_and_of_a_table_is_the_csv_of_text(tmp_path):
    # The writers take S bytes, numpy text or an Arrow table; the file is the same.
    columns = {
        "time_utc": np.array(["1993-07-15T00:00:00Z", "1993-07-15T00:00:01Z"]),
        "t_s": np.array([-0.0, 1e-7]),
        "reason": np.array(["", "gate"], dtype=object),
        "used": np.array([True, False]),
    }
    write_csv(tmp_path / "text.csv", columns)
    as_bytes = {**columns, "time_utc": columns["time_utc"].astype("S")}
    as_bytes["reason"] = columns["reason"].astype("S")
    write_csv(tmp_path / "bytes.csv", as_bytes)
    write_csv(tmp_path / "table.csv", table_from_columns(as_bytes))
    text = (tmp_path / "text.csv").read_text()
    assert text.splitlines() == [
        "time_utc,t_s,reason,used",
        "1993-07-15T00:00:00Z,-0,,true",
        "1993-07-15T00:00:01Z,1e-7,gate,false",
    ]
    assert (tmp_path / "bytes.csv").read_text() == text == (tmp_path / "table.csv").read_text()
