"""Attitude-independent magnetometer calibration (attrecon.calibration.magnetometer).

The readings are made here from attrecon's own IGRF-14 along a real orbit (SUCHAI-3's element
set, tests/authorities/tle-history) with a tumbling attitude and a known hard- and soft-iron
error: B_raw = (I + D)^-1 (B_true + b) + noise.
"""

from pathlib import Path

import numpy as np
import pytest

from attrecon import _core, cli, frames, toml_writer
from attrecon.calibration.magnetometer import (
    PARAMETER_NAMES,
    MagnetometerCalibration,
    calibrate,
    calibration_toml,
    fit_calibration,
    model_field_magnitude_nT,
)
from attrecon.environment import magfield
from attrecon.errors import CalibrationError, ConfigError
from attrecon.orbit import TleOrbit
from attrecon.rotations import from_rotation_vector
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import spacecraft_knowledge
from attrecon.telemetry import Telemetry, read_telemetry, write_telemetry

AUTHORITIES = Path(__file__).parent / "authorities"
TLE = AUTHORITIES / "tle-history" / "sat000052191.txt"
#: One element set of September 2023 (a 97.4 deg, 500 km orbit).
SET_LINE = 1681

#: The error to recover: a hard-iron bias of 100 000 nT, scale errors of 10 % and axes
#: 2 deg from orthogonal (the angle between raw axes i and j is 90 deg - 2 D_ij rad).
TRUE_BIAS_NT = 1.0e5 * np.array([0.6, -0.7, 0.4]) / np.linalg.norm([0.6, -0.7, 0.4])
NON_ORTHOGONALITY_D = np.radians(2.0) / 2.0
TRUE_D = np.array(
    [
        [0.10, NON_ORTHOGONALITY_D, -NON_ORTHOGONALITY_D],
        [NON_ORTHOGONALITY_D, -0.10, NON_ORTHOGONALITY_D],
        [-NON_ORTHOGONALITY_D, NON_ORTHOGONALITY_D, 0.10],
    ]
)
NOISE_NT = 20.0
#: A correct fit lands within 3 of its own sigmas of the truth; and, for this error and an
#: orbit of readings, within 1 % in scale and 200 nT in bias.
WITHIN_SIGMAS = 3.0
SCALE_TOLERANCE = 0.01
BIAS_TOLERANCE_NT = 200.0


def _orbit() -> TleOrbit:
    lines = TLE.read_text().splitlines()[SET_LINE - 1 : SET_LINE + 1]
    return TleOrbit.from_text("\n".join(lines))


def _field_gcrs_nT(orbit, times):
    r, _ = orbit.state_gcrs(times)
    m = frames.gcrs_to_itrs_matrix(times)
    b_itrs = magfield.field_itrs_nT(np.einsum("nij,nj->ni", m, r), times.decimal_year())
    return np.einsum("nji,nj->ni", m, b_itrs)


def _readings(count, step_s, noise_nT, seed, tumble_rad=0.3, spin_axis=None):
    """Raw readings and |H| over ``count`` samples; the attitude tumbles (a random walk of
    its rotation vector) or spins about a fixed sensor axis."""
    orbit = _orbit()
    times = orbit.element_sets[0].epoch + step_s * np.arange(count)
    b_gcrs = _field_gcrs_nT(orbit, times)
    rng = np.random.default_rng(seed)
    if spin_axis is None:
        rotation = np.cumsum(rng.normal(0.0, tumble_rad, (count, 3)), axis=0)
    else:
        rotation = np.outer(np.radians(50.0) * step_s * np.arange(count), spin_axis)
    h_sensor = _core.quat_rotate(from_rotation_vector(rotation), b_gcrs)
    raw = np.linalg.solve(np.eye(3) + TRUE_D, (h_sensor + TRUE_BIAS_NT).T).T
    raw = raw + rng.normal(0.0, noise_nT, raw.shape)
    return raw, np.linalg.norm(b_gcrs, axis=1), times


def _true_parameters():
    d = TRUE_D
    return np.array([*TRUE_BIAS_NT, d[0, 0], d[1, 1], d[2, 2], d[0, 1], d[0, 2], d[1, 2]])


