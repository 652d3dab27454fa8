"""The attitude of a named frame of the spacecraft instead of the body's: ``body`` (the
default), the sensor frames ``sun``, ``mag`` and ``hor`` (their nominal mountings turned by
the solution's final misalignment estimates) and each sighting frame of the spacecraft file
(its mounting, taken as known) by its name.

A frame with mounting ``x_frame = A(q_fb) x_body`` has the attitude ``q_frame_gcrs = q_fb ⊗
q_body_gcrs`` and the rate ``A(q_fb) ω_body`` in its own axes. The attitude's 1-sigma about
the frame's axes is taken from the body's per-axis sigmas as if they were uncorrelated,
``σ_f,i = sqrt(Σ_j A_ij² σ_j²)``: exact for a mounting that permutes the body axes (a
payload across the spin axis), an approximation otherwise; the uncertainty of a sensor
frame's misalignment is not added.
"""

from __future__ import annotations

import numpy as np

from attrecon import _core
from attrecon.errors import AttreconError
from attrecon.estimation.layout import X_Q_HOR, X_Q_MAG, X_Q_SUN
from attrecon.rotations import compose, from_rotation_vector, sensor_frame_from_line_of_sight
from attrecon.scenario import Knowledge

BODY = "body"
#: The sensor frames by name: their nominal mounting and the parameters' misalignment stem.
SENSOR_FRAMES = ("sun", "mag", "hor")


def frame_names(knowledge: Knowledge) -> tuple[str, ...]:
    return (BODY, *SENSOR_FRAMES, *knowledge.sighting_frames)


def check_frame(knowledge: Knowledge, name: str) -> None:
    """Refuses a frame name the spacecraft file does not know."""
    if name not in frame_names(knowledge):
        raise AttreconError(
            f"--frame {name}: no such frame; the frames are {', '.join(frame_names(knowledge))} "
            f"(the sighting frames are the spacecraft file's [sighting_frames] tables)"
        )


def frame_mounting(
    knowledge: Knowledge, name: str, misalignment, body_turn: dict | None = None
) -> np.ndarray:
    """``q_frame_body`` of the frame ``name`` (scalar first). ``misalignment(sensor)``: the
    solution's final misalignment quaternion of a sensor frame (``sun``, ``mag``, ``hor``).
    ``body_turn``: the solution's ``body_from_sighting_frame``, whose frame is mounted at its
    nominal mounting turned by the estimated ``ε``, ``q_frame_body = q_nominal ⊗ δq(ε)``."""
    check_frame(knowledge, name)
    if name == BODY:
        return np.array([1.0, 0.0, 0.0, 0.0])
    if name in knowledge.sighting_frames:
        q = np.asarray(knowledge.sighting_frames[name].q_frame_body, dtype=float)
        if body_turn is not None and body_turn["frame"] == name:
            epsilon = np.asarray(body_turn["rotation_vector_body_rad"], dtype=float)
            q = compose(q, from_rotation_vector(epsilon[None, :]))[0]
        return q
    if name in SENSOR_FRAMES:
        nominal = {
            "sun": knowledge.sun_sensor.q_sensor_body,
            "mag": knowledge.magnetometer.q_sensor_body,
            "hor": sensor_frame_from_line_of_sight(knowledge.horizon_sensor.line_of_sight_body),
        }[name]
        dq = np.asarray(misalignment(name), dtype=float)
        return compose(dq / np.linalg.norm(dq), np.asarray(nominal, dtype=float))
    raise AssertionError(name)


def parameter_misalignment(parameters: dict):
    """A sensor's final misalignment quaternion from a solution's parameter table."""
    return lambda sensor: [float(parameters[f"dq_{c}_{sensor}"][-1]) for c in "wxyz"]


def state_misalignment(x_final: np.ndarray):
    """A sensor's final misalignment quaternion from the final reference state (37)."""
    blocks = {"sun": X_Q_SUN, "mag": X_Q_MAG, "hor": X_Q_HOR}
    return lambda sensor: x_final[blocks[sensor]]


def in_frame(q_frame_body: np.ndarray, q_body_gcrs, omega_body_rad_s, sigma_att_body_deg):
    """``(q_frame_gcrs (N, 4) with w >= 0, omega_frame_rad_s (N, 3), sigma_att_frame_deg (N,
    3))`` of a frame with mounting ``q_frame_body``."""
    a = _core.quat_to_dcm(np.asarray(q_frame_body, dtype=float)[None, :])[0]
    q = compose(np.asarray(q_frame_body, dtype=float), np.asarray(q_body_gcrs, dtype=float))
    q = np.where(q[:, :1] < 0.0, -q, q)
    omega = np.asarray(omega_body_rad_s) @ a.T
    sigma = np.sqrt((np.asarray(sigma_att_body_deg) ** 2) @ (a**2).T)
    return q, omega, sigma


def frame_columns(name: str, columns: dict, q_frame_body: np.ndarray) -> dict:
    """An attitude table's columns (docs/products.md) in the frame ``name``: the body's
    quaternion, rate and sigmas replaced by the frame's, named by it; the times as they
    are."""
    body = {
        "q": np.column_stack([columns[f"q_{c}_body_gcrs"] for c in "wxyz"]),
        "omega": np.column_stack([columns[f"omega_{a}_body_rad_s"] for a in "xyz"]),
        "sigma": np.column_stack([columns[f"sigma_att_{a}_body_deg"] for a in "xyz"]),
    }
    q, omega, sigma = in_frame(q_frame_body, body["q"], body["omega"], body["sigma"])
    sigma_omega = None
    if "sigma_omega_x_body_rad_s" in columns:
        body_sigma = np.column_stack([columns[f"sigma_omega_{a}_body_rad_s"] for a in "xyz"])
        sigma_omega = in_frame(q_frame_body, body["q"], body["omega"], body_sigma)[2]
    out = {}
    for key, value in columns.items():
        if key.startswith("q_") and key.endswith("_body_gcrs"):
            i = "wxyz".index(key[2])
            out[f"q_{key[2]}_{name}_gcrs"] = q[:, i]
        elif key.startswith("omega_") and key.endswith("_body_rad_s"):
            out[f"omega_{key[6]}_{name}_rad_s"] = omega[:, "xyz".index(key[6])]
        elif key.startswith("sigma_att_") and key.endswith("_body_deg"):
            out[f"sigma_att_{key[10]}_{name}_deg"] = sigma[:, "xyz".index(key[10])]
        elif key.startswith("sigma_omega_") and key.endswith("_body_rad_s"):
            out[f"sigma_omega_{key[12]}_{name}_rad_s"] = sigma_omega[:, "xyz".index(key[12])]
        else:
            out[key] = value
    return out
