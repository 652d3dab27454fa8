"""``attrecon evaluate``: a solution against a simulator's truth.

Attitude error is the principal angle of ``q_est ⊗ q_true⁻¹``; its body-frame components
``δθ`` split it into the spin-axis pointing error (the angle between the estimated and true
body +z axes) and the spin-phase error (the twist about +z). Consistency figures compare the
errors with the solution's own 1-sigma values (docs/products.md defines each figure).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from attrecon import _core
from attrecon.errors import AttreconError, AttreconWarning
from attrecon.products.solution import Solution, read_table
from attrecon.rotations import compose, conjugate, error_rotation_vector
from attrecon.textfiles import read_text
from attrecon.times import Time

#: The paper's rate criterion applies from this long after the start [s].
RATE_SETTLING_S = 560.0
#: Default start of the statistics, seconds after the solution's start.
DEFAULT_AFTER_S = 600.0
#: The 3-dof chi-square value with the tail probability of a 1-D 3-sigma event (0.27 %).
CHI2_3DOF_3SIGMA = 14.156
#: The columns of the simulator's truth.csv that the evaluation reads, with their types.
TRUTH_COLUMNS = {
    "time_utc": pa.string(),
    **{f"q_{a}_body_gcrs": pa.float64() for a in "wxyz"},
    **{f"omega_{a}_body_rad_s": pa.float64() for a in "xyz"},
}


@dataclass(frozen=True)
class Truth:
    times: Time
    q_body_gcrs: np.ndarray
    omega_body_rad_s: np.ndarray
    parameters: dict
    #: The simulator's output folder it was read from (None when made otherwise).
    folder: Path | None = None

    @classmethod
    def load(cls, folder: str | Path) -> Truth:
        folder = Path(folder)
        # Only the columns used, as a stream: a month's truth.csv holds 2.6 million rows of
        # about 70 columns (loaded whole: 3.6 GB at the peak; so: 1.8 GB, most of it the
        # time stamps' parsing).
        table = read_table(folder / "truth.csv", TRUTH_COLUMNS)
        parameters_path = folder / "truth_parameters.json"
        if not parameters_path.is_file():
            raise AttreconError(f"{folder} holds no truth_parameters.json: not a truth folder")
        return cls(
            times=Time.from_utc(table["time_utc"].astype(str)),
            q_body_gcrs=np.column_stack([table[f"q_{a}_body_gcrs"] for a in "wxyz"]),
            omega_body_rad_s=np.column_stack([table[f"omega_{a}_body_rad_s"] for a in "xyz"]),
            parameters=json.loads(read_text(parameters_path)),
            folder=folder,
        )


def statistics(values: np.ndarray) -> dict:
    """rms, p95, p99 and max of non-negative values (None each when there are none)."""
    if values.size == 0:
        return {"rms": None, "p95": None, "p99": None, "max": None}
    return {
        "rms": float(np.sqrt(np.mean(values**2))),
        "p95": float(np.percentile(values, 95)),
        "p99": float(np.percentile(values, 99)),
        "max": float(values.max()),
    }


def common_epochs(a: Time, b: Time) -> tuple[np.ndarray, np.ndarray]:
    """Indices into ``a`` and ``b`` of the epochs they share (to the microsecond), in time
    order; empty when they share none."""
    a_us = np.round(np.atleast_1d(a.tai_ns) / 1000).astype(np.int64)
    b_us = np.round(np.atleast_1d(b.tai_ns) / 1000).astype(np.int64)
    _, ia, ib = np.intersect1d(a_us, b_us, return_indices=True)
    return ia, ib


def matched_epochs(solution: Solution, truth: Truth) -> tuple[np.ndarray, np.ndarray]:
    """Indices of solution and truth epochs that coincide (to the microsecond)."""
    ia, ib = common_epochs(solution.times, truth.times)
    if ia.size == 0:
        raise AttreconError("the solution and the truth have no epoch in common")
    return ia, ib


def attitude_difference(q_est: np.ndarray, q_true: np.ndarray):
    """Per row of quaternions (``q_body_ref``): δθ in body axes (rad), the principal angle, the
    angle between the body +z axes and the twist about +z (deg)."""
    dtheta = error_rotation_vector(q_est, q_true)
    angle = np.degrees(np.linalg.norm(dtheta, axis=1))
    z = np.array([0.0, 0.0, 1.0])
    axis_est = _core.quat_rotate(conjugate(q_est), z)
    axis_true = _core.quat_rotate(conjugate(q_true), z)
    spin_axis = np.degrees(
        np.arctan2(
            np.linalg.norm(np.cross(axis_est, axis_true), axis=1),
            np.sum(axis_est * axis_true, axis=1),
        )
    )
    dq = compose(q_est, conjugate(q_true))
    dq = np.where(dq[:, :1] < 0, -dq, dq)
    # Swing-twist: the twist about body +z of the error rotation.
    phase = np.degrees(2.0 * np.arctan2(dq[:, 3], dq[:, 0]))
    phase = (phase + 180.0) % 360.0 - 180.0
    return dtheta, angle, spin_axis, np.abs(phase)


def attitude_errors(solution: Solution, truth: Truth):
    """Per matched epoch: t_s, δθ body (rad), principal angle, spin-axis and spin-phase
    errors (deg), and the index pairs."""
    ia, ib = matched_epochs(solution, truth)
    dtheta, angle, spin_axis, phase = attitude_difference(
        solution.q_body_gcrs[ia], truth.q_body_gcrs[ib]
    )
    return solution.t_s[ia], dtheta, angle, spin_axis, phase, ia, ib


#: An epoch is "without horizon crossings" when the nearest crossing is this far [s]: two
#: spin periods of the default scenario.
NO_HORIZON_S = 100.0


def horizon_gap_mask(solution: Solution, t_s: np.ndarray) -> np.ndarray:
    """Epochs farther than NO_HORIZON_S from every horizon crossing the solution used."""
    path = solution.folder / "residuals.csv"
    if not path.is_file():
        return np.zeros(len(t_s), dtype=bool)
    residuals = read_table(path)
    crossings = np.sort(residuals["t_s"][np.asarray(residuals["sensor"]).astype(str) == "horizon"])
    if crossings.size == 0:
        return np.ones(len(t_s), dtype=bool)
    k = np.searchsorted(crossings, t_s)
    before = crossings[np.clip(k - 1, 0, len(crossings) - 1)]
    after = crossings[np.clip(k, 0, len(crossings) - 1)]
    nearest = np.minimum(np.abs(t_s - before), np.abs(t_s - after))
    return nearest > NO_HORIZON_S


def _co2_height_errors(summary: dict, final: dict, truth_parameters: dict):
    """The CO2 horizon profile's final error (bias, latitude term; km) and in its sigmas,
    against the truth's ``h0 + dh cos 2φ`` taken relative to the height the ground assumed;
    None for solutions without the profile or truths without the model."""
    model = truth_parameters.get("co2_height_model")
    estimate = final.get("co2_height_km")
    nominal = summary.get("settings", {}).get("config", {}).get("co2_height_km")
    if model is None or estimate is None or nominal is None:
        return None, None
    error = np.array(estimate["value"]) - [model["h0_km"] - nominal, model["dh_km"]]
    return error.tolist(), (error / np.array(estimate["sigma"])).tolist()


def rate_errors(omega_est: np.ndarray, omega_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per epoch (rows of body rates, rad/s): ``|ω_est − ω_true| / |ω_true|`` and its part along
    the true rate vector, the spin rate's relative error (what a spin-phase drift integrates).
    The rest lies across the rate vector: the error of its direction in the body (the spin
    axis within the body, the nutation)."""
    delta = omega_est - omega_true
    rate_sq = np.sum(omega_true**2, axis=1)
    total = np.linalg.norm(delta, axis=1) / np.sqrt(rate_sq)
    along = np.abs(np.sum(delta * omega_true, axis=1)) / rate_sq
    return total, along


