"""``attrecon simulate``: fly a scenario and write what a ground station would receive.

The pipeline: the scenario's synthetic element set gives the truth orbit; the environment
table tabulates it; the truth field is IGRF plus the model error; the Rust core integrates the
truth attitude with every truth torque; the truth sensor models turn the trajectory into
telemetry. Outputs (all in one folder, each file written whole or not at all):

- ``telemetry.csv`` (or ``.parquet``): the measurements, in the format of docs/telemetry.md;
- ``orbit.tle``: the element set the ground gets (the truth's, unless the scenario adds an
  along-track error);
- ``truth.csv``: time, ``q_body_gcrs``, ``omega_body_rad_s``, every torque term, the orbit,
  the Sun direction, the lit fraction and the truth field in body axes, at 1 Hz;
- ``truth_parameters.json``: inertia, misalignments, bias, eddy factor, CO2 height model;
- ``truth_faults.csv``: every row the scenario's faults touched (:mod:`attrecon.simulation.faults`);
- ``spacecraft.toml``: the ground's knowledge only (no truth value);
- ``scenario.toml``: the resolved scenario;
- with ``packets=True``, the telemetry also as CCSDS space packets of the shipped XTCE example,
  with their clock correlation table (:mod:`attrecon.simulation.packets`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attrecon import _core, toml_writer
from attrecon.environment.earth import OMEGA_EARTH_RAD_S, WGS84_A_KM
from attrecon.environment.table import EnvironmentSample, EnvironmentTable, _derivative
from attrecon.errors import ConfigError
from attrecon.io import check_output_folder, staged_folder, write_csv
from attrecon.orbit.tle import TleOrbit
from attrecon.progress import Progress
from attrecon.rotations import compose, conjugate
from attrecon.scenario import Scenario, read_scenario_toml
from attrecon.simulation.faults import Trajectory, check_faults, inject_faults
from attrecon.simulation.packets import PACKET_PRODUCTS, write_packets
from attrecon.simulation.sensors import find_crossings, random_misalignment
from attrecon.simulation.sightings import SightingFrameTruth, load_catalog, truth_sightings
from attrecon.simulation.truth import Truth, draw_truth, random_streams
from attrecon.telemetry import Telemetry
from attrecon.times import Time

#: Output rate of the truth record [Hz].
TRUTH_RATE_HZ = 1.0
#: Sampling of the horizon crossing function for bracketing crossings [s]: the line of sight
#: turns 0.7 deg in 0.1 s at the default spin; only a grazing pass shorter than this can be
#: missed, as a real sensor would miss it too.
HORIZON_SEARCH_STEP_S = 0.1
#: Integration is done in pieces of this length, for progress reports on long runs [s].
PIECE_S = 3600.0
#: What a simulation folder holds: a rerun into the folder removes those of an earlier run that
#: it does not write itself (telemetry in the other format).
SIMULATION_PRODUCTS = (
    "telemetry.csv",
    "telemetry.parquet",
    "orbit.tle",
    "truth.csv",
    "truth_parameters.json",
    "truth_faults.csv",
    "spacecraft.toml",
    "scenario.toml",
    *PACKET_PRODUCTS,
)
TORQUE_NAMES = tuple(_core.schema()["torque_names"])


@dataclass(frozen=True)
class SimulationResult:
    out_dir: Path
    duration_s: float
    eclipse_fraction: float
    earth_swept_fraction: float
    longest_sweep_gap_s: float
    crossings: int
    counts: dict

    def summary_lines(self) -> list[str]:
        return [
            f"simulated {self.duration_s:.0f} s -> {self.out_dir}",
            f"eclipse   {self.eclipse_fraction:.1%} of the time (no sun sensor data there)",
            f"horizon   Earth in the sensor's sweep {self.earth_swept_fraction:.1%} of the "
            f"time; longest gap {self.longest_sweep_gap_s / 60:.1f} min; "
            f"{self.crossings} crossings",
            "telemetry " + ", ".join(f"{n} {kind}" for kind, n in self.counts.items()) + " rows",
        ]


def _truth_environment_grid(table: EnvironmentTable, truth: Truth) -> dict:
    """The grid columns the truth dynamics read; the field is the truth field."""
    grid = table.at_grid()
    t_s = table.t_s
    b = table.b_gcrs_nT + truth.field_error.value_nT(t_s)
    b_rate = table.b_rate_gcrs_nT_s + truth.field_error.rate_nT_s(t_s)
    pole = table.gcrs_to_itrs[:, 2, :]
    v_air = table.v_gcrs_km_s - OMEGA_EARTH_RAD_S * np.cross(pole, table.r_gcrs_km)
    return {
        "grid_t0_s": table.t0_s,
        "grid_step_s": table.step_s,
        "r_gcrs_km": table.r_gcrs_km,
        "v_gcrs_km_s": table.v_gcrs_km_s,
        "a_gcrs_km_s2": table.a_gcrs_km_s2,
        "v_air_gcrs_km_s": v_air,
        "v_air_rate_gcrs_km_s2": _derivative(v_air, table.step_s),
        "b_gcrs_nT": b,
        "b_rate_gcrs_nT_s": b_rate,
        "density_kg_m3": grid.density_kg_m3,
        "density_rate_kg_m3_s": _derivative(grid.density_kg_m3, table.step_s),
        "illuminated_fraction": grid.illuminated_fraction,
    }


def _truth_params(scenario: Scenario, truth: Truth) -> dict:
    t = scenario.truth
    torques = [
        name
        for name, on in (
            ("gravity_gradient", t.gravity_gradient),
            ("eddy_current", t.eddy_factor_N_m_s_T2 > 0),
            ("residual_dipole", np.any(t.residual_dipole_body_A_m2 != 0)),
            ("aerodynamic", t.drag_area_m2 > 0 and t.drag_coefficient > 0),
            ("solar_pressure", t.srp_windmill_torque_N_m != 0),
            ("coil", bool(scenario.coils)),
        )
        if on
    ]
    return {
        "inertia_body_kg_m2": truth.inertia_kg_m2,
        "eddy_coefficient_N_m_s_T2": t.eddy_factor_N_m_s_T2,
        "residual_dipole_body_A_m2": t.residual_dipole_body_A_m2,
        "drag_coefficient": t.drag_coefficient,
        "area_m2": t.drag_area_m2,
        "centre_of_pressure_body_m": t.centre_of_pressure_body_m,
        "windmill_torque_N_m": t.srp_windmill_torque_N_m,
        "torques": torques,
    }


def coil_schedule(scenario: Scenario, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Switch times and the dipole from each: a segment's dipole, then zero at its end."""
    switches: dict[float, np.ndarray] = {}
    for segment in sorted(scenario.coils, key=lambda s: s.start_s):
        if segment.start_s >= duration_s:
            continue
        switches[segment.start_s] = segment.dipole_body_A_m2
        if segment.stop_s < duration_s:
            switches.setdefault(segment.stop_s, np.zeros(3))
    times = np.array(sorted(switches), dtype=float)
    return times, np.array([switches[t] for t in times]).reshape(-1, 3)


