"""Draw raw and calibrated |B| against IGRF-14 along SUCHAI-3 passes (docs/suchai3.md).

Usage::

    python examples/suchai3_calibration_figure.py OUT.png RESIDUALS.csv [RESIDUALS.csv ...]

Each RESIDUALS.csv is what ``attrecon calibrate-mag --residuals`` writes for one pass; the
figure has a column per pass: |B| raw, calibrated and IGRF-14 above, the calibrated |B|'s
residual in % of IGRF's below.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from attrecon.times import Time


def _columns(path: Path) -> dict[str, np.ndarray]:
    with path.open() as handle:
        rows = list(csv.DictReader(handle))
    columns = {
        name: np.array([float(r[name]) for r in rows]) for name in rows[0] if name != "time_utc"
    }
    times = Time.from_utc([r["time_utc"] for r in rows])
    columns["t_min"] = times.seconds_since(times[0]) / 60.0
    columns["start"] = times[0].utc_iso(0)
    return columns


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__.split("\n\n")[1].strip(), file=sys.stderr)
        return 2
    passes = [_columns(Path(p)) for p in argv[1:]]
    figure, axes = plt.subplots(
        2,
        len(passes),
        figsize=(4.6 * len(passes), 5.2),
        squeeze=False,
        sharex="col",
        gridspec_kw={"height_ratios": [2, 1]},
    )
    for column, c in enumerate(passes):
        top, bottom = axes[0, column], axes[1, column]
        top.plot(c["t_min"], c["raw_magnitude_nT"] / 1e3, ".", ms=1.5, color="0.6", label="raw")
        top.plot(c["t_min"], c["calibrated_magnitude_nT"] / 1e3, ".", ms=1.5, label="calibrated")
        top.plot(c["t_min"], c["model_magnitude_nT"] / 1e3, "-", lw=1.2, color="k", label="IGRF-14")
        top.set_title(f"pass of {c['start']}", fontsize=9)
        top.set_ylabel("|B| [µT]")
        percent = 100.0 * c["magnitude_residual_nT"] / c["model_magnitude_nT"]
        bottom.plot(c["t_min"], percent, ".", ms=1.5)
        bottom.axhline(0.0, color="k", lw=0.8)
        rms = np.sqrt(np.mean(percent**2))
        bottom.set_title(f"calibrated − IGRF: rms {rms:.1f} %", fontsize=9)
        bottom.set_ylabel("[% of |B|]")
        bottom.set_xlabel("minutes from the first reading")
        for axis in (top, bottom):
            axis.grid(alpha=0.3)
            axis.tick_params(labelsize=8)
    axes[0, 0].legend(fontsize=8, markerscale=6, loc="upper right")
    figure.tight_layout()
    figure.savefig(argv[0], dpi=80)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
