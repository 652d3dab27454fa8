"""The telemetry reader: bad rows are dropped and counted by reason, never fatal unless nothing
usable remains."""

import numpy as np
import pytest

from attrecon.errors import TelemetryError
from attrecon.telemetry import (
    COLUMNS,
    OPTIONAL_COLUMNS,
    SIGHTING_COLUMNS,
    VALUE_COLUMNS,
    read_telemetry,
    write_telemetry,
)

HEADER = ",".join((*COLUMNS, *VALUE_COLUMNS["gyro"], *VALUE_COLUMNS["css"]))


def _row(
    time,
    kind,
    sun=("", ""),
    mag=("", "", ""),
    edge="",
    coil=("", "", ""),
    gyro=("", "", ""),
    css=("", ""),
):
    cells = [*map(str, sun), *map(str, mag), edge, *map(str, coil), *map(str, gyro)]
    return ",".join([time, kind, *cells, *map(str, css)])


def _write(tmp_path, rows, name="t.csv"):
    path = tmp_path / name
    path.write_text("\n".join([HEADER, *rows]) + "\n")
    return path


def test_clean_rows_are_read_by_sensor(tmp_path):
    path = _write(
        tmp_path,
        [
            _row("1993-07-15T00:00:00Z", "sun", sun=(0.5, -1.25)),
            _row("1993-07-15T00:00:00Z", "mag", mag=(100.0, -200.0, 300.0)),
            _row("1993-07-15T00:00:03.412518Z", "horizon", edge="in"),
            _row("1993-07-15T00:00:09.1Z", "horizon", edge="out"),
            _row("1993-07-15T00:00:10Z", "coil", coil=(0, 0, 2)),
        ],
    )
    t = read_telemetry(path)
    assert t.counts() == {"sun": 1, "mag": 1, "horizon": 2, "coil": 1}
    assert t.sun_alpha_deg[0] == 0.5 and t.sun_beta_deg[0] == -1.25
    np.testing.assert_array_equal(t.mag_sensor_nT[0], [100.0, -200.0, 300.0])
    assert list(t.horizon_earth_in) == [True, False]
    assert t.horizon_time[0].utc_iso(6) == "1993-07-15T00:00:03.412518Z"
    assert not t.rejected


def test_gyro_and_photodiode_rows_are_read_and_checked(tmp_path):
    rows = [_row(f"2023-09-04T14:48:{s:02d}Z", "gyro", gyro=(0.1, -1.0, 0.02)) for s in range(5)]
    rows += [
        _row(f"2023-09-04T14:48:{s:02d}Z", "css", css=(d, 10.0 * d))
        for s in range(5)
        for d in (1, 2)
    ]
    rows += [
        _row("2023-09-04T14:48:01Z", "css", css=(2, 99.0)),  # the same diode at the same time
        _row("2023-09-04T14:48:06Z", "css", css=(1.5, 3.0)),
        _row("2023-09-04T14:48:06Z", "css", css=(0, 3.0)),
        _row("2023-09-04T14:48:06Z", "css", css=(3, "")),
        _row("2023-09-04T14:48:06Z", "gyro", gyro=(100.0, 0.0, 0.0)),
        _row("2023-09-04T14:48:07Z", "gyro", gyro=("", 0.0, 0.0)),
    ]
    t = read_telemetry(_write(tmp_path, rows))
    assert t.counts() == {"sun": 0, "mag": 0, "horizon": 0, "coil": 0, "gyro": 5, "css": 10}
    np.testing.assert_array_equal(t.gyro_rad_s[3], [0.1, -1.0, 0.02])
    np.testing.assert_array_equal(t.css_diode[:4], [1, 2, 1, 2])
    assert t.css_current_mA[3] == 20.0  # the first of the two readings of diode 2 at 01 s
    r = t.rejected
    assert r["css: duplicate time and diode"] == 1
    assert sum(v for k, v in r.items() if k.startswith("css: diode not")) == 3
    assert sum(v for k, v in r.items() if k.startswith("gyro: rate")) == 2


def test_a_file_without_gyro_or_photodiode_rows_keeps_the_spinner_s_columns(tmp_path):
    path = _write(tmp_path, [_row("1993-07-15T00:00:00Z", "mag", mag=(1.0, 2.0, 3.0))])
    out = tmp_path / "again.csv"
    write_telemetry(out, read_telemetry(path))
    header = out.read_text().splitlines()[0].split(",")
    assert header == [name for name in COLUMNS if name not in OPTIONAL_COLUMNS]