def _hermite_quaternion(t_s, q, q_rate, t_query):
    """Cubic Hermite through the sampled quaternions and their rates, renormalized. The
    samples carry w >= 0, so q and -q (the same attitude) may follow each other: the far end
    of each interval is flipped to the near one's hemisphere first."""
    k = np.clip(np.searchsorted(t_s, t_query, side="right") - 1, 0, len(t_s) - 2)
    step = (t_s[k + 1] - t_s[k])[:, None]
    s = ((t_query - t_s[k])[:, None]) / step
    s2, s3 = s * s, s * s * s
    same_side = np.where(np.sum(q[k] * q[k + 1], axis=1) < 0.0, -1.0, 1.0)[:, None]
    out = (
        (2 * s3 - 3 * s2 + 1) * q[k]
        + (s3 - 2 * s2 + s) * step * q_rate[k]
        + (-2 * s3 + 3 * s2) * same_side * q[k + 1]
        + (s3 - s2) * step * same_side * q_rate[k + 1]
    )
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def quaternion_rate(q: np.ndarray, omega_body: np.ndarray) -> np.ndarray:
    """dq/dt of q_body_gcrs at body rate ω: ``[0, ω/2] ⊗ q``, since over dt the attitude
    matrix becomes ``(I - [ω dt ×]) A(q) = A([1, ω dt/2]) A(q)``."""
    half_rate = np.column_stack([np.zeros(len(omega_body)), 0.5 * np.asarray(omega_body)])
    return _core.quat_multiply(half_rate, q)


