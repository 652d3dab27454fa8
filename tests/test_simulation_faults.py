"""Faults in the truth simulator (``[[truth.faults]]``, simulation/faults.py): each kind does
what docs/scenarios.md says, ``truth_faults.csv`` lists exactly what the telemetry holds,
the fault-free draws are untouched, and bad fault tables are refused naming table and key."""

import csv
import json
from collections import Counter
from pathlib import Path

import erfa
import numpy as np
import pytest

from attrecon import _core
from attrecon.cli import main
from attrecon.environment.earth import WGS84_B_KM
from attrecon.environment.moon import MOON_RADIUS_KM, moon_gcrs_km, moon_track
from attrecon.environment.sun import AU_KM
from attrecon.errors import ConfigError
from attrecon.orbit import load_orbit
from attrecon.rotations import compose, conjugate, from_rotation_vector
from attrecon.scenario import load_scenario
from attrecon.simulation.faults import Trajectory, inject_faults
from attrecon.simulation.run import simulate
from attrecon.telemetry import COLUMNS, Telemetry, read_telemetry
from attrecon.times import Time

SEED = 3
#: Counts of random faults within 4 sigma of their expectation (binomial or Poisson; a false
#: alarm about 6e-5 per check).
SAMPLING_SIGMAS = 4.0
#: The files hold the shortest digits that read back to the same double: a fault's change is
#: recovered to the rounding of the sum that made it (readings up to 5e4 nT and 90 deg).
ROUNDING_NT = 1e-9
ROUNDING_DEG = 1e-12
#: The telemetry's time stamps are microseconds.
STAMP_S = 1e-6
#: The angle between the line of sight and the Moon's centre at a listed crossing, against the
#: Moon's angular radius: the check rebuilds the line of sight from truth.csv by a Taylor
#: rotation from the nearest 1 Hz attitude (third order in up to 0.5 s: about 1e-7 rad at the
#: nutation's rate changes; a constant rate would leave 5e-5 rad) and the stamp's microsecond
#: (1e-7 rad at the spin).
MOON_EDGE_RAD = 1e-6
#: The kept regression arc (tests/regression/: alexis, 600 s, seed 1), simulated before the
#: simulator had faults: the fault machinery must leave a fault-free arc as it was.
KEPT_ARC = Path(__file__).parent / "regression" / "alexis-600s"
#: Readings agree to this relative part with the kept arc's. A simulation is the same to the
#: last bit on one CPU, but the truth's initial rate comes from a 3 x 3 solve whose last bit
#: depends on the BLAS kernel, and the spin carries that bit to about 1e-10 of a reading;
#: a changed draw moves readings by whole noise sigmas (1e-4 and more).
KEPT_ARC_RTOL = 1e-8
#: Horizon crossing times agree to this (s): the same bit reaches them as about 1 us.
KEPT_ARC_TIME_S = 1e-5


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """alexis-faults, and the same arc with no fault (same seed, same coils and epoch)."""
    folder = tmp_path_factory.mktemp("faults")
    scenario = load_scenario("alexis-faults")
    simulate(scenario, folder / "faulty", seed=SEED)
    twin = folder / "fault-free.toml"
    twin.write_text(
        '[scenario]\nextends = "alexis-faults"\nname = "alexis-fault-free"\n[truth]\nfaults = []\n'
    )
    simulate(load_scenario(twin), folder / "clean", seed=SEED)
    return scenario, folder / "faulty", folder / "clean"


def _csv(path) -> list[dict]:
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def _row(line: dict, time: str | None = None) -> tuple:
    """A telemetry row (or a truth-list line's telemetry columns) as text, in column order."""
    return (time or line["time_utc"], *(line.get(name, "") for name in COLUMNS[1:]))


def _t(stamps, epoch: Time) -> np.ndarray:
    return Time.from_utc(list(stamps)).seconds_since(epoch) if len(stamps) else np.zeros(0)


def _fault(scenario, kind: str, instantaneous: bool = False):
    (fault,) = [
        f for f in scenario.truth.faults if f.kind == kind and f.instantaneous == instantaneous
    ]
    return fault


def _lines(runs, kind: str, instantaneous: bool = False) -> list[dict]:
    scenario, faulty, _ = runs
    index = str(_fault(scenario, kind, instantaneous).index)
    return [line for line in _csv(faulty / "truth_faults.csv") if line["fault_index"] == index]


