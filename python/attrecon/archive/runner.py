"""``archive run``: every arc's forward pass, then its smoothed products with the leave-one-out
prior, on Dask; only what changed is computed again.

Forward pass: per satellite, the arcs in time order, each starting from the calibration the
one before it ended with: a chain of tasks, sequential within a satellite and parallel
across satellites. The arcs at its head whose forward key is unchanged are not submitted at
all; a task whose arc and incoming calibration turn out unchanged returns the stored result.

Smoothed products: once a satellite's forward pass is complete, the leave-one-out prior of
each arc (:func:`attrecon.estimation.calibration.leave_one_out`) is compared with the one
its products were made with. An arc is smoothed again when its inputs changed, or when its
prior moved by more than ``loo_tolerance``: a mean shift of that many of the old prior's
sigmas, or a sigma changed by that fraction, in any parameter. A new pass changes every
other arc's prior a little (it adds to the information they are given); the tolerance
decides when that is worth a new run of the arc (docs/archive.md). These tasks run in
parallel, one arc each.

Every result is committed to the catalog by this process, one transaction each, as it
arrives: a run killed at any instant keeps what was committed, and the next run takes up
the rest.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time as wallclock
from dataclasses import dataclass, field

import numpy as np

from attrecon.errors import ArchiveError
from attrecon.estimation.calibration import (
    Calibration,
    Gaussian,
    leave_one_out,
    read_calibration,
    spacecraft_fingerprint,
    write_calibration,
)
from attrecon.times import Time

from . import merged
from .catalog import utc_now
from .layout import SOFTWARE, Archive
from .plan import ArcPlan, SatellitePlan, satellite_plan
from .progress import RunProgress
from .storage import durable_write, key_of, sha256_bytes
from .tasks import SPACECRAFT_PRIORS, forward_task, smooth_task

#: The default leave-one-out tolerance, in units of the prior's own sigma (and relative for
#: the sigmas): a product made with a prior within it differs from the exact one by less than
#: a tenth of what the prior allows.
DEFAULT_LOO_TOLERANCE = 0.1
#: Each local worker's memory bound: Dask stops a worker above it. One arc of a day takes
#: about 0.5 GB (docs/telemetry.md); an arc per task keeps the peak whatever the archive's
#: length.
WORKER_MEMORY_LIMIT = "1GiB"
CONNECT_TIMEOUT_S = 20


@dataclass
class RunReport:
    forward_computed: int = 0
    forward_reused: int = 0
    smoothed: int = 0
    smooth_kept: int = 0
    failed: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    compute: str = ""
    peak_rss_mb: float = 0.0
    products: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    #: Wall time from the run's start to its last forward result, and from its first smoothing
    #: task to its last result (the two passes overlap when there are several satellites).
    forward_s: float = 0.0
    smooth_s: float = 0.0
    #: The CPU time the tasks took (what the machine's load does not change much).
    forward_cpu_s: float = 0.0
    smooth_cpu_s: float = 0.0

    def lines(self) -> list[str]:
        out = [
            f"forward   {self.forward_computed} arcs computed, {self.forward_reused} unchanged",
            f"smoothed  {self.smoothed} arcs computed, {self.smooth_kept} unchanged",
        ]
        if self.compute:
            out.append(f"compute   {self.compute}")
        if self.peak_rss_mb:
            out.append(f"memory    peak {self.peak_rss_mb:.0f} MB in a worker")
        out += [f"failed    {line}" for line in self.failed]
        out += [f"warning   {line}" for line in self.warnings]
        out += [f"wrote     {path}" for path in self.products]
        return out


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _security(address: str):
    """Dask's security settings from its configuration (docs/archive.md): the user's CA,
    certificate and key for a ``tls://`` scheduler."""
    from distributed.security import Security

    security = Security()
    if address.startswith("tls://") and not (security.tls_ca_file and security.tls_client_cert):
        raise ArchiveError(
            f"the scheduler {address} speaks TLS, but Dask's configuration names no CA and "
            "client certificate (distributed.comm.tls.ca-file, .client.cert, .client.key; or "
            "DASK_DISTRIBUTED__COMM__TLS__CA_FILE and the like): docs/archive.md"
        )
    return security


