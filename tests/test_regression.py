"""Frozen output: a short seeded arc of `alexis` (600 s, seed 1), simulated once and kept in
tests/regression/alexis-600s/, reconstituted with the smoother must give the figures stored in
tests/regression/alexis-600s.json, so any change of the reconstitution's products shows.

The stored figures are the accuracy against the truth, final estimates and sigmas, the
measurement counts by sensor, a few smoother consistency ratios, and a fingerprint of
attitude.csv, parameters.csv and residuals.csv: a SHA-256 of what is exactly reproducible (row
counts and every text or integer column: the time stamps, the residuals' sensor, component,
unit, used and reason), and per float column its count of finite values, its sum and its sum
of squares.

The simulator's output is kept rather than made again: the truth's initial rate comes from 3 x 3
numpy linear algebra (simulation/truth.py), whose last bit depends on the OpenBLAS kernel the
CPU selects, and an arc amplifies that bit (another kernel moved the figures of a simulated and
reconstituted orbit by up to 6e-5 relative). The reconstitution of the same files is
bit-identical across kernels.

After an intended change of the products (or of the simulator, to follow it), simulate the arc
again, regenerate the figures, and commit both with the change (the diff shows what moved):

    .venv/bin/python tests/test_regression.py --update

`--perturb SECTION.KEY=FACTOR` reconstitutes the arc with one number of its spacecraft file
scaled and says whether the comparison catches it; with no option the script compares this
build with the stored figures and prints the largest deviations."""

import argparse
import hashlib
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv

from attrecon.pipeline import reconstitute
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution
from attrecon.scenario import load_scenario
from attrecon.simulation.run import simulate

REGRESSION = Path(__file__).parent / "regression"
ARC = REGRESSION / "alexis-600s"
STORED = REGRESSION / "alexis-600s.json"
ARC_SCENARIO, ARC_SEED, ARC_DURATION_S = "alexis", 1, 600.0
# What the reconstitution and the evaluation read of the simulator's output; of truth.csv only
# the columns Truth.load reads are kept.
KEPT = ("telemetry.csv", "orbit.tle", "spacecraft.toml", "truth_parameters.json")
TRUTH_COLUMNS = ("time_utc", "t_s", *(f"q_{c}_body_gcrs" for c in "wxyz"))
TRUTH_COLUMNS += tuple(f"omega_{c}_body_rad_s" for c in "xyz")
FINGERPRINTED = ("attitude.csv", "parameters.csv", "residuals.csv")
# Floats are compared to this fraction of their size. The same build and files on another CPU
# may round differently (numpy's SIMD loops, another BLAS kernel): the reconstitution of the
# kept arc came out bit-identical with OpenBLAS's Prescott and Sandybridge kernels and with
# numpy's AVX2 and FMA loops off, and a rounding-sized change inside it (one knob scaled by
# 1 + 1e-15) moved no figure by more than 1e-10 (the median by 2e-14). Any change of the model
# or its tuning moves them by far more: 1 % on one knob (torque walk, magnetometer noise,
# field-model error, CO2 height error, eddy-factor prior) moved more than 180 of the 298 figures
# beyond this, the median float by 6e-6 to 1.5e-3.
FLOAT_REL_TOL = 1e-9
FINAL_PARAMETERS = ("k_e_N_m_s_T2", "b_mag_nT", "co2_height_km", "field_error_gcrs_nT")
CONSISTENCY_STATES = (
    "omega_z_body_rad_s",
    "theta_z_body_rad",
    "k_e_N_m_s_T2",
    "b_mag_z_nT",
    "co2_height_bias_km",
)


def fingerprint(rec: Path) -> dict:
    """The exact SHA-256 and the per-column float sums of the products in rec."""
    digest = hashlib.sha256()
    columns = {}
    for name in FINGERPRINTED:
        options = pa_csv.ConvertOptions(column_types={"time_utc": pa.string()})
        table = pa_csv.read_csv(rec / name, convert_options=options)
        digest.update(f"{name} {table.num_rows}\n".encode())
        columns[name] = {}
        for column in table.column_names:
            values = table.column(column)
            if pa.types.is_floating(values.type):
                x = values.to_numpy()
                columns[name][column] = {
                    "finite": int(np.isfinite(x).sum()),
                    "sum": float(np.nansum(x)),
                    "sum_of_squares": float(np.nansum(x * x)),
                }
            else:
                text = ["" if v is None else str(v) for v in values.cast(pa.string()).to_pylist()]
                digest.update(f"{column}\n".encode() + "\n".join(text).encode() + b"\n")
    return {"sha256": digest.hexdigest(), "float_columns": columns}


def figures(arc: Path, rec: Path) -> dict:
    """The key figures of the reconstitution in rec of the simulator's output in arc."""
    solution = Solution.load(rec)
    metrics = evaluate(solution, Truth.load(arc), after_s=0.0)
    summary = solution.summary
    return {
        "accuracy_over_the_arc_deg": {
            "attitude_error_rms": metrics["attitude_error_deg"]["rms"],
            "attitude_error_max": metrics["attitude_error_deg"]["max"],
            "spin_axis_error_rms": metrics["spin_axis_error_deg"]["rms"],
            "spin_phase_error_rms": metrics["spin_phase_error_deg"]["rms"],
        },
        "final": {
            name: {
                "value": summary["final"][name]["value"],
                "sigma": summary["final"][name]["sigma"],
            }
            for name in FINAL_PARAMETERS
        },
        "measurements": {
            sensor: {key: counts[key] for key in ("available", "used", "rejected")}
            for sensor, counts in summary["measurements"].items()
        },
        "smoother_consistency_rms": {
            name: summary["smoother_consistency_rms"][name] for name in CONSISTENCY_STATES
        },
        "fingerprint": fingerprint(rec),
    }


