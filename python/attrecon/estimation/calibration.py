"""The constant parameters' information carried from arc to arc.

A calibration is what an arc's data (and everything before it) say about the parameters that do
not change, or change only over weeks: the eddy-current factor, the inertia error, the three
sensors' misalignments, the magnetometer's bias and the CO2 horizon's profile. It is kept as a
Gaussian in *parameter space* ``p`` (21 numbers: the error states' names, rotations as rotation
vectors of the misalignment quaternions, the rest as they are), as its mean and the upper
triangular square root of its information ``R`` (``Λ = RᵀR``). Rotation vectors make the
parameters additive, so the information of separate arcs adds; the filter's rotation errors
are the same to first order in the misalignments (below 1e-4 relative at 1 deg).

- **Out of an arc** (:func:`from_run`): the final filter information about all 33 error states,
  the dynamic ones (rate, attitude, torque, field error) marginalized out by a QR of the
  reordered columns; the mean is the final reference, into which the filter folds every update.
- **Into the next arc** (:func:`prior_from`): the constants' block of the prior replaced by the
  calibration, aged over the time between the arcs: each group may drift as a random walk
  (the spacecraft file's ``calibration_*_drift_*_per_sqrt_day`` keys, 0 by default: constants).
- **Leave-one-out** (:func:`leave_one_out`): every arc's own contribution is its posterior
  information less the prior it started from (both in parameter space). The prior to rerun an
  arc with is the forward information up to it combined with the backward information from the
  arcs after it, each aged to the arc: all the other arcs, its own not twice. Without drift
  this is exactly the total less the arc's own contribution; it is exact for constants because
  each arc's data enter the filter's information once, additively, and the dynamic states that
  also depend on them are marginalized out arc by arc (the linearization about each arc's
  reference is the only approximation, as in the filter itself).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from attrecon.errors import AttreconError
from attrecon.estimation.layout import (
    DX_B_MAG,
    DX_CO2_HEIGHT,
    DX_D_INERTIA,
    DX_K_E,
    DX_THETA_HOR,
    DX_THETA_MAG,
    DX_THETA_SUN,
    ERROR_NAMES,
    X_B_MAG,
    X_CO2_HEIGHT,
    X_D_INERTIA,
    X_K_E,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.rotations import from_rotation_vector, rotation_vector
from attrecon.scenario import Knowledge
from attrecon.times import Time

FORMAT = "attrecon calibration 1"


def _indices(part) -> list[int]:
    return [part] if isinstance(part, int) else list(range(part.start, part.stop))


#: The constant parameters' error-state indices, in parameter-space order.
CONSTANT_INDICES = np.array(
    [
        i
        for part in (
            DX_K_E,
            DX_D_INERTIA,
            DX_THETA_MAG,
            DX_B_MAG,
            DX_THETA_SUN,
            DX_THETA_HOR,
            DX_CO2_HEIGHT,
        )
        for i in _indices(part)
    ]
)
PARAMETER_NAMES: tuple[str, ...] = tuple(ERROR_NAMES[i] for i in CONSTANT_INDICES)
#: The groups of parameter space: (name, slice, the [ground] drift key, its unit's scale to the
#: parameter's unit). Each group drifts as a random walk between arcs.
_P = {name: i for i, name in enumerate(PARAMETER_NAMES)}


def _group(first: str, count: int) -> slice:
    return slice(_P[first], _P[first] + count)


DRIFT_GROUPS = (
    ("eddy_factor", _group("k_e_N_m_s_T2", 1), "calibration_eddy_factor_drift_per_sqrt_day", 1.0),
    (
        "inertia",
        _group("d_inertia_xx_body_kg_m2", 6),
        "calibration_inertia_drift_kg_m2_per_sqrt_day",
        1.0,
    ),
    (
        "mag_misalignment",
        _group("theta_x_mag_rad", 3),
        "calibration_misalignment_drift_deg_per_sqrt_day",
        np.radians(1.0),
    ),
    ("mag_bias", _group("b_mag_x_nT", 3), "calibration_mag_bias_drift_nT_per_sqrt_day", 1.0),
    (
        "sun_misalignment",
        _group("theta_x_sun_rad", 3),
        "calibration_misalignment_drift_deg_per_sqrt_day",
        np.radians(1.0),
    ),
    (
        "hor_misalignment",
        _group("theta_x_hor_rad", 3),
        "calibration_misalignment_drift_deg_per_sqrt_day",
        np.radians(1.0),
    ),
    (
        "co2_height",
        _group("co2_height_bias_km", 2),
        "calibration_co2_height_drift_km_per_sqrt_day",
        1.0,
    ),
)


def parameters_of(x: np.ndarray) -> np.ndarray:
    """The parameter-space vector of a reference state (37,)."""
    return np.concatenate(
        [
            [x[X_K_E]],
            x[X_D_INERTIA],
            rotation_vector(x[X_Q_MAG]),
            x[X_B_MAG],
            rotation_vector(x[X_Q_SUN]),
            rotation_vector(x[X_Q_HOR]),
            x[X_CO2_HEIGHT],
        ]
    )


def _set_parameters(x: np.ndarray, p: np.ndarray) -> None:
    x[X_K_E] = p[_P["k_e_N_m_s_T2"]]
    x[X_D_INERTIA] = p[_group("d_inertia_xx_body_kg_m2", 6)]
    x[X_Q_MAG] = from_rotation_vector(p[_group("theta_x_mag_rad", 3)])
    x[X_B_MAG] = p[_group("b_mag_x_nT", 3)]
    x[X_Q_SUN] = from_rotation_vector(p[_group("theta_x_sun_rad", 3)])
    x[X_Q_HOR] = from_rotation_vector(p[_group("theta_x_hor_rad", 3)])
    x[X_CO2_HEIGHT] = p[_group("co2_height_bias_km", 2)]


def spacecraft_fingerprint(knowledge: Knowledge) -> str:
    """What identifies the spacecraft a calibration belongs to: its name, nominal inertia and
    nominal sensor mountings (a calibration is about deviations from those)."""
    nominal = {
        "name": knowledge.name,
        "inertia_kg_m2": np.asarray(knowledge.spacecraft.inertia_kg_m2, float).round(12).tolist(),
        "q_sun_body": np.asarray(knowledge.sun_sensor.q_sensor_body, float).round(12).tolist(),
        "q_mag_body": np.asarray(knowledge.magnetometer.q_sensor_body, float).round(12).tolist(),
        "los_hor_body": np.asarray(knowledge.horizon_sensor.line_of_sight_body, float)
        .round(12)
        .tolist(),
    }
    return hashlib.sha256(json.dumps(nominal, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Gaussian:
    """A Gaussian in parameter space by its mean and the upper-triangular square root of its
    information (zero rows where nothing is known)."""

    mean: np.ndarray
    sqrt_information: np.ndarray

    @property
    def information(self) -> np.ndarray:
        return self.sqrt_information.T @ self.sqrt_information

    @classmethod
    def from_information(
        cls, information: np.ndarray, vector: np.ndarray, scale: np.ndarray
    ) -> Gaussian:
        """From ``Λ`` and ``η = Λ p̂`` (``Λ`` positive definite), solved in the units ``scale``
        (the parameters' prior sigmas: a pinned parameter's information is 1e18 where a free
        one's is 1e-8, too far apart for one unscaled factorization)."""
        normalized = _symmetric(scale[:, None] * information * scale[None, :])
        try:
            factor = np.linalg.cholesky(normalized).T
        except np.linalg.LinAlgError as exc:
            raise AttreconError(
                "the constants' combined information is not positive definite: the calibrations "
                "combined contradict each other"
            ) from exc
        mean = scale * np.linalg.solve(normalized, scale * vector)
        return cls(mean, factor / scale[None, :])

    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(np.linalg.inv(self.information)))

    def aged(self, days: float, drift_per_sqrt_day: np.ndarray) -> Gaussian:
        """The same parameters ``days`` later, each having walked with the given spectral
        density: ``Λ' = Λ (I + Q Λ)⁻¹``, which holds for a singular ``Λ`` too."""
        q = np.diag(np.asarray(drift_per_sqrt_day, float) ** 2 * abs(days))
        if not np.any(q):
            return self
        information = self.information
        aged = information @ np.linalg.inv(np.eye(len(q)) + q @ information)
        return Gaussian(self.mean, np.linalg.cholesky(_symmetric(aged)).T)


