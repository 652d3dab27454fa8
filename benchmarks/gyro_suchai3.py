"""The gyro estimator on SUCHAI-3's two passes (docs/suchai3.md): each pass converted with
examples/suchai3_to_telemetry.py, its magnetometer calibrated with attrecon calibrate-mag,
and reconstituted with examples/suchai3_gyro_spacecraft.toml and the calibration appended.

    python benchmarks/gyro_suchai3.py [--data DIR] [--tle FILE] [--out out/gyro_suchai3]

The magnetometer's noise per axis is each pass's calibration residual (rms of |B| against
IGRF-14, ``rms_residual_nT``); a second run (``innovations``) takes instead the first run's
prefit residual rms per axis, a covariance match whose NIS is near 1 by construction.
Prints per run the magnetometer's mean NIS per degree of freedom, the blocks rejected, the
gyro bias with its sigma and the attitude's largest sigma.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import tomllib
from pathlib import Path

import numpy as np

import attrecon
from attrecon.cli import main as attrecon_main
from attrecon.scenario import load_knowledge

ROOT = Path(__file__).parent.parent
SHARED = ROOT.parent / "shared" / "reference-data"
PASSES = ("2022-09-19", "2023-09-04")


def _converter():
    spec = importlib.util.spec_from_file_location(
        "suchai3_to_telemetry", ROOT / "examples" / "suchai3_to_telemetry.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _spacecraft(out: Path, calibration_text: str, noise_nT: float) -> Path:
    text = (ROOT / "examples" / "suchai3_gyro_spacecraft.toml").read_text()
    lines = [
        f"noise_nT = {noise_nT:.1f}" if line.startswith("noise_nT = ") else line
        for line in text.splitlines()
    ]
    path = out / "spacecraft.toml"
    path.write_text("\n".join(lines) + "\n\n" + calibration_text)
    load_knowledge(path)
    return path


def _prefit_rms(solution: Path) -> float:
    with (solution / "residuals.csv").open() as handle:
        prefit = [float(r["prefit"]) for r in csv.DictReader(handle) if r["sensor"] == "mag"]
    return float(np.sqrt(np.mean(np.square(prefit))))


def _figures(solution: Path) -> dict:
    summary = json.loads((solution / "summary.json").read_text())
    mag = summary["measurements"]["mag"]
    final = summary["final"]
    with (solution / "attitude.csv").open() as handle:
        sigma = max(
            max(float(r[f"sigma_att_{a}_body_deg"]) for a in "xyz") for r in csv.DictReader(handle)
        )
    return {
        "mag_nis_per_dof": mag["nis_per_dof_mean"],
        "mag_blocks": mag["blocks"],
        "mag_rejected": mag["rejected"],
        "gyro_bias_deg_s": [np.degrees(final[f"b_gyro_{a}_rad_s"]["value"]) for a in "xyz"],
        "gyro_bias_sigma_deg_s": [np.degrees(final[f"b_gyro_{a}_rad_s"]["sigma"]) for a in "xyz"],
        "largest_attitude_sigma_deg": sigma,
        "start": summary["start"]["method"],
    }


def run_pass(name: str, data: Path, tle: Path, out: Path) -> dict:
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    telemetry = folder / "telemetry.csv"
    _converter().convert(data / f"suchai3_obc_{name}.csv", telemetry)
    calibration = folder / "mag_calibration.toml"
    status = attrecon_main(
        [
            "calibrate-mag",
            str(telemetry),
            "--orbit",
            str(tle),
            "--spacecraft",
            str(ROOT / "examples" / "suchai3_spacecraft.toml"),
            "--out",
            str(calibration),
        ]
    )
    if status not in (0, None):
        raise SystemExit(f"calibrate-mag failed on {name}")
    text = calibration.read_text()
    residual_nT = float(
        tomllib.loads(text)["magnetometer"]["calibration"]["fit"]["rms_residual_nT"]
    )
    figures = {"calibration_residual_nT": residual_nT}
    noise = residual_nT
    for label in ("calibration", "innovations"):
        solution = folder / f"solution_{label}"
        spacecraft = _spacecraft(folder, text, noise)
        attrecon.reconstitute(telemetry, tle, solution, spacecraft_path=spacecraft)
        figures[label] = {"noise_nT": noise, **_figures(solution)}
        noise = _prefit_rms(solution)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=SHARED / "telemetry" / "suchai3-spel-uchile")
    parser.add_argument("--tle", type=Path, default=SHARED / "tle-history" / "sat000052191.txt")
    parser.add_argument("--out", type=Path, default=Path("out/gyro_suchai3"))
    args = parser.parse_args()
    for name in PASSES:
        f = run_pass(name, args.data, args.tle, args.out)
        print(f"pass {name}: calibration residual {f['calibration_residual_nT']:.0f} nT")
        for label in ("calibration", "innovations"):
            r = f[label]
            bias = ", ".join(
                f"{b:+.3f} ± {s:.3f}"
                for b, s in zip(r["gyro_bias_deg_s"], r["gyro_bias_sigma_deg_s"], strict=True)
            )
            print(
                f"  noise {r['noise_nT']:.0f} nT ({label}): NIS/dof {r['mag_nis_per_dof']:.2f}, "
                f"{r['mag_rejected']} of {r['mag_blocks']} rejected, gyro bias [{bias}] deg/s, "
                f"largest attitude sigma {r['largest_attitude_sigma_deg']:.1f} deg"
            )


if __name__ == "__main__":
    main()
