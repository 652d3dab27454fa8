"""The gyro estimator's acceptance run on cubesat-tumble: for each seed, simulate one orbit,
reconstitute it and compare the smoothed and the filter's attitude with the truth.

    python benchmarks/gyro_tumble.py [--seeds 1 2 3 4 5] [--out out/gyro_tumble]

Prints per seed the attitude error's rms (deg, whole arc), the fraction of epochs whose
error lies outside 3 sigma on any body axis, and each sensor's mean normalized innovation
squared per degree of freedom.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

import attrecon
from attrecon import _core


def _truth(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    with (folder / "truth.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    t = np.array([float(r["t_s"]) for r in rows])
    q = np.array([[float(r[f"q_{c}_body_gcrs"]) for c in "wxyz"] for r in rows])
    return t, q


def _solution(folder: Path, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with (folder / name).open() as handle:
        rows = list(csv.DictReader(handle))
    t = np.array([float(r["t_s"]) for r in rows])
    q = np.array([[float(r[f"q_{c}_body_gcrs"]) for c in "wxyz"] for r in rows])
    sigma = np.array([[float(r[f"sigma_att_{c}_body_deg"]) for c in "xyz"] for r in rows])
    return t, q, sigma


def measure(seed: int, out: Path) -> dict:
    sim, sol = out / f"sim_{seed}", out / f"solution_{seed}"
    attrecon.simulate(attrecon.load_scenario("cubesat-tumble"), sim, seed=seed)
    attrecon.reconstitute(sim / "telemetry.csv", sim / "orbit.tle", sol)
    t_true, q_true = _truth(sim)
    figures = {"seed": seed}
    for label, name in (("smoothed", "attitude.csv"), ("filter", "attitude_filter.csv")):
        t, q, sigma = _solution(sol, name)
        truth = q_true[np.searchsorted(t_true, np.round(t, 6))]
        angle = _core.quat_angle_deg(q, truth)
        # The error's rotation vector in body axes: q_true ⊗ q_est⁻¹.
        dq = _core.quat_multiply(truth, q * np.array([1.0, -1.0, -1.0, -1.0]))
        error = np.degrees(2.0 * dq[:, 1:] * np.sign(dq[:, :1]))
        figures[f"{label}_rms_deg"] = float(np.sqrt(np.mean(angle**2)))
        figures[f"{label}_outside_3_sigma"] = float(np.mean(np.any(np.abs(error) > 3 * sigma, 1)))
    summary = json.loads((sol / "summary.json").read_text())
    for sensor in ("mag", "css"):
        figures[f"{sensor}_nis_per_dof"] = summary["measurements"][sensor]["nis_per_dof_mean"]
    bias = summary["final"]
    truth_bias = json.loads((sim / "truth_parameters.json").read_text())["gyro"]
    figures["gyro_bias_rad_s"] = [bias[f"b_gyro_{a}_rad_s"]["value"] for a in "xyz"]
    figures["gyro_bias_sigma_rad_s"] = [bias[f"b_gyro_{a}_rad_s"]["sigma"] for a in "xyz"]
    figures["gyro_bias_true_initial_rad_s"] = truth_bias["initial_bias_rad_s"]
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path, default=Path("out/gyro_tumble"))
    args = parser.parse_args()
    for seed in args.seeds:
        f = measure(seed, args.out)
        print(
            f"seed {seed}: smoothed {f['smoothed_rms_deg']:.3f} deg rms, "
            f"{f['smoothed_outside_3_sigma']:.3f} outside 3 sigma; filter "
            f"{f['filter_rms_deg']:.3f} deg, {f['filter_outside_3_sigma']:.3f}; NIS/dof mag "
            f"{f['mag_nis_per_dof']:.2f}, css {f['css_nis_per_dof']:.2f}"
        )


if __name__ == "__main__":
    main()
