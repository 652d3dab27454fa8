"""The geomagnetic field model: against the BGS pyIGRF reference values, the official NOAA table,
and its own physics (B = -grad V, frame consistency, poles, range checks)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.polynomial.legendre import Legendre

from attrecon.environment import magfield
from attrecon.environment.earth import WGS84_A_KM, WGS84_B_KM
from attrecon.environment.magfield import (
    field_geocentric_nT,
    field_itrs_nT,
    igrf14,
    igrf_ned_nT,
    load_noaa_table,
    load_shc,
    potential_nT_km,
)
from attrecon.errors import AttreconError, FieldModelRangeError
from attrecon.times import Time

AUTHORITIES = Path(__file__).parent / "authorities" / "igrf"

# pyIGRF prints its values to 0.01 nT; 0.05 nT allows for that rounding and for a different
# order of summation, and is still a thousand times below the magnetometer noise.
BGS_TOLERANCE_NT = 0.05
# The SHC and NOAA files print the same decimals (and 5 x SV is exact at 0.1 nT), so the two
# readers may differ only by floating-point rounding.
SAME_DATA_TOLERANCE_NT = 1e-9
# Two routes through the same synthesis in double precision (field ~6e4 nT, eps ~2e-16).
ROUNDING_TOLERANCE_NT = 1e-6
# Central differences of V (~2e8 nT km) with a 10 m step: rounding ~eps V / h ~ 5e-6 nT,
# truncation ~h^2 |d3V| ~ 5e-7 nT (seen: 5e-6 nT at worst).
FD_STEP_KM = 0.01
FD_TOLERANCE_NT = 1e-4
# V ~ 2e8 nT km summed over ~100 terms in two different orders: ~1e-6 nT km of rounding.
POTENTIAL_TOLERANCE_NT_KM = 1e-4


def _pyigrf_values(name: str) -> np.ndarray:
    """Rows of decimal_year, colatitude_deg, longitude_deg, radius_km, X_nT, Y_nT, Z_nT."""
    with (AUTHORITIES / name).open() as handle:
        rows = [row for row in csv.reader(handle) if row and not row[0].startswith("#")]
    if rows[0] != [
        "decimal_year",
        "colatitude_deg",
        "longitude_deg",
        "radius_km",
        "X_nT",
        "Y_nT",
        "Z_nT",
    ]:
        raise AssertionError(f"unexpected columns in {name}: {rows[0]}")
    return np.array(rows[1:], dtype=float)


@pytest.fixture(scope="module")
def igrf13_shc():
    return load_shc(AUTHORITIES / "IGRF13.SHC")


@pytest.fixture(scope="module")
def igrf13_noaa():
    return load_noaa_table(AUTHORITIES / "igrf13coeffs.txt")


def _random_points(count: int, seed: int):
    """Radii 6300-8000 km, colatitudes over the whole sphere, longitudes, dates 1900-2030."""
    rng = np.random.default_rng(seed)
    radius_km = rng.uniform(6300.0, 8000.0, count)
    colatitude_rad = np.arccos(rng.uniform(-1.0, 1.0, count))
    longitude_rad = rng.uniform(-np.pi, np.pi, count)
    decimal_year = rng.uniform(1900.0, 2030.0, count)
    return radius_km, colatitude_rad, longitude_rad, decimal_year


def _spherical_to_itrs_km(radius_km, colatitude_rad, longitude_rad):
    sin_t = np.sin(colatitude_rad)
    return np.stack(
        [
            radius_km * sin_t * np.cos(longitude_rad),
            radius_km * sin_t * np.sin(longitude_rad),
            radius_km * np.cos(colatitude_rad),
        ],
        axis=-1,
    )


# --------------------------------------------------------------------------------------------
# Outside authorities


@pytest.mark.parametrize(
    ("values_file", "model_name"),
    [("pyigrf_test_values_igrf14.csv", "IGRF-14"), ("pyigrf_test_values_igrf13.csv", "IGRF13")],
)
def test_matches_bgs_pyigrf_values(values_file, model_name, igrf13_shc):
    model = igrf14() if model_name == "IGRF-14" else igrf13_shc
    values = _pyigrf_values(values_file)
    year, colatitude_deg, longitude_deg, radius_km = values[:, :4].T
    b_nT = field_geocentric_nT(
        radius_km, np.radians(colatitude_deg), np.radians(longitude_deg), year, model
    )
    np.testing.assert_allclose(b_nT, values[:, 4:], rtol=0.0, atol=BGS_TOLERANCE_NT)


def test_bundled_igrf14_is_the_full_model():
    model = igrf14()
    assert model is igrf14()
    assert model.nmax == 13
    assert model.span_yr == (1900.0, 2030.0)
    assert len(model.epochs_yr) == 27
    assert model.g_nT[-2, 1, 0] == -29350.0  # g(1,0) of IGRF-2025
    assert not model.g_nT.flags.writeable


def test_coefficients_at_the_epochs_are_the_file_values():
    model = igrf14()
    g, h = model.coefficients(model.epochs_yr)
    np.testing.assert_allclose(g, model.g_nT, rtol=0.0, atol=SAME_DATA_TOLERANCE_NT)
    np.testing.assert_allclose(h, model.h_nT, rtol=0.0, atol=SAME_DATA_TOLERANCE_NT)
    g_mid, _ = model.coefficients(2027.5)
    assert g_mid[1, 0] == pytest.approx(0.5 * (model.g_nT[-2, 1, 0] + model.g_nT[-1, 1, 0]))


DATES_FOR_TABLE_CHECK = [1900.0, 1957.3, 2012.5, 2020.0, 2022.7, 2025.0]


def test_noaa_table_reproduces_the_shc_coefficients(igrf13_shc, igrf13_noaa):
    np.testing.assert_array_equal(igrf13_noaa.epochs_yr, igrf13_shc.epochs_yr)
    assert igrf13_noaa.span_yr == igrf13_shc.span_yr == (1900.0, 2025.0)
    # 2022.7 and 2025.0 lie in the secular-variation interval, where the NOAA table's SV
    # column has to be extrapolated to match the SHC file's 2025.0 column.
    g_noaa, h_noaa = igrf13_noaa.coefficients(DATES_FOR_TABLE_CHECK)
    g_shc, h_shc = igrf13_shc.coefficients(DATES_FOR_TABLE_CHECK)
    np.testing.assert_allclose(g_noaa, g_shc, rtol=0.0, atol=SAME_DATA_TOLERANCE_NT)
    np.testing.assert_allclose(h_noaa, h_shc, rtol=0.0, atol=SAME_DATA_TOLERANCE_NT)
    # g(1,0) in 2025: IGRF-2020 plus 5 years of its SV, -29404.8 + 5 x 5.7.
    assert igrf13_noaa.coefficients(2025.0)[0][1, 0] == pytest.approx(-29376.3, abs=1e-9)


def test_noaa_table_reproduces_the_shc_field(igrf13_shc, igrf13_noaa):
    radius_km, colatitude_rad, longitude_rad, _ = _random_points(len(DATES_FOR_TABLE_CHECK), 3)
    args = (radius_km, colatitude_rad, longitude_rad, DATES_FOR_TABLE_CHECK)
    np.testing.assert_allclose(
        field_geocentric_nT(*args, igrf13_noaa),
        field_geocentric_nT(*args, igrf13_shc),
        rtol=0.0,
        atol=ROUNDING_TOLERANCE_NT,
    )


# --------------------------------------------------------------------------------------------
# Physics and frames


def _potential_closed_form_nT_km(radius_km, colatitude_rad, longitude_rad, year, model):
    """V from the textbook definition, independent of the module's recursions: Schmidt
    functions as sqrt(2 (n-m)!/(n+m)!) sin^m(t) d^m P_n / dx^m (m > 0) with numpy's Legendre
    polynomials."""
    g, h = model.coefficients(year)
    a = model.reference_radius_km
    x, sin_t = np.cos(colatitude_rad), np.sin(colatitude_rad)
    total = np.zeros_like(radius_km)
    for n in range(1, model.nmax + 1):
        for m in range(n + 1):
            norm = 1.0 if m == 0 else math.sqrt(2.0 * math.factorial(n - m) / math.factorial(n + m))
            p = norm * sin_t**m * Legendre.basis(n).deriv(m)(x)
            angular = g[..., n, m] * np.cos(m * longitude_rad) + h[..., n, m] * np.sin(
                m * longitude_rad
            )
            total += a * (a / radius_km) ** (n + 1) * angular * p
    return total


def test_potential_matches_the_closed_form():
    radius_km, colatitude_rad, longitude_rad, year = _random_points(100, 10)
    colatitude_rad[:2] = [0.0, np.pi]
    np.testing.assert_allclose(
        potential_nT_km(radius_km, colatitude_rad, longitude_rad, year),
        _potential_closed_form_nT_km(radius_km, colatitude_rad, longitude_rad, year, igrf14()),
        rtol=0.0,
        atol=POTENTIAL_TOLERANCE_NT_KM,
    )


def test_field_is_minus_the_gradient_of_the_closed_form_potential():
    radius_km, colatitude_rad, longitude_rad, year = _random_points(50, 11)
    # Keep the colatitude step (h / r) away from the poles; the poles are tested below.
    colatitude_rad = np.clip(colatitude_rad, 0.01, np.pi - 0.01)
    step = FD_STEP_KM

    def v(r, t, p):
        return _potential_closed_form_nT_km(r, t, p, year, igrf14())

    along_r = (
        v(radius_km + step, colatitude_rad, longitude_rad)
        - v(radius_km - step, colatitude_rad, longitude_rad)
    ) / (2 * step)
    dt = step / radius_km
    along_theta = (
        v(radius_km, colatitude_rad + dt, longitude_rad)
        - v(radius_km, colatitude_rad - dt, longitude_rad)
    ) / (2 * step)
    dp = step / (radius_km * np.sin(colatitude_rad))
    along_phi = (
        v(radius_km, colatitude_rad, longitude_rad + dp)
        - v(radius_km, colatitude_rad, longitude_rad - dp)
    ) / (2 * step)
    # North is -theta, east +phi, down -r; B = -grad V.
    expected_nT = np.stack([along_theta, -along_phi, along_r], axis=-1)
    b_nT = field_geocentric_nT(radius_km, colatitude_rad, longitude_rad, year)
    np.testing.assert_allclose(b_nT, expected_nT, rtol=0.0, atol=FD_TOLERANCE_NT)


def test_itrs_field_is_minus_the_cartesian_gradient_including_the_polar_axis():
    radius_km, colatitude_rad, longitude_rad, year = _random_points(20, 12)
    r_itrs_km = _spherical_to_itrs_km(radius_km, colatitude_rad, longitude_rad)
    # Points exactly on the polar axis, where the spherical frame is singular.
    r_itrs_km = np.vstack([r_itrs_km, [[0.0, 0.0, 7000.0], [0.0, 0.0, -6500.0]]])
    year = np.append(year, [2024.5, 1965.0])

    def v(r):
        rho = np.hypot(r[:, 0], r[:, 1])
        return potential_nT_km(
            np.linalg.norm(r, axis=1), np.arctan2(rho, r[:, 2]), np.arctan2(r[:, 1], r[:, 0]), year
        )

    gradient = np.empty_like(r_itrs_km)
    for axis in range(3):
        offset = np.zeros(3)
        offset[axis] = FD_STEP_KM
        gradient[:, axis] = (v(r_itrs_km + offset) - v(r_itrs_km - offset)) / (2 * FD_STEP_KM)
    b_itrs_nT = field_itrs_nT(r_itrs_km, year)
    np.testing.assert_allclose(b_itrs_nT, -gradient, rtol=0.0, atol=FD_TOLERANCE_NT)


def test_itrs_field_is_the_geocentric_field_rotated():
    radius_km, colatitude_rad, longitude_rad, year = _random_points(200, 13)
    x_nT, y_nT, z_nT = field_geocentric_nT(radius_km, colatitude_rad, longitude_rad, year).T
    ct, st = np.cos(colatitude_rad), np.sin(colatitude_rad)
    cp, sp = np.cos(longitude_rad), np.sin(longitude_rad)
    north = np.stack([-ct * cp, -ct * sp, st], axis=-1)
    east = np.stack([-sp, cp, np.zeros_like(cp)], axis=-1)
    down = np.stack([-st * cp, -st * sp, -ct], axis=-1)
    expected_nT = x_nT[:, None] * north + y_nT[:, None] * east + z_nT[:, None] * down
    r_itrs_km = _spherical_to_itrs_km(radius_km, colatitude_rad, longitude_rad)
    np.testing.assert_allclose(
        field_itrs_nT(r_itrs_km, year), expected_nT, rtol=0.0, atol=ROUNDING_TOLERANCE_NT
    )


UTC_2020 = "2020-06-01T00:00:00Z"


def test_ned_on_the_equator_at_height_zero_is_the_geocentric_field():
    lon_deg = np.array([-180.0, -97.5, 0.0, 33.3, 151.0])
    b_ned_nT = igrf_ned_nT(0.0, lon_deg, 0.0, UTC_2020)
    year = Time.from_utc(UTC_2020).decimal_year()
    expected_nT = field_geocentric_nT(WGS84_A_KM, np.pi / 2, np.radians(lon_deg), year)
    np.testing.assert_allclose(b_ned_nT, expected_nT, rtol=0.0, atol=ROUNDING_TOLERANCE_NT)


@pytest.mark.parametrize(("lat_deg", "colatitude_rad"), [(90.0, 0.0), (-90.0, np.pi)])
def test_ned_at_a_pole_is_finite_and_the_geocentric_field(lat_deg, colatitude_rad):
    lon_deg = np.array([0.0, 45.0, -120.0])
    b_ned_nT = igrf_ned_nT(lat_deg, lon_deg, 0.0, UTC_2020)
    assert np.all(np.isfinite(b_ned_nT))
    year = Time.from_utc(UTC_2020).decimal_year()
    # At a pole the geodetic and geocentric frames coincide; north depends on the longitude.
    expected_nT = field_geocentric_nT(WGS84_B_KM, colatitude_rad, np.radians(lon_deg), year)
    np.testing.assert_allclose(b_ned_nT, expected_nT, rtol=0.0, atol=ROUNDING_TOLERANCE_NT)


def test_ned_broadcasts_positions_and_times():
    times = Time.from_utc([UTC_2020, "2021-03-01T12:00:00Z", "2022-01-01T00:00:00Z"])
    many_times = igrf_ned_nT(51.5, -0.1, 0.05, times)
    assert many_times.shape == (3, 3)
    one_time = igrf_ned_nT([51.5, 51.5], [-0.1, -0.1], 0.05, UTC_2020)
    np.testing.assert_array_equal(one_time[0], many_times[0])
    np.testing.assert_array_equal(one_time[1], many_times[0])
    # London, 2020: a horizontal field near 19,500 nT and a down component near 45,000 nT.
    assert 19_000.0 < np.hypot(*many_times[0, :2]) < 20_000.0
    assert 44_000.0 < many_times[0, 2] < 46_000.0


def test_ten_thousand_points_in_one_call_match_point_by_point():
    radius_km, colatitude_rad, longitude_rad, year = _random_points(10_000, 14)
    b_nT = field_geocentric_nT(radius_km, colatitude_rad, longitude_rad, year)
    assert b_nT.shape == (10_000, 3)
    assert np.all(np.isfinite(b_nT))
    # No point may see another's data.
    for i in [0, 2047, 2048, 4095, 9999]:
        alone = field_geocentric_nT(radius_km[i], colatitude_rad[i], longitude_rad[i], year[i])
        np.testing.assert_allclose(b_nT[i], alone[0], rtol=0.0, atol=ROUNDING_TOLERANCE_NT)
    r_itrs_km = _spherical_to_itrs_km(radius_km, colatitude_rad, longitude_rad)
    assert field_itrs_nT(r_itrs_km, year).shape == (10_000, 3)


# --------------------------------------------------------------------------------------------
# Errors


@pytest.mark.parametrize("year", [1899.9, 2030.1, float("nan")])
def test_dates_outside_the_span_raise(year):
    model = igrf14()
    with pytest.raises(FieldModelRangeError, match=r"1900\.0 to 2030\.0"):
        model.coefficients(year)
    with pytest.raises(FieldModelRangeError, match="IGRF-14"):
        field_geocentric_nT(7000.0, 1.0, 0.5, [2020.0, year])
    with pytest.raises(FieldModelRangeError):
        field_itrs_nT([7000.0, 0.0, 0.0], year)


def test_a_range_error_names_the_date():
    with pytest.raises(FieldModelRangeError, match=r"1899\.9"):
        field_geocentric_nT(7000.0, 1.0, 0.5, 1899.9)


def _write_modified(tmp_path: Path, source: str, edit) -> Path:
    lines = (AUTHORITIES / source).read_text().splitlines()
    path = tmp_path / f"broken_{source}"
    path.write_text("\n".join(edit(lines)) + "\n")
    return path


def _drop_last_value(lines, index):
    lines[index] = lines[index].rstrip().rsplit(maxsplit=1)[0]
    return lines


# IGRF13.SHC: three comment lines, header on line 4, epochs on line 5, g(1,0) on line 6.
SHC_BREAKAGES = {
    "short row": (lambda lines: _drop_last_value(lines, 7), r"line 8: expected a coefficient"),
    "text in a value": (
        lambda lines: [*lines[:5], lines[5].replace("-31543", "-31x43"), *lines[6:]],
        r"line 6: the coefficients must be numbers",
    ),
    "spline header": (
        lambda lines: [*lines[:3], "1 13 26 6 1 1900.0 2025.0", *lines[4:]],
        r"line 4: only piecewise-linear",
    ),
    "bad header": (lambda lines: [*lines[:3], "IGRF 13", *lines[4:]], r"line 4: expected the SHC"),
    "too few epochs": (lambda lines: _drop_last_value(lines, 4), r"line 5: expected 26 epochs"),
    "epochs out of order": (
        lambda lines: [*lines[:4], lines[4].replace("1905.0", "1895.0"), *lines[5:]],
        r"line 5: the epochs .* strictly increasing",
    ),
    "missing row": (lambda lines: lines[:-1], r"h\(13,13\) is missing"),
    "repeated row": (lambda lines: [*lines, lines[-1]], r"line 201: .* more than expected"),
    "degree too high": (
        lambda lines: [*lines[:5], "14" + lines[5][1:], *lines[6:]],
        r"line 6: degree 14",
    ),
    "empty": (lambda lines: ["# nothing here"], r"no SHC header"),
}


@pytest.mark.parametrize("breakage", SHC_BREAKAGES)
def test_a_malformed_shc_file_raises(tmp_path, breakage):
    edit, message = SHC_BREAKAGES[breakage]
    path = _write_modified(tmp_path, "IGRF13.SHC", edit)
    with pytest.raises(AttreconError, match=message) as caught:
        load_shc(path)
    assert str(path) in str(caught.value)


# igrf13coeffs.txt: two comment lines, 'c/s' on line 3, 'g/h n m' on line 4, g(1,0) on line 5.
NOAA_BREAKAGES = {
    "short row": (lambda lines: _drop_last_value(lines, 6), r"line 7: expected a row"),
    "no heading": (lambda lines: [*lines[:3], *lines[4:]], r"line 4: expected the column"),
    "bad SV heading": (
        lambda lines: [*lines[:3], lines[3].replace("2020-25", "SV"), *lines[4:]],
        r"line 4: .*secular-variation interval",
    ),
    "h with m = 0": (
        lambda lines: [*lines[:4], "h" + lines[4][1:], *lines[5:]],
        r"line 5: h\(1,0\) is not",
    ),
    "repeated row": (lambda lines: [*lines, lines[-1]], r"line 200: h\(13,13\) appears twice"),
    "missing row": (lambda lines: [*lines[:4], *lines[5:]], r"g\(1,0\) is missing"),
}


@pytest.mark.parametrize("breakage", NOAA_BREAKAGES)
def test_a_malformed_noaa_table_raises(tmp_path, breakage):
    edit, message = NOAA_BREAKAGES[breakage]
    path = _write_modified(tmp_path, "igrf13coeffs.txt", edit)
    with pytest.raises(AttreconError, match=message) as caught:
        load_noaa_table(path)
    assert str(path) in str(caught.value)


def test_a_missing_file_raises(tmp_path):
    with pytest.raises(AttreconError, match="cannot read the field-model file"):
        load_shc(tmp_path / "absent.SHC")


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: field_geocentric_nT(-1.0, 1.0, 0.0, 2020.0), "radius must be positive"),
        (lambda: field_geocentric_nT(7000.0, 3.5, 0.0, 2020.0), r"colatitude must lie"),
        (lambda: field_geocentric_nT(7000.0, np.nan, 0.0, 2020.0), "finite"),
        (lambda: field_geocentric_nT([7e3, 7e3], [1.0, 1.0, 1.0], 0.0, 2020.0), "broadcast"),
        (lambda: field_itrs_nT(np.zeros((4, 2)), 2020.0), r"shape \(N, 3\)"),
        (lambda: field_itrs_nT(np.zeros((1, 3)), 2020.0), "centre"),
        (lambda: field_itrs_nT(np.ones((4, 3)) * 7e3, [2020.0, 2021.0]), "4 dates"),
        (lambda: igrf_ned_nT(91.0, 0.0, 0.0, UTC_2020), r"\[-90, 90\]"),
        (lambda: igrf_ned_nT([1.0, 2.0], [1.0, 2.0, 3.0], 0.0, UTC_2020), "broadcast"),
    ],
)
def test_bad_inputs_raise(call, message):
    with pytest.raises(AttreconError, match=message):
        call()


def test_the_model_refuses_inconsistent_arrays():
    model = igrf14()
    with pytest.raises(AttreconError, match="shape"):
        magfield.FieldModel(
            name="broken",
            epochs_yr=model.epochs_yr,
            g_nT=model.g_nT[:, :5, :5],
            h_nT=model.h_nT,
            nmax=13,
            span_yr=model.span_yr,
        )


def _ned_basis(lat_rad, lon_rad):
    """Rows north, east, down of the local frame at latitude ``lat_rad`` (geodetic or
    geocentric), in ITRS axes."""
    sin_lat, cos_lat = np.sin(lat_rad), np.cos(lat_rad)
    sin_lon, cos_lon = np.sin(lon_rad), np.cos(lon_rad)
    return np.stack(
        [
            np.stack([-sin_lat * cos_lon, -sin_lat * sin_lon, cos_lat], -1),
            np.stack([-sin_lon, cos_lon, np.zeros_like(lon_rad)], -1),
            np.stack([-cos_lat * cos_lon, -cos_lat * sin_lon, -sin_lat], -1),
        ],
        -2,
    )


@pytest.mark.parametrize("as_calendar", [False, True])
def test_ned_reaches_back_to_1900_by_decimal_year_and_by_calendar_date(as_calendar):
    """The pyIGRF points before 1972 (where UTC with leap seconds begins) through the geodetic
    interface: the NED field rotated onto the geocentric frame is the reference X, Y, Z."""
    from attrecon.environment.earth import itrs_to_geodetic

    rows = _pyigrf_values("pyigrf_test_values_igrf14.csv")
    rows = rows[rows[:, 0] < 1972]
    year, colatitude_deg, longitude_deg, radius_km = rows[:, :4].T
    lon = np.radians(longitude_deg)
    r_itrs_km = _spherical_to_itrs_km(radius_km, np.radians(colatitude_deg), lon)
    lat_deg, lon_deg, height_km = itrs_to_geodetic(r_itrs_km)
    # The reference years are whole: 1 January, 00:00.
    dates = [f"{int(y)}-01-01T00:00:00Z" for y in year] if as_calendar else year
    b_ned_nT = igrf_ned_nT(lat_deg, lon_deg, height_km, dates)
    geodetic = _ned_basis(np.radians(lat_deg), lon)
    geocentric = _ned_basis(np.radians(90.0 - colatitude_deg), lon)
    b_itrs_nT = np.einsum("nij,ni->nj", geodetic, b_ned_nT)
    b_xyz_nT = np.einsum("nij,nj->ni", geocentric, b_itrs_nT)
    np.testing.assert_allclose(b_xyz_nT, rows[:, 4:], rtol=0.0, atol=BGS_TOLERANCE_NT)


def test_ned_dates_mid_year_and_outside_the_model():
    # 1965-07-02T12:00 is 182.5 days into a 365-day year: 1965.5 exactly.
    by_date = igrf_ned_nT(10.0, 20.0, 500.0, "1965-07-02T12:00:00Z")
    by_year = igrf_ned_nT(10.0, 20.0, 500.0, 1965.5)
    np.testing.assert_allclose(by_date, by_year, rtol=0.0, atol=ROUNDING_TOLERANCE_NT)
    with pytest.raises(FieldModelRangeError, match=r"1900\.0 to 2030\.0"):
        igrf_ned_nT(10.0, 20.0, 500.0, "1899-12-31")
    with pytest.raises(FieldModelRangeError):
        igrf_ned_nT(10.0, 20.0, 500.0, 2030.5)
    with pytest.raises(AttreconError, match="cannot read"):
        igrf_ned_nT(10.0, 20.0, 500.0, "yesterday")


def test_dates_across_the_models_intervals_are_each_synthesized_with_their_own():
    """One call over dates in several five-year intervals gives each point the field of its
    own date (the synthesis runs once per interval)."""
    rng = np.random.default_rng(8)
    r = rng.normal(size=(40, 3))
    r *= 7000.0 / np.linalg.norm(r, axis=1, keepdims=True)
    years = rng.uniform(1900.0, 2030.0, 40)
    together = magfield.field_itrs_nT(r, years)
    alone = np.array([magfield.field_itrs_nT(r[i], years[i])[0] for i in range(40)])
    assert np.array_equal(together, alone)


def test_the_core_synthesis_refuses_inconsistent_arrays():
    from attrecon import _core

    packed = np.zeros(6)
    one = np.ones(1)
    with pytest.raises(_core.InputError, match="h_slope_nT_yr has 5 entries; expected 6"):
        _core.field_synthesis(2, 6371.2, packed, packed, packed, packed[:5], *[one] * 6)
    with pytest.raises(_core.InputError, match="the degree 0 is outside"):
        _core.field_synthesis(0, 6371.2, *[np.zeros(1)] * 4, *[one] * 6)
    with pytest.raises(_core.InputError, match="dt_yr has 2 entries"):
        _core.field_synthesis(2, 6371.2, *[packed] * 4, *[one] * 5, np.zeros(2))