def _symmetric(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + a.T)


@dataclass(frozen=True)
class Calibration:
    """An arc's calibration: the posterior over the constants at the arc's end, the prior it
    started from (for leave-one-out), and where it came from."""

    spacecraft: str
    fingerprint: str
    span_utc: tuple[str, str]
    posterior: Gaussian
    prior: Gaussian
    provenance: dict = field(default_factory=dict)
    #: The body's phase sigma about the spin axis at the arc's end in the run that wrote it
    #: (its ``summary.json: body_phase.sigma_deg``): what the carried knowledge gives the
    #: attitude the data cannot see. None when not known.
    body_phase_sigma_deg: float | None = None

    @property
    def end(self) -> Time:
        return Time.from_utc(self.span_utc[1])

    @property
    def start(self) -> Time:
        return Time.from_utc(self.span_utc[0])

    def summary(self) -> dict:
        sigma = self.posterior.sigma()
        return {
            name: {"value": float(v), "sigma": float(s), "unit": _unit(name)}
            for name, v, s in zip(PARAMETER_NAMES, self.posterior.mean, sigma, strict=True)
        }


def _unit(name: str) -> str:
    return name.rsplit("_", 1)[-1] if not name.endswith("kg_m2") else "kg m^2"


def drift_per_sqrt_day(knowledge: Knowledge) -> np.ndarray:
    """Each parameter's random-walk density between arcs, from the spacecraft file."""
    drift = np.zeros(len(PARAMETER_NAMES))
    for _, part, key, scale in DRIFT_GROUPS:
        drift[part] = knowledge.ground.calibration_drift[key] * scale
    return drift


