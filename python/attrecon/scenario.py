"""Scenarios: TOML files that describe a simulated arc, with units in the key names.

A scenario has two halves (see docs/scenarios.md):

- the **truth** (``[truth.*]`` tables): what the simulator flies and only the simulator reads —
  inertia errors, misalignments, biases, torques, the field's model error;
- the **knowledge** (every other table): what the ground station knows — the nominal inertia,
  sensor mountings and noise specifications, priors and filter tuning. The simulator writes
  this half, and nothing else, into the spacecraft file that reconstitution reads.

The embedded scenarios live in ``attrecon/scenarios``; a user's file can be given by path.
Every key is checked: an unknown key, a missing value or a value out of range is a
:class:`ConfigError` that names the key.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from attrecon import _core
from attrecon.calibration.magnetometer import (
    DEFAULT_RAW_FIELD_RANGE_NT,
    FIT_KEYS,
    MODELS,
    MagnetometerCalibration,
)
from attrecon.errors import ConfigError
from attrecon.orbit_design import raan_for_beta_deg, synthetic_tle
from attrecon.textfiles import read_text
from attrecon.times import Time

DEFAULT_SCENARIO = "alexis"


def embedded_scenarios() -> list[str]:
    folder = resources.files("attrecon") / "scenarios"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def _merge(base: dict, override: dict) -> dict:
    """Tables merge key by key; any other value (arrays included) replaces the base's."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def read_scenario_toml(name_or_path: str | Path, _chain: tuple = ()) -> tuple[dict, str, str]:
    """The parsed TOML (with ``scenario.extends`` resolved: a variant names the scenario it
    changes and holds only the differences), where it came from, and its text."""
    data, source, text = _read_one_toml(name_or_path)
    base_name = data.get("scenario", {}).pop("extends", None)
    if base_name is None:
        return data, source, text
    if not isinstance(base_name, str):
        raise ConfigError(f"{source}: scenario.extends should name a scenario")
    if base_name in _chain:
        raise ConfigError(f"{source}: scenario.extends makes a loop through {base_name!r}")
    base, _, _ = read_scenario_toml(base_name, (*_chain, base_name))
    return _merge(base, data), source, text


def _read_one_toml(name_or_path: str | Path) -> tuple[dict, str, str]:
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(f"scenario file {path} does not exist")
        text, source = read_text(path), str(path)
    else:
        resource = resources.files("attrecon") / "scenarios" / f"{name_or_path}.toml"
        if not resource.is_file():
            raise ConfigError(
                f"no embedded scenario named {name_or_path!r}; "
                f"the embedded ones are {', '.join(embedded_scenarios())}"
            )
        text, source = resource.read_text(), f"embedded scenario {name_or_path}"
    try:
        return tomllib.loads(text), source, text
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML: {exc}") from exc


