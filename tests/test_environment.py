"""The environment table: interpolation against direct evaluation, eclipses against an
independent ray-casting computation, and the environment command's behaviour."""

import numpy as np
import pytest

from attrecon import frames
from attrecon.environment import magfield
from attrecon.environment.earth import WGS84_A_KM, WGS84_B_KM
from attrecon.environment.sun import SUN_RADIUS_KM, apparent_direction, sun_geocentric_gcrs_km
from attrecon.environment.table import EnvironmentTable
from attrecon.errors import AttreconError
from attrecon.orbit import load_orbit
from attrecon.scenario import load_scenario
from attrecon.times import Time

# Interpolation on the 10 s grid must be far below every sensor's noise (sun 0.02 deg,
# magnetometer 50 nT, horizon timing 5 ms ~ 40 m along track):
# SGP4's velocity is not exactly the derivative of its position (6e-6 km/s apart on this
# orbit), so Hermite interpolation through both can only match it to about a centimetre.
POSITION_INTERPOLATION_KM = 1e-5
VELOCITY_INTERPOLATION_KM_S = 1e-6
FIELD_INTERPOLATION_NT = 0.1
SUN_INTERPOLATION_RAD = 1e-9  # 0.0002 arcsec
ROTATION_INTERPOLATION = 1e-12
# Eclipse contacts: the requirement is 1 s. Measured: 0.012 s, the size the oblate-Sun
# approximation predicts (docs/models/eclipse.md); the gate sits a little above it.
CONTACT_TIME_S = 0.05


@pytest.fixture(scope="module")
def alexis(tmp_path_factory):
    scenario = load_scenario("alexis")
    line1, line2 = scenario.orbit.tle_lines(scenario.epoch)
    path = tmp_path_factory.mktemp("orbit") / "alexis.tle"
    path.write_text(f"{line1}\n{line2}\n")
    orbit = load_orbit(path)
    period_s = 86400.0 / float(line2[52:63])
    table = EnvironmentTable.build(orbit, scenario.epoch, scenario.epoch + 1.2 * period_s)
    return scenario, orbit, table, period_s


def test_interpolation_matches_direct_evaluation(alexis):
    scenario, orbit, table, period_s = alexis
    rng = np.random.default_rng(7)
    t_s = np.sort(rng.uniform(0.0, period_s, 400))
    times = scenario.epoch + t_s
    sample = table.at(t_s)
    r, v = orbit.state_gcrs(times)
    assert np.abs(sample.r_gcrs_km - r).max() < POSITION_INTERPOLATION_KM
    assert np.abs(sample.v_gcrs_km_s - v).max() < VELOCITY_INTERPOLATION_KM_S
    m = frames.gcrs_to_itrs_matrix(times)
    assert np.abs(sample.gcrs_to_itrs - m).max() < ROTATION_INTERPOLATION
    b_itrs = magfield.field_itrs_nT(np.einsum("nij,nj->ni", m, r), times.decimal_year())
    b_gcrs = np.einsum("nji,nj->ni", m, b_itrs)
    assert np.abs(sample.b_gcrs_nT - b_gcrs).max() < FIELD_INTERPOLATION_NT
    sun_km, earth_v = sun_geocentric_gcrs_km(times)
    sun = apparent_direction(sun_km - r, earth_v + v)
    angle = np.arctan2(
        np.linalg.norm(np.cross(sample.sun_gcrs, sun), axis=1),
        np.sum(sample.sun_gcrs * sun, axis=1),
    )
    assert angle.max() < SUN_INTERPOLATION_RAD


