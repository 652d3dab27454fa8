"""The environment command as an operator uses it: good runs, and bad input refused cleanly."""

import csv

import numpy as np
import pytest

from attrecon.cli import main
from attrecon.scenario import load_scenario

EXIT_USAGE = 2


@pytest.fixture(scope="module")
def tle_file(tmp_path_factory):
    scenario = load_scenario("alexis")
    line1, line2 = scenario.orbit.tle_lines(scenario.epoch)
    path = tmp_path_factory.mktemp("tle") / "alexis.tle"
    path.write_text(f"ALEXIS\n{line1}\n{line2}\n")
    return path


def _run(args, capsys):
    code = main(args)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _environment(tle, start, stop, out, capsys, step=None):
    """``attrecon environment`` over one TLE file and span."""
    args = ["environment", "--tle", str(tle), "--start", start, "--stop", stop]
    if step is not None:
        args += ["--step", str(step)]
    return _run([*args, "--out", str(out)], capsys)


def test_environment_writes_the_documented_columns(tle_file, tmp_path, capsys):
    out = tmp_path / "env.csv"
    code, stdout, _ = _environment(
        tle_file, "1993-07-15T00:00:00Z", "1993-07-15T00:10:00Z", out, capsys, step=30
    )
    assert code == 0
    with out.open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 21
    expected = [
        "time_utc",
        "r_x_gcrs_km",
        "r_y_gcrs_km",
        "r_z_gcrs_km",
        "v_x_gcrs_km_s",
        "v_y_gcrs_km_s",
        "v_z_gcrs_km_s",
        "sun_x_gcrs",
        "sun_y_gcrs",
        "sun_z_gcrs",
        "illuminated_fraction",
        "b_x_gcrs_nT",
        "b_y_gcrs_nT",
        "b_z_gcrs_nT",
        "density_kg_m3",
    ]
    assert list(rows[0])[: len(expected)] == expected
    assert rows[0]["time_utc"] == "1993-07-15T00:00:00.000Z"
    r = np.array([[float(row[f"r_{a}_gcrs_km"]) for a in "xyz"] for row in rows])
    # The default orbit is 742 x 746 km above the equator's radius: |r| near 7122 km.
    assert np.all(np.abs(np.linalg.norm(r, axis=1) - 7122.0) < 30.0)
    assert "umbra" in stdout


def _assert_refused(code, stderr, out, *words):
    assert code == EXIT_USAGE
    assert stderr.startswith("attrecon: error:")
    assert "Traceback" not in stderr
    for word in words:
        assert word in stderr
    assert not out.exists()
    assert not list(out.parent.glob(f".{out.name}*"))


def test_wrong_checksum_is_refused(tle_file, tmp_path, capsys):
    lines = tle_file.read_text().splitlines()
    bad_digit = str((int(lines[2][68]) + 1) % 10)
    bad = tmp_path / "bad.tle"
    bad.write_text("\n".join([lines[0], lines[1], lines[2][:68] + bad_digit]) + "\n")
    out = tmp_path / "env.csv"
    code, _, err = _environment(bad, "1993-07-15T00:00:00Z", "1993-07-15T00:10:00Z", out, capsys)
    _assert_refused(code, err, out, "checksum")


def test_truncated_line_is_refused(tle_file, tmp_path, capsys):
    lines = tle_file.read_text().splitlines()
    bad = tmp_path / "short.tle"
    bad.write_text("\n".join([lines[0], lines[1][:50], lines[2]]) + "\n")
    out = tmp_path / "env.csv"
    code, _, err = _environment(bad, "1993-07-15T00:00:00Z", "1993-07-15T00:10:00Z", out, capsys)
    _assert_refused(code, err, out)


def test_date_outside_igrf14_is_refused(tle_file, tmp_path, capsys):
    out = tmp_path / "env.csv"
    code, _, err = _environment(
        tle_file, "2031-01-01T00:00:00Z", "2031-01-01T00:10:00Z", out, capsys
    )
    _assert_refused(code, err, out, "2030")


def test_stop_before_start_is_refused(tle_file, tmp_path, capsys):
    out = tmp_path / "env.csv"
    code, _, err = _environment(
        tle_file, "1993-07-15T01:00:00Z", "1993-07-15T00:00:00Z", out, capsys
    )
    _assert_refused(code, err, out, "after --start")


def test_missing_file_and_bad_time_are_refused(tmp_path, capsys):
    out = tmp_path / "env.csv"
    code, _, err = _environment(
        tmp_path / "none.tle", "1993-07-15T00:00:00Z", "1993-07-15T00:10:00Z", out, capsys
    )
    _assert_refused(code, err, out, "does not exist")
    code, _, err = _environment(
        tmp_path / "none.tle", "yesterday", "1993-07-15T00:10:00Z", out, capsys
    )
    _assert_refused(code, err, out, "yesterday")


def test_demo_runs(tmp_path, capsys):
    code, stdout, _ = _run(["demo", "--out", str(tmp_path / "demo")], capsys)
    assert code == 0
    assert (tmp_path / "demo" / "solution" / "attitude.csv").stat().st_size > 0
    assert (tmp_path / "demo" / "evaluation.json").is_file()
    assert "attitude  rms" in stdout


def test_a_span_over_a_year_is_refused(tle_file, tmp_path, capsys):
    out = tmp_path / "env.csv"
    code, _, err = _environment(
        tle_file, "1993-07-15T00:00:00Z", "1995-07-15T00:00:00Z", out, capsys, step=3600
    )
    _assert_refused(code, err, out, "tabulate it a year at a time")


def test_version_prints_the_installed_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"attrecon {version('attrecon')}"
