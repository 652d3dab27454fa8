"""Reconstitution end to end on short simulated arcs: the closed loop with a perfect model,
consistency over seeds, the separation from the truth, every scenario, and bad telemetry."""

import json
import subprocess
import sys
from functools import partial

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
import pytest

from attrecon.cli import main
from attrecon.errors import AttreconError, ConfigError
from attrecon.pipeline import reconstitute
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution, read_table
from attrecon.scenario import load_scenario
from attrecon.simulation.run import simulate
from attrecon.times import Time

# The truth the filter models exactly: no inertia error, no unmodelled torque, no
# misalignment, bias, field error or CO2 variation. The ground knows it (no model-error noise).
PERFECT = """
[scenario]
extends = "alexis"
name = "alexis-perfect"
[truth.spacecraft]
inertia_error_fraction = 0.0
[truth.torques]
residual_dipole_body_A_m2 = [0.0, 0.0, 0.0]
drag_coefficient = 0.0
srp_windmill_torque_N_m = 0.0
[truth.sun_sensor]
misalignment_deg = 0.0
[truth.magnetometer]
bias_nT = [0.0, 0.0, 0.0]
misalignment_deg = 0.0
field_error_rms_nT = 0.0
[truth.horizon_sensor]
misalignment_deg = 0.0
co2_height_latitude_variation_km = 0.0
[ground]
field_model_error_nT = 0.0
co2_height_error_km = 0.0
"""
NOISE_FREE = """
[sun_sensor]
noise_deg = 0.0
[magnetometer]
noise_nT = 0.0
[horizon_sensor]
timing_noise_s = 0.0
"""
# The closed loop with noise-free data and a perfect model must converge below this.
CLOSED_LOOP_ERROR_DEG = 1e-4
# Two-sided 95 % bounds of the mean of 20 chi-square(3) values: chi2(60) quantiles / 20.
NEES_BOUNDS_20_SEEDS = (40.48 / 20, 83.30 / 20)