class Section:
    """Reads the keys of one TOML table, checking type and range, and reports unknown keys."""

    def __init__(self, data: dict, name: str, source: str, required: bool = True):
        table = data
        for part in name.split("."):
            table = table.get(part, None) if isinstance(table, dict) else None
        if table is None:
            if required:
                raise ConfigError(f"{source}: the [{name}] table is missing")
            table = {}
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {name} should be a table")
        self.values = {k: v for k, v in table.items() if not isinstance(v, dict)}
        self.name = name
        self.source = source

    def _key(self, key: str) -> str:
        return f"{self.name}.{key}"

    def _take(self, key, default):
        if key not in self.values:
            if default is ...:
                raise ConfigError(f"{self.source}: {self._key(key)} is missing")
            return default, False
        return self.values.pop(key), True

    def number(self, key, low=None, high=None, default=..., integer=False):
        value, given = self._take(key, default)
        if not given:
            return value
        ok_type = int if integer else (int, float)
        if isinstance(value, bool) or not isinstance(value, ok_type):
            kind = "an integer" if integer else "a number"
            raise ConfigError(f"{self.source}: {self._key(key)} = {value!r} should be {kind}")
        self._check_finite(key, value, value)
        self._check_range(key, value, low, high)
        return value if integer else float(value)

    def _check_finite(self, key, value, shown):
        """TOML reads nan, inf and integers of any size: none is a usable value here."""
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an integer beyond a float's range
            finite = False
        if not finite:
            raise ConfigError(f"{self.source}: {self._key(key)} = {shown!r} is not a finite number")

    def _check_range(self, key, value, low, high):
        if (low is not None and value < low) or (high is not None and value > high):
            span = f"{'-inf' if low is None else low} .. {'inf' if high is None else high}"
            raise ConfigError(
                f"{self.source}: {self._key(key)} = {value!r} is outside its range {span}"
            )

    def vector(self, key, length=3, low=None, high=None, default=...):
        value, given = self._take(key, default)
        if not given:
            return None if value is None else np.array(value, dtype=float)
        array = np.array(value, dtype=object)
        if array.shape != (length,) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in array
        ):
            raise ConfigError(
                f"{self.source}: {self._key(key)} = {value!r} should be a list of {length} numbers"
            )
        for v in array:
            self._check_finite(key, v, value)
        array = array.astype(float)
        for v in array:
            self._check_range(key, v, low, high)
        return array

    def matrix(self, key, shape=(3, 3), default=...):
        value, given = self._take(key, default)
        if not given:
            return np.array(value, dtype=float)
        try:
            if any(isinstance(v, bool) for v in np.array(value, dtype=object).reshape(-1)):
                raise TypeError("true and false are not numbers here")
            array = np.array(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            array = None
        if array is None or array.shape != shape or not np.all(np.isfinite(array)):
            raise ConfigError(
                f"{self.source}: {self._key(key)} should be a {shape[0]} x {shape[1]} array of "
                f"finite numbers"
            )
        return array

    def text(self, key, default=..., choices=None):
        value, given = self._take(key, default)
        if not given:
            return value
        if not isinstance(value, str):
            raise ConfigError(f"{self.source}: {self._key(key)} = {value!r} should be a string")
        if choices is not None and value not in choices:
            raise ConfigError(
                f"{self.source}: {self._key(key)} = {value!r} should be one of {', '.join(choices)}"
            )
        return value

    def flag(self, key, default=...):
        value, given = self._take(key, default)
        if given and not isinstance(value, bool):
            raise ConfigError(
                f"{self.source}: {self._key(key)} = {value!r} should be true or false"
            )
        return value

    def raw(self, key, default=...):
        value, _ = self._take(key, default)
        return value

    def finish(self):
        if self.values:
            raise ConfigError(f"{self.source}: unknown key {self._key(sorted(self.values)[0])}")


def _named_table(name: str) -> str:
    """A table's name with a sighting frame's own name as ``*`` (``sighting_frames.*``)."""
    parts = name.split(".")
    for i, part in enumerate(parts[:-1]):
        if part == "sighting_frames":
            parts[i + 1] = "*"
    return ".".join(parts)


def check_tables(data: dict, known: set[str], source: str, prefix: str = "") -> None:
    """Every nested table name must be one of ``known`` (dotted names; a sighting frame's
    own name is ``*`` there), and so must every array of tables and, at the top level,
    every key."""
    for key, value in data.items():
        if not prefix and not isinstance(value, dict) and key not in known:
            raise ConfigError(f"{source}: unknown top-level key {key}")
        is_array = isinstance(value, list) and any(isinstance(v, dict) for v in value)
        if prefix and is_array and f"{prefix}{key}" not in known:
            raise ConfigError(f"{source}: unknown array of tables [[{prefix}{key}]]")
        if isinstance(value, dict):
            name = f"{prefix}{key}"
            pattern = _named_table(name)
            if pattern not in known and not any(k.startswith(pattern + ".") for k in known):
                raise ConfigError(f"{source}: unknown table [{name}]")
            check_tables(value, known, source, prefix=f"{name}.")


# --------------------------------------------------------------------------------------------
# The scenario's parts


@dataclass(frozen=True)
class OrbitSpec:
    satellite_number: int
    international_designator: str
    perigee_height_km: float
    apogee_height_km: float
    inclination_deg: float
    beta_deg: float
    argument_of_perigee_deg: float
    mean_anomaly_deg: float
    bstar_per_earth_radius: float
    ground_along_track_error_km: float

    def tle_lines(self, epoch: Time, along_track_error_km: float = 0.0) -> tuple[str, str]:
        """The element set of this orbit; ``along_track_error_km`` shifts the mean anomaly so
        that the set differs from the truth by that distance along the track."""
        raan = raan_for_beta_deg(epoch, self.inclination_deg, self.beta_deg)
        radius_km = 6378.135 + (self.perigee_height_km + self.apogee_height_km) / 2.0
        shift_deg = np.degrees(along_track_error_km / radius_km)
        return synthetic_tle(
            epoch,
            self.perigee_height_km,
            self.apogee_height_km,
            self.inclination_deg,
            raan,
            self.argument_of_perigee_deg,
            self.mean_anomaly_deg + shift_deg,
            self.bstar_per_earth_radius,
            self.satellite_number,
            self.international_designator,
        )


@dataclass(frozen=True)
class SpacecraftSpec:
    """What the ground knows of the spacecraft's mass properties."""

    inertia_kg_m2: np.ndarray


@dataclass(frozen=True)
class SunSensorSpec:
    available: bool
    rate_hz: float
    q_sensor_body: np.ndarray
    field_of_view_half_deg: float
    noise_deg: float
    quantization_deg: float
    illumination_threshold: float


@dataclass(frozen=True)
class MagnetometerSpec:
    available: bool
    rate_hz: float
    q_sensor_body: np.ndarray
    noise_nT: float
    quantization_nT: float
    #: The plausible range of a raw reading's |B| (each component too must lie below the top).
    raw_field_range_nT: tuple[float, float] = DEFAULT_RAW_FIELD_RANGE_NT
    #: Applied to the raw readings before the filter (``[magnetometer.calibration]``).
    calibration: MagnetometerCalibration | None = None


@dataclass(frozen=True)
class HorizonSensorSpec:
    available: bool
    line_of_sight_body: np.ndarray
    timing_noise_s: float
    co2_height_km: float
    #: Half-width of the field of view [deg]: the Moon triggers the sensor when the line of
    #: sight passes within this much of its disc (0: a line of sight without width).
    field_of_view_half_deg: float = 0.0


#: Frame names that name other frames (``--frame``): a sighting frame may not take them.
RESERVED_FRAME_NAMES = ("body", "sun", "mag", "hor", "gcrs")
#: A sighting frame's name: a lower-case identifier.
FRAME_NAME_PATTERN = r"^[a-z][a-z0-9_]{0,31}$"


@dataclass(frozen=True)
class SightingFrameSpec:
    """A payload frame that sees point sources (``[sighting_frames.NAME]``): its boresight is
    its +z, its angles those of the sun sensor."""

    name: str
    #: The nominal mounting, ``x_frame = A(q) x_body``, scalar first.
    q_frame_body: np.ndarray
    #: 1-sigma of the mounting's error about each axis; 0: the mounting is exact and the frame
    #: defines the body frame's phase.
    alignment_prior_deg: float
    #: 1-sigma of each angle.
    noise_deg: float
    field_of_view_half_deg: float


@dataclass(frozen=True)
class GyroSpec:
    """A rate gyro (a MEMS triad): what the ground knows of it, and its priors (1 sigma)."""

    available: bool = False
    rate_hz: float = 1.0
    q_sensor_body: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    #: White noise of one reading, per axis.
    noise_rad_s: float = 1e-3
    quantization_rad_s: float = 0.0
    #: The bias's random walk (rate random walk) and the bias's prior.
    bias_random_walk_rad_s_per_sqrt_s: float = 1e-6
    bias_prior_rad_s: float = 0.01
    #: Each axis's scale error (a fraction) and each axis's misalignment (the six
    #: off-diagonal elements of the gyro's matrix, rad as deg here).
    scale_prior_fraction: float = 0.01
    misalignment_prior_deg: float = 0.5


@dataclass(frozen=True)
class CssSpec:
    """Coarse sun sensors: photodiodes on the faces, each with a cosine response about its
    normal (docs/models/gyro-estimator.md)."""

    available: bool = False
    rate_hz: float = 1.0
    #: One row per photodiode (diode n of the telemetry is row n - 1), body axes, unit.
    normals_body: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: The current at normal incidence in full sunlight, each diode (nominal).
    scale_mA: np.ndarray = field(default_factory=lambda: np.zeros(0))
    noise_mA: float = 1.0
    quantization_mA: float = 0.0
    scale_prior_fraction: float = 0.05
    offset_prior_mA: float = 1.0
    #: Earth albedo: the reflected sunlight on a face is a modelled term, the Earth a
    #: Lambertian sphere lit as the point below the spacecraft, seen through the face's view
    #: factor; its albedo is ``albedo_fraction`` plus an estimated Gauss-Markov error
    #: (``albedo_sigma``, ``albedo_correlation_s``); what the uniformly lit model misses is
    #: noise with a 1-sigma of ``albedo_error_fraction`` of a full view's term.
    albedo_fraction: float = 0.3
    albedo_sigma: float = 0.1
    albedo_correlation_s: float = 1200.0
    albedo_error_fraction: float = 0.02


@dataclass(frozen=True)
class GroundTuning:
    """Priors (1 sigma) and filter tuning: the ground's choices, read by the estimator."""

    attitude_prior_deg: float
    rate_prior_rad_s: float
    disturbance_torque_prior_N_m: float
    eddy_factor_prior_N_m_s_T2: float
    eddy_factor_prior_sigma_N_m_s_T2: float
    mag_bias_prior_sigma_nT: float
    mag_misalignment_prior_deg: float
    sun_misalignment_prior_deg: float
    hor_misalignment_prior_deg: float
    #: Each inertia element's 1-sigma as a fraction of its nominal value (0: not estimated).
    inertia_prior_fraction: float
    #: 1-sigma of the CO2 horizon height's constant error and of its latitude term's amplitude
    #: (`cos 2φ` at the tangent point), both estimated; 0: not estimated.
    co2_height_bias_prior_km: float
    co2_height_latitude_prior_km: float
    start_fix_separation_s: float
    output_step_s: float
    #: Rows of parameters.csv: the calibration states change over hours, not seconds.
    parameter_step_s: float
    #: The estimator's tuning knobs by their schema names (``attrecon._core.schema()``).
    knobs: dict = field(default_factory=dict)
    #: How fast the constants may drift between arcs when a calibration is carried
    #: (docs/models/calibration-carry.md), by the ``calibration_*`` key.
    calibration_drift: dict = field(default_factory=dict)


# Key, (low, high), default: the [ground] table's priors and output settings; its tuning
# knobs come from the core's schema.
_GROUND_KEYS = {
    "attitude_prior_deg": ((1e-4, 180.0), 3.0),
    "rate_prior_rad_s": ((1e-9, 1.0), 1e-3),
    "disturbance_torque_prior_N_m": ((1e-12, 1.0), 1e-6),
    "eddy_factor_prior_N_m_s_T2": ((0.0, 1e8), 1.5e4),
    "eddy_factor_prior_sigma_N_m_s_T2": ((1e-6, 1e8), 1e4),
    "mag_bias_prior_sigma_nT": ((1e-3, 1e5), 300.0),
    "mag_misalignment_prior_deg": ((1e-4, 30.0), 1.0),
    "sun_misalignment_prior_deg": ((1e-4, 30.0), 1.0),
    "hor_misalignment_prior_deg": ((1e-4, 30.0), 1.0),
    "inertia_prior_fraction": ((0.0, 0.5), 0.0),
    "co2_height_bias_prior_km": ((0.0, 100.0), 0.0),
    "co2_height_latitude_prior_km": ((0.0, 100.0), 0.0),
    "start_fix_separation_s": ((0.1, 600.0), 5.0),
    "output_step_s": ((0.01, 3600.0), 1.0),
    "parameter_step_s": ((0.01, 86400.0), 10.0),
}
# Key, (low, high), default: the constants' random walks between arcs (0: constant), read into
# GroundTuning.calibration_drift.
_CALIBRATION_DRIFT_KEYS = {
    "calibration_eddy_factor_drift_per_sqrt_day": ((0.0, 1e8), 0.0),
    "calibration_inertia_drift_kg_m2_per_sqrt_day": ((0.0, 10.0), 0.0),
    "calibration_misalignment_drift_deg_per_sqrt_day": ((0.0, 10.0), 0.0),
    "calibration_mag_bias_drift_nT_per_sqrt_day": ((0.0, 1e5), 0.0),
    "calibration_co2_height_drift_km_per_sqrt_day": ((0.0, 100.0), 0.0),
}


@dataclass(frozen=True)
class Knowledge:
    """What the ground knows: the knowledge half of a scenario, or a spacecraft file."""

    name: str
    spacecraft: SpacecraftSpec
    sun_sensor: SunSensorSpec
    magnetometer: MagnetometerSpec
    horizon_sensor: HorizonSensorSpec
    ground: GroundTuning
    gyro: GyroSpec = field(default_factory=GyroSpec)
    css: CssSpec = field(default_factory=CssSpec)
    #: How the attitude is carried between measurements: "dynamics" (the rigid body's
    #: dynamics, the spinner's estimator) or "gyro" (the gyro's rates, the gyro estimator).
    propagation: str = "dynamics"
    #: The sighting frames by name, in the file's order.
    sighting_frames: dict[str, SightingFrameSpec] = field(default_factory=dict)


PROPAGATIONS = ("dynamics", "gyro")


@dataclass(frozen=True)
class CoilSegment:
    start_s: float
    stop_s: float
    dipole_body_A_m2: np.ndarray


@dataclass(frozen=True)
class Dropout:
    sensor: str
    start_s: float
    stop_s: float


#: The fault kinds of ``[[truth.faults]]`` (docs/scenarios.md): the sensor whose rows each
#: acts on (None: rows of every kind), the key of its rate when it strikes rows at random (such
#: a fault may instead be given one ``time_s``), and its size keys as (reader, arguments).
FAULT_KINDS: dict[str, tuple[str | None, str | None, dict]] = {
    "moon_in_horizon": ("horizon", None, {}),
    "spurious_horizon": ("horizon", "rate_per_hour", {"width_s": ("number", 1e-4, 10.0)}),
    "missed_crossing": ("horizon", "fraction", {}),
    "mag_spike": ("mag", "fraction", {"size_nT": ("number", 1e-3, 1e5)}),
    "mag_stuck_axis": ("mag", None, {"axis": ("text", ("x", "y", "z"))}),
    "mag_saturation": ("mag", None, {"limit_nT": ("number", 1.0, 1e5)}),
    "mag_coil_offset": ("mag", None, {"offset_nT": ("vector", -1e5, 1e5)}),
    "sun_glint": ("sun", "fraction", {"offset_deg": ("number", 1e-4, 45.0)}),
    "sun_dropout": ("sun", None, {}),
    "time_jump": (None, None, {"offset_s": ("number", -86400.0, 86400.0)}),
    "repeated_frames": (None, "fraction", {}),
    "lost_frames": (None, "fraction", {}),
    "gap": (None, None, {}),
}
#: The rate keys' ranges: a fraction of the rows, or events per hour.
_FAULT_RATES = {"fraction": (0.0, 1.0), "rate_per_hour": (0.0, 3.6e5)}


@dataclass(frozen=True)
class Fault:
    """One ``[[truth.faults]]`` table: what the simulator does to the telemetry, over
    ``[start_s, stop_s]`` from the epoch (equal for one given by ``time_s``)."""

    index: int
    kind: str
    start_s: float
    stop_s: float
    #: Given by ``time_s``: one event, at the first row at or after it.
    instantaneous: bool
    #: The rate key's value (``fraction`` or ``rate_per_hour``); None for the other kinds.
    rate: float | None
    #: The kind's size keys, by name.
    size: dict

    @property
    def name(self) -> str:
        """How errors and the truth list name it: ``truth.faults[2] (mag_spike)``."""
        return f"truth.faults[{self.index}] ({self.kind})"


#: What ``truth.spacecraft.nutation_half_cone_deg`` may be measured from.
NUTATION_AXES = ("principal_axis", "body_z")


@dataclass(frozen=True)
class TruthSpec:
    """What only the simulator reads."""

    inertia_error_fraction: float
    spin_period_s: float
    spin_axis_sun_offset_deg: float
    nutation_half_cone_deg: float
    #: What the nutation half-cone is measured from: "principal_axis" (the truth inertia's
    #: axis of largest inertia, the physical nutation) or "body_z".
    nutation_axis: str
    gravity_gradient: bool
    eddy_factor_N_m_s_T2: float
    residual_dipole_body_A_m2: np.ndarray
    drag_coefficient: float
    drag_area_m2: float
    centre_of_pressure_body_m: np.ndarray
    srp_windmill_torque_N_m: float
    sun_misalignment_deg: float
    mag_bias_nT: np.ndarray
    mag_misalignment_deg: float
    field_error_rms_nT: float
    field_error_correlation_s: float
    hor_misalignment_deg: float
    co2_height_latitude_variation_km: float
    hor_trigger_delay_s: float
    #: The faults injected into the telemetry (``[[truth.faults]]``), in the file's order.
    faults: tuple[Fault, ...] = ()
    #: A tumble instead of a spin: the initial body rate; the attitude is then drawn uniform.
    initial_rate_body_rad_s: np.ndarray | None = None
    gyro: GyroTruthSpec | None = None
    css: CssTruthSpec | None = None
    #: Each sighting frame's truth mounting error (``[truth.sighting_frames.NAME]``), deg.
    sighting_misalignment_deg: dict[str, float] = field(default_factory=dict)
    #: The faintest catalogue source the sighting frames see (visual magnitude).
    sighting_magnitude_limit: float = 6.0


@dataclass(frozen=True)
class GyroTruthSpec:
    """``[truth.gyro]``: the gyro's constant bias, its walk, and each axis's scale error and
    misalignment (1 sigma of the draws)."""

    bias_rad_s: np.ndarray
    bias_random_walk_rad_s_per_sqrt_s: float
    scale_error_fraction: float
    misalignment_deg: float


@dataclass(frozen=True)
class CssTruthSpec:
    """``[truth.css]``: each diode's scale error and offset (1 sigma of the draws) and the
    Earth's albedo the diodes see."""

    scale_error_fraction: float
    offset_mA: float
    albedo_fraction: float


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    epoch: Time
    orbits: float
    seed: int | None
    duration_s: float | None
    orbit: OrbitSpec
    spacecraft: SpacecraftSpec
    sun_sensor: SunSensorSpec
    magnetometer: MagnetometerSpec
    horizon_sensor: HorizonSensorSpec
    coils: tuple[CoilSegment, ...]
    dropouts: tuple[Dropout, ...]
    ground: GroundTuning
    truth: TruthSpec
    source: str
    text: str = field(repr=False, default="")
    gyro: GyroSpec = field(default_factory=GyroSpec)
    css: CssSpec = field(default_factory=CssSpec)
    propagation: str = "dynamics"
    sighting_frames: dict[str, SightingFrameSpec] = field(default_factory=dict)

    @property
    def period_s(self) -> float:
        line2 = self.orbit.tle_lines(self.epoch)[1]
        return 86400.0 / float(line2[52:63])


_KNOWN_TABLES = {
    "scenario",
    "coils",
    "dropouts",
    "orbit",
    "spacecraft",
    "sun_sensor",
    "magnetometer",
    "magnetometer.calibration.fit",
    "horizon_sensor",
    "ground",
    "truth.spacecraft",
    "truth.torques",
    "truth.sun_sensor",
    "truth.magnetometer",
    "truth.horizon_sensor",
    "truth.faults",
    "gyro",
    "css",
    "truth.gyro",
    "truth.css",
    "sighting_frames.*",
    "truth.sightings",
    "truth.sighting_frames.*",
}


def _unit_quaternion(section: Section, key: str) -> np.ndarray:
    q = section.vector(key, length=4, default=[1.0, 0.0, 0.0, 0.0])
    norm = np.linalg.norm(q)
    if abs(norm - 1.0) > 1e-6:
        raise ConfigError(
            f"{section.source}: {section._key(key)} has norm {norm:.9f}; a unit quaternion "
            f"[w, x, y, z] is expected"
        )
    return q / norm


def _unit_vector(section: Section, key: str, default) -> np.ndarray:
    v = section.vector(key, default=default)
    norm = np.linalg.norm(v)
    if norm == 0.0:
        raise ConfigError(f"{section.source}: {section._key(key)} must not be the zero vector")
    return v / norm


def _field_range(section: Section, key: str) -> tuple[float, float]:
    low, high = section.vector(key, length=2, low=0.0, high=1e7, default=DEFAULT_RAW_FIELD_RANGE_NT)
    if not low < high:
        raise ConfigError(
            f"{section.source}: {section._key(key)} = [{low:g}, {high:g}] should be "
            f"[lowest, highest] with lowest < highest"
        )
    return float(low), float(high)


#: The largest |D| element a calibration may hold: beyond it the sensor is not what the
#: file says (a 50 % scale error), or the file is not a calibration.
MAX_CALIBRATION_D = 0.5


def _magnetometer_calibration(data: dict, source: str) -> MagnetometerCalibration | None:
    """``[magnetometer.calibration]`` as ``attrecon calibrate-mag`` writes it, or None."""
    if not isinstance(data.get("magnetometer", {}).get("calibration"), dict):
        return None
    c = Section(data, "magnetometer.calibration", source)
    model = c.text("model", choices=tuple(MODELS))
    bias = c.vector("bias_nT", low=-1e7, high=1e7)
    c.vector("bias_sigma_nT", low=0.0, default=None)
    d = c.matrix("d")
    sigma = c.matrix("d_sigma", default=np.zeros((3, 3)))
    c.finish()
    if not np.all(np.isfinite(d)) or not np.allclose(d, d.T, rtol=0.0, atol=1e-12):
        raise ConfigError(f"{source}: magnetometer.calibration.d must be a symmetric matrix")
    if np.max(np.abs(d)) > MAX_CALIBRATION_D:
        raise ConfigError(
            f"{source}: magnetometer.calibration.d has an element of {np.max(np.abs(d)):.3g}, "
            f"beyond {MAX_CALIBRATION_D:g}"
        )
    fitted = {"bias": np.zeros((3, 3)), "diagonal": np.diag(np.diag(d))}.get(model, d)
    if not np.array_equal(fitted, d) or np.any(~np.isfinite(sigma)) or np.any(sigma < 0):
        raise ConfigError(
            f"{source}: magnetometer.calibration.d holds elements the {model} model does not "
            f"fit, or d_sigma is not a matrix of non-negative numbers"
        )
    fit = Section(data, "magnetometer.calibration.fit", source, required=False)
    for key in FIT_KEYS:
        fit.raw(key, default=None)
    fit.finish()
    return MagnetometerCalibration(bias, (d + d.T) / 2.0, model)


def read_knowledge(data: dict, source: str, name: str | None = None) -> Knowledge:
    """The knowledge tables ([spacecraft], the three sensors, [ground]) of parsed TOML."""
    s = Section(data, "spacecraft", source)
    name = s.text("name", default=name or "spacecraft")
    inertia = s.matrix("inertia_kg_m2")
    s.finish()
    if not np.allclose(inertia, inertia.T) or np.any(np.linalg.eigvalsh(inertia) <= 0):
        raise ConfigError(
            f"{source}: spacecraft.inertia_kg_m2 must be symmetric and positive definite"
        )
    spacecraft = SpacecraftSpec(inertia)

    s = Section(data, "sun_sensor", source)
    sun_sensor = SunSensorSpec(
        available=s.flag("available", default=True),
        rate_hz=s.number("rate_hz", 0.001, 100.0),
        q_sensor_body=_unit_quaternion(s, "q_sensor_body"),
        field_of_view_half_deg=s.number("field_of_view_half_deg", 0.1, 89.0),
        noise_deg=s.number("noise_deg", 0.0, 10.0),
        quantization_deg=s.number("quantization_deg", 0.0, 10.0, default=0.0),
        illumination_threshold=s.number("illumination_threshold", 0.0, 1.0, default=0.5),
    )
    s.finish()

    s = Section(data, "magnetometer", source)
    magnetometer = MagnetometerSpec(
        available=s.flag("available", default=True),
        rate_hz=s.number("rate_hz", 0.001, 100.0),
        q_sensor_body=_unit_quaternion(s, "q_sensor_body"),
        noise_nT=s.number("noise_nT", 0.0, 1e5),
        quantization_nT=s.number("quantization_nT", 0.0, 1e4, default=0.0),
        raw_field_range_nT=_field_range(s, "raw_field_range_nT"),
        calibration=_magnetometer_calibration(data, source),
    )
    s.finish()

    s = Section(data, "horizon_sensor", source)
    horizon = HorizonSensorSpec(
        available=s.flag("available", default=True),
        line_of_sight_body=_unit_vector(s, "line_of_sight_body", default=[1.0, 0.0, 0.0]),
        timing_noise_s=s.number("timing_noise_s", 0.0, 10.0),
        co2_height_km=s.number("co2_height_km", 0.0, 200.0, default=40.0),
        field_of_view_half_deg=s.number("field_of_view_half_deg", 0.0, 10.0, default=0.0),
    )
    s.finish()

    g = Section(data, "ground", source, required=False)
    values = {
        key: g.number(key, low, high, default=default)
        for key, ((low, high), default) in _GROUND_KEYS.items()
    }
    knobs = {}
    for knob in _core.schema()["estimator_knobs"]:
        default = knob["default"]
        if default is None:
            default = knobs[knob["default_same_as"]]
        value = g.number(knob["name"], knob["low"], knob["high"], default=default)
        if knob["whole"] and value != int(value):
            raise ConfigError(
                f"{source}: ground.{knob['name']} = {value!r} should be a whole number"
            )
        knobs[knob["name"]] = value
    values["knobs"] = knobs
    values["calibration_drift"] = {
        key: g.number(key, low, high, default=default)
        for key, ((low, high), default) in _CALIBRATION_DRIFT_KEYS.items()
    }
    propagation = g.text("propagation", default="dynamics", choices=PROPAGATIONS)
    ground = GroundTuning(**values)
    g.finish()
    gyro = _gyro_spec(data, source)
    css = _css_spec(data, source)
    if propagation == "gyro" and not gyro.available:
        raise ConfigError(
            f"{source}: ground.propagation = 'gyro' needs a [gyro] table with available = true"
        )
    frames = _sighting_frames(data, source)
    return Knowledge(
        name,
        spacecraft,
        sun_sensor,
        magnetometer,
        horizon,
        ground,
        gyro=gyro,
        css=css,
        propagation=propagation,
        sighting_frames=frames,
    )


def _gyro_spec(data: dict, source: str) -> GyroSpec:
    """``[gyro]``, or an absent gyro when the file has no such table."""
    if "gyro" not in data:
        return GyroSpec()
    s = Section(data, "gyro", source)
    spec = GyroSpec(
        available=s.flag("available", default=True),
        rate_hz=s.number("rate_hz", 0.001, 1000.0),
        q_sensor_body=_unit_quaternion(s, "q_sensor_body"),
        noise_rad_s=s.number("noise_rad_s", 0.0, 1.0),
        quantization_rad_s=s.number("quantization_rad_s", 0.0, 1.0, default=0.0),
        bias_random_walk_rad_s_per_sqrt_s=s.number(
            "bias_random_walk_rad_s_per_sqrt_s", 0.0, 1e-2, default=1e-6
        ),
        bias_prior_rad_s=s.number("bias_prior_rad_s", 1e-9, 1.0, default=0.01),
        scale_prior_fraction=s.number("scale_prior_fraction", 1e-9, 0.5, default=0.01),
        misalignment_prior_deg=s.number("misalignment_prior_deg", 1e-6, 30.0, default=0.5),
    )
    s.finish()
    return spec


def _css_spec(data: dict, source: str) -> CssSpec:
    """``[css]``, or absent photodiodes when the file has no such table."""
    if "css" not in data:
        return CssSpec()
    s = Section(data, "css", source)
    available = s.flag("available", default=True)
    rate_hz = s.number("rate_hz", 0.001, 1000.0)
    normals = s.raw("normals_body")
    array = np.array(normals, dtype=object) if isinstance(normals, list) else None
    if (
        array is None
        or array.ndim != 2
        or array.shape[1] != 3
        or not 1 <= array.shape[0] <= 64
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in array.flat)
        or not np.all(np.isfinite(array.astype(float)))
    ):
        raise ConfigError(
            f"{source}: css.normals_body should be a list of 1 to 64 [x, y, z] body vectors"
        )
    normals = array.astype(float)
    lengths = np.linalg.norm(normals, axis=1)
    if np.any(np.abs(lengths - 1.0) > 1e-6):
        raise ConfigError(
            f"{source}: css.normals_body row {int(np.argmax(np.abs(lengths - 1.0))) + 1} is not "
            f"a unit vector"
        )
    scale = s.raw("scale_mA")
    if isinstance(scale, int | float) and not isinstance(scale, bool):
        scale = [scale] * len(normals)
    scale_array = np.array(scale, dtype=object) if isinstance(scale, list) else None
    if (
        scale_array is None
        or scale_array.shape != (len(normals),)
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in scale_array)
        or not np.all(scale_array.astype(float) > 0.0)
        or not np.all(np.isfinite(scale_array.astype(float)))
    ):
        raise ConfigError(
            f"{source}: css.scale_mA should be a positive number or one for each of the "
            f"{len(normals)} diodes"
        )
    spec = CssSpec(
        available=available,
        rate_hz=rate_hz,
        normals_body=normals / lengths[:, None],
        scale_mA=scale_array.astype(float),
        noise_mA=s.number("noise_mA", 0.0, 1e5),
        quantization_mA=s.number("quantization_mA", 0.0, 1e5, default=0.0),
        scale_prior_fraction=s.number("scale_prior_fraction", 1e-9, 1.0, default=0.05),
        offset_prior_mA=s.number("offset_prior_mA", 1e-9, 1e5, default=1.0),
        albedo_fraction=s.number("albedo_fraction", 0.0, 1.0, default=0.3),
        albedo_sigma=s.number("albedo_sigma", 1e-6, 1.0, default=0.1),
        albedo_correlation_s=s.number("albedo_correlation_s", 0.0, 1e7, default=1200.0),
        albedo_error_fraction=s.number("albedo_error_fraction", 0.0, 1.0, default=0.02),
    )
    s.finish()
    return spec