def simulate(
    scenario: Scenario,
    out_dir: str | Path,
    duration_s: float | None = None,
    seed: int = 1,
    telemetry_format: str = "csv",
    progress: Progress | None = None,
    packets: bool = False,
) -> SimulationResult:
    progress = progress or Progress(enabled=False)
    if telemetry_format not in ("csv", "parquet"):
        raise ConfigError(f"the telemetry format must be csv or parquet, not {telemetry_format}")
    duration_s = scenario.orbits * scenario.period_s if duration_s is None else duration_s
    if not np.isfinite(duration_s) or duration_s <= 0 or duration_s > 40 * 86400:
        raise ConfigError(f"the duration must be in (0, 40 days], got {duration_s} s")
    duration_s = float(np.floor(duration_s))
    check_faults(scenario, duration_s, packets)
    check_output_folder(out_dir)
    epoch = scenario.epoch
    rng = random_streams(seed)

    progress.stage(f"scenario {scenario.name}, {duration_s:.0f} s, seed {seed}")
    truth_lines = scenario.orbit.tle_lines(epoch)
    ground_lines = scenario.orbit.tle_lines(epoch, scenario.orbit.ground_along_track_error_km)
    orbit = TleOrbit.from_text("\n".join(truth_lines), source="the scenario's element set")
    table = EnvironmentTable.build(orbit, epoch, epoch + duration_s)
    progress.stage("environment table built")

    truth = draw_truth(scenario, rng, table.at([0.0]).sun_gcrs[0])
    grid = _truth_environment_grid(table, truth)
    params = _truth_params(scenario, truth)
    coil_t_s, coil_dipole = coil_schedule(scenario, duration_s)

    # Truth output: 1 Hz and the sensor sample times.
    sample_times = [np.arange(0.0, duration_s + 1e-9, 1.0 / TRUTH_RATE_HZ)]
    extra = [spec for spec in (scenario.gyro, scenario.css) if spec.available]
    for spec in (scenario.sun_sensor, scenario.magnetometer, *extra):
        sample_times.append(np.arange(0.0, duration_s + 1e-9, 1.0 / spec.rate_hz))
    out_t = np.unique(np.round(np.concatenate(sample_times), 9))
    q = np.empty((len(out_t), 4))
    omega = np.empty((len(out_t), 3))
    torques = {name: np.empty((len(out_t), 3)) for name in TORQUE_NAMES}
    q_now, omega_now = truth.q_body_gcrs_0, truth.omega_body_rad_s_0
    first = 0
    while first < len(out_t) - 1:
        last = int(np.searchsorted(out_t, out_t[first] + PIECE_S, side="right"))
        last = min(max(last, first + 2), len(out_t))
        piece = _core.truth_propagate(
            **grid,
            params=params,
            q0_body_gcrs=q_now,
            omega0_body_rad_s=omega_now,
            output_t_s=out_t[first:last],
            coil_t_s=coil_t_s if len(coil_t_s) else None,
            coil_dipole_body_A_m2=coil_dipole if len(coil_t_s) else None,
        )
        q[first:last] = piece["q_body_gcrs"]
        omega[first:last] = piece["omega_body_rad_s"]
        for name in TORQUE_NAMES:
            torques[name][first:last] = piece[f"torque_{name}_body_N_m"]
        q_now, omega_now = q[last - 1], omega[last - 1]
        first = last - 1
        progress.bar(out_t[last - 1] / duration_s, "truth attitude")
    if len(out_t) == 1:
        q[0], omega[0] = q_now, omega_now
        for name in TORQUE_NAMES:
            torques[name][0] = 0.0
    progress.stage("truth attitude integrated")

    whole = np.isclose(out_t % (1.0 / TRUTH_RATE_HZ), 0.0) | np.isclose(
        out_t % (1.0 / TRUTH_RATE_HZ), 1.0 / TRUTH_RATE_HZ
    )
    record = _Record(out_t[whole], np.flatnonzero(whole), table.at(out_t[whole]))
    telemetry = _sensor_telemetry(scenario, truth, table, record, rng, out_t, q, omega, duration_s)
    telemetry = _apply_dropouts(scenario, telemetry, epoch)
    if len(coil_t_s):
        telemetry.coil_time = epoch + coil_t_s
        telemetry.coil_dipole_body_A_m2 = coil_dipole
    q_rate = quaternion_rate(q, omega)
    trajectory = Trajectory(
        epoch, duration_s, omega, lambda t: _hermite_quaternion(out_t, q, q_rate, t), table
    )
    faulty = inject_faults(scenario, truth, telemetry, trajectory, rng["faults"])
    sighting_frames = _sighting_frame_truth(scenario, rng["sighting_misalignment"])
    if sighting_frames:
        faulty.sightings = truth_sightings(
            [frame for frame, _ in sighting_frames],
            load_catalog(scenario.truth.sighting_magnitude_limit),
            table,
            record.t_s,
            q[record.rows],
            trajectory.q_body_gcrs_at,
            rng["sighting_noise"],
        )
    telemetry = faulty.telemetry
    progress.stage("sensor outputs made")

    coverage = _coverage(scenario, truth, record, q)
    result = SimulationResult(
        out_dir=Path(out_dir),
        duration_s=duration_s,
        eclipse_fraction=coverage["eclipse_fraction"],
        earth_swept_fraction=coverage["swept_fraction"],
        longest_sweep_gap_s=coverage["longest_gap_s"],
        crossings=len(telemetry.horizon_time),
        counts=telemetry.counts(),
    )
    _write_outputs(
        Path(out_dir),
        scenario,
        seed,
        duration_s,
        faulty,
        telemetry_format,
        ground_lines,
        truth,
        record,
        q,
        omega,
        torques,
        epoch,
        packets,
        sighting_frames,
    )
    progress.stage("outputs written")
    return result