def test_each_optional_group_is_written_after_the_spinner_s_columns_only_with_its_rows(tmp_path):
    # A file with sightings and gyro rates but no photodiode currents: the sightings' five
    # columns, then the gyro's three; read back with the frame declared, every row returns.
    mag = _row("1993-07-15T00:00:00Z", "mag", mag=(1.0, 2.0, 3.0))
    gyro = _row("1993-07-15T00:00:01Z", "gyro", gyro=(0.1, -0.2, 0.3))
    path = _write(tmp_path, [mag, gyro])
    telemetry = read_telemetry(path)
    telemetry.sighting_time = telemetry.mag_time
    telemetry.sighting_frame = np.array(["payload"], dtype=object)
    telemetry.sighting_ref_ra_deg = np.array([10.0])
    telemetry.sighting_ref_dec_deg = np.array([-20.0])
    telemetry.sighting_alpha_deg = np.array([0.5])
    telemetry.sighting_beta_deg = np.array([-1.0])
    out = tmp_path / "both.csv"
    write_telemetry(out, telemetry)
    header = out.read_text().splitlines()[0].split(",")
    assert header == [*COLUMNS, *SIGHTING_COLUMNS, *VALUE_COLUMNS["gyro"]]
    again = read_telemetry(out, sighting_fields_of_view_deg={"payload": 4.0})
    assert again.counts() == {"sun": 0, "mag": 1, "horizon": 0, "coil": 0, "sighting": 1, "gyro": 1}
    np.testing.assert_array_equal(again.gyro_rad_s[0], [0.1, -0.2, 0.3])
    assert again.sighting_frame.tolist() == ["payload"]
    assert again.sighting_alpha_deg.tolist() == [0.5]


def test_garbage_is_dropped_and_counted(tmp_path):
    good = [_row(f"1993-07-15T00:00:{s:02d}Z", "mag", mag=(1.0, 2.0, 3.0)) for s in range(10)]
    bad = [
        "this is not a row",
        _row("1993-07-15T25:00:00Z", "mag", mag=(1, 2, 3)),
        _row("yesterday", "sun", sun=(1, 2)),
        _row("1993-07-15T00:00:20Z", "star", sun=(1, 2)),
        _row("1993-07-15T00:00:21Z", "mag", mag=("nan", 2, 3)),
        _row("1993-07-15T00:00:22Z", "mag", mag=("", 2, 3)),
        _row("1993-07-15T00:00:23Z", "sun", sun=("x", 2)),
        _row("1993-07-15T00:00:24Z", "sun", sun=(95.0, 2)),
        _row("1993-07-15T00:00:25Z", "horizon", edge="sideways"),
        _row("1993-07-15T00:00:05Z", "mag", mag=(9.0, 9.0, 9.0)),  # duplicate time
    ]
    t = read_telemetry(_write(tmp_path, good + bad))
    assert t.counts()["mag"] == 10
    np.testing.assert_array_equal(t.mag_sensor_nT[5], [1.0, 2.0, 3.0])  # the first kept
    r = t.rejected
    assert r["unreadable row (wrong number of fields)"] == 1
    assert r["unreadable time"] == 2
    assert r["unknown kind"] == 1
    assert r["mag: duplicate time"] == 1
    assert sum(v for k, v in r.items() if k.startswith("mag: component")) == 2
    assert sum(v for k, v in r.items() if k.startswith("sun: angle")) == 2
    assert sum(v for k, v in r.items() if k.startswith("horizon:")) == 1


def test_out_of_order_rows_are_sorted_and_counted(tmp_path):
    rows = [_row(f"1993-07-15T00:00:{s:02d}Z", "mag", mag=(s, 0, 0)) for s in (3, 1, 2, 0)]
    t = read_telemetry(_write(tmp_path, rows))
    assert t.reordered_rows == 2
    np.testing.assert_array_equal(t.mag_sensor_nT[:, 0], [0, 1, 2, 3])
    assert np.all(np.diff(t.mag_time.tai_ns) > 0)


def test_a_sensor_absent_throughout_is_fine(tmp_path):
    rows = [_row(f"1993-07-15T00:00:{s:02d}Z", "sun", sun=(0.1, 0.2)) for s in range(5)]
    t = read_telemetry(_write(tmp_path, rows))
    assert t.counts() == {"sun": 5, "mag": 0, "horizon": 0, "coil": 0}


