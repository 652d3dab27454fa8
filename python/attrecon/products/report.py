"""``attrecon report``: one self-contained HTML page for a solution (figures embedded).

The page opens anywhere, offline: every image is inline (base64 PNG), the style is inline,
nothing is fetched. The figures are also left beside it as PNG and SVG.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from attrecon.errors import AttreconError
from attrecon.io import atomic_path, check_output_folder, staged_folder
from attrecon.products import figures
from attrecon.products.evaluate import Truth, attitude_errors, evaluate
from attrecon.products.solution import Solution, read_table

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0; }
td, th { padding: 0.25em 0.8em; border-bottom: 1px solid #eee; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
img { width: 100%; max-width: 1100px; }
.note { color: #666; font-size: 0.9em; }
"""


def _image(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}">'


def _rows(pairs) -> str:
    out = []
    for name, value in pairs:
        cell = html.escape(str(value))
        numeric = isinstance(value, int | float | np.floating)
        out.append(
            f"<tr><th>{html.escape(name)}</th><td class={'num' if numeric else ''}>{cell}</td></tr>"
        )
    return "<table>" + "".join(out) + "</table>"


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _number(value: float, digits: int) -> str:
    """``value`` to ``digits`` significant digits: plain from 0.001 to 10⁶, otherwise as
    m × 10ⁿ (a figure a person reads, not a float's seventeen digits)."""
    if not np.isfinite(value):
        return str(value)
    if value == 0.0:
        return "0"
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    exponent = int(exponent)  # of the rounded value, so 0.09996 to 3 digits is 0.100
    if -3 <= exponent < 6:
        decimals = digits - 1 - exponent
        if decimals < 0:  # 19235 to 4 digits is 19240
            return f"{round(value, decimals):.0f}"
        return f"{value:.{decimals}f}"
    return f"{mantissa} × 10{str(exponent).translate(_SUPERSCRIPT)}"


def _fmt(value, digits=4, unit: str = "") -> str:
    """A figure (or a list of them) to ``digits`` significant digits, with its unit."""
    if value is None:
        return "—"
    if isinstance(value, list | tuple):
        text = ", ".join(_fmt(v, digits) for v in value)
    elif isinstance(value, float | np.floating):
        text = _number(float(value), digits)
    else:
        text = str(value)
    return f"{text} {unit}" if unit else text


#: What the figure folder beside a report holds.
FIGURE_PRODUCTS = ("*.png", "*.svg")
#: The residual columns the figures read.
RESIDUAL_COLUMNS = ("t_s", "sensor", "prefit", "innovation_sigma", "used", "reason")


def _fault_handling(summary: dict, handling: dict) -> str:
    """The measurements excluded by reason, the failed spans, restarts and reinitializations."""
    reasons = []
    for sensor, counts in summary["measurements"].items():
        for reason, count in counts.get("by_reason", {}).items():
            reasons.append((f"{sensor}: {reason}", count))
    parts = [_rows(reasons) if reasons else "<p>No measurement was excluded.</p>"]
    spans = handling.get("failed_spans", [])
    if spans:
        head = "".join(
            f"<th>{html.escape(h)}</th>"
            for h in ("sensor", "start", "end", "reason", "excluded", "recovered")
        )
        rows = "".join(
            "<tr>"
            + "".join(
                f"<td>{html.escape(str(v))}</td>"
                for v in (
                    s["sensor"],
                    s["start_utc"],
                    s["end_utc"],
                    s["reason"],
                    s["measurements_excluded"],
                    "yes" if s["recovered"] else "no",
                )
            )
            + "</tr>"
            for s in spans
        )
        parts.append(f"<h3>Failed spans</h3><table><tr>{head}</tr>{rows}</table>")
    for title, key in (("Restarts", "restarts"), ("Reinitializations", "reinitializations")):
        entries = handling.get(key, [])
        if entries:
            items = "".join(
                f"<li>{html.escape(e['time_utc'])}: {html.escape(e['start']['method'])}"
                + (
                    f" (lost since {html.escape(e['lost_since_utc'])})"
                    if "lost_since_utc" in e
                    else f" (after a gap of {e['gap_s']:.0f} s)"
                )
                + "</li>"
                for e in entries
            )
            parts.append(f"<h3>{title}</h3><ul>{items}</ul>")
    return "".join(parts)