@dataclass(frozen=True)
class _Record:
    """The truth record's times (whole seconds at 1 Hz), their rows in the truth output and
    the environment there, which truth.csv, the coverage figures and a 1 Hz sun sensor share."""

    t_s: np.ndarray
    rows: np.ndarray
    env: EnvironmentSample


def _sensor_telemetry(scenario, truth: Truth, table, record, rng, out_t, q, omega, duration_s):
    telemetry = Telemetry.empty()
    epoch = table.epoch

    def at_rate(rate_hz):
        t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
        index = np.searchsorted(out_t, np.round(t, 9))
        return t, index

    if scenario.sun_sensor.available:
        t, index = at_rate(scenario.sun_sensor.rate_hz)
        env = record.env if np.array_equal(t, record.t_s) else table.at(t)
        valid, alpha, beta = truth.sun_sensor.measure(
            rng["sun_noise"], q[index], env.sun_gcrs, env.illuminated_fraction
        )
        telemetry.sun_time = epoch + t[valid]
        telemetry.sun_alpha_deg = alpha[valid]
        telemetry.sun_beta_deg = beta[valid]

    if scenario.magnetometer.available:
        t, index = at_rate(scenario.magnetometer.rate_hz)
        b_true = table.field_at(t) + truth.field_error.value_nT(t)
        telemetry.mag_time = epoch + t
        telemetry.mag_sensor_nT = truth.magnetometer.measure(rng["mag_noise"], q[index], b_true)

    if scenario.gyro.available:
        t, index = at_rate(scenario.gyro.rate_hz)
        telemetry.gyro_time = epoch + t
        telemetry.gyro_rad_s, _ = truth.gyro.measure(
            rng["gyro_bias"], rng["gyro_noise"], t, omega[index]
        )

    if scenario.css.available:
        t, index = at_rate(scenario.css.rate_hz)
        env = record.env if np.array_equal(t, record.t_s) else table.at(t)
        current = truth.css.measure(
            rng["css_noise"], q[index], env.sun_gcrs, env.illuminated_fraction, env.r_gcrs_km
        )
        n_diodes = current.shape[1]
        telemetry.css_time = epoch + np.repeat(t, n_diodes)
        telemetry.css_diode = np.tile(np.arange(1, n_diodes + 1), len(t))
        telemetry.css_current_mA = current.reshape(-1)

    if scenario.horizon_sensor.available:
        crossing_t, earth_in = _horizon_crossings(truth, table, out_t, q, omega, duration_s)
        noise = rng["horizon_noise"].normal(
            0.0, truth.horizon_sensor.timing_noise_s, len(crossing_t)
        )
        reported = crossing_t + truth.horizon_sensor.trigger_delay_s + noise
        keep = (reported >= 0.0) & (reported <= duration_s)
        order = np.argsort(reported[keep])
        telemetry.horizon_time = epoch + reported[keep][order]
        telemetry.horizon_earth_in = earth_in[keep][order]
    return telemetry