def _scenario(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_scenario(path)


def _perfect_knowledge(spacecraft, noise_floor: bool) -> None:
    """Edit a spacecraft file to the knowledge a perfect model implies: mountings known (a
    rotation common to all sensors is otherwise pinned only slowly, by the dynamics), no
    unmodelled torque to follow, and for noise-free data a small positive sigma."""
    replace = {f"{s}_misalignment_prior_deg": "0.001" for s in ("mag", "sun", "hor")}
    replace["disturbance_torque_random_walk_N_m_per_sqrt_s"] = "1e-10"
    if noise_floor:
        replace.update(noise_deg="0.001", noise_nT="1.0", timing_noise_s="0.0001")
    lines = []
    for line in spacecraft.read_text().splitlines():
        key = line.split(" = ")[0]
        lines.append(f"{key} = {replace[key]}" if key in replace else line)
    spacecraft.write_text("\n".join(lines) + "\n")


def test_closed_loop_with_a_perfect_model_converges(tmp_path, short_arc):
    scenario = _scenario(tmp_path, PERFECT.replace("[ground]", NOISE_FREE + "[ground]"))
    solution, truth = short_arc(
        scenario, 1800.0, seed=1, edit_spacecraft=partial(_perfect_knowledge, noise_floor=True)
    )
    metrics = evaluate(solution, truth, after_s=1200.0)
    assert metrics["attitude_error_deg"]["max"] < CLOSED_LOOP_ERROR_DEG


def test_nees_is_consistent_over_twenty_seeds(tmp_path, short_arc):
    scenario = _scenario(tmp_path, PERFECT)
    values = []
    for seed in range(1, 21):
        solution, truth = short_arc(
            scenario,
            400.0,
            seed,
            name=f"s{seed}",
            edit_spacecraft=partial(_perfect_knowledge, noise_floor=False),
        )
        # NEES at one epoch per seed (the last), so the 20 values are independent.
        metrics = evaluate(solution, truth, after_s=solution.t_s[-1] - 1.0)
        values.append(metrics["nees_mean"])
    low, high = NEES_BOUNDS_20_SEEDS
    assert low <= np.mean(values) <= high, values


# An inertia error the filter must not invent: two sigma of its own. With the disturbance
# torque acting through the estimated inertia, the walk drove the diagonal 3.3 sigma (5 %)
# along its unobservable common scale over these two orbits.
INERTIA_SCALE_BOUND_SIGMAS = 2.0


def test_the_inertia_scale_does_not_drift_with_the_torque_walk(tmp_path, short_arc):
    """The truth's inertia is the nominal and no unmodelled torque acts; the ground opens the
    inertia prior to 3 % and keeps its torque walk. The inertia's overall scale is seen by no
    measurement, so the filter's diagonal must stay where the prior put it."""
    text = PERFECT.replace("[ground]", "[ground]\ninertia_prior_fraction = 0.03")
    # The momentum along body +z: a wobble of 1.7 deg about the major axis, the geometry the
    # bound was set on.
    text = text.replace(
        "[truth.spacecraft]",
        '[truth.spacecraft]\nnutation_half_cone_deg = 0.0\nnutation_axis = "body_z"',
    )
    solution, truth = short_arc(_scenario(tmp_path, text), 11_963.0, seed=4)
    nominal = load_scenario("alexis").spacecraft.inertia_kg_m2
    for axis, element in (("xx", (0, 0)), ("yy", (1, 1)), ("zz", (2, 2))):
        name = f"d_inertia_{axis}_body_kg_m2"
        true_error = (np.array(truth.parameters["inertia_kg_m2"]) - nominal)[element]
        error = solution.parameters[name][-1] - true_error
        sigma = solution.parameters[f"sigma_{name}"][-1]
        assert abs(error) < INERTIA_SCALE_BOUND_SIGMAS * sigma, (axis, error, sigma)


def test_the_estimator_needs_no_truth_and_refuses_it(tmp_path):
    scenario = load_scenario("alexis")
    simulate(scenario, tmp_path / "sim", duration_s=200.0, seed=3)
    ground = tmp_path / "ground"
    ground.mkdir()
    for name in ("telemetry.csv", "orbit.tle", "spacecraft.toml"):
        (ground / name).write_bytes((tmp_path / "sim" / name).read_bytes())
    reconstitute(ground / "telemetry.csv", ground / "orbit.tle", tmp_path / "rec", smooth=False)
    assert (tmp_path / "rec" / "attitude.csv").is_file()
    bad = ground / "spacecraft.toml"
    bad.write_text(bad.read_text() + "\n[truth.magnetometer]\nbias_nT = [1.0, 2.0, 3.0]\n")
    with pytest.raises(ConfigError, match="truth"):
        reconstitute(
            ground / "telemetry.csv", ground / "orbit.tle", tmp_path / "rec2", smooth=False
        )
    # The estimation code does not even import the simulator.
    code = (
        "import sys, attrecon.pipeline, attrecon.products.evaluate; "
        "print(any(m.startswith('attrecon.simulation') for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("name", ["alexis-no-mag", "alexis-dawn-dusk", "alexis-coils"])
def test_variant_scenarios_run_end_to_end(short_arc, name):
    duration = 1500.0 if name == "alexis-coils" else 600.0
    solution, truth = short_arc(load_scenario(name), duration, seed=2)
    metrics = evaluate(solution, truth, after_s=300.0)
    assert np.isfinite(metrics["attitude_error_deg"]["rms"])
    if name == "alexis-no-mag":
        assert solution.summary["start"]["method"].startswith("sun + nadir")
        assert solution.summary["measurements"]["mag"]["available"] == 0


def test_bad_telemetry_rows_are_counted_and_the_run_goes_on(tmp_path):
    scenario = load_scenario("alexis")
    simulate(scenario, tmp_path / "sim", duration_s=300.0, seed=4)
    lines = (tmp_path / "sim" / "telemetry.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    mag_rows = [r for r in rows if ",mag," in r]
    corrupt = [
        "garbage,that,is,not,a,row",
        mag_rows[10].replace(mag_rows[10].split(",")[4], "nan"),
        mag_rows[20],  # duplicate
        "not-a-time,sun,0.1,0.2,,,,,,,",
    ]
    shuffled = rows[:50] + rows[60:80] + rows[50:60] + rows[80:]  # out of order
    (tmp_path / "bad.csv").write_text("\n".join([header, *shuffled, *corrupt]) + "\n")
    code = main(
        [
            "reconstitute",
            str(tmp_path / "bad.csv"),
            "--orbit",
            str(tmp_path / "sim" / "orbit.tle"),
            "--spacecraft",
            str(tmp_path / "sim" / "spacecraft.toml"),
            "--out",
            str(tmp_path / "rec"),
        ]
    )
    assert code == 0
    summary = json.loads((tmp_path / "rec" / "summary.json").read_text())
    dropped = summary["telemetry_rows_rejected"]
    assert dropped["unreadable row (wrong number of fields)"] == 1
    assert dropped["unreadable time"] == 1
    assert dropped["mag: duplicate time"] == 1
    assert sum(v for k, v in dropped.items() if k.startswith("mag: component")) == 1
    assert summary["telemetry_rows_reordered"] > 0


def _time_text(path):
    """The time_utc column as written (the CSV reader would make timestamps of it)."""
    if path.suffix == ".parquet":
        return read_table(path)["time_utc"]
    options = pa_csv.ConvertOptions(column_types={"time_utc": pa.string()})
    return pa_csv.read_csv(path, convert_options=options)["time_utc"].to_numpy(False)


def test_the_products_agree_on_their_epochs_and_the_record_is_freed(tmp_path):
    simulate(load_scenario("alexis"), tmp_path / "sim", duration_s=300.0, seed=6)
    run = reconstitute(tmp_path / "sim" / "telemetry.csv", tmp_path / "sim" / "orbit.tle", tmp_path)
    # The smoother's input, the largest thing a run holds, is gone once it is smoothed, and
    # the residual columns once they are written.
    assert not run.filter_result.has_record
    assert run.residuals is None
    epoch = Time.from_utc(json.loads((tmp_path / "summary.json").read_text())["epoch_utc"])
    t_s = read_table(tmp_path / "attitude.csv")["t_s"]
    stamps = (epoch + t_s).utc_iso(6)
    for name in ("attitude.csv", "attitude.parquet", "attitude_filter.csv"):
        np.testing.assert_array_equal(_time_text(tmp_path / name), stamps)
    # The parameters every 10 s (the default parameter_step_s) on the 1 s output epochs, with
    # the first and the last epoch.
    every_10_s = (np.round(t_s) % 10 == 0) | (np.arange(len(t_s)) % (len(t_s) - 1) == 0)
    np.testing.assert_array_equal(_time_text(tmp_path / "parameters.csv"), stamps[every_10_s])
    aem = (tmp_path / "attitude.aem").read_text().split("DATA_START\n")[1].splitlines()[:-1]
    assert [line.split()[0] for line in aem] == [s.rstrip("Z") for s in stamps]
    residuals = read_table(tmp_path / "residuals.csv")
    np.testing.assert_array_equal(
        _time_text(tmp_path / "residuals.csv"), (epoch + residuals["t_s"]).utc_iso(6)
    )
    kinds = set(zip(residuals["sensor"], residuals["component"], residuals["unit"], strict=True))
    assert {("sun", "alpha", "deg"), ("mag", "z", "nT"), ("horizon", "g", "deg")} <= kinds
    assert kinds <= {
        *(("sun", c, "deg") for c in ("alpha", "beta")),
        *(("mag", c, "nT") for c in "xyz"),
        ("horizon", "g", "deg"),
    }
    # An empty reason column reads back as nulls.
    assert all(not reason for reason in residuals["reason"][residuals["used"]])


def test_unusable_telemetry_is_a_clear_error_and_writes_nothing(tmp_path, capsys):
    simulate(load_scenario("alexis"), tmp_path / "sim", duration_s=100.0, seed=5)
    lines = (tmp_path / "sim" / "telemetry.csv").read_text().splitlines()
    only_coils = tmp_path / "useless.csv"
    only_coils.write_text(
        "\n".join([lines[0], "junk", "1993-07-15T00:00:00Z,star,,,,,,,,,"]) + "\n"
    )
    args = [
        "reconstitute",
        str(only_coils),
        "--orbit",
        str(tmp_path / "sim" / "orbit.tle"),
        "--spacecraft",
        str(tmp_path / "sim" / "spacecraft.toml"),
        "--out",
        str(tmp_path / "rec"),
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "no usable measurement" in err and "Traceback" not in err
    assert not (tmp_path / "rec").exists()
    # Magnetometer data only: no deterministic start, said in one line.
    mag_only = tmp_path / "mag.csv"
    mag_only.write_text("\n".join([lines[0], *[r for r in lines[1:] if ",mag," in r]]) + "\n")
    args[1] = str(mag_only)
    assert main(args) == 2
    assert "no deterministic start" in capsys.readouterr().err
    assert not (tmp_path / "rec").exists()


def test_missing_spacecraft_file_is_named(tmp_path):
    with pytest.raises(AttreconError, match="spacecraft"):
        reconstitute(tmp_path / "t.csv", tmp_path / "o.tle", tmp_path / "rec")


#: Without the sun sensor the attitude rests on the magnetometer and the limb: one orbit of
#: alexis, seeds 1 - 5, gives 0.11 - 0.21 deg rms smoothed (build ee06a7f); the bound leaves
#: room for another seed's sky, and is far below a lost filter's tens of degrees.
NO_SUN_RMS_DEG = 0.35


@pytest.mark.parametrize("seed", [1, 3])
def test_without_the_sun_the_start_takes_the_field_and_the_limb(tmp_path, seed):
    # The sun sensor disabled in the ground's spacecraft file: the start finds the spin axis
    # from the field's turn and the horizon crossings, within the attitude prior (3 deg), and
    # the arc is consistent.
    sim = tmp_path / "sim"
    simulate(load_scenario("alexis"), sim, duration_s=5981.0, seed=seed)
    spacecraft = sim / "spacecraft.toml"
    text = spacecraft.read_text()
    spacecraft.write_text(
        text.replace("[sun_sensor]\navailable = true", "[sun_sensor]\navailable = false", 1)
    )
    reconstitute(sim / "telemetry.csv", sim / "orbit.tle", tmp_path / "rec")
    summary = json.loads((tmp_path / "rec" / "summary.json").read_text())
    assert summary["start"]["method"].startswith("spin axis from the field and horizon crossings")
    assert summary["measurements"]["sun"]["available"] == 0
    metrics = evaluate(Solution.load(tmp_path / "rec"), Truth.load(sim))
    assert metrics["init_error_deg"] < 3.0
    assert metrics["attitude_error_deg"]["rms"] < NO_SUN_RMS_DEG
    assert metrics["fraction_outside_3sigma"] <= 0.01
    assert summary["fault_handling"]["restarts"] == []


def test_without_the_sun_a_fault_in_the_first_window_leaves_the_start_to_the_next(tmp_path):
    # The magnetometer's x axis stuck for the first 400 s: that window's fix fails the limb's
    # test (or its cones), and the start takes a window after the fault.
    sim = tmp_path / "sim"
    simulate(load_scenario("alexis"), sim, duration_s=3600.0, seed=1)
    spacecraft = sim / "spacecraft.toml"
    text = spacecraft.read_text()
    spacecraft.write_text(
        text.replace("[sun_sensor]\navailable = true", "[sun_sensor]\navailable = false", 1)
    )
    table = pa_csv.read_csv(
        sim / "telemetry.csv",
        convert_options=pa_csv.ConvertOptions(
            strings_can_be_null=True,
            column_types={"time_utc": pa.string(), "horizon_edge": pa.string()},
        ),
    )
    t_s = Time.from_utc(table.column("time_utc").to_numpy(zero_copy_only=False).astype(str))
    t_s = t_s.seconds_since(t_s[0])
    kind = table.column("kind").to_numpy(zero_copy_only=False).astype(str)
    x = table.column("mag_x_nT").to_numpy(zero_copy_only=False).astype(float)
    stuck = (kind == "mag") & (t_s < 400.0)
    x = np.where(stuck, x[np.flatnonzero(stuck)[0]], x)
    index = table.schema.get_field_index("mag_x_nT")
    table = table.set_column(index, "mag_x_nT", pa.array(x, mask=np.isnan(x)))
    pa_csv.write_csv(table, sim / "telemetry.csv")
    reconstitute(sim / "telemetry.csv", sim / "orbit.tle", tmp_path / "rec")
    summary = json.loads((tmp_path / "rec" / "summary.json").read_text())
    assert summary["start"]["method"].startswith("spin axis from the field and horizon crossings")
    assert summary["start"]["t_s"] >= 300.0
    metrics = evaluate(Solution.load(tmp_path / "rec"), Truth.load(sim))
    assert metrics["init_error_deg"] < 3.0
    assert metrics["attitude_error_deg"]["rms"] < NO_SUN_RMS_DEG
