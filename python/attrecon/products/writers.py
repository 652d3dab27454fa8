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
from attrecon.estimation.layout import DX_THETA, KIND_NAMES, REJECTION_REASONS, X_OMEGA, X_Q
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
)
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


def write_filter_attitude(staging: Path, run: Reconstitution) -> None:
    """``attitude_filter.csv``, the forward filter's attitude beside the smoothed one; it is
    written while the smoother runs."""
    f = run.filter_result
    write_csv(
        staging / "attitude_filter.csv",
        attitude_columns((run.epoch + f.t_s).utc_iso_bytes(6), f.t_s, f.x, f.sigma),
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
    t_s, x, sigma = main.t_s, main.x, main.sigma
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
            _write_frame_tables(staging, run, smoothed, attitude, inputs, frame, aem_version)
        del attitude
        others.result()
    summary = dict(run.summary)
    summary["kind"] = "smoother" if smoothed is not None else "filter"
    summary["final"] = final_estimates(x[-1], sigma[-1])
    summary["filter_final"] = final_estimates(f.x[-1], f.sigma[-1])
    (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    orbit = Path(inputs["orbit"])
    shutil.copyfile(orbit, staging / f"{ORBIT_COPY}{orbit.suffix or '.tle'}")
    shutil.copyfile(inputs["spacecraft"], staging / SPACECRAFT_COPY)


def _write_frame_tables(staging, run, smoothed, attitude, inputs, frame, aem_version) -> None:
    """The attitude tables and the AEM in the frame ``frame`` (products.frame_output)."""
    knowledge = load_knowledge(inputs["spacecraft"])
    main = smoothed if smoothed is not None else run.filter_result
    q_frame_body = frame_mounting(knowledge, frame, state_misalignment(main.x[-1]))
    columns = frame_columns(frame, attitude, q_frame_body)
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
        attitude["time_utc"],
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
        comments=(
            f"{'smoother' if smoothed else 'filter'} solution; median 1-sigma attitude "
            f"{np.median(np.degrees(sigma_att_rad).max(axis=1)):.3f} deg",
            "Attitude between epochs: propagate with attrecon attitude-at (the body spins",
            "about 7 deg/s; interpolation over long steps is inaccurate).",
        ),
        frame_b=frame_b,
    )
