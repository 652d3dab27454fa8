"""``attrecon reconstitute``: telemetry, an orbit and the spacecraft file in; the attitude
history and everything needed to trust it out.

The pipeline composes the layers: read the inputs (the telemetry with bad rows dropped and
counted, the orbit, the ground's knowledge), run the estimation (environment, measurement
stream, start, filter; then the smoother) and write the products of docs/products.md. Only the
ground's knowledge is read: the spacecraft file refuses truth tables, and nothing here opens a
simulator's truth.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from attrecon import __version__
from attrecon.errors import AttreconError
from attrecon.estimation.calibration import (
    check_compatible,
    from_run,
    read_calibration,
    write_calibration,
)
from attrecon.estimation.gyro import GyroRun, run_gyro_filter
from attrecon.estimation.run import Reconstitution, run_filter, smooth_run
from attrecon.io import check_output_folder, staged_folder
from attrecon.orbit import load_orbit, orbit_object
from attrecon.products.frame_output import check_frame
from attrecon.products.gyro_writers import write_gyro_solution
from attrecon.products.writers import (
    SOLUTION_PRODUCTS,
    write_filter_attitude,
    write_residuals,
    write_solution,
)
from attrecon.progress import Progress
from attrecon.scenario import Knowledge, load_knowledge, sighting_fields_of_view_deg
from attrecon.telemetry import read_telemetry


def reconstitute(
    telemetry_path: str | Path,
    orbit_path: str | Path,
    out_dir: str | Path,
    spacecraft_path: str | Path | None = None,
    smooth: bool = True,
    progress: Progress | None = None,
    aem_version: int = 2,
    calibration_in: str | Path | None = None,
    calibration_out: str | Path | None = None,
    frame: str = "body",
) -> Reconstitution | GyroRun:
    """Reconstitute one arc into ``out_dir`` (docs/products.md). ``calibration_in``: a
    calibration file of an earlier arc (or a leave-one-out prior) that the constants start
    from; ``calibration_out``: where to write this arc's (docs/models/calibration-carry.md);
    ``frame``: the frame the attitude tables and the AEM are in (body, a sensor's, a sighting
    frame's)."""
    progress = progress or Progress(enabled=False)
    spacecraft_path = _spacecraft_path(telemetry_path, spacecraft_path)
    knowledge = load_knowledge(spacecraft_path)
    check_frame(knowledge, frame)
    check_output_folder(out_dir)
    if knowledge.propagation == "gyro":
        _check_gyro_options(smooth, frame, calibration_in, calibration_out)
        telemetry, orbit = _read_inputs(telemetry_path, orbit_path, knowledge, progress)
        gyro_run = run_gyro_filter(telemetry, orbit, knowledge, progress)
        with staged_folder(Path(out_dir), SOLUTION_PRODUCTS) as staging:
            write_gyro_solution(
                staging,
                gyro_run,
                f"attrecon {__version__}",
                {"orbit": Path(orbit_path), "spacecraft": Path(spacecraft_path)},
            )
        progress.stage(f"solution written to {out_dir}")
        return gyro_run
    run = _run_filter(telemetry_path, orbit_path, knowledge, smooth, progress, calibration_in)
    # The products are staged beside the folder and moved in when all are complete. The
    # smoother runs on a second thread (the core releases the GIL) while the residuals and the
    # filter's attitude are written.
    with staged_folder(Path(out_dir), SOLUTION_PRODUCTS) as staging:
        smoothed = None
        if smooth:
            with ThreadPoolExecutor(max_workers=1) as pool:
                smoothing = pool.submit(smooth_run, run)
                write_residuals(staging, run)
                write_filter_attitude(staging, run)
                smoothed = smoothing.result()
            progress.stage("smoothed")
        else:
            write_residuals(staging, run)
        write_solution(
            staging,
            run,
            smoothed,
            {"orbit": Path(orbit_path), "spacecraft": Path(spacecraft_path)},
            aem_version=aem_version,
            frame=frame,
        )
    progress.stage(f"solution written to {out_dir}")
    if calibration_out is not None:
        _write_calibration(
            run,
            knowledge,
            calibration_out,
            (telemetry_path, orbit_path, spacecraft_path),
            calibration_in,
        )
        progress.stage(f"calibration written to {calibration_out}")
    return run


def calibrate(
    telemetry_path: str | Path,
    orbit_path: str | Path,
    calibration_out: str | Path,
    spacecraft_path: str | Path | None = None,
    calibration_in: str | Path | None = None,
) -> Reconstitution:
    """The forward filter over one arc and its calibration file alone, no products: what a
    pass that carries the constants from arc to arc needs (``reconstitute`` with
    ``calibration_out`` writes the same file beside its products)."""
    spacecraft_path = _spacecraft_path(telemetry_path, spacecraft_path)
    knowledge = load_knowledge(spacecraft_path)
    if knowledge.propagation == "gyro":
        _check_gyro_options(True, "body", calibration_in, calibration_out)
    run = _run_filter(
        telemetry_path, orbit_path, knowledge, False, Progress(enabled=False), calibration_in
    )
    _write_calibration(
        run,
        knowledge,
        calibration_out,
        (telemetry_path, orbit_path, spacecraft_path),
        calibration_in,
    )
    return run


def _spacecraft_path(telemetry_path, spacecraft_path) -> Path:
    if spacecraft_path is not None:
        return Path(spacecraft_path)
    beside = Path(telemetry_path).parent / "spacecraft.toml"
    if not beside.is_file():
        raise AttreconError(
            f"no spacecraft file given and none beside the telemetry ({beside}); "
            f"pass --spacecraft FILE.toml"
        )
    return beside


def _run_filter(
    telemetry_path, orbit_path, knowledge: Knowledge, keep_record: bool, progress, calibration_in
) -> Reconstitution:
    """The inputs read and the forward filter run (with the record the smoother needs when
    ``keep_record``)."""
    calibration = None
    if calibration_in is not None:
        calibration = read_calibration(calibration_in)
        check_compatible(calibration, knowledge)
    telemetry, orbit = _read_inputs(telemetry_path, orbit_path, knowledge, progress)
    run = run_filter(telemetry, orbit, knowledge, progress, keep_record, calibration)
    run.summary.update(orbit_object(orbit))
    return run


def _read_inputs(telemetry_path, orbit_path, knowledge: Knowledge, progress):
    """The telemetry (bad rows dropped and counted) and the orbit."""
    telemetry = read_telemetry(
        telemetry_path,
        raw_field_range_nT=knowledge.magnetometer.raw_field_range_nT,
        mag_calibration=knowledge.magnetometer.calibration,
        sighting_fields_of_view_deg=sighting_fields_of_view_deg(knowledge),
    )
    dropped = sum(telemetry.rejected.values())
    progress.stage(
        f"telemetry: {telemetry.counts()} rows" + (f", {dropped} dropped" if dropped else "")
    )
    return telemetry, load_orbit(orbit_path)


def _check_gyro_options(smooth: bool, frame: str, calibration_in, calibration_out) -> None:
    """Refuse what the gyro estimator (ground.propagation = 'gyro') does not do."""
    if calibration_in is not None or calibration_out is not None:
        raise AttreconError(
            "the gyro estimator (ground.propagation = 'gyro') does not carry a calibration "
            "between arcs; run it without --calibration-in and --calibration-out"
        )
    if not smooth:
        raise AttreconError("the gyro estimator always smooths; run it without --no-smooth")
    if frame != "body":
        raise AttreconError(
            f"the gyro estimator writes its attitude in the body frame; run it without "
            f"--frame {frame}"
        )


def _write_calibration(run, knowledge, calibration_out, inputs, calibration_in) -> None:
    """The arc's calibration file: the constants' information at its end
    (docs/models/calibration-carry.md), with the files it came from."""
    telemetry_path, orbit_path, spacecraft_path = inputs
    f = run.filter_result
    carried = from_run(
        f.final_x,
        f.final_r,
        run.constants_prior,
        knowledge,
        tuple(run.summary["span_utc"]),
        {
            "software": run.summary["software"],
            "telemetry": str(telemetry_path),
            "orbit": str(orbit_path),
            "spacecraft_file": str(spacecraft_path),
            "calibration_in": None if calibration_in is None else str(calibration_in),
        },
    )
    carried = dataclasses.replace(
        carried, body_phase_sigma_deg=run.summary["body_phase"]["sigma_deg"]
    )
    write_calibration(calibration_out, carried)
