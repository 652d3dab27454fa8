"""The after-the-fact products: CCSDS AEM (read back by an independent parser), attitude at any
time (against the truth between epochs) and the HTML report (opened in a real browser)."""

import json
import re
import shutil
import subprocess
from pathlib import Path

import ccsds_ndm
import numpy as np
import pytest

from attrecon.cli import main
from attrecon.errors import AttreconError
from attrecon.pipeline import reconstitute
from attrecon.products.aem import fixed_point, read_aem, write_aem
from attrecon.products.attitude_at import attitude_at
from attrecon.products.evaluate import Truth, evaluate, rate_errors
from attrecon.products.solution import Solution, parameter_rows, read_table
from attrecon.rotations import error_rotation_vector
from attrecon.simulation.run import _hermite_quaternion, quaternion_rate
from attrecon.times import Time

AUTHORITIES = Path(__file__).parent / "authorities" / "ccsds" / "aem"
# AEM quaternions are printed with 12 decimals: agreement to half the last digit, plus the
# 23 mas frame bias between GCRS and EME2000 (1.1e-7 in a quaternion component).
AEM_PRINTED = 5e-13
FRAME_BIAS_COMPONENT = 2e-7
# attitude-at read from the integrator's dense output against an integration ending at the
# time: both within the 1e-11 relative tolerance over about a second (quaternion components
# and rad/s).
DENSE_OUTPUT_AGREEMENT = 1e-10
# attitude-at between epochs: within 10 % of the error at the solution's own epochs.
BETWEEN_EPOCHS_RATIO = 0.10