def make_report(
    solution_dir: str | Path, out: str | Path, truth_dir: str | Path | None = None
) -> Path:
    out = Path(out)
    if out.is_dir():
        raise AttreconError(f"the output {out} is a folder; give a file name (report.html)")
    solution = Solution.load(solution_dir)
    figure_dir = out.parent / f"{out.stem}_figures"
    check_output_folder(figure_dir)
    residuals = read_table(solution.folder / "residuals.csv")
    missing = [c for c in RESIDUAL_COLUMNS if c not in residuals]
    if missing:
        raise AttreconError(
            f"{solution.folder / 'residuals.csv'} has no column {missing[0]} (written by an "
            "older attrecon?); reconstitute again"
        )
    residuals["used"] = np.asarray(residuals["used"]).astype(bool)
    residuals["sensor"] = np.asarray(residuals["sensor"]).astype(str)
    # A used measurement's reason is an empty cell (read as null).
    residuals["reason"] = np.array(
        ["" if r is None else str(r) for r in residuals["reason"]], dtype=object
    )
    filter_solution = None
    if (solution.folder / "attitude_filter.csv").is_file():
        filter_solution = Solution.load(solution.folder, "attitude_filter.csv")

    truth = Truth.load(truth_dir) if truth_dir is not None else None
    sections = []
    summary = solution.summary
    start = summary["start"]
    overview = [
        ("span", f"{summary['span_utc'][0]} .. {summary['span_utc'][1]}"),
        ("start", f"{start['method']} at {start['time_utc']} (rate from {start['rate_method']})"),
        ("solution", summary.get("kind", "filter")),
        ("epochs", len(solution.t_s)),
    ]
    for sensor, counts in summary["measurements"].items():
        overview.append(
            (f"{sensor} measurements", f"{counts['used']} used, {counts['rejected']} rejected")
        )
    for reason, count in summary.get("telemetry_rows_rejected", {}).items():
        overview.append((f"telemetry rows dropped: {reason}", count))
    sigma_max = solution.sigma_att_body_deg.max(axis=1)
    overview.append(("median largest 1σ attitude", _fmt(float(np.median(sigma_max)), 3, "deg")))
    sections.append(("Summary", _rows(overview)))
    handling = summary.get("fault_handling")
    if handling is not None:
        sections.append(("Fault handling", _fault_handling(summary, handling)))

    final = summary["final"]
    estimates = [
        (name, f"{_fmt(v['value'])} ± {_fmt(v['sigma'], 2)} {v.get('unit', '')}")
        for name, v in final.items()
    ]
    sections.append(("Final estimates (1σ)", _rows(estimates)))

    # The figures are staged and moved in with the page: a failed report leaves the folder
    # as it was, and a rerun removes figures an earlier one made that this one does not.
    with staged_folder(figure_dir, FIGURE_PRODUCTS) as staging:
        images = []
        truth_parameters = None
        if truth is not None:
            metrics = evaluate(solution, truth)
            truth_parameters = truth.parameters
            rows = [
                ("first fix error", _fmt(metrics["init_error_deg"], 3, "deg")),
                (
                    "attitude error rms / p99 / max",
                    " / ".join(
                        _fmt(metrics["attitude_error_deg"][k], 3) for k in ("rms", "p99", "max")
                    )
                    + " deg",
                ),
                ("spin-axis error rms", _fmt(metrics["spin_axis_error_deg"]["rms"], 3, "deg")),
                ("spin-phase error rms", _fmt(metrics["spin_phase_error_deg"]["rms"], 3, "deg")),
                (
                    "rate error, max relative after 560 s",
                    _fmt(metrics["rate_error_rel_max_after_560s"], 2),
                ),
                ("magnetometer bias error", _fmt(metrics["mag_bias_error_nT"], 3, "nT")),
                ("eddy-current factor relative error", _fmt(metrics["eddy_factor_rel_error"], 2)),
                (
                    "epochs outside 3σ",
                    _fmt(100.0 * metrics["fraction_outside_3sigma"], 2, "%"),
                ),
                ("mean NEES (3 dof, ideal 3)", _fmt(metrics["nees_mean"], 3)),
            ]
            sections.append(
                (
                    "Against the truth",
                    _rows(rows)
                    + (
                        f"<p class=note>Statistics over the epochs from {metrics['after_s']:.0f} s "
                        "after the start.</p>"
                    ),
                )
            )
            t_s, dtheta, *_rest, ia, _ = attitude_errors(solution, truth)
            images.append(
                figures.save(
                    figures.attitude_error_figure(t_s, dtheta, solution.sigma_att_body_deg[ia]),
                    staging,
                    "attitude_error",
                )
            )
        images.append(
            figures.save(figures.sigma_figure(solution, filter_solution), staging, "sigma_max")
        )
        images.append(
            figures.save(
                figures.sensor_timeline_figure(
                    solution.t_s[0], solution.t_s[-1], residuals, handling
                ),
                staging,
                "sensor_timeline",
            )
        )
        images.append(figures.save(figures.residuals_figure(residuals), staging, "residuals"))
        images.append(
            figures.save(
                figures.parameters_figure(solution, truth_parameters), staging, "parameters"
            )
        )
        sections.append(("Figures", "".join(_image(paths[0]) for paths in images)))

        body = "".join(f"<h2>{html.escape(title)}</h2>{content}" for title, content in sections)
        page = (
            "<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
            f"<title>attrecon report: {html.escape(str(solution.folder))}</title>"
            f"<style>{_STYLE}</style></head><body>"
            f"<h1>Attitude reconstitution: {html.escape(summary.get('spacecraft', ''))}</h1>"
            f"<p class=note>{html.escape(str(solution.folder))}</p>{body}</body></html>"
        )
        with atomic_path(out) as temporary:
            temporary.write_text(page)
    return out
