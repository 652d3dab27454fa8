"""``archive status``: per satellite, what the archive holds; per arc, its span, rows, the
measurements used and rejected, the spin phase's sigma (the median about body z and the body
phase's at the arc's end), the residuals' statistics, what the fault handling did (failed
sensor spans, restarts, reinitializations) and its state. Read from the catalog alone (no
lock: a run may be going on)."""

from __future__ import annotations

import json

from attrecon.times import Time

from .layout import Archive
from .plan import arc_states, satellite_plan


def status(root, satellite: str | None = None) -> dict:
    with Archive(root) as archive:
        catalog = archive.catalog
        satellites = [catalog.satellite(satellite)] if satellite else catalog.satellites()
        out = {"archive": str(archive.root), "satellites": []}
        for s in satellites:
            plan = satellite_plan(catalog, s)
            arc_states(plan)
            files = catalog.query(
                "SELECT * FROM telemetry_files WHERE satellite = ? ORDER BY ingested_utc",
                (s["name"],),
            )
            rejected: dict[str, int] = {}
            for f in files:
                for reason, n in json.loads(f["rejected_json"]).items():
                    rejected[reason] = rejected.get(reason, 0) + n
            merged = catalog.one("SELECT * FROM merged WHERE satellite = ?", (s["name"],))
            sources = catalog.query(
                "SELECT kind, original_name FROM orbit_sources WHERE satellite = ? ORDER BY id",
                (s["name"],),
            )
            entry = {
                "name": s["name"],
                "spacecraft_file": s["spacecraft_path"],
                "arc_hours": s["arc_hours"],
                "split_gap_hours": None if s["split_gap_s"] is None else s["split_gap_s"] / 3600,
                "orbit_sources": [f"{r['kind']}: {r['original_name']}" for r in sources],
                "telemetry_files": len(files),
                "rows": sum(a.row["rows"] for a in plan.arcs),
                "duplicates": sum(f["duplicates"] for f in files),
                "conflicts": sum(f["conflicts"] for f in files),
                "rows_dropped": rejected,
                "products": None
                if merged is None
                else str(archive.path(json.loads(merged["paths_json"])[1])),
                "arcs": [],
            }
            for a in plan.arcs:
                r = a.results
                entry["arcs"].append(
                    {
                        "arc_id": a.arc_id,
                        "first_utc": Time(a.row["first_tai_ns"]).utc_iso(3),
                        "last_utc": Time(a.row["last_tai_ns"]).utc_iso(3),
                        "rows": a.row["rows"],
                        "measurements_used": r.get("measurements_used"),
                        "measurements_rejected": r.get("measurements_rejected"),
                        "telemetry_rows_rejected": r.get("telemetry_rows_rejected"),
                        "sigma_spin_phase_deg": (r.get("sigma_att_body_median_deg") or [None] * 3)[
                            2
                        ],
                        "whitened_rms": r.get("whitened_rms"),
                        "fault_handling": r.get("fault_handling"),
                        "body_phase_sigma_deg": r.get("body_phase_sigma_deg"),
                        "peak_rss_mb": r.get("peak_rss_mb"),
                        "state": a.state,
                        "reason": a.reason,
                        "products": str(archive.path(a.row["product_path"]))
                        if a.row["product_path"]
                        else None,
                    }
                )
            out["satellites"].append(entry)
        return out


def _number(value, digits: str) -> str:
    return "-" if value is None else format(value, digits)


def _fault_counts(handling: dict | None) -> str:
    if not handling:
        return "-"
    return " / ".join(
        str(handling.get(name, 0)) for name in ("failed_spans", "restarts", "reinitializations")
    )


def render(report: dict, console=None) -> None:
    """The status as tables (``rich``: aligned columns on a terminal, plain text elsewhere)."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    for s in report["satellites"]:
        dropped = ", ".join(f"{n} {r}" for r, n in s["rows_dropped"].items()) or "none"
        console.print(
            f"[bold]{s['name']}[/bold]: {len(s['arcs'])} arcs of {s['arc_hours']} h, "
            f"{s['rows']} rows from {s['telemetry_files']} files; {s['duplicates']} duplicate "
            f"and {s['conflicts']} conflicting rows dropped; rows dropped on reading: {dropped}",
            highlight=False,
        )
        if s["products"]:
            console.print(f"merged products: {s['products']}", highlight=False)
        table = Table(show_edge=False, pad_edge=False, box=None, header_style="bold")
        for column, justify in (
            ("arc", "left"),
            ("span (UTC)", "left"),
            ("rows", "right"),
            ("used", "right"),
            ("rejected", "right"),
            ("σ spin [deg]", "right"),
            ("rms sun", "right"),
            ("rms mag", "right"),
            ("rms hor", "right"),
            ("spans / restarts / reinit.", "right"),
            ("state", "left"),
        ):
            table.add_column(column, justify=justify)
        for a in s["arcs"]:
            rms = a["whitened_rms"] or {}
            rejected = None
            if a["measurements_rejected"] is not None:
                rejected = a["measurements_rejected"] + (a["telemetry_rows_rejected"] or 0)
            table.add_row(
                a["arc_id"],
                f"{a['first_utc'][:19]} .. {a['last_utc'][11:19]}",
                str(a["rows"]),
                _number(a["measurements_used"], "d"),
                _number(rejected, "d"),
                _number(a["sigma_spin_phase_deg"], ".4f"),
                _number(rms.get("sun"), ".2f"),
                _number(rms.get("mag"), ".2f"),
                _number(rms.get("horizon"), ".2f"),
                _fault_counts(a["fault_handling"]),
                a["state"] + (f": {a['reason']}" if a["reason"] else ""),
            )
        console.print(table)