def test_rate_error_splits_into_spin_rate_and_direction():
    # A spin of 0.126 rad/s about a tilted axis: 1e-4 of it along the rate, 3e-4 across.
    omega_true = np.array([[0.002, -0.001, 0.126], [0.0, 0.0, -0.126]])
    rate = np.linalg.norm(omega_true, axis=1, keepdims=True)
    along = omega_true / rate
    across = np.cross(along, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    across /= np.linalg.norm(across, axis=1, keepdims=True)
    omega_est = omega_true + rate * (1e-4 * along - 3e-4 * across)
    total, spin = rate_errors(omega_est, omega_true)
    np.testing.assert_allclose(total, np.hypot(1e-4, 3e-4), rtol=1e-9)
    np.testing.assert_allclose(spin, 1e-4, rtol=1e-9)


# A constant body rotation composed onto the truth is read back as the mean error to float
# rounding: 1e-12 deg bounds the quaternion products' rounding, 1e-16 of a turn.
BODY_OFFSET_DEG = np.array([0.01, -0.02, 0.05])
BODY_OFFSET_READBACK_DEG = 1e-12


def test_evaluate_reports_the_offset_and_what_the_sigmas_claim(one_orbit):
    from dataclasses import replace

    from attrecon.rotations import compose, from_rotation_vector

    truth = Truth.load(one_orbit / "sim")
    solution = Solution.load(one_orbit / "rec")
    index = np.searchsorted(truth.times.seconds_since(solution.epoch), solution.t_s - 1e-6)
    q_true = truth.q_body_gcrs[index]
    n = len(solution.t_s)
    offset = from_rotation_vector(np.tile(np.radians(BODY_OFFSET_DEG), (n, 1)))
    sigma_deg = np.tile([0.03, 0.04, 0.12], (n, 1))
    rate = np.linalg.norm(truth.omega_body_rad_s[index], axis=1)
    made = replace(
        solution,
        q_body_gcrs=compose(offset, q_true),
        omega_body_rad_s=truth.omega_body_rad_s[index],
        sigma_att_body_deg=sigma_deg,
        sigma_omega_body_rad_s=np.tile([3e-5, 4e-5, 0.0], (n, 1)),
    )
    metrics = evaluate(made, truth)
    np.testing.assert_allclose(
        metrics["attitude_error_body_mean_deg"], BODY_OFFSET_DEG, atol=BODY_OFFSET_READBACK_DEG
    )
    np.testing.assert_allclose(metrics["attitude_sigma_deg"]["rms"], 0.13, rtol=1e-12)
    assert metrics["attitude_sigma_body_median_deg"] == pytest.approx([0.03, 0.04, 0.12])
    settled = solution.t_s >= solution.summary["start"]["t_s"] + 560.0
    expected = 5e-5 / rate[settled]
    assert metrics["rate_sigma_rel_after_560s"]["max"] == pytest.approx(expected.max())
    assert metrics["rate_sigma_rel_after_560s"]["rms"] == pytest.approx(
        np.sqrt(np.mean(expected**2))
    )


# The CO2 profile after one orbit: its error within 3 sigma (consistent), and its sigmas below a
# tenth of the alexis priors (learned from the data, not left at the prior).
CO2_CONSISTENT_SIGMAS = 3.0
CO2_LEARNED_FRACTION = 0.1
CO2_PRIORS_KM = (3.0, 5.0)  # alexis.toml: bias, latitude term


def test_the_co2_horizon_profile_is_estimated(one_orbit):
    # Truth: 40 km + 3 km cos 2φ; the ground assumes 40 km and estimates bias and latitude term.
    solution = Solution.load(one_orbit / "rec")
    metrics = evaluate(solution, Truth.load(one_orbit / "sim"))
    assert all(abs(v) < CO2_CONSISTENT_SIGMAS for v in metrics["co2_height_error_sigmas"])
    sigmas_km = solution.summary["final"]["co2_height_km"]["sigma"]
    for sigma_km, prior_km in zip(sigmas_km, CO2_PRIORS_KM, strict=True):
        assert sigma_km < CO2_LEARNED_FRACTION * prior_km


def test_aem_parses_with_an_independent_reader(one_orbit):
    path = one_orbit / "rec" / "attitude.aem"
    message = ccsds_ndm.from_file(str(path))
    assert float(message.version) == 2.0
    segment = message.segments[0]
    assert segment.metadata.attitude_type == "QUATERNION/ANGVEL"
    assert segment.metadata.ref_frame_a == "EME2000"
    values = np.asarray(segment.data.attitude_states_numpy)
    ours = read_aem(path)[0]
    solution = Solution.load(one_orbit / "rec")
    assert len(values) == len(solution.t_s) == len(ours.q_body_ref)
    epochs = [str(e) for e in segment.data.attitude_states_epochs]
    assert Time.from_utc(epochs) == ours.times
    np.testing.assert_array_equal(ours.times.tai_ns, solution.times.tai_ns)
    # Their Q1 Q2 Q3 QC is our [w, x, y, z] reordered.
    np.testing.assert_allclose(values[:, [3, 0, 1, 2]], ours.q_body_ref, atol=AEM_PRINTED)
    q = solution.q_body_gcrs
    np.testing.assert_allclose(np.abs(np.sum(ours.q_body_ref * q, axis=1)), 1.0, atol=1e-12)
    assert np.abs(ours.q_body_ref - q).max() < FRAME_BIAS_COMPONENT
    np.testing.assert_allclose(np.radians(values[:, 4:7]), solution.omega_body_rad_s, atol=1e-11)


def test_aem_numbers_are_printed_as_python_prints_them():
    # Exact ties (2**-13 * 1e12 ends in .5: to even), what rounds to zero, -0.0, and the rare
    # values no fast path takes.
    rng = np.random.default_rng(3)
    tricky = [0.0, -0.0, -1e-20, 2.0**-13, -(2.0**-13), 3 * 2.0**-13, 0.9999999999995, 439.0]
    halves = (rng.integers(-(10**12), 10**12, 2000) + 0.5) / 1e12
    values = np.concatenate([tricky, halves, rng.uniform(-1, 1, 20_000), [np.nan, -np.inf]])
    for decimals in (12, 10, 0):
        expected = [f"{v:.{decimals}f}" for v in values.tolist()]
        assert fixed_point(values, decimals).to_pylist() == expected


def test_aem_data_lines_hold_the_epoch_quaternion_and_rate(tmp_path):
    rng = np.random.default_rng(4)
    times = Time.from_utc("2016-12-31T23:59:58.5Z") + np.arange(4.0)  # across a leap second
    q = rng.normal(size=(4, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    omega = rng.normal(0.0, 0.1, (4, 3))
    write_aem(tmp_path / "a.aem", times, q, omega, "SAT", "2000-001A", ref_frame="ICRF")
    lines = (tmp_path / "a.aem").read_text().splitlines()
    data = lines[lines.index("DATA_START") + 1 : lines.index("DATA_STOP")]
    q = np.where(q[:, :1] < 0.0, -q, q)
    expected = [
        " ".join(
            [stamp.rstrip("Z")]
            + [f"{v:.12f}" for v in (*row[1:], row[0])]
            + [f"{v:.10f}" for v in np.degrees(rate)]
        )
        for stamp, row, rate in zip(times.utc_iso(6), q, omega, strict=True)
    ]
    assert data == expected
    assert data[2].startswith("2016-12-31T23:59:60.500000 ")
    assert lines[-1] == "DATA_STOP" and (tmp_path / "a.aem").read_text().endswith("DATA_STOP\n")


def test_aem_version_1_on_request(one_orbit, tmp_path):
    sim = one_orbit / "sim"
    code = main(
        [
            "reconstitute",
            str(sim / "telemetry.csv"),
            "--orbit",
            str(sim / "orbit.tle"),
            "--aem-version",
            "1",
            "--out",
            str(tmp_path / "rec"),
        ]
    )
    assert code == 0
    path = tmp_path / "rec" / "attitude.aem"
    text = path.read_text()
    assert "CCSDS_AEM_VERS = 1.0" in text and "QUATERNION_TYPE = LAST" in text
    # The independent reader knows version 2 only: check the layout against the version 1
    # examples (CCSDS 504.0-B-1, as transcribed by Orekit) and read it back with ours.
    keys = [line.split("=")[0].strip() for line in text.splitlines() if "=" in line]
    example = (AUTHORITIES / "AEMExample01.txt").read_text()
    example_keys = [line.split("=")[0].strip() for line in example.splitlines() if "=" in line]
    metadata = [k for k in example_keys if k not in ("CCSDS_AEM_VERS", "CREATION_DATE")]
    ours = [k for k in keys if k in metadata]
    assert ours == [k for k in metadata[: len(ours)] if k in ours]
    segment = read_aem(path)[0]
    solution = Solution.load(tmp_path / "rec")
    np.testing.assert_allclose(
        np.abs(np.sum(segment.q_body_ref * solution.q_body_gcrs, axis=1)), 1.0, atol=1e-12
    )


def test_attitude_between_epochs_is_as_good_as_at_them(one_orbit):
    solution = Solution.load(one_orbit / "rec")
    truth = Truth.load(one_orbit / "sim")
    start = float(solution.t_s[0]) + 600.0
    t_s = np.arange(start, float(solution.t_s[-1]), 0.1)
    times = solution.epoch + t_s
    q, _, _ = attitude_at(solution, times)
    # The truth between its 1 Hz samples: Hermite with the exact rate (error ~1e-10 rad).
    truth_t = truth.times.seconds_since(solution.epoch)
    q_true = _hermite_quaternion(
        truth_t, truth.q_body_gcrs, quaternion_rate(truth.q_body_gcrs, truth.omega_body_rad_s), t_s
    )
    between = np.linalg.norm(error_rotation_vector(q, q_true), axis=1)
    at_epochs = solution.t_s >= start
    index = np.searchsorted(truth_t, solution.t_s[at_epochs])
    epochs = np.linalg.norm(
        error_rotation_vector(solution.q_body_gcrs[at_epochs], truth.q_body_gcrs[index]), axis=1
    )
    rms_between = np.sqrt(np.mean(between**2))
    rms_epochs = np.sqrt(np.mean(epochs**2))
    assert abs(rms_between / rms_epochs - 1.0) < BETWEEN_EPOCHS_RATIO


def test_attitude_at_in_chunks_and_in_any_order_gives_the_same_rows(
    one_orbit, tmp_path, monkeypatch
):
    """The command writes long requests chunk by chunk and keeps the requested order; each
    row is what the solution object gives for that time alone, to the integrator's tolerance
    (alone, the integration ends at that time; in a batch, the time is read from the dense
    output of a longer step)."""
    import attrecon.cli

    solution = Solution.load(one_orbit / "rec")
    rng = np.random.default_rng(5)
    t_s = rng.uniform(solution.t_s[0], solution.t_s[-1], 50)
    times = solution.epoch + t_s
    path = tmp_path / "times.txt"
    path.write_text("\n".join(times.utc_iso(6)) + "\n")
    monkeypatch.setattr(attrecon.cli, "ATTITUDE_AT_CHUNK", 7)
    out = tmp_path / "at.csv"
    assert (
        main(["attitude-at", str(one_orbit / "rec"), "--times", str(path), "--out", str(out)]) == 0
    )
    rows = read_table(out)
    stamps = [line.split(",")[0] for line in out.read_text().splitlines()[1:]]
    assert stamps == list(times.utc_iso(6).astype(str))
    requested = Time.from_utc(stamps)  # to the microsecond, as the file gave them
    for i in (0, 6, 7, 49):
        q, omega, _ = solution.attitude_at(requested[[i]])
        written_q = np.array([rows[f"q_{c}_body_gcrs"][i] for c in "wxyz"])
        written_omega = np.array([rows[f"omega_{c}_body_rad_s"][i] for c in "xyz"])
        assert np.abs(written_q - q[0]).max() < DENSE_OUTPUT_AGREEMENT
        assert np.abs(written_omega - omega[0]).max() < DENSE_OUTPUT_AGREEMENT


def test_attitude_at_refuses_times_outside_the_span(one_orbit, tmp_path, capsys):
    times = tmp_path / "times.txt"
    times.write_text("# requested\n2000-01-01T00:00:00Z\n")
    code = main(
        [
            "attitude-at",
            str(one_orbit / "rec"),
            "--times",
            str(times),
            "--out",
            str(tmp_path / "at.csv"),
        ]
    )
    assert code == 2
    assert "outside the solution's span" in capsys.readouterr().err
    assert not (tmp_path / "at.csv").exists()


def test_residuals_carry_the_innovation_sigma_and_the_figure_counts_them(one_orbit):
    from attrecon.products import figures

    residuals = read_table(one_orbit / "rec" / "residuals.csv")
    used = np.asarray(residuals["used"]).astype(bool)
    # The innovation's variance is the noise's plus the state's share, never less.
    assert np.all(residuals["innovation_sigma"][used] >= residuals["sigma"][used])
    np.testing.assert_allclose(
        residuals["whitened"][used], residuals["prefit"][used] / residuals["sigma"][used]
    )
    residuals["used"] = used
    residuals["sensor"] = np.asarray(residuals["sensor"]).astype(str)
    fig = figures.residuals_figure(residuals)
    # Measurements, as the summary counts them (a sun measurement has two residual rows).
    counts = json.loads((one_orbit / "rec" / "summary.json").read_text())["measurements"]
    for ax, sensor in zip(fig.axes, ("sun", "mag", "horizon"), strict=True):
        used_text = f"{sensor} ({counts[sensor]['used']} used)"
        assert ax.get_legend().get_texts()[0].get_text() == used_text
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        if counts[sensor]["rejected"]:
            assert texts[1] == f"rejected ({counts[sensor]['rejected']})"


# The report's figures: four significant digits at most (values), two for sigmas.
REPORT_SIGNIFICANT_DIGITS = 4


def test_report_opens_in_a_browser_with_every_figure_loaded(one_orbit, tmp_path):
    out = tmp_path / "report.html"
    assert (
        main(
            ["report", str(one_orbit / "rec"), "--truth", str(one_orbit / "sim"), "--out", str(out)]
        )
        == 0
    )
    html = out.read_text()
    # Figures for people: no float's seventeen digits in the tables (time stamps aside), the
    # unit beside the value, the counts of summary.json.
    tables = "".join(re.findall("<table>.*?</table>", html))
    tables = re.sub(r"\d{4}-\d\d-\d\dT[\d:.]+Z", "", tables)
    for number in re.findall(r"\d+\.\d+", tables):  # counts are whole numbers, as they are
        assert len(number.replace(".", "").lstrip("0")) <= REPORT_SIGNIFICANT_DIGITS, number
    assert re.search(r"median largest 1σ attitude</th><td[^>]*>[\d.]+ deg<", html)
    counts = json.loads((one_orbit / "rec" / "summary.json").read_text())["measurements"]
    assert f"{counts['sun']['used']} used" in html
    images = re.findall(r'<img alt="([^"]+)" src="data:image/png;base64,', html)
    assert set(images) == {
        "attitude_error",
        "sigma_max",
        "sensor_timeline",
        "residuals",
        "parameters",
    }
    assert (tmp_path / "report_figures" / "sigma_max.svg").is_file()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    assert browser, "the report test needs Debian's chromium (make test installs it)"
    probe = tmp_path / "probe.html"
    probe.write_text(
        html.replace(
            "</body>",
            "<script>document.title = 'loaded ' + Array.from(document.images).filter("
            "i => i.complete && i.naturalWidth > 0).length + ' of ' + document.images.length;"
            "</script></body>",
        )
    )
    result = subprocess.run(
        [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--virtual-time-budget=5000",
            "--dump-dom",
            probe.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    title = re.search(r"<title>(.*?)</title>", result.stdout)
    assert title is not None, result.stderr[-2000:]
    assert title.group(1) == f"loaded {len(images)} of {len(images)}"


# attitude-at at a solution epoch: the table read back, quaternion components and rad/s alike.
AT_OWN_EPOCH_ROUNDING = 1e-12
# The forward filter and the smoother of one orbit differ, but by tenths of a degree (the
# filter's rms is about 0.1 deg), never by a degree.
FILTER_SMOOTHER_DIFFERENCE_DEG = 1.0
# compare against the solution's own AEM: the 12 printed decimals of a quaternion component
# (5e-13) are 6e-11 deg of angle; the frame bias round trip adds rounding only.
AEM_ROUND_TRIP_DEG = 1e-9


def test_the_package_names_its_public_api_and_the_solution_answers_attitude_at(one_orbit):
    import attrecon

    for name in attrecon.__all__:
        assert getattr(attrecon, name) is not None, name
    solution = attrecon.Solution.load(one_orbit / "rec")
    times = solution.times[[10, 11]]
    q, omega, sigma = solution.attitude_at(times)
    # At the solution's own epochs attitude-at propagates for no time: the epochs' attitude
    # back, to the rounding of reading the table (17 significant digits).
    assert np.abs(q - solution.q_body_gcrs[[10, 11]]).max() < AT_OWN_EPOCH_ROUNDING
    assert np.abs(omega - solution.omega_body_rad_s[[10, 11]]).max() < AT_OWN_EPOCH_ROUNDING
    assert sigma.shape == (2, 3)


def test_compare_with_the_truth_gives_evaluates_figures(one_orbit, tmp_path):
    from attrecon.products.compare import compare, load_history

    metrics = evaluate(Solution.load(one_orbit / "rec"), Truth.load(one_orbit / "sim"))
    result = compare(load_history(one_orbit / "rec"), load_history(one_orbit / "sim"), 600.0)
    for ours, theirs in (
        ("attitude_difference_deg", "attitude_error_deg"),
        ("spin_axis_difference_deg", "spin_axis_error_deg"),
        ("spin_phase_difference_deg", "spin_phase_error_deg"),
    ):
        assert result[ours] == metrics[theirs]
    assert result["rate_difference_rel"]["max"] > 0.0


def test_compare_reads_aems_and_attitude_tables(one_orbit, tmp_path):
    from attrecon.products.compare import compare, load_history

    solution = load_history(one_orbit / "rec")
    own_aem = compare(solution, load_history(one_orbit / "rec" / "attitude.aem"))
    assert own_aem["epochs"] == len(solution.q_body_gcrs)
    assert own_aem["attitude_difference_deg"]["max"] < AEM_ROUND_TRIP_DEG
    assert own_aem["rate_difference_rel"]["max"] < AEM_ROUND_TRIP_DEG
    # The forward filter against the smoother: two different solutions, the same epochs.
    filter_ = compare(load_history(one_orbit / "rec" / "attitude_filter.csv"), solution)
    assert filter_["epochs"] == own_aem["epochs"]
    assert 0.0 < filter_["attitude_difference_deg"]["rms"] < FILTER_SMOOTHER_DIFFERENCE_DEG


def test_compare_without_common_epochs_or_with_a_wrong_file_is_a_clear_error(
    one_orbit, tmp_path, capsys
):
    times = tmp_path / "times.txt"
    times.write_text("1993-07-15T00:20:00.5Z\n1993-07-15T00:30:00.25Z\n")
    between = tmp_path / "between.csv"
    assert (
        main(["attitude-at", str(one_orbit / "rec"), "--times", str(times), "--out", str(between)])
        == 0
    )
    capsys.readouterr()
    assert main(["compare", str(between), str(one_orbit / "rec")]) == 2
    assert "share no epoch" in capsys.readouterr().err
    assert main(["compare", str(one_orbit / "rec"), str(one_orbit / "sim" / "orbit.tle")]) == 2
    assert "compare reads" in capsys.readouterr().err
    out = tmp_path / "compare.json"
    assert main(["compare", str(one_orbit / "rec"), str(one_orbit / "sim"), "--out", str(out)]) == 0
    assert "attitude  rms" in capsys.readouterr().out
    assert out.is_file()


def test_parameter_rows_take_the_first_epoch_at_or_after_each_step_and_the_ends():
    # 3 s output epochs from 0.5 s: the marks 10, 20, 30 s fall between epochs.
    t_s = 0.5 + 3.0 * np.arange(12)  # 0.5 .. 33.5
    assert t_s[parameter_rows(t_s, 10.0)].tolist() == [0.5, 12.5, 21.5, 30.5, 33.5]
    # A step below the output step keeps every epoch; one longer than the arc, the ends.
    assert parameter_rows(t_s, 1.0).tolist() == list(range(12))
    assert parameter_rows(t_s, 1000.0).tolist() == [0, 11]
    # Epochs on the marks are kept themselves, despite rounding in t_s.
    t_s = np.arange(0.0, 30.01, 0.1)
    assert np.allclose(t_s[parameter_rows(t_s, 10.0)], [0.0, 10.0, 20.0, 30.0])


def test_bad_requests_on_a_solution_are_clear_errors_that_write_nothing(one_orbit, tmp_path):
    rec, sim = str(one_orbit / "rec"), str(one_orbit / "sim")
    out = tmp_path / "e.json"
    assert main(["evaluate", rec, sim, "--after", "1e6", "--out", str(out)]) == 2
    assert main(["evaluate", rec, sim, "--after", "-100", "--out", str(out)]) == 2
    assert main(["evaluate", rec, sim, "--out", ""]) == 2
    assert not out.exists()
    assert main(["attitude-at", rec, "--step", "1e-9", "--out", str(tmp_path / "a.csv")]) == 2
    assert main(["report", rec, "--out", str(tmp_path)]) == 2
    assert not (tmp_path.parent / f"{tmp_path.name}_figures").exists()


def test_compare_sorts_a_table_and_refuses_a_corrupt_one(one_orbit, tmp_path):
    from attrecon.io import write_csv
    from attrecon.products.compare import compare, load_history

    table = read_table(one_orbit / "rec" / "attitude.csv")
    reversed_path = tmp_path / "reversed.csv"
    write_csv(reversed_path, {k: v[::-1] for k, v in table.items()})
    result = compare(load_history(reversed_path), load_history(one_orbit / "sim"))
    assert result["epochs"] == len(table["t_s"])
    table["q_w_body_gcrs"][7] = np.nan
    write_csv(tmp_path / "nan.csv", table)
    with pytest.raises(AttreconError, match="data row 8 holds a quaternion of norm nan"):
        load_history(tmp_path / "nan.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(AttreconError, match="not a readable table"):
        load_history(tmp_path / "empty.csv")


def test_the_spacecraft_file_needs_noise_and_utf8(one_orbit, tmp_path):
    from attrecon.scenario import load_knowledge

    text = (one_orbit / "sim" / "spacecraft.toml").read_text()
    quiet = tmp_path / "quiet.toml"
    quiet.write_text(re.sub(r"noise_nT = [0-9.e+-]+", "noise_nT = 0.0", text))
    with pytest.raises(AttreconError, match=r"magnetometer\.noise_nT = 0\.0"):
        load_knowledge(quiet)
    garbled = tmp_path / "garbled.toml"
    garbled.write_bytes(text.encode().replace(b"[ground]", b"[gr\xffund]"))
    with pytest.raises(AttreconError, match=r"garbled\.toml is not UTF-8 text: byte 0xff on line"):
        load_knowledge(garbled)


def test_an_element_set_far_from_the_arc_is_warned_of_or_refused():
    from types import SimpleNamespace

    from attrecon.errors import AttreconWarning
    from attrecon.estimation.run import _check_element_set_age

    first = Time.from_utc("1993-07-15T00:00:00Z")
    last = first + 86400.0

    def orbit(days):
        return SimpleNamespace(element_sets=[SimpleNamespace(epoch=first + days * 86400.0)])

    _check_element_set_age(orbit(1.0), first, last)  # inside the arc: silent
    with pytest.warns(AttreconWarning, match="30 days from the telemetry"):
        _check_element_set_age(orbit(-30.0), first, last)
    with pytest.raises(AttreconError, match="4000 days from the telemetry"):
        _check_element_set_age(orbit(4001.0), first, last)


def test_an_arc_longer_than_a_week_is_refused_before_any_work(one_orbit, tmp_path):
    from attrecon.errors import TelemetryError

    start = Time.from_utc("1993-07-15T00:00:00Z")
    stamps = (start + np.arange(0.0, 8 * 86400.0, 1800.0)).utc_iso(0)
    path = tmp_path / "telemetry.csv"
    path.write_text(
        "time_utc,kind,mag_x_nT,mag_y_nT,mag_z_nT\n"
        + "".join(f"{stamp},mag,1000,2000,3000\n" for stamp in stamps)
    )
    with pytest.raises(TelemetryError, match="more than 7; reconstitute the archive in arcs"):
        reconstitute(
            path,
            one_orbit / "sim" / "orbit.tle",
            tmp_path / "rec",
            spacecraft_path=one_orbit / "sim" / "spacecraft.toml",
        )
    assert not (tmp_path / "rec").exists()


def test_evaluate_warns_of_a_truth_from_another_spacecraft_file(one_orbit, tmp_path):
    from attrecon.errors import AttreconWarning

    other = tmp_path / "sim"
    shutil.copytree(one_orbit / "sim", other)
    spacecraft = other / "spacecraft.toml"
    spacecraft.write_text(spacecraft.read_text().replace("noise_nT = 50.0", "noise_nT = 60.0"))
    with pytest.warns(AttreconWarning, match="differs from the spacecraft file"):
        evaluate(Solution.load(one_orbit / "rec"), Truth.load(other))


def test_every_sensor_disabled_is_named_and_a_bad_orbit_count_refused(one_orbit, tmp_path):
    from attrecon.errors import TelemetryError

    spacecraft = tmp_path / "spacecraft.toml"
    text = (one_orbit / "sim" / "spacecraft.toml").read_text()
    spacecraft.write_text(text.replace("available = true", "available = false"))
    with pytest.raises(TelemetryError, match="disables sun_sensor, magnetometer, horizon_sensor"):
        reconstitute(
            one_orbit / "sim" / "telemetry.csv",
            one_orbit / "sim" / "orbit.tle",
            tmp_path / "rec",
            spacecraft_path=spacecraft,
        )
    assert main(["simulate", "--orbits", "-1", "--out", str(tmp_path / "sim")]) == 2
    assert not (tmp_path / "sim").exists()
