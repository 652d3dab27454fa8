"""The estimation run: the telemetry's span checked, the environment tabulated along the
orbit, the measurement stream built, the deterministic start found and the Rust filter run
forward over all the data; the smoother over its record. Nothing here writes a file."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from attrecon import __version__, _core
from attrecon.environment.table import EnvironmentTable
from attrecon.errors import AttreconError, AttreconWarning, ConfigError, TelemetryError
from attrecon.estimation.calibration import Calibration, Gaussian, constants_prior, prior_from
from attrecon.estimation.config import aligning_frame, body_from_frame, filter_config, prior
from attrecon.estimation.layout import ERROR_NAMES, KIND_NAMES, REJECTION_REASONS
from attrecon.estimation.phase import phase_budget
from attrecon.estimation.segments import SegmentedRun, run_segments
from attrecon.estimation.start import Start, deterministic_start
from attrecon.estimation.stream import MeasurementStream, build_stream
from attrecon.progress import Progress
from attrecon.scenario import Knowledge
from attrecon.telemetry import Telemetry
from attrecon.times import Time

#: The longest arc one run takes [s]: its memory grows with the span (about 0.5 GB a day
#: smoothed), and a longer archive is reprocessed arc by arc.
MAX_ARC_S = 7 * 86400.0
#: An element set this far from the arc gives positions off by tens of kilometres [days]:
#: warned of. Beyond a year it is refused: SGP4 does not extrapolate that far meaningfully.
ELEMENT_SET_WARN_DAYS = 14.0
ELEMENT_SET_REFUSE_DAYS = 365.0


def _check_element_set_age(orbit, first: Time, last: Time) -> None:
    """Warn of (or refuse) element sets whose nearest epoch lies far outside the arc."""
    sets = getattr(orbit, "element_sets", None)
    if not sets:
        return
    epochs_ns = np.array([int(s.epoch.tai_ns) for s in sets])
    lo, hi = int(first.tai_ns), int(last.tai_ns)
    distance_days = float(np.min(np.maximum(np.maximum(lo - epochs_ns, epochs_ns - hi), 0))) / (
        86400e9
    )
    if distance_days > ELEMENT_SET_REFUSE_DAYS:
        raise AttreconError(
            f"the nearest element set's epoch is {distance_days:.0f} days from the telemetry's "
            f"span ({first.utc_iso(0)} .. {last.utc_iso(0)}); give element sets from within "
            f"{ELEMENT_SET_WARN_DAYS:g} days of it"
        )
    if distance_days > ELEMENT_SET_WARN_DAYS:
        warnings.warn(
            f"the nearest element set's epoch is {distance_days:.0f} days from the telemetry's "
            "span: SGP4 positions that far from the epoch are off by tens of kilometres",
            AttreconWarning,
            stacklevel=2,
        )


@dataclass
class Reconstitution:
    """What a run produced, in memory (the folder holds the same). The writers take the
    residuals out once they are written (not frozen for that)."""

    epoch: Time
    start: Start
    table: EnvironmentTable
    #: The core's run, or the segments' joined when the filter restarted or reinitialized.
    filter_result: _core.FilterRun | SegmentedRun
    #: The residual columns until the product writer takes them (about 40 MB a day).
    residuals: object
    summary: dict
    #: The constants' prior the run started from (parameter space), for the calibration out.
    constants_prior: Gaussian


def _usable(telemetry: Telemetry, knowledge: Knowledge) -> dict[str, bool]:
    usable = {
        "sun": knowledge.sun_sensor.available and len(telemetry.sun_time) > 0,
        "mag": knowledge.magnetometer.available and len(telemetry.mag_time) > 0,
        "horizon": knowledge.horizon_sensor.available and len(telemetry.horizon_time) > 0,
    }
    if knowledge.sighting_frames:
        usable["sighting"] = len(telemetry.sighting_time) > 0
    return usable


def check_sighting_frames(knowledge: Knowledge) -> None:
    """Sighting frames the estimator supports: any number whose mountings are exact
    (``alignment_prior_deg = 0``), or one frame alone with an uncertain mounting (the body
    frame is then tied to it: docs/models/estimator.md, "Sightings"). Others are refused,
    rather than used as if their mountings were exact."""
    frames = list(knowledge.sighting_frames.values())
    uncertain = [f for f in frames if f.alignment_prior_deg > 0.0]
    if uncertain and len(frames) > 1:
        frame = uncertain[0]
        raise ConfigError(
            f"sighting_frames.{frame.name}.alignment_prior_deg = "
            f"{frame.alignment_prior_deg:g} beside {len(frames) - 1} other sighting frame(s): "
            f"the estimator supports sighting frames whose mountings are exact "
            f"(alignment_prior_deg = 0), or a single sighting frame with an uncertain mounting; "
            f"estimating several frames' alignments is not supported"
        )


def run_filter(
    telemetry: Telemetry,
    orbit,
    knowledge: Knowledge,
    progress: Progress,
    keep_record: bool,
    calibration: Calibration | None = None,
) -> Reconstitution:
    """The filter over the telemetry; with ``calibration``, the constants start from it (aged
    to this arc's start) instead of the spacecraft file's priors."""
    usable = _usable(telemetry, knowledge)
    if usable.get("sighting"):
        check_sighting_frames(knowledge)
    if not any(usable.values()):
        disabled = [
            name
            for name, sensor in (
                ("sun_sensor", knowledge.sun_sensor),
                ("magnetometer", knowledge.magnetometer),
                ("horizon_sensor", knowledge.horizon_sensor),
            )
            if not sensor.available
        ]
        raise TelemetryError(
            "no sensor is usable: "
            + (f"the spacecraft file disables {', '.join(disabled)} and " if disabled else "")
            + f"the telemetry has {telemetry.counts()} rows"
        )
    first, last = telemetry.span()
    epoch = first
    span_s = last - first
    if span_s < 10.0:
        raise TelemetryError(f"the telemetry spans only {span_s:.1f} s; at least 10 s are needed")
    if span_s > MAX_ARC_S:
        raise TelemetryError(
            f"the telemetry spans {span_s / 86400:.1f} days ({first.utc_iso(0)} .. "
            f"{last.utc_iso(0)}), more than {MAX_ARC_S / 86400:g}; reconstitute the archive in "
            "arcs of at most that (a day each is the usual)"
        )
    _check_element_set_age(orbit, first, last)
    table = EnvironmentTable.build(orbit, epoch, last)
    progress.stage(f"environment table built ({span_s:.0f} s)")
    stream = build_stream(
        telemetry,
        table,
        use_sun=usable["sun"],
        use_mag=usable["mag"],
        use_horizon=usable["horizon"],
        sighting_frames=knowledge.sighting_frames if usable.get("sighting") else None,
    )
    start = deterministic_start(stream, knowledge)
    progress.stage(f"start: {start.method} at {(epoch + start.t_s).utc_iso(3)}")
    x0, r0 = prior(knowledge, start)
    if calibration is None:
        constants = constants_prior(x0, r0)
    else:
        x0, r0, constants = prior_from(calibration, x0, r0, knowledge, epoch + start.t_s)
        progress.stage(f"calibration carried from {calibration.span_utc[1]}")
    step = knowledge.ground.output_step_s
    # Output epochs on whole multiples of the step from the arc's epoch.
    # (+ 0.0: a start at 0 would otherwise give the first epoch as -0.0.)
    output_t_s = np.arange(np.ceil(start.t_s / step - 1e-9) * step + 0.0, span_s + 1e-9, step)
    coil_t_s = telemetry.coil_time.seconds_since(epoch) if len(telemetry.coil_time) else None

    def run_core(rows: slice, x0, r0, t0_s: float, outputs, config: dict) -> _core.FilterRun:
        try:
            return _core.estimator_run(
                *table.filter_grid(),
                config,
                stream.t_s[rows],
                stream.kind[rows],
                stream.value[rows],
                stream.env[rows],
                x0,
                r0,
                t0_s,
                outputs,
                coil_t_s=coil_t_s,
                coil_dipole_body_A_m2=(
                    telemetry.coil_dipole_body_A_m2 if coil_t_s is not None else None
                ),
                keep_record=keep_record,
            )
        except _core.CoreError as exc:
            raise AttreconError(f"the filter cannot run on this input: {exc}") from exc

    result, residuals, handling, start = run_segments(
        run_core,
        stream,
        knowledge,
        start,
        x0,
        r0,
        constants,
        output_t_s,
        epoch,
        filter_config(knowledge),
        calibration,
    )
    counts = result.counts
    progress.stage(
        f"filter: {counts['epochs']} epochs, {counts['measurements_used']} "
        f"measurements used, {counts['measurements_rejected']} rejected"
    )
    for event, entries in (
        ("restart", handling.restarts),
        ("reinitialization", handling.reinitializations),
    ):
        for entry in entries:
            progress.stage(f"{event}: {entry['start']['method']} at {entry['time_utc']}")
    summary = {
        "software": f"attrecon {__version__}",
        "spacecraft": knowledge.name,
        "epoch_utc": epoch.utc_iso(9),
        "span_utc": [first.utc_iso(6), last.utc_iso(6)],
        "kind": "filter",
        "start": {
            "method": start.method,
            "rate_method": start.rate_method,
            "time_utc": (epoch + start.t_s).utc_iso(6),
            "t_s": start.t_s,
            "q_body_gcrs": start.q_body_gcrs.tolist(),
            "omega_body_rad_s": np.asarray(start.omega_body_rad_s).tolist(),
        },
        "sensors_used": usable,
        "coils": {
            "t_s": (coil_t_s if coil_t_s is not None else np.zeros(0)).tolist(),
            "dipole_body_A_m2": telemetry.coil_dipole_body_A_m2.tolist(),
        },
        "telemetry_rows_rejected": dict(telemetry.rejected),
        "telemetry_rows_reordered": telemetry.reordered_rows,
        "measurements": _measurement_counts(stream, residuals),
        "fault_handling": handling.summary(),
        "settings": {
            "output_step_s": step,
            "parameter_step_s": knowledge.ground.parameter_step_s,
            "config": {k: np.asarray(v).tolist() for k, v in filter_config(knowledge).items()},
        },
    }
    # The budget of the last segment: its prior is the one its final information grew from.
    if isinstance(result, SegmentedRun):
        final_prior = (result.final_prior_x, result.final_prior_r)
    else:
        final_prior = (x0, r0)
    summary["body_phase"] = phase_budget(result.final_x, result.final_r, *final_prior)
    if aligning_frame(knowledge) is not None:
        summary["body_from_sighting_frame"] = body_from_frame(
            knowledge,
            np.asarray(final_prior[1]),
            np.asarray(result.final_x),
            np.asarray(result.final_r),
        )
    # The measurement stream (about 25 MB a day) is not kept: only its counts are needed.
    if calibration is not None:
        summary["calibration_in"] = {
            "spacecraft": calibration.spacecraft,
            "span_utc": list(calibration.span_utc),
            "provenance": calibration.provenance,
        }
    return Reconstitution(epoch, start, table, result, residuals, summary, constants)


def _measurement_counts(stream: MeasurementStream, residuals) -> dict:
    counts = {}
    index = residuals.index
    status = residuals.status
    # A measurement's rows (its components) are consecutive and share its status.
    first_rows = np.concatenate(([True], index[1:] != index[:-1])) if len(index) else index
    kind_of = stream.kind[index[first_rows]]
    status_of = status[first_rows]
    for kind, name in enumerate(KIND_NAMES):
        available = int(np.count_nonzero(stream.kind == kind))
        if name == "sighting" and not available:
            continue
        by_status = np.bincount(status_of[kind_of == kind], minlength=len(REJECTION_REASONS))
        reasons = {REJECTION_REASONS[s]: int(n) for s, n in enumerate(by_status) if s and n}
        counts[name] = {
            "available": available,
            "used": int(by_status[0]),
            "rejected": sum(n for reason, n in reasons.items() if reason != "before start"),
            "by_reason": reasons,
        }
    return counts


def smooth_run(run: Reconstitution) -> _core.SmoothedFilterRun:
    """The smoothed solution at the filter's output epochs (Bierman's square-root information
    smoother in the core, over the record the filter run holds; the record is consumed). The
    consistency ratios' RMS per state goes into the run's summary."""
    try:
        # Only the ratios' RMS per state is reported, so the per-epoch ratios are not kept.
        smoothed = run.filter_result.smooth(consistency=False)
    except _core.CoreError as exc:
        raise AttreconError(f"the smoother cannot run on this filter record: {exc}") from exc
    run.summary["smoother_consistency_rms"] = {
        name: (None if not np.isfinite(value) else float(value))
        for name, value in zip(ERROR_NAMES, smoothed.consistency_rms, strict=True)
    }
    return smoothed
