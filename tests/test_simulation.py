"""The truth simulator end to end on short arcs: noise statistics, reproducibility, what the
default scenario's telemetry shows, the products and the refusal of bad scenarios."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from attrecon.cli import main
from attrecon.errors import ConfigError
from attrecon.scenario import embedded_scenarios, load_scenario
from attrecon.simulation.run import simulate
from attrecon.telemetry import read_telemetry
from support import arcs

# A noise sample of N values: its mean is within 4 sigma/sqrt(N) and its standard deviation
# within 4 sigma/sqrt(2N) of the specification (false alarm rate about 6e-5 per check).
SAMPLING_SIGMAS = 4.0


@pytest.fixture(scope="module")
def noisy_and_clean(one_orbit, tmp_path_factory):
    """The shared orbit of the default scenario, and the same seed with every noise set to
    zero: the noise streams are separate, so the difference of the two is the noise exactly."""
    folder = tmp_path_factory.mktemp("noise")
    quiet = folder / "quiet.toml"
    quiet.write_text(
        '[scenario]\nextends = "alexis"\nname = "alexis-quiet"\n'
        "[sun_sensor]\nnoise_deg = 0.0\n[magnetometer]\nnoise_nT = 0.0\n"
        "[horizon_sensor]\ntiming_noise_s = 0.0\n"
    )
    scenario = load_scenario(arcs.ONE_ORBIT_SCENARIO)
    simulate(
        load_scenario(quiet),
        folder / "clean",
        duration_s=scenario.period_s,
        seed=arcs.ONE_ORBIT_SEED,
    )
    return (
        scenario,
        read_telemetry(one_orbit / "sim" / "telemetry.csv"),
        read_telemetry(folder / "clean" / "telemetry.csv"),
    )


def _check_sample(noise, sigma):
    n = noise.size
    assert abs(noise.mean()) < SAMPLING_SIGMAS * sigma / np.sqrt(n)
    assert abs(noise.std(ddof=1) - sigma) < SAMPLING_SIGMAS * sigma / np.sqrt(2 * n)


def test_sensor_noise_statistics_match_the_scenario(noisy_and_clean):
    scenario, noisy, clean = noisy_and_clean
    assert noisy.sun_time == clean.sun_time and noisy.mag_time == clean.mag_time
    sun_sigma = scenario.sun_sensor.noise_deg
    _check_sample(noisy.sun_alpha_deg - clean.sun_alpha_deg, sun_sigma)
    _check_sample(noisy.sun_beta_deg - clean.sun_beta_deg, sun_sigma)
    mag_noise = noisy.mag_sensor_nT - clean.mag_sensor_nT
    for axis in range(3):
        _check_sample(mag_noise[:, axis], scenario.magnetometer.noise_nT)
    assert len(noisy.horizon_time) == len(clean.horizon_time)
    timing = noisy.horizon_time - clean.horizon_time
    _check_sample(timing, scenario.horizon_sensor.timing_noise_s)
    # Alternating Earth-in and Earth-out, as a spinning sensor sees them.
    assert np.all(noisy.horizon_earth_in[1:] != noisy.horizon_earth_in[:-1])


def test_same_seed_same_telemetry_other_seed_other(tmp_path):
    scenario = load_scenario("alexis")
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        simulate(scenario, tmp_path / name, duration_s=300.0, seed=seed)
    first = (tmp_path / "a" / "telemetry.csv").read_bytes()
    assert first == (tmp_path / "b" / "telemetry.csv").read_bytes()
    assert first != (tmp_path / "c" / "telemetry.csv").read_bytes()
    assert (tmp_path / "a" / "truth.csv").read_bytes() == (
        tmp_path / "b" / "truth.csv"
    ).read_bytes()


@pytest.fixture(scope="module")
def two_orbits(tmp_path_factory):
    folder = tmp_path_factory.mktemp("two") / "run"
    scenario = load_scenario("alexis")
    result = simulate(scenario, folder, seed=1)
    return scenario, result, folder


def _gaps_s(times):
    t = np.atleast_1d(times.tai_ns) / 1e9
    return np.diff(t)


def test_default_scenario_shows_eclipses_and_horizon_gaps_every_orbit(two_orbits):
    scenario, result, folder = two_orbits
    telemetry = read_telemetry(folder / "telemetry.csv")
    orbits = result.duration_s / scenario.period_s
    # One eclipse per orbit (about 35 min at beta 10 deg): as many long sun gaps.
    sun_gaps = _gaps_s(telemetry.sun_time)
    assert np.sum(sun_gaps > 20 * 60) >= int(orbits) - 0
    assert 0.25 < result.eclipse_fraction < 0.45
    # Tens of minutes per orbit without crossings: gaps longer than two spin periods.
    horizon_gaps = _gaps_s(telemetry.horizon_time)
    long_gaps = horizon_gaps[horizon_gaps > 100.0]
    assert long_gaps.sum() / orbits > 15 * 60
    # The magnetometer runs throughout.
    assert len(telemetry.mag_time) == int(result.duration_s) + 1


def test_no_sun_data_in_eclipse(two_orbits):
    from attrecon.environment.table import EnvironmentTable
    from attrecon.orbit import load_orbit

    scenario, result, folder = two_orbits
    telemetry = read_telemetry(folder / "telemetry.csv")
    orbit = load_orbit(folder / "orbit.tle")
    table = EnvironmentTable.build(orbit, scenario.epoch, scenario.epoch + result.duration_s)
    lit = table.at(telemetry.sun_time.seconds_since(scenario.epoch)).illuminated_fraction
    assert np.all(lit >= scenario.sun_sensor.illumination_threshold)


def test_products_are_complete_and_hold_no_truth_in_the_spacecraft_file(two_orbits):
    scenario, _, folder = two_orbits
    names = {p.name for p in folder.iterdir()}
    assert names == {
        "telemetry.csv",
        "orbit.tle",
        "truth.csv",
        "truth_parameters.json",
        "truth_faults.csv",
        "spacecraft.toml",
        "scenario.toml",
    }
    spacecraft = tomllib.loads((folder / "spacecraft.toml").read_text())
    assert "truth" not in spacecraft
    truth = json.loads((folder / "truth_parameters.json").read_text())
    text = (folder / "spacecraft.toml").read_text()
    # No truth number may appear in the ground's file: bias components, eddy factor, inertia.
    for value in [*truth["mag_bias_nT"], truth["eddy_factor_N_m_s_T2"]]:
        assert repr(float(value)) not in text
    for value in np.ravel(truth["inertia_kg_m2"]):
        assert repr(float(value)) not in text
    # The resolved scenario reloads and names the seed.
    resolved = load_scenario(folder / "scenario.toml")
    assert resolved.seed == 1 and resolved.name == scenario.name
    header = (folder / "truth.csv").read_text().splitlines()[0].split(",")
    assert header[:9] == [
        "time_utc",
        "t_s",
        "q_w_body_gcrs",
        "q_x_body_gcrs",
        "q_y_body_gcrs",
        "q_z_body_gcrs",
        "omega_x_body_rad_s",
        "omega_y_body_rad_s",
        "omega_z_body_rad_s",
    ]
    assert "torque_eddy_current_z_body_N_m" in header


SUN_PARALLAX_DEG = 0.003


def _initial_spin(folder):
    """The truth's initial angular momentum (GCRS, unit) and its angle to the truth inertia's
    major principal axis and to body +z (deg), from the truth files alone."""
    from attrecon import _core

    parameters = json.loads((folder / "truth_parameters.json").read_text())
    inertia = np.array(parameters["inertia_kg_m2"])
    q = np.array(parameters["initial_q_body_gcrs"])
    omega = np.array(parameters["initial_omega_body_rad_s"])
    h_body = inertia @ omega
    h_body /= np.linalg.norm(h_body)
    values, vectors = np.linalg.eigh(inertia)
    major = vectors[:, np.argmax(values)]
    to_major, to_z = (
        np.degrees(np.arccos(min(1.0, abs(h_body @ axis)))) for axis in (major, [0.0, 0, 1])
    )
    h_gcrs = _core.quat_rotate(q * [1, -1, -1, -1], h_body)
    return h_gcrs, to_major, to_z, omega


def test_initial_truth_follows_the_scenario(two_orbits):
    from attrecon.environment.sun import sun_gcrs

    scenario, _, folder = two_orbits
    h_gcrs, to_major, _, omega = _initial_spin(folder)
    assert omega[2] == pytest.approx(2 * np.pi / scenario.truth.spin_period_s, rel=1e-12)
    sun = sun_gcrs([scenario.epoch.utc_iso()])[0]
    offset = np.degrees(np.arccos(h_gcrs @ sun))
    # The simulator aims at the Sun seen from the spacecraft; this is the geocentric Sun
    # (the parallax of the orbit, up to 7000 km / 1 AU = 0.003 deg).
    assert offset == pytest.approx(scenario.truth.spin_axis_sun_offset_deg, abs=SUN_PARALLAX_DEG)
    # The nutation: the momentum's angle to the truth's major principal axis.
    assert to_major == pytest.approx(scenario.truth.nutation_half_cone_deg, abs=1e-9)


def test_the_wobble_variant_measures_its_nutation_from_body_z(tmp_path):
    scenario = load_scenario("alexis-wobble")
    simulate(scenario, tmp_path, duration_s=10.0, seed=3)
    _, to_major, to_z, _ = _initial_spin(tmp_path)
    assert to_z == pytest.approx(scenario.truth.nutation_half_cone_deg, abs=1e-9)
    # The nominal products of inertia tilt the major axis 1.7 deg from +z: a wobble of about
    # two degrees about it (between 1.7 - 0.3 and 1.7 + 0.3, as the phase falls).
    assert 1.3 < to_major < 2.1


@pytest.mark.parametrize("name", embedded_scenarios())
def test_every_embedded_scenario_simulates(name, tmp_path):
    # alexis-faults places its faults across its two orbits, which it must fly whole
    # (tests/test_simulation_faults.py flies it).
    duration_s = None if name == "alexis-faults" else 200.0
    scenario = load_scenario(name)
    result = simulate(scenario, tmp_path / name, duration_s=duration_s, seed=2)
    telemetry = read_telemetry(tmp_path / name / "telemetry.csv")
    if scenario.horizon_sensor.available:
        assert result.counts["horizon"] > 0
    else:  # the small satellite's: a gyro and photodiodes instead
        assert result.counts["horizon"] == 0
        assert len(telemetry.gyro_time) > 0 and len(telemetry.css_time) > 0
    if name == "alexis-no-mag":
        assert len(telemetry.mag_time) == 0
    if name == "alexis-coils":
        assert len(telemetry.coil_time) == 0  # the first pulse starts at 1200 s


COUNTERFACTUALS = sorted(
    (Path(__file__).parents[1] / "benchmarks" / "counterfactuals").glob("*.toml")
)


@pytest.mark.parametrize("path", COUNTERFACTUALS, ids=lambda p: p.stem)
def test_the_counterfactual_scenarios_switch_off_what_they_say(path, tmp_path):
    # docs/validation.md's runs come from these files; a schema change must not leave them
    # unreadable, and each must really remove the sensors' misalignments.
    scenario = load_scenario(path)
    assert scenario.name.startswith("alexis-")
    simulate(scenario, tmp_path / "sim", duration_s=60.0, seed=1)
    misalignment = json.loads((tmp_path / "sim" / "truth_parameters.json").read_text())
    for sensor in ("sun", "mag", "hor"):
        assert misalignment["misalignment"][f"dq_{sensor}"] == [1.0, 0.0, 0.0, 0.0]


def test_coil_commands_reach_the_telemetry(tmp_path):
    simulate(load_scenario("alexis-coils"), tmp_path / "c", duration_s=2500.0, seed=2)
    telemetry = read_telemetry(tmp_path / "c" / "telemetry.csv")
    assert len(telemetry.coil_time) == 3
    np.testing.assert_array_equal(telemetry.coil_dipole_body_A_m2[0], [0.0, 0.0, 2.0])
    np.testing.assert_array_equal(telemetry.coil_dipole_body_A_m2[1], [0.0, 0.0, 0.0])


def test_parquet_and_csv_carry_the_same_telemetry(tmp_path):
    scenario = load_scenario("alexis")
    simulate(scenario, tmp_path / "csv", duration_s=200.0, seed=3)
    simulate(scenario, tmp_path / "pq", duration_s=200.0, seed=3, telemetry_format="parquet")
    a = read_telemetry(tmp_path / "csv" / "telemetry.csv")
    b = read_telemetry(tmp_path / "pq" / "telemetry.parquet")
    assert a.sun_time == b.sun_time and a.horizon_time == b.horizon_time
    np.testing.assert_array_equal(a.mag_sensor_nT, b.mag_sensor_nT)
    np.testing.assert_array_equal(a.sun_alpha_deg, b.sun_alpha_deg)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[magnetometer]\nnoise_nt = 5.0\n", "magnetometer.noise_nt"),
        ("[magnetometer]\nnoise_nT = -5.0\n", "magnetometer.noise_nT"),
        ("[truth.torques]\neddy_factor_N_m_s_T2 = 'big'\n", "truth.torques.eddy_factor_N_m_s_T2"),
        ("[orbit]\ninclination_deg = 200.0\n", "orbit.inclination_deg"),
        ("[sensors]\nx = 1\n", "sensors"),
    ],
)
def test_bad_scenario_values_name_the_key(tmp_path, text, key):
    path = tmp_path / "bad.toml"
    path.write_text('[scenario]\nextends = "alexis"\nname = "bad"\n' + text)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_scenario(path)


def test_missing_value_names_the_key(tmp_path):
    text = (load_scenario("alexis").text).replace("noise_nT = 50.0\n", "")
    path = tmp_path / "missing.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"magnetometer\.noise_nT is missing"):
        load_scenario(path)


def test_simulate_command_reports_bad_input_in_one_line(tmp_path, capsys):
    assert main(["simulate", "--scenario", "nowhere", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "no embedded scenario named 'nowhere'" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
    assert main(["simulate", "--duration", "-5", "--out", str(tmp_path / "y")]) == 2
    assert "duration" in capsys.readouterr().err


def test_dropouts_and_ground_orbit_error(tmp_path):
    from attrecon.orbit import load_orbit
    from attrecon.orbit.tle import TleOrbit

    variant = tmp_path / "variant.toml"
    variant.write_text(
        '[scenario]\nextends = "alexis"\nname = "alexis-gaps"\n'
        "[orbit]\nground_along_track_error_km = 5.0\n"
        '[[dropouts]]\nsensor = "mag"\nstart_s = 100.0\nstop_s = 200.0\n'
        '[[dropouts]]\nsensor = "sun"\nstart_s = 50.0\nstop_s = 60.0\n'
    )
    scenario = load_scenario(variant)
    simulate(scenario, tmp_path / "run", duration_s=300.0, seed=4)
    telemetry = read_telemetry(tmp_path / "run" / "telemetry.csv")
    mag_t = telemetry.mag_time.seconds_since(scenario.epoch)
    sun_t = telemetry.sun_time.seconds_since(scenario.epoch)
    assert not np.any((mag_t >= 100.0) & (mag_t <= 200.0)) and len(mag_t) == 301 - 101
    assert not np.any((sun_t >= 50.0) & (sun_t <= 60.0))
    # The ground's element set is 5 km along the track from the truth's.
    truth = TleOrbit.from_text("\n".join(scenario.orbit.tle_lines(scenario.epoch)))
    ground = load_orbit(tmp_path / "run" / "orbit.tle")
    r_truth, _ = truth.state_gcrs(scenario.epoch + np.array([0.0, 150.0]))
    r_ground, _ = ground.state_gcrs(scenario.epoch + np.array([0.0, 150.0]))
    # Mean anomaly shifted by 5 km / a: the osculating distance differs slightly (J2).
    assert np.linalg.norm(r_truth - r_ground, axis=1) == pytest.approx([5.0, 5.0], abs=0.3)


# The truth record and the noise-free telemetry come from the same numbers; written with the
# shortest round-trip digits, they agree to rounding (|B| ~ 5e4 nT, eps ~ 2e-16).
RECORD_ROUNDING_NT = 1e-6
RECORD_ROUNDING_DEG = 1e-9
# Velocity against central differences of the 1 Hz positions: the difference's truncation,
# |r'''| h^2 / 6 ~ 7000 km (1.1e-3 rad/s)^3 / 6 ~ 2e-6 km/s, with room.
VELOCITY_DIFFERENCE_KM_S = 1e-5


def _attitude_matrix(q):
    """A(q) = (w^2 - v.v) I + 2 v v^T - 2 w [v x], per docs/conventions.md: x_b = A x_a."""
    w, v = q[:, 0], q[:, 1:]
    cross = np.zeros((len(q), 3, 3))
    cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    cross -= cross.transpose(0, 2, 1)
    return (
        (w**2 - np.sum(v * v, axis=1))[:, None, None] * np.eye(3)
        + 2 * v[:, :, None] * v[:, None, :]
        - 2 * w[:, None, None] * cross
    )


def test_the_truth_record_rebuilds_the_noise_free_telemetry_without_attrecon(tmp_path):
    """truth.csv holds the orbit, the Sun, the lit fraction and the field in body axes: with
    the truth parameters, plain numpy turns them into the sensors' noise-free readings."""
    import csv

    quiet = tmp_path / "quiet.toml"
    quiet.write_text(
        '[scenario]\nextends = "alexis"\nname = "alexis-quiet"\n'
        "[sun_sensor]\nnoise_deg = 0.0\n[magnetometer]\nnoise_nT = 0.0\n"
    )
    simulate(load_scenario(quiet), tmp_path / "sim", duration_s=300.0, seed=3)
    with (tmp_path / "sim" / "truth.csv").open() as handle:
        truth = {row["time_utc"]: row for row in csv.DictReader(handle)}
    with (tmp_path / "sim" / "telemetry.csv").open() as handle:
        rows = [row for row in csv.DictReader(handle) if row["time_utc"] in truth]
    parameters = json.loads((tmp_path / "sim" / "truth_parameters.json").read_text())

    def column(records, name, axes=("x", "y", "z")):
        return np.array([[float(r[name.format(a)]) for a in axes] for r in records])

    mag = [r for r in rows if r["kind"] == "mag"]
    at_mag = [truth[r["time_utc"]] for r in mag]
    b_body = column(at_mag, "b_{}_body_nT")
    q_mag_body = np.array([parameters["misalignment"]["q_mag_body"]])
    expected = np.einsum("ij,nj->ni", _attitude_matrix(q_mag_body)[0], b_body)
    expected += np.array(parameters["mag_bias_nT"])
    assert len(mag) > 250
    np.testing.assert_allclose(
        column(mag, "mag_{}_nT"), expected, rtol=0.0, atol=RECORD_ROUNDING_NT
    )

    sun = [r for r in rows if r["kind"] == "sun"]
    at_sun = [truth[r["time_utc"]] for r in sun]
    q = column(at_sun, "q_{}_body_gcrs", "wxyz")
    q_sun_body = np.array([parameters["misalignment"]["q_sun_body"]])
    sun_body = np.einsum("nij,nj->ni", _attitude_matrix(q), column(at_sun, "sun_{}_gcrs"))
    s = np.einsum("ij,nj->ni", _attitude_matrix(q_sun_body)[0], sun_body)
    alpha = np.degrees(np.arctan2(s[:, 0], s[:, 2]))
    beta = np.degrees(np.arctan2(s[:, 1], s[:, 2]))
    assert len(sun) > 250
    measured = column(sun, "sun_{}_deg", ("alpha", "beta"))
    np.testing.assert_allclose(measured[:, 0], alpha, rtol=0.0, atol=RECORD_ROUNDING_DEG)
    np.testing.assert_allclose(measured[:, 1], beta, rtol=0.0, atol=RECORD_ROUNDING_DEG)
    lit = np.array([float(r["illuminated_fraction"]) for r in at_sun])
    assert np.all(lit >= load_scenario(quiet).sun_sensor.illumination_threshold)

    records = list(truth.values())
    r, v = column(records, "r_{}_gcrs_km"), column(records, "v_{}_gcrs_km_s")
    np.testing.assert_allclose(
        (r[2:] - r[:-2]) / 2.0, v[1:-1], rtol=0.0, atol=VELOCITY_DIFFERENCE_KM_S
    )
