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
  error (`attrecon evaluate` does).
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
    X_OMEGA,
)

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


def _covariance(sqrt_info: np.ndarray) -> np.ndarray:
    inverse = np.linalg.solve(sqrt_info, np.eye(len(sqrt_info)))
    return inverse @ inverse.T


def phase_budget(final_x: np.ndarray, final_r: np.ndarray, prior_r: np.ndarray) -> dict:
    """The phase's 1-sigma at the arc's end, the share of its variance each prior makes, and
    the gains from the constants' prior errors to the phase error (deg per unit of each
    error state; see the module)."""
    omega = np.asarray(final_x[X_OMEGA], float)
    spin_axis = omega / np.linalg.norm(omega)
    g = np.zeros(len(ERROR_NAMES))
    g[DX_THETA] = spin_axis
    p_g = _covariance(np.asarray(final_r, float)) @ g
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
    }