def _fitted_parameters(fit):
    c = fit.calibration
    d = c.d
    return np.array([*c.bias_nT, d[0, 0], d[1, 1], d[2, 2], d[0, 1], d[0, 2], d[1, 2]])


def test_the_truth_is_recovered_within_three_sigma_one_percent_and_200_nT():
    raw, field, _ = _readings(3000, 2.0, NOISE_NT, seed=7)
    fit = calibrate(raw, field, NOISE_NT)
    assert fit.model == "full"
    error = _fitted_parameters(fit) - _true_parameters()
    assert np.all(np.abs(error) <= WITHIN_SIGMAS * fit.sigma), dict(
        zip(PARAMETER_NAMES, error / fit.sigma, strict=True)
    )
    assert np.all(np.abs(np.diag(fit.calibration.d - TRUE_D)) <= SCALE_TOLERANCE)
    assert np.all(np.abs(error[:3]) <= BIAS_TOLERANCE_NT)
    # The residuals are the noise: chi-square per degree of freedom 1 within 4 of its
    # sigmas sqrt(2 / N), and |B| calibrated to about the noise.
    assert abs(fit.variance_factor - 1.0) <= 4.0 * np.sqrt(2.0 / len(raw))
    assert fit.rms_residual_nT == pytest.approx(NOISE_NT, rel=0.1)


#: Noise-free readings of 1e5 nT: what is left is rounding in |B|^2 (1e-16 relative),
#: amplified by the problem's condition.
MACHINE_TOLERANCE = 1e-12


def test_noise_free_readings_give_the_truth_to_machine_precision():
    raw, field, _ = _readings(500, 10.0, 0.0, seed=3)
    # A stated noise far below the rounding of the readings: the weights only.
    fit = fit_calibration(raw, field, noise_nT=1e-6, model="full")
    assert np.all(np.abs(fit.calibration.bias_nT - TRUE_BIAS_NT) <= MACHINE_TOLERANCE * 1e5), (
        fit.calibration.bias_nT - TRUE_BIAS_NT
    )
    assert np.all(np.abs(fit.calibration.d - TRUE_D) <= MACHINE_TOLERANCE)
    calibrated = np.linalg.norm(fit.calibration.apply(raw), axis=1)
    assert np.all(np.abs(calibrated - field) <= MACHINE_TOLERANCE * field)


def test_readings_along_one_direction_cannot_determine_a_calibration():
    _, field, _ = _readings(200, 10.0, 0.0, seed=1)
    # The field always along the sensor's x: only b_x and d_xx are seen, and not apart.
    raw = np.outer(field, [1.0, 0.0, 0.0]) + TRUE_BIAS_NT
    for model in ("full", "diagonal", "bias"):
        with pytest.raises(CalibrationError, match="cannot determine"):
            fit_calibration(raw, field, NOISE_NT, model)
    with pytest.raises(CalibrationError, match="no calibration model is determined"):
        calibrate(raw, field, NOISE_NT)


def test_fewer_readings_than_parameters_is_a_clear_error():
    raw, field, _ = _readings(9, 10.0, NOISE_NT, seed=1)
    with pytest.raises(CalibrationError, match="9 readings cannot determine the 9 parameters"):
        fit_calibration(raw, field, NOISE_NT, "full")


def test_a_short_spin_about_one_axis_falls_back_to_the_bias_and_says_why():
    # 90 s of a spin about sensor z: z's component barely changes, so d_zz, d_xz, d_yz and
    # b_z cannot be told apart; the scale matrix is not determined to 1 %.
    raw, field, _ = _readings(90, 1.0, NOISE_NT, seed=2, spin_axis=[0.0, 0.0, 1.0])
    fit = calibrate(raw, field, NOISE_NT)
    assert fit.model == "bias"
    assert fit.reason.startswith("full: ") and "; diagonal: " in fit.reason
    assert fit.reason.endswith("bias: kept, the bias alone")
    with pytest.raises(CalibrationError, match="cannot determine the full model"):
        fit_calibration(raw, field, NOISE_NT, "full")


def test_model_field_magnitude_is_igrf_along_the_orbit():
    orbit = _orbit()
    times = orbit.element_sets[0].epoch + np.array([0.0, 600.0, 1200.0])
    expected = np.linalg.norm(_field_gcrs_nT(orbit, times), axis=1)
    np.testing.assert_allclose(model_field_magnitude_nT(orbit, times), expected, rtol=1e-14)


