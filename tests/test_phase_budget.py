"""The body phase's budget (estimation/phase.py) against a linear least-squares problem solved
independently, and on a simulated arc."""

import json

import numpy as np
import pytest

from attrecon.estimation.layout import DX_THETA, ERROR_NAMES, STATE_NAMES, X_OMEGA
from attrecon.estimation.phase import PRIOR_BLOCKS, phase_budget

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
    x = np.zeros(len(STATE_NAMES))
    x[X_OMEGA] = [0.01, -0.02, 0.12]
    budget = phase_budget(x, final_r, prior_r)

    # The estimate from the prior and the noise-free data, solved directly.
    prior_info = prior_r.T @ prior_r
    information = prior_info + h.T @ h
    estimate = np.linalg.solve(information, prior_info @ prior_mean + h.T @ (h @ truth))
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


def test_on_the_default_spinner_the_alignment_priors_bound_the_phase(one_orbit):
    """The phase about the spin axis is what no reading sees: on the damped spinner of the
    default scenario its variance comes from the alignment priors (docs/validation.md)."""
    summary = json.loads((one_orbit / "rec" / "summary.json").read_text())
    share = summary["body_phase"]["variance_share"]
    alignments = sum(share[f"{s}_alignment_prior"] for s in ("sun", "mag", "hor"))
    assert alignments > 0.5
    assert all(-1e-9 <= share[name] <= 1 + 1e-9 for name in PRIOR_BLOCKS)
    assert 0.0 < summary["body_phase"]["sigma_deg"] < 1.0
