"""The solution folder that ``attrecon reconstitute`` writes, and its reader.

Files (docs/products.md): ``attitude.csv`` / ``attitude.parquet`` (per output epoch: time,
``q_body_gcrs``, ``omega_body_rad_s`` and their 1-sigma), ``parameters.csv`` (the other states
with 1-sigma), ``residuals.csv`` (every measurement's record) and ``summary.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pa_parquet

from attrecon.errors import AttreconError
from attrecon.estimation.layout import (
    DX_B_ERR,
    DX_B_MAG,
    DX_CO2_HEIGHT,
    DX_D_INERTIA,
    DX_K_E,
    DX_N_D,
    DX_OMEGA,
    DX_THETA,
    DX_THETA_HOR,
    DX_THETA_MAG,
    DX_THETA_SUN,
    ERROR_NAMES,
    INERTIA_ELEMENTS,
    X_B_ERR,
    X_B_MAG,
    X_CO2_HEIGHT,
    X_D_INERTIA,
    X_K_E,
    X_N_D,
    X_OMEGA,
    X_Q,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.textfiles import read_text
from attrecon.times import Time

AXES = "xyz"
#: The solution folder keeps the inputs it was made from under these names.
ORBIT_COPY = "input_orbit"
SPACECRAFT_COPY = "input_spacecraft.toml"
ATTITUDE_COLUMNS = (
    "time_utc",
    "t_s",
    *(f"q_{a}_body_gcrs" for a in "wxyz"),
    *(f"omega_{a}_body_rad_s" for a in AXES),
    *(f"sigma_att_{a}_body_deg" for a in AXES),
    *(f"sigma_omega_{a}_body_rad_s" for a in AXES),
)


def read_table(path: Path, columns: dict | None = None) -> dict[str, np.ndarray]:
    """A CSV or Parquet table as a dict of numpy arrays (strings stay strings). With
    ``columns`` (name: Arrow type), only those are read, a missing one is an error naming it,
    and a CSV file is read as a stream: neither the other columns nor the whole file's text
    are held (a month's truth.csv, 1.8 GB, is read in 0.3 GB instead of 2.8)."""
    if not path.is_file():
        raise AttreconError(f"{path} does not exist")
    if columns is not None:
        header = (
            pa_parquet.read_schema(path).names if path.suffix == ".parquet" else _csv_header(path)
        )
        missing = [name for name in columns if name not in header]
        if missing:
            raise AttreconError(f"{path} has no column {missing[0]}")
    try:
        if path.suffix == ".parquet":
            table = pa_parquet.read_table(path, columns=None if columns is None else list(columns))
        elif columns is None:
            table = pa_csv.read_csv(path)
        else:
            options = pa_csv.ConvertOptions(include_columns=list(columns), column_types=columns)
            with pa_csv.open_csv(path, convert_options=options) as reader:
                table = reader.read_all()
    except (pa.ArrowInvalid, OSError) as exc:
        raise AttreconError(f"{path} is not a readable table: {exc}") from exc
    return {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}


def _csv_header(path: Path) -> list[str]:
    with path.open("rb") as handle:
        line = handle.readline()
    try:
        return line.decode("utf-8").rstrip("\r\n").split(",")
    except UnicodeDecodeError as exc:
        raise AttreconError(f"{path} is not a readable table: its header is not UTF-8") from exc


@dataclass(frozen=True)
class Solution:
    """A reconstituted attitude history, as read back from its folder."""

    folder: Path
    epoch: Time
    t_s: np.ndarray
    q_body_gcrs: np.ndarray
    omega_body_rad_s: np.ndarray
    sigma_att_body_deg: np.ndarray
    sigma_omega_body_rad_s: np.ndarray
    parameters: dict[str, np.ndarray]
    summary: dict

    @property
    def times(self) -> Time:
        return self.epoch + self.t_s

    def attitude_at(self, times: Time):
        """``(q_body_gcrs (N, 4), omega_body_rad_s (N, 3), sigma_att_body_deg (N, 3))`` at any
        ``times`` inside the span, propagated from the epoch at or before each (as
        ``attrecon attitude-at``)."""
        from attrecon.products.attitude_at import attitude_at

        return attitude_at(self, times)

    @classmethod
    def load(cls, folder: str | Path, attitude_file: str = "attitude.csv") -> Solution:
        folder = Path(folder)
        if not folder.is_dir():
            raise AttreconError(f"the solution folder {folder} does not exist")
        summary_path = folder / "summary.json"
        if not summary_path.is_file():
            raise AttreconError(f"{folder} holds no summary.json: not a solution folder")
        summary = json.loads(read_text(summary_path))
        att = read_table(folder / attitude_file)
        missing = [c for c in ATTITUDE_COLUMNS if c not in att]
        if missing:
            raise AttreconError(f"{folder / attitude_file} has no column {missing[0]}")
        parameters = read_table(folder / "parameters.csv")
        return cls(
            folder=folder,
            epoch=Time.from_utc(summary["epoch_utc"]),
            t_s=att["t_s"].astype(float),
            q_body_gcrs=np.column_stack([att[f"q_{a}_body_gcrs"] for a in "wxyz"]),
            omega_body_rad_s=np.column_stack([att[f"omega_{a}_body_rad_s"] for a in AXES]),
            sigma_att_body_deg=np.column_stack([att[f"sigma_att_{a}_body_deg"] for a in AXES]),
            sigma_omega_body_rad_s=np.column_stack(
                [att[f"sigma_omega_{a}_body_rad_s"] for a in AXES]
            ),
            parameters=parameters,
            summary=summary,
        )


def spans_without_solution_s(summary: dict) -> list[tuple[float, float]]:
    """``(from, to)`` in seconds since the arc's epoch of every span the products hold no
    solution for: a segment lost from its own first fix, up to the restart's fix
    (``summary.json: fault_handling.restarts``)."""
    return [
        (entry["lost_start"]["t_s"], entry["t_s"])
        for entry in summary.get("fault_handling", {}).get("restarts", [])
        if entry.get("lost_from_start")
    ]


def segment_starts(t_s: np.ndarray, summary: dict) -> tuple[int, ...]:
    """The first output epoch of each stretch the spans without a solution leave (0 first)."""
    starts = {0}
    for _, to_s in spans_without_solution_s(summary):
        first = int(np.searchsorted(t_s, to_s - 1e-9))
        if 0 < first < len(t_s):
            starts.add(first)
    return tuple(sorted(starts))


# --------------------------------------------------------------------------------------------
# Writing

#: Each error state's column stem, unit and scale from the core's unit, by the core's name.
_ERROR_COLUMNS = {
    **{f"omega_{a}_body_rad_s": (f"omega_{a}_body", "rad_s", 1.0) for a in AXES},
    **{f"theta_{a}_body_rad": (f"att_{a}_body", "deg", np.degrees(1.0)) for a in AXES},
    **{f"n_d_{a}_body_N_m": (f"n_d_{a}_body", "N_m", 1.0) for a in AXES},
    "k_e_N_m_s_T2": ("k_e", "N_m_s_T2", 1.0),
    **{
        f"d_inertia_{e}_body_kg_m2": (f"d_inertia_{e}_body", "kg_m2", 1.0) for e in INERTIA_ELEMENTS
    },
    **{f"b_err_{a}_gcrs_nT": (f"field_error_{a}_gcrs", "nT", 1.0) for a in AXES},
    **{f"theta_{a}_mag_rad": (f"mag_misalignment_{a}", "deg", np.degrees(1.0)) for a in AXES},
    **{f"b_mag_{a}_nT": (f"b_mag_{a}", "nT", 1.0) for a in AXES},
    **{f"theta_{a}_sun_rad": (f"sun_misalignment_{a}", "deg", np.degrees(1.0)) for a in AXES},
    **{f"theta_{a}_hor_rad": (f"hor_misalignment_{a}", "deg", np.degrees(1.0)) for a in AXES},
    "co2_height_bias_km": ("co2_height_bias", "km", 1.0),
    "co2_height_latitude_km": ("co2_height_latitude", "km", 1.0),
}
#: The error states in the core's order: (column stem, unit, scale from the core's unit).
ERROR_STATES = tuple(_ERROR_COLUMNS[name] for name in ERROR_NAMES)


def attitude_columns(time_utc, t_s, x, sigma) -> dict[str, np.ndarray]:
    """The attitude table: time (ISO strings), q_body_gcrs (w >= 0), the rate, and their
    1-sigma."""
    q = x[:, X_Q]
    q = np.where(q[:, :1] < 0.0, -q, q)
    columns = {"time_utc": time_utc, "t_s": t_s}
    for i, a in enumerate("wxyz"):
        columns[f"q_{a}_body_gcrs"] = q[:, i]
    for i, a in enumerate(AXES):
        columns[f"omega_{a}_body_rad_s"] = x[:, X_OMEGA][:, i]
    for i, a in enumerate(AXES):
        columns[f"sigma_att_{a}_body_deg"] = np.degrees(sigma[:, DX_THETA][:, i])
    for i, a in enumerate(AXES):
        columns[f"sigma_omega_{a}_body_rad_s"] = sigma[:, DX_OMEGA][:, i]
    return columns


def parameter_rows(t_s: np.ndarray, step_s: float) -> np.ndarray:
    """The output epochs that ``parameters.csv`` keeps: the first, the first at or after each
    multiple of ``step_s`` (seconds since the arc's epoch) and the last, whose values are the
    run's final estimates. The calibration states drift over hours; a row per second would
    make the table a day's largest file (120 MB) without telling more."""
    if len(t_s) == 0:
        return np.zeros(0, dtype=np.int64)
    marks = np.arange(np.ceil(t_s[0] / step_s - 1e-9), np.floor(t_s[-1] / step_s + 1e-9) + 1)
    rows = np.searchsorted(t_s, marks * step_s - 1e-6)
    return np.unique(np.concatenate(([0], rows[rows < len(t_s)], [len(t_s) - 1])))


def parameter_columns(time_utc, t_s, x, sigma) -> dict[str, np.ndarray]:
    """The non-attitude states and their 1-sigma: disturbance torque, eddy factor, the three
    misalignments (quaternion and rotation vector in degrees), the magnetometer bias, the
    field model's error and the CO2 horizon's height profile."""
    from attrecon.rotations import rotation_vector

    columns = {"time_utc": time_utc, "t_s": t_s}
    for i, a in enumerate(AXES):
        columns[f"n_d_{a}_body_N_m"] = x[:, X_N_D][:, i]
    columns["k_e_N_m_s_T2"] = x[:, X_K_E]
    for i, e in enumerate(INERTIA_ELEMENTS):
        columns[f"d_inertia_{e}_body_kg_m2"] = x[:, X_D_INERTIA][:, i]
    for sensor, block in (("mag", X_Q_MAG), ("sun", X_Q_SUN), ("hor", X_Q_HOR)):
        dq = x[:, block]
        for i, a in enumerate("wxyz"):
            columns[f"dq_{a}_{sensor}"] = dq[:, i]
        angles = np.degrees(rotation_vector(dq))
        for i, a in enumerate(AXES):
            columns[f"{sensor}_misalignment_{a}_deg"] = angles[:, i]
        if sensor == "mag":
            for i, a in enumerate(AXES):
                columns[f"b_mag_{a}_nT"] = x[:, X_B_MAG][:, i]
    for i, a in enumerate(AXES):
        columns[f"field_error_{a}_gcrs_nT"] = x[:, X_B_ERR][:, i]
    columns["co2_height_bias_km"] = x[:, X_CO2_HEIGHT][:, 0]
    columns["co2_height_latitude_km"] = x[:, X_CO2_HEIGHT][:, 1]
    for k, (stem, unit, scale) in enumerate(ERROR_STATES):
        if stem.startswith(("omega_", "att_")):
            continue
        columns[f"sigma_{stem}_{unit}"] = sigma[:, k] * scale
    return columns


def final_estimates(x_last, sigma_last) -> dict:
    """Every state element at the end, with 1-sigma (quaternions: the
    rotation-error sigma about each axis, in degrees)."""
    deg = np.degrees(1.0)

    def entry(value, sig, unit):
        return {
            "value": np.asarray(value, float).tolist(),
            "sigma": np.asarray(sig, float).tolist(),
            "unit": unit,
        }

    q = x_last[X_Q] if x_last[X_Q][0] >= 0 else -x_last[X_Q]
    return {
        "omega_body_rad_s": entry(x_last[X_OMEGA], sigma_last[DX_OMEGA], "rad/s"),
        "q_body_gcrs": entry(q, sigma_last[DX_THETA] * deg, "sigma in deg about body x, y, z"),
        "n_d_body_N_m": entry(x_last[X_N_D], sigma_last[DX_N_D], "N m"),
        "k_e_N_m_s_T2": {
            "value": float(x_last[X_K_E]),
            "sigma": float(sigma_last[DX_K_E]),
            "unit": "N m s/T^2",
        },
        "d_inertia_body_kg_m2": entry(
            x_last[X_D_INERTIA], sigma_last[DX_D_INERTIA], "kg m^2, xx yy zz xy xz yz"
        ),
        "dq_mag": entry(x_last[X_Q_MAG], sigma_last[DX_THETA_MAG] * deg, "sigma in deg"),
        "b_mag_nT": entry(x_last[X_B_MAG], sigma_last[DX_B_MAG], "nT"),
        "dq_sun": entry(x_last[X_Q_SUN], sigma_last[DX_THETA_SUN] * deg, "sigma in deg"),
        "dq_hor": entry(x_last[X_Q_HOR], sigma_last[DX_THETA_HOR] * deg, "sigma in deg"),
        "field_error_gcrs_nT": entry(x_last[X_B_ERR], sigma_last[DX_B_ERR], "nT"),
        "co2_height_km": entry(
            x_last[X_CO2_HEIGHT],
            sigma_last[DX_CO2_HEIGHT],
            "km: bias, and the amplitude of cos 2(latitude) at the tangent point",
        ),
    }