def _sighting_frames(data: dict, source: str) -> dict[str, SightingFrameSpec]:
    """The ``[sighting_frames.NAME]`` tables, checked."""
    tables = data.get("sighting_frames", {})
    if not isinstance(tables, dict):
        raise ConfigError(f"{source}: sighting_frames should be a table of frames")
    frames = {}
    for name, table in tables.items():
        if not isinstance(table, dict):
            raise ConfigError(
                f"{source}: sighting_frames.{name} should be a table ([sighting_frames.{name}])"
            )
        if not re.match(FRAME_NAME_PATTERN, name) or name in RESERVED_FRAME_NAMES:
            raise ConfigError(
                f"{source}: [sighting_frames.{name}]: a sighting frame's name is a lower-case "
                f"identifier of up to 32 characters other than {', '.join(RESERVED_FRAME_NAMES)}"
            )
        s = Section(data, f"sighting_frames.{name}", source)
        frames[name] = SightingFrameSpec(
            name=name,
            q_frame_body=_unit_quaternion(s, "q_frame_body"),
            alignment_prior_deg=s.number("alignment_prior_deg", 0.0, 30.0),
            noise_deg=s.number("noise_deg", 0.0, 10.0),
            field_of_view_half_deg=s.number("field_of_view_half_deg", 0.01, 60.0),
        )
        s.finish()
    if len(frames) > 255:
        raise ConfigError(f"{source}: {len(frames)} sighting frames; at most 255 are supported")
    return frames


