"""A satellite's merged history: one folder per version under ``products/NAME/``, and the link
``products/NAME/current`` to the latest.

- ``attitude.aem``: one CCSDS AEM, a segment per arc (each arc's own smoothed segment, as its
  ``attitude.aem`` has it), in time order;
- ``arcs.csv``: the status table's figures per arc;
- ``calibration.csv``: the forward pass's calibration at the end of each arc (value and
  1-sigma of every constant);
- ``report.html`` with ``report_figures/``: the mission's page (the spin-phase sigma and the
  residual statistics over the mission, the calibration over time).

A version is written in the work folder and renamed into place whole, then named in the
catalog; the link follows. Arcs whose products are not made from their current telemetry
(pending or failed) are left out and listed.
"""

from __future__ import annotations

import base64
import datetime
import html
import json
import os
from pathlib import Path

import numpy as np

from attrecon.estimation.calibration import PARAMETER_NAMES, read_calibration
from attrecon.io import write_csv
from attrecon.times import Time

from .catalog import utc_now
from .layout import SOFTWARE, Archive
from .plan import SatellitePlan, arc_states
from .storage import durable_write, fsync_folder, key_of, place_folder

CURRENT = "current"


def _arcs_with_products(plan: SatellitePlan):
    return [
        a for a in plan.arcs if a.row["product_path"] and a.row["smooth_inputs_key"] == a.inputs_key
    ]


def update(archive: Archive, plan: SatellitePlan) -> list[str]:
    """Write the merged products when the arcs' products changed; returns what was written."""
    name = plan.satellite["name"]
    arc_states(plan)
    arcs = _arcs_with_products(plan)
    calibrated = [a for a in plan.arcs if a.forward_current and a.row["forward_calibration_path"]]
    key = key_of(
        "merged",
        SOFTWARE,
        *(a.row["product_path"] for a in arcs),
        *(a.row["forward_calibration_path"] for a in calibrated),
        *(f"{a.arc_id}:{a.state}" for a in plan.arcs),
    )
    stored = archive.catalog.one("SELECT * FROM merged WHERE satellite = ?", (name,))
    written = []
    if not arcs:
        return written
    if stored is None or stored["key"] != key:
        relative = f"products/{name}/{key[:16]}"
        work = archive.tmp(f"merged-{name}-{os.urandom(4).hex()}")
        _write_aem(archive, work / "attitude.aem", name, arcs)
        write_csv(work / "arcs.csv", _arc_columns(plan))
        write_csv(work / "calibration.csv", _calibration_columns(archive, calibrated))
        from .report import mission_report

        mission_report(archive, plan, calibrated, work)
        place_folder(work, archive.path(relative))
        link = f"products/{name}/{CURRENT}"
        _point_link(archive, name, relative)
        with archive.catalog.transaction() as db:
            db.execute(
                "INSERT INTO merged VALUES (?, ?, ?, ?) ON CONFLICT (satellite) DO UPDATE SET "
                "key = excluded.key, paths_json = excluded.paths_json, "
                "updated_utc = excluded.updated_utc",
                (name, key, json.dumps([relative, link]), utc_now()),
            )
        written.append(str(archive.path(link)))
    else:
        _point_link(archive, name, json.loads(stored["paths_json"])[0])
    return written


def _point_link(archive: Archive, name: str, relative: str) -> None:
    """``products/NAME/current`` -> a version, replaced by an atomic rename."""
    link = archive.path(f"products/{name}/{CURRENT}")
    target = Path(relative).name
    if link.is_symlink() and os.readlink(link) == target:
        return
    temporary = link.parent / f".{CURRENT}.{os.urandom(4).hex()}.part"
    os.symlink(target, temporary)
    os.replace(temporary, link)
    fsync_folder(link.parent)


def _write_aem(archive: Archive, target: Path, name: str, arcs) -> None:
    """The arcs' AEM segments under one header, copied as they are."""

    def write(temporary: Path) -> None:
        created = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%S")
        with open(temporary, "w") as out:
            out.write(
                "CCSDS_AEM_VERS = 2.0\n"
                f"COMMENT Produced by {SOFTWARE} archive: satellite {name}, {len(arcs)} arcs, "
                "a segment each (the smoothed attitude with the leave-one-out calibration)\n"
                f"CREATION_DATE = {created}\n"
                "ORIGINATOR = ATTRECON\n"
            )
            for arc in arcs:
                out.write("\n")
                with open(archive.path(arc.row["product_path"]) / "attitude.aem") as segment:
                    inside = False
                    for line in segment:
                        inside = inside or line.startswith("META_START")
                        if inside:
                            out.write(line)

    durable_write(target, write)


def _arc_columns(plan: SatellitePlan) -> dict[str, np.ndarray]:
    rows = []
    for a in plan.arcs:
        r = a.results
        sigma = r.get("sigma_att_body_median_deg") or [np.nan] * 3
        rms = r.get("whitened_rms") or {}
        rows.append(
            (
                a.arc_id,
                Time(a.row["first_tai_ns"]).utc_iso(3),
                Time(a.row["last_tai_ns"]).utc_iso(3),
                a.row["rows"],
                r.get("measurements_used", -1),
                r.get("measurements_rejected", -1),
                r.get("telemetry_rows_rejected", -1),
                sigma[2],
                *(
                    rms.get(s) if rms.get(s) is not None else np.nan
                    for s in ("sun", "mag", "horizon")
                ),
                a.state,
            )
        )
    names = (
        "arc_id",
        "first_utc",
        "last_utc",
        "rows",
        "measurements_used",
        "measurements_rejected",
        "telemetry_rows_rejected",
        "sigma_spin_phase_median_deg",
        "whitened_rms_sun",
        "whitened_rms_mag",
        "whitened_rms_horizon",
        "state",
    )
    columns = {}
    for i, column in enumerate(names):
        values = [row[i] for row in rows]
        kind = "S" if isinstance(values[0], str) else None
        columns[column] = np.array(values, dtype="S" if kind else float if i >= 7 else np.int64)
    return columns


def calibration_history(archive: Archive, calibrated) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The forward calibration at each arc's end: (end times, values, sigmas (arcs, 21))."""
    ends, values, sigmas = [], [], []
    for arc in calibrated:
        c = read_calibration(archive.path(arc.row["forward_calibration_path"]))
        summary = c.summary()
        ends.append(c.span_utc[1])
        values.append([summary[p]["value"] for p in PARAMETER_NAMES])
        sigmas.append([summary[p]["sigma"] for p in PARAMETER_NAMES])
    return (
        ends,
        np.array(values).reshape(-1, len(PARAMETER_NAMES)),
        np.array(sigmas).reshape(-1, len(PARAMETER_NAMES)),
    )


def _calibration_columns(archive: Archive, calibrated) -> dict[str, np.ndarray]:
    ends, values, sigmas = calibration_history(archive, calibrated)
    columns = {
        "arc_id": np.array([a.arc_id for a in calibrated], dtype="S"),
        "end_utc": np.array(ends, dtype="S"),
    }
    for i, p in enumerate(PARAMETER_NAMES):
        columns[p] = values[:, i]
        columns[f"sigma_{p}"] = sigmas[:, i]
    return columns


def image_tag(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}">'
