"""Time scales, leap seconds and Earth orientation against the IERS tables and definitions."""

import warnings

import numpy as np
import pytest

from attrecon import times
from attrecon.errors import AttreconWarning, EarthOrientationRangeError, TimeError
from attrecon.times import NS_PER_S, Time, earth_orientation, use_earth_orientation_file

# TAI-UTC is an integer number of seconds since 1972: equality is exact.
# ERFA's two-part Julian dates resolve about 1e-11 s near J2000 (a day in 2**53 parts).
JD_RESOLUTION_S = 2e-11


def test_tai_minus_utc_steps_at_published_leap_seconds():
    # IERS Bulletin C: 28 s from 1993-07-01, 37 s from 2017-01-01.
    before = Time.from_utc("1993-06-30T23:59:59Z")
    after = Time.from_utc("1993-07-01T00:00:00Z")
    assert after - before == 2.0  # 23:59:60 was inserted
    utc_label_s = (
        np.datetime64("1993-07-01T00:00:00") - np.datetime64("2000-01-01")
    ) / np.timedelta64(1, "s")
    assert int(after.tai_ns) == (utc_label_s + 28) * NS_PER_S
    assert Time.from_utc("2017-01-01T00:00:00Z") - Time.from_utc("2016-12-31T23:59:59Z") == 2.0


def test_leap_second_reads_and_prints_as_second_60():
    t = Time.from_utc("2016-12-31T23:59:60.25Z")
    assert t.utc_iso(3) == "2016-12-31T23:59:60.250Z"
    assert t - Time.from_utc("2016-12-31T23:59:59.25Z") == 1.0
    # Rounded up past the end of the leap second, it is the next day's midnight.
    assert (t + 0.7499996).utc_iso(6) == "2017-01-01T00:00:00.000000Z"
    assert (t + 0.7499996).utc_iso(9) == "2016-12-31T23:59:60.999999600Z"


