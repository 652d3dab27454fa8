"""Figures of a solution (matplotlib, written as PNG and SVG).

Each function draws one figure onto a new matplotlib Figure and returns it; ``save`` writes
it in both formats. With a truth at hand the attitude errors are drawn with the solution's
3-sigma envelope (the paper's Fig. 3); without, the figures show what the solution alone
tells: its uncertainty (Fig. 4), the data it had, its residuals and parameters.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.lines
import matplotlib.patches
import matplotlib.pyplot as plt
import numpy as np

from attrecon.products.solution import Solution
from attrecon.rotations import rotation_vector

_AXIS_COLOURS = ("#1f77b4", "#d62728", "#2ca02c")
_SENSOR_COLOURS = {"sun": "#e69f00", "mag": "#0072b2", "horizon": "#009e73"}


#: Points drawn per curve at most: more are invisible at figure resolution and make the SVG
#: files huge.
MAX_POINTS = 2000


def _minutes(t_s) -> np.ndarray:
    return np.asarray(t_s) / 60.0


def _stride(n: int) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / MAX_POINTS))))


def _figure(rows: int = 1, height: float = 3.2):
    fig, axes = plt.subplots(rows, 1, figsize=(10, height * rows), sharex=True, squeeze=False)
    return fig, axes[:, 0]


def attitude_error_figure(t_s, dtheta_rad, sigma_deg, label: str = ""):
    """Per-axis attitude error (body frame) with the reported 3-sigma envelope."""
    fig, axes = _figure(3, 2.4)
    keep = _stride(len(t_s))
    t_s, dtheta_rad, sigma_deg = np.asarray(t_s)[keep], dtheta_rad[keep], sigma_deg[keep]
    error_deg = np.degrees(dtheta_rad)
    for i, ax in enumerate(axes):
        ax.fill_between(
            _minutes(t_s),
            -3 * sigma_deg[:, i],
            3 * sigma_deg[:, i],
            color="0.85",
            label="±3σ reported",
        )
        ax.plot(
            _minutes(t_s),
            error_deg[:, i],
            color=_AXIS_COLOURS[i],
            lw=0.8,
            label=f"error about body {'xyz'[i]}",
        )
        bound = max(np.percentile(np.abs(error_deg[:, i]), 99.5) * 1.5, 1e-4)
        ax.set_ylim(-bound, bound)
        ax.set_ylabel("deg")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title(f"Attitude error against truth{label} (cf. the paper's Fig. 3)")
    axes[-1].set_xlabel("time since start [min]")
    fig.tight_layout()
    return fig


def sigma_figure(solution: Solution, filter_solution: Solution | None = None):
    """Largest angular standard deviation against time (the paper's Fig. 4)."""
    fig, (ax,) = _figure(1, 3.4)
    ax.semilogy(
        _minutes(solution.t_s),
        solution.sigma_att_body_deg.max(axis=1),
        lw=1.0,
        label=solution.summary.get("kind", "solution"),
    )
    if filter_solution is not None:
        ax.semilogy(
            _minutes(filter_solution.t_s),
            filter_solution.sigma_att_body_deg.max(axis=1),
            lw=0.8,
            color="0.5",
            label="filter",
        )
    ax.set_ylabel("max 1σ attitude [deg]")
    ax.set_xlabel("time since start [min]")
    ax.set_title("Maximum angular standard deviation (cf. the paper's Fig. 4)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


#: Colours of what became of the measurements in the sensor timeline.
_REJECTED_COLOUR = "#d62728"
_MOON_COLOUR = "#9467bd"
_FAILED_COLOUR = "0.25"


def _bars(t: np.ndarray, gap_s: float) -> list[tuple[float, float]]:
    """(start, length) in minutes of the runs of ``t`` (sorted) at most ``gap_s`` apart."""
    if not t.size:
        return []
    breaks = np.flatnonzero(np.diff(t) > gap_s)
    starts = np.concatenate(([t[0]], t[breaks + 1]))
    stops = np.concatenate((t[breaks], [t[-1]]))
    return [(_minutes(a), _minutes(b - a)) for a, b in zip(starts, stops, strict=True)]


def sensor_timeline_figure(
    t_start_s,
    t_stop_s,
    residuals: dict[str, np.ndarray],
    fault_handling: dict | None = None,
    gap_s: float = 3.0,
):
    """Per sensor, when its measurements were used (bars where used samples are at most
    ``gap_s`` apart; a horizon crossing as a tick), rejected (red ticks: the gate, the
    geometry, a crossing against its predicted edge), dropped as the Moon's (purple ticks)
    and inside failed spans (dark bars beneath); restarts as solid and reinitializations as
    dashed vertical lines."""
    fault_handling = fault_handling or {}
    fig, (ax,) = _figure(1, 2.6)
    t_all = np.asarray(residuals["t_s"], float)
    sensor = np.asarray(residuals["sensor"]).astype(str)
    reason = np.asarray(residuals["reason"]).astype(str)
    used = np.asarray(residuals["used"]).astype(bool)
    sensors = ("sun", "mag", "horizon")
    for row, name in enumerate(sensors):
        mine = sensor == name
        colour = _SENSOR_COLOURS[name]
        spans = [s for s in fault_handling.get("failed_spans", []) if s["sensor"] == name]
        if spans:
            ax.broken_barh(
                [
                    (_minutes(s["start_s"]), max(_minutes(s["end_s"] - s["start_s"]), 0.05))
                    for s in spans
                ],
                (row - 0.45, 0.9),
                color=_FAILED_COLOUR,
                alpha=0.35,
                lw=0,
            )
        t_used = np.unique(t_all[mine & used])
        if name == "horizon":
            ax.vlines(_minutes(t_used), row - 0.3, row + 0.3, color=colour, lw=0.5)
        else:
            ax.broken_barh(_bars(t_used, gap_s), (row - 0.3, 0.6), color=colour)
        rejected = mine & ~used & ~np.isin(reason, ("failed span", "moon", "before start"))
        moon = mine & (reason == "moon")
        for rows, tick_colour in ((rejected, _REJECTED_COLOUR), (moon, _MOON_COLOUR)):
            if rows.any():
                ax.vlines(
                    _minutes(np.unique(t_all[rows])),
                    row + 0.3,
                    row + 0.45,
                    color=tick_colour,
                    lw=0.6,
                )
    for event, style in (("restarts", "-"), ("reinitializations", "--")):
        for entry in fault_handling.get(event, []):
            ax.axvline(_minutes(entry["t_s"]), color="k", ls=style, lw=0.8)
    handles = [
        matplotlib.patches.Patch(color=_FAILED_COLOUR, alpha=0.35, label="failed span"),
        matplotlib.lines.Line2D([], [], color=_REJECTED_COLOUR, label="rejected"),
        matplotlib.lines.Line2D([], [], color=_MOON_COLOUR, label="the Moon's crossing"),
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=7, ncol=3)
    ax.set_yticks([0, 1, 2], ["sun sensor", "magnetometer", "horizon crossings"])
    ax.set_ylim(-0.6, 3.3)
    ax.set_xlim(_minutes(t_start_s), _minutes(t_stop_s))
    ax.set_xlabel("time since start [min]")
    ax.set_title(
        "Measurements per sensor: used (bars, ticks), rejected, the Moon's, failed spans; "
        "restarts (solid), reinitializations (dashed)",
        fontsize=9,
    )
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def _measurements(residuals: dict[str, np.ndarray], rows: np.ndarray) -> int:
    """How many measurements (telemetry rows, as the summary counts them) the residual
    ``rows`` belong to: a measurement has a row per component (sun 2, magnetometer 3), all
    at its time, and a sensor has one measurement a time."""
    return int(np.unique(residuals["t_s"][rows]).size)


def residuals_figure(residuals: dict[str, np.ndarray]):
    """Prefit residuals per sensor over their innovation's standard deviation (state
    uncertainty included: about N(0, 1) when the filter is consistent); rejected measurements
    in grey. The legend counts measurements, as summary.json does."""
    sensors = [s for s in ("sun", "mag", "horizon") if np.any(residuals["sensor"] == s)]
    normalized = residuals["prefit"] / residuals["innovation_sigma"]
    fig, axes = _figure(max(len(sensors), 1), 2.2)
    for ax, sensor in zip(axes, sensors, strict=False):
        rows = residuals["sensor"] == sensor
        used_rows = rows & residuals["used"]
        shown = np.flatnonzero(used_rows)
        shown = shown[_stride(len(shown))]
        # Rows before the start have no prefit: neither used nor rejected.
        rejected = rows & ~residuals["used"] & np.isfinite(normalized)
        ax.plot(
            _minutes(residuals["t_s"][shown]),
            normalized[shown],
            ".",
            ms=1.0,
            color=_SENSOR_COLOURS[sensor],
            label=f"{sensor} ({_measurements(residuals, used_rows)} used)",
        )
        if rejected.any():
            ax.plot(
                _minutes(residuals["t_s"][rejected]),
                normalized[rejected],
                "x",
                ms=3,
                color="0.4",
                label=f"rejected ({_measurements(residuals, rejected)})",
            )
        ax.axhline(3, color="0.6", lw=0.5)
        ax.axhline(-3, color="0.6", lw=0.5)
        finite = normalized[shown]
        bound = max(np.percentile(np.abs(finite), 99.9) * 1.2, 4.0) if finite.size else 4.0
        ax.set_ylim(-bound, bound)
        ax.set_ylabel("prefit / σ_innovation")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title("Prefit residuals over the innovation's standard deviation")
    axes[-1].set_xlabel("time since start [min]")
    fig.tight_layout()
    return fig


_XYZ = ("x", "y", "z")
#: (title, value column, sigma column, scale, components filling the ``{}``).
PARAMETER_PANELS = (
    ("disturbance torque [N m]", "n_d_{}_body_N_m", "sigma_n_d_{}_body_N_m", 1.0, _XYZ),
    ("eddy-current factor [N m s/T²]", "k_e_N_m_s_T2", "sigma_k_e_N_m_s_T2", 1.0, (None,)),
    (
        "inertia error, diagonal [kg m²]",
        "d_inertia_{}_body_kg_m2",
        "sigma_d_inertia_{}_body_kg_m2",
        1.0,
        ("xx", "yy", "zz"),
    ),
    (
        "inertia error, products [kg m²]",
        "d_inertia_{}_body_kg_m2",
        "sigma_d_inertia_{}_body_kg_m2",
        1.0,
        ("xy", "xz", "yz"),
    ),
    ("magnetometer bias [nT]", "b_mag_{}_nT", "sigma_b_mag_{}_nT", 1.0, _XYZ),
    (
        "field model error [nT]",
        "field_error_{}_gcrs_nT",
        "sigma_field_error_{}_gcrs_nT",
        1.0,
        _XYZ,
    ),
    (
        "CO2 horizon height profile [km]",
        "co2_height_{}_km",
        "sigma_co2_height_{}_km",
        1.0,
        ("bias", "latitude"),
    ),
)


def parameters_figure(solution: Solution, truth_parameters: dict | None = None):
    """Every estimated parameter with its 1-sigma band (truth as dashed lines when known)."""
    keep = _stride(len(solution.parameters["t_s"]))
    p = {name: values[keep] for name, values in solution.parameters.items()}
    t = _minutes(p["t_s"])
    # Folders written before a parameter was estimated have no columns for it.
    panels = [panel for panel in PARAMETER_PANELS if panel[2].format(panel[4][0]) in p]
    misalignments = [
        (
            f"{name} misalignment [deg]",
            f"{key}_misalignment_{{}}_deg",
            f"sigma_{key}_misalignment_{{}}_deg",
            1.0,
            _XYZ,
        )
        for name, key in (("magnetometer", "mag"), ("sun sensor", "sun"), ("horizon sensor", "hor"))
    ]
    panels += misalignments
    fig, axes = _figure(len(panels), 2.0)
    knowledge = _knowledge(solution)
    for ax, (title, value_key, sigma_key, scale, components) in zip(axes, panels, strict=True):
        for i, c in enumerate(components):
            value = p[value_key.format(c)] * scale if c else p[value_key] * scale
            sigma = p[sigma_key.format(c)] * scale if c else p[sigma_key] * scale
            colour = _AXIS_COLOURS[i]
            ax.plot(t, value, color=colour, lw=0.9, label=c or "estimate")
            ax.fill_between(t, value - sigma, value + sigma, color=colour, alpha=0.15, lw=0)
        if truth_parameters:
            for i, level in enumerate(_truth_levels(title, truth_parameters, knowledge)):
                ax.axhline(level, color=_AXIS_COLOURS[i % 3], ls="--", lw=0.8)
        ax.set_ylabel(title, fontsize=8)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
        ax.grid(alpha=0.3)
    axes[0].set_title("Estimated parameters with 1σ bands (dashed: truth)")
    axes[-1].set_xlabel("time since start [min]")
    fig.tight_layout()
    return fig


def _knowledge(solution: Solution):
    """The spacecraft file the solution was made with (nominal inertia, CO2 height), if it is
    there."""
    from attrecon.products.solution import SPACECRAFT_COPY
    from attrecon.scenario import load_knowledge

    path = solution.folder / SPACECRAFT_COPY
    return load_knowledge(path) if path.is_file() else None


def _truth_levels(title: str, truth: dict, knowledge=None) -> list[float]:
    if title.startswith("CO2") and knowledge is not None and "co2_height_model" in truth:
        model = truth["co2_height_model"]
        return [model["h0_km"] - knowledge.horizon_sensor.co2_height_km, model["dh_km"]]
    if title.startswith("inertia error") and knowledge is not None:
        error = np.asarray(truth["inertia_kg_m2"]) - knowledge.spacecraft.inertia_kg_m2
        pairs = ((0, 0), (1, 1), (2, 2)) if "diagonal" in title else ((0, 1), (0, 2), (1, 2))
        return [float(error[i, j]) for i, j in pairs]
    if title.startswith("eddy"):
        return [truth["eddy_factor_N_m_s_T2"]]
    if title.startswith("magnetometer bias"):
        return list(truth["mag_bias_nT"])
    for prefix, sensor in (("magnetometer mis", "mag"), ("sun sensor", "sun"), ("horizon", "hor")):
        if title.startswith(prefix):
            dq = np.array(truth["misalignment"][f"dq_{sensor}"])
            return list(np.degrees(rotation_vector(dq)))
    return []


def save(fig, folder: Path, name: str) -> list[Path]:
    """Write ``name.png`` and ``name.svg``; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix in ("png", "svg"):
        path = folder / f"{name}.{suffix}"
        fig.savefig(path, dpi=110)
        paths.append(path)
    plt.close(fig)
    return paths
