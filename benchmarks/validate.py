"""The acceptance runs: two orbits of a scenario for several seeds, simulate, reconstitute and
evaluate each, and print the figures as a Markdown table (docs/validation.md records them).

Usage: ``python benchmarks/validate.py [--scenario alexis] [--seeds 1 2 3 4 5] [--out DIR]
[--attitude-at]``; the last also checks ``attitude-at`` at 10 Hz against the truth.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from attrecon.pipeline import reconstitute
from attrecon.products.attitude_at import attitude_at
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution
from attrecon.rotations import error_rotation_vector
from attrecon.scenario import load_scenario
from attrecon.simulation.run import _hermite_quaternion, quaternion_rate, simulate


def run(scenario_name: str, seed: int, folder: Path) -> tuple[dict, dict]:
    """Figures of the smoothed solution and of the forward filter."""
    scenario = load_scenario(scenario_name)
    simulate(scenario, folder / "sim", seed=seed)
    reconstitute(folder / "sim" / "telemetry.csv", folder / "sim" / "orbit.tle", folder / "rec")
    truth = Truth.load(folder / "sim")
    smoothed = evaluate(Solution.load(folder / "rec"), truth)
    filtered = evaluate(
        Solution.load(folder / "rec", "attitude_filter.csv"), truth, final_key="filter_final"
    )
    return smoothed, filtered


def attitude_at_rms(folder: Path, after_s: float = 600.0, step_s: float = 0.1):
    """RMS attitude error (deg) of ``attitude-at`` every ``step_s`` from ``after_s`` after the
    start, and at the solution's own epochs over the same span; the truth between its 1 Hz
    samples is Hermite-interpolated with its exact rate (error ~1e-10 rad)."""
    solution = Solution.load(folder / "rec")
    truth = Truth.load(folder / "sim")
    start = float(solution.t_s[0]) + after_s
    t_s = np.arange(start, float(solution.t_s[-1]), step_s)
    q, _, _ = attitude_at(solution, solution.epoch + t_s)
    truth_t = truth.times.seconds_since(solution.epoch)
    q_rate = quaternion_rate(truth.q_body_gcrs, truth.omega_body_rad_s)
    q_true = _hermite_quaternion(truth_t, truth.q_body_gcrs, q_rate, t_s)
    between = np.linalg.norm(error_rotation_vector(q, q_true), axis=1)
    at = solution.t_s >= start
    index = np.searchsorted(truth_t, solution.t_s[at])
    epochs = np.linalg.norm(
        error_rotation_vector(solution.q_body_gcrs[at], truth.q_body_gcrs[index]), axis=1
    )
    rms = [float(np.degrees(np.sqrt(np.mean(e**2)))) for e in (between, epochs)]
    return rms[0], rms[1], len(t_s)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="alexis")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path)
    parser.add_argument(
        "--attitude-at", action="store_true", help="also check attitude-at at 10 Hz"
    )
    args = parser.parse_args()
    base = args.out or Path(tempfile.mkdtemp())
    print(
        "| seed | init deg | att rms | att p99 | axis rms | phase rms | rate rel 560 s "
        "| bias error nT | bias sigmas | eddy rel | eddy sigmas | outside 3σ | NEES |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    gaps = []
    for seed in args.seeds:
        m, f = run(args.scenario, seed, base / f"seed{seed}")
        (base / f"seed{seed}" / "evaluation.json").write_text(json.dumps(m, indent=2))
        (base / f"seed{seed}" / "evaluation_filter.json").write_text(json.dumps(f, indent=2))
        gaps.append((seed, f, m))
        a = m["attitude_error_deg"]
        print(
            f"| {seed} | {m['init_error_deg']:.2f} | {a['rms']:.3f} | {a['p99']:.3f} | "
            f"{m['spin_axis_error_deg']['rms']:.3f} | {m['spin_phase_error_deg']['rms']:.3f} | "
            f"{m['rate_error_rel_max_after_560s']:.1e} | "
            + ", ".join(f"{v:+.0f}" for v in m["mag_bias_error_nT"])
            + " | "
            + ", ".join(f"{v:+.1f}" for v in m["mag_bias_error_sigmas"])
            + f" | {m['eddy_factor_rel_error']:+.2f} | {m['eddy_factor_error_sigmas']:+.1f} | "
            f"{m['fraction_outside_3sigma']:.3f} | {m['nees_mean']:.2f} |",
            flush=True,
        )
    print()
    print(
        "| seed | filter rms | smoother rms | filter rms without horizon | smoother rms without "
        "horizon | ratio | filter outside 3σ | smoother outside 3σ | filter p99 | filter rate "
        "rel | spin rate rel rms / max (filter) | spin rate rel rms / max (smoother) | "
        "prior-only phase |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for seed, f, m in gaps:
        fg = f["attitude_error_deg_without_horizon"]["rms"]
        mg = m["attitude_error_deg_without_horizon"]["rms"]
        # Without horizon gaps (the dawn-dusk orbit sees the Earth all the time): dashes.
        gap_figures = "— | — | —" if fg is None else f"{fg:.3f} | {mg:.3f} | {fg / mg:.2f}"
        print(
            f"| {seed} | {f['attitude_error_deg']['rms']:.3f} | "
            f"{m['attitude_error_deg']['rms']:.3f} "
            f"| {gap_figures} | {f['fraction_outside_3sigma']:.3f} | "
            f"{m['fraction_outside_3sigma']:.3f} | {f['attitude_error_deg']['p99']:.3f} | "
            f"{f['rate_error_rel_max_after_560s']:.1e} | "
            + " | ".join(
                f"{e['spin_rate_error_rel_after_560s']['rms']:.1e} / "
                f"{e['spin_rate_error_rel_after_560s']['max']:.1e}"
                for e in (f, m)
            )
            + f" | {m['common_misalignment_deg']['spin_phase_deg']:.3f} |"
        )
    print()
    # What each solution's own 1-sigma claims beside what it achieved (docs/products.md): a
    # criterion below the claimed figure of a consistent estimator is met only by luck.
    print(
        "| seed | filter rms / claimed | filter p99 / p99 of the claimed σ | smoother rms / "
        "claimed | smoother mean error x y z | smoother median σ x y z | rate rel max / claimed "
        "rms (filter) | (smoother) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for seed, f, m in gaps:
        claimed = {k: e["attitude_sigma_deg"] for k, e in (("f", f), ("m", m))}
        print(
            f"| {seed} | {f['attitude_error_deg']['rms']:.3f} / {claimed['f']['rms']:.3f} | "
            f"{f['attitude_error_deg']['p99']:.3f} / {claimed['f']['p99']:.3f} | "
            f"{m['attitude_error_deg']['rms']:.3f} / {claimed['m']['rms']:.3f} | "
            + " ".join(f"{v:+.3f}" for v in m["attitude_error_body_mean_deg"])
            + " | "
            + " ".join(f"{v:.3f}" for v in m["attitude_sigma_body_median_deg"])
            + " | "
            + " | ".join(
                f"{e['rate_error_rel_max_after_560s']:.1e} / "
                f"{e['rate_sigma_rel_after_560s']['rms']:.1e}"
                for e in (f, m)
            )
            + " |"
        )
    if args.attitude_at:
        print()
        print("| seed | attitude-at 10 Hz rms deg | at the epochs rms deg | ratio | times |")
        print("|---|---|---|---|---|")
        for seed in args.seeds:
            between, epochs, count = attitude_at_rms(base / f"seed{seed}")
            print(f"| {seed} | {between:.4f} | {epochs:.4f} | {between / epochs:.3f} | {count} |")


if __name__ == "__main__":
    main()
