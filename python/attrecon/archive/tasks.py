"""What a Dask worker does for one arc: the forward pass (the filter, its calibration carried
to the next arc) or the smoothed products with the leave-one-out prior, each a call of
``attrecon.pipeline.reconstitute``.

A task reads only files the catalog names (content-named, never changed) and writes only new
files under new names (an arc's telemetry file, its calibration, its product folder); it
returns a small dict. The command's own process commits the results to the catalog, so a
task that outlives its command (a worker of a cluster whose client was killed) cannot change
the archive: what it leaves is not named by the catalog and is removed by the next command.
Errors of the data (an arc too short, no usable sensor) are results; anything else is
reported as transient and tried again by the next run.
"""

from __future__ import annotations

import os
import resource
import shutil
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow.csv as pa_csv
import pyarrow.parquet as pa_parquet

from attrecon.errors import ArchiveError, AttreconError

from .rows import read_rows, telemetry_table
from .storage import (
    durable_write,
    fsync_file,
    fsync_folder,
    key_of,
    make_folder,
    place_folder,
    sha256_file,
)

#: What the forward pass starts the first arc from: the spacecraft file's priors.
SPACECRAFT_PRIORS = "spacecraft priors"


def _peak_rss_mb() -> float:
    """The worker process's own peak resident memory [MB]. On Linux ``ru_maxrss`` keeps the
    peak of the process that started it (a local worker is started from the command's own
    process, which may hold much more), so the peak of this process's memory since it began,
    ``VmHWM``, is read instead where there is one."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def write_arc_input(root: Path, spec: dict) -> Path:
    """The arc's rows as a telemetry file (docs/telemetry.md), named by their hash."""
    target = root / spec["input_path"]
    if target.is_file():
        return target
    rows = read_rows(root / spec["partition_path"])
    inside = (rows.tai_ns >= spec["first_tai_ns"]) & (rows.tai_ns <= spec["last_tai_ns"])
    rows = rows.take(inside)
    if rows.sha256() != spec["rows_sha256"]:
        raise ArchiveError(
            f"the archive's telemetry file {root / spec['partition_path']} does not hold the rows "
            f"the catalog describes for arc {spec['arc_id']}: it is damaged; restore the archive "
            "folder from a backup"
        )
    table = telemetry_table(rows)
    durable_write(target, lambda temporary: pa_parquet.write_table(table, temporary))
    return target


def _work_folder(root: Path, spec: dict, what: str) -> Path:
    # Inside the run's folder, which the command made: a task of an earlier, killed command
    # whose folder the next command removed fails here instead of writing.
    folder = (
        root / spec["tmp"] / f"{spec['satellite']}-{spec['arc_id']}-{what}-{os.urandom(4).hex()}"
    )
    folder.mkdir()
    return folder


def _run(function, spec: dict) -> dict:
    began = time.perf_counter()
    # The worker runs one task at a time: its process's CPU time over the task is the task's
    # (the core's second threads included).
    cpu_began = time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = function(spec)
        except AttreconError as exc:
            result = {"error": str(exc), "transient": False}
        except Exception as exc:  # a bug or the machine, not the data: tried again next run
            result = {"error": f"internal error: {type(exc).__name__}: {exc}", "transient": True}
    result.setdefault("error", None)
    result.setdefault("transient", False)
    result["warnings"] = sorted({str(w.message) for w in caught})
    result["elapsed_s"] = time.perf_counter() - began
    result["cpu_s"] = time.process_time() - cpu_began
    result["peak_rss_mb"] = _peak_rss_mb()
    result["worker_pid"] = os.getpid()
    return result


