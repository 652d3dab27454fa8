"""The forward filter over an arc in segments, each a run of the core's filter from a
deterministic fix (docs/models/estimator.md, "Fault handling"):

- **restart**: a run the core reports lost (every reporting sensor in a failed span for
  ``lost_filter_s``) ends where it was lost; the next segment starts from a new fix found in
  the data from there on, with the spacecraft file's priors (or the carried calibration), as
  the arc's first did;
- **reinitialization**: a gap without measurements longer than ``reinitialization_gap_s``
  ends a segment at the first fix after the gap; the next starts its attitude and rate from
  that fix and its constants (alignments, magnetometer bias, eddy factor, inertia error, CO2
  profile) from what the segment before knew of them at its end.

Each segment keeps its outputs and residuals up to the next segment's fix, so the outputs run
on without a gap or an overlap and every measurement has one record; but a segment lost from
its own first fix (the data that made it were bad) was never right and keeps nothing: its
measurements go to the next segment as before that one's start, and the outputs have a gap
there (at the arc's start, the arc's outputs begin at the restart's fix). Each segment is smoothed
on its own (the smoother's record does not cross a restart). One segment, the usual case, is
the core's run itself, untouched.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from attrecon import _core
from attrecon.errors import AttreconError, TelemetryError
from attrecon.estimation.calibration import Calibration, Gaussian, from_run, prior_from
from attrecon.estimation.config import prior
from attrecon.estimation.layout import KIND_NAMES, REJECTION_REASONS
from attrecon.estimation.start import Start, deterministic_start
from attrecon.estimation.stream import MeasurementStream
from attrecon.scenario import Knowledge
from attrecon.times import Time

#: At most this many restarts in one arc: data that lose every new fix again would otherwise
#: restart the filter every ``lost_filter_s``; after the last the filter runs on without the
#: test.
MAX_RESTARTS = 20
#: The residual columns of a run (``_core.Residuals``).
RESIDUAL_COLUMNS = (
    "index",
    "kind",
    "component",
    "status",
    "t_s",
    "sigma",
    "prefit",
    "postfit",
    "prefit_whitened",
    "innovation_sigma",
    "chi_square",
    "horizon_rate_rad_s",
)


@dataclass
class Piece:
    """One segment's run and what of it the products keep: outputs and residual rows before
    ``end_s``; ``first_row`` is its first measurement's place in the arc's stream."""

    run: _core.FilterRun
    start: Start
    first_row: int
    end_s: float
    residuals: object = None
    outputs: slice = field(default_factory=lambda: slice(None))
    #: The reference state and square-root information the segment's filter started from.
    prior_x: np.ndarray | None = None
    prior_r: np.ndarray | None = None


@dataclass(frozen=True)
class MergedResiduals:
    """The residual columns of several segments, in stream order (``_core.Residuals``'s
    attributes)."""

    index: np.ndarray
    kind: np.ndarray
    component: np.ndarray
    status: np.ndarray
    t_s: np.ndarray
    sigma: np.ndarray
    prefit: np.ndarray
    postfit: np.ndarray
    prefit_whitened: np.ndarray
    innovation_sigma: np.ndarray
    chi_square: np.ndarray
    horizon_rate_rad_s: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class SmoothedSegments:
    """The smoothed solution of every segment, joined (``_core.SmoothedFilterRun``'s
    attributes)."""

    t_s: np.ndarray
    x: np.ndarray
    sigma: np.ndarray
    consistency_rms: np.ndarray


class SegmentedRun:
    """The forward filter of several segments, with the attributes the products read of one
    ``_core.FilterRun``: outputs joined, the counts summed, the final state the last
    segment's."""

    def __init__(self, pieces: list[Piece]):
        self.pieces = pieces
        self.t_s = np.concatenate([p.run.t_s[p.outputs] for p in pieces])
        self.x = np.concatenate([p.run.x[p.outputs] for p in pieces])
        self.sigma = np.concatenate([p.run.sigma[p.outputs] for p in pieces])
        last = pieces[-1].run
        self.final_t_s = last.final_t_s
        self.final_x = last.final_x
        self.final_r = last.final_r
        self.final_prior_x = pieces[-1].prior_x
        self.final_prior_r = pieces[-1].prior_r
        counts: dict[str, int] = {}
        for p in pieces:
            for name, value in p.run.counts.items():
                counts[name] = counts.get(name, 0) + value
        self.counts = counts
        self._residuals_taken = False

    @property
    def has_record(self) -> bool:
        return all(p.run.has_record for p in self.pieces)

    def take_residuals(self) -> MergedResiduals:
        """Every segment's residual rows before its end, measurement indices in the arc's
        stream; handed over once."""
        if self._residuals_taken:
            raise AttreconError("the residuals of this run were already taken")
        self._residuals_taken = True
        parts = {name: [] for name in RESIDUAL_COLUMNS}
        for p in self.pieces:
            r = p.residuals
            keep = np.asarray(r.t_s) < p.end_s
            for name in RESIDUAL_COLUMNS:
                values = np.asarray(getattr(r, name))[keep]
                parts[name].append(values + p.first_row if name == "index" else values)
            p.residuals = None
        return MergedResiduals(**{name: np.concatenate(v) for name, v in parts.items()})

    def smooth(self, consistency: bool = False) -> SmoothedSegments:
        """Each segment smoothed over its own record, the outputs joined as the filter's;
        the consistency ratios' RMS per state over all outputs (a segment's RMS weighted by
        its outputs)."""
        t, x, sigma, weighted, weights = [], [], [], 0.0, 0.0
        for p in self.pieces:
            smoothed = p.run.smooth(consistency=consistency)
            t.append(smoothed.t_s[p.outputs])
            x.append(smoothed.x[p.outputs])
            sigma.append(smoothed.sigma[p.outputs])
            n = len(t[-1])
            rms = np.asarray(smoothed.consistency_rms)
            finite = np.isfinite(rms)
            weighted = weighted + np.where(finite, n * rms**2, 0.0)
            weights = weights + np.where(finite, n, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            rms = np.where(weights > 0, np.sqrt(weighted / np.maximum(weights, 1)), np.nan)
        return SmoothedSegments(np.concatenate(t), np.concatenate(x), np.concatenate(sigma), rms)


@dataclass
class FaultHandling:
    """What the segments did, for the summary."""

    restarts: list = field(default_factory=list)
    reinitializations: list = field(default_factory=list)
    failed_spans: list = field(default_factory=list)

    def summary(self) -> dict:
        return {
            "failed_spans": self.failed_spans,
            "restarts": self.restarts,
            "reinitializations": self.reinitializations,
        }


def _utc(epoch: Time, t_s: float) -> str:
    return (epoch + float(t_s)).utc_iso(6)


def _long_gaps(t_s: np.ndarray, gap_s: float) -> list[tuple[float, float]]:
    """(last time before, first time after) of every gap between measurements longer than
    ``gap_s``."""
    if len(t_s) < 2:
        return []
    jumps = np.flatnonzero(np.diff(t_s) > gap_s)
    return [(float(t_s[k]), float(t_s[k + 1])) for k in jumps]


def _fix_from(stream: MeasurementStream, knowledge: Knowledge, t_s: float) -> Start | None:
    """The first deterministic fix of the data from ``t_s`` on, or None."""
    first = int(np.searchsorted(stream.t_s, t_s, side="left"))
    try:
        return deterministic_start(stream.part(slice(first, None)), knowledge)
    except TelemetryError:
        return None


def _spans(run: _core.FilterRun, epoch: Time, end_s: float) -> list[dict]:
    """The run's failed spans that began before ``end_s``, as the summary lists them."""
    spans = run.failed_spans
    out = []
    for kind, start_s, stop_s, reason, count, recovered in zip(
        spans["kind"],
        spans["start_s"],
        spans["end_s"],
        spans["reason"],
        spans["measurements"],
        spans["recovered"],
        strict=True,
    ):
        if start_s >= end_s:
            continue
        stop_s = min(stop_s, end_s)
        out.append(
            {
                "sensor": KIND_NAMES[kind],
                "start_utc": _utc(epoch, start_s),
                "end_utc": _utc(epoch, stop_s),
                "start_s": float(start_s),
                "end_s": float(stop_s),
                "reason": f"residuals rejected ({REJECTION_REASONS[reason]})",
                "measurements_excluded": int(count),
                "recovered": bool(recovered),
            }
        )
    return out


def _start_entry(start: Start, epoch: Time) -> dict:
    return {
        "method": start.method,
        "rate_method": start.rate_method,
        "time_utc": _utc(epoch, start.t_s),
        "t_s": start.t_s,
        "q_body_gcrs": np.asarray(start.q_body_gcrs).tolist(),
        "omega_body_rad_s": np.asarray(start.omega_body_rad_s).tolist(),
    }


def run_segments(
    run_core,
    stream: MeasurementStream,
    knowledge: Knowledge,
    start: Start,
    x0: np.ndarray,
    r0: np.ndarray,
    constants: Gaussian,
    output_t_s: np.ndarray,
    epoch: Time,
    config: dict,
    calibration: Calibration | None = None,
) -> tuple[_core.FilterRun | SegmentedRun, object, FaultHandling]:
    """The filter over the whole stream in as many segments as restarts and long gaps make.
    ``run_core(rows, x0, r0, t0_s, output_t_s, config)`` runs the core's filter over the
    stream's ``rows`` (a slice). Returns the run (the core's own when there is one segment),
    its residual columns (taken from it) and what the fault handling did."""
    handling = FaultHandling()
    gaps = _long_gaps(stream.t_s, knowledge.ground.knobs["reinitialization_gap_s"])
    pieces: list[Piece] = []
    first_row = 0
    while True:
        t0_s = start.t_s
        # The first long gap after this segment's start ends it at the first fix after it.
        boundary = None
        for before_s, after_s in gaps:
            if before_s >= t0_s:
                fix = _fix_from(stream, knowledge, after_s)
                if fix is not None:
                    boundary = (before_s, after_s, fix)
                    break
        end_s = boundary[2].t_s if boundary is not None else np.inf
        end_row = int(np.searchsorted(stream.t_s, end_s, side="left"))
        rows = slice(first_row, end_row)
        outputs = output_t_s[(output_t_s >= t0_s) & (output_t_s < end_s)]
        run_config = config
        if len(handling.restarts) >= MAX_RESTARTS:
            run_config = {**config, "lost_filter_s": 0.0}
        run = run_core(rows, x0, r0, t0_s, outputs, run_config)
        residuals = run.take_residuals()
        lost = run.lost
        restart = None
        if lost is not None:
            # The new fix from where the filter was lost, or from the detection when the
            # segment was lost from its own start (the data there gave it a bad fix).
            since_s = lost["since_s"] if lost["since_s"] > t0_s else lost["detected_s"]
            restart = _fix_from(stream, knowledge, since_s)
            if restart is not None and restart.t_s >= end_s:
                restart = None
            untested = {**config, "lost_filter_s": 0.0}
            if restart is not None and _lost_from_own_fix(
                run, t0_s, knowledge.ground.start_fix_separation_s
            ):
                # Nothing of this segment was ever right: it keeps no outputs, and its
                # measurements go to the next segment as before that one's start.
                handling.restarts.append(_restart_entry(epoch, restart, lost, start))
                start = restart
                x0, r0 = _prior_at(knowledge, restart, calibration, epoch)
                continue
            if restart is None:
                # No fix before the segment's end: it runs on without the test.
                run = run_core(rows, x0, r0, t0_s, outputs, untested)
                residuals = run.take_residuals()
            elif restart.t_s > lost["detected_s"]:
                # The lost run stopped before the new fix: it runs again up to the fix,
                # without the test, so that the outputs reach the fix.
                end_s = restart.t_s
                end_row = int(np.searchsorted(stream.t_s, end_s, side="left"))
                rows = slice(first_row, end_row)
                outputs = output_t_s[(output_t_s >= t0_s) & (output_t_s < end_s)]
                run = run_core(rows, x0, r0, t0_s, outputs, untested)
                residuals = run.take_residuals()
        if restart is not None:
            end_s = restart.t_s
        piece = Piece(run, start, first_row, end_s, residuals, prior_x=x0, prior_r=r0)
        piece.outputs = slice(0, int(np.searchsorted(np.asarray(run.t_s), end_s, side="left")))
        pieces.append(piece)
        handling.failed_spans += _spans(run, epoch, end_s)
        if restart is not None:
            handling.restarts.append(_restart_entry(epoch, restart, lost, None))
            start = restart
            x0, r0 = _prior_at(knowledge, restart, calibration, epoch)
        elif boundary is not None:
            before_s, after_s, fix = boundary
            carried = from_run(
                np.asarray(run.final_x),
                np.asarray(run.final_r),
                constants,
                knowledge,
                (_utc(epoch, t0_s), _utc(epoch, run.final_t_s)),
                {},
            )
            x0, r0 = prior(knowledge, fix)
            x0, r0, _ = prior_from(carried, x0, r0, knowledge, epoch + fix.t_s)
            handling.reinitializations.append(
                {
                    "time_utc": _utc(epoch, fix.t_s),
                    "t_s": fix.t_s,
                    "gap_utc": [_utc(epoch, before_s), _utc(epoch, after_s)],
                    "gap_s": after_s - before_s,
                    "start": _start_entry(fix, epoch),
                }
            )
            start = fix
        else:
            break
        first_row = int(np.searchsorted(stream.t_s, start.t_s, side="left"))
    if len(pieces) == 1:
        return pieces[0].run, pieces[0].residuals, handling, pieces[0].start
    joined = SegmentedRun(pieces)
    return joined, joined.take_residuals(), handling, pieces[0].start


def _lost_from_own_fix(run: _core.FilterRun, t0_s: float, fix_window_s: float) -> bool:
    """Whether a lost run never held the truth: one of the failed spans that made the loss
    opened within ``fix_window_s`` of the run's first fix (the readings right after a wrong fix
    disagree with it at once; a sensor consistent with the wrong attitude, such as a sun
    sensor when the error is a turn about the Sun line, may still pass until the loss). A run
    that tracked before it was lost opens its spans later."""
    spans = run.failed_spans
    lost = run.lost
    return any(
        start_s <= t0_s + fix_window_s and end_s >= lost["since_s"]
        for start_s, end_s in zip(spans["start_s"], spans["end_s"], strict=True)
    )


def _prior_at(knowledge: Knowledge, fix: Start, calibration: Calibration | None, epoch: Time):
    """A restart's prior: the spacecraft file's, or the carried calibration's, as the arc's
    first start had."""
    x0, r0 = prior(knowledge, fix)
    if calibration is not None:
        x0, r0, _ = prior_from(calibration, x0, r0, knowledge, epoch + fix.t_s)
    return x0, r0


def _restart_entry(epoch: Time, fix: Start, lost: dict, lost_start: Start | None) -> dict:
    """A restart as the summary lists it. A segment lost from its own first fix
    (``lost_start``, the fix it was dropped with) keeps no outputs: ``outputs_dropped_utc``
    is the span left without a solution."""
    entry = {
        "time_utc": _utc(epoch, fix.t_s),
        "t_s": fix.t_s,
        "lost_since_utc": _utc(epoch, lost["since_s"]),
        "detected_utc": _utc(epoch, lost["detected_s"]),
        "reason": "every reporting sensor's residuals failed together",
        "lost_from_start": lost_start is not None,
        "start": _start_entry(fix, epoch),
    }
    if lost_start is not None:
        entry["outputs_dropped_utc"] = [_utc(epoch, lost_start.t_s), _utc(epoch, fix.t_s)]
        entry["lost_start"] = _start_entry(lost_start, epoch)
    return entry