def _horizon_crossings(truth: Truth, table, out_t, q, omega, duration_s):
    """True crossing times along the trajectory, and which are Earth-in."""
    q_rate = quaternion_rate(q, omega)
    sensor = truth.horizon_sensor

    def g_at(t):
        q_t = _hermite_quaternion(out_t, q, q_rate, t)
        r, _ = table.position_velocity(t)
        return sensor.g(q_t, r, table.gcrs_to_itrs_at(t))

    times, earth_in = [], []
    # Pieces of an hour bound the memory of the search grid.
    for start in np.arange(0.0, duration_s, PIECE_S):
        stop = min(start + PIECE_S, duration_s)
        t = np.arange(start, stop + 1e-9, HORIZON_SEARCH_STEP_S)
        if start > 0:
            t = np.concatenate(([start - HORIZON_SEARCH_STEP_S], t))
        t = t[t <= duration_s]
        if len(t) < 2:
            continue
        crossing, entering = find_crossings(t, g_at(t), g_at)
        keep = (crossing >= start) & (crossing < stop) if stop < duration_s else crossing >= start
        times.append(crossing[keep])
        earth_in.append(entering[keep])
    if not times:
        return np.zeros(0), np.zeros(0, dtype=bool)
    return np.concatenate(times), np.concatenate(earth_in)


def _apply_dropouts(scenario: Scenario, telemetry: Telemetry, epoch: Time) -> Telemetry:
    for dropout in scenario.dropouts:
        start = epoch + dropout.start_s
        stop = epoch + dropout.stop_s
        if dropout.sensor == "sun":
            keep = (telemetry.sun_time.tai_ns < start.tai_ns) | (
                telemetry.sun_time.tai_ns > stop.tai_ns
            )
            telemetry.sun_time = telemetry.sun_time[keep]
            telemetry.sun_alpha_deg = telemetry.sun_alpha_deg[keep]
            telemetry.sun_beta_deg = telemetry.sun_beta_deg[keep]
        elif dropout.sensor == "mag":
            keep = (telemetry.mag_time.tai_ns < start.tai_ns) | (
                telemetry.mag_time.tai_ns > stop.tai_ns
            )
            telemetry.mag_time = telemetry.mag_time[keep]
            telemetry.mag_sensor_nT = telemetry.mag_sensor_nT[keep]
        else:
            keep = (telemetry.horizon_time.tai_ns < start.tai_ns) | (
                telemetry.horizon_time.tai_ns > stop.tai_ns
            )
            telemetry.horizon_time = telemetry.horizon_time[keep]
            telemetry.horizon_earth_in = telemetry.horizon_earth_in[keep]
    return telemetry


def _coverage(scenario: Scenario, truth: Truth, record: _Record, q) -> dict:
    """Eclipse fraction, and when the Earth is in the horizon sensor's sweep: the line of
    sight's cone about the spin axis meets the Earth's disc (inflated by the CO2 height)."""
    t, index, env = record.t_s, record.rows, record.env
    spin_axis = _core.quat_rotate(conjugate(q[index]), np.array([0.0, 0.0, 1.0]))
    los_body = _core.quat_rotate(
        conjugate(truth.horizon_sensor.q_sensor_body), np.array([0.0, 0.0, 1.0])
    )
    cone = np.arccos(np.clip(los_body[2], -1.0, 1.0))
    distance = np.linalg.norm(env.r_gcrs_km, axis=1)
    nadir = -env.r_gcrs_km / distance[:, None]
    eta = np.arccos(np.clip(np.sum(spin_axis * nadir, axis=1), -1.0, 1.0))
    earth_radius = np.arcsin(
        np.clip((WGS84_A_KM + truth.horizon_sensor.co2_height_km) / distance, -1.0, 1.0)
    )
    swept = np.abs(eta - cone) < earth_radius
    gap = longest_run(~swept) * (t[1] - t[0] if len(t) > 1 else 0.0)
    return {
        "eclipse_fraction": float(np.mean(env.illuminated_fraction < 1.0)),
        "swept_fraction": float(np.mean(swept)) if scenario.horizon_sensor.available else 0.0,
        "longest_gap_s": float(gap),
    }


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of True values."""
    if not mask.any():
        return 0
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return int((edges[1::2] - edges[::2]).max())


# --------------------------------------------------------------------------------------------
# Outputs


def _calibration_table(calibration) -> dict:
    """The scenario's ``[magnetometer.calibration]`` for the spacecraft file (values only)."""
    if calibration is None:
        return {}
    return {
        "calibration": {
            "model": calibration.model,
            "bias_nT": calibration.bias_nT.tolist(),
            "d": calibration.d.tolist(),
        }
    }