def _limb_blocked_fraction(r_itrs, sun_itrs_from_sc, n_limb=720):
    """Independent eclipse test: cast rays from the spacecraft to points of the solar limb and
    count those that hit the WGS-84 ellipsoid (quadratic ray-ellipsoid intersection)."""
    distance = np.linalg.norm(sun_itrs_from_sc)
    axis = sun_itrs_from_sc / distance
    radius = np.arcsin(SUN_RADIUS_KM / distance)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phase = np.linspace(0.0, 2.0 * np.pi, n_limb, endpoint=False)
    rays = np.cos(radius) * axis + np.sin(radius) * (
        np.cos(phase)[:, None] * e1 + np.sin(phase)[:, None] * e2
    )
    d = np.array([1 / WGS84_A_KM**2, 1 / WGS84_A_KM**2, 1 / WGS84_B_KM**2])
    a = np.sum(rays * rays * d, axis=1)
    b = 2.0 * np.sum(rays * r_itrs * d, axis=1)
    c = np.sum(r_itrs * r_itrs * d) - 1.0
    disc = b * b - 4 * a * c
    hit = (disc >= 0) & ((-b - np.sqrt(np.maximum(disc, 0))) > 0)
    return hit.mean()


def _bisect(function, low, high, tolerance_s=1e-4):
    f_low = function(low)
    while high - low > tolerance_s:
        middle = 0.5 * (low + high)
        if function(middle) == f_low:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


def test_eclipse_contacts_agree_with_ray_casting(alexis):
    _, _, table, period_s = alexis
    t_s = np.arange(0.0, 1.2 * period_s, 1.0)
    lit = table.at(t_s).illuminated_fraction
    model_state = np.where(lit >= 1.0, 2, np.where(lit <= 0.0, 0, 1))
    changes = np.flatnonzero(np.diff(model_state))
    assert len(changes) >= 4, "the default scenario has an eclipse every orbit"

    def model(t):
        value = table.at([t]).illuminated_fraction[0]
        return 2 if value >= 1.0 else 0 if value <= 0.0 else 1

    def rays(t):
        s = table.at([t])
        m = s.gcrs_to_itrs[0]
        blocked = _limb_blocked_fraction(
            m @ s.r_gcrs_km[0], m @ (s.sun_gcrs[0] * s.sun_distance_km[0])
        )
        return 2 if blocked == 0.0 else 0 if blocked == 1.0 else 1

    for index in changes:
        low, high = t_s[index], t_s[index + 1]
        assert abs(_bisect(model, low, high) - _bisect(rays, low - 5, high + 5)) < CONTACT_TIME_S


def test_lit_fraction_is_monotone_across_penumbra(alexis):
    _, _, table, period_s = alexis
    t_s = np.arange(0.0, 1.2 * period_s, 0.05)
    lit = table.at(t_s).illuminated_fraction
    assert lit.min() == 0.0 and lit.max() == 1.0
    partial = (lit > 0) & (lit < 1)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], partial.astype(int), [0]))))
    for first, after in zip(edges[::2], edges[1::2], strict=True):
        run = lit[max(first - 1, 0) : after + 1]
        steps = np.diff(run)
        assert np.all(steps <= 1e-12) or np.all(steps >= -1e-12)


def test_queries_outside_the_span_raise(alexis):
    _, _, table, _ = alexis
    with pytest.raises(AttreconError, match="outside the environment table"):
        table.at([-1.0])


def test_build_rejects_reversed_span(alexis):
    scenario, orbit, _, _ = alexis
    with pytest.raises(AttreconError, match="after the start"):
        EnvironmentTable.build(orbit, scenario.epoch, scenario.epoch - 10.0)


def test_time_objects_are_accepted(alexis):
    scenario, _, table, _ = alexis
    assert isinstance(scenario.epoch, Time)
    assert table.at([0.0, 10.0]).r_gcrs_km.shape == (2, 3)


def _oem_orbit(tle_orbit, first: Time, last: Time, step_s: float = 60.0):
    """An OEM (GCRF, UTC) of ``tle_orbit`` sampled from ``first`` to ``last`` inclusive."""
    from attrecon.orbit import OemOrbit, parse_oem

    times = Time(np.append(Time.grid(first, last, step_s).tai_ns, last.tai_ns))
    times = Time(np.unique(times.tai_ns))
    r, v = tle_orbit.state_gcrs(times)
    stamps = [s.rstrip("Z") for s in times.utc_iso(6)]
    lines = [
        "CCSDS_OEM_VERS = 2.0",
        "CREATION_DATE = 2024-01-01T00:00:00",
        "ORIGINATOR = attrecon tests",
        "META_START",
        "OBJECT_NAME = ALEXIS",
        "OBJECT_ID = 1993-026A",
        "CENTER_NAME = EARTH",
        "REF_FRAME = GCRF",
        "TIME_SYSTEM = UTC",
        f"START_TIME = {stamps[0]}",
        f"STOP_TIME = {stamps[-1]}",
        "META_STOP",
        *(
            f"{s} {' '.join(f'{x:.9f}' for x in rr)} {' '.join(f'{x:.12f}' for x in vv)}"
            for s, rr, vv in zip(stamps, r, v, strict=True)
        ),
    ]
    return OemOrbit(parse_oem("\n".join(lines) + "\n", "alexis.oem"))


