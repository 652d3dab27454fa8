"""The constants' calibration carried across arcs: its information algebra (forward, ageing,
leave-one-out) against direct sums, the file and its refusals, and two consecutive arcs of a
simulated spacecraft."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from attrecon.cli import main
from attrecon.errors import AttreconError
from attrecon.estimation.calibration import (
    PARAMETER_NAMES,
    Calibration,
    Gaussian,
    leave_one_out,
    read_calibration,
    write_calibration,
)
from attrecon.pipeline import reconstitute
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import simulate

N = len(PARAMETER_NAMES)
#: The algebra runs in float64 over informations that span 1e-8 .. 1e6 in these tests.
ALGEBRA_RTOL = 1e-9


def _random_information(rng, scale):
    a = rng.normal(size=(N, N))
    return scale * (a @ a.T / N + np.eye(N))


def _gaussian(information, mean):
    return Gaussian(mean, np.linalg.cholesky(information).T)


def _arcs(rng, knowledge, count, gap_days=1.0):
    """A forward pass of ``count`` arcs without drift: each arc adds its own information."""
    prior_information = np.diag(rng.uniform(0.5, 2.0, N))
    prior_mean = rng.normal(size=N)
    own = [(_random_information(rng, 3.0), rng.normal(size=N)) for _ in range(count)]
    calibrations, information, vector = [], prior_information, prior_information @ prior_mean
    for k, (contribution, contribution_vector) in enumerate(own):
        prior = _gaussian(information, np.linalg.solve(information, vector))
        information = information + contribution
        vector = vector + contribution_vector
        posterior = _gaussian(information, np.linalg.solve(information, vector))
        span = (f"1993-07-{15 + 2 * k}T00:00:00Z", f"1993-07-{15 + 2 * k}T23:00:00Z")
        calibrations.append(Calibration(knowledge.name, "x", span, posterior, prior, {"arc": k}))
    return calibrations, (prior_information, prior_information @ prior_mean), own


@pytest.fixture(scope="module")
def knowledge(tmp_path_factory):
    folder = tmp_path_factory.mktemp("knowledge")
    scenario = load_scenario("alexis")
    simulate(scenario, folder, duration_s=60.0, seed=1)
    return load_knowledge(folder / "spacecraft.toml")


def test_leave_one_out_is_the_prior_and_every_other_arc(knowledge):
    rng = np.random.default_rng(7)
    calibrations, (p_info, p_vec), own = _arcs(rng, knowledge, 4)
    priors = leave_one_out(calibrations, knowledge)
    for k, got in enumerate(priors):
        information = p_info + sum(own[j][0] for j in range(len(own)) if j != k)
        vector = p_vec + sum(own[j][1] for j in range(len(own)) if j != k)
        np.testing.assert_allclose(got.information, information, rtol=ALGEBRA_RTOL)
        np.testing.assert_allclose(
            got.mean, np.linalg.solve(information, vector), rtol=ALGEBRA_RTOL, atol=1e-12
        )


def test_an_arc_that_ends_knowing_less_gives_no_negative_information(knowledge):
    # The middle arc's posterior knows a tenth of its prior's information on one parameter
    # (what the fold's relabeled reset can do to a misalignment the arc had no data for): the
    # others' priors take nothing negative from it, and its own is the rest's, as before.
    rng = np.random.default_rng(11)
    calibrations, (p_info, _), own = _arcs(rng, knowledge, 3)
    middle = calibrations[1]
    information = middle.posterior.information.copy()
    k = PARAMETER_NAMES.index("theta_z_sun_rad")
    information[k, :] *= np.sqrt(0.1)
    information[:, k] *= np.sqrt(0.1)
    information[k, k] = 0.1 * middle.prior.information[k, k]
    calibrations[1] = replace(middle, posterior=_gaussian(information, middle.posterior.mean))
    priors = leave_one_out(calibrations, knowledge)
    first_prior = calibrations[0].prior.information
    for got in priors:
        # Each holds the first prior at least: no direction knows less than it did.
        assert (
            np.linalg.eigvalsh(got.information - first_prior).min()
            > -1e-9 * np.abs(first_prior).max()
        )
    np.testing.assert_allclose(
        priors[1].information, p_info + own[0][0] + own[2][0], rtol=ALGEBRA_RTOL
    )


def test_ageing_widens_and_leave_one_out_ages_the_other_arcs(knowledge):
    drift_deg = 0.01
    g = replace(
        knowledge.ground,
        calibration_drift={
            **knowledge.ground.calibration_drift,
            "calibration_misalignment_drift_deg_per_sqrt_day": drift_deg,
        },
    )
    drifting = replace(knowledge, ground=g)
    rng = np.random.default_rng(8)
    calibrations, (p_info, p_vec), own = _arcs(rng, drifting, 2)
    posterior = calibrations[0].posterior
    days = (calibrations[1].start - calibrations[0].end) / 86400.0
    from attrecon.estimation.calibration import drift_per_sqrt_day

    q = np.diag(drift_per_sqrt_day(drifting) ** 2 * days)
    aged = posterior.aged(days, drift_per_sqrt_day(drifting))
    np.testing.assert_allclose(
        np.linalg.inv(aged.information),
        np.linalg.inv(posterior.information) + q,
        rtol=ALGEBRA_RTOL,
    )
    # The first arc's leave-one-out prior: the prior and the second arc's own information,
    # carried back across the gap, in covariance form.
    first = leave_one_out(calibrations, drifting)[0]
    back = np.linalg.inv(np.linalg.inv(own[1][0]) + q)
    back_mean = np.linalg.solve(own[1][0], own[1][1])
    information = p_info + back
    np.testing.assert_allclose(first.information, information, rtol=1e-8)
    np.testing.assert_allclose(
        first.mean, np.linalg.solve(information, p_vec + back @ back_mean), rtol=1e-8, atol=1e-10
    )


def _split(path, first_part, second_part, boundary_utc):
    lines = path.read_text().splitlines()
    header, rows = lines[0], lines[1:]
    first_part.write_text("\n".join([header, *(r for r in rows if r < boundary_utc)]) + "\n")
    second_part.write_text("\n".join([header, *(r for r in rows if r >= boundary_utc)]) + "\n")


@pytest.fixture(scope="module")
def two_arcs(tmp_path_factory):
    """One orbit of the default scenario split into two arcs; the second carries the first's
    calibration."""
    folder = tmp_path_factory.mktemp("carry")
    scenario = load_scenario("alexis")
    simulate(scenario, folder / "sim", duration_s=scenario.period_s, seed=3)
    sim = folder / "sim"
    _split(sim / "telemetry.csv", sim / "a.csv", sim / "b.csv", "1993-07-15T00:50:00")
    reconstitute(
        sim / "a.csv",
        sim / "orbit.tle",
        folder / "a",
        spacecraft_path=sim / "spacecraft.toml",
        smooth=False,
        calibration_out=folder / "a.json",
    )
    reconstitute(
        sim / "b.csv",
        sim / "orbit.tle",
        folder / "b",
        spacecraft_path=sim / "spacecraft.toml",
        smooth=False,
        calibration_in=folder / "a.json",
        calibration_out=folder / "b.json",
    )
    return folder


def test_the_second_arc_starts_from_the_first_and_knows_more(two_arcs):
    a = read_calibration(two_arcs / "a.json")
    b = read_calibration(two_arcs / "b.json")
    # The second arc started from exactly the first's posterior (no drift by default).
    np.testing.assert_array_equal(b.prior.mean, a.posterior.mean)
    np.testing.assert_allclose(b.prior.information, a.posterior.information, rtol=ALGEBRA_RTOL)
    # Every constant the data see is known at least as well after the second arc.
    sigma_a, sigma_b = a.posterior.sigma(), b.posterior.sigma()
    assert np.all(sigma_b <= sigma_a * (1 + 1e-9))
    names = list(PARAMETER_NAMES)
    for name in ("theta_x_sun_rad", "b_mag_x_nT", "k_e_N_m_s_T2"):
        assert sigma_b[names.index(name)] < 0.99 * sigma_a[names.index(name)], name
    summary = json.loads((two_arcs / "b" / "summary.json").read_text())
    assert summary["calibration_in"]["span_utc"] == list(a.span_utc)
    readable = json.loads((two_arcs / "b.json").read_text())["summary"]
    assert readable["b_mag_x_nT"]["sigma"] == pytest.approx(sigma_b[names.index("b_mag_x_nT")])
    # Each file names the body phase's sigma its run ended with; the carried knowledge narrows
    # it.
    for arc, calibration in (("a", a), ("b", b)):
        phase = json.loads((two_arcs / arc / "summary.json").read_text())["body_phase"]
        assert calibration.body_phase_sigma_deg == phase["sigma_deg"]
    assert b.body_phase_sigma_deg < a.body_phase_sigma_deg


def test_a_calibration_of_another_spacecraft_or_layout_is_refused(two_arcs, tmp_path, capsys):
    sim = two_arcs / "sim"
    other = tmp_path / "other.toml"
    text = (sim / "spacecraft.toml").read_text()
    other.write_text(text.replace("[spacecraft]\n", "[spacecraft]\n# another\n", 1))
    knowledge = load_knowledge(other)
    changed = knowledge.spacecraft.inertia_kg_m2.copy()
    changed[0, 0] *= 1.01
    row = ", ".join(repr(float(v)) for v in knowledge.spacecraft.inertia_kg_m2[0])
    new_row = ", ".join(repr(float(v)) for v in changed[0])
    assert row in text
    other.write_text(text.replace(row, new_row, 1))
    args = ["reconstitute", str(sim / "b.csv"), "--orbit", str(sim / "orbit.tle")]
    code = main(
        [
            *args,
            "--spacecraft",
            str(other),
            "--calibration-in",
            str(two_arcs / "a.json"),
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "other nominal values" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()

    document = json.loads((two_arcs / "a.json").read_text())
    document["parameter_names"][0] = "k_e_renamed"
    renamed = tmp_path / "renamed.json"
    renamed.write_text(json.dumps(document))
    with pytest.raises(AttreconError, match="holds the parameters"):
        read_calibration(renamed)
    truncated = tmp_path / "truncated.json"
    truncated.write_text((two_arcs / "a.json").read_text()[:200])
    with pytest.raises(AttreconError, match="not a readable calibration file"):
        read_calibration(truncated)


def test_the_file_reads_back_as_written(two_arcs, tmp_path):
    a = read_calibration(two_arcs / "a.json")
    write_calibration(tmp_path / "copy.json", a)
    b = read_calibration(tmp_path / "copy.json")
    np.testing.assert_array_equal(b.posterior.mean, a.posterior.mean)
    np.testing.assert_array_equal(b.posterior.sqrt_information, a.posterior.sqrt_information)
    assert b.span_utc == a.span_utc and b.fingerprint == a.fingerprint
    assert b.body_phase_sigma_deg == a.body_phase_sigma_deg
