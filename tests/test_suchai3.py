"""examples/suchai3_to_telemetry.py on excerpts of SUCHAI-3's flight tables
(tests/authorities/suchai3)."""

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from attrecon.telemetry import read_telemetry

ROOT = Path(__file__).parent.parent
AUTHORITIES = Path(__file__).parent / "authorities" / "suchai3"
#: The raw readings reach 160 000 nT (a 110 000 nT bias): the range SUCHAI-3's spacecraft
#: file gives (examples/suchai3_spacecraft.toml).
SUCHAI3_RAW_RANGE_NT = (0.0, 3.0e5)


def _converter():
    spec = importlib.util.spec_from_file_location(
        "suchai3_to_telemetry", ROOT / "examples" / "suchai3_to_telemetry.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _input_rows(name):
    with (AUTHORITIES / name).open() as handle:
        return list(csv.DictReader(handle))


def test_the_2023_table_becomes_magnetometer_rows_in_nT(tmp_path, capsys):
    name = "suchai3_obc_2023-09-04_first120.csv"
    status = _converter().main([str(AUTHORITIES / name), str(tmp_path / "telemetry.csv")])
    assert status == 0, capsys.readouterr().err
    rows = _input_rows(name)
    telemetry = read_telemetry(tmp_path / "telemetry.csv", SUCHAI3_RAW_RANGE_NT)
    # Three rows share one second: the reader keeps the first.
    assert len(telemetry.mag_time) == len(rows) - 2
    assert telemetry.rejected == {
        "mag: duplicate time": 2,
        "gyro: duplicate time": 2,
        "css: duplicate time and diode": 6,
    }
    first = rows[0]
    assert telemetry.mag_time[0].utc_iso(0) == "2023-09-04T14:48:23Z"
    assert int(first["timestamp"]) == 1693838903
    np.testing.assert_allclose(
        telemetry.mag_sensor_nT[0], [100.0 * float(first[f"mag_{a}"]) for a in "xyz"], rtol=1e-12
    )
    # With the default range the raw readings (about 100 000 nT) are dropped, not used.
    assert len(read_telemetry(tmp_path / "telemetry.csv").mag_time) < len(rows) - 2


def test_gyro_and_photodiode_columns_become_rows_by_name(tmp_path):
    # The 2022 table orders its sun columns sun4, sun2, sun3.
    name = "suchai3_obc_2022-09-19_first20.csv"
    assert _converter().main([str(AUTHORITIES / name), str(tmp_path / "t.csv")]) == 0
    telemetry = read_telemetry(tmp_path / "t.csv", SUCHAI3_RAW_RANGE_NT)
    rows = sorted(_input_rows(name), key=lambda row: int(row["timestamp"]))
    assert len(telemetry.gyro_time) == len(rows)
    np.testing.assert_array_equal(telemetry.gyro_time.tai_ns, telemetry.mag_time.tai_ns)
    np.testing.assert_allclose(
        np.degrees(telemetry.gyro_rad_s[:, 2]), [float(r["acc_z"]) for r in rows], rtol=1e-12
    )
    # Photodiodes 1, 2, 3 are the columns sun2, sun3, sun4, each second.
    assert len(telemetry.css_time) == 3 * len(rows)
    np.testing.assert_array_equal(telemetry.css_diode, np.tile([1, 2, 3], len(rows)))
    current = telemetry.css_current_mA.reshape(-1, 3)
    assert current[:, 2].tolist() == [float(r["sun4"]) for r in rows]
    assert current[:, 0].tolist() == [float(r["sun2"]) for r in rows]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("sat_index,timestamp\n1,2\n", "has no acc_x column"),
        (
            "sat_index,timestamp,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z,sun2,sun3,sun4\n"
            "1,not-a-time,0,0,0,1,2,3,0,0,0\n",
            "no row with a readable time stamp",
        ),
    ],
)
def test_a_table_of_another_layout_is_one_line_of_error(tmp_path, capsys, content, message):
    path = tmp_path / "in.csv"
    path.write_text(content)
    assert _converter().main([str(path), str(tmp_path / "out.csv")]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1
    assert not (tmp_path / "out.csv").exists()
