"""The body's phase about the spin axis: what the filter knows of it and what bounds it.

A rotation of the body frame with every sensor frame turned back changes no reading, so the
phase about the spin axis is held by knowledge (the alignment priors, the inertia prior), not
by the data (docs/validation.md, "The floor on the spin phase"). The budget here is computed
from the information the filter holds at the end of the arc (`R`, with `P = (RᵀR)⁻¹`) and the
information of the priors it started from (`Λ₀ = R₀ᵀR₀`), with `g` the error-state direction of
the attitude error about the spin axis (`δθ` along the final rate):

- the phase variance `σ² = gᵀPg`;
- the share of it that each prior's uncertainty makes, `(Pg)ᵀ Λ₀ₖ (Pg) / σ²` over prior block
  `k` (exact for a linear estimator: `σ² = Σₖ (Pg)ᵀΛₖ(Pg)` over every source of
  information, and the measurements and the process noise make the rest);
- the gain from each constant's prior error to the final phase error: a linear estimator's
  error is `P (Λ₀ (x₀ − x) + data terms)`, so the phase error the priors' errors leave is
  `gᵀPΛ₀(x₀ − x)`; ``prior_error_gain`` holds `Λ₀ P g` by state, so that anyone who knows
  (or, in a simulation, draws) the constants' true values can predict the constant phase
  error (`attrecon evaluate` does);
- what one prior's halving would do, without running again: with the prior information
  `Λ₀'` in place of `Λ₀` (the block's sigmas halved, `Δ = Λ₀' − Λ₀`), the final information
  becomes `P'⁻¹ = P⁻¹ + Δ` and the final estimate `x̂' = x̂ + P'Δ(x₀ ⊖ x̂)` (the data's part of
  the information vector is unchanged), so the phase moves by `gᵀP'Δ(x₀ ⊖ x̂)` and its sigma
  becomes `√(gᵀP'g)`. Exact for a linear estimator whose constants neither walk nor reset;
  the prior meant is the one the arc's last segment started from (the spacecraft file's, or
  a carried calibration).
"""

from __future__ import annotations

import numpy as np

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
    X_B_MAG,
    X_CO2_HEIGHT,
    X_D_INERTIA,
    X_K_E,
    X_OMEGA,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.rotations import compose, conjugate, rotation_vector

#: The priors whose share of the phase variance is reported, by the error-state block each
#: informs (the constants; the start's attitude and rate priors are forgotten within minutes).
PRIOR_BLOCKS = {
    "sun_alignment_prior": DX_THETA_SUN,
    "mag_alignment_prior": DX_THETA_MAG,
    "hor_alignment_prior": DX_THETA_HOR,
    "inertia_prior": DX_D_INERTIA,
    "mag_bias_prior": DX_B_MAG,
    "eddy_factor_prior": slice(DX_K_E, DX_K_E + 1),
    "co2_height_prior": DX_CO2_HEIGHT,
}


#: What-if factor on one prior block's sigmas reported in the budget.
HALVED = 0.5


def _covariance(sqrt_info: np.ndarray) -> np.ndarray:
    inverse = np.linalg.solve(sqrt_info, np.eye(len(sqrt_info)))
    return inverse @ inverse.T


def _prior_offset(final_x: np.ndarray, prior_x: np.ndarray) -> np.ndarray:
    """``x₀ ⊖ x̂``: the prior's mean in the error state about the final estimate, for the
    constants (zero elsewhere; a misalignment error is ``q = δq(δθ) ⊗ q̂`` in its sensor's
    axes, the rest additive)."""
    offset = np.zeros(len(ERROR_NAMES))
    for x_q, dx in ((X_Q_MAG, DX_THETA_MAG), (X_Q_SUN, DX_THETA_SUN), (X_Q_HOR, DX_THETA_HOR)):
        offset[dx] = rotation_vector(compose(prior_x[x_q], conjugate(final_x[x_q])))
    for x, dx in ((X_K_E, DX_K_E), (X_D_INERTIA, DX_D_INERTIA), (X_B_MAG, DX_B_MAG)):
        offset[dx] = prior_x[x] - final_x[x]
    offset[DX_CO2_HEIGHT] = prior_x[X_CO2_HEIGHT] - final_x[X_CO2_HEIGHT]
    return offset


def _with_prior_scaled(
    information: np.ndarray,
    covariance: np.ndarray,
    prior_info: np.ndarray,
    block,
    factor: float,
    g: np.ndarray,
    offset: np.ndarray,
) -> dict:
    """The phase's shift (deg) and sigma (deg) had ``block``'s prior sigmas been ``factor``
    times theirs (its correlations kept), from the final information (see the module)."""
    scale = np.ones(len(g))
    scale[block] = 1.0 / factor
    delta = scale[:, None] * prior_info * scale[None, :] - prior_info
    # Solved in the units of the present sigmas: the states' scales span many decades.
    units = np.sqrt(np.diag(covariance))
    scaled = units[:, None] * (information + delta) * units[None, :]
    p_g = units * np.linalg.solve(scaled, units * g)
    return {
        "shift_deg": float(np.degrees(p_g @ delta @ offset)),
        "sigma_deg": float(np.degrees(np.sqrt(g @ p_g))),
    }


def phase_budget(
    final_x: np.ndarray, final_r: np.ndarray, prior_x: np.ndarray, prior_r: np.ndarray
) -> dict:
    """The phase's 1-sigma at the arc's end, the share of its variance each prior makes, the
    gains from the constants' prior errors to the phase error (deg per unit of each error
    state) and what halving each prior would do (see the module). ``prior_x``, ``prior_r``:
    the reference state and square-root information the run started from."""
    final_x = np.asarray(final_x, float)
    final_r = np.asarray(final_r, float)
    omega = final_x[X_OMEGA]
    spin_axis = omega / np.linalg.norm(omega)
    g = np.zeros(len(ERROR_NAMES))
    g[DX_THETA] = spin_axis
    covariance = _covariance(final_r)
    p_g = covariance @ g
    variance = float(g @ p_g)
    prior_info = np.asarray(prior_r, float).T @ np.asarray(prior_r, float)
    constants = np.zeros(len(ERROR_NAMES), dtype=bool)
    shares = {}
    for name, block in PRIOR_BLOCKS.items():
        constants[block] = True
        part = p_g[block]
        shares[name] = float(part @ prior_info[block, block] @ part) / variance
    # With a calibration carried in, the constants' prior couples the blocks: the total is
    # then not the sum of the blocks' shares.
    part = p_g[constants]
    total = float(part @ prior_info[np.ix_(constants, constants)] @ part) / variance
    gain_deg = np.degrees(prior_info @ p_g)
    information = final_r.T @ final_r
    offset = _prior_offset(final_x, np.asarray(prior_x, float))
    halved = {
        name: _with_prior_scaled(information, covariance, prior_info, block, HALVED, g, offset)
        for name, block in PRIOR_BLOCKS.items()
    }
    return {
        "spin_axis_body": spin_axis.tolist(),
        "sigma_deg": float(np.degrees(np.sqrt(variance))),
        "variance_share": {
            **shares,
            "constants_priors": total,
            "data_and_dynamics": 1.0 - total,
        },
        "prior_error_gain_deg": {
            name: float(gain_deg[i]) for i, name in enumerate(ERROR_NAMES) if constants[i]
        },
        "prior_halved": halved,
    }