def common_misalignment_deg(solution: Solution, truth: Truth) -> dict | None:
    """The body rotation that the three misalignment priors alone would leave.

    A rotation common to the body and all three sensor frames changes no measurement, so the
    data fix each sensor's frame and the priors (zero-mean, 1-sigma per axis from the
    spacecraft file) share the truth misalignments between the sensors and the body: the
    least-squares body error is ``e = Σ A_i^T δθ_i / σ_i² / Σ 1/σ_i²`` (``δθ_i`` the truth
    misalignment in sensor axes, ``A_i`` the nominal mounting). Only the dynamics can do better,
    and only for the spin axis (the spin phase is nearly free). None without the spacecraft
    file.
    """
    from attrecon.estimation.config import filter_config
    from attrecon.products.solution import SPACECRAFT_COPY
    from attrecon.rotations import rotation_vector
    from attrecon.scenario import load_knowledge

    path = solution.folder / SPACECRAFT_COPY
    if not path.is_file():
        return None
    knowledge = load_knowledge(path)
    config = filter_config(knowledge)
    ground = knowledge.ground
    weighted, weights = np.zeros(3), 0.0
    for sensor, prior_deg in (
        ("sun", ground.sun_misalignment_prior_deg),
        ("mag", ground.mag_misalignment_prior_deg),
        ("hor", ground.hor_misalignment_prior_deg),
    ):
        theta_sensor = rotation_vector(np.array(truth.parameters["misalignment"][f"dq_{sensor}"]))
        a_sensor_body = _core.quat_to_dcm(np.asarray(config[f"q_{sensor}_body_nominal"], float))
        weighted += a_sensor_body.T @ theta_sensor / prior_deg**2
        weights += 1.0 / prior_deg**2
    body_deg = np.degrees(weighted / weights)
    return {
        "body_deg": body_deg.tolist(),
        "spin_axis_deg": float(np.hypot(body_deg[0], body_deg[1])),
        "spin_phase_deg": float(abs(body_deg[2])),
    }


