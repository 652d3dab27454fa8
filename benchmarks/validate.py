"""The acceptance runs: two orbits of a scenario for several seeds, simulate, reconstitute and
evaluate each, and print the figures as a Markdown table (docs/validation.md records them).

Usage: ``python benchmarks/validate.py [--scenario alexis] [--seeds 1 2 3 4 5] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from attrecon.estimation.reconstitute import reconstitute
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution
from attrecon.scenario import load_scenario
from attrecon.simulation.run import simulate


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="alexis")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path)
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


if __name__ == "__main__":
    main()
