"""The estimator's configuration and prior from the ground's knowledge: what the spacecraft
file says, in the names and units of the core's schema (``attrecon._core.schema()``)."""

from __future__ import annotations

import numpy as np

from attrecon import _core
from attrecon.estimation.layout import STATE_NAMES, X_K_E, X_OMEGA, X_Q, X_Q_HOR, X_Q_MAG, X_Q_SUN
from attrecon.estimation.start import Start
from attrecon.rotations import sensor_frame_from_line_of_sight
from attrecon.scenario import Knowledge


def filter_config(knowledge: Knowledge) -> dict:
    """The estimator's configuration: the nominal inertia and mountings, the sensors' noise,
    and every tuning knob of the ``[ground]`` table under its schema name."""
    return {
        "inertia_body_kg_m2": knowledge.spacecraft.inertia_kg_m2,
        "q_sun_body_nominal": knowledge.sun_sensor.q_sensor_body,
        "q_mag_body_nominal": knowledge.magnetometer.q_sensor_body,
        "q_hor_body_nominal": sensor_frame_from_line_of_sight(
            knowledge.horizon_sensor.line_of_sight_body
        ),
        "sun_sigma_rad": np.radians(knowledge.sun_sensor.noise_deg),
        # The white part only: the field model's error is estimated (Gauss-Markov states).
        "mag_sigma_nT": knowledge.magnetometer.noise_nT,
        "horizon_timing_sigma_s": knowledge.horizon_sensor.timing_noise_s,
        "co2_height_km": knowledge.horizon_sensor.co2_height_km,
        "horizon_field_of_view_half_rad": np.radians(
            knowledge.horizon_sensor.field_of_view_half_deg
        ),
        **knowledge.ground.knobs,
    }


def inertia_elements(inertia_kg_m2) -> np.ndarray:
    """The six independent elements of an inertia tensor, in the core's order (xx yy zz xy xz
    yz)."""
    i = np.asarray(inertia_kg_m2, float)
    return np.array([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def prior(knowledge: Knowledge, start: Start) -> tuple[np.ndarray, np.ndarray]:
    """The reference state at the start (the prior mean) and its square-root information."""
    g = knowledge.ground
    identity = [1.0, 0.0, 0.0, 0.0]
    # Disturbance torque, magnetometer bias and field-model error start at zero.
    x0 = np.zeros(len(STATE_NAMES))
    x0[X_OMEGA] = start.omega_body_rad_s
    x0[X_Q] = start.q_body_gcrs
    x0[X_K_E] = g.eddy_factor_prior_N_m_s_T2
    for misalignment in (X_Q_MAG, X_Q_SUN, X_Q_HOR):
        x0[misalignment] = identity
    r0 = _core.a_priori_sqrt_info(
        {
            "omega_sigma_rad_s": g.rate_prior_rad_s,
            "attitude_sigma_rad": np.radians(g.attitude_prior_deg),
            "n_d_sigma_N_m": g.disturbance_torque_prior_N_m,
            "k_e_sigma_N_m_s_T2": g.eddy_factor_prior_sigma_N_m_s_T2,
            "mag_misalignment_sigma_rad": np.radians(g.mag_misalignment_prior_deg),
            "mag_bias_sigma_nT": g.mag_bias_prior_sigma_nT,
            "sun_misalignment_sigma_rad": np.radians(g.sun_misalignment_prior_deg),
            "hor_misalignment_sigma_rad": np.radians(g.hor_misalignment_prior_deg),
            "field_error_sigma_nT": max(g.knobs["field_model_error_nT"], 1e-3),
            "inertia_sigma_kg_m2": g.inertia_prior_fraction
            * np.abs(inertia_elements(knowledge.spacecraft.inertia_kg_m2)),
            "co2_height_bias_sigma_km": g.co2_height_bias_prior_km,
            "co2_height_latitude_sigma_km": g.co2_height_latitude_prior_km,
        }
    )
    return x0, r0
