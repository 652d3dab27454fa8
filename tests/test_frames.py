"""Frames: GCRS <-> ITRS (IAU 2006/2000A, CIO based) and SGP4's TEME."""

import erfa
import numpy as np
import pytest

from attrecon import frames
from attrecon.errors import AttreconError
from attrecon.times import ARCSEC_TO_RAD, Time

# Vallado, Crawford, Hujsak & Kelso, "Revisiting Spacetrack Report #3", AIAA 2006-6753,
# Appendix C: the TEME example (the same case as Vallado 2013, Example 3-15). Skyfield tests the
# TEME -> ITRF step in skyfield/tests/test_earth_satellites.py
# (test_appendix_c_conversion_from_TEME_to_ITRF) and astropy the inverse in
# astropy/coordinates/tests/test_intermediate_transformations.py (test_teme_itrf).
VALLADO_EPOCH_UTC = "2004-04-06T07:51:28.386009Z"
VALLADO_R_TEME_KM = np.array([5094.18016210, 6127.64465950, 6380.34453270])
VALLADO_V_TEME_KM_S = np.array([-4.746131487, 0.785818041, 5.531931288])
VALLADO_DUT1_S = -0.4399619  # UT1 - UTC
VALLADO_TAI_MINUS_UTC_S = 32.0
VALLADO_XP_ARCSEC = -0.140682
VALLADO_YP_ARCSEC = 0.333309
VALLADO_R_ITRF_KM = np.array([-1033.4793830, 7901.2952754, 6380.3565958])
VALLADO_V_ITRF_KM_S = np.array([-3.225636520, -2.872451450, 5.531924446])
# GCRF as published for this example (IAU-76/FK5 reduction with the IERS dpsi, deps
# corrections; the IAU 2006/2000A CIO reduction of Vallado's book gives
# 5102.508959, 6123.011403, 6378.136925 km, within 1 cm of these).
VALLADO_R_GCRF_KM = np.array([5102.508958, 6123.011401, 6378.136928])
VALLADO_V_GCRF_KM_S = np.array([-4.743220157, 0.790536497, 5.533755727])

# The acceptance bound: 1 m and 1 mm/s. Measured: about 9 mm (ITRF) and 3 mm (GCRF); what is
# left is the FK5 versus IAU 2006 modelling and the rounding of the published digits.
VALLADO_POSITION_TOL_KM = 1e-3
VALLADO_VELOCITY_TOL_KM_S = 1e-6

# A rotation and its inverse reproduce a 7000 km vector to float rounding.
ROUND_TRIP_TOL_KM = 1e-9
ROUND_TRIP_TOL_KM_S = 1e-12
# The grid-interpolated X, Y, s against direct ERFA calls. The accuracy required is "far below
# 1 mas" (4.8e-9 rad); what is measured is float rounding, about 4e-16 rad.
CIP_INTERPOLATION_TOL_RAD = 1e-14
# The whole matrix against erfa.c2t06a (no grid): the same bound as an angle.
MATRIX_TOL_RAD = 1e-13
# Velocity through the Earth rotation against a numerical derivative of the Earth-fixed
# position: the omega x r term leaves out the rates of precession-nutation (and of GMST82 -
# ERA for TEME), about 1e-11 rad/s, 0.07 mm/s at 7000 km (measured 6.6e-8 km/s).
EARTH_RATE_VELOCITY_TOL_KM_S = 1e-7


def vallado_eop():
    return (
        VALLADO_DUT1_S - VALLADO_TAI_MINUS_UTC_S,
        VALLADO_XP_ARCSEC * ARCSEC_TO_RAD,
        VALLADO_YP_ARCSEC * ARCSEC_TO_RAD,
    )


def rotation_angle_rad(a, b):
    """Angle of the rotation a b^T, stack-wise."""
    relative = np.einsum("...ij,...kj->...ik", a, b)
    trace = np.trace(relative, axis1=-2, axis2=-1)
    cosine = np.clip((trace - 1.0) / 2.0, -1.0, 1.0)
    # arccos is blunt near 0; use the antisymmetric part instead.
    skew = np.stack(
        [
            relative[..., 2, 1] - relative[..., 1, 2],
            relative[..., 0, 2] - relative[..., 2, 0],
            relative[..., 1, 0] - relative[..., 0, 1],
        ],
        axis=-1,
    )
    return np.arctan2(np.linalg.norm(skew, axis=-1) / 2.0, cosine)


def test_vallado_2006_teme_to_itrf():
    t = Time.from_utc(VALLADO_EPOCH_UTC)
    r, v = frames.teme_to_itrs(t, VALLADO_R_TEME_KM, VALLADO_V_TEME_KM_S, eop=vallado_eop())
    assert r.shape == (3,) and v.shape == (3,)
    assert np.abs(r - VALLADO_R_ITRF_KM).max() < VALLADO_POSITION_TOL_KM
    assert np.abs(v - VALLADO_V_ITRF_KM_S).max() < VALLADO_VELOCITY_TOL_KM_S