def _prior_errors(solution: Solution, truth: Truth) -> dict[str, float] | None:
    """The constants' prior errors ``x₀ ⊖ x_true`` by error-state name (the priors' means:
    no misalignment, the nominal inertia, no bias, the spacecraft file's eddy factor and CO2
    height); None without the spacecraft file the solution was made with."""
    from attrecon.estimation.layout import INERTIA_ELEMENTS
    from attrecon.products.solution import SPACECRAFT_COPY
    from attrecon.rotations import rotation_vector
    from attrecon.scenario import load_knowledge

    path = solution.folder / SPACECRAFT_COPY
    p = truth.parameters
    if not path.is_file() or "misalignment" not in p:
        return None
    knowledge = load_knowledge(path)
    errors = {}
    for sensor in ("mag", "sun", "hor"):
        theta = -rotation_vector(np.array(p["misalignment"][f"dq_{sensor}"]))
        errors.update({f"theta_{a}_{sensor}_rad": v for a, v in zip("xyz", theta, strict=True)})
    d_inertia = np.array(p["inertia_kg_m2"]) - knowledge.spacecraft.inertia_kg_m2
    pairs = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2), "xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
    for element in INERTIA_ELEMENTS:
        errors[f"d_inertia_{element}_body_kg_m2"] = -float(d_inertia[pairs[element]])
    for axis, bias in zip("xyz", p["mag_bias_nT"], strict=True):
        errors[f"b_mag_{axis}_nT"] = -float(bias)
    errors["k_e_N_m_s_T2"] = knowledge.ground.eddy_factor_prior_N_m_s_T2 - p["eddy_factor_N_m_s_T2"]
    model = p.get("co2_height_model")
    if model is not None:
        errors["co2_height_bias_km"] = -(model["h0_km"] - knowledge.horizon_sensor.co2_height_km)
        errors["co2_height_latitude_km"] = -model["dh_km"]
    return errors


