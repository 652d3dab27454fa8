"""``attrecon reconstitute``: telemetry, an orbit and the spacecraft file in; the attitude
history and everything needed to trust it out.

The pipeline: read the telemetry (bad rows dropped and counted), tabulate the environment
along the orbit over the data's span, build the measurement stream, find the deterministic
start, run the Rust square-root information filter forward over all the data, smooth, and
write the products of docs/products.md. Only the ground's knowledge is read: the spacecraft
file refuses truth tables, and nothing here opens a simulator's truth.
"""

from __future__ import annotations

import json
import shutil
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attrecon import __version__, _core
from attrecon.environment.table import EnvironmentTable
from attrecon.errors import AttreconError, AttreconWarning, TelemetryError
from attrecon.estimation.layout import (
    DX_THETA,
    STATE_NAMES,
    X_K_E,
    X_OMEGA,
    X_Q,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.estimation.start import Start, deterministic_start
from attrecon.estimation.stream import KIND_NAMES, MeasurementStream, build_stream
from attrecon.io import check_output_folder, staged_folder, write_csv, write_parquet
from attrecon.orbit import load_orbit, orbit_object
from attrecon.products.aem import write_aem
from attrecon.products.solution import (
    ORBIT_COPY,
    SPACECRAFT_COPY,
    attitude_columns,
    final_estimates,
    parameter_columns,
    parameter_rows,
)
from attrecon.progress import Progress
from attrecon.rotations import sensor_frame_from_line_of_sight
from attrecon.scenario import Knowledge, load_knowledge
from attrecon.telemetry import Telemetry, read_telemetry
from attrecon.times import Time

STATUS_REASONS = ("", "gate", "geometry", "edge", "before start")
#: What a solution folder holds (docs/products.md): a rerun into the folder removes those of
#: an earlier run that it does not write itself (a smoothed run's filter table, another orbit
#: file's copy).
SOLUTION_PRODUCTS = (
    "attitude.csv",
    "attitude.parquet",
    "attitude.aem",
    "attitude_filter.csv",
    "parameters.csv",
    "residuals.csv",
    "summary.json",
    f"{ORBIT_COPY}.*",
    SPACECRAFT_COPY,
)
COMPONENT_NAMES = {0: ("alpha", "beta"), 1: ("x", "y", "z"), 2: ("g",)}


def filter_config(knowledge: Knowledge) -> dict:
    """The estimator's configuration from the ground's knowledge."""
    g = knowledge.ground
    return {
        "inertia_body_kg_m2": knowledge.spacecraft.inertia_kg_m2,
        "q_sun_body_nominal": knowledge.sun_sensor.q_sensor_body,
        "q_mag_body_nominal": knowledge.magnetometer.q_sensor_body,
        "q_hor_body_nominal": sensor_frame_from_line_of_sight(
            knowledge.horizon_sensor.line_of_sight_body
        ),
        "sun_sigma_rad": np.radians(knowledge.sun_sensor.noise_deg),
        "mag_sigma_nT": knowledge.magnetometer.noise_nT,
        # The field model's error is estimated (three Gauss-Markov states), not added as
        # white noise: it is correlated over minutes.
        "field_error_sigma_nT": g.field_model_error_nT,
        "field_error_correlation_s": g.field_model_error_correlation_s,
        "horizon_timing_sigma_s": knowledge.horizon_sensor.timing_noise_s,
        "co2_height_km": knowledge.horizon_sensor.co2_height_km,
        "co2_height_sigma_km": g.co2_height_error_km,
        "disturbance_torque_random_walk_N_m_per_sqrt_s": (
            g.disturbance_torque_random_walk_N_m_per_sqrt_s
        ),
        "disturbance_torque_spin_axis_random_walk_N_m_per_sqrt_s": (
            g.disturbance_torque_spin_axis_random_walk_N_m_per_sqrt_s
        ),
        "omega_random_walk_rad_s_per_sqrt_s": g.rate_random_walk_rad_s_per_sqrt_s,
        "gate_probability": g.gate_probability,
        "process_noise_interval_s": g.process_noise_interval_s,
        "field_error_noise_interval_s": g.field_model_error_noise_interval_s,
    }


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


def inertia_elements(inertia_kg_m2) -> np.ndarray:
    """The six independent elements of an inertia tensor, in the core's order (xx yy zz xy xz
    yz)."""
    i = np.asarray(inertia_kg_m2, float)
    return np.array([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def prior(knowledge: Knowledge, start: Start) -> tuple[np.ndarray, np.ndarray]:
    """The reference state at the start (the prior mean) and its square-root information."""
    g = knowledge.ground
    identity = [1.0, 0.0, 0.0, 0.0]
    # Disturbance torque, magnetometer bias and field-model error start at zero.
    x0 = np.zeros(len(STATE_NAMES))
    x0[X_OMEGA] = start.omega_body_rad_s
    x0[X_Q] = start.q_body_gcrs
    x0[X_K_E] = g.eddy_factor_prior_N_m_s_T2
    for misalignment in (X_Q_MAG, X_Q_SUN, X_Q_HOR):
        x0[misalignment] = identity
    r0 = _core.a_priori_sqrt_info(
        {
            "omega_sigma_rad_s": g.rate_prior_rad_s,
            "attitude_sigma_rad": np.radians(g.attitude_prior_deg),
            "n_d_sigma_N_m": g.disturbance_torque_prior_N_m,
            "k_e_sigma_N_m_s_T2": g.eddy_factor_prior_sigma_N_m_s_T2,
            "mag_misalignment_sigma_rad": np.radians(g.mag_misalignment_prior_deg),
            "mag_bias_sigma_nT": g.mag_bias_prior_sigma_nT,
            "sun_misalignment_sigma_rad": np.radians(g.sun_misalignment_prior_deg),
            "hor_misalignment_sigma_rad": np.radians(g.hor_misalignment_prior_deg),
            "field_error_sigma_nT": max(g.field_model_error_nT, 1e-3),
            "inertia_sigma_kg_m2": g.inertia_prior_fraction
            * np.abs(inertia_elements(knowledge.spacecraft.inertia_kg_m2)),
            "co2_height_bias_sigma_km": g.co2_height_bias_prior_km,
            "co2_height_latitude_sigma_km": g.co2_height_latitude_prior_km,
        }
    )
    return x0, r0


@dataclass(frozen=True)
class Reconstitution:
    """What a run produced, in memory (the folder holds the same)."""

    epoch: Time
    start: Start
    table: EnvironmentTable
    filter_result: dict
    summary: dict


def _usable(telemetry: Telemetry, knowledge: Knowledge) -> dict[str, bool]:
    return {
        "sun": knowledge.sun_sensor.available and len(telemetry.sun_time) > 0,
        "mag": knowledge.magnetometer.available and len(telemetry.mag_time) > 0,
        "horizon": knowledge.horizon_sensor.available and len(telemetry.horizon_time) > 0,
    }


def run_filter(
    telemetry: Telemetry, orbit, knowledge: Knowledge, progress: Progress, keep_record: bool
) -> Reconstitution:
    usable = _usable(telemetry, knowledge)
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
    )
    start = deterministic_start(stream, knowledge)
    progress.stage(f"start: {start.method} at {(epoch + start.t_s).utc_iso(3)}")
    x0, r0 = prior(knowledge, start)
    step = knowledge.ground.output_step_s
    # Output epochs on whole multiples of the step from the arc's epoch.
    # (+ 0.0: a start at 0 would otherwise give the first epoch as -0.0.)
    output_t_s = np.arange(np.ceil(start.t_s / step - 1e-9) * step + 0.0, span_s + 1e-9, step)
    coil_t_s = telemetry.coil_time.seconds_since(epoch) if len(telemetry.coil_time) else None
    try:
        result = _core.estimator_run(
            *table.filter_grid(),
            filter_config(knowledge),
            stream.t_s,
            stream.kind,
            stream.value,
            stream.env,
            x0,
            r0,
            start.t_s,
            output_t_s,
            coil_t_s=coil_t_s,
            coil_dipole_body_A_m2=telemetry.coil_dipole_body_A_m2 if coil_t_s is not None else None,
            keep_record=keep_record,
        )
    except ValueError as exc:
        raise AttreconError(f"the filter cannot run on this input: {exc}") from exc
    progress.stage(
        f"filter: {int(result['epochs'])} epochs, {int(result['measurements_used'])} "
        f"measurements used, {int(result['measurements_rejected'])} rejected"
    )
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
        "measurements": _measurement_counts(stream, result),
        "settings": {
            "output_step_s": step,
            "parameter_step_s": knowledge.ground.parameter_step_s,
            "config": {k: np.asarray(v).tolist() for k, v in filter_config(knowledge).items()},
        },
    }
    # The measurement stream (about 25 MB a day) is not kept: only its counts are needed.
    return Reconstitution(epoch, start, table, result, summary)


def _measurement_counts(stream: MeasurementStream, result: dict) -> dict:
    counts = {}
    index = np.asarray(result["res_index"])
    status = np.asarray(result["res_status"])
    # A measurement's rows (its components) are consecutive and share its status.
    first_rows = np.concatenate(([True], index[1:] != index[:-1])) if len(index) else index
    kind_of = stream.kind[index[first_rows]]
    status_of = status[first_rows]
    for kind, name in KIND_NAMES.items():
        available = int(np.count_nonzero(stream.kind == kind))
        by_status = np.bincount(status_of[kind_of == kind], minlength=len(STATUS_REASONS))
        reasons = {STATUS_REASONS[s]: int(n) for s, n in enumerate(by_status) if s and n}
        counts[name] = {
            "available": available,
            "used": int(by_status[0]),
            "rejected": sum(n for reason, n in reasons.items() if reason != "before start"),
            "by_reason": reasons,
        }
    return counts


# Text columns are built as numpy bytes (``S``), which the writer hands to Arrow without
# making a Python string per row (a day has 370 000 residual rows).
_SENSOR_NAMES = np.array([KIND_NAMES[k] for k in sorted(KIND_NAMES)], dtype="S")
# Component names by (kind, component index).
_COMPONENTS = np.array(
    [[*COMPONENT_NAMES[k], *[""] * (3 - len(COMPONENT_NAMES[k]))] for k in sorted(COMPONENT_NAMES)],
    dtype="S",
)
_REASONS = np.array(STATUS_REASONS, dtype="S")


def residual_columns(epoch: Time, result: dict) -> dict[str, np.ndarray]:
    kind = np.asarray(result["res_kind"], dtype=np.int64)
    component = np.asarray(result["res_component"], dtype=np.int64)
    status = np.asarray(result["res_status"], dtype=np.int64)
    t_s = np.asarray(result["res_t_s"])
    # Angles are reported in degrees, the field in nT.
    scale = np.where(kind == 1, 1.0, np.degrees(1.0))
    # The rows come a few to a time (components, sensors of one epoch): each run of one time
    # is formatted once (a day: 88 839 stamps instead of 372 141).
    run_starts = np.flatnonzero(np.r_[True, t_s[1:] != t_s[:-1]]) if len(t_s) else np.zeros(0, int)
    run_lengths = np.diff(np.r_[run_starts, len(t_s)])
    return {
        "time_utc": np.repeat((epoch + t_s[run_starts]).utc_iso_bytes(6), run_lengths),
        "t_s": t_s,
        "sensor": _SENSOR_NAMES[kind],
        "component": _COMPONENTS[kind, component],
        "unit": np.where(kind == 1, b"nT", b"deg"),
        "prefit": np.asarray(result["res_prefit"]) * scale,
        "postfit": np.asarray(result["res_postfit"]) * scale,
        "sigma": np.asarray(result["res_sigma"]) * scale,
        "innovation_sigma": np.asarray(result["res_innovation_sigma"]) * scale,
        "whitened": np.asarray(result["res_prefit_whitened"]),
        "used": status == 0,
        "reason": _REASONS[status],
    }


def write_residuals(staging: Path, run: Reconstitution) -> None:
    """``residuals.csv``; the residual arrays then leave ``run.filter_result`` (they and
    their table hold about 70 MB a day while it is written)."""
    write_csv(staging / "residuals.csv", residual_columns(run.epoch, run.filter_result))
    for key in [key for key in run.filter_result if key.startswith("res_")]:
        del run.filter_result[key]


def write_filter_attitude(staging: Path, run: Reconstitution) -> None:
    """``attitude_filter.csv``, the forward filter's attitude beside the smoothed one; it is
    written while the smoother runs."""
    f = run.filter_result
    t_s = np.asarray(f["t_s"])
    write_csv(
        staging / "attitude_filter.csv",
        attitude_columns(
            (run.epoch + t_s).utc_iso_bytes(6), t_s, np.asarray(f["x"]), np.asarray(f["sigma"])
        ),
    )


def write_solution(
    staging: Path,
    run: Reconstitution,
    smoothed: dict | None,
    inputs: dict[str, Path],
    aem_version: int = 2,
) -> None:
    """Every product but the residuals into the staging folder (see :func:`reconstitute`).
    The orbit and spacecraft files are copied in, so that the folder alone serves
    ``attitude-at``.

    Each table is made just before it is written and dropped after, so that a day's run
    holds few at a time; the epochs' ISO strings are formatted once for all of them. The
    parameter table and the AEM are written on a second thread (the core's CSV writer and
    Arrow's release the GIL) while this one writes the attitude tables."""
    f = run.filter_result
    main = smoothed if smoothed is not None else f
    t_s = np.asarray(main["t_s"])
    x = np.asarray(main["x"])
    sigma = np.asarray(main["sigma"])
    times = run.epoch + t_s
    stamps = times.utc_iso_bytes(6)
    rows = parameter_rows(t_s, run.summary["settings"]["parameter_step_s"])

    def parameters_and_aem() -> None:
        columns = parameter_columns(stamps[rows], t_s[rows], x[rows], sigma[rows])
        write_csv(staging / "parameters.csv", columns)
        _write_aem(staging, run, times, x, sigma, stamps, smoothed is not None, aem_version)

    with ThreadPoolExecutor(max_workers=1) as pool:
        others = pool.submit(parameters_and_aem)
        attitude = attitude_columns(stamps, t_s, x, sigma)
        write_csv(staging / "attitude.csv", attitude)
        write_parquet(staging / "attitude.parquet", attitude)
        del attitude
        others.result()
    summary = dict(run.summary)
    summary["kind"] = "smoother" if smoothed is not None else "filter"
    summary["final"] = final_estimates(x[-1], sigma[-1])
    summary["filter_final"] = final_estimates(np.asarray(f["x"])[-1], np.asarray(f["sigma"])[-1])
    (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    orbit = Path(inputs["orbit"])
    shutil.copyfile(orbit, staging / f"{ORBIT_COPY}{orbit.suffix or '.tle'}")
    shutil.copyfile(inputs["spacecraft"], staging / SPACECRAFT_COPY)


def _write_aem(staging, run, times, x, sigma, stamps, smoothed: bool, aem_version: int) -> None:
    sigma_att_rad = sigma[:, DX_THETA]
    write_aem(
        staging / "attitude.aem",
        times,
        x[:, X_Q],
        x[:, X_OMEGA],
        object_name=run.summary.get("object_name") or run.summary["spacecraft"].upper(),
        object_id=run.summary.get("object_id") or "UNKNOWN",
        version=aem_version,
        stamps_utc=stamps,
        comments=(
            f"{'smoother' if smoothed else 'filter'} solution; median 1-sigma attitude "
            f"{np.median(np.degrees(sigma_att_rad).max(axis=1)):.3f} deg",
            "Attitude between epochs: propagate with attrecon attitude-at (the body spins",
            "about 7 deg/s; interpolation over long steps is inaccurate).",
        ),
    )


def reconstitute(
    telemetry_path: str | Path,
    orbit_path: str | Path,
    out_dir: str | Path,
    spacecraft_path: str | Path | None = None,
    smooth: bool = True,
    progress: Progress | None = None,
    aem_version: int = 2,
) -> Reconstitution:
    progress = progress or Progress(enabled=False)
    telemetry_path = Path(telemetry_path)
    if spacecraft_path is None:
        spacecraft_path = telemetry_path.parent / "spacecraft.toml"
        if not spacecraft_path.is_file():
            raise AttreconError(
                f"no spacecraft file given and none beside the telemetry ({spacecraft_path}); "
                f"pass --spacecraft FILE.toml"
            )
    knowledge = load_knowledge(spacecraft_path)
    check_output_folder(out_dir)
    telemetry = read_telemetry(telemetry_path)
    dropped = sum(telemetry.rejected.values())
    progress.stage(
        f"telemetry: {telemetry.counts()} rows" + (f", {dropped} dropped" if dropped else "")
    )
    orbit = load_orbit(orbit_path)
    run = run_filter(telemetry, orbit, knowledge, progress, keep_record=smooth)
    run.summary.update(orbit_object(orbit))
    # The products are staged beside the folder and moved in when all are complete. The
    # smoother runs on a second thread (the core releases the GIL) while the residuals and the
    # filter's attitude are written.
    with staged_folder(Path(out_dir), SOLUTION_PRODUCTS) as staging:
        smoothed = None
        if smooth:
            from attrecon.estimation.smoother import smooth_run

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
        )
    progress.stage(f"solution written to {out_dir}")
    return run