def test_iso_strings_and_their_bytes_agree_with_numpy():
    # Random instants over the whole span, and every nanosecond around the start and the end
    # of a leap second.
    rng = np.random.default_rng(1)
    first, last = Time.from_utc(["1972-01-01T00:00:00Z", "2026-01-01T00:00:00Z"]).tai_ns
    leap = int(Time.from_utc("1998-12-31T23:59:60Z").tai_ns)
    edges = np.arange(-3000, 3000)
    t = Time(
        np.concatenate([rng.integers(first, last, 10_000), leap + edges, leap + NS_PER_S + edges])
    )
    inside = (t.tai_ns >= leap) & (t.tai_ns < leap + NS_PER_S)
    assert all(text[17:19] == "60" for text in t.utc_iso(9)[inside])
    for decimals, unit in ((0, "s"), (3, "ms"), (6, "us"), (9, "ns")):
        text = t.utc_iso(decimals)
        assert text.dtype == f"<U{20 + (decimals + 1 if decimals else 0)}"
        np.testing.assert_array_equal(t.utc_iso_bytes(decimals).astype(str), text)
        step = 10 ** (9 - decimals)
        rounded = (t.utc_datetime64().astype(np.int64) + step // 2) // step * step
        expected = np.char.add(
            np.datetime_as_string(rounded.astype("datetime64[ns]"), unit=unit), "Z"
        )
        np.testing.assert_array_equal(text[~inside], expected[~inside])
    assert Time(np.zeros(0, dtype=np.int64)).utc_iso(6).shape == (0,)


def test_tt_is_tai_plus_32_184_s_and_j2000():
    # J2000.0 is 2000-01-01T12:00:00 TT = 11:58:55.816 UTC (TAI-UTC = 32 s).
    jd1, jd2 = Time.from_utc("2000-01-01T11:58:55.816Z").tt_jd()
    assert abs((jd1 - 2451545.0) + jd2) * 86400.0 < JD_RESOLUTION_S


def test_iso_forms_and_round_trip():
    iso = ["1993-07-15T00:00:00Z", "1993-07-15T00:00:00.5", "1993-196T00:00:01Z", "1993-07-15"]
    t = Time.from_utc(iso)
    assert list(t.seconds_since(t[0])) == [0.0, 0.5, 1.0, 0.0]
    assert Time.from_utc(t.utc_iso(9)) == t
    assert Time.from_utc(np.datetime64("1993-07-15T00:00:00.5")) == t[1]
    assert Time.from_utc("1993-07-15T00:00:00Z").is_scalar
    assert t.shape == (4,)


@pytest.mark.parametrize(
    "text", ["1993-02-30T00:00:00Z", "1993-07-15T24:00:00Z", "15/07/1993", "", "1993-366T00:00:00"]
)
def test_bad_strings_raise_naming_the_value(text):
    with pytest.raises(TimeError, match=r"1993|expected|valid|read"):
        Time.from_utc(text)


def test_before_1972_is_refused():
    with pytest.raises(TimeError, match="1972"):
        Time.from_utc("1971-12-31T00:00:00Z")


def test_earth_orientation_reproduces_table_rows_and_is_continuous_across_leap_second():
    table = earth_orientation()
    # At 0h UTC of a table day, the interpolated value is the row itself.
    row = np.searchsorted(table.mjd_utc, 49183.0)  # 1993-07-15
    t = Time.from_utc("1993-07-15T00:00:00Z")
    ut1_tai, xp, _ = t.earth_orientation()
    assert ut1_tai == pytest.approx(table.ut1_minus_tai_s[row], abs=1e-12)
    assert np.degrees(xp) * 3600 == pytest.approx(table.xp_arcsec[row], abs=1e-9)
    # UT1 moves by at most a few ms per day; across the 1993-07-01 leap second UT1 itself is
    # continuous even though UT1-UTC jumps by 1 s.
    around = Time.from_utc(["1993-06-30T23:59:59Z", "1993-07-01T00:00:00Z"])
    ut1_jd1, ut1_jd2 = around.ut1_jd()
    step_s = ((ut1_jd1[1] - ut1_jd1[0]) + (ut1_jd2[1] - ut1_jd2[0])) * 86400.0
    assert step_s == pytest.approx(2.0, abs=1e-5)


def test_earth_orientation_range():
    with pytest.raises(EarthOrientationRangeError, match="before the first day"):
        Time.from_utc("1972-06-01T00:00:00Z").earth_orientation()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        Time.from_utc("2031-01-01T00:00:00Z").earth_orientation()
    assert any(issubclass(w.category, AttreconWarning) for w in caught)


def test_user_finals_file_replaces_the_bundled_table(tmp_path):
    table = earth_orientation()
    row = np.searchsorted(table.mjd_utc, 49183.0)
    bundled = Path_of_table(table)
    lines = [line for line in bundled.read_text().splitlines() if line[7:15].strip()]
    subset = tmp_path / "finals.txt"
    subset.write_text("\n".join(lines[row - 5 : row + 5]) + "\n")
    try:
        use_earth_orientation_file(subset)
        assert earth_orientation().source == str(subset)
        with pytest.raises(EarthOrientationRangeError):
            Time.from_utc("1993-01-01T00:00:00Z").earth_orientation()
    finally:
        use_earth_orientation_file(None)
    assert earth_orientation().source == table.source


def Path_of_table(table):
    from pathlib import Path

    return Path(table.source)


def test_grid_and_arithmetic():
    start = Time.from_utc("1993-07-15T00:00:00Z")
    grid = Time.grid(start, start + 10.0, 2.5)
    assert len(grid) == 5
    assert grid[-1] - start == 10.0
    with pytest.raises(TimeError, match="before the start"):
        Time.grid(start, start - 1.0, 1.0)
    with pytest.raises(TimeError, match="positive"):
        Time.grid(start, start + 1.0, 0.0)


def test_decimal_year():
    assert Time.from_utc("1993-01-01T00:00:00Z").decimal_year() == 1993.0
    assert Time.from_utc("2024-07-02T00:00:00Z").decimal_year() == pytest.approx(2024 + 183 / 366)


def test_a_finals_file_out_of_order_or_with_a_wild_ut1_is_refused(tmp_path):
    from attrecon.errors import TimeError

    lines = Path_of_table(earth_orientation()).read_text().splitlines()
    rows = [line for line in lines if len(line) >= 68 and line[58:68].strip()][7000:7010]
    reversed_file = tmp_path / "reversed.txt"
    reversed_file.write_text("\n".join(rows[::-1]) + "\n")
    with pytest.raises(TimeError, match="expected the daily rows in increasing order"):
        use_earth_orientation_file(reversed_file)
    wild = [*rows[:3], rows[3][:58] + f"{10.0:10.7f}" + rows[3][68:], *rows[4:]]
    wild_file = tmp_path / "wild.txt"
    wild_file.write_text("\n".join(wild) + "\n")
    with pytest.raises(TimeError, match="UT1-UTC is 10 s"):
        use_earth_orientation_file(wild_file)
    assert earth_orientation().source != str(wild_file)


def test_a_finals_file_reads_the_same_with_lines_of_one_width_or_ragged(tmp_path):
    # The bundled table's lines share one width and are read as columns in one pass; a file
    # whose lines end at different columns (after the last one read) goes line by line. Both
    # give the same table, and a corrupt field in a file of one width is still reported with
    # its line.
    from attrecon.errors import TimeError

    lines = Path_of_table(earth_orientation()).read_text().splitlines()[7000:7010]
    assert len({len(line) for line in lines}) == 1
    assert times._finals_fixed_width(("\n".join(lines) + "\n").encode()) is not None
    ragged = [line[: 80 + i] for i, line in enumerate(lines)]
    assert times._finals_fixed_width(("\n".join(ragged) + "\n").encode()) is None
    assert len({len(line) for line in ragged}) > 1
    tables = []
    for name, rows in (("fixed.txt", lines), ("ragged.txt", ragged)):
        path = tmp_path / name
        path.write_text("\n".join(rows) + "\n")
        try:
            use_earth_orientation_file(path)
            tables.append(earth_orientation())
        finally:
            use_earth_orientation_file(None)
    for field in ("mjd_utc", "ut1_minus_tai_s", "xp_arcsec", "yp_arcsec"):
        np.testing.assert_array_equal(getattr(tables[0], field), getattr(tables[1], field))
    corrupt = [*lines[:4], lines[4][:20] + "x" + lines[4][21:], *lines[5:]]
    corrupt_file = tmp_path / "corrupt.txt"
    corrupt_file.write_text("\n".join(corrupt) + "\n")
    with pytest.raises(TimeError, match=r"corrupt.txt:5: not an IERS finals2000A row"):
        use_earth_orientation_file(corrupt_file)
    # A character that splits a line for the line-by-line reading splits it here too.
    split = [*lines[:4], lines[4][:30] + "\x0c" + lines[4][31:], *lines[5:]]
    split_file = tmp_path / "split.txt"
    split_file.write_text("\n".join(split) + "\n")
    with pytest.raises(TimeError, match=r"split.txt:\d+: not an IERS finals2000A row"):
        use_earth_orientation_file(split_file)


@pytest.mark.parametrize(
    "text", ["2300-01-01T00:00:00Z", "9999-12-31T00:00:00Z", "1600-001T00:00:00Z"]
)
def test_years_a_label_cannot_hold_are_named_not_wrapped_around(text):
    # numpy's datetime64[ns] wraps silently past 2262: 9999-12-31 would read as 1816.
    from attrecon.times import decimal_year_of_calendar, parse_utc_labels

    with pytest.raises(TimeError, match="outside the years"):
        Time.from_utc(text)
    with pytest.raises(TimeError, match="outside the years"):
        parse_utc_labels([text])
    with pytest.raises(TimeError, match="outside the years"):
        decimal_year_of_calendar(text)