def _values(lines: list[dict], names: tuple[str, ...]) -> np.ndarray:
    return np.array([[float(line[name]) for name in names] for line in lines]).reshape(
        -1, len(names)
    )


MAG = ("mag_x_nT", "mag_y_nT", "mag_z_nT")
SUN = ("sun_alpha_deg", "sun_beta_deg")


def _in_span(rows, fault, epoch, kind=None):
    t = _t([r["time_utc"] for r in rows], epoch)
    return [
        r
        for r, ti in zip(rows, t, strict=True)
        if fault.start_s <= ti <= fault.stop_s and (kind is None or r["kind"] == kind)
    ]


# --------------------------------------------------------------------------------------------
# The truth list against the telemetry


def test_the_truth_list_turns_the_fault_free_telemetry_into_the_faulty_one(runs):
    """Apply the listed changes to the fault-free telemetry: the faulty telemetry results, row
    for row. So every listed row is in the telemetry as listed, every removed row is absent,
    and no fault touched a row it does not list (nor moved any other draw)."""
    _, faulty, clean = runs
    clean_rows = _csv(clean / "telemetry.csv")
    rows = {(r["time_utc"], r["kind"]): _row(r) for r in clean_rows}
    assert len(rows) == len(clean_rows)
    listed = _csv(faulty / "truth_faults.csv")
    actions = Counter(line["action"] for line in listed)
    assert set(actions) == {"changed", "inserted", "removed", "removed_span", "retimed", "repeated"}
    extra = []
    for action in ("changed", "inserted", "removed", "removed_span", "retimed", "repeated"):
        for line in (line for line in listed if line["action"] == action):
            key = (line["true_time_utc"], line["kind"])
            if action == "changed":
                true = rows[key]
                for name in ("sun_alpha_deg", "sun_beta_deg", *MAG):
                    assert true[COLUMNS.index(name)] == line[f"true_{name}"]
                rows[key] = _row(line, time=key[0])
            elif action == "inserted":
                assert key not in rows
                rows[key] = _row(line, time=key[0])
            elif action == "removed":
                gone = rows.pop(key)
                assert gone[COLUMNS.index("horizon_edge")] == line["horizon_edge"]
            elif action == "removed_span":
                inside = [
                    k
                    for k in rows
                    if k[1] == line["kind"] and line["time_utc"] <= k[0] <= line["stop_utc"]
                ]
                assert len(inside) == int(line["rows"]) > 0
                for k in inside:
                    del rows[k]
            elif action == "retimed":
                rows[key] = (line["time_utc"], *rows[key][1:])
            else:
                extra.append(_row(line))
    faulty_rows = [_row(r) for r in _csv(faulty / "telemetry.csv")]
    assert Counter(faulty_rows) == Counter(rows.values()) + Counter(extra)
    # And directly: each listed row as it is written, each removed one not there.
    written = set(faulty_rows)
    for line in listed:
        if line["action"] in ("changed", "inserted", "retimed", "repeated"):
            assert _row(line) in written
        elif line["action"] == "removed":
            assert _row(line) not in written


def test_every_kind_strikes_in_the_default_fault_scenario(runs):
    scenario, faulty, _ = runs
    listed = _csv(faulty / "truth_faults.csv")
    struck = {int(line["fault_index"]) for line in listed}
    assert struck == {f.index for f in scenario.truth.faults}
    header = (faulty / "truth_faults.csv").read_text().splitlines()[0]
    assert header.startswith("fault_index,fault,action,kind,time_utc,stop_utc,rows,")


# --------------------------------------------------------------------------------------------
# Each kind


def test_mag_spikes_are_off_by_their_size(runs):
    scenario, _, clean = runs
    for instantaneous in (False, True):
        fault = _fault(scenario, "mag_spike", instantaneous)
        lines = _lines(runs, "mag_spike", instantaneous)
        error = _values(lines, MAG) - _values(lines, tuple(f"true_{n}" for n in MAG))
        size = fault.size["size_nT"]
        np.testing.assert_allclose(np.linalg.norm(error, axis=1), size, rtol=0, atol=ROUNDING_NT)
        t = _t([line["time_utc"] for line in lines], scenario.epoch)
        if instantaneous:
            assert len(lines) == 1 and t[0] == np.ceil(fault.start_s)
        else:
            candidates = len(_in_span(_csv(clean / "telemetry.csv"), fault, scenario.epoch, "mag"))
            expected = fault.rate * candidates
            sigma = np.sqrt(expected * (1 - fault.rate))
            assert abs(len(lines) - expected) < SAMPLING_SIGMAS * sigma
            assert np.all((t >= fault.start_s) & (t <= fault.stop_s))