def sensor_frame_errors_deg(solution: Solution, truth: Truth, ia, ib, late) -> dict | None:
    """The rms attitude error (deg) of each sensor's frame, ``q_mis ⊗ q_nominal ⊗ q_body_gcrs``
    with the solution's final misalignments against the truth's, whatever rotation the body
    frame shares with every sensor frame: of its boresight (+z: the sun sensor's view of the
    Sun, the horizon sensor's line of sight), which its own data determine, and about it,
    which a two-axis sun sensor and a one-angle horizon sensor do not see. None without the
    spacecraft file the solution was made with."""
    from attrecon.estimation.config import filter_config
    from attrecon.products.solution import SPACECRAFT_COPY
    from attrecon.rotations import compose, error_rotation_vector
    from attrecon.scenario import load_knowledge

    path = solution.folder / SPACECRAFT_COPY
    final = solution.summary.get("final", {})
    if not path.is_file() or "misalignment" not in truth.parameters or "dq_sun" not in final:
        return None
    config = filter_config(load_knowledge(path))
    q_body_est = solution.q_body_gcrs[ia][late]
    q_body_true = truth.q_body_gcrs[ib][late]
    out = {}
    for sensor in ("sun", "mag", "hor"):
        nominal = np.asarray(config[f"q_{sensor}_body_nominal"], float)
        q_est = compose(np.array(final[f"dq_{sensor}"]["value"]), nominal)
        q_true = compose(np.array(truth.parameters["misalignment"][f"dq_{sensor}"]), nominal)
        error = error_rotation_vector(compose(q_est, q_body_est), compose(q_true, q_body_true))
        out[sensor] = {
            "boresight_deg": float(np.degrees(np.sqrt(np.mean(np.sum(error[:, :2] ** 2, axis=1))))),
            "about_boresight_deg": float(np.degrees(np.sqrt(np.mean(error[:, 2] ** 2)))),
        }
    return out


def body_phase_figures(
    solution: Solution, truth: Truth, dtheta: np.ndarray, late, ia, ib
) -> dict | None:
    """The body's attitude error split into the rotation common to the body and every sensor
    frame about the spin axis (its constant phase error, which no reading sees) and what is
    left without it, beside the attitude error of each sensor frame (which the data
    determine) and what the solution's ``body_phase`` budget predicts from the truth's
    constants: ``gᵀPΛ₀(x₀ ⊖ x)``, in total and per prior."""
    budget = solution.summary.get("body_phase")
    errors = _prior_errors(solution, truth)
    if budget is None or errors is None or not late.any():
        return None
    from attrecon.estimation.layout import ERROR_NAMES
    from attrecon.estimation.phase import PRIOR_BLOCKS

    spin_axis = np.array(budget["spin_axis_body"])
    common_rad = float(np.mean(dtheta[late] @ spin_axis))
    measured = float(np.degrees(common_rad))
    without = dtheta[late] - common_rad * spin_axis
    gain = budget["prior_error_gain_deg"]
    by_prior = {
        name: float(sum(gain[n] * errors[n] for n in ERROR_NAMES[block] if n in errors))
        for name, block in PRIOR_BLOCKS.items()
    }
    return {
        "constant_error_deg": measured,
        "error_without_common_rotation_deg": float(
            np.degrees(np.sqrt(np.mean(np.sum(without**2, axis=1))))
        ),
        "sensor_frame_error_deg": sensor_frame_errors_deg(solution, truth, ia, ib, late),
        "sigma_deg": budget["sigma_deg"],
        "predicted_from_priors_deg": float(sum(by_prior.values())),
        "predicted_by_prior_deg": by_prior,
    }


def _check_same_spacecraft(solution: Solution, truth: Truth) -> None:
    """Warn when the truth's folder holds another spacecraft file than the solution was made
    with: the figures would compare two different runs."""
    from attrecon.products.solution import SPACECRAFT_COPY

    if truth.folder is None:
        return
    ours, theirs = solution.folder / SPACECRAFT_COPY, truth.folder / "spacecraft.toml"
    if ours.is_file() and theirs.is_file() and ours.read_bytes() != theirs.read_bytes():
        warnings.warn(
            f"{theirs} differs from the spacecraft file the solution was made with ({ours}): "
            "is this the truth of the same simulation?",
            AttreconWarning,
            stacklevel=3,
        )


