"""Long arcs: several days of a scenario, simulated and reconstituted as one arc for each seed,
and the figures day by day (docs/validation.md, *Long arcs*).

Usage: ``python benchmarks/long_arc.py [--scenario alexis] [--days 7] [--seeds 1 2 3 4 5]
[--out DIR]``. Prints three Markdown tables: the forward filter day by day (rms, mean error
about body z, median 1-sigma about z, the fraction of epochs outside its 3-sigma), the whole arc
(the smoothed rms and its fraction outside 3-sigma, and the largest of the final estimates of
the constant parameters against the truth in their own sigmas, named), and those final errors
group by group (the largest of each group).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from attrecon.estimation.config import inertia_elements
from attrecon.pipeline import reconstitute
from attrecon.products.evaluate import CHI2_3DOF_3SIGMA, DEFAULT_AFTER_S, Truth, attitude_errors
from attrecon.products.solution import SPACECRAFT_COPY, Solution
from attrecon.rotations import compose, conjugate, rotation_vector
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import simulate

DAY_S = 86400.0
#: The core's order of the inertia error (docs/models/estimator.md).
INERTIA_NAMES = ("xx", "yy", "zz", "xy", "xz", "yz")
#: The groups of the final constants' table, by the prefix of their names in final_sigmas.
GROUPS = (
    ("inertia", "inertia "),
    ("sun misalignment", "sun misalignment "),
    ("mag misalignment", "mag misalignment "),
    ("hor misalignment", "hor misalignment "),
    ("mag bias", "mag bias "),
    ("eddy factor", "eddy factor"),
)


def daily(solution: Solution, truth: Truth, days: int) -> list[dict]:
    """Per day of the arc (from DEFAULT_AFTER_S on): rms (deg), mean error about body z (deg),
    median 1-sigma about z (deg) and the fraction of epochs outside 3-sigma."""
    t_s, dtheta, angle, *_, ia, _ = attitude_errors(solution, truth)
    since_start_s = t_s - float(solution.summary["start"]["t_s"])
    sigma_deg = solution.sigma_att_body_deg[ia]
    nees = np.sum((dtheta / np.radians(sigma_deg)) ** 2, axis=1)
    out = []
    for day in range(days):
        m = (since_start_s >= max(DEFAULT_AFTER_S, day * DAY_S)) & (
            since_start_s < (day + 1) * DAY_S
        )
        out.append(
            {
                "rms": float(np.sqrt(np.mean(angle[m] ** 2))),
                "z_mean": float(np.degrees(dtheta[m, 2].mean())),
                "z_sigma": float(np.median(sigma_deg[m, 2])),
                "outside_3sigma": float(np.mean(nees[m] > CHI2_3DOF_3SIGMA)),
            }
        )
    return out


def whole_arc(solution: Solution, truth: Truth) -> dict:
    """The smoothed rms (deg) and fraction outside 3-sigma from DEFAULT_AFTER_S on."""
    t_s, dtheta, angle, *_, ia, _ = attitude_errors(solution, truth)
    late = t_s - float(solution.summary["start"]["t_s"]) >= DEFAULT_AFTER_S
    sigma_rad = np.radians(solution.sigma_att_body_deg[ia])
    nees = np.sum((dtheta / sigma_rad) ** 2, axis=1)
    return {
        "rms": float(np.sqrt(np.mean(angle[late] ** 2))),
        "outside_3sigma": float(np.mean(nees[late] > CHI2_3DOF_3SIGMA)),
    }


def final_sigmas(solution: Solution, truth: Truth) -> dict[str, float]:
    """Each final estimate of a constant parameter less the truth, in its own 1-sigma: the
    inertia elements, each misalignment's rotation vector in sensor axes, the magnetometer bias
    and the eddy factor."""
    final = solution.summary["final"]
    p = truth.parameters
    nominal = inertia_elements(
        load_knowledge(solution.folder / SPACECRAFT_COPY).spacecraft.inertia_kg_m2
    )
    inertia = final["d_inertia_body_kg_m2"]
    error = nominal + np.array(inertia["value"]) - inertia_elements(p["inertia_kg_m2"])
    out = {
        f"inertia {n}": e / s
        for n, e, s in zip(INERTIA_NAMES, error, inertia["sigma"], strict=True)
    }
    for sensor in ("mag", "sun", "hor"):
        estimate = final[f"dq_{sensor}"]
        q_error = compose(
            np.array(estimate["value"]), conjugate(np.array(p["misalignment"][f"dq_{sensor}"]))
        )
        error_deg = np.degrees(rotation_vector(q_error))
        for axis, e, s in zip("xyz", error_deg, estimate["sigma"], strict=True):
            out[f"{sensor} misalignment {axis}"] = e / s
    bias = final["b_mag_nT"]
    for axis, value, true, s in zip(
        "xyz", bias["value"], p["mag_bias_nT"], bias["sigma"], strict=True
    ):
        out[f"mag bias {axis}"] = (value - true) / s
    eddy = final["k_e_N_m_s_T2"]
    out["eddy factor"] = (eddy["value"] - p["eddy_factor_N_m_s_T2"]) / eddy["sigma"]
    return {name: float(value) for name, value in out.items()}


def group_errors(final: dict[str, float]) -> list[str]:
    """The largest final error of each of GROUPS, in sigmas, with its element or axis."""
    cells = []
    for _, prefix in GROUPS:
        group = {k: v for k, v in final.items() if k.startswith(prefix)}
        name, value = max(group.items(), key=lambda item: abs(item[1]))
        which = name.removeprefix(prefix)
        cells.append(f"{value:+.1f}" + (f" ({which})" if which else ""))
    return cells


def run(scenario_name: str, seed: int, days: int, folder: Path) -> dict:
    simulate(load_scenario(scenario_name), folder / "sim", duration_s=days * DAY_S, seed=seed)
    reconstitute(folder / "sim" / "telemetry.csv", folder / "sim" / "orbit.tle", folder / "rec")
    truth = Truth.load(folder / "sim")
    filtered = Solution.load(folder / "rec", "attitude_filter.csv")
    smoothed = Solution.load(folder / "rec")
    return {
        "filter_days": daily(filtered, truth, days),
        "smoothed": whole_arc(smoothed, truth),
        "final_sigmas": final_sigmas(smoothed, truth),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="alexis")
    parser.add_argument("--days", type=int, default=7)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    base = args.out or Path(tempfile.mkdtemp())
    results = {}
    for seed in args.seeds:
        results[seed] = run(args.scenario, seed, args.days, base / f"seed{seed}")
        (base / f"seed{seed}" / "long_arc.json").write_text(json.dumps(results[seed], indent=2))
    print(
        "| seed | filter rms by day | last day / first | filter mean z error by day "
        "| filter median σ z by day | filter outside 3σ, worst day |"
    )
    print("|---|---|---|---|---|---|")
    for seed, r in results.items():
        d = r["filter_days"]
        columns = [
            " ".join(f"{x[key]:{form}}" for x in d)
            for key, form in (("rms", ".3f"), ("z_mean", "+.3f"), ("z_sigma", ".3f"))
        ]
        print(
            f"| {seed} | {columns[0]} | {d[-1]['rms'] / d[0]['rms']:.2f} | {columns[1]} "
            f"| {columns[2]} | {max(x['outside_3sigma'] for x in d):.3f} |"
        )
    print()
    print("| seed | smoothed rms | smoothed outside 3σ | largest final error, σ |")
    print("|---|---|---|---|")
    for seed, r in results.items():
        name, value = max(r["final_sigmas"].items(), key=lambda item: abs(item[1]))
        s = r["smoothed"]
        print(f"| {seed} | {s['rms']:.3f} | {s['outside_3sigma']:.3f} | {value:+.1f} ({name}) |")
    print()
    print("| seed | " + " | ".join(f"{group}, σ" for group, _ in GROUPS) + " |")
    print("|---" * (len(GROUPS) + 1) + "|")
    for seed, r in results.items():
        print(f"| {seed} | " + " | ".join(group_errors(r["final_sigmas"])) + " |")


if __name__ == "__main__":
    main()