def test_nothing_usable_is_a_clear_error(tmp_path):
    with pytest.raises(TelemetryError, match="no usable measurement"):
        read_telemetry(_write(tmp_path, ["garbage", _row("junk", "mag", mag=(1, 2, 3))]))
    with pytest.raises(TelemetryError, match="does not exist"):
        read_telemetry(tmp_path / "none.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(TelemetryError):
        read_telemetry(tmp_path / "empty.csv")
    (tmp_path / "nohead.csv").write_text("a,b\n1,2\n")
    with pytest.raises(TelemetryError, match="time_utc"):
        read_telemetry(tmp_path / "nohead.csv")


def test_time_stamps_read_by_arrow_agree_with_the_careful_parser():
    """The plain stamps go through Arrow's parser, every other form through the careful one:
    together they must read each cell as the careful parser alone does, to the nanosecond."""
    import pyarrow as pa

    from attrecon.telemetry import _time_column
    from attrecon.times import parse_utc_lenient

    cells = [
        "1993-07-15T00:00:00.000000Z",
        "1993-07-15T00:00:01.5Z",
        "1993-07-15T23:59:59.123456789Z",
        "1992-06-30T23:59:60.250000Z",  # inside a leap second
        "1993-07-15 00:00:03Z",
        "  1993-07-15T00:00:05Z ",
        "1993-196T00:00:07Z",
        "1960-01-01T00:00:00Z",  # before UTC with leap seconds
        "1993-07-15T00:00:0x.0Z",
        "",
        None,
    ]
    expected_tai_ns, expected_ok = parse_utc_lenient(np.array(cells, dtype=object))
    tai_ns, ok = _time_column(pa.chunked_array([pa.array(cells, type=pa.string())]))
    np.testing.assert_array_equal(ok, expected_ok)
    np.testing.assert_array_equal(tai_ns, expected_tai_ns)
    assert ok[:4].all() and not ok[-4:].any()
    # A date that does not exist among the plain stamps sends the column the careful way.
    cells[1] = "1993-02-30T00:00:00Z"
    tai_ns, ok = _time_column(pa.chunked_array([pa.array(cells, type=pa.string())]))
    np.testing.assert_array_equal(ok, parse_utc_lenient(np.array(cells, dtype=object))[1])
    assert not ok[1]


def test_a_row_that_is_not_utf8_is_dropped_and_counted(tmp_path):
    rows = [_row(f"1993-07-15T00:00:{s:02d}Z", "mag", mag=(1.0, 2.0, 3.0)) for s in range(20)]
    path = tmp_path / "t.csv"
    lines = [HEADER.encode(), *(r.encode() for r in rows)]
    lines[5] = b"1993-07-15T00:00:04Z,m\xffg,,,1,2,3,,,,"
    path.write_bytes(b"\n".join(lines) + b"\n")
    t = read_telemetry(path)
    assert t.counts()["mag"] == 19
    assert t.rejected == {"unreadable row (not UTF-8 text)": 1}


def test_a_stray_time_stamp_far_from_the_rest_is_dropped_and_counted(tmp_path):
    rows = [_row(f"1993-07-15T00:00:{s:02d}Z", "mag", mag=(1.0, 2.0, 3.0)) for s in range(20)]
    rows.append(_row("1993-07-16T00:00:00Z", "mag", mag=(1.0, 2.0, 3.0)))
    t = read_telemetry(_write(tmp_path, rows))
    assert t.span()[1].utc_iso(0) == "1993-07-15T00:00:19Z"
    assert t.rejected == {"isolated time (no other row within 1 h)": 1}


def test_rows_of_a_kind_without_its_columns_name_the_missing_column(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(
        "time_utc,kind,mag_x_nt,mag_y_nT,mag_z_nT\n1993-07-15T00:00:00Z,mag,1,2,3\n"
        "1993-07-15T00:00:01Z,mag,1,2,3\n"
    )
    with pytest.raises(TelemetryError, match="mag rows but no mag_x_nT column"):
        read_telemetry(path)


def test_an_absurd_field_reading_is_dropped_without_a_numeric_warning(tmp_path):
    import warnings

    rows = [_row(f"1993-07-15T00:00:{s:02d}Z", "mag", mag=(1.0, 2.0, 3.0)) for s in range(20)]
    rows[3] = _row("1993-07-15T00:00:03Z", "mag", mag=(1e200, 2.0, 3.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = read_telemetry(_write(tmp_path, rows))
    assert t.counts()["mag"] == 19


def test_a_time_before_1972_is_counted_as_such(tmp_path):
    rows = [_row(f"1993-07-15T00:00:{s:02d}Z", "mag", mag=(1.0, 2.0, 3.0)) for s in range(20)]
    rows[2] = _row("1950-07-15T00:00:02Z", "mag", mag=(1.0, 2.0, 3.0))
    rows[3] = _row("yesterday", "mag", mag=(1.0, 2.0, 3.0))
    t = read_telemetry(_write(tmp_path, rows))
    assert t.rejected == {
        "time before 1972 (UTC with leap seconds begins then)": 1,
        "unreadable time": 1,
    }


@pytest.mark.parametrize("zone", ["UTC", "+02:00", None])
def test_parquet_timestamps_are_instants_read_without_a_warning(tmp_path, zone):
    # A zoned timestamp is an instant (its zone only labels it); one without a zone is a UTC
    # clock reading, as the text stamps are. Either way the same times as the CSV, and a
    # missing cell or one outside the time scale's span is dropped and counted, quietly.
    import datetime
    import warnings

    import pyarrow as pa
    import pyarrow.parquet as pa_parquet

    stamp = "1993-07-15T00:00:{:02d}.25Z"
    rows = [_row(stamp.format(s), "mag", mag=(1.0, 2.0, float(s))) for s in range(20)]
    reference = read_telemetry(_write(tmp_path, rows))
    start = datetime.datetime(1993, 7, 15, tzinfo=datetime.UTC)
    stamps = [start + datetime.timedelta(seconds=s + 0.25) for s in range(20)]
    stamps[4] = None
    stamps[9] = datetime.datetime(1950, 1, 1, tzinfo=datetime.UTC)
    stamps[11] = datetime.datetime(2500, 1, 1, tzinfo=datetime.UTC)
    if zone is None:
        stamps = [s.replace(tzinfo=None) if s else None for s in stamps]
    table = pa.table(
        {
            "time_utc": pa.array(stamps, pa.timestamp("us", zone)),
            "kind": ["mag"] * 20,
            "mag_x_nT": [1.0] * 20,
            "mag_y_nT": [2.0] * 20,
            "mag_z_nT": [float(s) for s in range(20)],
        }
    )
    path = tmp_path / "t.parquet"
    pa_parquet.write_table(table, path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = read_telemetry(path)
    kept = [s for s in range(20) if s not in (4, 9, 11)]
    assert t.mag_time.utc_iso(6).tolist() == reference.mag_time[kept].utc_iso(6).tolist()
    np.testing.assert_array_equal(t.mag_sensor_nT[:, 2], kept)
    assert sum(t.rejected.values()) == 3


@pytest.mark.parametrize("unit", ["s", "ms", "us", "ns"])
def test_parquet_timestamps_keep_their_unit_s_precision(tmp_path, unit):
    # Horizon crossings need better than a millisecond: a nanosecond column is read to the
    # nanosecond; a cell beyond what the time scale spans is dropped, not an overflow.
    import pyarrow as pa
    import pyarrow.parquet as pa_parquet

    offset_ns = 123_456_789 if unit == "ns" else 0
    start = np.datetime64("1993-07-15T00:00:00", "ns") + np.timedelta64(offset_ns, "ns")
    stamps = (start + np.arange(20) * np.timedelta64(1, "s")).astype(f"datetime64[{unit}]")
    column = pa.array(stamps, pa.timestamp(unit, "UTC"))
    if unit == "s":
        column = pa.concat_arrays([column, pa.array([10**15], pa.timestamp("s", "UTC"))])
    rows = len(column)
    table = pa.table(
        {"time_utc": column, "kind": ["mag"] * rows}
        | {name: [1.0] * rows for name in ("mag_x_nT", "mag_y_nT", "mag_z_nT")}
    )
    pa_parquet.write_table(table, tmp_path / "t.parquet")
    t = read_telemetry(tmp_path / "t.parquet")
    assert t.mag_time[0].utc_iso(9) == f"1993-07-15T00:00:00.{offset_ns:09d}Z"
    assert len(t.mag_time) == 20
    assert t.rejected == ({"unreadable time": 1} if unit == "s" else {})