def claimed_accuracy(solution: Solution, ia: np.ndarray, late: np.ndarray, settled: np.ndarray):
    """What the solution's own 1-sigma promises over the same epochs as the errors: the
    statistics of the attitude sigma's magnitude (a consistent solution's
    ``attitude_error_deg`` has about its rms), the median sigma about each body axis, and the
    rate's 1-sigma magnitude relative to the rate. Where these exceed a criterion, no estimator
    with the same information can be expected to meet it (the filter is the best causal one,
    the smoother uses all the data)."""
    sigma_deg = solution.sigma_att_body_deg[ia]
    sigma_rate = np.linalg.norm(solution.sigma_omega_body_rad_s[ia], axis=1)
    rate = np.linalg.norm(solution.omega_body_rad_s[ia], axis=1)
    return {
        "attitude_sigma_deg": statistics(np.linalg.norm(sigma_deg[late], axis=1)),
        "attitude_sigma_body_median_deg": np.median(sigma_deg[late], axis=0).tolist()
        if late.any()
        else None,
        "rate_sigma_rel_after_560s": statistics(sigma_rate[settled] / rate[settled])
        if settled.any()
        else None,
    }


def evaluate(
    solution: Solution, truth: Truth, after_s: float = DEFAULT_AFTER_S, final_key: str = "final"
) -> dict:
    """The figures of docs/products.md; ``final_key`` picks the end estimates from the summary
    (``final`` for the solution itself, ``filter_final`` for the forward filter's)."""
    _check_same_spacecraft(solution, truth)
    if solution.summary.get("estimator") == "gyro":
        return evaluate_gyro(solution, truth, after_s, final_key)
    t_s, dtheta, angle, spin_axis, phase, ia, ib = attitude_errors(solution, truth)
    start_s = float(solution.summary["start"]["t_s"])
    late = t_s >= start_s + after_s
    if not late.any():
        raise AttreconError(
            f"no epoch the solution and the truth share is {after_s:g} s or more after the "
            f"start (the solution runs {float(solution.t_s[-1]) - start_s:.0f} s from it); "
            "give a smaller --after"
        )
    sigma_rad = np.radians(solution.sigma_att_body_deg[ia])
    nees = np.sum((dtheta / sigma_rad) ** 2, axis=1)

    rate_rel, spin_rate_rel = rate_errors(solution.omega_body_rad_s[ia], truth.omega_body_rad_s[ib])
    settled = t_s >= start_s + RATE_SETTLING_S

    start = solution.summary["start"]
    start_time = Time.from_utc(start["time_utc"])
    k = int(np.argmin(np.abs(truth.times.tai_ns - start_time.tai_ns)))
    init_error = float(_core.quat_angle_deg(np.array(start["q_body_gcrs"]), truth.q_body_gcrs[k]))

    final = solution.summary[final_key]
    p = truth.parameters
    bias_error = np.array(final["b_mag_nT"]["value"]) - np.array(p["mag_bias_nT"])
    bias_sigma = np.array(final["b_mag_nT"]["sigma"])
    eddy_true = p["eddy_factor_N_m_s_T2"]
    eddy_error = final["k_e_N_m_s_T2"]["value"] - eddy_true
    eddy_sigma = final["k_e_N_m_s_T2"]["sigma"]
    co2_error, co2_sigmas = _co2_height_errors(solution.summary, final, p)
    misalignment = {}
    for sensor in ("mag", "sun", "hor"):
        q_est = np.array(final[f"dq_{sensor}"]["value"])
        misalignment[sensor] = float(
            _core.quat_angle_deg(q_est, np.array(p["misalignment"][f"dq_{sensor}"]))
        )
    return {
        "after_s": after_s,
        "epochs": int(late.sum()),
        "init_error_deg": init_error,
        "attitude_error_deg": statistics(angle[late]),
        "attitude_error_deg_without_horizon": statistics(
            angle[late & horizon_gap_mask(solution, t_s)]
        ),
        "spin_axis_error_deg": statistics(spin_axis[late]),
        "spin_phase_error_deg": statistics(phase[late]),
        "rate_error_rel_max_after_560s": float(rate_rel[settled].max()) if settled.any() else None,
        "rate_error_rel_after_560s": statistics(rate_rel[settled]) if settled.any() else None,
        "spin_rate_error_rel_after_560s": statistics(spin_rate_rel[settled])
        if settled.any()
        else None,
        "mag_bias_error_nT": bias_error.tolist(),
        "mag_bias_error_sigmas": (bias_error / bias_sigma).tolist(),
        "eddy_factor_rel_error": float(eddy_error / eddy_true) if eddy_true else None,
        "eddy_factor_error_sigmas": float(eddy_error / eddy_sigma),
        "co2_height_error_km": co2_error,
        "co2_height_error_sigmas": co2_sigmas,
        "misalignment_error_deg": misalignment,
        "common_misalignment_deg": common_misalignment_deg(solution, truth),
        "body_phase": body_phase_figures(solution, truth, dtheta, late, ia, ib),
        "attitude_error_body_mean_deg": np.degrees(dtheta[late].mean(axis=0)).tolist()
        if late.any()
        else None,
        **claimed_accuracy(solution, ia, late, settled),
        "fraction_outside_3sigma": float(np.mean(nees[late] > CHI2_3DOF_3SIGMA))
        if late.any()
        else None,
        "nees_mean": float(np.mean(nees[late])) if late.any() else None,
        "nees_dof": 3,
    }


