"""The solution folder's products (docs/products.md) from an estimation run: the attitude
tables and the AEM, the parameters, the residuals and the summary, with copies of the orbit
and spacecraft files so that the folder alone serves ``attitude-at``."""

from __future__ import annotations

import json
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from attrecon import _core
from attrecon.estimation.layout import (
    DX_THETA,
    KIND_NAMES,
    REJECTION_REASONS,
    X_D_INERTIA,
    X_OMEGA,
    X_Q,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.estimation.run import Reconstitution
from attrecon.io import write_csv, write_parquet
from attrecon.products.aem import write_aem
from attrecon.products.frame_output import BODY, frame_columns, frame_mounting, state_misalignment
from attrecon.products.solution import (
    ORBIT_COPY,
    SPACECRAFT_COPY,
    attitude_columns,
    final_estimates,
    parameter_columns,
    parameter_rows,
    segment_starts,
)
from attrecon.rotations import compose, from_rotation_vector
from attrecon.scenario import load_knowledge
from attrecon.times import Time

#: What a solution folder holds (docs/products.md): a rerun into the folder removes those of
#: an earlier run that it does not write itself (a smoothed run's filter table, another orbit
#: file's copy).
SOLUTION_PRODUCTS = (
    "attitude.csv",
    "attitude.parquet",
    "attitude.aem",
    "attitude_filter.csv",
    # The tables in a named frame (--frame NAME): attitude_NAME.*, attitude_filter_NAME.csv.
    "attitude_*.csv",
    "attitude_*.parquet",
    "attitude_*.aem",
    "parameters.csv",
    "residuals.csv",
    "summary.json",
    f"{ORBIT_COPY}.*",
    SPACECRAFT_COPY,
)
#: Component names by measurement kind (sun and sightings: two angles, magnetometer: three
#: axes, horizon: the crossing's angle).
COMPONENT_NAMES = {
    "sun": ("alpha", "beta"),
    "mag": ("x", "y", "z"),
    "horizon": ("g",),
    "sighting": ("alpha", "beta"),
}


# Text columns are built as numpy bytes (``S``), which the writer hands to Arrow without
# making a Python string per row (a day has 370 000 residual rows).
_SENSOR_NAMES = np.array(KIND_NAMES, dtype="S")
# Component names by (kind, component index).
_COMPONENTS = np.array(
    [[*COMPONENT_NAMES[k], *[""] * (3 - len(COMPONENT_NAMES[k]))] for k in KIND_NAMES],
    dtype="S",
)
_REASONS = np.array(REJECTION_REASONS, dtype="S")


def residual_columns(epoch: Time, residuals: _core.Residuals) -> dict[str, np.ndarray]:
    kind = residuals.kind
    component = residuals.component
    status = residuals.status
    t_s = residuals.t_s
    # Angles are reported in degrees, the field in nT.
    scale = np.where(kind == 1, 1.0, np.degrees(1.0))
    # The rows come a few to a time (components, sensors of one epoch): each run of one time
    # is formatted once (a day: 88 839 stamps instead of 372 141).
    run_starts = np.flatnonzero(np.r_[True, t_s[1:] != t_s[:-1]]) if len(t_s) else np.zeros(0, int)
    run_lengths = np.diff(np.r_[run_starts, len(t_s)])
    return {
        "time_utc": np.repeat((epoch + t_s[run_starts]).utc_iso_bytes(6), run_lengths),
        "t_s": t_s,
        "sensor": _SENSOR_NAMES[kind],
        "component": _COMPONENTS[kind, component],
        "unit": np.where(kind == 1, b"nT", b"deg"),
        "prefit": residuals.prefit * scale,
        "postfit": residuals.postfit * scale,
        "sigma": residuals.sigma * scale,
        "innovation_sigma": residuals.innovation_sigma * scale,
        "whitened": residuals.prefit_whitened,
        "used": status == 0,
        "reason": _REASONS[status],
    }


def write_residuals(staging: Path, run: Reconstitution) -> None:
    """``residuals.csv``; the run then lets go of the residual columns (they and their table
    hold about 70 MB a day while it is written)."""
    residuals, run.residuals = run.residuals, None
    write_csv(staging / "residuals.csv", residual_columns(run.epoch, residuals))


def as_body(run: Reconstitution, x: np.ndarray, sigma: np.ndarray):
    """The states in the spacecraft file's body frame: the filter's own unless the body frame
    was tied to a sighting frame (``summary.body_from_sighting_frame``, docs/models/
    estimator.md, "Sightings"), which turns the attitude and the rate by ``ε``, the sensors'
    misalignments and the inertia error back onto the body, and adds the variance of ``ε`` to
    the attitude's."""
    turn = run.summary.get("body_from_sighting_frame")
    if turn is None:
        return x, sigma
    epsilon = np.asarray(turn["rotation_vector_body_rad"])
    variance = np.diag(np.asarray(turn["covariance_body_rad2"]))
    x, sigma = np.array(x), np.array(sigma)
    back = from_rotation_vector(-epsilon[None, :])
    x[:, X_Q] = compose(np.repeat(back, len(x), axis=0), x[:, X_Q])
    x[:, X_OMEGA] = x[:, X_OMEGA] @ _core.quat_to_dcm(back)[0].T
    for block, sensor in ((X_Q_MAG, "mag"), (X_Q_SUN, "sun"), (X_Q_HOR, "hor")):
        q_nominal = turn["q_sensor_body_nominal"][sensor]
        a = _core.quat_to_dcm(np.asarray(q_nominal, float)[None, :])[0]
        turn_s = from_rotation_vector((a @ epsilon)[None, :])
        x[:, block] = compose(x[:, block], np.repeat(turn_s, len(x), axis=0))
    x[:, X_D_INERTIA] -= np.asarray(turn["inertia_coupling_kg_m2_per_rad"]) @ epsilon
    sigma[:, DX_THETA] = np.sqrt(sigma[:, DX_THETA] ** 2 + variance)
    return x, sigma


def write_filter_attitude(staging: Path, run: Reconstitution) -> None:
    """``attitude_filter.csv``, the forward filter's attitude beside the smoothed one; it is
    written while the smoother runs."""
    f = run.filter_result
    x, sigma = as_body(run, f.x, f.sigma)
    write_csv(
        staging / "attitude_filter.csv",
        attitude_columns((run.epoch + f.t_s).utc_iso_bytes(6), f.t_s, x, sigma),
    )


def write_solution(
    staging: Path,
    run: Reconstitution,
    smoothed: _core.SmoothedFilterRun | None,
    inputs: dict[str, Path],
    aem_version: int = 2,
    frame: str = BODY,
) -> None:
    """Every product but the residuals into the staging folder (see :func:`reconstitute`).
    The orbit and spacecraft files are copied in, so that the folder alone serves
    ``attitude-at``.

    Each table is made just before it is written and dropped after, so that a day's run
    holds few at a time; the epochs' ISO strings are formatted once for all of them. The
    parameter table and the AEM are written on a second thread (the core's CSV writer and
    Arrow's release the GIL) while this one writes the attitude tables. With ``frame`` other
    than ``body``, the tables and the AEM are also written in that frame (attitude_NAME.csv,
    .parquet, .aem and, smoothed, attitude_filter_NAME.csv: docs/products.md)."""
    f = run.filter_result
    main = smoothed if smoothed is not None else f
    t_s = main.t_s
    x, sigma = as_body(run, main.x, main.sigma)
    times = run.epoch + t_s
    stamps = times.utc_iso_bytes(6)
    rows = parameter_rows(t_s, run.summary["settings"]["parameter_step_s"])

    def parameters_and_aem() -> None:
        columns = parameter_columns(stamps[rows], t_s[rows], x[rows], sigma[rows])
        write_csv(staging / "parameters.csv", columns)
        _write_aem(staging, run, times, x, sigma, stamps, smoothed is not None, aem_version)

    with ThreadPoolExecutor(max_workers=1) as pool:
        others = pool.submit(parameters_and_aem)
        attitude = attitude_columns(stamps, t_s, x, sigma)
        write_csv(staging / "attitude.csv", attitude)
        write_parquet(staging / "attitude.parquet", attitude)
        if frame != BODY:
            _write_frame_tables(staging, run, smoothed, (x, sigma), inputs, frame, aem_version)
        del attitude
        others.result()
    summary = dict(run.summary)
    summary["kind"] = "smoother" if smoothed is not None else "filter"
    summary["final"] = final_estimates(x[-1], sigma[-1])
    f_x, f_sigma = as_body(run, f.x[-1:], f.sigma[-1:])
    summary["filter_final"] = final_estimates(f_x[-1], f_sigma[-1])
    (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    orbit = Path(inputs["orbit"])
    shutil.copyfile(orbit, staging / f"{ORBIT_COPY}{orbit.suffix or '.tle'}")
    shutil.copyfile(inputs["spacecraft"], staging / SPACECRAFT_COPY)


def _write_frame_tables(staging, run, smoothed, body, inputs, frame, aem_version) -> None:
    """The attitude tables and the AEM in the frame ``frame`` (products.frame_output), from
    the body's states ``body = (x, sigma)``; the frame the body was tied to from the filter's
    own (in which it sits at its nominal mounting, known to the filter's sigma)."""
    knowledge = load_knowledge(inputs["spacecraft"])
    main = smoothed if smoothed is not None else run.filter_result
    aligning = run.summary.get("body_from_sighting_frame", {}).get("frame")

    def states(result, body_states):
        return (result.x, result.sigma) if frame == aligning else body_states

    x, sigma = states(main, body)
    q_frame_body = frame_mounting(knowledge, frame, state_misalignment(x[-1]))
    stamps = (run.epoch + main.t_s).utc_iso_bytes(6)
    columns = frame_columns(frame, attitude_columns(stamps, main.t_s, x, sigma), q_frame_body)
    write_csv(staging / f"attitude_{frame}.csv", columns)
    write_parquet(staging / f"attitude_{frame}.parquet", columns)
    q = np.column_stack([columns[f"q_{c}_{frame}_gcrs"] for c in "wxyz"])
    omega = np.column_stack([columns[f"omega_{a}_{frame}_rad_s"] for a in "xyz"])
    sigma_deg = np.column_stack([columns[f"sigma_att_{a}_{frame}_deg"] for a in "xyz"])
    times = run.epoch + main.t_s
    _write_aem(
        staging,
        run,
        times,
        None,
        np.radians(sigma_deg),
        stamps,
        smoothed is not None,
        aem_version,
        name=f"attitude_{frame}.aem",
        frame=(frame, q, omega),
    )
    if smoothed is not None:
        f = run.filter_result
        body = attitude_columns((run.epoch + f.t_s).utc_iso_bytes(6), f.t_s, f.x, f.sigma)
        write_csv(
            staging / f"attitude_filter_{frame}.csv", frame_columns(frame, body, q_frame_body)
        )


def _write_aem(
    staging,
    run,
    times,
    x,
    sigma,
    stamps,
    smoothed: bool,
    aem_version: int,
    name: str = "attitude.aem",
    frame=None,
) -> None:
    """The AEM of the body frame, or with ``frame = (name, q_frame_gcrs, omega_frame_rad_s)``
    (``sigma`` then the frame's attitude sigmas, rad) of that frame."""
    if frame is None:
        sigma_att_rad = sigma[:, DX_THETA]
        q, omega, frame_b = x[:, X_Q], x[:, X_OMEGA], "SC_BODY_1"
    else:
        sigma_att_rad = sigma
        frame_b, q, omega = frame[0].upper(), frame[1], frame[2]
    write_aem(
        staging / name,
        times,
        q,
        omega,
        object_name=run.summary.get("object_name") or run.summary["spacecraft"].upper(),
        object_id=run.summary.get("object_id") or "UNKNOWN",
        version=aem_version,
        stamps_utc=stamps,
        segment_starts=segment_starts(times.seconds_since(run.epoch), run.summary),
        comments=(
            f"{'smoother' if smoothed else 'filter'} solution; median 1-sigma attitude "
            f"{np.median(np.degrees(sigma_att_rad).max(axis=1)):.3f} deg",
            "Attitude between epochs: propagate with attrecon attitude-at (the body spins",
            "about 7 deg/s; interpolation over long steps is inaccurate).",
        ),
        frame_b=frame_b,
    )