def test_a_stuck_axis_holds_the_first_reading_of_the_span(runs):
    scenario, faulty, _ = runs
    fault = _fault(scenario, "mag_stuck_axis")
    span = _in_span(_csv(faulty / "telemetry.csv"), fault, scenario.epoch, "mag")
    axis = "xyz".index(fault.size["axis"])
    readings = _values(span, MAG)
    assert np.all(readings[1:, axis] == readings[0, axis])
    lines = _lines(runs, "mag_stuck_axis")
    assert len(lines) == len(span) - 1
    true = _values(lines, tuple(f"true_{n}" for n in MAG))
    other = [i for i in range(3) if i != axis]
    np.testing.assert_array_equal(readings[1:][:, other], true[:, other])
    assert np.all(true[:, axis] != readings[0, axis])


def test_saturation_clips_the_components_beyond_the_limit(runs):
    scenario, faulty, clean = runs
    fault = _fault(scenario, "mag_saturation")
    limit = fault.size["limit_nT"]
    span = _values(_in_span(_csv(faulty / "telemetry.csv"), fault, scenario.epoch, "mag"), MAG)
    true_span = _values(_in_span(_csv(clean / "telemetry.csv"), fault, scenario.epoch, "mag"), MAG)
    assert np.all(np.abs(span) <= limit)
    np.testing.assert_array_equal(span, np.clip(true_span, -limit, limit))
    lines = _lines(runs, "mag_saturation")
    assert len(lines) == np.sum(np.any(np.abs(true_span) > limit, axis=1)) > 0


def test_the_coil_offset_is_there_while_the_coils_drive_a_dipole(runs):
    scenario, _, clean = runs
    fault = _fault(scenario, "mag_coil_offset")
    lines = _lines(runs, "mag_coil_offset")
    error = _values(lines, MAG) - _values(lines, tuple(f"true_{n}" for n in MAG))
    np.testing.assert_allclose(
        error, np.tile(fault.size["offset_nT"], (len(lines), 1)), atol=ROUNDING_NT
    )
    t = _t([line["time_utc"] for line in lines], scenario.epoch)
    (coil,) = scenario.coils
    on = _in_span(_csv(clean / "telemetry.csv"), fault, scenario.epoch, "mag")
    t_on = _t([r["time_utc"] for r in on], scenario.epoch)
    t_on = t_on[(t_on >= coil.start_s) & (t_on < coil.stop_s)]
    np.testing.assert_array_equal(t, t_on)


def test_sun_glints_are_off_by_their_angle(runs):
    scenario, _, clean = runs
    for instantaneous in (False, True):
        fault = _fault(scenario, "sun_glint", instantaneous)
        lines = _lines(runs, "sun_glint", instantaneous)
        error = _values(lines, SUN) - _values(lines, tuple(f"true_{n}" for n in SUN))
        np.testing.assert_allclose(
            np.linalg.norm(error, axis=1), fault.size["offset_deg"], rtol=0, atol=ROUNDING_DEG
        )
        if instantaneous:
            assert len(lines) == 1
            assert _t([lines[0]["time_utc"]], scenario.epoch)[0] == np.ceil(fault.start_s)
        else:
            candidates = len(_in_span(_csv(clean / "telemetry.csv"), fault, scenario.epoch, "sun"))
            expected = fault.rate * candidates
            assert abs(len(lines) - expected) < SAMPLING_SIGMAS * np.sqrt(
                expected * (1 - fault.rate)
            )


