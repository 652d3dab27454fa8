"""The gyro estimator end to end on short arcs of cubesat-tumble (the simulator's gyro and
photodiodes, the spacecraft file's tables, reconstitute and evaluate), and the refusal of bad
[gyro] and [css] tables."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import attrecon
from attrecon import _core
from attrecon.errors import AttreconWarning, ConfigError
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.telemetry import read_telemetry
from attrecon.times import Time

ROOT = Path(__file__).parent.parent
ARC_S = 900.0
SEED = 3


@pytest.fixture(scope="module")
def tumble(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tumble")
    attrecon.simulate(load_scenario("cubesat-tumble"), folder / "sim", duration_s=ARC_S, seed=SEED)
    attrecon.reconstitute(
        folder / "sim" / "telemetry.csv", folder / "sim" / "orbit.tle", folder / "sol"
    )
    return folder / "sim", folder / "sol"


def test_the_tumble_s_telemetry_holds_gyro_and_photodiode_rows(tumble):
    sim, _ = tumble
    telemetry = read_telemetry(sim / "telemetry.csv")
    knowledge = load_knowledge(sim / "spacecraft.toml")
    assert knowledge.propagation == "gyro"
    assert len(telemetry.gyro_time) == int(ARC_S * knowledge.gyro.rate_hz) + 1
    diodes = len(knowledge.css.normals_body)
    assert len(telemetry.css_time) == diodes * (int(ARC_S * knowledge.css.rate_hz) + 1)
    # Tens of deg/s, as the scenario says.
    rate_deg_s = np.degrees(np.linalg.norm(telemetry.gyro_rad_s, axis=1))
    assert 30.0 < np.median(rate_deg_s) < 80.0


def test_a_quiet_gyro_reads_its_matrix_times_the_truth_s_rate_plus_its_bias(tmp_path):
    quiet = tmp_path / "quiet.toml"
    quiet.write_text(
        '[scenario]\nextends = "cubesat-tumble"\nname = "quiet"\n'
        "[gyro]\nnoise_rad_s = 0.0\n"
        "[truth.gyro]\nbias_random_walk_rad_s_per_sqrt_s = 0.0\n"
    )
    attrecon.simulate(load_scenario(quiet), tmp_path / "sim", duration_s=60.0, seed=SEED)
    truth = json.loads((tmp_path / "sim" / "truth_parameters.json").read_text())["gyro"]
    with (tmp_path / "sim" / "truth.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    omega = np.array([[float(r[f"omega_{a}_body_rad_s"]) for a in "xyz"] for r in rows])
    telemetry = read_telemetry(tmp_path / "sim" / "telemetry.csv")
    whole = telemetry.gyro_time.seconds_since(telemetry.gyro_time[0])
    at_truth = np.isin(np.round(whole, 6), np.arange(len(rows), dtype=float))
    expected = omega @ np.array(truth["matrix_M"]).T + np.array(truth["initial_bias_rad_s"])
    np.testing.assert_allclose(telemetry.gyro_rad_s[at_truth], expected, rtol=0, atol=1e-12)


def test_the_gyro_estimator_meets_its_accuracy_and_finds_the_bias(tumble):
    sim, sol = tumble
    figures = evaluate(Solution.load(sol), Truth.load(sim), after_s=0.0)
    # One degree rms over the whole arc from the start; the sigmas hold the error.
    assert figures["attitude_error_deg"]["rms"] < 1.0
    assert figures["nees_mean"] < 6.0
    assert np.all(np.abs(figures["gyro_bias_error_sigmas"]) < 4.0)
    assert np.all(np.abs(figures["mag_bias_error_sigmas"]) < 4.0)
    summary = json.loads((sol / "summary.json").read_text())
    assert summary["estimator"] == "gyro"
    for sensor in ("mag", "css"):
        m = summary["measurements"][sensor]
        assert m["used"] == m["blocks"] > 0
        assert 0.3 < m["nis_per_dof_mean"] < 3.0
    assert summary["final"]["b_gyro_x_rad_s"]["sigma"] > 0.0


def test_the_smoother_is_better_than_the_filter_and_the_residuals_name_each_diode(tumble):
    sim, sol = tumble
    truth = Truth.load(sim)
    smoothed = evaluate(Solution.load(sol), truth, after_s=0.0)["attitude_error_deg"]["rms"]
    filtered = evaluate(
        Solution.load(sol, "attitude_filter.csv"), truth, after_s=0.0, final_key="filter_final"
    )["attitude_error_deg"]["rms"]
    assert smoothed < filtered
    with (sol / "residuals.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert {r["sensor"] for r in rows} == {"mag", "css"}
    # Each row carries its block's NIS: a magnetometer block has three rows, a photodiode
    # block one per diode.
    assert {int(r["nis_dof"]) for r in rows if r["sensor"] == "mag"} == {3}
    assert {int(r["nis_dof"]) for r in rows if r["sensor"] == "css"} == {6}
    nis = np.array([float(r["nis"]) for r in rows if r["sensor"] == "mag"])
    summary = json.loads((sol / "summary.json").read_text())
    # Each block's NIS appears on each of its three rows.
    assert np.isclose(nis.mean() / 3.0, summary["measurements"]["mag"]["nis_per_dof_mean"])
    assert {r["component"] for r in rows if r["sensor"] == "css"} == {
        f"diode_{d}" for d in range(1, 7)
    }


def test_the_start_from_the_field_alone_finds_the_attitude(tumble, tmp_path):
    """Without the photodiodes the angle about the field is searched over the first 45 min."""
    sim, _ = tumble
    text = (
        (sim / "spacecraft.toml")
        .read_text()
        .replace("[css]\navailable = true", "[css]\navailable = false")
    )
    spacecraft = tmp_path / "spacecraft.toml"
    spacecraft.write_text(text)
    attrecon.reconstitute(
        sim / "telemetry.csv", sim / "orbit.tle", tmp_path / "sol", spacecraft_path=spacecraft
    )
    summary = json.loads((tmp_path / "sol" / "summary.json").read_text())
    assert summary["start"]["method"].startswith("field direction")
    # The angle chosen fits clearly better than the grid's other local minima, if any.
    rival = summary["start"]["rival_cost"]
    assert rival is None or summary["start"]["cost"] < 0.9 * rival
    # The spacecraft file differs from the simulation's (its photodiodes off): evaluate says so.
    with pytest.warns(AttreconWarning, match="differs from the spacecraft file"):
        figures = evaluate(Solution.load(tmp_path / "sol"), Truth.load(sim), after_s=300.0)
    assert figures["attitude_error_deg"]["rms"] < 1.5


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("[gyro]\nnoise_rad_s = 1e-3\n", r"gyro\.rate_hz is missing"),
        (
            "[css]\nrate_hz = 1.0\nnormals_body = [[1.0, 1.0, 0.0]]\nscale_mA = 1.0\n"
            "noise_mA = 0.01\n",
            r"css\.normals_body row 1 is not a unit vector",
        ),
        (
            "[css]\nrate_hz = 1.0\nnormals_body = [[1.0, 0.0, 0.0]]\nscale_mA = [1.0, 2.0]\n"
            "noise_mA = 0.01\n",
            r"css\.scale_mA should be a positive number or one for each of the 1 diodes",
        ),
        ("[ground]\npropagation = 'gyro'\n", r"needs a \[gyro\] table with available = true"),
        ("[gyro]\nrate_hz = 1.0\nnoise_rad_s = 0.0\n", r"gyro\.noise_rad_s = 0\.0"),
    ],
)
def test_bad_gyro_and_photodiode_tables_are_refused_by_name(tmp_path, table, message):
    text = (ROOT / "examples" / "suchai3_spacecraft.toml").read_text()
    path = tmp_path / "spacecraft.toml"
    path.write_text(text + "\n" + table)
    with pytest.raises(ConfigError, match=message):
        load_knowledge(path)


def test_a_tumble_and_a_spin_exclude_each_other(tmp_path):
    path = tmp_path / "both.toml"
    path.write_text(
        '[scenario]\nextends = "cubesat-tumble"\nname = "both"\n'
        "[truth.spacecraft]\nspin_period_s = 50.0\n"
    )
    with pytest.raises(ConfigError, match="exclude each other"):
        load_scenario(path)


def test_the_sun_vector_the_start_uses_is_the_photodiodes_least_squares(tumble):
    sim, sol = tumble
    summary = json.loads((sol / "summary.json").read_text())
    assert summary["start"]["method"].startswith("TRIAD")
    truth = Truth.load(sim)
    start = Time.from_utc(summary["start"]["time_utc"])
    k = int(np.argmin(np.abs(truth.times.tai_ns - start.tai_ns)))
    error = _core.quat_angle_deg(np.array(summary["start"]["q_body_gcrs"]), truth.q_body_gcrs[k])
    # The photodiodes' sun vector carries the albedo the start does not remove: degrees.
    assert error < 20.0