# ---- the spacecraft file and the telemetry reader -------------------------------------------


def _spacecraft_file(tmp_path, extra: str = "", raw_range=None) -> Path:
    knowledge = spacecraft_knowledge(load_scenario("alexis"))
    if raw_range is not None:
        knowledge["magnetometer"]["raw_field_range_nT"] = raw_range
    path = tmp_path / "spacecraft.toml"
    path.write_text(toml_writer.dumps(knowledge) + extra)
    return path


def test_the_calibration_file_appended_to_the_spacecraft_file_is_read_back(tmp_path):
    raw, field, _ = _readings(600, 10.0, NOISE_NT, seed=5)
    fit = calibrate(raw, field, NOISE_NT)
    text = calibration_toml(fit, {"telemetry": "t.csv", "span_utc": ["a", "b"]})
    knowledge = load_knowledge(_spacecraft_file(tmp_path, "\n" + text, [0.0, 2.5e5]))
    read = knowledge.magnetometer.calibration
    assert read.model == fit.model
    # Written with 10 significant digits.
    np.testing.assert_allclose(read.bias_nT, fit.calibration.bias_nT, rtol=1e-9)
    np.testing.assert_allclose(read.d, fit.calibration.d, rtol=1e-9, atol=1e-12)
    assert knowledge.magnetometer.raw_field_range_nT == (0.0, 2.5e5)


def test_the_reader_applies_the_raw_range_then_the_calibration(tmp_path):
    raw, _, times = _readings(50, 10.0, NOISE_NT, seed=4)
    telemetry = Telemetry.empty()
    telemetry.mag_time, telemetry.mag_sensor_nT = times, raw
    path = tmp_path / "telemetry.csv"
    write_telemetry(path, telemetry)
    # The default range drops every reading above 100 000 nT, as before.
    above = int(np.sum(np.linalg.norm(raw, axis=1) >= 1e5))
    assert above > 0
    default = read_telemetry(path)
    assert len(default.mag_time) == len(raw) - above
    assert default.rejected == {
        "mag: component missing, not a number or |B| beyond 100000 nT": above
    }
    calibration = MagnetometerCalibration(TRUE_BIAS_NT, TRUE_D)
    widened = read_telemetry(path, (1e4, 3e5), calibration)
    assert len(widened.mag_time) == len(raw)
    np.testing.assert_allclose(widened.mag_sensor_nT, calibration.apply(raw), rtol=1e-12)
    narrow = read_telemetry(path, (1.3e5, 3e5))
    assert sum(narrow.rejected.values()) == int(np.sum(np.linalg.norm(raw, axis=1) < 1.3e5))
    assert "outside 130000 .. 300000 nT" in next(iter(narrow.rejected))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("raw_range", "lowest < highest"),
        ("[magnetometer.calibration]\nmodel = 'full'\nbias_nT = [1.0, 2.0, 3.0]\n", "d is"),
        (
            "[magnetometer.calibration]\nmodel = 'full'\nbias_nT = [1.0, 2.0, 3.0]\n"
            "d = [[0.0, 0.1, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\n",
            "symmetric",
        ),
        (
            "[magnetometer.calibration]\nmodel = 'bias'\nbias_nT = [1.0, 2.0, 3.0]\n"
            "d = [[0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\n",
            "does not fit",
        ),
        (
            "[magnetometer.calibration]\nmodel = 'bias'\nbias_nT = [1.0, 2.0, 3.0]\n"
            "d = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\nscale = 1.0\n",
            "unknown key magnetometer.calibration.scale",
        ),
    ],
)
def test_a_bad_calibration_or_range_names_the_key(tmp_path, extra, message):
    if extra == "raw_range":
        path = _spacecraft_file(tmp_path, raw_range=[5e5, 1e5])
    else:
        path = _spacecraft_file(tmp_path, "\n" + extra)
    with pytest.raises(ConfigError, match=message):
        load_knowledge(path)


# ---- the command ----------------------------------------------------------------------------


