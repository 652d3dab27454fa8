"""Orbit sources: TLE reading and checking, SGP4 (Vallado's verification set), element-set
selection along a real TLE history, and the CCSDS OEM reader and interpolator."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from attrecon import frames
from attrecon.errors import AttreconError, OrbitError, TleError
from attrecon.orbit import (
    OemOrbit,
    TleOrbit,
    load_orbit,
    parse_oem,
    parse_tles,
    read_oem_file,
    read_tle_file,
    sgp4_minutes,
    tle_checksum,
)
from attrecon.times import Time

AUTHORITIES = Path(__file__).parent / "authorities"
SGP4_VER_TLE = AUTHORITIES / "sgp4" / "SGP4-VER.TLE"
TCPPVER_OUT = AUTHORITIES / "sgp4" / "tcppver.out"
SPOT5_TLE = AUTHORITIES / "tle-history" / "spot-5_orekit.tle"
SUCHAI3_TLE = AUTHORITIES / "tle-history" / "sat000052191.txt"
OEM_EXAMPLE_1 = AUTHORITIES / "ccsds" / "oem" / "OEMExample1.txt"
OEM_EXAMPLE_3 = AUTHORITIES / "ccsds" / "oem" / "OEMExample3.txt"

# The acceptance bound for tcppver.out: 1 mm and 1 mm/s. tcppver.out prints 8 decimals of km
# and 9 of km/s; the worst difference measured is 1.6e-7 km, at 1.8 million minutes from epoch
# (20413), where the float time since epoch itself rounds at that level.
SGP4_POSITION_TOL_KM = 1e-6
SGP4_VELOCITY_TOL_KM_S = 1e-6
# python-sgp4's own suite (sgp4/tests.py) expects these codes, in file order.
EXPECTED_SGP4_ERRORS = [1, 1, 6, 6, 4, 3, 6]

# Set-to-set consistency at a switch: the new set's state against the old set's prediction at
# the new epoch. TLE fits differ by the prediction error of a day-old LEO set (about 1-3 km);
# measured worst for SPOT-5 outside manoeuvres 5.3 km. Between sets whose mean semi-major
# axes differ by more than MANOEUVRE_DA_KM an orbit manoeuvre happened and no bound applies.
SWITCH_JUMP_BOUND_KM = 10.0
MANOEUVRE_DA_KM = 1.0
SPOT5_MANOEUVRE_SWITCHES = 6  # four switches on 2002-05-07, two on 2002-05-15

# A degree-7 Hermite (4 nodes) on 60 s LEO two-body data: measured 1.3e-10 km and 2.6e-12
# km/s; the data are written with 1e-9 km and 1e-12 km/s digits. 1 mm and 1 um/s leave room.
OEM_HERMITE_TOL_KM = 1e-6
OEM_HERMITE_TOL_KM_S = 1e-9
# Interpolated in ITRF (a rotating frame) then rotated. The Earth-fixed velocities written by
# frames.gcrs_to_itrs leave out the precession-nutation rate (about 7e-8 km/s, see
# test_frames.py), so they are not quite the derivative of the positions; measured 2.7e-8 km/s
# and below 1e-9 km.
OEM_ITRF_TOL_KM = 1e-6
OEM_ITRF_TOL_KM_S = 1e-7

GM_KM3_S2 = 398600.4418


# --------------------------------------------------------------------------------------------
# SGP4 verification (Vallado et al. 2006)


def read_tcppver():
    """{satellite number: list of (tsince, x, y, z, vx, vy, vz)} in file order."""
    blocks = []
    for line in TCPPVER_OUT.read_text().splitlines():
        if line.rstrip().endswith("xx"):
            blocks.append((int(line.split()[0]), []))
        elif line.strip():
            blocks[-1][1].append([float(x) for x in line.split()[:7]])
    return blocks


def driver_times(start, stop, step):
    """The times Vallado's test driver evaluates: 0, then start..stop by step (accumulated as it
    does), then stop itself if the steps missed it."""
    times = [0.0]
    t = start
    while t <= stop:
        if not (t == start == 0.0):
            times.append(t)
        t += step
    if t - stop < step - 1e-6:
        times.append(stop)
    return times


def test_sgp4_reproduces_every_tcppver_vector_and_the_error_cases():
    sets = read_tle_file(SGP4_VER_TLE, verification_extras=True, verify_checksum=False)
    blocks = read_tcppver()
    assert [s.satnum for s in sets] == [number for number, _ in blocks]
    errors = []
    worst_r = worst_v = 0.0
    previous_last = None
    for element_set, (number, printed) in zip(sets, blocks, strict=True):
        printed = np.array(printed)
        times = driver_times(*element_set.verification_span_min)
        # tcppver.out was generated in the improved mode; see tests/authorities/sgp4/SOURCE.md.
        r, v, status = sgp4_minutes(element_set, times, opsmode="i")
        if status[0] != 0:
            # Fails at once (33334): the driver printed the previous vector again.
            assert len(printed) == 1
            assert np.array_equal(printed[0, 1:], previous_last[1:])
            errors.append(int(status[0]))
            previous_last = printed[-1]
            continue
        count = len(printed)
        # The driver's times, as printed with 8 decimals.
        assert np.abs(printed[:, 0] - np.array(times[:count])).max() < 1e-8, number
        assert (status[:count] == 0).all(), number
        worst_r = max(worst_r, np.abs(r[:count] - printed[:, 1:4]).max())
        worst_v = max(worst_v, np.abs(v[:count] - printed[:, 4:7]).max())
        if count < len(times):
            # The run stopped: the first time after the last printed vector fails.
            assert status[count] != 0, number
            errors.append(int(status[count]))
        previous_last = printed[-1]
    assert worst_r < SGP4_POSITION_TOL_KM
    assert worst_v < SGP4_VELOCITY_TOL_KM_S
    assert errors == EXPECTED_SGP4_ERRORS


def test_afspc_mode_is_the_default_and_differs_only_in_deep_space_cases():
    sets = {
        s.satnum: s
        for s in read_tle_file(SGP4_VER_TLE, verification_extras=True, verify_checksum=False)
    }
    minutes = np.arange(0.0, 721.0, 20.0)
    # 23599 (Lyddane choice at > 280 min) is where the two modes part, by about 1 km.
    r_a, _, _ = sgp4_minutes(sets[23599], minutes)
    r_i, _, _ = sgp4_minutes(sets[23599], minutes, opsmode="i")
    assert 0.1 < np.abs(r_a - r_i).max() < 2.0
    # A near-Earth case is identical in both.
    r_a, _, _ = sgp4_minutes(sets[6251], minutes)
    r_i, _, _ = sgp4_minutes(sets[6251], minutes, opsmode="i")
    assert np.array_equal(r_a, r_i)
    assert TleOrbit([sets[6251]]).opsmode == "a"


def test_epoch_of_an_element_set():
    (element_set,) = parse_tles(TEME_EXAMPLE)
    # Day 179.78495062 of 2000: 0.78495062 d = 18:50:19.733568.
    assert element_set.epoch.utc_iso() == "2000-06-27T18:50:19.733568Z"
    assert element_set.name == "TEME EXAMPLE"
    assert element_set.satnum == 5
    assert element_set.eccentricity == 0.1859667
    assert element_set.bstar_per_earth_radius == pytest.approx(0.28098e-4, rel=1e-15)


TEME_EXAMPLE = """\
0 TEME EXAMPLE
1 00005U 58002B   00179.78495062  .00000023  00000-0  28098-4 0  4753
2 00005  34.2682 348.7242 1859667 331.7664  19.3264 10.82419157413667
"""


def test_tle_orbit_state_at_a_time_matches_the_verification_vector():
    # Three days after epoch tcppver.out gives (-9060.47373569, 4658.70952502, 813.68673153).
    orbit = TleOrbit.from_text(TEME_EXAMPLE, opsmode="i")
    t = orbit.element_sets[0].epoch + 3 * 86400.0
    r, v = orbit.state_teme(t)
    assert r.shape == (3,)
    assert np.abs(r - [-9060.47373569, 4658.70952502, 813.68673153]).max() < 1e-6
    assert np.abs(v - [-2.232832783, -4.110453490, -3.157345433]).max() < 1e-8
    r_gcrs, v_gcrs = orbit.state_gcrs(t)
    r_ref, v_ref = frames.teme_to_gcrs(t, r, v)
    assert np.array_equal(r_gcrs, r_ref) and np.array_equal(v_gcrs, v_ref)
    assert orbit.span is None


def test_sgp4_failure_raises_with_time_satellite_and_meaning():
    sets = read_tle_file(SGP4_VER_TLE, verification_extras=True, verify_checksum=False)
    decaying = next(s for s in sets if s.satnum == 28872)  # decays in under an hour
    orbit = TleOrbit([decaying])
    times = decaying.epoch + np.array([0.0, 50.0, 55.0, 60.0]) * 60.0
    with pytest.raises(OrbitError) as caught:
        orbit.state_teme(times)
    message = str(caught.value)
    assert "28872" in message
    assert times[2].utc_iso() in message
    assert "error 6" in message and "decayed" in message
    assert "1 more of the 4 times" in message
    r, _, status = orbit.state_teme_status(times)
    assert status.tolist() == [0, 0, 6, 6]
    assert np.isnan(r[2:]).all() and np.isfinite(r[:2]).all()


# --------------------------------------------------------------------------------------------
# TLE checks


GOOD_LINE1 = "1 27421U 02021A   02124.48976499 -.00021470  00000-0 -89879-2 0    20"
GOOD_LINE2 = "2 27421  98.7490 199.5121 0001333 133.9522 226.1918 14.26113993    62"


def with_checksum(line):
    return line[:68] + str(tle_checksum(line))


def assert_layout_message(error, bad_line, which):
    message = str(error)
    assert "123456789012345678901234567890123456789012345678901234567890123456789" in message
    assert bad_line in message
    lines = message.splitlines()
    # The ruler and the expected layout come before the offending line.
    template_row = next(i for i, x in enumerate(lines) if x.startswith(f"{which} NNNNN"))
    assert template_row < lines.index(bad_line)
    assert "sample.tle, line" in message


def test_a_good_pair_parses_and_trailing_whitespace_is_tolerated():
    sets = parse_tles(f"SPOT 5\n{GOOD_LINE1}   \n{GOOD_LINE2}\t\n", "sample.tle")
    assert len(sets) == 1 and sets[0].name == "SPOT 5" and sets[0].satnum == 27421


def test_wrong_checksum():
    bad = GOOD_LINE1[:68] + "3"
    with pytest.raises(TleError) as caught:
        parse_tles(f"{bad}\n{GOOD_LINE2}\n", "sample.tle")
    assert "checksum is 0, the line's last digit says 3" in str(caught.value)
    assert "sample.tle, line 1" in str(caught.value)
    assert_layout_message(caught.value, bad, 1)


def test_truncated_line():
    bad = GOOD_LINE2[:60]
    with pytest.raises(TleError) as caught:
        parse_tles(f"# header\n{GOOD_LINE1}\n{bad}\n", "sample.tle")
    assert "60 characters long" in str(caught.value)
    assert "sample.tle, line 3" in str(caught.value)
    assert_layout_message(caught.value, bad, 2)


def test_mismatched_satellite_numbers():
    bad = with_checksum(GOOD_LINE2.replace("27421", "27422"))
    with pytest.raises(TleError) as caught:
        parse_tles(f"{GOOD_LINE1}\n{bad}\n", "sample.tle")
    assert "satellite 27422" in str(caught.value) and "satellite 27421" in str(caught.value)
    assert_layout_message(caught.value, bad, 2)


def test_letter_in_a_numeric_field():
    bad = with_checksum(GOOD_LINE2[:9] + "8O" + GOOD_LINE2[11:])  # letter O for zero
    with pytest.raises(TleError) as caught:
        parse_tles(f"{GOOD_LINE1}\n{bad}\n", "sample.tle")
    assert "inclination [deg] in columns 9-16 reads ' 8O.7490'" in str(caught.value)
    assert_layout_message(caught.value, bad, 2)


def test_other_layout_errors():
    extras = GOOD_LINE2 + "  0.0  1440.0  360.0"
    with pytest.raises(TleError, match="ends at column 69"):
        parse_tles(f"{GOOD_LINE1}\n{extras}\n", "sample.tle")
    with pytest.raises(TleError, match="line 2 is missing"):
        parse_tles(f"{GOOD_LINE1}\n\n", "sample.tle")
    with pytest.raises(TleError, match="no line 1 before it"):
        parse_tles(f"{GOOD_LINE2}\n", "sample.tle")
    with pytest.raises(TleError, match="line 2 of the element set whose line 1 is line 1"):
        parse_tles(f"{GOOD_LINE1}\n{GOOD_LINE1}\n", "sample.tle")
    with pytest.raises(TleError, match="not followed by the two lines"):
        parse_tles(f"{GOOD_LINE1}\n{GOOD_LINE2}\nSPOT 5\n", "sample.tle")
    shifted = with_checksum(GOOD_LINE1[:8] + "X" + GOOD_LINE1[9:])
    with pytest.raises(TleError, match="column 9 holds 'X' where the layout has a blank"):
        parse_tles(f"{shifted}\n{GOOD_LINE2}\n", "sample.tle")
    wide = with_checksum(GOOD_LINE2[:8] + "198.7490" + GOOD_LINE2[16:])
    with pytest.raises(TleError, match=r"inclination is 198\.749 deg"):
        parse_tles(f"{GOOD_LINE1}\n{wide}\n", "sample.tle")
    with pytest.raises(TleError, match="holds no element sets"):
        TleOrbit.from_text("# nothing here\n", source="sample.tle")


def test_orbit_of_several_satellites_needs_a_choice():
    text = SGP4_VER_TLE.read_text()
    sets = parse_tles(text, verification_extras=True, verify_checksum=False)
    with pytest.raises(OrbitError, match="one satellite"):
        TleOrbit(sets)
    # 20413 appears twice with the same epoch: the set read last serves.
    twice = [s for s in sets if s.satnum == 20413]
    assert len(twice) == 2
    (kept,) = TleOrbit(twice).element_sets
    assert kept.line_number == max(s.line_number for s in twice)


def test_real_history_parses_and_propagates_at_each_epoch():
    sets = read_tle_file(SUCHAI3_TLE)
    assert len(sets) == 1292 and {s.satnum for s in sets} == {52191}
    orbit = TleOrbit(sets)
    r, _, status = orbit.state_teme_status(orbit.epochs)
    assert (status == 0).all()
    radius = np.linalg.norm(r, axis=1)
    assert radius.min() > 6700.0 and radius.max() < 7000.0  # a 500 km class orbit


# --------------------------------------------------------------------------------------------
# Element-set selection (SPOT-5 history)


def test_set_selection_rule_along_an_arc():
    orbit = TleOrbit.from_file(SPOT5_TLE)
    sets = orbit.element_sets
    epochs = orbit.epochs
    assert len(sets) == 250
    # At an epoch the new set serves; 1 us before it the previous one; before the first set
    # the first; after the last the last.
    t = Time(
        np.concatenate(
            [
                epochs.tai_ns[[10, 100]],
                epochs.tai_ns[[10, 100]] - 1000,
                [epochs.tai_ns[0] - 86_400_000_000_000, epochs.tai_ns[-1] + 86_400_000_000_000],
            ]
        )
    )
    assert orbit.set_index(t).tolist() == [10, 100, 9, 99, 0, 249]
    # Along a 2-day arc every time uses the latest set at or before it.
    arc = Time.grid(epochs[120], epochs[120] + 2 * 86400.0, 300.0)
    index = orbit.set_index(arc)
    for k, i in enumerate(index):
        assert epochs.tai_ns[i] <= arc.tai_ns[k]
        assert i == len(sets) - 1 or epochs.tai_ns[i + 1] > arc.tai_ns[k]
    # And the states are those of the serving set alone.
    r, _ = orbit.state_teme(arc)
    for i in np.unique(index):
        rows = index == i
        alone, _ = TleOrbit([sets[i]]).state_teme(arc[rows])
        assert np.array_equal(r[rows], alone)


def test_consecutive_sets_agree_at_their_switch_time():
    orbit = TleOrbit.from_file(SPOT5_TLE)
    sets = orbit.element_sets
    jumps, manoeuvres = [], 0
    for old, new in itertools.pairwise(sets):
        a_old = mean_semi_major_axis_km(old.mean_motion_rev_day)
        a_new = mean_semi_major_axis_km(new.mean_motion_rev_day)
        if abs(a_new - a_old) > MANOEUVRE_DA_KM:
            manoeuvres += 1
            continue
        r_old, _ = TleOrbit([old]).state_teme(new.epoch)
        r_new, _ = orbit.state_teme(new.epoch)
        jumps.append(np.linalg.norm(r_new - r_old))
    assert manoeuvres == SPOT5_MANOEUVRE_SWITCHES
    assert max(jumps) < SWITCH_JUMP_BOUND_KM
    assert np.median(jumps) < 1.0


def mean_semi_major_axis_km(mean_motion_rev_day):
    n_rad_s = mean_motion_rev_day * 2.0 * np.pi / 86400.0
    return (398600.8 / n_rad_s**2) ** (1.0 / 3.0)  # WGS-72 GM, as the element sets


# --------------------------------------------------------------------------------------------
# CCSDS OEM


def test_oem_examples_parse():
    first = read_oem_file(OEM_EXAMPLE_1)
    assert first.version == "3.0"
    assert first.header["ORIGINATOR"] == "NASA/JPL"
    assert [s.ref_frame for s in first.segments] == ["J2000", "J2000", "EME2000"]
    assert [len(s.epochs) for s in first.segments] == [4, 4, 5]
    assert first.segments[0].comments[0].startswith("This file was produced by M.R. Somebody")
    assert first.segments[2].comments == (
        "comment",
        "This block begins after trajectory correction maneuver TCM-3.",
    )
    assert np.array_equal(first.segments[1].r_km[1], [-2445.234, -878.141, 1873.073])
    assert first.segments[1].epochs[0].utc_iso(3) == "1996-12-28T21:29:07.267Z"
    assert first.segments[0].metadata["INTERPOLATION_DEGREE"] == "7"

    third = read_oem_file(OEM_EXAMPLE_3)
    assert third.header["MESSAGE_ID"] == "OEM 201113719185"
    assert len(third.segments) == 3
    assert np.array_equal(third.segments[1].a_km_s2[0], [0.0, 0.0, 0.0])
    assert np.isnan(third.segments[1].a_km_s2[1]).all()
    assert third.segments[0].a_km_s2 is None

    # Example 1 repeats its last data line in segment 3: dropped, not an error.
    orbit = OemOrbit(first, require_earth_center=False)
    assert len(orbit.segment_spans) == 3


def test_oem_returns_the_data_at_a_data_epoch():
    message = read_oem_file(OEM_EXAMPLE_3)
    orbit = OemOrbit(message, require_earth_center=False)
    segment = message.segments[0]
    t = segment.epochs[1:]  # the first epoch is before USEABLE_START_TIME
    r, v = orbit.state_native(t)
    assert np.array_equal(r, segment.r_km[1:]) and np.array_equal(v, segment.v_km_s[1:])
    # EME2000 to GCRS is the frame bias.
    r_gcrs, _ = orbit.state_gcrs(t)
    bias = frames.eme2000_to_gcrs_matrix()
    assert np.allclose(r_gcrs, segment.r_km[1:] @ bias.T, rtol=0, atol=1e-12)
    assert 1e-5 < np.abs(r_gcrs - r).max() < 1e-3  # 23 mas at 3400 km is 0.4 m


def test_oem_outside_every_segment_raises():
    orbit = OemOrbit.from_file(OEM_EXAMPLE_3, require_earth_center=False)
    start, stop = orbit.span
    assert start.utc_iso(3) == "1996-12-18T12:00:01.331Z"
    assert stop.utc_iso(3) == "1996-12-28T22:00:02.267Z"
    for text in ("1996-12-18T12:00:00.331Z", "1996-12-20T00:00:00Z", "1996-12-29T00:00:00Z"):
        with pytest.raises(OrbitError, match="outside every usable span"):
            orbit.state_gcrs(Time.from_utc(text))
    with pytest.raises(OrbitError, match="centred on EARTH"):
        OemOrbit.from_file(OEM_EXAMPLE_3)


def kepler_states(t_s):
    """Two-body LEO states (GCRS) at ``t_s`` seconds: a = 7000 km, e = 0.01, i = 98 deg."""
    a, e, inc, raan, argp, m0 = 7000.0, 0.01, np.radians(98.0), 0.5, 0.7, 0.3
    n = np.sqrt(GM_KM3_S2 / a**3)
    mean = m0 + n * np.asarray(t_s, dtype=float)
    ecc = mean.copy()
    for _ in range(30):
        ecc -= (ecc - e * np.sin(ecc) - mean) / (1.0 - e * np.cos(ecc))
    radius = a * (1.0 - e * np.cos(ecc))
    p = np.stack([a * (np.cos(ecc) - e), a * np.sqrt(1 - e * e) * np.sin(ecc), 0 * ecc], 1)
    q = np.stack(
        [
            -np.sqrt(GM_KM3_S2 * a) / radius * np.sin(ecc),
            np.sqrt(GM_KM3_S2 * a * (1 - e * e)) / radius * np.cos(ecc),
            0 * ecc,
        ],
        1,
    )

    def rz(x):
        return np.array([[np.cos(x), -np.sin(x), 0], [np.sin(x), np.cos(x), 0], [0, 0, 1]])

    def rx(x):
        return np.array([[1, 0, 0], [0, np.cos(x), -np.sin(x)], [0, np.sin(x), np.cos(x)]])

    rotation = rz(raan) @ rx(inc) @ rz(argp)
    return p @ rotation.T, q @ rotation.T


def oem_text(times, r, v, frame="GCRF", time_system="UTC", degree=7, epochs=None):
    epochs = times.utc_iso(6) if epochs is None else epochs
    lines = [
        "CCSDS_OEM_VERS = 2.0",
        "CREATION_DATE = 2024-01-01T00:00:00",
        "ORIGINATOR = attrecon tests",
        "",
        "META_START",
        "OBJECT_NAME = TWO-BODY",
        "OBJECT_ID = 2024-000A",
        "CENTER_NAME = EARTH",
        f"REF_FRAME = {frame}",
        f"TIME_SYSTEM = {time_system}",
        f"START_TIME = {str(epochs[0]).rstrip('Z')}",
        f"STOP_TIME = {str(epochs[-1]).rstrip('Z')}",
        "INTERPOLATION = HERMITE",
        f"INTERPOLATION_DEGREE = {degree}",
        "META_STOP",
        "COMMENT written by the test from a two-body orbit",
    ]
    for epoch, rr, vv in zip(epochs, r, v, strict=True):
        lines.append(
            f"{str(epoch).rstrip('Z')} {rr[0]:.9f} {rr[1]:.9f} {rr[2]:.9f} "
            f"{vv[0]:.12f} {vv[1]:.12f} {vv[2]:.12f}"
        )
    return "\n".join(lines) + "\n"


ARC_START = Time.from_utc("2023-09-04T14:00:00Z")


def two_body_arc(step_s=60.0, span_s=7200.0):
    t = Time.grid(ARC_START, ARC_START + span_s, step_s)
    r, v = kepler_states(t.seconds_since(ARC_START))
    return t, r, v


def test_oem_hermite_between_epochs_agrees_with_two_body():
    t, r, v = two_body_arc()
    orbit = OemOrbit(parse_oem(oem_text(t, r, v), "two-body.oem"))
    between = t[:-1] + 21.7
    r_ref, v_ref = kepler_states(between.seconds_since(ARC_START))
    r_got, v_got = orbit.state_gcrs(between)
    assert np.abs(r_got - r_ref).max() < OEM_HERMITE_TOL_KM
    assert np.abs(v_got - v_ref).max() < OEM_HERMITE_TOL_KM_S
    # The velocity is the derivative of the position returned.
    h = 0.01
    r_plus, _ = orbit.state_gcrs(between[5] + h)
    r_minus, _ = orbit.state_gcrs(between[5] - h)
    assert np.abs((r_plus - r_minus) / (2 * h) - v_got[5]).max() < 1e-8


def test_oem_hermite_agrees_with_the_unused_next_point():
    # Drop every other data line, then predict the dropped ones (120 s spacing): a degree-7
    # Hermite at 120 s measured 3e-8 km on two-body data.
    t, r, v = two_body_arc()
    kept = slice(0, None, 2)
    orbit = OemOrbit(parse_oem(oem_text(t[kept], r[kept], v[kept]), "half.oem"))
    dropped = slice(1, -1, 2)
    r_got, v_got = orbit.state_gcrs(t[dropped])
    assert np.abs(r_got - r[dropped]).max() < 1e-6
    assert np.abs(v_got - v[dropped]).max() < 1e-9


def test_oem_frames_and_time_systems():
    t, r, v = two_body_arc(span_s=1800.0)
    between = t[:-1] + 30.0
    r_ref, v_ref = kepler_states(between.seconds_since(ARC_START))
    # EME2000: the same numbers read as EME2000 are the GCRS ones rotated by the bias.
    eme = OemOrbit(parse_oem(oem_text(t, r, v, frame="EME2000"), "eme.oem"))
    bias = frames.eme2000_to_gcrs_matrix()
    r_got, v_got = eme.state_gcrs(between)
    assert np.abs(r_got - r_ref @ bias.T).max() < OEM_HERMITE_TOL_KM
    # ITRF: write the Earth-fixed states, read back GCRS.
    r_itrs, v_itrs = frames.gcrs_to_itrs(t, r, v)
    itrf = OemOrbit(parse_oem(oem_text(t, r_itrs, v_itrs, frame="ITRF2014"), "itrf.oem"))
    r_got, v_got = itrf.state_gcrs(between)
    assert np.abs(r_got - r_ref).max() < OEM_ITRF_TOL_KM
    assert np.abs(v_got - v_ref).max() < OEM_ITRF_TOL_KM_S
    # TAI, TT and GPS epochs of the same instants give the same orbit (TAI-UTC = 37 s).
    utc = OemOrbit(parse_oem(oem_text(t, r, v), "utc.oem")).state_gcrs(between)
    for system, offset_s in (("TAI", 37.0), ("TT", 69.184), ("GPS", 18.0)):
        shifted = (t + offset_s).utc_iso(6)  # labels on that scale, written as UTC would be
        text = oem_text(t, r, v, time_system=system, epochs=shifted)
        got = OemOrbit(parse_oem(text, f"{system}.oem")).state_gcrs(between)
        assert np.abs(got[0] - utc[0]).max() < 1e-9, system


def test_oem_errors():
    t, r, v = two_body_arc(span_s=600.0)
    good = oem_text(t, r, v)
    with pytest.raises(OrbitError, match="REF_FRAME is TOD"):
        OemOrbit(parse_oem(good.replace("REF_FRAME = GCRF", "REF_FRAME = TOD"), "x.oem"))
    with pytest.raises(OrbitError, match="TIME_SYSTEM is TDB"):
        parse_oem(good.replace("TIME_SYSTEM = UTC", "TIME_SYSTEM = TDB"), "x.oem")
    with pytest.raises(OrbitError, match=r"CCSDS_OEM_VERS is 4\.0"):
        parse_oem(good.replace("CCSDS_OEM_VERS = 2.0", "CCSDS_OEM_VERS = 4.0"), "x.oem")
    with pytest.raises(OrbitError, match="XML"):
        parse_oem('<?xml version="1.0"?><oem></oem>', "x.xml")
    broken = good.splitlines()
    broken[17] = broken[17].rsplit(" ", 1)[0]
    with pytest.raises(OrbitError, match=r"x.oem, line 18: a data line has 6 fields"):
        parse_oem("\n".join(broken), "x.oem")
    with pytest.raises(OrbitError, match="lacks REF_FRAME"):
        parse_oem(good.replace("REF_FRAME = GCRF\n", ""), "x.oem")


def test_load_orbit_chooses_by_content(tmp_path):
    tle = tmp_path / "orbit.txt"
    tle.write_text(TEME_EXAMPLE)
    assert isinstance(load_orbit(tle), TleOrbit)
    t, r, v = two_body_arc(span_s=600.0)
    oem = tmp_path / "orbit.txt2"
    oem.write_text(oem_text(t, r, v))
    loaded = load_orbit(oem)
    assert isinstance(loaded, OemOrbit)
    assert loaded.span[0] == t[0]
    other = tmp_path / "notes.txt"
    other.write_text("hello\nworld\n")
    with pytest.raises(AttreconError, match="neither a TLE file"):
        load_orbit(other)