def constants_prior(x0: np.ndarray, r0: np.ndarray) -> Gaussian:
    """The constants' prior of a start made without a calibration: the prior's constant block
    (the a-priori information is diagonal, so the block is the marginal)."""
    block = r0[np.ix_(CONSTANT_INDICES, CONSTANT_INDICES)]
    return Gaussian(parameters_of(x0), np.linalg.qr(block, mode="r"))


def prior_from(
    calibration: Calibration, x0: np.ndarray, r0: np.ndarray, knowledge: Knowledge, start: Time
) -> tuple[np.ndarray, np.ndarray, Gaussian]:
    """The start's reference state and square-root information with the constants taken from
    ``calibration``, aged from its end to ``start``; the aged constants' Gaussian too."""
    check_compatible(calibration, knowledge)
    days = (start - calibration.end) / 86400.0
    if days < -1e-6:
        raise AttreconError(
            f"the calibration ends at {calibration.span_utc[1]}, after this arc starts "
            f"({start.utc_iso(3)}); carry a calibration forward in time (or use a "
            f"leave-one-out prior)"
        )
    aged = calibration.posterior.aged(days, drift_per_sqrt_day(knowledge))
    x = np.array(x0, float)
    _set_parameters(x, aged.mean)
    r = np.array(r0, float)
    r[:, CONSTANT_INDICES] = 0.0
    r[CONSTANT_INDICES, :] = 0.0
    r[np.ix_(CONSTANT_INDICES, CONSTANT_INDICES)] = aged.sqrt_information
    return x, r, aged


def check_compatible(calibration: Calibration, knowledge: Knowledge) -> None:
    if calibration.fingerprint != spacecraft_fingerprint(knowledge):
        raise AttreconError(
            f"the calibration is of the spacecraft {calibration.spacecraft!r} with other nominal "
            f"values than this spacecraft file's ({knowledge.name!r}): a calibration is about "
            "deviations from one spacecraft's nominal inertia and mountings"
        )


def from_run(
    final_x: np.ndarray,
    final_r: np.ndarray,
    prior: Gaussian,
    knowledge: Knowledge,
    span_utc: tuple[str, str],
    provenance: dict,
) -> Calibration:
    """The constants' marginal at the arc's end from the filter's final reference and
    square-root information (33, 33), the dynamic states marginalized out."""
    dynamic = np.setdiff1d(np.arange(final_r.shape[1]), CONSTANT_INDICES)
    reordered = final_r[:, np.concatenate([dynamic, CONSTANT_INDICES])]
    r = np.linalg.qr(reordered, mode="r")
    n = len(dynamic)
    block = r[n:, n:]
    # A QR's diagonal may come out negative; the information is the same either way.
    block = block * np.sign(np.where(np.diag(block) == 0, 1.0, np.diag(block)))[:, None]
    posterior = Gaussian(parameters_of(final_x), block)
    return Calibration(
        knowledge.name,
        spacecraft_fingerprint(knowledge),
        span_utc,
        posterior,
        prior,
        provenance,
    )


def leave_one_out(calibrations: list[Calibration], knowledge: Knowledge) -> list[Gaussian]:
    """For each arc (in time order, each the posterior of a forward pass that carried the
    previous one's), the prior that holds every other arc's information and the first prior:
    the forward information into the arc combined with the backward information of the arcs
    after it, both aged to the arc."""
    drift = drift_per_sqrt_day(knowledge)
    n = len(PARAMETER_NAMES)
    scale = 1.0 / np.sqrt(np.diag(calibrations[0].prior.information))
    own = []
    for c in calibrations:
        contribution = c.posterior.information - c.prior.information
        vector = c.posterior.information @ c.posterior.mean - c.prior.information @ c.prior.mean
        own.append(_without_losses(contribution, vector, c.posterior.mean, scale))
    priors = []
    for k, c in enumerate(calibrations):
        information = c.prior.information.copy()
        vector = c.prior.information @ c.prior.mean
        # The later arcs' own information, carried back to arc k through the drift.
        back_information, back_vector = np.zeros((n, n)), np.zeros(n)
        for j in range(len(calibrations) - 1, k, -1):
            back_information = back_information + own[j][0]
            back_vector = back_vector + own[j][1]
            days = (calibrations[j].start - calibrations[j - 1].end) / 86400.0
            back_information, back_vector = _aged_information(
                back_information, back_vector, days, drift
            )
        priors.append(
            Gaussian.from_information(information + back_information, vector + back_vector, scale)
        )
    return priors