@pytest.mark.parametrize(("before_s", "after_s"), [(0.0, 0.0), (12.0, 5.0), (0.0, 45.0)])
def test_an_orbit_that_just_covers_the_span_is_tabulated_within_it(alexis, before_s, after_s):
    """The grid's margins beyond the span are cut to what the orbit covers; interpolation
    near the ends stays as good as anywhere (one-sided differences there, see the module)."""
    scenario, tle_orbit, _, _ = alexis
    span_s = 600.0
    start, stop = scenario.epoch, scenario.epoch + span_s
    orbit = _oem_orbit(tle_orbit, start - before_s, stop + after_s)
    table = EnvironmentTable.build(orbit, start, stop)
    assert table.t_s[0] >= -before_s - 1e-9 and table.t_s[-1] <= span_s + after_s + 1e-9
    t_s = np.concatenate([np.linspace(0.0, 40.0, 81), np.linspace(span_s - 40.0, span_s, 81)])
    times = start + t_s
    sample = table.at(t_s)
    r, v = orbit.state_gcrs(times)
    assert np.abs(sample.r_gcrs_km - r).max() < POSITION_INTERPOLATION_KM
    assert np.abs(sample.v_gcrs_km_s - v).max() < VELOCITY_INTERPOLATION_KM_S
    m = frames.gcrs_to_itrs_matrix(times)
    assert np.abs(sample.gcrs_to_itrs - m).max() < ROTATION_INTERPOLATION
    b_itrs = magfield.field_itrs_nT(np.einsum("nij,nj->ni", m, r), times.decimal_year())
    b_gcrs = np.einsum("nji,nj->ni", m, b_itrs)
    assert np.abs(sample.b_gcrs_nT - b_gcrs).max() < FIELD_INTERPOLATION_NT


def test_an_orbit_short_of_the_span_is_refused_with_the_span_it_must_cover(alexis):
    scenario, tle_orbit, _, _ = alexis
    start, stop = scenario.epoch, scenario.epoch + 600.0
    orbit = _oem_orbit(tle_orbit, start + 1.0, stop)
    with pytest.raises(AttreconError, match=r"it must cover at least 1993-07-15T00:00:00\.000Z"):
        EnvironmentTable.build(orbit, start, stop)


# The core's stream assembly does the table's operations in the table's order; only the order
# of a three-term sum inside numpy's vector kernels could differ on another CPU (last bits).
STREAM_VERSUS_TABLE_REL = 1e-14


def _telemetry_rows(t_sun, t_mag, t_horizon):
    """The readings of a Telemetry-shaped object for rows at these times (set by the caller)."""
    from types import SimpleNamespace

    rng = np.random.default_rng(3)
    return SimpleNamespace(
        sun_alpha_deg=rng.uniform(-30, 30, len(t_sun)),
        sun_beta_deg=rng.uniform(-30, 30, len(t_sun)),
        mag_sensor_nT=rng.normal(0, 2e4, (len(t_mag), 3)),
        horizon_earth_in=rng.random(len(t_horizon)) < 0.5,
    )