def evaluate_gyro(solution: Solution, truth: Truth, after_s: float, final_key: str) -> dict:
    """The gyro estimator's figures (docs/products.md, "The gyro estimator"): the attitude
    error and its consistency as for the spinner, the gyro's bias (against the truth's
    initial bias: the truth's walks from it), matrix and the magnetometer bias."""
    t_s, dtheta, angle, _, _, ia, ib = attitude_errors(solution, truth)
    start_s = float(solution.summary["start"]["t_s"])
    late = t_s >= start_s + after_s
    if not late.any():
        raise AttreconError(
            f"no epoch the solution and the truth share is {after_s:g} s or more after the "
            "start; give a smaller --after"
        )
    sigma_rad = np.radians(solution.sigma_att_body_deg[ia])
    nees = np.sum((dtheta / sigma_rad) ** 2, axis=1)
    rate_rel, _ = rate_errors(solution.omega_body_rad_s[ia], truth.omega_body_rad_s[ib])
    final = solution.summary[final_key]
    p = truth.parameters
    start = solution.summary["start"]
    k = int(np.argmin(np.abs(truth.times.tai_ns - Time.from_utc(start["time_utc"]).tai_ns)))
    figures = {
        "after_s": after_s,
        "epochs": int(late.sum()),
        "init_error_deg": float(
            _core.quat_angle_deg(np.array(start["q_body_gcrs"]), truth.q_body_gcrs[k])
        ),
        "attitude_error_deg": statistics(angle[late]),
        "rate_error_rel": statistics(rate_rel[late]),
        "attitude_error_body_mean_deg": np.degrees(dtheta[late].mean(axis=0)).tolist(),
        **claimed_accuracy(solution, ia, late, late),
        "fraction_outside_3sigma": float(np.mean(nees[late] > CHI2_3DOF_3SIGMA)),
        "nees_mean": float(np.mean(nees[late])),
        "nees_dof": 3,
    }
    bias = np.array([final[f"b_mag_{a}_nT"]["value"] for a in "xyz"])
    sigma = np.array([final[f"b_mag_{a}_nT"]["sigma"] for a in "xyz"])
    figures["mag_bias_error_nT"] = (bias - np.array(p["mag_bias_nT"])).tolist()
    figures["mag_bias_error_sigmas"] = ((bias - np.array(p["mag_bias_nT"])) / sigma).tolist()
    if "gyro" in p:
        gyro = p["gyro"]
        bias = np.array([final[f"b_gyro_{a}_rad_s"]["value"] for a in "xyz"])
        sigma = np.array([final[f"b_gyro_{a}_rad_s"]["sigma"] for a in "xyz"])
        error = bias - np.array(gyro["initial_bias_rad_s"])
        figures["gyro_bias_error_rad_s"] = error.tolist()
        figures["gyro_bias_error_sigmas"] = (error / sigma).tolist()
        names = [
            f"gyro_scale_{i}" if i == j else f"gyro_misalignment_{i}{j}"
            for i in "xyz"
            for j in "xyz"
        ]
        matrix = np.array([final[n]["value"] for n in names]).reshape(3, 3)
        matrix_sigma = np.array([final[n]["sigma"] for n in names]).reshape(3, 3)
        matrix_error = matrix - (np.array(gyro["matrix_M"]) - np.eye(3))
        figures["gyro_matrix_error"] = matrix_error.tolist()
        figures["gyro_matrix_error_sigmas_max"] = float(np.max(np.abs(matrix_error / matrix_sigma)))
    return figures
