"""``attrecon calibrate-mag``: the raw magnetometer readings of a telemetry file fitted against
IGRF-14 along the orbit (the fit itself is :mod:`attrecon.calibration.magnetometer`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attrecon.calibration.magnetometer import (
    _D_INDEX,
    DEFAULT_RAW_FIELD_RANGE_NT,
    MODELS,
    PARAMETER_NAMES,
    CalibrationFit,
    calibrate,
    model_field_magnitude_nT,
)
from attrecon.errors import AttreconError, CalibrationError
from attrecon.orbit import load_orbit
from attrecon.scenario import load_knowledge
from attrecon.telemetry import read_telemetry


@dataclass(frozen=True)
class CalibrationRun:
    fit: CalibrationFit
    times: object
    raw_nT: np.ndarray
    rejected: dict

    def summary_lines(self) -> list[str]:
        f, c = self.fit, self.fit.calibration
        lines = [
            f"readings  {len(self.raw_nT)} magnetometer readings, "
            f"{self.times[0].utc_iso(0)} .. {self.times[-1].utc_iso(0)}",
            *(f"dropped   {n} telemetry rows: {reason}" for reason, n in self.rejected.items()),
            f"model     {c.model} ({f.reason})",
            "bias      "
            + ", ".join(
                f"{v:.1f} ± {s:.1f}" for v, s in zip(c.bias_nT, f.bias_sigma_nT, strict=True)
            )
            + " nT",
        ]
        if c.model != "bias":
            names = PARAMETER_NAMES[3 : MODELS[c.model]]
            values = [c.d[i, j] for i, j in _D_INDEX[: len(names)]]
            lines.append(
                "D         "
                + ", ".join(
                    f"{n[2:]} {v:+.5f} ± {s:.5f}"
                    for n, v, s in zip(names, values, f.sigma[3:], strict=True)
                )
            )
        lines += [
            f"residual  |B| rms {f.rms_residual_nT:.1f} nT = {100 * f.rms_residual_fraction:.2f} % "
            f"of |B| (raw readings {100 * f.raw_rms_residual_fraction:.1f} %); normalized rms "
            f"{np.sqrt(np.mean(f.normalized_residual**2)):.2f}, "
            f"{int(np.sum(np.abs(f.normalized_residual) > 3.0))} beyond 3 sigma",
            f"geometry  condition number {f.condition_number:.3g}; weakest combination "
            f"{f.weakest_combination}",
        ]
        return lines


def residual_columns(run: CalibrationRun) -> dict[str, np.ndarray]:
    """Per reading: the raw, calibrated and model |B| and the residuals."""
    f = run.fit
    return {
        "time_utc": np.asarray(run.times.utc_iso(6)),
        "raw_magnitude_nT": f.raw_magnitude_nT,
        "calibrated_magnitude_nT": f.field_magnitude_nT + f.magnitude_residual_nT,
        "model_magnitude_nT": f.field_magnitude_nT,
        "magnitude_residual_nT": f.magnitude_residual_nT,
        "normalized_residual": f.normalized_residual,
    }


def calibrate_telemetry(
    telemetry_path,
    orbit_path,
    spacecraft_path=None,
    noise_nT: float | None = None,
    model: str = "auto",
) -> CalibrationRun:
    """Read the raw magnetometer readings of a telemetry file and fit the calibration against
    IGRF-14 along the orbit. The spacecraft file (default: ``spacecraft.toml`` beside the
    telemetry, when there is one) gives the raw readings' plausible range and, unless
    ``noise_nT`` is given, the noise: ``sqrt(noise_nT^2 + quantization_nT^2 / 12)``. A
    calibration already in it is not applied: the fit is of the raw readings."""
    telemetry_path = Path(telemetry_path)
    if spacecraft_path is None and (telemetry_path.parent / "spacecraft.toml").is_file():
        spacecraft_path = telemetry_path.parent / "spacecraft.toml"
    knowledge = load_knowledge(spacecraft_path) if spacecraft_path is not None else None
    if noise_nT is None:
        if knowledge is None:
            raise AttreconError(
                f"no spacecraft file beside {telemetry_path} to give the magnetometer's noise; "
                f"pass --noise-nT or --spacecraft"
            )
        mag = knowledge.magnetometer
        noise_nT = float(np.hypot(mag.noise_nT, mag.quantization_nT / np.sqrt(12.0)))
    raw_range = (
        knowledge.magnetometer.raw_field_range_nT if knowledge else DEFAULT_RAW_FIELD_RANGE_NT
    )
    if not Path(orbit_path).is_file():
        raise AttreconError(f"the orbit file {orbit_path} does not exist")
    telemetry = read_telemetry(telemetry_path, raw_field_range_nT=raw_range)
    if len(telemetry.mag_time) == 0:
        raise CalibrationError(f"{telemetry_path} holds no usable magnetometer reading")
    orbit = load_orbit(orbit_path)
    field = model_field_magnitude_nT(orbit, telemetry.mag_time)
    fit = calibrate(telemetry.mag_sensor_nT, field, noise_nT, model)
    return CalibrationRun(
        fit, telemetry.mag_time, telemetry.mag_sensor_nT, dict(telemetry.rejected)
    )