def spacecraft_knowledge(scenario: Scenario) -> dict:
    """The ground's knowledge: the scenario's knowledge tables, nothing from [truth.*]."""
    s = scenario
    return {
        "spacecraft": {
            "name": s.name,
            "inertia_kg_m2": s.spacecraft.inertia_kg_m2.tolist(),
        },
        "sun_sensor": {
            "available": s.sun_sensor.available,
            "rate_hz": s.sun_sensor.rate_hz,
            "q_sensor_body": s.sun_sensor.q_sensor_body.tolist(),
            "field_of_view_half_deg": s.sun_sensor.field_of_view_half_deg,
            "noise_deg": s.sun_sensor.noise_deg,
            "quantization_deg": s.sun_sensor.quantization_deg,
            "illumination_threshold": s.sun_sensor.illumination_threshold,
        },
        "magnetometer": {
            "available": s.magnetometer.available,
            "rate_hz": s.magnetometer.rate_hz,
            "q_sensor_body": s.magnetometer.q_sensor_body.tolist(),
            "noise_nT": s.magnetometer.noise_nT,
            "quantization_nT": s.magnetometer.quantization_nT,
            "raw_field_range_nT": list(s.magnetometer.raw_field_range_nT),
            **_calibration_table(s.magnetometer.calibration),
        },
        "horizon_sensor": {
            "available": s.horizon_sensor.available,
            "line_of_sight_body": s.horizon_sensor.line_of_sight_body.tolist(),
            "timing_noise_s": s.horizon_sensor.timing_noise_s,
            "co2_height_km": s.horizon_sensor.co2_height_km,
            "field_of_view_half_deg": s.horizon_sensor.field_of_view_half_deg,
        },
        # Priors and output settings, every tuning knob under its schema name, the drifts.
        "ground": {
            **{
                k: v
                for k, v in dataclasses.asdict(s.ground).items()
                if k not in ("knobs", "calibration_drift")
            },
            **s.ground.knobs,
            **s.ground.calibration_drift,
            **({"propagation": s.propagation} if s.propagation != "dynamics" else {}),
        },
        **_gyro_css_tables(s),
        **_sighting_frames_table(s),
    }


def _gyro_css_tables(s: Scenario) -> dict:
    """The gyro's and the photodiodes' tables, for a scenario that flies them."""
    tables = {}
    if s.gyro.available:
        tables["gyro"] = {
            k: (v.tolist() if isinstance(v, np.ndarray) else v)
            for k, v in dataclasses.asdict(s.gyro).items()
        }
    if s.css.available:
        tables["css"] = {
            k: (v.tolist() if isinstance(v, np.ndarray) else v)
            for k, v in dataclasses.asdict(s.css).items()
        }
    return tables


def _truth_columns(epoch: Time, record: _Record, q, omega, torques, truth: Truth) -> dict:
    """The truth record at 1 Hz: attitude, rate and torques, and the environment the sensors
    saw (the orbit, the Sun, the lit fraction and the field with its model error), so that a
    check from outside needs no model of attrecon's to rebuild them."""
    t_s, whole, env = record.t_s, record.rows, record.env
    b_body = _core.quat_rotate(
        np.ascontiguousarray(q[whole]), env.b_gcrs_nT + truth.field_error.value_nT(t_s)
    )
    columns = {"time_utc": (epoch + t_s).utc_iso(6), "t_s": t_s}
    for i, axis in enumerate("wxyz"):
        columns[f"q_{axis}_body_gcrs"] = q[whole, i]
    for i, axis in enumerate("xyz"):
        columns[f"omega_{axis}_body_rad_s"] = omega[whole, i]
    for name, values in torques.items():
        for i, axis in enumerate("xyz"):
            columns[f"torque_{name}_{axis}_body_N_m"] = values[whole, i]
    for name, values in (
        ("r_{}_gcrs_km", env.r_gcrs_km),
        ("v_{}_gcrs_km_s", env.v_gcrs_km_s),
        ("b_{}_body_nT", b_body),
        ("sun_{}_gcrs", env.sun_gcrs),
    ):
        for i, axis in enumerate("xyz"):
            columns[name.format(axis)] = values[:, i]
    columns["illuminated_fraction"] = env.illuminated_fraction
    return columns