def test_vallado_2006_teme_to_gcrs():
    t = Time.from_utc(VALLADO_EPOCH_UTC)
    r, v = frames.teme_to_gcrs(t, VALLADO_R_TEME_KM, VALLADO_V_TEME_KM_S, eop=vallado_eop())
    assert np.abs(r - VALLADO_R_GCRF_KM).max() < VALLADO_POSITION_TOL_KM
    assert np.abs(v - VALLADO_V_GCRF_KM_S).max() < VALLADO_VELOCITY_TOL_KM_S


def test_vallado_2006_itrf_to_gcrs():
    t = Time.from_utc(VALLADO_EPOCH_UTC)
    r, v = frames.itrs_to_gcrs(t, VALLADO_R_ITRF_KM, VALLADO_V_ITRF_KM_S, eop=vallado_eop())
    assert np.abs(r - VALLADO_R_GCRF_KM).max() < VALLADO_POSITION_TOL_KM
    assert np.abs(v - VALLADO_V_GCRF_KM_S).max() < VALLADO_VELOCITY_TOL_KM_S


def test_teme_to_gcrs_does_not_depend_on_polar_motion():
    # W cancels in C2T^T W R3(GMST): only UT1 (through GMST82 - ERA) and TT matter.
    t = Time.from_utc(VALLADO_EPOCH_UTC)
    ut1_tai, _, _ = vallado_eop()
    with_pm = frames.teme_to_gcrs(t, VALLADO_R_TEME_KM, VALLADO_V_TEME_KM_S, vallado_eop())
    without = frames.teme_to_gcrs(t, VALLADO_R_TEME_KM, VALLADO_V_TEME_KM_S, (ut1_tai, 0, 0))
    assert np.abs(with_pm[0] - without[0]).max() < ROUND_TRIP_TOL_KM
    assert np.abs(with_pm[1] - without[1]).max() < ROUND_TRIP_TOL_KM_S


def test_bundled_earth_orientation_is_close_to_the_published_values():
    # The bundled IERS table (today's reanalysis) for 2004-04-06 against the values Vallado
    # used in 2006: measured 0.47 ms in UT1 and 1.2 mas in yp, which move this position by
    # about 0.3 m, inside the 1 m acceptance.
    t = Time.from_utc(VALLADO_EPOCH_UTC)
    ut1_tai, xp, yp = t.earth_orientation()
    published = vallado_eop()
    assert abs(ut1_tai - published[0]) < 1e-3
    assert abs(xp - published[1]) < 2e-3 * ARCSEC_TO_RAD
    assert abs(yp - published[2]) < 2e-3 * ARCSEC_TO_RAD
    r, _ = frames.teme_to_itrs(t, VALLADO_R_TEME_KM, VALLADO_V_TEME_KM_S)
    assert np.abs(r - VALLADO_R_ITRF_KM).max() < VALLADO_POSITION_TOL_KM


def test_cip_grid_matches_direct_erfa():
    # Times that fall between grid nodes at every phase, over two days.
    start = Time.from_utc("2020-01-01T00:00:00Z")
    t = Time.grid(start, start + 2 * 86400.0, 7.3)
    x, y, s = frames.cip_xys(t)
    tt1, tt2 = t.tt_jd()
    x_ref, y_ref, s_ref = erfa.xys06a(tt1, tt2)
    assert np.abs(x - x_ref).max() < CIP_INTERPOLATION_TOL_RAD
    assert np.abs(y - y_ref).max() < CIP_INTERPOLATION_TOL_RAD
    assert np.abs(s - s_ref).max() < CIP_INTERPOLATION_TOL_RAD


def test_sparse_times_years_apart_use_only_the_nodes_they_need():
    t = Time.from_utc(["1995-03-01T00:00:13Z", "2015-07-01T12:34:56.7Z", "2024-01-01T00:00:00Z"])
    x, _, _ = frames.cip_xys(t)
    x_ref, _, _ = erfa.xys06a(*t.tt_jd())
    assert np.abs(x - x_ref).max() < CIP_INTERPOLATION_TOL_RAD


def test_matrix_matches_erfa_c2t06a():
    start = Time.from_utc("2023-09-04T14:48:23Z")
    t = Time.grid(start, start + 6000.0, 37.0)
    eop = t.earth_orientation()
    m = frames.gcrs_to_itrs_matrix(t)
    tt1, tt2 = t.tt_jd()
    tai1, tai2 = t.tai_jd()
    reference = erfa.c2t06a(tt1, tt2, tai1, tai2 + eop[0] / 86400.0, eop[1], eop[2])
    assert m.shape == (len(t), 3, 3)
    assert rotation_angle_rad(m, reference).max() < MATRIX_TOL_RAD


def test_matrix_and_vector_functions_agree():
    start = Time.from_utc("2023-09-04T14:48:23Z")
    t = Time.grid(start, start + 600.0, 60.0)
    rng = np.random.default_rng(1)
    r = rng.normal(size=(len(t), 3)) * 7000.0
    m = frames.gcrs_to_itrs_matrix(t)
    r_itrs, v_none = frames.gcrs_to_itrs(t, r)
    assert v_none is None
    assert np.abs(np.einsum("nij,nj->ni", m, r) - r_itrs).max() < ROUND_TRIP_TOL_KM


