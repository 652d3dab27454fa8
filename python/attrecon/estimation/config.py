"""The estimator's configuration and prior from the ground's knowledge: what the spacecraft
file says, in the names and units of the core's schema (``attrecon._core.schema()``)."""

from __future__ import annotations

import numpy as np

from attrecon import _core
from attrecon.estimation.layout import (
    DX_D_INERTIA,
    DX_THETA_HOR,
    DX_THETA_MAG,
    DX_THETA_SUN,
    STATE_NAMES,
    X_D_INERTIA,
    X_K_E,
    X_OMEGA,
    X_Q,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.estimation.start import Start
from attrecon.rotations import rotation_vector, sensor_frame_from_line_of_sight
from attrecon.scenario import Knowledge, SightingFrameSpec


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
    frame = aligning_frame(knowledge)
    if frame is not None:
        r0 = _with_shared_rotation(
            r0, frame_coupling(knowledge), np.radians(frame.alignment_prior_deg)
        )
    return x0, r0


#: The misalignment error states of the magnetometer, the sun sensor and the horizon sensor,
#: in the order of :func:`sensor_coupling`'s rows.
MISALIGNMENT_ROWS = np.r_[DX_THETA_MAG, DX_THETA_SUN, DX_THETA_HOR]
#: The error states a rotation of the body frame moves: the inertia error, then the sensors'
#: misalignments (the rows of :func:`frame_coupling`).
COUPLED_ROWS = np.r_[DX_D_INERTIA, MISALIGNMENT_ROWS]


def aligning_frame(knowledge: Knowledge) -> SightingFrameSpec | None:
    """The sighting frame whose uncertain mounting the estimator's body frame is tied to: the
    spacecraft file's only sighting frame, when its ``alignment_prior_deg`` is above 0
    (docs/models/estimator.md, "Sightings"); None otherwise."""
    frames = list(knowledge.sighting_frames.values())
    if len(frames) == 1 and frames[0].alignment_prior_deg > 0.0:
        return frames[0]
    return None


def sensor_coupling(knowledge: Knowledge) -> np.ndarray:
    """(9, 3): how a rotation ``ε`` of the body frame (body axes) moves the three sensors'
    misalignments (their own axes), ``θ_s → θ_s − A_s ε``, rows in MISALIGNMENT_ROWS' order."""
    return np.vstack(
        [_core.quat_to_dcm(np.asarray(q, float)[None, :])[0] for q in sensor_mountings(knowledge)]
    )


def sensor_mountings(knowledge: Knowledge) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nominal mountings of the magnetometer, the sun sensor and the horizon sensor."""
    return (
        knowledge.magnetometer.q_sensor_body,
        knowledge.sun_sensor.q_sensor_body,
        sensor_frame_from_line_of_sight(knowledge.horizon_sensor.line_of_sight_body),
    )


def inertia_coupling(inertia_kg_m2: np.ndarray) -> np.ndarray:
    """(6, 3): how a rotation ``ε`` of the body frame (body axes, ``x' = A(δq(ε)) x``) moves
    the inertia tensor's elements in the core's order, ``I' = A I Aᵀ ≈ I − [ε×] I + I [ε×]``."""
    inertia = np.asarray(inertia_kg_m2, float)
    columns = []
    for axis in np.eye(3):
        skew = np.array(
            [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]]
        )
        columns.append(inertia_elements(-skew @ inertia + inertia @ skew))
    return np.column_stack(columns)


def frame_coupling(knowledge: Knowledge) -> np.ndarray:
    """(15, 3): how a rotation ``ε`` of the body frame moves the error states of
    COUPLED_ROWS: the inertia's elements by :func:`inertia_coupling`, the misalignments by
    ``−G`` (:func:`sensor_coupling`)."""
    return np.vstack(
        [inertia_coupling(knowledge.spacecraft.inertia_kg_m2), -sensor_coupling(knowledge)]
    )


def _with_shared_rotation(r0: np.ndarray, coupling: np.ndarray, sigma_rad: float) -> np.ndarray:
    """The prior with the coupled states (COUPLED_ROWS) sharing an unknown rotation of the body
    frame of 1-sigma ``sigma_rad`` per axis (their covariance ``diag + σ² C Cᵀ``), as
    square-root information (upper triangular)."""
    information = r0.T @ r0
    rows = COUPLED_ROWS
    block = np.linalg.inv(information[np.ix_(rows, rows)])
    block = block + sigma_rad**2 * coupling @ coupling.T
    information[np.ix_(rows, rows)] = np.linalg.inv(block)
    return np.linalg.cholesky(information).T


def body_from_frame(
    knowledge: Knowledge, r0: np.ndarray, final_x: np.ndarray, final_r: np.ndarray
) -> dict:
    """With an aligning frame (:func:`aligning_frame`) the filter's body frame is the one in
    which that frame sits at its nominal mounting; the spacecraft file's body frame is that
    turned by ``ε`` (body axes), ``q_body = δq(−ε) ⊗ q_filter``. The inertia error and the
    sensors' misalignments carry what the data say of ``ε`` (their prior ``r0`` shares it):
    its estimate is the prior's regression on them, ``ε̂ = σ_p² Cᵀ S⁻¹ y``, and its covariance
    ``σ_p² (I − σ_p² Cᵀ S⁻¹ C) + K P_y Kᵀ`` (``y`` their final estimates, ``S`` their prior
    covariance from ``r0``, ``P_y`` their final one from ``final_r``, ``C`` the coupling)."""
    frame = aligning_frame(knowledge)
    sigma_p = np.radians(frame.alignment_prior_deg)
    coupling = frame_coupling(knowledge)
    rows = COUPLED_ROWS
    s = np.linalg.inv(r0.T @ r0)[np.ix_(rows, rows)]
    gain = sigma_p**2 * coupling.T @ np.linalg.inv(s)
    y = np.concatenate(
        [
            np.asarray(final_x[X_D_INERTIA], float),
            *(
                rotation_vector(np.asarray(final_x[x], float)[None, :])[0]
                for x in (X_Q_MAG, X_Q_SUN, X_Q_HOR)
            ),
        ]
    )
    covariance = np.linalg.inv(final_r.T @ final_r)[np.ix_(rows, rows)]
    epsilon = gain @ y
    epsilon_covariance = (
        sigma_p**2 * np.eye(3) - sigma_p**2 * gain @ coupling + gain @ covariance @ gain.T
    )
    return {
        "frame": frame.name,
        "rotation_vector_body_rad": epsilon.tolist(),
        "covariance_body_rad2": epsilon_covariance.tolist(),
        "inertia_coupling_kg_m2_per_rad": coupling[:6].tolist(),
        "q_sensor_body_nominal": {
            name: np.asarray(q, float).tolist()
            for name, q in zip(("mag", "sun", "hor"), sensor_mountings(knowledge), strict=True)
        },
    }
