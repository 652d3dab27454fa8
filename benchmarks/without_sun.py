"""Arcs without the Sun: one orbit of a scenario per seed, simulated as it is and reconstituted
with the sun sensor disabled in the ground's spacecraft file, so that the start and the filter
have the magnetometer and the horizon crossings alone (docs/models/estimator.md,
"Deterministic start"; docs/validation.md, "Without the Sun").

Usage: ``python benchmarks/without_sun.py [--scenario alexis] [--seeds 1 2 3 4 5] [--out DIR]``.
Prints a Markdown row per seed: the start's method and its error against the truth, the
smoothed attitude's rms, its fraction of epochs outside 3 sigma and the restarts.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from attrecon.pipeline import reconstitute
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution
from attrecon.scenario import load_scenario
from attrecon.simulation.run import simulate


def one_seed(scenario_name: str, seed: int, folder: Path) -> dict:
    scenario = load_scenario(scenario_name)
    sim = folder / "sim"
    simulate(scenario, sim, duration_s=scenario.period_s, seed=seed)
    spacecraft = sim / "spacecraft.toml"
    text = spacecraft.read_text()
    blind = text.replace("[sun_sensor]\navailable = true", "[sun_sensor]\navailable = false", 1)
    if blind == text:
        raise SystemExit(f"{spacecraft} has no '[sun_sensor]' block with 'available = true'")
    spacecraft.write_text(blind)
    reconstitute(sim / "telemetry.csv", sim / "orbit.tle", folder / "rec")
    summary = json.loads((folder / "rec" / "summary.json").read_text())
    figures = evaluate(Solution.load(folder / "rec"), Truth.load(sim))
    return {
        "seed": seed,
        "method": summary["start"]["method"],
        "start_error_deg": figures["init_error_deg"],
        "rms_deg": figures["attitude_error_deg"]["rms"],
        "outside_3sigma": figures["fraction_outside_3sigma"],
        "restarts": len(summary["fault_handling"]["restarts"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="alexis")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    root = args.out or Path(tempfile.mkdtemp(prefix="attrecon-without-sun-"))
    print("| seed | start | start error deg | smoothed rms deg | outside 3σ | restarts |")
    print("|---|---|---|---|---|---|")
    for seed in args.seeds:
        row = one_seed(args.scenario, seed, root / f"seed{seed}")
        print(
            f"| {seed} | {row['method']} | {row['start_error_deg']:.2f} | {row['rms_deg']:.3f} | "
            f"{row['outside_3sigma']:.4f} | {row['restarts']} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