def _worker_check(root: str) -> tuple[str, bool]:
    from attrecon import __version__

    return __version__, os.path.isfile(os.path.join(root, "catalog.sqlite"))


class Compute:
    """The Dask client, made when the first task is due: a local cluster on this machine's
    loopback address, or the given scheduler."""

    def __init__(self, archive: Archive, workers: int | None, scheduler: str | None):
        self.archive, self.workers, self.scheduler = archive, workers, scheduler
        self.client = None
        self.cluster = None
        self.description = ""

    def start(self):
        if self.client is not None:
            return self.client
        from distributed import Client, LocalCluster

        if self.scheduler:
            if not self.scheduler.startswith(("tcp://", "tls://")):
                raise ArchiveError(
                    f"--scheduler takes tcp://HOST:PORT or tls://HOST:PORT, got {self.scheduler}"
                )
            security = _security(self.scheduler)
            try:
                self.client = Client(self.scheduler, security=security, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:
                raise ArchiveError(f"cannot reach the scheduler {self.scheduler}: {exc}") from exc
            self._check_workers()
            count = len(self.client.scheduler_info()["workers"])
            self.description = f"scheduler {self.scheduler}, {count} workers"
        else:
            count = self.workers or _cores()
            # Loopback only: a scheduler port reachable from the network lets anyone who can
            # reach it run code as this user (docs/archive.md).
            self.cluster = LocalCluster(
                n_workers=count,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                # Without a dashboard the scheduler still serves its health and metrics pages:
                # on the loopback address too, on a free port.
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                memory_limit=WORKER_MEMORY_LIMIT,
                local_directory=str(self.archive.tmp("dask")),
                silence_logs=logging.ERROR,
            )
            self.client = Client(self.cluster)
            self.description = (
                f"local cluster of {count} workers on {self.cluster.scheduler_address}"
            )
        return self.client

    def _check_workers(self) -> None:
        from attrecon import __version__

        answers = self.client.run(_worker_check, str(self.archive.root))
        if not answers:
            raise ArchiveError(f"the scheduler {self.scheduler} has no worker")
        for worker, (version, visible) in answers.items():
            if version != __version__:
                raise ArchiveError(
                    f"the worker {worker} runs attrecon {version}; this is {__version__}: "
                    "the products would depend on which worker ran them"
                )
            if not visible:
                raise ArchiveError(
                    f"the worker {worker} does not see the archive at {self.archive.root}: "
                    "every worker needs the archive folder at the same path"
                )

    def close(self) -> None:
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


def _sigma(g: Gaussian) -> np.ndarray:
    """Each parameter's sigma, solved in the units of the information's own diagonal (the
    informations span 1e-8 .. 1e18)."""
    information = g.information
    scale = 1.0 / np.sqrt(np.diag(information))
    normalized = scale[:, None] * information * scale[None, :]
    return scale * np.sqrt(np.diag(np.linalg.inv(normalized)))


def prior_shift(old: Gaussian, new: Gaussian) -> float:
    """How far ``new`` lies from ``old``: the largest mean shift in ``old``'s sigmas and the
    largest relative change of a sigma."""
    if np.array_equal(old.mean, new.mean) and np.array_equal(
        old.sqrt_information, new.sqrt_information
    ):
        return 0.0
    with np.errstate(all="ignore"):
        so, sn = _sigma(old), _sigma(new)
        shift = max(
            float(np.max(np.abs(new.mean - old.mean) / so)), float(np.max(np.abs(sn / so - 1)))
        )
    return shift if np.isfinite(shift) else np.inf


def _parse_date(text: str | None, what: str) -> int | None:
    if text is None:
        return None
    value = text if "T" in text else f"{text}T00:00:00Z"
    try:
        return int(Time.from_utc(value).tai_ns)
    except Exception as exc:
        raise ArchiveError(f"{what} {text!r} is not a UTC date or time (ISO 8601)") from exc


class Runner:
    def __init__(self, archive: Archive, compute: Compute, loo_tolerance: float, progress):
        self.archive = archive
        self.catalog = archive.catalog
        self.compute = compute
        self.tolerance = loo_tolerance
        self.progress = progress
        self.report = RunReport()
        self.token = os.urandom(4).hex()
        self.tmp = archive.tmp(f"run-{self.token}")
        self.futures = None  # distributed.as_completed, once there is a task
        self.pending_smooth: dict = {}
        self.began = wallclock.perf_counter()
        self.smooth_began: float | None = None

    # ---- submission --------------------------------------------------------------------------

    def _submit(self, function, *args, key: str):
        client = self.compute.start()
        future = client.submit(function, *args, key=f"{key}-{self.token}", pure=False)
        if self.futures is None:
            from distributed import as_completed

            self.futures = as_completed([future])
        else:
            self.futures.add(future)
        return future

    def _spec(self, plan: SatellitePlan, arc: ArcPlan) -> dict:
        row = arc.row
        partition = self.catalog.one(
            "SELECT path FROM partitions WHERE satellite = ? AND day = ?",
            (row["satellite"], row["day"]),
        )
        return {
            "root": str(self.archive.root),
            "tmp": self.archive.relative(self.tmp),
            "satellite": row["satellite"],
            "arc_id": arc.arc_id,
            "partition_path": partition["path"],
            "first_tai_ns": row["first_tai_ns"],
            "last_tai_ns": row["last_tai_ns"],
            "rows_sha256": row["rows_sha256"],
            "input_path": (
                f"inputs/{row['satellite']}/{arc.arc_id}.{row['rows_sha256'][:16]}.parquet"
            ),
            "orbit_path": arc.orbit_path,
            "spacecraft_path": plan.satellite["spacecraft_path"],
            "inputs_key": arc.inputs_key,
            "stored": {
                k: row[k]
                for k in (
                    "forward_key",
                    "forward_calibration_path",
                    "forward_calibration_sha256",
                    "forward_error",
                )
            },
        }

    # ---- the run -------------------------------------------------------------------------------

    def run(self, plans: list[SatellitePlan], first_ns, last_ns) -> RunReport:
        self.in_range = {}
        self.waiting: dict[str, int] = {}
        self.plans = {p.satellite["name"]: p for p in plans}
        for plan in plans:
            name = plan.satellite["name"]
            chain = [
                a
                for a in plan.arcs
                if a.inputs_key is not None and (last_ns is None or a.row["first_tai_ns"] < last_ns)
            ]
            self.in_range[name] = {
                a.arc_id for a in chain if first_ns is None or a.row["last_tai_ns"] >= first_ns
            }
            self.progress.add_work(
                sum(a.days for a in chain if a.arc_id in self.in_range[name]),
                len(chain),
                len(self.in_range[name]),
            )
            self.waiting[name] = self._start_forward(plan, chain)
            if self.waiting[name] == 0:
                self._smooth(plan)
        if self.futures is not None:
            for future in self.futures:
                self._receive(future)
        for plan in plans:
            self._merge(plan)
        return self.report

    def _start_forward(self, plan: SatellitePlan, chain: list[ArcPlan]) -> int:
        """Resolve the unchanged head of the chain here; submit the rest. Returns how many
        tasks were submitted."""
        previous = {"carry_path": None, "carry_sha": SPACECRAFT_PRIORS}
        submitted = 0
        for arc in chain:
            if submitted == 0:
                row = arc.row
                key = key_of("forward", arc.inputs_key, previous["carry_sha"])
                if row["forward_key"] == key:
                    self.report.forward_reused += 1
                    self.progress.forward_done(arc.days, "unchanged")
                    if (
                        row["forward_error"] is not None
                        and arc.arc_id in self.in_range[plan.satellite["name"]]
                    ):
                        self.progress.no_smoothing(arc.days, 1)
                    if row["forward_error"] is None:
                        previous = {
                            "carry_path": row["forward_calibration_path"],
                            "carry_sha": row["forward_calibration_sha256"],
                        }
                    continue
            previous = self._submit(
                forward_task,
                self._spec(plan, arc),
                previous,
                key=f"forward-{plan.satellite['name']}-{arc.arc_id}",
            )
            submitted += 1
        return submitted

    def _receive(self, future) -> None:
        if future.status == "error":
            exc = future.exception()
            kind, satellite, arc_id = _parse_key(future.key, self.token)
            result = {
                "kind": kind,
                "satellite": satellite,
                "arc_id": arc_id,
                "error": f"its task failed ({type(exc).__name__}: {exc}); the worker may "
                f"have gone above its memory limit",
                "transient": True,
                "warnings": [],
                "peak_rss_mb": None,
            }
        else:
            result = future.result()
        future.release()
        if result.get("cpu_s"):
            if result["kind"] == "forward":
                self.report.forward_cpu_s += result["cpu_s"]
            else:
                self.report.smooth_cpu_s += result["cpu_s"]
        if result.get("peak_rss_mb"):
            self.report.peak_rss_mb = max(self.report.peak_rss_mb, result["peak_rss_mb"])
        for warning in result.get("warnings", []):
            text = f"{result['satellite']} {result['arc_id']}: {warning}"
            if text not in self.report.warnings:
                self.report.warnings.append(text)
        if result["kind"] == "forward":
            self._commit_forward(result)
            self.report.forward_s = wallclock.perf_counter() - self.began
            name = result["satellite"]
            self.waiting[name] -= 1
            if self.waiting[name] == 0:
                self._smooth(self._refreshed(name))
        else:
            self._commit_smooth(result)
            self.report.smooth_s = wallclock.perf_counter() - self.smooth_began

    def _refreshed(self, name: str) -> SatellitePlan:
        plan = satellite_plan(self.catalog, self.plans[name].satellite)
        self.plans[name] = plan
        return plan

    # ---- commits -------------------------------------------------------------------------------

    def _commit_forward(self, r: dict) -> None:
        arc = (r["satellite"], r["arc_id"])
        if r.get("skipped"):
            self.report.forward_reused += 1
        elif r["error"] is None:
            self.report.forward_computed += 1
        with self.catalog.transaction() as db:
            if r["error"] is None:
                db.execute(
                    "UPDATE arcs SET input_path = ?, forward_key = ?, forward_incoming_sha256 = ?,"
                    " forward_calibration_path = ?, forward_calibration_sha256 = ?, "
                    "forward_error = NULL, updated_utc = ? WHERE satellite = ? AND arc_id = ?",
                    (
                        r["input_path"],
                        r["forward_key"],
                        r["incoming_sha"],
                        r["calibration_path"],
                        r["calibration_sha"],
                        utc_now(),
                        *arc,
                    ),
                )
            elif r.get("transient"):
                db.execute(
                    "UPDATE arcs SET forward_key = NULL, forward_error = ?, updated_utc = ? "
                    "WHERE satellite = ? AND arc_id = ?",
                    (r["error"], utc_now(), *arc),
                )
            else:
                # The data cannot make this arc: its old products no longer stand for it.
                db.execute(
                    "UPDATE arcs SET forward_key = ?, forward_incoming_sha256 = ?, "
                    "forward_calibration_path = NULL, forward_calibration_sha256 = NULL, "
                    "forward_error = ?, product_path = NULL, prior_path = NULL, "
                    "results_json = NULL, updated_utc = ? WHERE satellite = ? AND arc_id = ?",
                    (r["forward_key"], r["incoming_sha"], r["error"], utc_now(), *arc),
                )
        if r["error"] is not None:
            self.report.failed.append(f"{r['satellite']} {r['arc_id']} (forward): {r['error']}")
        days = next(a.days for a in self.plans[r["satellite"]].arcs if a.arc_id == r["arc_id"])
        if r["error"] is not None:
            self.progress.forward_done(days, "failed")
            if r["arc_id"] in self.in_range[r["satellite"]]:
                self.progress.no_smoothing(days, 1)
        else:
            self.progress.forward_done(days, "unchanged" if r.get("skipped") else "computed")

    def _smooth(self, plan: SatellitePlan) -> None:
        """The leave-one-out priors of a satellite whose forward pass is complete, and the
        smoothing tasks of the arcs that need one."""
        name = plan.satellite["name"]
        chain = [a for a in plan.arcs if a.inputs_key is not None]
        if any(a.arc_id in self.in_range[name] and not a.forward_current for a in chain):
            # An arc's forward task failed for want of a worker, not for its data: the
            # calibration after it is not known, and priors made without it would be redone.
            self.report.failed.append(
                f"{name}: the forward pass is incomplete; smoothing waits for the next run"
            )
            return
        good = [a for a in chain if a.forward_current and a.row["forward_error"] is None]
        if not good:
            return
        knowledge = self.archive.knowledge(plan.satellite)
        calibrations = [
            read_calibration(self.archive.path(a.row["forward_calibration_path"])) for a in good
        ]
        priors = leave_one_out(calibrations, knowledge)
        for arc, calibration, prior in zip(good, calibrations, priors, strict=True):
            if arc.arc_id not in self.in_range[name]:
                continue
            row = arc.row
            if row["product_path"] and row["smooth_inputs_key"] == arc.inputs_key:
                old = read_calibration(self.archive.path(row["prior_path"])).posterior
                if prior_shift(old, prior) <= self.tolerance:
                    with self.catalog.transaction() as db:
                        db.execute(
                            "UPDATE arcs SET smooth_basis = ? WHERE satellite = ? AND arc_id = ?",
                            (plan.prefix_basis, name, arc.arc_id),
                        )
                    self.report.smooth_kept += 1
                    self.progress.smooth_done(arc.days, "unchanged")
                    continue
            prior_path, prior_sha = self._write_prior(
                name, arc, calibration, prior, knowledge, len(good)
            )
            smooth_key = key_of("smooth", arc.inputs_key, prior_sha)
            if row["smooth_error_key"] == smooth_key:
                self.progress.smooth_done(arc.days, "failed before")
                continue
            spec = self._spec(plan, arc)
            spec.update(prior_path=prior_path, smooth_key=smooth_key, basis=plan.prefix_basis)
            spec["inputs_key"] = arc.inputs_key
            if self.smooth_began is None:
                self.smooth_began = wallclock.perf_counter()
            self._submit(smooth_task, spec, key=f"smooth-{name}-{arc.arc_id}")
            self.pending_smooth[(name, arc.arc_id)] = spec

    def _write_prior(self, name, arc, calibration, prior, knowledge, count):
        loo = Calibration(
            knowledge.name,
            spacecraft_fingerprint(knowledge),
            (calibration.span_utc[0], calibration.span_utc[0]),
            prior,
            prior,
            {
                "software": SOFTWARE,
                "leave_one_out": f"satellite {name}: the first prior and the other {count - 1} "
                "arcs of the forward pass",
            },
        )
        scratch = self.tmp / f"{name}-{arc.arc_id}-prior.json"
        write_calibration(scratch, loo)
        data = scratch.read_bytes()
        scratch.unlink()
        sha = sha256_bytes(data)
        relative = f"calibration/{name}/loo-{arc.arc_id}.{sha[:16]}.json"
        target = self.archive.path(relative)
        if not target.is_file():
            durable_write(target, lambda temporary: temporary.write_bytes(data))
        return relative, sha

    def _commit_smooth(self, r: dict) -> None:
        spec = self.pending_smooth.pop((r["satellite"], r["arc_id"]))
        arc = (r["satellite"], r["arc_id"])
        with self.catalog.transaction() as db:
            if r["error"] is None:
                db.execute(
                    "UPDATE arcs SET input_path = ?, smooth_inputs_key = ?, smooth_basis = ?, "
                    "prior_path = ?, product_path = ?, smooth_error = NULL, "
                    "smooth_error_key = NULL, results_json = ?, updated_utc = ? "
                    "WHERE satellite = ? AND arc_id = ?",
                    (
                        spec["input_path"],
                        spec["inputs_key"],
                        spec["basis"],
                        spec["prior_path"],
                        r["product_path"],
                        json.dumps(
                            {
                                **r["results"],
                                "peak_rss_mb": r["peak_rss_mb"],
                                "elapsed_s": r["elapsed_s"],
                                "cpu_s": r["cpu_s"],
                                "warnings": r["warnings"],
                            }
                        ),
                        utc_now(),
                        *arc,
                    ),
                )
            elif r.get("transient"):
                db.execute(
                    "UPDATE arcs SET smooth_error = ?, smooth_error_key = NULL, updated_utc = ? "
                    "WHERE satellite = ? AND arc_id = ?",
                    (r["error"], utc_now(), *arc),
                )
            else:
                db.execute(
                    "UPDATE arcs SET smooth_inputs_key = ?, smooth_error = ?, "
                    "smooth_error_key = ?, product_path = NULL, prior_path = NULL, "
                    "results_json = NULL, updated_utc = ? WHERE satellite = ? AND arc_id = ?",
                    (spec["inputs_key"], r["error"], spec["smooth_key"], utc_now(), *arc),
                )
        if r["error"] is None:
            self.report.smoothed += 1
        else:
            self.report.failed.append(f"{r['satellite']} {r['arc_id']}: {r['error']}")
        self.progress.smooth_done(self._days(spec), "computed" if r["error"] is None else "failed")

    @staticmethod
    def _days(spec: dict) -> float:
        return (spec["last_tai_ns"] - spec["first_tai_ns"]) / 86400e9

    def _merge(self, plan: SatellitePlan) -> None:
        plan = self._refreshed(plan.satellite["name"])
        written = merged.update(self.archive, plan)
        self.report.products += written


def _parse_key(key: str, token: str) -> tuple[str, str, str]:
    kind, rest = key.split("-", 1)
    rest = rest[: -(len(token) + 1)]
    satellite, arc_id = rest.rsplit("-", 1)
    return kind, satellite, arc_id


def run(
    root,
    workers: int | None = None,
    scheduler: str | None = None,
    first: str | None = None,
    last: str | None = None,
    satellite: str | None = None,
    loo_tolerance: float = DEFAULT_LOO_TOLERANCE,
    progress: RunProgress | None = None,
) -> RunReport:
    if workers is not None and scheduler is not None:
        raise ArchiveError("give --workers or --scheduler, not both")
    if workers is not None and workers < 1:
        raise ArchiveError(f"--workers must be at least 1, got {workers}")
    if not (np.isfinite(loo_tolerance) and loo_tolerance >= 0):
        raise ArchiveError(f"--loo-tolerance must be 0 or more, got {loo_tolerance}")
    first_ns, last_ns = _parse_date(first, "--from"), _parse_date(last, "--to")
    if first_ns is not None and last_ns is not None and last_ns <= first_ns:
        raise ArchiveError(f"--to {last} must be after --from {first}")
    progress = progress or RunProgress(enabled=False)
    began = wallclock.perf_counter()
    with Archive(root, changing=True) as archive:
        satellites = (
            [archive.catalog.satellite(satellite)] if satellite else archive.catalog.satellites()
        )
        if not satellites:
            raise ArchiveError(f"the archive {archive.root} has no satellite yet")
        plans = [satellite_plan(archive.catalog, s) for s in satellites]
        compute = Compute(archive, workers, scheduler)
        if scheduler is not None:
            # A scheduler that cannot be reached or used is refused before anything changes.
            compute.start()
        runner = Runner(archive, compute, loo_tolerance, progress)
        with archive.catalog.transaction() as db:
            run_id = db.execute(
                "INSERT INTO runs (started_utc, compute) VALUES (?, ?)",
                (utc_now(), scheduler or f"local, {workers or _cores()} workers"),
            ).lastrowid
        try:
            with progress:
                report = runner.run(plans, first_ns, last_ns)
        finally:
            compute.close()
        report.compute = compute.description or "nothing to compute"
        with archive.catalog.transaction() as db:
            db.execute(
                "UPDATE runs SET finished_utc = ?, forward_computed = ?, smoothed = ?, failed = ?"
                " WHERE id = ?",
                (
                    utc_now(),
                    report.forward_computed,
                    report.smoothed,
                    len(report.failed),
                    run_id,
                ),
            )
        archive.collect_garbage()
    report.elapsed_s = wallclock.perf_counter() - began
    return report