@pytest.mark.parametrize(("kind", "sensor"), [("sun_dropout", "sun"), ("gap", None)])
def test_dropouts_and_gaps_leave_nothing_in_their_span(runs, kind, sensor):
    scenario, faulty, clean = runs
    fault = _fault(scenario, kind)
    assert _in_span(_csv(faulty / "telemetry.csv"), fault, scenario.epoch, sensor) == []
    before = Counter(
        r["kind"] for r in _in_span(_csv(clean / "telemetry.csv"), fault, scenario.epoch, sensor)
    )
    lines = _lines(runs, kind)
    assert {line["kind"]: int(line["rows"]) for line in lines} == dict(before)
    assert all(line["action"] == "removed_span" for line in lines)


def test_missed_crossings_are_true_crossings_of_the_span(runs):
    scenario, faulty, clean = runs
    fault = _fault(scenario, "missed_crossing")
    lines = _lines(runs, "missed_crossing")
    true = {
        _row(r) for r in _in_span(_csv(clean / "telemetry.csv"), fault, scenario.epoch, "horizon")
    }
    written = {_row(r) for r in _csv(faulty / "telemetry.csv")}
    missed = {_row(line) for line in lines}
    assert missed <= true and not missed & written
    assert true - missed <= written
    expected = fault.rate * len(true)
    assert abs(len(missed) - expected) < SAMPLING_SIGMAS * np.sqrt(expected * (1 - fault.rate))


def test_lost_frames_take_every_row_of_their_time_tag(runs):
    scenario, faulty, clean = runs
    written = {_row(r) for r in _csv(faulty / "telemetry.csv")}
    clean_rows = _csv(clean / "telemetry.csv")
    for instantaneous in (False, True):
        fault = _fault(scenario, "lost_frames", instantaneous)
        lines = _lines(runs, "lost_frames", instantaneous)
        tags = {line["time_utc"] for line in lines}
        frame_rows = {_row(r) for r in clean_rows if r["time_utc"] in tags}
        assert frame_rows == {_row(line) for line in lines}
        assert not frame_rows & written
        if instantaneous:
            assert len(tags) == 1
            assert _t(list(tags), scenario.epoch)[0] == np.ceil(fault.start_s)
        else:
            span = {r["time_utc"] for r in _in_span(clean_rows, fault, scenario.epoch)}
            expected = fault.rate * len(span)
            assert abs(len(tags) - expected) < SAMPLING_SIGMAS * np.sqrt(
                expected * (1 - fault.rate)
            )


def test_a_time_jump_moves_a_block_of_rows_in_place(runs):
    scenario, faulty, clean = runs
    fault = _fault(scenario, "time_jump")
    rows = _csv(faulty / "telemetry.csv")
    lines = _lines(runs, "time_jump")
    moved = {_row(line) for line in lines}
    where = [i for i, r in enumerate(rows) if _row(r) in moved]
    # One block, in the place of the rows it replaces, its stamps offset_s later.
    assert where == list(range(where[0], where[0] + len(lines)))
    true = _t([line["true_time_utc"] for line in lines], scenario.epoch)
    shown = _t([line["time_utc"] for line in lines], scenario.epoch)
    np.testing.assert_allclose(shown - true, fault.size["offset_s"], atol=STAMP_S)
    assert np.all((true >= fault.start_s) & (true <= fault.stop_s))
    before = _t([rows[where[0] - 1]["time_utc"]], scenario.epoch)[0]
    after = _t([rows[where[-1] + 1]["time_utc"]], scenario.epoch)[0]
    assert before < fault.start_s and fault.stop_s < after < shown.max()
    span = _in_span(_csv(clean / "telemetry.csv"), fault, scenario.epoch)
    moon = [
        line
        for line in _lines(runs, "moon_in_horizon")
        if line["time_utc"] != line["true_time_utc"]
    ]
    assert len(lines) == len(span) + len(moon)


def test_repeated_frames_follow_their_frame(runs):
    scenario, faulty, _ = runs
    rows = [_row(r) for r in _csv(faulty / "telemetry.csv")]
    for instantaneous in (False, True):
        fault = _fault(scenario, "repeated_frames", instantaneous)
        lines = _lines(runs, "repeated_frames", instantaneous)
        tags = sorted({line["time_utc"] for line in lines})
        for tag in tags:
            frame = [line for line in lines if line["time_utc"] == tag]
            where = [i for i, row in enumerate(rows) if row[0] == tag]
            # The frame, then its copy: the same rows twice, one after the other.
            n = len(frame)
            assert len(where) == 2 * n and where == list(range(where[0], where[0] + 2 * n))
            assert rows[where[0] : where[0] + n] == rows[where[0] + n : where[0] + 2 * n]
            assert rows[where[0] + n : where[0] + 2 * n] == [_row(line) for line in frame]
        t = _t(tags, scenario.epoch)
        if instantaneous:
            assert len(tags) == 1 and t[0] == np.ceil(fault.start_s)
        else:
            assert np.all((t >= fault.start_s) & (t <= fault.stop_s)) and len(tags) > 0