def _telemetry_folder(tmp_path, raw, times) -> Path:
    telemetry = Telemetry.empty()
    telemetry.mag_time, telemetry.mag_sensor_nT = times, raw
    write_telemetry(tmp_path / "telemetry.csv", telemetry)
    _spacecraft_file(tmp_path, raw_range=[0.0, 3e5])
    lines = TLE.read_text().splitlines()[SET_LINE - 1 : SET_LINE + 1]
    (tmp_path / "orbit.tle").write_text("\n".join(lines) + "\n")
    return tmp_path


def test_calibrate_mag_writes_a_calibration_the_spacecraft_file_takes(tmp_path, capsys):
    raw, _, times = _readings(1500, 4.0, NOISE_NT, seed=11)
    folder = _telemetry_folder(tmp_path, raw, times)
    out = folder / "mag_calibration.toml"
    status = cli.main(
        [
            "calibrate-mag",
            str(folder / "telemetry.csv"),
            "--orbit",
            str(folder / "orbit.tle"),
            "--noise-nT",
            str(NOISE_NT),
            "--residuals",
            str(folder / "residuals.csv"),
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert "model     full" in printed
    spacecraft = folder / "spacecraft.toml"
    spacecraft.write_text(spacecraft.read_text() + "\n" + out.read_text())
    calibration = load_knowledge(spacecraft).magnetometer.calibration
    assert np.all(np.abs(calibration.bias_nT - TRUE_BIAS_NT) <= BIAS_TOLERANCE_NT)
    header = (folder / "residuals.csv").read_text().splitlines()[0]
    assert header.startswith("time_utc,raw_magnitude_nT,calibrated_magnitude_nT")


def test_calibrate_mag_on_degenerate_data_exits_with_one_line(tmp_path, capsys):
    _, field, times = _readings(200, 10.0, 0.0, seed=1)
    raw = np.outer(field, [1.0, 0.0, 0.0]) + TRUE_BIAS_NT
    folder = _telemetry_folder(tmp_path, raw, times)
    status = cli.main(
        [
            "calibrate-mag",
            str(folder / "telemetry.csv"),
            "--orbit",
            str(folder / "orbit.tle"),
            "--out",
            str(folder / "cal.toml"),
        ]
    )
    error = capsys.readouterr().err
    assert status == 2
    assert error.count("\n") == 1 and "no calibration model is determined" in error
    assert not (folder / "cal.toml").exists()


def test_reconstitute_applies_the_calibration_before_the_filter(tmp_path):
    import csv

    from attrecon.pipeline import reconstitute
    from attrecon.simulation.run import simulate

    simulate(load_scenario("alexis"), tmp_path / "sim", duration_s=200.0, seed=3)
    sim = tmp_path / "sim"
    reconstitute(sim / "telemetry.csv", sim / "orbit.tle", tmp_path / "plain", smooth=False)
    # The same readings through a hard- and soft-iron error, and the spacecraft file given
    # the calibration that undoes it: the filter must see the same readings.
    distorted = read_telemetry(sim / "telemetry.csv")
    distorted.mag_sensor_nT = np.linalg.solve(
        np.eye(3) + TRUE_D, (distorted.mag_sensor_nT + TRUE_BIAS_NT).T
    ).T
    ground = tmp_path / "ground"
    ground.mkdir()
    write_telemetry(ground / "telemetry.csv", distorted)
    calibration = toml_writer.dumps(
        {"magnetometer": {"calibration": {"model": "full", "bias_nT": TRUE_BIAS_NT, "d": TRUE_D}}}
    )
    spacecraft = (
        (sim / "spacecraft.toml")
        .read_text()
        .replace("raw_field_range_nT = [0.0, 100000.0]", "raw_field_range_nT = [0.0, 300000.0]")
    )
    (ground / "spacecraft.toml").write_text(spacecraft + "\n" + calibration)
    reconstitute(ground / "telemetry.csv", sim / "orbit.tle", tmp_path / "calibrated", smooth=False)

    def mag_prefit(folder):
        with (folder / "residuals.csv").open() as handle:
            return np.array(
                [float(r["prefit"]) for r in csv.DictReader(handle) if r["sensor"] == "mag"]
            )

    plain, calibrated = mag_prefit(tmp_path / "plain"), mag_prefit(tmp_path / "calibrated")
    assert len(plain) == len(calibrated) > 0
    # The telemetry file's digits (shortest round trip) and the calibration's rounding.
    np.testing.assert_allclose(calibrated, plain, atol=1e-6)