def sighting_fields_of_view_deg(knowledge: Knowledge) -> dict[str, float]:
    """Each sighting frame's field-of-view half-width (deg) by name, as the telemetry reader
    checks the sightings against."""
    return {name: f.field_of_view_half_deg for name, f in knowledge.sighting_frames.items()}


_KNOWLEDGE_TABLES = {
    "gyro",
    "css",
    "sighting_frames.*",
    "spacecraft",
    "sun_sensor",
    "magnetometer",
    "magnetometer.calibration.fit",
    "horizon_sensor",
    "ground",
}


def load_knowledge(path: str | Path) -> Knowledge:
    """Read a spacecraft file (as ``simulate`` writes it): the ground's knowledge only. A
    truth table in it is refused, so no truth value can reach the estimator this way."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"the spacecraft file {path} does not exist")
    try:
        data = tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from exc
    if "truth" in data:
        raise ConfigError(
            f"{path} holds a [truth] table; a spacecraft file carries only what the ground knows"
        )
    check_tables(data, _KNOWLEDGE_TABLES, str(path))
    knowledge = read_knowledge(data, str(path))
    # The filter weights each measurement by its noise: a simulation may fly without noise,
    # but the ground must give every sensor it uses a positive one.
    for sensor, table, key, noise in (
        (knowledge.sun_sensor, "sun_sensor", "noise_deg", knowledge.sun_sensor.noise_deg),
        (knowledge.magnetometer, "magnetometer", "noise_nT", knowledge.magnetometer.noise_nT),
        (
            knowledge.horizon_sensor,
            "horizon_sensor",
            "timing_noise_s",
            knowledge.horizon_sensor.timing_noise_s,
        ),
        (knowledge.gyro, "gyro", "noise_rad_s", knowledge.gyro.noise_rad_s),
        (knowledge.css, "css", "noise_mA", knowledge.css.noise_mA),
    ):
        if sensor.available and not noise > 0.0:
            raise ConfigError(
                f"{path}: {table}.{key} = {noise!r}; the estimator needs a positive noise for "
                f"every sensor it uses (or {table}.available = false)"
            )
    for frame in knowledge.sighting_frames.values():
        if not frame.noise_deg > 0.0:
            raise ConfigError(
                f"{path}: sighting_frames.{frame.name}.noise_deg = {frame.noise_deg!r}; the "
                f"estimator needs a positive noise for every sighting frame"
            )
    return knowledge


def load_scenario(name_or_path: str | Path = DEFAULT_SCENARIO) -> Scenario:
    """Read and check a scenario (an embedded name such as ``alexis``, or a TOML file)."""
    data, source, text = read_scenario_toml(name_or_path)
    check_tables(data, _KNOWN_TABLES, source)
    head = Section(data, "scenario", source)
    name = head.text("name")
    description = head.text("description", default="")
    epoch = Time.from_utc(head.text("epoch_utc"))
    orbits = head.number("orbits", 0.01, 1000.0, default=2.0)
    # A resolved scenario (as simulate writes it) also fixes the seed and the duration.
    seed = head.number("seed", 0, 2**63 - 1, default=None, integer=True)
    duration_s = head.number("duration_s", 1.0, 40 * 86400.0, default=None)
    head.finish()

    s = Section(data, "orbit", source)
    orbit = OrbitSpec(
        satellite_number=s.number("satellite_number", 1, 99999, integer=True),
        international_designator=s.text("international_designator", default="00000A"),
        perigee_height_km=s.number("perigee_height_km", 150.0, 40000.0),
        apogee_height_km=s.number("apogee_height_km", 150.0, 40000.0),
        inclination_deg=s.number("inclination_deg", 0.0, 180.0),
        beta_deg=s.number("beta_deg", -90.0, 90.0),
        argument_of_perigee_deg=s.number("argument_of_perigee_deg", 0.0, 360.0, default=0.0),
        mean_anomaly_deg=s.number("mean_anomaly_deg", 0.0, 360.0, default=0.0),
        bstar_per_earth_radius=s.number("bstar_per_earth_radius", 0.0, 1.0, default=0.0),
        ground_along_track_error_km=s.number(
            "ground_along_track_error_km", -1000.0, 1000.0, default=0.0
        ),
    )
    s.finish()
    if orbit.apogee_height_km < orbit.perigee_height_km:
        raise ConfigError(
            f"{source}: orbit.apogee_height_km = {orbit.apogee_height_km} is below "
            f"orbit.perigee_height_km = {orbit.perigee_height_km}"
        )

    knowledge = read_knowledge(data, source, name)
    spacecraft, sun_sensor = knowledge.spacecraft, knowledge.sun_sensor
    magnetometer, horizon, ground = (
        knowledge.magnetometer,
        knowledge.horizon_sensor,
        knowledge.ground,
    )
    coils = tuple(_coil_segments(data.get("coils", []), source))
    dropouts = tuple(_dropouts(data.get("dropouts", []), source))

    t = Section(data, "truth.spacecraft", source)
    inertia_error = t.number("inertia_error_fraction", 0.0, 0.5)
    tumble = t.vector("initial_rate_body_deg_s", low=-3600.0, high=3600.0, default=None)
    # A tumble has no spin axis: the spin's keys are then not read.
    spin_default = ... if tumble is None else 0.0
    spin_period = t.number("spin_period_s", 1.0, 10000.0, default=spin_default)
    sun_offset = t.number("spin_axis_sun_offset_deg", 0.0, 90.0, default=spin_default)
    nutation = t.number("nutation_half_cone_deg", 0.0, 45.0, default=spin_default)
    nutation_axis = t.text("nutation_axis", "principal_axis", choices=NUTATION_AXES)
    t.finish()
    if tumble is not None and any(
        key in data["truth"]["spacecraft"]
        for key in ("spin_period_s", "spin_axis_sun_offset_deg", "nutation_half_cone_deg")
    ):
        raise ConfigError(
            f"{source}: truth.spacecraft.initial_rate_body_deg_s (a tumble) and the spin's "
            f"keys exclude each other"
        )
    gyro_truth = css_truth = None
    if "gyro" in data.get("truth", {}):
        t = Section(data, "truth.gyro", source)
        gyro_truth = GyroTruthSpec(
            bias_rad_s=t.vector("bias_rad_s", low=-1.0, high=1.0),
            bias_random_walk_rad_s_per_sqrt_s=t.number(
                "bias_random_walk_rad_s_per_sqrt_s", 0.0, 1e-2
            ),
            scale_error_fraction=t.number("scale_error_fraction", 0.0, 0.5),
            misalignment_deg=t.number("misalignment_deg", 0.0, 30.0),
        )
        t.finish()
    if "css" in data.get("truth", {}):
        t = Section(data, "truth.css", source)
        css_truth = CssTruthSpec(
            scale_error_fraction=t.number("scale_error_fraction", 0.0, 1.0),
            offset_mA=t.number("offset_mA", 0.0, 1e5),
            albedo_fraction=t.number("albedo_fraction", 0.0, 1.0),
        )
        t.finish()
    if knowledge.gyro.available and gyro_truth is None:
        raise ConfigError(f"{source}: a scenario that flies a gyro needs a [truth.gyro] table")
    if knowledge.css.available and css_truth is None:
        raise ConfigError(f"{source}: a scenario that flies photodiodes needs a [truth.css] table")
    t = Section(data, "truth.torques", source)
    torques = dict(
        gravity_gradient=t.flag("gravity_gradient", default=True),
        eddy_factor_N_m_s_T2=t.number("eddy_factor_N_m_s_T2", 0.0, 1e8),
        residual_dipole_body_A_m2=t.vector("residual_dipole_body_A_m2", low=-100, high=100),
        drag_coefficient=t.number("drag_coefficient", 0.0, 10.0),
        drag_area_m2=t.number("drag_area_m2", 0.0, 100.0),
        centre_of_pressure_body_m=t.vector("centre_of_pressure_body_m", low=-10, high=10),
        srp_windmill_torque_N_m=t.number("srp_windmill_torque_N_m", -1e-3, 1e-3),
    )
    t.finish()
    t = Section(data, "truth.sun_sensor", source)
    sun_misalignment = t.number("misalignment_deg", 0.0, 10.0)
    t.finish()
    t = Section(data, "truth.magnetometer", source)
    mag_truth = dict(
        mag_bias_nT=t.vector("bias_nT", low=-1e5, high=1e5),
        mag_misalignment_deg=t.number("misalignment_deg", 0.0, 10.0),
        field_error_rms_nT=t.number("field_error_rms_nT", 0.0, 1e4),
        field_error_correlation_s=t.number("field_error_correlation_s", 1.0, 1e6),
    )
    t.finish()
    t = Section(data, "truth.horizon_sensor", source)
    hor_truth = dict(
        hor_misalignment_deg=t.number("misalignment_deg", 0.0, 10.0),
        co2_height_latitude_variation_km=t.number("co2_height_latitude_variation_km", 0.0, 50.0),
        hor_trigger_delay_s=t.number("trigger_delay_s", -1.0, 1.0, default=0.0),
    )
    t.finish()
    knowledge_sensors = {"sun": sun_sensor, "mag": magnetometer, "horizon": horizon}
    sighting_truth = _sighting_truth(data, source, knowledge.sighting_frames)
    faults = tuple(
        _faults(data.get("truth", {}).get("faults", []), source, knowledge_sensors, coils)
    )
    truth = TruthSpec(
        inertia_error_fraction=inertia_error,
        spin_period_s=spin_period,
        spin_axis_sun_offset_deg=sun_offset,
        nutation_half_cone_deg=nutation,
        nutation_axis=nutation_axis,
        sun_misalignment_deg=sun_misalignment,
        **torques,
        **mag_truth,
        **hor_truth,
        faults=faults,
        initial_rate_body_rad_s=None if tumble is None else np.radians(tumble),
        gyro=gyro_truth,
        css=css_truth,
        **sighting_truth,
    )
    return Scenario(
        name=name,
        description=description,
        epoch=epoch,
        orbits=orbits,
        seed=seed,
        duration_s=duration_s,
        orbit=orbit,
        spacecraft=spacecraft,
        sun_sensor=sun_sensor,
        magnetometer=magnetometer,
        horizon_sensor=horizon,
        coils=coils,
        dropouts=dropouts,
        ground=ground,
        truth=truth,
        source=source,
        text=text,
        gyro=knowledge.gyro,
        css=knowledge.css,
        propagation=knowledge.propagation,
        sighting_frames=knowledge.sighting_frames,
    )


def _sighting_truth(data: dict, source: str, frames: dict) -> dict:
    """``[truth.sightings]`` (the catalogue's magnitude limit) and each frame's
    ``[truth.sighting_frames.NAME]`` (its mounting error), for the declared frames only."""
    t = Section(data, "truth.sightings", source, required=False)
    limit = t.number("magnitude_limit", -2.0, 8.0, default=6.0)
    t.finish()
    tables = data.get("truth", {}).get("sighting_frames", {})
    if not isinstance(tables, dict):
        raise ConfigError(f"{source}: truth.sighting_frames should be a table of frames")
    unknown = sorted(set(tables) - set(frames))
    if unknown:
        raise ConfigError(
            f"{source}: [truth.sighting_frames.{unknown[0]}] names no [sighting_frames] table"
        )
    misalignment = {}
    for name in frames:
        t = Section(data, f"truth.sighting_frames.{name}", source, required=False)
        misalignment[name] = t.number("misalignment_deg", 0.0, 10.0, default=0.0)
        t.finish()
    return {"sighting_misalignment_deg": misalignment, "sighting_magnitude_limit": limit}


def _array_of_tables(value, name: str, source: str) -> list[Section]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ConfigError(f"{source}: {name} should be an array of tables ([[{name}]])")
    return [Section({name: v}, name, source) for v in value]


def _coil_segments(value, source: str):
    for s in _array_of_tables(value, "coils", source):
        start = s.number("start_s", 0.0)
        stop = s.number("stop_s", 0.0)
        dipole = s.vector("dipole_body_A_m2", low=-1000.0, high=1000.0)
        s.finish()
        if stop <= start:
            raise ConfigError(f"{source}: coils segment stop_s = {stop} is not after {start}")
        yield CoilSegment(start, stop, dipole)


def _dropouts(value, source: str):
    for s in _array_of_tables(value, "dropouts", source):
        sensor = s.text("sensor", choices=("sun", "mag", "horizon"))
        start = s.number("start_s", 0.0)
        stop = s.number("stop_s", 0.0)
        s.finish()
        if stop <= start:
            raise ConfigError(f"{source}: dropouts stop_s = {stop} is not after {start}")
        yield Dropout(sensor, start, stop)


_SENSOR_NAMES = {"sun": "sun sensor", "mag": "magnetometer", "horizon": "horizon sensor"}


def _faults(value, source: str, sensors: dict, coils: tuple[CoilSegment, ...]):
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ConfigError(f"{source}: truth.faults should be an array of tables ([[truth.faults]])")
    for index, table in enumerate(value):
        label = f"truth.faults[{index}]"
        s = Section({"truth": {f"faults[{index}]": table}}, label, source)
        kind = s.text("kind", choices=tuple(FAULT_KINDS))
        sensor, rate_key, size_keys = FAULT_KINDS[kind]
        if "time_s" in s.values:
            if rate_key is None:
                raise ConfigError(
                    f"{source}: {label}.time_s: a {kind} fault lasts over a span; give "
                    f"start_s and stop_s"
                )
            if "start_s" in s.values or "stop_s" in s.values:
                raise ConfigError(
                    f"{source}: {label} gives both time_s and a span; give one of them"
                )
            start = stop = s.number("time_s", 0.0)
            rate = None
        else:
            start = s.number("start_s", 0.0)
            stop = s.number("stop_s", 0.0)
            if stop <= start:
                raise ConfigError(
                    f"{source}: {label}.stop_s = {stop!r} is not after its start_s = {start!r}"
                )
            rate = None if rate_key is None else s.number(rate_key, *_FAULT_RATES[rate_key])
        size = {}
        for key, (reader, *arguments) in size_keys.items():
            if reader == "number":
                size[key] = s.number(key, *arguments)
            elif reader == "vector":
                size[key] = s.vector(key, low=arguments[0], high=arguments[1])
            else:
                size[key] = s.text(key, choices=arguments[0])
        s.finish()
        if kind == "time_jump" and size["offset_s"] == 0.0:
            raise ConfigError(f"{source}: {label}.offset_s = 0.0 would move no time tag")
        if sensor is not None and not sensors[sensor].available:
            raise ConfigError(
                f"{source}: {label}.kind = {kind!r} acts on the {_SENSOR_NAMES[sensor]}, "
                f"which the scenario does not fly"
            )
        if kind == "mag_coil_offset" and not any(
            c.start_s < stop and c.stop_s > start and np.any(c.dipole_body_A_m2 != 0) for c in coils
        ):
            raise ConfigError(
                f"{source}: {label} (mag_coil_offset): no [[coils]] segment drives a dipole "
                f"within its span {start:g} .. {stop:g} s"
            )
        yield Fault(index, kind, start, stop, "time_s" in table, rate, size)