def test_the_core_stream_carries_the_tables_environment_in_time_and_kind_order(alexis):
    from attrecon.estimation.stream import HORIZON, MAG, SUN, build_stream

    scenario, _, table, period_s = alexis
    rng = np.random.default_rng(11)
    t_sun = np.sort(rng.uniform(0, period_s, 300))
    t_mag = np.sort(np.concatenate([rng.uniform(0, period_s, 300), t_sun[:50]]))
    t_horizon = np.sort(np.concatenate([rng.uniform(0, period_s, 40), t_sun[:5]]))
    rows = _telemetry_rows(t_sun, t_mag, t_horizon)
    rows.sun_time = scenario.epoch + t_sun
    rows.mag_time = scenario.epoch + t_mag
    rows.horizon_time = scenario.epoch + t_horizon
    stream = build_stream(rows, table)
    # The times as the telemetry holds them (whole nanoseconds).
    t_sun, t_mag, t_horizon = (
        time.seconds_since(scenario.epoch)
        for time in (rows.sun_time, rows.mag_time, rows.horizon_time)
    )

    assert len(stream) == len(t_sun) + len(t_mag) + len(t_horizon)
    key = stream.t_s + 1e-3 * stream.kind  # kinds differ by less than any two times here
    assert np.all(np.diff(stream.t_s) >= 0) and np.all(np.diff(key)[np.diff(stream.t_s) == 0] > 0)
    for kind, times in ((SUN, t_sun), (MAG, t_mag), (HORIZON, t_horizon)):
        assert np.array_equal(stream.t_s[stream.of_kind(kind)], times)

    def close(a, b):
        return np.abs(a - b).max() <= STREAM_VERSUS_TABLE_REL * np.abs(b).max()

    sun = stream.of_kind(SUN)
    assert close(stream.env[sun, :3], table.sun_direction_at(t_sun))
    expected_angles = np.radians(np.column_stack([rows.sun_alpha_deg, rows.sun_beta_deg]))
    assert np.array_equal(stream.value[sun, :2], expected_angles)
    mag = stream.of_kind(MAG)
    assert close(stream.env[mag, :3], table.field_at(t_mag))
    assert np.array_equal(stream.value[mag], rows.mag_sensor_nT)
    horizon = stream.of_kind(HORIZON)
    m = table.gcrs_to_itrs_at(t_horizon)
    r, _ = table.position_velocity(t_horizon)
    assert close(stream.env[horizon, 3:12], m.reshape(-1, 9))
    assert close(stream.env[horizon, :3], np.einsum("nij,nj->ni", m, r))
    moon, radius = table.moon_direction_at(t_horizon)
    assert close(stream.env[horizon, 12:15], moon)
    assert close(stream.env[horizon, 15], radius)
    # The Moon's columns are the horizon rows' alone.
    assert not np.any(stream.env[np.concatenate([sun, mag]), 12:])
    assert np.array_equal(stream.value[horizon, 0], np.where(rows.horizon_earth_in, 1.0, -1.0))


def test_the_core_stream_refuses_rows_it_cannot_place(alexis):
    from attrecon import _core

    _, _, table, period_s = alexis
    empty = dict(
        sun_t_s=np.zeros(0),
        sun_angles_rad=np.zeros((0, 2)),
        mag_t_s=np.zeros(0),
        mag_sensor_nT=np.zeros((0, 3)),
        horizon_t_s=np.zeros(0),
        horizon_earth_in=np.zeros(0),
    )
    grid = table.stream_grid()
    with pytest.raises(_core.EstimatorError, match="outside"):
        _core.measurement_stream(
            *grid, **{**empty, "mag_t_s": [3 * period_s], "mag_sensor_nT": [[1.0, 2.0, 3.0]]}
        )
    with pytest.raises(_core.InputError, match="sun_angles_rad has 1 rows for 2 times"):
        _core.measurement_stream(
            *grid, **{**empty, "sun_t_s": [0.0, 1.0], "sun_angles_rad": [[0.1, 0.2]]}
        )
    with pytest.raises(_core.InputError, match=r"horizon_earth_in\[0\] is 2"):
        _core.measurement_stream(
            *grid, **{**empty, "horizon_t_s": [0.0], "horizon_earth_in": [2.0]}
        )
    with pytest.raises(_core.InputError, match=r"gcrs_to_itrs has shape \(\d+, 3, 3\)"):
        _core.measurement_stream(*grid[:11], table.gcrs_to_itrs, grid[12], **empty)
