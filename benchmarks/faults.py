"""The estimator's fault handling on the fault scenario: two orbits of ``alexis-faults`` for
several seeds, simulated, reconstituted and evaluated, each telemetry row classed as faulty or
good from the simulator's ``truth_faults.csv``, and what the estimator excluded of each; the
same seeds of ``alexis-wobble`` (the spinner the fault scenario flies) without faults give the
attitude figures to compare with
(docs/validation.md, "Fault handling").

Usage: ``python benchmarks/faults.py [--seeds 1 2 3 4 5] [--orbits 2] [--out DIR]``.

Two more references show what the faults cost beyond the handling: the *twin*, the fault
scenario with its faults taken out (same epoch, coils and seed), and the *oracle*, the faulty
telemetry with every faulty row removed before the estimator sees it (what a perfect
exclusion of whole rows would give).

A row is *faulty* when a fault changed its reading, made it up (a Moon or spurious crossing) or
moved its time tag, and the reader kept it (a repeated frame's copy and the genuine row a
moved one displaced are dropped by the reader as duplicates, before the estimator). It is
*excluded* when the estimator did not use it, whatever the reason (the gate, a failed span, the
Moon, the model's geometry).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from attrecon.pipeline import reconstitute
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution, read_table
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import simulate
from attrecon.telemetry import read_telemetry
from attrecon.times import Time

#: The truth list's actions that leave a wrong row in the telemetry.
FAULTY_ACTIONS = ("changed", "inserted", "retimed")
#: Readings are compared as written (CSV text read back); this covers the text's rounding.
VALUE_TOLERANCE = 1e-9
#: Residual and telemetry times are the same seconds since the epoch, up to the printing of
#: ``t_s`` in residuals.csv [s].
TIME_TOLERANCE_S = 1e-7


#: The fault scenario without its faults.
TWIN_SCENARIO = (
    '[scenario]\nextends = "alexis-faults"\nname = "alexis-faults-twin"\n[truth]\nfaults = []\n'
)


def run(scenario, seed: int, orbits: float, folder: Path, simulated: bool = False):
    """Figures of the smoothed solution and of the forward filter (``simulated``: the folder's
    sim/ is there already)."""
    if not simulated:
        loaded = load_scenario(scenario)
        simulate(loaded, folder / "sim", duration_s=orbits * loaded.period_s, seed=seed)
    reconstitute(folder / "sim" / "telemetry.csv", folder / "sim" / "orbit.tle", folder / "rec")
    truth = Truth.load(folder / "sim")
    smoothed = evaluate(Solution.load(folder / "rec"), truth)
    filtered = evaluate(
        Solution.load(folder / "rec", "attitude_filter.csv"), truth, final_key="filter_final"
    )
    return smoothed, filtered


def oracle(faulty: Path, folder: Path) -> None:
    """folder/sim: faulty/sim with the telemetry's faulty rows (by kind and time) removed."""
    shutil.copytree(faulty / "sim", folder / "sim")
    lines = _truth_lines(faulty / "sim" / "truth_faults.csv")
    bad = {
        (kind, time)
        for kind, time, action in zip(
            lines["kind"], lines["time_utc"], lines["action"], strict=True
        )
        if action in FAULTY_ACTIONS
    }
    with (faulty / "sim" / "telemetry.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    kept = [rows[0]] + [row for row in rows[1:] if (row[1], row[0]) not in bad]
    with (folder / "sim" / "telemetry.csv").open("w", newline="") as f:
        csv.writer(f).writerows(kept)


def _kept_rows(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    """The rows the reader kept, per sensor: time (ISO, as in the truth list), seconds since
    the solution's epoch, and the values as read."""
    knowledge = load_knowledge(folder / "sim" / "spacecraft.toml")
    telemetry = read_telemetry(
        folder / "sim" / "telemetry.csv",
        raw_field_range_nT=knowledge.magnetometer.raw_field_range_nT,
        mag_calibration=knowledge.magnetometer.calibration,
    )
    summary = json.loads((folder / "rec" / "summary.json").read_text())
    epoch = Time.from_utc(summary["epoch_utc"])
    rows = {
        "sun": (
            telemetry.sun_time,
            np.column_stack([telemetry.sun_alpha_deg, telemetry.sun_beta_deg]),
        ),
        "mag": (telemetry.mag_time, telemetry.mag_sensor_nT),
        "horizon": (telemetry.horizon_time, telemetry.horizon_earth_in[:, None].astype(float)),
    }
    return {
        kind: {
            "time_utc": time.utc_iso(6) if len(time) else np.zeros(0, dtype=str),
            "t_s": time.seconds_since(epoch) if len(time) else np.zeros(0),
            "values": values,
        }
        for kind, (time, values) in rows.items()
    }


def _truth_lines(path: Path) -> dict[str, np.ndarray]:
    """The truth list's columns as text (its times as written, not parsed)."""
    with path.open(newline="") as f:
        lines = list(csv.DictReader(f))
    names = lines[0].keys() if lines else ("kind", "action", "time_utc")
    return {name: np.array([line[name] for line in lines], dtype=object) for name in names}


def _faulty(kept: dict, truth_lines: dict) -> dict[str, np.ndarray]:
    """Per sensor, the fault kind of each kept row ('' for a good row)."""
    out = {}
    for kind, rows in kept.items():
        label = np.full(len(rows["t_s"]), "", dtype=object)
        where = {t: i for i, t in enumerate(rows["time_utc"])}
        mine = (truth_lines["kind"] == kind) & np.isin(truth_lines["action"], FAULTY_ACTIONS)
        for line in np.flatnonzero(mine):
            i = where.get(truth_lines["time_utc"][line])
            if i is None:
                continue
            if kind == "horizon":
                written = np.array([truth_lines["horizon_edge"][line] == "in"], dtype=float)
            else:
                names = (
                    ("sun_alpha_deg", "sun_beta_deg")
                    if kind == "sun"
                    else ("mag_x_nT", "mag_y_nT", "mag_z_nT")
                )
                written = np.array([float(truth_lines[n][line]) for n in names])
            # The kept row is the faulty one (not a genuine row of the same time).
            scale = np.maximum(np.abs(written), 1.0)
            if np.all(np.abs(rows["values"][i] - written) <= VALUE_TOLERANCE * scale):
                label[i] = label[i] or str(truth_lines["fault"][line])
        out[kind] = label
    return out


def classify(folder: Path) -> dict:
    """What the estimator did with the faulty and the good rows of one run."""
    kept = _kept_rows(folder)
    truth_lines = _truth_lines(folder / "sim" / "truth_faults.csv")
    labels = _faulty(kept, truth_lines)
    residuals = read_table(folder / "rec" / "residuals.csv")
    sensor = np.asarray(residuals["sensor"]).astype(str)
    reason = np.asarray(residuals["reason"]).astype(str)
    reason[np.isin(reason, ("None", "nan"))] = ""
    used = np.asarray(residuals["used"]).astype(bool)
    t_s = residuals["t_s"].astype(float)
    faulty = Counter()
    faulty_excluded = Counter()
    good = Counter()
    good_excluded = Counter()
    excluded_reasons = {"faulty": Counter(), "good": Counter()}
    for kind, rows in kept.items():
        mine = np.flatnonzero(sensor == kind)
        # One residual row per component: the first of each measurement.
        first = mine[np.r_[True, np.diff(t_s[mine]) != 0]] if len(mine) else mine
        index = np.searchsorted(t_s[first], rows["t_s"] - TIME_TOLERANCE_S)
        index = np.minimum(index, max(len(first) - 1, 0))
        found = (
            np.abs(t_s[first][index] - rows["t_s"]) <= TIME_TOLERANCE_S
            if len(first)
            else np.zeros(len(rows["t_s"]), dtype=bool)
        )
        for i in range(len(rows["t_s"])):
            label = labels[kind][i]
            if not found[i]:
                continue  # a sensor the spacecraft file disables
            row = first[index[i]]
            excluded = not used[row]
            if label:
                faulty[label] += 1
                faulty_excluded[label] += excluded
                if excluded:
                    excluded_reasons["faulty"][reason[row]] += 1
            else:
                good[kind] += 1
                good_excluded[kind] += excluded
                if excluded:
                    excluded_reasons["good"][reason[row]] += 1
    return {
        "faulty": dict(faulty),
        "faulty_excluded": dict(faulty_excluded),
        "good": dict(good),
        "good_excluded": dict(good_excluded),
        "excluded_reasons": {k: dict(v) for k, v in excluded_reasons.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--orbits", type=float, default=2.0)
    parser.add_argument("--out", type=Path)
    parser.add_argument(
        "--no-reference",
        action="store_true",
        help="skip the reference runs (alexis, the twin, the oracle)",
    )
    args = parser.parse_args()
    base = args.out or Path(tempfile.mkdtemp())
    twin = base / "twin.toml"
    base.mkdir(parents=True, exist_ok=True)
    twin.write_text(TWIN_SCENARIO)
    print(
        "| seed | faulty rows | excluded | good rows | excluded | att rms | alexis | ratio | "
        "twin | oracle | outside 3σ smoother / filter | twin filter | failed spans | restarts "
        "| reinitializations |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    by_fault = Counter()
    by_fault_excluded = Counter()
    reasons = {"faulty": Counter(), "good": Counter()}
    for seed in args.seeds:
        folder = base / f"faults{seed}"
        m, f = run("alexis-faults", seed, args.orbits, folder)
        c = classify(folder)
        (folder / "faults.json").write_text(json.dumps({"rows": c, "smoothed": m}, indent=2))
        by_fault.update(c["faulty"])
        by_fault_excluded.update(c["faulty_excluded"])
        for k in reasons:
            reasons[k].update(c["excluded_reasons"][k])
        reference = twin_rms = oracle_rms = twin_filter = None
        if not args.no_reference:
            # The spinner the fault scenario flies (alexis-faults extends alexis-wobble).
            r, _ = run("alexis-wobble", seed, args.orbits, base / f"alexis{seed}")
            reference = r["attitude_error_deg"]["rms"]
            t, tf = run(twin, seed, args.orbits, base / f"twin{seed}")
            twin_rms = t["attitude_error_deg"]["rms"]
            twin_filter = tf["fraction_outside_3sigma"]
            oracle(folder, base / f"oracle{seed}")
            o, _ = run(None, seed, args.orbits, base / f"oracle{seed}", simulated=True)
            oracle_rms = o["attitude_error_deg"]["rms"]
        summary = json.loads((folder / "rec" / "summary.json").read_text())
        handling = summary.get("fault_handling", {})
        n_faulty, n_fx = sum(c["faulty"].values()), sum(c["faulty_excluded"].values())
        n_good, n_gx = sum(c["good"].values()), sum(c["good_excluded"].values())
        rms = m["attitude_error_deg"]["rms"]

        def shown(value, form):
            return "—" if value is None else format(value, form)

        print(
            f"| {seed} | {n_faulty} | {n_fx} ({100 * n_fx / max(n_faulty, 1):.1f} %) | {n_good} "
            f"| {n_gx} ({100 * n_gx / max(n_good, 1):.2f} %) | {rms:.3f} | "
            f"{shown(reference, '.3f')} | "
            f"{shown(None if reference is None else rms / reference, '.2f')} | "
            f"{shown(twin_rms, '.3f')} | {shown(oracle_rms, '.3f')} | "
            f"{m['fraction_outside_3sigma']:.4f} / {f['fraction_outside_3sigma']:.4f} | "
            f"{shown(twin_filter, '.4f')} | {len(handling.get('failed_spans', []))} | "
            f"{len(handling.get('restarts', []))} | "
            f"{len(handling.get('reinitializations', []))} |",
            flush=True,
        )
    print()
    print("| fault | faulty rows (all seeds) | excluded |")
    print("|---|---|---|")
    for fault in sorted(by_fault):
        n, x = by_fault[fault], by_fault_excluded[fault]
        print(f"| {fault} | {n} | {x} ({100 * x / n:.1f} %) |")
    print()
    for k in ("faulty", "good"):
        print(
            f"excluded {k} rows by reason: "
            + ", ".join(f"{r or 'used'}: {n}" for r, n in sorted(reasons[k].items()))
        )


if __name__ == "__main__":
    main()
