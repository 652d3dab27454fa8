"""The body phase's what-if against a second run: for each seed, two orbits of a scenario are
simulated and reconstituted, then reconstituted again with one alignment prior's sigma halved
(the same telemetry), one prior at a time; the change of the constant phase error that
`evaluate` measures against the truth (all in deg) is set beside the change that the first run's
``summary.json: body_phase.prior_halved`` predicted from its own information
(docs/validation.md, "The body phase's budget").

Usage: ``python benchmarks/prior_halving.py [--scenario alexis] [--seeds 1 2 3] [--out DIR]``.
Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import re
import tempfile
import warnings
from pathlib import Path

from attrecon.errors import AttreconWarning
from attrecon.pipeline import reconstitute
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution
from attrecon.scenario import load_scenario
from attrecon.simulation.run import simulate

#: The spacecraft file's key of each alignment prior, by the budget's name for it.
PRIOR_KEYS = {
    "sun_alignment_prior": "sun_misalignment_prior_deg",
    "mag_alignment_prior": "mag_misalignment_prior_deg",
    "hor_alignment_prior": "hor_misalignment_prior_deg",
}


def halved(spacecraft_text: str, key: str) -> str:
    """The spacecraft file with ``key``'s value halved."""
    pattern = re.compile(rf"^({key}\s*=\s*)([0-9.eE+-]+)", re.MULTILINE)
    match = pattern.search(spacecraft_text)
    if match is None:
        raise SystemExit(f"the spacecraft file sets no {key}")
    return pattern.sub(lambda m: f"{m.group(1)}{float(m.group(2)) / 2!r}", spacecraft_text)


def phase_error_deg(folder: Path, truth: Truth) -> float:
    with warnings.catch_warnings():
        # The second runs use another spacecraft file than the truth's, on purpose.
        warnings.simplefilter("ignore", AttreconWarning)
        return evaluate(Solution.load(folder), truth)["body_phase"]["constant_error_deg"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="alexis")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    root = args.out or Path(tempfile.mkdtemp(prefix="attrecon-prior-halving-"))
    scenario = load_scenario(args.scenario)
    print(
        "| seed | prior halved | error before | error after: predicted | measured | "
        "change: predicted | measured | σ before | σ after: predicted | reported |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        folder = root / f"seed{seed}"
        sim = folder / "sim"
        simulate(scenario, sim, seed=seed)
        truth = Truth.load(sim)
        reconstitute(sim / "telemetry.csv", sim / "orbit.tle", folder / "rec")
        budget = json.loads((folder / "rec" / "summary.json").read_text())["body_phase"]
        before = phase_error_deg(folder / "rec", truth)
        for name, key in PRIOR_KEYS.items():
            spacecraft = folder / f"spacecraft-{name}.toml"
            spacecraft.write_text(halved((sim / "spacecraft.toml").read_text(), key))
            out = folder / f"rec-{name}"
            reconstitute(sim / "telemetry.csv", sim / "orbit.tle", out, spacecraft_path=spacecraft)
            after = phase_error_deg(out, truth)
            reported = json.loads((out / "summary.json").read_text())["body_phase"]["sigma_deg"]
            what_if = budget["prior_halved"][name]
            shift = what_if["shift_deg"]
            print(
                f"| {seed} | {name} | {before:+.4f} | {before + shift:+.4f} | {after:+.4f} | "
                f"{shift:+.4f} | {after - before:+.4f} | "
                f"{budget['sigma_deg']:.4f} | {what_if['sigma_deg']:.4f} | {reported:.4f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
