"""The sightings' acceptance runs: two orbits of a scenario with a sighting frame for several
seeds, simulated and reconstituted with the frame's tables (``--frame NAME``), and the errors
of the frame's and the body's attitude against the truth, smoothed and filtered, printed as a
Markdown table (docs/validation.md, "Sightings").

Usage: ``python benchmarks/sightings.py [--scenario alexis-sightings] [--frame payload]
[--seeds 1 2 3 4 5] [--out DIR]``. Statistics from 600 s after the start; "outside 3σ" is
the fraction of epochs whose error's NEES (three axes, the solution's own per-axis sigmas)
exceeds the 3-sigma bound of three degrees of freedom, as ``evaluate`` counts it.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from attrecon.pipeline import reconstitute
from attrecon.products.evaluate import CHI2_3DOF_3SIGMA, Truth
from attrecon.products.solution import read_table
from attrecon.rotations import compose, error_rotation_vector
from attrecon.scenario import load_scenario
from attrecon.simulation.run import simulate

AFTER_S = 600.0


def figures(table: dict, frame: str, truth: Truth, q_frame_body_true: np.ndarray) -> dict:
    """RMS error (deg) and the fraction of epochs outside 3 sigma of one attitude table."""
    t_s = table["t_s"].astype(float)
    late = t_s >= t_s[0] + AFTER_S
    q = np.column_stack([table[f"q_{c}_{frame}_gcrs"] for c in "wxyz"])[late]
    sigma = np.radians(np.column_stack([table[f"sigma_att_{a}_{frame}_deg"] for a in "xyz"]))
    truth_t = truth.times.seconds_since(truth.times[0])
    index = np.searchsorted(truth_t, t_s[late])
    q_true = compose(q_frame_body_true, truth.q_body_gcrs[index])
    error = error_rotation_vector(q, q_true)
    nees = np.sum((error / sigma[late]) ** 2, axis=1)
    return {
        "rms_deg": float(np.degrees(np.sqrt(np.mean(np.sum(error**2, axis=1))))),
        "outside_3sigma": float(np.mean(nees > CHI2_3DOF_3SIGMA)),
    }


def run(scenario_name: str, frame: str, seed: int, folder: Path) -> dict:
    scenario = load_scenario(scenario_name)
    simulate(scenario, folder / "sim", seed=seed)
    reconstitute(
        folder / "sim" / "telemetry.csv", folder / "sim" / "orbit.tle", folder / "rec", frame=frame
    )
    truth = Truth.load(folder / "sim")
    parameters = json.loads((folder / "sim" / "truth_parameters.json").read_text())
    q_frame_true = np.array(parameters["sighting_frames"][frame]["q_frame_body"])
    rec = folder / "rec"
    out = {}
    for label, name, file in (
        ("frame smoothed", frame, f"attitude_{frame}.csv"),
        ("frame filter", frame, f"attitude_filter_{frame}.csv"),
        ("body smoothed", "body", "attitude.csv"),
        ("body filter", "body", "attitude_filter.csv"),
    ):
        q_true = q_frame_true if name == frame else np.array([1.0, 0.0, 0.0, 0.0])
        out[label] = figures(read_table(rec / file), name, truth, q_true)
    summary = json.loads((rec / "summary.json").read_text())
    out["sightings_used"] = summary["measurements"]["sighting"]["used"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="alexis-sightings")
    parser.add_argument("--frame", default="payload")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    base = args.out or Path(tempfile.mkdtemp())
    labels = ("frame smoothed", "frame filter", "body smoothed", "body filter")
    print(
        f"| seed | sightings used | {args.frame} smoothed rms / outside 3σ | {args.frame} filter "
        "| body smoothed | body filter |"
    )
    print("|---|---|---|---|---|---|")
    for seed in args.seeds:
        f = run(args.scenario, args.frame, seed, base / f"seed{seed}")
        cells = " | ".join(f"{f[k]['rms_deg']:.4f} / {f[k]['outside_3sigma']:.3f}" for k in labels)
        print(f"| {seed} | {f['sightings_used']} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