def reconstituted(arc: Path, rec: Path) -> dict:
    reconstitute(arc / "telemetry.csv", arc / "orbit.tle", rec, smooth=True)
    return figures(arc, rec)


def flatten(figures, path=""):
    """{"/a/b[0]": value} of nested dicts and lists."""
    if isinstance(figures, dict):
        return {
            k: v
            for key, value in figures.items()
            for k, v in flatten(value, f"{path}/{key}").items()
        }
    if isinstance(figures, list):
        return {
            k: v
            for i, value in enumerate(figures)
            for k, v in flatten(value, f"{path}[{i}]").items()
        }
    return {path: figures}


def deviations(stored: dict, got: dict) -> dict:
    """Each stored figure's deviation in got: relative for a float (a column sum's against
    sqrt(n Σx²), which bounds Σ|x|, so a sum that cancels is not held to its own small size),
    0 or infinity for the rest (NaN matches NaN only), and infinity for a figure missing on
    either side."""
    stored, got = flatten(stored), flatten(got)
    out = {path: np.inf for path in set(stored) ^ set(got)}
    for path in set(stored) & set(got):
        a, b = stored[path], got[path]
        floats = isinstance(a, float) and isinstance(b, float)
        if not floats or np.isnan(a) or np.isnan(b):
            both_nan = floats and np.isnan(a) and np.isnan(b)
            out[path] = 0.0 if a == b or both_nan else np.inf
            continue
        scale = abs(a)
        if path.endswith("/sum"):
            column = path.removesuffix("/sum")
            scale = np.sqrt(stored[f"{column}/finite"] * stored[f"{column}/sum_of_squares"])
        out[path] = abs(b - a) / scale if scale > 0.0 else (0.0 if a == b else np.inf)
    return out


def mismatches(stored: dict, got: dict) -> list[str]:
    return [
        f"{path}: deviation {value:.3g}"
        for path, value in sorted(deviations(stored, got).items())
        if value > FLOAT_REL_TOL
    ]


def test_the_products_of_the_kept_arc_are_the_stored_ones(tmp_path):
    stored = json.loads(STORED.read_text())
    found = mismatches(stored["figures"], reconstituted(ARC, tmp_path / "rec"))
    assert not found, (
        f"{len(found)} figures differ from {STORED.name} (regenerate it with "
        f"`python tests/test_regression.py --update` if the change is intended): "
        + "; ".join(found[:20])
    )


def _scale(spacecraft: Path, key: str, factor: float) -> None:
    """Multiplies SECTION.KEY of a spacecraft file by factor."""
    section, name = key.split(".")
    lines, current, done = [], None, False
    for line in spacecraft.read_text().splitlines():
        if line.startswith("["):
            current = line.strip("[]")
        elif current == section and line.split(" = ")[0] == name:
            line = f"{name} = {float(line.split(' = ')[1]) * factor!r}"
            done = True
        lines.append(line)
    if not done:
        raise SystemExit(f"no {key} in {spacecraft}")
    spacecraft.write_text("\n".join(lines) + "\n")


def _keep_simulation(folder: Path) -> None:
    """Simulates the arc into folder/sim and keeps what the reconstitution and evaluation read."""
    simulate(load_scenario(ARC_SCENARIO), folder / "sim", duration_s=ARC_DURATION_S, seed=ARC_SEED)
    shutil.rmtree(ARC, ignore_errors=True)
    ARC.mkdir(parents=True)
    for name in KEPT:
        shutil.copy(folder / "sim" / name, ARC / name)
    # The simulator's own text of the columns kept.
    lines = (folder / "sim" / "truth.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [header.index(c) for c in TRUTH_COLUMNS]
    (ARC / "truth.csv").write_text(
        "".join(",".join(line.split(",")[i] for i in keep) + "\n" for line in lines)
    )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--update", action="store_true", help=f"simulate {ARC} and rewrite {STORED}"
    )
    parser.add_argument("--perturb", metavar="SECTION.KEY=FACTOR")
    args = parser.parse_args(argv)
    if args.update and args.perturb:
        parser.error("--update stores the unchanged build's figures: leave --perturb out")
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        if args.update:
            _keep_simulation(folder)
            got = reconstituted(ARC, folder / "rec")
            arc = {"scenario": ARC_SCENARIO, "seed": ARC_SEED, "duration_s": ARC_DURATION_S}
            STORED.write_text(json.dumps({"arc": arc, "figures": got}, indent=1) + "\n")
            print(f"wrote {ARC} and {STORED}")
            return 0
        arc = folder / "arc"
        shutil.copytree(ARC, arc)
        if args.perturb:
            key, factor = args.perturb.split("=")
            _scale(arc / "spacecraft.toml", key, float(factor))
        got = reconstituted(arc, folder / "rec")
    stored = json.loads(STORED.read_text())["figures"]
    values = deviations(stored, got)
    floats = [v for path, v in values.items() if isinstance(flatten(stored).get(path), float)]
    found = mismatches(stored, got)
    print(
        f"{len(found)} of {len(values)} figures beyond {FLOAT_REL_TOL:g}; float deviations: "
        f"smallest {min(floats):.3g}, median {np.median(floats):.3g}, largest {max(floats):.3g}"
    )
    for path, value in sorted(values.items(), key=lambda item: -item[1])[:10]:
        print(f"  {value:9.3g}  {path}")
    # A perturbed run must be caught; an unchanged build must match.
    return 0 if bool(found) == bool(args.perturb) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