def test_spurious_horizon_pairs_last_their_width(runs):
    scenario, _, _ = runs
    for instantaneous in (False, True):
        fault = _fault(scenario, "spurious_horizon", instantaneous)
        lines = _lines(runs, "spurious_horizon", instantaneous)
        edges = [line["horizon_edge"] for line in lines]
        assert edges == ["in", "out"] * (len(lines) // 2) and len(lines) >= 2
        t = _t([line["time_utc"] for line in lines], scenario.epoch)
        np.testing.assert_allclose(t[1::2] - t[::2], fault.size["width_s"], atol=STAMP_S)
        if instantaneous:
            assert len(lines) == 2 and abs(t[0] - fault.start_s) <= STAMP_S
        else:
            assert np.all((t >= fault.start_s) & (t <= fault.stop_s))


def _line_of_sight_and_moon(folder, epoch, t_s):
    """Independently of the simulator's search: the horizon sensor's line of sight from
    truth.csv (the nearest 1 Hz attitude turned through its rate's second-order Taylor
    rotation) and the truth mounting, and the Moon's direction and angular radius from the
    spacecraft (ERFA moon98, SGP4)."""
    truth = np.genfromtxt(
        folder / "truth.csv", delimiter=",", names=True, dtype=None, encoding=None
    )
    k = np.rint(t_s).astype(int)
    dt = t_s - truth["t_s"][k]
    other = np.where(dt >= 0, k + 1, k - 1)
    q = np.column_stack([truth[f"q_{a}_body_gcrs"][k] for a in "wxyz"])
    omega = np.column_stack([truth[f"omega_{a}_body_rad_s"] for a in "xyz"])
    omega_rate = (omega[other] - omega[k]) / (truth["t_s"][other] - truth["t_s"][k])[:, None]
    turn = omega[k] * dt[:, None] + 0.5 * omega_rate * dt[:, None] ** 2
    q_t = _core.quat_multiply(from_rotation_vector(turn), q)
    parameters = json.loads((folder / "truth_parameters.json").read_text())
    q_hor_body = np.array(parameters["misalignment"]["q_hor_body"])
    u = _core.quat_rotate(
        conjugate(compose(np.tile(q_hor_body, (len(t_s), 1)), q_t)), np.array([0.0, 0, 1])
    )
    tt1, tt2 = (epoch + t_s).tt_jd()
    r, _ = load_orbit(folder / "orbit.tle").state_gcrs(epoch + t_s)
    m = erfa.moon98(tt1, tt2)["p"] * AU_KM - r
    distance = np.linalg.norm(m, axis=1)
    return u, m / distance[:, None], np.arcsin(MOON_RADIUS_KM / distance), r


def test_moon_crossings_are_where_the_line_of_sight_meets_the_moons_disc(runs):
    scenario, faulty, _ = runs
    fault = _fault(scenario, "moon_in_horizon")
    lines = [line for line in _lines(runs, "moon_in_horizon")]
    assert [line["horizon_edge"] for line in lines] == ["in", "out"] * (len(lines) // 2)
    assert len(lines) >= 4
    t = _t([line["true_time_utc"] for line in lines], scenario.epoch)
    assert np.all((t >= fault.start_s) & (t <= fault.stop_s))
    middle = 0.5 * (t[::2] + t[1::2])
    u, m, radius, _ = _line_of_sight_and_moon(faulty, scenario.epoch, t)
    angle = np.arccos(np.clip(np.sum(u * m, axis=1), -1, 1))
    np.testing.assert_allclose(angle, radius, rtol=0, atol=MOON_EDGE_RAD)
    u, m, radius, r = _line_of_sight_and_moon(faulty, scenario.epoch, middle)
    assert np.all(np.arccos(np.clip(np.sum(u * m, axis=1), -1, 1)) < radius)
    # Clear of the Earth: beyond the disc of the sphere through the poles' CO2 horizon, which
    # the inflated ellipsoid contains.
    lowest = scenario.horizon_sensor.co2_height_km - scenario.truth.co2_height_latitude_variation_km
    nadir = -r / np.linalg.norm(r, axis=1)[:, None]
    earth = np.arcsin((WGS84_B_KM + lowest) / np.linalg.norm(r, axis=1))
    assert np.all(np.arccos(np.sum(m * nadir, axis=1)) > earth)


def test_the_moon_track_follows_moon98():
    epoch = Time.from_utc("1993-07-11T21:00:00Z")
    track = moon_track(epoch, 0.0, 12000.0)
    t = np.linspace(0.0, 12000.0, 997)
    assert np.max(np.linalg.norm(track(t) - moon_gcrs_km(epoch + t)[0], axis=1)) < 1e-4


# --------------------------------------------------------------------------------------------
# Draws and rates


def test_a_fault_free_arc_is_written_as_before_the_faults_existed(tmp_path):
    # The kept arc is of the wobbling spinner (the default before its nutation was measured
    # from the principal axis, which alexis-wobble keeps draw for draw).
    simulate(load_scenario("alexis-wobble"), tmp_path / "run", duration_s=600.0, seed=1)
    ours = read_telemetry(tmp_path / "run" / "telemetry.csv")
    kept = read_telemetry(KEPT_ARC / "telemetry.csv")
    assert ours.counts() == kept.counts()
    np.testing.assert_array_equal(ours.sun_time.tai_ns, kept.sun_time.tai_ns)
    np.testing.assert_array_equal(ours.mag_time.tai_ns, kept.mag_time.tai_ns)
    np.testing.assert_allclose(ours.sun_alpha_deg, kept.sun_alpha_deg, rtol=KEPT_ARC_RTOL)
    np.testing.assert_allclose(ours.mag_sensor_nT, kept.mag_sensor_nT, rtol=KEPT_ARC_RTOL)
    np.testing.assert_allclose(
        ours.horizon_time.seconds_since(kept.horizon_time[0]),
        kept.horizon_time.seconds_since(kept.horizon_time[0]),
        rtol=0,
        atol=KEPT_ARC_TIME_S,
    )
    np.testing.assert_array_equal(ours.horizon_earth_in, kept.horizon_earth_in)
    lines = (tmp_path / "run" / "truth_faults.csv").read_text().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fault_index,")


def _synthetic(duration_s: float) -> Telemetry:
    """1 Hz sun and magnetometer readings and a crossing every 5 s, random values."""
    rng = np.random.default_rng(0)
    epoch = load_scenario("alexis").epoch
    telemetry = Telemetry.empty()
    t = np.arange(0.0, duration_s + 1.0)
    telemetry.sun_time = epoch + t
    telemetry.sun_alpha_deg, telemetry.sun_beta_deg = rng.uniform(-30, 30, (2, len(t)))
    telemetry.mag_time = epoch + t
    telemetry.mag_sensor_nT = rng.normal(0.0, 2e4, (len(t), 3))
    crossings = np.arange(2.5, duration_s, 5.0)
    telemetry.horizon_time = epoch + crossings
    telemetry.horizon_earth_in = np.arange(len(crossings)) % 2 == 0
    return telemetry


RANDOM_FAULTS = """
[[truth.faults]]
kind = "mag_spike"
start_s = 0.0
stop_s = 10000.0
fraction = 0.1
size_nT = 1000.0

[[truth.faults]]
kind = "missed_crossing"
start_s = 0.0
stop_s = 10000.0
fraction = 0.3

[[truth.faults]]
kind = "lost_frames"
start_s = 10000.0
stop_s = 20000.0
fraction = 0.1

[[truth.faults]]
kind = "repeated_frames"
start_s = 20000.0
stop_s = 30000.0
fraction = 0.05

[[truth.faults]]
kind = "spurious_horizon"
start_s = 30000.0
stop_s = 40000.0
rate_per_hour = 360.0
width_s = 0.05
"""
EXTRA_FAULT = """
[[truth.faults]]
kind = "sun_glint"
start_s = 0.0
stop_s = 10000.0
fraction = 0.2
offset_deg = 1.0
"""


def _inject(tmp_path, text: str, seed: int = 7) -> dict:
    path = tmp_path / f"random{len(text)}.toml"
    path.write_text(
        '[scenario]\nextends = "alexis"\nname = "random-faults"\nduration_s = 40000.0\n' + text
    )
    scenario = load_scenario(path)
    trajectory = Trajectory(scenario.epoch, 40000.0, None, None, None)
    stream = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    return inject_faults(scenario, None, _synthetic(40000.0), trajectory, stream).truth_list


def test_random_faults_strike_at_their_rates(tmp_path):
    listed = _inject(tmp_path, RANDOM_FAULTS)
    counts = Counter(zip(listed["fault"], listed["time_utc"], strict=True))
    per_fault = Counter(listed["fault"])
    frames = Counter(fault for fault, _ in counts)
    checks = {
        # fault: (what is counted, candidates, probability)
        "mag_spike": (per_fault["mag_spike"], 10001, 0.1),
        "missed_crossing": (per_fault["missed_crossing"], 2000, 0.3),
        # A frame of two rows (sun, magnetometer) each second, and a crossing alone.
        "lost_frames": (frames["lost_frames"], 10001 + 2000, 0.1),
        "repeated_frames": (frames["repeated_frames"], 10001 + 2000, 0.05),
    }
    for fault, (count, n, p) in checks.items():
        assert abs(count - n * p) < SAMPLING_SIGMAS * np.sqrt(n * p * (1 - p)), fault
    pairs = per_fault["spurious_horizon"] / 2
    expected = 360.0 * 10000.0 / 3600.0
    assert abs(pairs - expected) < SAMPLING_SIGMAS * np.sqrt(expected)


def test_adding_a_fault_changes_no_other_faults_draws(tmp_path):
    before = _inject(tmp_path, RANDOM_FAULTS)
    after = _inject(tmp_path, RANDOM_FAULTS + EXTRA_FAULT)
    kept = after["fault"] != "sun_glint"
    assert np.sum(~kept) > 0
    for name, values in before.items():
        np.testing.assert_array_equal(after[name][kept], values, err_msg=name)


# --------------------------------------------------------------------------------------------
# Refusals


def _variant(tmp_path, text: str, base: str = "alexis"):
    path = tmp_path / "bad.toml"
    path.write_text(f'[scenario]\nextends = "{base}"\nname = "bad"\n' + text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            'kind = "mag_spik"\nstart_s = 1.0\nstop_s = 2.0\n',
            r"truth\.faults\[0\]\.kind = 'mag_spik'",
        ),
        (
            'kind = "gap"\nstart_s = 200.0\nstop_s = 100.0\n',
            r"truth\.faults\[0\]\.stop_s = 100\.0 is not after its start_s = 200\.0",
        ),
        ('kind = "gap"\nstart_s = -5.0\nstop_s = 100.0\n', r"truth\.faults\[0\]\.start_s = -5\.0"),
        (
            'kind = "lost_frames"\nstart_s = 1.0\nstop_s = 2.0\nfraction = -0.1\n',
            r"truth\.faults\[0\]\.fraction = -0\.1 is outside its range",
        ),
        (
            'kind = "spurious_horizon"\nstart_s = 1.0\nstop_s = 2.0\nrate_per_hour = -3.0\n'
            "width_s = 0.1\n",
            r"truth\.faults\[0\]\.rate_per_hour = -3\.0 is outside its range",
        ),
        (
            'kind = "mag_spike"\nstart_s = 1.0\nstop_s = 2.0\nfraction = 0.1\n',
            r"truth\.faults\[0\]\.size_nT is missing",
        ),
        (
            'kind = "mag_spike"\ntime_s = 1.0\nsize_nT = 5.0\nsise_nT = 5.0\n',
            r"unknown key truth\.faults\[0\]\.sise_nT",
        ),
        (
            'kind = "gap"\ntime_s = 1.0\n',
            r"truth\.faults\[0\]\.time_s: a gap fault lasts over a span",
        ),
        (
            'kind = "lost_frames"\ntime_s = 1.0\nstart_s = 1.0\n',
            r"truth\.faults\[0\] gives both time_s and a span",
        ),
        (
            'kind = "mag_stuck_axis"\nstart_s = 1.0\nstop_s = 2.0\naxis = "w"\n',
            r"truth\.faults\[0\]\.axis = 'w' should be one of x, y, z",
        ),
        (
            'kind = "time_jump"\nstart_s = 1.0\nstop_s = 2.0\noffset_s = 0.0\n',
            r"truth\.faults\[0\]\.offset_s = 0\.0 would move no time tag",
        ),
        (
            'kind = "mag_coil_offset"\nstart_s = 1.0\nstop_s = 2.0\noffset_nT = [1.0, 2.0, 3.0]\n',
            r"truth\.faults\[0\] \(mag_coil_offset\): no \[\[coils\]\] segment",
        ),
    ],
)
def test_bad_fault_tables_name_the_table_and_key(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_scenario(_variant(tmp_path, "[[truth.faults]]\n" + text))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            'kind = "gap"\nstart_s = 100.0\nstop_s = 1e6\n',
            r"truth\.faults\[0\]\.stop_s = 1000000\.0 is beyond the arc's end at 11963 s",
        ),
        (
            'kind = "lost_frames"\ntime_s = 1e6\n',
            r"truth\.faults\[0\]\.time_s = 1000000\.0 is beyond the arc's end at 11963 s",
        ),
    ],
)
def test_a_fault_beyond_the_arc_is_refused_before_any_work(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        simulate(load_scenario(_variant(tmp_path, "[[truth.faults]]\n" + text)), tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_faults_on_a_sensor_the_scenario_lacks_and_misspelt_tables_are_refused(tmp_path):
    text = '[[truth.faults]]\nkind = "mag_spike"\ntime_s = 5.0\nsize_nT = 5.0\n'
    with pytest.raises(
        ConfigError, match=r"truth\.faults\[0\]\.kind = 'mag_spike' acts on the magnetometer"
    ):
        load_scenario(_variant(tmp_path, text, base="alexis-no-mag"))
    with pytest.raises(ConfigError, match=r"unknown array of tables \[\[truth\.fault\]\]"):
        load_scenario(_variant(tmp_path, text.replace("truth.faults", "truth.fault")))
    with pytest.raises(ConfigError, match=r"truth\.faults should be an array of tables"):
        load_scenario(_variant(tmp_path, "[truth]\nfaults = 3\n"))


def test_simulate_refuses_faults_beyond_a_shorter_arc_and_packets_of_moved_rows(tmp_path, capsys):
    scenario = load_scenario("alexis-faults")
    with pytest.raises(
        ConfigError,
        match=r"truth\.faults\[\d+\]\.stop_s = 11963\.0 is beyond the arc's end at 600 s",
    ):
        simulate(scenario, tmp_path / "short", duration_s=600.0)
    assert not (tmp_path / "short").exists()
    path = _variant(
        tmp_path,
        '[[truth.faults]]\nkind = "time_jump"\nstart_s = 10.0\nstop_s = 20.0\noffset_s = 3.0\n',
    )
    with pytest.raises(
        ConfigError, match=r"truth\.faults\[0\] \(time_jump\) changes the telemetry table's rows"
    ):
        simulate(load_scenario(path), tmp_path / "packets", duration_s=60.0, packets=True)
    args = [
        "simulate",
        "--scenario",
        "alexis-faults",
        "--duration",
        "600",
        "--out",
        str(tmp_path / "cli"),
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert (
        "beyond the arc's end" in err
        and "Traceback" not in err
        and len(err.strip().splitlines()) == 1
    )


# --------------------------------------------------------------------------------------------
# The estimator's side


def test_reconstitute_runs_through_the_faulty_telemetry(runs, tmp_path, capsys):
    _, faulty, _ = runs
    args = [
        "reconstitute",
        str(faulty / "telemetry.csv"),
        "--orbit",
        str(faulty / "orbit.tle"),
        "--no-smooth",
        "--out",
        str(tmp_path / "solution"),
    ]
    assert main(args) == 0
    summary = json.loads((tmp_path / "solution" / "summary.json").read_text())
    # The reader drops what is a reader's problem: the repeated frames and the rows the time
    # jump stamped on top of others.
    assert any("duplicate time" in reason for reason in summary["telemetry_rows_rejected"])
    assert summary["telemetry_rows_reordered"] > 0
    assert "Traceback" not in capsys.readouterr().err