def _write_outputs(
    out_dir: Path,
    scenario,
    seed,
    duration_s,
    faulty,
    telemetry_format,
    ground_lines,
    truth,
    record,
    q,
    omega,
    torques,
    epoch,
    packets=False,
    sighting_frames=(),
) -> None:
    """Write every product into a staging folder beside ``out_dir``, then move them in; a
    failure leaves ``out_dir`` as it was."""
    with staged_folder(out_dir, SIMULATION_PRODUCTS) as staging:
        faulty.write(staging, telemetry_format)
        if packets:
            write_packets(staging, faulty.telemetry, epoch, duration_s)
        name = f"{scenario.name.upper()} (simulated)"
        (staging / "orbit.tle").write_text(f"{name}\n{ground_lines[0]}\n{ground_lines[1]}\n")
        write_csv(staging / "truth.csv", _truth_columns(epoch, record, q, omega, torques, truth))
        parameters = truth.parameters_json(scenario)
        if sighting_frames:
            parameters["sighting_frames"] = {
                frame.name: {
                    "convention": "A_frame_body = A(dq) A_frame_body_nominal; [w, x, y, z]",
                    "dq": dq.tolist(),
                    "q_frame_body": frame.q_frame_body.tolist(),
                }
                for frame, dq in sighting_frames
            }
        parameters["seed"] = seed
        (staging / "truth_parameters.json").write_text(json.dumps(parameters, indent=2) + "\n")
        knowledge = spacecraft_knowledge(scenario)
        header = (
            "# What the ground knows of the spacecraft: nominal inertia and mountings, sensor\n"
            "# specifications, priors and filter tuning. Written by attrecon simulate; it holds\n"
            "# no truth value.\n"
        )
        (staging / "spacecraft.toml").write_text(header + toml_writer.dumps(knowledge))
        resolved, _, _ = read_scenario_toml(_source_name(scenario))
        resolved["scenario"].update(
            epoch_utc=scenario.epoch.utc_iso(6), seed=seed, duration_s=duration_s
        )
        (staging / "scenario.toml").write_text(
            "# The scenario as simulated, variants resolved.\n" + toml_writer.dumps(resolved)
        )


def _sighting_frames_table(scenario: Scenario) -> dict:
    """The ``[sighting_frames.NAME]`` tables of the spacecraft file (none without frames)."""
    if not scenario.sighting_frames:
        return {}
    return {
        "sighting_frames": {
            name: {
                "q_frame_body": frame.q_frame_body.tolist(),
                "alignment_prior_deg": frame.alignment_prior_deg,
                "noise_deg": frame.noise_deg,
                "field_of_view_half_deg": frame.field_of_view_half_deg,
            }
            for name, frame in scenario.sighting_frames.items()
        }
    }


def _sighting_frame_truth(scenario: Scenario, rng) -> list:
    """Each declared sighting frame's truth, in the spacecraft file's order, with its alignment
    error ``dq``: its nominal mounting turned by a random rotation of the scenario's
    ``truth.sighting_frames.NAME.misalignment_deg``."""
    frames = []
    for name, spec in scenario.sighting_frames.items():
        dq = random_misalignment(rng, scenario.truth.sighting_misalignment_deg.get(name, 0.0))
        truth = SightingFrameTruth(
            name=name,
            q_frame_body=compose(dq, spec.q_frame_body),
            noise_deg=spec.noise_deg,
            field_of_view_half_deg=spec.field_of_view_half_deg,
        )
        frames.append((truth, dq))
    return frames


def _source_name(scenario: Scenario) -> str:
    prefix = "embedded scenario "
    return scenario.source[len(prefix) :] if scenario.source.startswith(prefix) else scenario.source
