"""Where each quantity sits in the estimator's reference state (37) and error state (33),
and the names of its measurement kinds and rejection reasons.

The Rust core owns them (``crates/attrecon-core/src/estimator/state.rs`` and ``schema.rs``);
the slices here are found from the names it exports, so the two cannot disagree.
"""

from __future__ import annotations

from attrecon import _core

#: The inertia error's elements, in the core's order.
INERTIA_ELEMENTS = ("xx", "yy", "zz", "xy", "xz", "yz")

_SCHEMA = _core.schema()
STATE_NAMES: tuple[str, ...] = tuple(_SCHEMA["state_names"])
ERROR_NAMES: tuple[str, ...] = tuple(_SCHEMA["error_names"])
#: Measurement kind names by code (the filter's ``meas_kind``, the residuals' ``kind``).
KIND_NAMES: tuple[str, ...] = tuple(_SCHEMA["measurement_kinds"])
#: Why a measurement was not used, by status code ("" for used).
REJECTION_REASONS: tuple[str, ...] = tuple(_SCHEMA["rejection_reasons"])


def _span(names: tuple[str, ...], members: list[str]) -> slice:
    first = names.index(members[0])
    if list(names[first : first + len(members)]) != members:
        raise RuntimeError(f"the core's layout does not hold {members} together")
    return slice(first, first + len(members))


def _xyz(pattern: str) -> list[str]:
    return [pattern.format(a) for a in "xyz"]


def _wxyz(pattern: str) -> list[str]:
    return [pattern.format(c) for c in "wxyz"]


X_OMEGA = _span(STATE_NAMES, _xyz("omega_{}_body_rad_s"))
X_Q = _span(STATE_NAMES, _wxyz("q_{}_body_gcrs"))
X_N_D = _span(STATE_NAMES, _xyz("n_d_{}_body_N_m"))
X_K_E = STATE_NAMES.index("k_e_N_m_s_T2")
X_D_INERTIA = _span(STATE_NAMES, [f"d_inertia_{e}_body_kg_m2" for e in INERTIA_ELEMENTS])
X_B_ERR = _span(STATE_NAMES, _xyz("b_err_{}_gcrs_nT"))
X_Q_MAG = _span(STATE_NAMES, _wxyz("q_{}_mag"))
X_B_MAG = _span(STATE_NAMES, _xyz("b_mag_{}_nT"))
X_Q_SUN = _span(STATE_NAMES, _wxyz("q_{}_sun"))
X_Q_HOR = _span(STATE_NAMES, _wxyz("q_{}_hor"))
X_CO2_HEIGHT = _span(STATE_NAMES, ["co2_height_bias_km", "co2_height_latitude_km"])

DX_OMEGA = _span(ERROR_NAMES, _xyz("omega_{}_body_rad_s"))
DX_THETA = _span(ERROR_NAMES, _xyz("theta_{}_body_rad"))
DX_N_D = _span(ERROR_NAMES, _xyz("n_d_{}_body_N_m"))
DX_K_E = ERROR_NAMES.index("k_e_N_m_s_T2")
DX_D_INERTIA = _span(ERROR_NAMES, [f"d_inertia_{e}_body_kg_m2" for e in INERTIA_ELEMENTS])
DX_B_ERR = _span(ERROR_NAMES, _xyz("b_err_{}_gcrs_nT"))
DX_THETA_MAG = _span(ERROR_NAMES, _xyz("theta_{}_mag_rad"))
DX_B_MAG = _span(ERROR_NAMES, _xyz("b_mag_{}_nT"))
DX_THETA_SUN = _span(ERROR_NAMES, _xyz("theta_{}_sun_rad"))
DX_THETA_HOR = _span(ERROR_NAMES, _xyz("theta_{}_hor_rad"))
DX_CO2_HEIGHT = _span(ERROR_NAMES, ["co2_height_bias_km", "co2_height_latitude_km"])