def forward_task(spec: dict, previous: dict) -> dict:
    """The forward pass over one arc, from the calibration ``previous`` carries."""
    incoming_path, incoming_sha = previous["carry_path"], previous["carry_sha"]
    key = key_of("forward", spec["inputs_key"], incoming_sha)
    stored = spec["stored"]
    base = {
        "kind": "forward",
        "satellite": spec["satellite"],
        "arc_id": spec["arc_id"],
        "forward_key": key,
        "incoming_sha": incoming_sha,
        "input_path": spec["input_path"],
    }
    root = Path(spec["root"])
    if stored["forward_key"] == key and (
        stored["forward_error"] is not None
        or (
            stored["forward_calibration_path"]
            and (root / stored["forward_calibration_path"]).is_file()
        )
    ):
        # The same inputs and the same incoming calibration: the stored result stands.
        result = {
            **base,
            "skipped": True,
            "calibration_path": stored["forward_calibration_path"],
            "calibration_sha": stored["forward_calibration_sha256"],
            "error": stored["forward_error"],
            "warnings": [],
            "elapsed_s": 0.0,
            "peak_rss_mb": None,
        }
    else:

        def compute(spec):
            from attrecon.pipeline import calibrate

            telemetry = write_arc_input(root, spec)
            work = _work_folder(root, spec, "forward")
            try:
                calibration = work / "calibration.json"
                calibrate(
                    telemetry,
                    root / spec["orbit_path"],
                    calibration,
                    spacecraft_path=root / spec["spacecraft_path"],
                    calibration_in=None if incoming_path is None else root / incoming_path,
                )
                sha = sha256_file(calibration)
                relative = (
                    f"calibration/{spec['satellite']}/forward-{spec['arc_id']}.{sha[:16]}.json"
                )
                target = root / relative
                make_folder(target.parent)
                fsync_file(calibration)
                os.replace(calibration, target)
                fsync_folder(target.parent)
            finally:
                shutil.rmtree(work, ignore_errors=True)
            return {"calibration_path": relative, "calibration_sha": sha}

        result = {**base, "skipped": False, **_run(compute, spec)}
    ok = result["error"] is None
    # A failed arc carries nothing: the next one starts from what this one started from.
    result["carry_path"] = result["calibration_path"] if ok else incoming_path
    result["carry_sha"] = result["calibration_sha"] if ok else incoming_sha
    result.setdefault("calibration_path", None)
    result.setdefault("calibration_sha", None)
    return result


def smooth_task(spec: dict) -> dict:
    """The arc's smoothed products with its leave-one-out prior, and the figures the status
    table shows."""
    root = Path(spec["root"])

    def compute(spec):
        from attrecon.pipeline import reconstitute

        telemetry = write_arc_input(root, spec)
        work = _work_folder(root, spec, "smooth")
        try:
            products = work / "products"
            reconstitute(
                telemetry,
                root / spec["orbit_path"],
                products,
                spacecraft_path=root / spec["spacecraft_path"],
                smooth=True,
                calibration_in=root / spec["prior_path"],
            )
            figures = arc_figures(products)
            relative = (
                f"arcs/{spec['satellite']}/{spec['arc_id']}.{spec['smooth_key'][:16]}."
                f"{os.urandom(4).hex()}"
            )
            place_folder(products, root / relative)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        return {"product_path": relative, "results": figures}

    result = _run(compute, spec)
    result.update(kind="smooth", satellite=spec["satellite"], arc_id=spec["arc_id"])
    result.setdefault("product_path", None)
    result.setdefault("results", None)
    return result


def arc_figures(folder: Path) -> dict:
    """What ``archive status`` shows of an arc's products: the measurements used and rejected,
    the telemetry rows the reader dropped, the median 1-sigma about each body axis (z: the
    spin axis of these spinners, so its sigma is the spin phase's) and, per sensor, the rms of
    the whitened residuals of the measurements used."""
    import json

    summary = json.loads((folder / "summary.json").read_text())
    attitude = pa_parquet.read_table(
        folder / "attitude.parquet", columns=[f"sigma_att_{a}_body_deg" for a in "xyz"]
    )
    residuals = pa_csv.read_csv(
        folder / "residuals.csv",
        convert_options=pa_csv.ConvertOptions(include_columns=["sensor", "whitened", "used"]),
    )
    sensor = residuals.column("sensor").to_numpy(zero_copy_only=False).astype(str)
    whitened = residuals.column("whitened").to_numpy(zero_copy_only=False).astype(float)
    used = residuals.column("used").to_numpy(zero_copy_only=False).astype(bool)
    rms = {}
    for name in ("sun", "mag", "horizon"):
        chosen = (sensor == name) & used & np.isfinite(whitened)
        rms[name] = float(np.sqrt(np.mean(whitened[chosen] ** 2))) if chosen.any() else None
    measurements = summary["measurements"]
    return {
        "span_utc": summary["span_utc"],
        "measurements_used": int(sum(m["used"] for m in measurements.values())),
        "measurements_rejected": int(sum(m["rejected"] for m in measurements.values())),
        "telemetry_rows_rejected": int(sum(summary["telemetry_rows_rejected"].values())),
        "sigma_att_body_median_deg": [
            float(np.median(attitude.column(f"sigma_att_{a}_body_deg").to_numpy())) for a in "xyz"
        ],
        "whitened_rms": rms,
        "fault_handling": {
            name: len(events) for name, events in summary.get("fault_handling", {}).items()
        },
        "body_phase_sigma_deg": summary.get("body_phase", {}).get("sigma_deg"),
    }
