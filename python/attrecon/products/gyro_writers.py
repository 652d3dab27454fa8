"""The gyro estimator's products (docs/products.md, "The gyro estimator"): ``attitude.csv``
(smoothed), ``attitude_filter.csv``, ``parameters.csv``, ``residuals.csv`` and
``summary.json``, in the columns the spinner's products use where they mean the same."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from attrecon.estimation.gyro import GyroRun
from attrecon.io import write_csv

SENSORS = ("mag", "css")


def _attitude_columns(run: GyroRun, name: str) -> dict[str, np.ndarray]:
    r = run.result
    t_s = r["t_s"]
    columns = {"time_utc": (run.epoch + t_s).utc_iso(6), "t_s": t_s}
    for i, axis in enumerate("wxyz"):
        columns[f"q_{axis}_body_gcrs"] = r[f"q_{name}"][:, i]
    for i, axis in enumerate("xyz"):
        columns[f"omega_{axis}_body_rad_s"] = r[f"omega_{name}"][:, i]
    for i, axis in enumerate("xyz"):
        columns[f"sigma_att_{axis}_body_deg"] = np.degrees(r[f"sigma_{name}"][:, i])
    for i, axis in enumerate("xyz"):
        columns[f"sigma_omega_{axis}_body_rad_s"] = r[f"sigma_omega_{name}"][:, i]
    return columns


def _parameter_columns(run: GyroRun, name: str) -> dict[str, np.ndarray]:
    r = run.result
    t_s = r["t_s"]
    step = run.knowledge.ground.parameter_step_s
    marks = np.unique(np.searchsorted(t_s, np.arange(t_s[0], t_s[-1], step)))
    rows = np.unique(np.concatenate([marks, [len(t_s) - 1]]))
    columns = {"time_utc": (run.epoch + t_s[rows]).utc_iso(6), "t_s": t_s[rows]}
    for i, state in enumerate(run.state_names):
        columns[state] = r[f"x_{name}"][rows, 3 + i]
    for i, state in enumerate(run.state_names):
        columns[f"sigma_{state}"] = r[f"sigma_{name}"][rows, 3 + i]
    return columns


def _residual_columns(run: GyroRun) -> dict[str, np.ndarray]:
    res = run.result["residuals"]
    blocks = run.result["blocks"]
    t_s = run.epoch_t_s[res["epoch"]]
    # Each row's block (its sensor's rows at its epoch): the normalized innovation squared
    # and its degrees of freedom.
    key = blocks["epoch"] * len(SENSORS) + blocks["sensor"]
    order = np.argsort(key, kind="stable")
    row_block = order[np.searchsorted(key[order], res["epoch"] * len(SENSORS) + res["sensor"])]
    sensor = np.array(SENSORS, dtype=object)[res["sensor"]]
    component = np.where(
        res["sensor"] == 0,
        np.array(["x", "y", "z"], dtype=object)[np.minimum(res["component"], 2)],
        np.array([f"diode_{c + 1}" for c in res["component"]], dtype=object),
    )
    return {
        "time_utc": (run.epoch + t_s).utc_iso(6),
        "t_s": t_s,
        "sensor": sensor,
        "component": component,
        "unit": np.where(res["sensor"] == 0, "nT", "mA").astype(object),
        "prefit": res["prefit"],
        "postfit": res["postfit"],
        "sigma": res["sigma"],
        "innovation_sigma": res["innovation_sigma"],
        "whitened": res["prefit"] / res["sigma"],
        "nis": blocks["nis"][row_block],
        "nis_dof": blocks["dof"][row_block],
        "used": np.where(res["used"], "true", "false").astype(object),
        "reason": np.where(res["used"], "", "gate").astype(object),
    }


def consistency(run: GyroRun) -> dict:
    """Per sensor: blocks, used, and the normalized innovation squared per degree of freedom
    (mean over the used blocks), the filter's consistency check."""
    blocks = run.result["blocks"]
    out = {}
    for code, sensor in enumerate(SENSORS):
        mine = blocks["sensor"] == code
        used = mine & blocks["used"]
        per_dof = blocks["nis"][used] / blocks["dof"][used]
        out[sensor] = {
            "available": int(mine.sum()),
            "blocks": int(mine.sum()),
            "used": int(used.sum()),
            "rejected": int((mine & ~blocks["used"]).sum()),
            "nis_per_dof_mean": float(per_dof.mean()) if used.any() else None,
        }
    return out


def summary(run: GyroRun, software: dict, inputs: dict) -> dict:
    r = run.result
    final = {}
    for label, name in (("final", "smooth"), ("filter_final", "filter")):
        final[label] = {
            state: {
                "value": float(r[f"x_{name}"][-1, 3 + i]),
                "sigma": float(r[f"sigma_{name}"][-1, 3 + i]),
                "unit": unit,
            }
            for i, (state, unit) in enumerate(zip(run.state_names, run.state_units, strict=True))
        }
    t = run.telemetry
    return {
        "software": software,
        "estimator": "gyro",
        "propagation": "gyro",
        "epoch_utc": run.epoch.utc_iso(6),
        "span_utc": [
            (run.epoch + r["t_s"][0]).utc_iso(6),
            (run.epoch + r["t_s"][-1]).utc_iso(6),
        ],
        "spacecraft": run.knowledge.name,
        "kind": "smoother",
        "start": run.start,
        "measurements": {
            **consistency(run),
            "gyro": {"available": len(t.gyro_time), "used": len(t.gyro_time), "rejected": 0},
        },
        "telemetry_rows_rejected": dict(t.rejected),
        "telemetry_rows_reordered": t.reordered_rows,
        **final,
        "inputs": {k: str(v) for k, v in inputs.items()},
    }


def write_gyro_solution(out: Path, run: GyroRun, software: dict, inputs: dict) -> None:
    """Write every product of the gyro estimator into ``out`` (a staging folder)."""
    write_csv(out / "attitude.csv", _attitude_columns(run, "smooth"))
    write_csv(out / "attitude_filter.csv", _attitude_columns(run, "filter"))
    write_csv(out / "parameters.csv", _parameter_columns(run, "smooth"))
    write_csv(out / "residuals.csv", _residual_columns(run))
    run.summary = summary(run, software, inputs)
    (out / "summary.json").write_text(json.dumps(run.summary, indent=2) + "\n")
    shutil.copyfile(inputs["spacecraft"], out / "input_spacecraft.toml")
    orbit = Path(inputs["orbit"])
    shutil.copyfile(orbit, out / f"input_orbit{orbit.suffix}")
