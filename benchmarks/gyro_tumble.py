"""The gyro estimator's acceptance run on cubesat-tumble: for each seed, simulate one orbit,
reconstitute it and compare the smoothed and the filter's attitude with the truth.

    python benchmarks/gyro_tumble.py [--seeds 1 2 3 4 5] [--out out/gyro_tumble]

Prints per seed, from the start on (``attrecon evaluate``'s figures with ``--after 0``), the
smoothed and the filter's attitude error rms (deg), the fraction of epochs whose normalized
error squared (NEES, 3 degrees of freedom) lies beyond the 3-sigma bound, each sensor's mean
normalized innovation squared per degree of freedom, and the gyro bias's error against the
truth's initial bias.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import attrecon
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution


def measure(seed: int, out: Path) -> dict:
    sim, sol = out / f"sim_{seed}", out / f"solution_{seed}"
    attrecon.simulate(attrecon.load_scenario("cubesat-tumble"), sim, seed=seed)
    attrecon.reconstitute(sim / "telemetry.csv", sim / "orbit.tle", sol)
    truth = Truth.load(sim)
    figures = {
        "smoothed": evaluate(Solution.load(sol), truth, after_s=0.0),
        "filter": evaluate(
            Solution.load(sol, "attitude_filter.csv"), truth, after_s=0.0, final_key="filter_final"
        ),
    }
    summary = json.loads((sol / "summary.json").read_text())
    for sensor in ("mag", "css"):
        figures[f"{sensor}_nis_per_dof"] = summary["measurements"][sensor]["nis_per_dof_mean"]
    figures["gyro_bias_sigma_rad_s"] = [
        summary["final"][f"b_gyro_{a}_rad_s"]["sigma"] for a in "xyz"
    ]
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path, default=Path("out/gyro_tumble"))
    args = parser.parse_args()
    for seed in args.seeds:
        f = measure(seed, args.out)
        s, fi = f["smoothed"], f["filter"]
        bias = ", ".join(
            f"{e * 1e3:+.3f} ({n:+.1f} sigma)"
            for e, n in zip(s["gyro_bias_error_rad_s"], s["gyro_bias_error_sigmas"], strict=True)
        )
        print(
            f"seed {seed}: smoothed {s['attitude_error_deg']['rms']:.3f} deg rms, "
            f"{s['fraction_outside_3sigma']:.4f} outside 3 sigma (NEES {s['nees_mean']:.2f}); "
            f"filter {fi['attitude_error_deg']['rms']:.3f} deg, "
            f"{fi['fraction_outside_3sigma']:.4f}; NIS/dof mag {f['mag_nis_per_dof']:.2f}, "
            f"css {f['css_nis_per_dof']:.2f}; gyro bias error [{bias}] mrad/s"
        )


if __name__ == "__main__":
    main()
