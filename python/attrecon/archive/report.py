"""The mission's report page of one satellite: what the archive holds, every arc's figures, and
three figures over the mission: the smoothed attitude's sigma (the spin phase's above all),
the whitened residuals' rms per sensor, and the constants' calibration arc after arc."""

from __future__ import annotations

import html
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from attrecon.estimation.calibration import PARAMETER_NAMES
from attrecon.io import atomic_path
from attrecon.times import Time

from .layout import Archive
from .merged import calibration_history, image_tag
from .plan import SatellitePlan

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
td, th { padding: 0.2em 0.6em; border-bottom: 1px solid #eee; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
img { width: 100%; max-width: 1100px; }
.note { color: #666; font-size: 0.9em; }
"""
_SENSORS = (("sun", "#e69f00"), ("mag", "#0072b2"), ("horizon", "#009e73"))
#: The calibration figure's panels: title, unit, parameters, scale from the parameter's unit.
_PANELS = (
    ("magnetometer bias", "nT", ("b_mag_x_nT", "b_mag_y_nT", "b_mag_z_nT"), 1.0),
    ("eddy-current factor", "N m s/T²", ("k_e_N_m_s_T2",), 1.0),
    ("sun sensor misalignment", "deg", tuple(f"theta_{a}_sun_rad" for a in "xyz"), 180 / np.pi),
    ("horizon sensor misalignment", "deg", tuple(f"theta_{a}_hor_rad" for a in "xyz"), 180 / np.pi),
    ("magnetometer misalignment", "deg", tuple(f"theta_{a}_mag_rad" for a in "xyz"), 180 / np.pi),
    ("CO2 horizon height", "km", ("co2_height_bias_km", "co2_height_latitude_km"), 1.0),
)


def _dates(tai_ns) -> np.ndarray:
    return Time(np.asarray(tai_ns, np.int64)).utc_datetime64()


def sigma_figure(dates, sigma_deg):
    """The median 1-sigma of each arc's smoothed attitude about the body axes."""
    fig, ax = plt.subplots(figsize=(10, 3.4))
    for i, (label, colour) in enumerate(
        (
            ("about body x", "#1f77b4"),
            ("about body y", "#d62728"),
            ("about body z (spin phase)", "k"),
        )
    ):
        ax.semilogy(dates, sigma_deg[:, i], "o-", ms=3, lw=0.8, color=colour, label=label)
    ax.set_ylabel("median 1σ [deg]")
    ax.set_title("Smoothed attitude's sigma, arc by arc (median over each arc)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.margins(y=0.15)
    fig.autofmt_xdate()
    fig.subplots_adjust(left=0.11, right=0.98, top=0.9, bottom=0.22)
    return fig


def residual_figure(dates, rms: dict[str, np.ndarray]):
    """Per sensor, the rms of the whitened residuals of the measurements used, arc by arc."""
    fig, ax = plt.subplots(figsize=(10, 3.4))
    for sensor, colour in _SENSORS:
        ax.plot(dates, rms[sensor], "o-", ms=3, lw=0.8, color=colour, label=sensor)
    ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
    ax.set_ylabel("rms of residual / σ")
    ax.set_title("Whitened residuals (prefit / measurement σ) of the measurements used, arc by arc")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.autofmt_xdate()
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.22)
    return fig


def calibration_figure(dates, values, sigmas):
    """The forward pass's calibration at each arc's end with its 1-sigma."""
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    index = {name: i for i, name in enumerate(PARAMETER_NAMES)}
    for ax, (title, unit, names, scale) in zip(axes.flat, _PANELS, strict=True):
        for k, name in enumerate(names):
            i = index[name]
            colour = ("#1f77b4", "#d62728", "#2ca02c")[k]
            value, sigma = values[:, i] * scale, sigmas[:, i] * scale
            ax.fill_between(dates, value - sigma, value + sigma, color=colour, alpha=0.2, lw=0)
            ax.plot(
                dates,
                value,
                "o-",
                ms=3,
                lw=0.8,
                color=colour,
                label=name.removesuffix("_rad").removesuffix(f"_{unit}").removesuffix("_N_m_s_T2"),
            )
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Calibration carried forward: each arc's estimate at its end (±1σ)")
    fig.autofmt_xdate()
    fig.subplots_adjust(left=0.08, right=0.98, top=0.92, bottom=0.1, hspace=0.3, wspace=0.22)
    return fig


def _save(fig, folder: Path, name: str) -> Path:
    """The figure as PNG (the page embeds it; no SVG: drawing one costs as much again)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = []
    for row in rows:
        cells = []
        for value in row:
            numeric = isinstance(value, int | float | np.floating)
            text = f"{value:.4g}" if isinstance(value, float | np.floating) else str(value)
            cells.append(f"<td class={'num' if numeric else ''}>{html.escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def mission_report(archive: Archive, plan: SatellitePlan, calibrated, folder: Path) -> Path:
    """Write ``report.html`` and ``report_figures/`` into ``folder``."""
    name = plan.satellite["name"]
    catalog = archive.catalog
    files = catalog.query("SELECT * FROM telemetry_files WHERE satellite = ?", (name,))
    rejected: dict[str, int] = {}
    for f in files:
        for reason, n in json.loads(f["rejected_json"]).items():
            rejected[reason] = rejected.get(reason, 0) + n
    done = [a for a in plan.arcs if a.results]
    overview = [
        ("satellite", name),
        ("arcs", f"{len(plan.arcs)} ({sum(a.state == 'done' for a in plan.arcs)} done)"),
        ("telemetry files", len(files)),
        ("rows", sum(a.row["rows"] for a in plan.arcs)),
        ("duplicate rows dropped", sum(f["duplicates"] for f in files)),
        ("conflicting rows dropped (the archive's kept)", sum(f["conflicts"] for f in files)),
        *((f"rows dropped: {r}", n) for r, n in sorted(rejected.items())),
    ]
    sections = [("Summary", _table(("", ""), overview))]
    rows = []
    for a in plan.arcs:
        r = a.results
        sigma = (r.get("sigma_att_body_median_deg") or [""] * 3)[2]
        rms = r.get("whitened_rms") or {}
        rows.append(
            (
                a.arc_id,
                Time(a.row["first_tai_ns"]).utc_iso(0),
                Time(a.row["last_tai_ns"]).utc_iso(0),
                a.row["rows"],
                r.get("measurements_used", ""),
                r.get("measurements_rejected", ""),
                sigma,
                *(float(rms[s]) if rms.get(s) is not None else "" for s, _ in _SENSORS),
                a.state + (f": {a.reason}" if a.reason else ""),
            )
        )
    header = (
        "arc",
        "first",
        "last",
        "rows",
        "used",
        "rejected",
        "σ spin phase [deg]",
        "rms sun",
        "rms mag",
        "rms horizon",
        "state",
    )
    sections.append(("Arcs", _table(header, rows)))
    figure_dir = folder / "report_figures"
    images = []
    if done:
        mid = _dates([(a.row["first_tai_ns"] + a.row["last_tai_ns"]) // 2 for a in done])
        sigma = np.array([a.results["sigma_att_body_median_deg"] for a in done])
        images.append(_save(sigma_figure(mid, sigma), figure_dir, "mission_sigma"))
        rms = {
            s: np.array(
                [
                    a.results["whitened_rms"][s]
                    if a.results["whitened_rms"][s] is not None
                    else np.nan
                    for a in done
                ]
            )
            for s, _ in _SENSORS
        }
        images.append(_save(residual_figure(mid, rms), figure_dir, "mission_residuals"))
    if calibrated:
        ends, values, sigmas = calibration_history(archive, calibrated)
        ends_dt = Time.from_utc(ends).utc_datetime64()
        images.append(
            _save(calibration_figure(ends_dt, values, sigmas), figure_dir, "mission_calibration")
        )
    sections.append(("Over the mission", "".join(image_tag(p) for p in images)))
    body = "".join(f"<h2>{html.escape(t)}</h2>{c}" for t, c in sections)
    page = (
        "<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
        f"<title>attrecon archive: {html.escape(name)}</title><style>{_STYLE}</style></head>"
        f"<body><h1>Attitude archive: {html.escape(name)}</h1>"
        f"<p class=note>{html.escape(str(archive.root))}</p>{body}"
        "<p class=note>Each arc is reconstituted with the constants' calibration left out of "
        "its own data (leave-one-out: docs/archive.md); the sigma about body z is the spin "
        "phase's.</p></body></html>"
    )
    out = folder / "report.html"
    with atomic_path(out) as temporary:
        temporary.write_text(page)
    return out