def _without_losses(contribution, vector, mean, scale) -> tuple[np.ndarray, np.ndarray]:
    """An arc's own information (its posterior's less its prior's) without the directions in
    which it is negative. The fold's relabeled reset turns information between the constants
    and the attitude along the body's unseen rotation (design §40), so the constants' marginal
    can end an arc knowing less than it began of what the arc had no data for (a day without
    the Sun: the sun sensor's misalignment); no data take knowledge away, and those directions
    are left out, with the matching part of ``Λ p̂`` (taken at the posterior's mean). Judged in
    the prior's units ``scale``."""
    scaled = _symmetric(scale[:, None] * contribution * scale[None, :])
    values, vectors = np.linalg.eigh(scaled)
    lost = values < 0.0
    if not lost.any():
        return contribution, vector
    dropped = (vectors[:, lost] * values[lost]) @ vectors[:, lost].T
    dropped = dropped / scale[:, None] / scale[None, :]
    return contribution - dropped, vector - dropped @ mean


def _aged_information(information, vector, days: float, drift) -> tuple[np.ndarray, np.ndarray]:
    q = np.diag(np.asarray(drift) ** 2 * abs(days))
    if not np.any(q):
        return information, vector
    factor = np.linalg.inv(np.eye(len(q)) + information @ q)
    return factor @ information, factor @ vector


# --------------------------------------------------------------------------------------------
# The file


def write_calibration(path: str | Path, calibration: Calibration) -> None:
    from attrecon.io import atomic_path

    def gaussian(g: Gaussian) -> dict:
        return {"mean": g.mean.tolist(), "sqrt_information": g.sqrt_information.tolist()}

    document = {
        "format": FORMAT,
        "spacecraft": calibration.spacecraft,
        "spacecraft_fingerprint": calibration.fingerprint,
        "span_utc": list(calibration.span_utc),
        "parameter_names": list(PARAMETER_NAMES),
        "summary": calibration.summary(),
        "posterior": gaussian(calibration.posterior),
        "prior": gaussian(calibration.prior),
        "provenance": calibration.provenance,
        "body_phase_sigma_deg": calibration.body_phase_sigma_deg,
    }
    with atomic_path(Path(path)) as temporary:
        temporary.write_text(json.dumps(document, indent=1) + "\n")


def read_calibration(path: str | Path) -> Calibration:
    """A calibration file; anything else (another format, other parameter names, arrays of the
    wrong shape, non-finite numbers) is a clear error naming the file."""
    path = Path(path)
    try:
        document = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AttreconError(f"{path} is not a readable calibration file: {exc}") from exc
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise AttreconError(f"{path} is not an attrecon calibration file (format {FORMAT!r})")
    names = document.get("parameter_names")
    if names != list(PARAMETER_NAMES):
        raise AttreconError(
            f"{path} holds the parameters {names}; this version carries {list(PARAMETER_NAMES)}"
        )

    def gaussian(key: str) -> Gaussian:
        try:
            part = document[key]
            mean = np.asarray(part["mean"], float)
            r = np.asarray(part["sqrt_information"], float)
        except (KeyError, TypeError, ValueError) as exc:
            raise AttreconError(f"{path}: '{key}' is missing or not numbers ({exc})") from exc
        n = len(PARAMETER_NAMES)
        if (
            mean.shape != (n,)
            or r.shape != (n, n)
            or not (np.all(np.isfinite(mean)) and np.all(np.isfinite(r)))
        ):
            raise AttreconError(
                f"{path}: '{key}' must hold a mean of {n} finite numbers and a {n} x {n} "
                "square-root information"
            )
        return Gaussian(mean, r)

    try:
        span = tuple(str(s) for s in document["span_utc"])
        Time.from_utc(list(span))
        spacecraft = str(document["spacecraft"])
        fingerprint = str(document["spacecraft_fingerprint"])
    except (KeyError, TypeError, ValueError, AttreconError) as exc:
        raise AttreconError(f"{path}: the spacecraft or span is missing or malformed") from exc
    if len(span) != 2:
        raise AttreconError(f"{path}: span_utc must be [start, end]")
    phase_sigma = document.get("body_phase_sigma_deg")
    if phase_sigma is not None and not (
        isinstance(phase_sigma, (int, float)) and np.isfinite(phase_sigma) and phase_sigma >= 0
    ):
        raise AttreconError(f"{path}: body_phase_sigma_deg must be a sigma in degrees or null")
    return Calibration(
        spacecraft,
        fingerprint,
        span,
        gaussian("posterior"),
        gaussian("prior"),
        dict(document.get("provenance", {})),
        None if phase_sigma is None else float(phase_sigma),
    )
