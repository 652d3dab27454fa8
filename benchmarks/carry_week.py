"""A week of consecutive days with the calibration carried: for each seed, seven days of a
scenario simulated in one run, ingested into an archive (one arc per UTC day) and run (the
forward pass carrying the constants' calibration from day to day, then every day smoothed with
its leave-one-out prior); each day's smoothed solution scored against the truth, and each
day's forward calibration against the truth's constants (docs/validation.md, "A week with the
calibration carried").

Usage: ``python benchmarks/carry_week.py [--scenario alexis] [--days 7] [--seeds 1 2 3 4 5]
[--out DIR] [--workers N]``. Prints a Markdown table per seed (a row per day: the smoothed rms
and its fraction outside 3 sigma, the constant phase error, the body phase's sigma at the day's
end in the forward pass and in the smoothed run, the smoothed sigma about body z (the spin axis
within 2 deg) as its median over the day, the forward calibration's normalized error) and one
over the seeds (the means per day). With ``--out``, each seed's rows are kept in
``DIR/seedN/week.json`` and read back by a later run instead of being computed again, so that
seeds can be added run by run.

The constants' NEES: the forward calibration's mean ``p`` and square-root information ``R``
after each day (docs/models/calibration-carry.md), against the truth's constants ``p_true`` in
the same parameter space: ``|R (p − p_true)|² / 21``; 1 on average when the carried
information is honest.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import warnings
from pathlib import Path

import numpy as np

from attrecon.archive import ingest, init, run, status
from attrecon.archive.layout import Archive
from attrecon.errors import AttreconWarning
from attrecon.estimation.calibration import PARAMETER_NAMES, parameters_of, read_calibration
from attrecon.estimation.config import inertia_elements
from attrecon.estimation.layout import (
    STATE_NAMES,
    X_B_MAG,
    X_CO2_HEIGHT,
    X_D_INERTIA,
    X_K_E,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import simulate

DAY_S = 86_400.0


def true_parameters(truth: Truth, spacecraft: Path) -> np.ndarray:
    """The truth's constants in the calibration's parameter space."""
    knowledge = load_knowledge(spacecraft)
    p = truth.parameters
    x = np.zeros(len(STATE_NAMES))
    x[X_K_E] = p["eddy_factor_N_m_s_T2"]
    x[X_D_INERTIA] = inertia_elements(p["inertia_kg_m2"]) - inertia_elements(
        knowledge.spacecraft.inertia_kg_m2
    )
    x[X_Q_MAG] = p["misalignment"]["dq_mag"]
    x[X_Q_SUN] = p["misalignment"]["dq_sun"]
    x[X_Q_HOR] = p["misalignment"]["dq_hor"]
    x[X_B_MAG] = p["mag_bias_nT"]
    model = p.get("co2_height_model")
    if model is not None:
        x[X_CO2_HEIGHT] = [model["h0_km"] - knowledge.horizon_sensor.co2_height_km, model["dh_km"]]
    return parameters_of(x)


def one_seed(scenario_name: str, seed: int, days: int, folder: Path, workers) -> list[dict]:
    """The week of one seed: a row per day."""
    sim = folder / "sim"
    simulate(load_scenario(scenario_name), sim, duration_s=days * DAY_S, seed=seed)
    root = folder / "archive"
    name = init(root, sim / "spacecraft.toml", [sim / "orbit.tle"], satellite="sat")
    ingest(root, [sim / "telemetry.csv"], satellite=name)
    run(root, workers=workers)
    truth = Truth.load(sim)
    p_true = true_parameters(truth, sim / "spacecraft.toml")
    # The simulation's last sample, at exactly the end of the last day, is an arc of its own
    # that is too short to run: only the days count.
    arcs = status(root)["satellites"][0]["arcs"][:days]
    with Archive(root) as opened:
        rows = opened.catalog.query(
            "SELECT arc_id, forward_calibration_path FROM arcs WHERE satellite = ?", (name,)
        )
        forward = {
            r["arc_id"]: opened.path(r["forward_calibration_path"])
            for r in rows
            if r["forward_calibration_path"]
        }
    out = []
    for day, arc in enumerate(arcs, start=1):
        if arc["state"] != "done" or arc["arc_id"] not in forward:
            out.append({"day": day, "state": arc["state"], "reason": arc["reason"]})
            continue
        with warnings.catch_warnings():
            # The arc's folder holds the archive's copy of the spacecraft file, not the
            # simulation's: the same content under another name.
            warnings.simplefilter("ignore", AttreconWarning)
            figures = evaluate(Solution.load(arc["products"]), truth)
        calibration = read_calibration(forward[arc["arc_id"]])
        error = calibration.posterior.mean - p_true
        whitened = calibration.posterior.sqrt_information @ error
        out.append(
            {
                "day": day,
                "state": "done",
                "rms_deg": figures["attitude_error_deg"]["rms"],
                "outside_3sigma": figures["fraction_outside_3sigma"],
                "phase_error_deg": figures["body_phase"]["constant_error_deg"],
                "forward_phase_sigma_deg": calibration.body_phase_sigma_deg,
                "phase_sigma_deg": arc["body_phase_sigma_deg"],
                "median_sigma_z_deg": float(
                    np.median(Solution.load(arc["products"]).sigma_att_body_deg[:, 2])
                ),
                "constants_nees_per_dof": float(whitened @ whitened) / len(PARAMETER_NAMES),
            }
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="alexis")
    parser.add_argument("--days", type=int, default=7)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--workers", type=int, default=None, help="default: one per core")
    args = parser.parse_args()
    root = args.out or Path(tempfile.mkdtemp(prefix="attrecon-carry-week-"))
    weeks = {}
    for seed in args.seeds:
        kept = root / f"seed{seed}" / "week.json"
        if kept.is_file():
            weeks[seed] = json.loads(kept.read_text())
        else:
            weeks[seed] = one_seed(
                args.scenario, seed, args.days, root / f"seed{seed}", args.workers
            )
            kept.write_text(json.dumps(weeks[seed]))
        print(f"\nseed {seed}\n")
        print(
            "| day | smoothed rms | outside 3σ | phase error | phase σ: forward | smoothed | "
            "median σ about z | constants' NEES / dof |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for row in weeks[seed]:
            if row["state"] != "done":
                print(f"| {row['day']} | {row['state']}: {row['reason']} | | | | | | |")
                continue
            print(
                f"| {row['day']} | {row['rms_deg']:.3f} | {row['outside_3sigma']:.4f} | "
                f"{row['phase_error_deg']:+.3f} | {row['forward_phase_sigma_deg']:.3f} | "
                f"{row['phase_sigma_deg']:.3f} | {row['median_sigma_z_deg']:.3f} | "
                f"{row['constants_nees_per_dof']:.2f} |",
                flush=True,
            )
    print(f"\nover the seeds ({len(weeks)})\n")
    print(
        "| day | mean smoothed rms | largest outside 3σ | mean phase σ: forward | smoothed | "
        "median σ about z | constants' NEES / dof: mean | range |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for day in range(1, args.days + 1):
        rows = [w[day - 1] for w in weeks.values() if w[day - 1]["state"] == "done"]
        if not rows:
            continue
        nees = [r["constants_nees_per_dof"] for r in rows]
        print(
            f"| {day} | {np.mean([r['rms_deg'] for r in rows]):.3f} | "
            f"{max(r['outside_3sigma'] for r in rows):.4f} | "
            f"{np.mean([r['forward_phase_sigma_deg'] for r in rows]):.3f} | "
            f"{np.mean([r['phase_sigma_deg'] for r in rows]):.3f} | "
            f"{np.mean([r['median_sigma_z_deg'] for r in rows]):.3f} | "
            f"{np.mean(nees):.2f} | {min(nees):.2f} – {max(nees):.2f} |"
        )
    every = [r["constants_nees_per_dof"] for w in weeks.values() for r in w if r["state"] == "done"]
    print(f"\nconstants' NEES / dof over every seed and day: mean {np.mean(every):.2f}")


if __name__ == "__main__":
    main()