def test_round_trips():
    start = Time.from_utc("2022-09-19T15:36:38Z")
    t = Time.grid(start, start + 5400.0, 10.0)
    rng = np.random.default_rng(2)
    r = rng.normal(size=(len(t), 3)) * 7000.0
    v = rng.normal(size=(len(t), 3)) * 7.5
    r_itrs, v_itrs = frames.gcrs_to_itrs(t, r, v)
    r_back, v_back = frames.itrs_to_gcrs(t, r_itrs, v_itrs)
    assert np.abs(r_back - r).max() < ROUND_TRIP_TOL_KM
    assert np.abs(v_back - v).max() < ROUND_TRIP_TOL_KM_S


def test_earth_fixed_velocity_is_the_rate_of_the_earth_fixed_position():
    # An inertial straight line seen from ITRS: v_itrs from the omega x r term against a
    # central difference of r_itrs (error of the difference itself ~ omega^3 r h^2 / 6, 1e-9
    # km/s).
    t0 = Time.from_utc("2023-09-04T15:00:00Z")
    r0 = np.array([6000.0, -2500.0, 2000.0])
    v0 = np.array([2.0, 6.0, -3.5])
    step_s = 1.0
    t = Time(t0.tai_ns + np.array([-1, 0, 1]) * 1_000_000_000)
    r = r0 + np.outer([-step_s, 0.0, step_s], v0)
    r_itrs, v_itrs = frames.gcrs_to_itrs(t, r, np.tile(v0, (3, 1)))
    numeric = (r_itrs[2] - r_itrs[0]) / (2 * step_s)
    assert np.abs(v_itrs[1] - numeric).max() < EARTH_RATE_VELOCITY_TOL_KM_S


def test_teme_velocity_is_the_rate_of_the_itrs_position():
    # The same check for the TEME -> ITRS velocity (omega x r in PEF), with an SGP4-like
    # straight TEME motion over +-1 s.
    t0 = Time.from_utc(VALLADO_EPOCH_UTC)
    t = Time(t0.tai_ns + np.array([-1, 0, 1]) * 1_000_000_000)
    r = VALLADO_R_TEME_KM + np.outer([-1.0, 0.0, 1.0], VALLADO_V_TEME_KM_S)
    v = np.tile(VALLADO_V_TEME_KM_S, (3, 1))
    r_itrs, v_itrs = frames.teme_to_itrs(t, r, v, eop=vallado_eop())
    numeric = (r_itrs[2] - r_itrs[0]) / 2.0
    assert np.abs(v_itrs[1] - numeric).max() < EARTH_RATE_VELOCITY_TOL_KM_S


def test_shapes_and_broadcasting():
    t = Time.from_utc(VALLADO_EPOCH_UTC)
    assert frames.gcrs_to_itrs_matrix(t).shape == (3, 3)
    times = Time.from_utc([VALLADO_EPOCH_UTC, "2004-04-06T08:00:00Z"])
    assert frames.gcrs_to_itrs_matrix(times).shape == (2, 3, 3)
    # One time, several vectors.
    r2 = np.tile(VALLADO_R_TEME_KM, (2, 1))
    r, _ = frames.teme_to_gcrs(t, r2, r2 * 0.001)
    assert r.shape == (2, 3) and np.array_equal(r[0], r[1])
    # Several times, one vector.
    r, _ = frames.itrs_to_gcrs(times, VALLADO_R_ITRF_KM)
    assert r.shape == (2, 3)


def test_bad_inputs_raise():
    t = Time.from_utc([VALLADO_EPOCH_UTC, "2004-04-06T08:00:00Z"])
    with pytest.raises(AttreconError, match="shape"):
        frames.itrs_to_gcrs(t, np.zeros((2, 4)))
    with pytest.raises(AttreconError, match="3 rows but there are 2 times"):
        frames.itrs_to_gcrs(t, np.zeros((3, 3)))
    with pytest.raises(AttreconError, match="UT1-UTC"):
        frames.gcrs_to_itrs_matrix(t, eop=(-0.44, 0.0, 0.0))
    with pytest.raises(AttreconError, match="eop"):
        frames.gcrs_to_itrs_matrix(t, eop=(-32.44, 0.0))
    with pytest.raises(AttreconError, match="Time"):
        frames.gcrs_to_itrs_matrix("2004-04-06T07:51:28Z")


def test_eme2000_frame_bias():
    b = frames.eme2000_to_gcrs_matrix()
    assert np.abs(b @ b.T - np.eye(3)).max() < 1e-15
    angle_mas = rotation_angle_rad(b, np.eye(3)) / ARCSEC_TO_RAD * 1e3
    assert 22.0 < angle_mas < 24.0  # the IAU 2006 frame bias is about 23 mas
