"""The body phase's budget (estimation/phase.py) against a linear least-squares problem solved
independently, and on a simulated arc."""

import copy
import dataclasses
import json

import numpy as np
import pytest

from attrecon.estimation.config import filter_config
from attrecon.estimation.layout import (
    DX_B_MAG,
    DX_CO2_HEIGHT,
    DX_D_INERTIA,
    DX_K_E,
    DX_THETA,
    DX_THETA_HOR,
    DX_THETA_MAG,
    DX_THETA_SUN,
    ERROR_NAMES,
    STATE_NAMES,
    X_B_MAG,
    X_CO2_HEIGHT,
    X_D_INERTIA,
    X_K_E,
    X_OMEGA,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.estimation.phase import HALVED, PRIOR_BLOCKS, phase_budget
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import SPACECRAFT_COPY, Solution
from attrecon.rotations import compose, conjugate, from_rotation_vector
from attrecon.scenario import load_knowledge

# Both sides are the same linear algebra on well-conditioned matrices: rounding only.
LINEAR_TOLERANCE = 1e-9


def _linear_problem(seed: int):
    """A prior (block diagonal: every constant's block and a weak one on the rest) and
    noise-free measurement rows over the 33 error states; the truth and the prior mean differ
    in the constants only."""
    rng = np.random.default_rng(seed)
    n = len(ERROR_NAMES)
    constants = np.zeros(n, dtype=bool)
    prior_r = np.diag(np.full(n, 1e-2))
    for block in PRIOR_BLOCKS.values():
        constants[block] = True
        size = len(range(n)[block])
        prior_r[block, block] = np.triu(rng.normal(size=(size, size))) + 3 * np.eye(size)
    h = rng.normal(size=(60, n))
    # The data see one combination of attitude and alignments only weakly: a blind direction
    # that the priors must hold, as in the spacecraft's case.
    blind = rng.normal(size=n)
    h -= np.outer(h @ blind, blind) / (blind @ blind)
    final_r = np.linalg.qr(np.vstack([prior_r, h]), mode="r")
    truth = rng.normal(size=n)
    prior_mean = truth + np.where(constants, rng.normal(size=n), 0.0)
    return prior_r, h, final_r, truth, prior_mean, constants


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_budget_predicts_a_linear_estimators_phase_error_and_splits_its_variance(seed):
    prior_r, h, final_r, truth, prior_mean, constants = _linear_problem(seed)
    # The estimate from the prior and the noise-free data, solved directly.
    prior_info = prior_r.T @ prior_r
    information = prior_info + h.T @ h
    estimate = np.linalg.solve(information, prior_info @ prior_mean + h.T @ (h @ truth))
    x, x0 = _states_about(estimate, prior_mean)
    budget = phase_budget(x, final_r, x0, prior_r)
    spin_axis = x[X_OMEGA] / np.linalg.norm(x[X_OMEGA])
    phase_error_deg = np.degrees(spin_axis @ (estimate - truth)[DX_THETA])
    gain = budget["prior_error_gain_deg"]
    predicted = sum(gain[name] * (prior_mean - truth)[ERROR_NAMES.index(name)] for name in gain)
    assert predicted == pytest.approx(phase_error_deg, abs=LINEAR_TOLERANCE)

    g = np.zeros(len(ERROR_NAMES))
    g[DX_THETA] = spin_axis
    covariance = np.linalg.inv(information)
    assert budget["sigma_deg"] == pytest.approx(
        np.degrees(np.sqrt(g @ covariance @ g)), rel=LINEAR_TOLERANCE
    )
    # Every source's share of the variance, from the covariance directly: the constants'
    # blocks, the weak prior on the rest and the data make the whole.
    p_g = covariance @ g
    variance = g @ p_g
    share = budget["variance_share"]
    for name, block in PRIOR_BLOCKS.items():
        expected = p_g[block] @ prior_info[block, block] @ p_g[block] / variance
        assert share[name] == pytest.approx(expected, abs=LINEAR_TOLERANCE)
    rest = ~constants
    others = p_g[rest] @ prior_info[np.ix_(rest, rest)] @ p_g[rest] + p_g @ h.T @ h @ p_g
    assert share["data_and_dynamics"] == pytest.approx(others / variance, abs=LINEAR_TOLERANCE)
    assert share["constants_priors"] == pytest.approx(
        sum(share[name] for name in PRIOR_BLOCKS), abs=LINEAR_TOLERANCE
    )


def _states_about(estimate: np.ndarray, prior_mean: np.ndarray):
    """Reference states for the linear problem's estimate and prior mean: the estimate's
    misalignments at the identity, so that the prior's offset in the error state is exactly
    ``prior_mean - estimate``."""
    offset = prior_mean - estimate
    x = np.zeros(len(STATE_NAMES))
    x[X_OMEGA] = [0.01, -0.02, 0.12]
    x0 = x.copy()
    for x_q, dx in ((X_Q_MAG, DX_THETA_MAG), (X_Q_SUN, DX_THETA_SUN), (X_Q_HOR, DX_THETA_HOR)):
        x[x_q] = [1.0, 0.0, 0.0, 0.0]
        x0[x_q] = from_rotation_vector(offset[dx])
    for x_i, dx in ((X_K_E, DX_K_E), (X_D_INERTIA, DX_D_INERTIA), (X_B_MAG, DX_B_MAG)):
        x0[x_i] = offset[dx]
    x0[X_CO2_HEIGHT] = offset[DX_CO2_HEIGHT]
    return x, x0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_budget_predicts_what_halving_one_prior_does(seed):
    """The shift of the phase and its new sigma with one prior's sigmas halved, against the
    same linear problem solved again with that prior."""
    prior_r, h, final_r, truth, prior_mean, _ = _linear_problem(seed)
    prior_info = prior_r.T @ prior_r
    data = h.T @ (h @ truth)
    estimate = np.linalg.solve(prior_info + h.T @ h, prior_info @ prior_mean + data)
    x, x0 = _states_about(estimate, prior_mean)
    halved = phase_budget(x, final_r, x0, prior_r)["prior_halved"]
    spin_axis = x[X_OMEGA] / np.linalg.norm(x[X_OMEGA])
    for name, block in PRIOR_BLOCKS.items():
        scale = np.ones(len(ERROR_NAMES))
        scale[block] = 1.0 / HALVED
        narrower = scale[:, None] * prior_info * scale[None, :]
        information = narrower + h.T @ h
        again = np.linalg.solve(information, narrower @ prior_mean + data)
        shift_deg = np.degrees(spin_axis @ (again - estimate)[DX_THETA])
        assert halved[name]["shift_deg"] == pytest.approx(shift_deg, abs=LINEAR_TOLERANCE)
        g = np.zeros(len(ERROR_NAMES))
        g[DX_THETA] = spin_axis
        sigma_deg = np.degrees(np.sqrt(g @ np.linalg.solve(information, g)))
        assert halved[name]["sigma_deg"] == pytest.approx(sigma_deg, rel=LINEAR_TOLERANCE)


def test_on_the_default_spinner_the_alignment_priors_bound_the_phase(one_orbit):
    """The phase about the spin axis is what no reading sees: on the damped spinner of the
    default scenario its variance comes from the alignment priors (docs/validation.md)."""
    summary = json.loads((one_orbit / "rec" / "summary.json").read_text())
    share = summary["body_phase"]["variance_share"]
    alignments = sum(share[f"{s}_alignment_prior"] for s in ("sun", "mag", "hor"))
    assert alignments > 0.5
    assert all(-1e-9 <= share[name] <= 1 + 1e-9 for name in PRIOR_BLOCKS)
    assert 0.0 < summary["body_phase"]["sigma_deg"] < 1.0


def test_a_relabeled_body_moves_the_common_rotation_and_not_the_sensor_frames(one_orbit):
    """The body turned by 0.5 deg about the spin axis with every sensor frame turned back
    (the rotation no reading sees): ``evaluate`` puts all of it in the constant phase error
    and none in the sensor frames' errors, which the data determine."""
    solution = Solution.load(one_orbit / "rec")
    truth = Truth.load(one_orbit / "sim")
    spin_axis = np.array(solution.summary["body_phase"]["spin_axis_body"])
    turn = from_rotation_vector(np.radians(0.5) * spin_axis)
    config = filter_config(load_knowledge(one_orbit / "rec" / SPACECRAFT_COPY))
    final = copy.deepcopy(solution.summary["final"])
    for sensor in ("sun", "mag", "hor"):
        nominal = np.asarray(config[f"q_{sensor}_body_nominal"], float)
        back = compose(nominal, compose(conjugate(turn), conjugate(nominal)))
        final[f"dq_{sensor}"]["value"] = compose(final[f"dq_{sensor}"]["value"], back).tolist()
    relabeled = dataclasses.replace(
        solution,
        q_body_gcrs=compose(turn, solution.q_body_gcrs),
        summary={**solution.summary, "final": final},
    )
    before = evaluate(solution, truth)["body_phase"]
    after = evaluate(relabeled, truth)["body_phase"]
    # Second order in the two small rotations: 0.5 deg times the 0.1 deg error, about 1e-4 deg.
    assert after["constant_error_deg"] - before["constant_error_deg"] == pytest.approx(
        0.5, abs=1e-3
    )
    assert after["error_without_common_rotation_deg"] == pytest.approx(
        before["error_without_common_rotation_deg"], abs=1e-3
    )
    for sensor, figures in before["sensor_frame_error_deg"].items():
        for name, value in figures.items():
            assert after["sensor_frame_error_deg"][sensor][name] == pytest.approx(value, abs=1e-9)
    # The data determine each sensor's boresight far better than the body's phase.
    for sensor in ("sun", "hor"):
        assert before["sensor_frame_error_deg"][sensor]["boresight_deg"] < 0.05
