"""Attitude-independent magnetometer calibration: bias, scale and non-orthogonality from the
magnitude of the measured field against the model's along the orbit.

The measurement model (Alonso & Shuster, "Complete linear attitude-independent magnetometer
calibration", J. Astronaut. Sci. 50(4), 2002), in the sensor's axes:

    B_raw = (I + D)^-1 (B_true + b) + n,        n ~ N(0, sigma^2 I),

so the calibrated reading is ``B_cal = (I + D) B_raw - b``. ``D`` is symmetric: its diagonal
holds the scale-factor errors, its off-diagonal elements the axes' non-orthogonality (the
angle between raw axes i and j differs from 90 deg by about ``-2 D_ij`` rad). The orthogonal
part of the sensor's error is a rotation; the field's magnitude cannot see it, and the filter
estimates it as the magnetometer misalignment.

Without the attitude only ``|B_true| = |H|`` is known, ``H`` the model field (IGRF-14) at the
spacecraft. With ``c = (I + D) b`` and ``E = 2 D + D^2`` the effective measurement

    z_k = |B_k|^2 - |H_k|^2 = 2 B_k.c - B_k' E B_k - |b|^2 + v_k

is linear in ``(c, E)`` but for the constant ``|b|^2``. The noise ``v_k = 2 h_k.e_k + |e_k|^2``
(``e_k = (I + D) n_k``, ``h_k`` the true field in sensor axes) has mean ``mu_k = tr S`` and
variance ``sigma_k^2 = 4 h_k' S h_k + 2 tr S^2``, ``S = sigma^2 (I + D)^2``.

TWOSTEP (Alonso & Shuster, "TWOSTEP: a fast robust algorithm for attitude-independent
magnetometer-bias determination", J. Astronaut. Sci. 50(4), 2002), extended to ``D`` as in the
complete calibration:

1. the centred step: subtracting the weighted means of ``z_k`` and of the coefficients removes
   ``|b|^2``, and weighted least squares gives ``(c, E)`` in closed form; then
   ``I + D = sqrt(I + E)`` (the symmetric root) and ``b = (I + D)^-1 c``;
2. Gauss-Newton on the whole (uncentred) cost ``sum (z_k - model_k - mu_k)^2 / sigma_k^2``,
   here in ``(b, D)`` directly, from the first step's estimate; the weights are recomputed
   from each iterate.

The covariance is the inverse of the Fisher information at the solution, scaled up by the
residuals' chi-square per degree of freedom when that exceeds 1 (the noise then was larger
than stated, or not white). Observability: the information matrix, scaled to unit diagonal
(so that its condition does not depend on units), must be well conditioned, or the fit stops
with a :class:`CalibrationError` that names the weakest combination of parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from attrecon.errors import CalibrationError

#: A raw magnetometer reading whose |B| falls outside this range [nT] is corrupt, not a
#: measurement (the default's top, 100 000 nT, is twice the strongest field in low orbit).
DEFAULT_RAW_FIELD_RANGE_NT = (0.0, 1.0e5)
#: The parameters in the order of the covariance: the bias, then D's six elements.
PARAMETER_NAMES = ("b_x", "b_y", "b_z", "d_xx", "d_yy", "d_zz", "d_xy", "d_xz", "d_yz")
_D_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
#: How many parameters each model fits: the bias alone; the bias and D's diagonal (scale
#: factors); the bias and all of D.
MODELS = {"bias": 3, "diagonal": 6, "full": 9}

#: Beyond this condition number of the unit-diagonal information matrix the normal equations
#: have lost ten of their sixteen digits: the data do not determine the combination.
MAX_CONDITION_NUMBER = 1.0e10
#: ``auto`` keeps a model whose every D element is known to this (1-sigma, scaled by the
#: residuals): a D element known worse than 1 % leaves more than 1 % of the field unknown in
#: a calibrated component, half the 2 % the calibrated magnitude should reach.
D_SIGMA_LIMIT = 0.01
#: Gauss-Newton stops when a step would lower the chi-square by less than this (the step is
#: then below 1e-8 of the parameters' sigmas), or when the step is below PRECISION_STEP of the
#: parameters' natural sizes (the readings' rms magnitude for the bias, 1 for D): the limit of
#: double precision, which noise-free data reach first.
CONVERGED_CHI2_DECREASE = 1.0e-16
PRECISION_STEP = 1.0e-12
MAX_ITERATIONS = 50
#: A combination is named in the report when its weight in the weakest direction is this large.
NAMED_WEIGHT = 0.2


@dataclass(frozen=True)
class MagnetometerCalibration:
    """``B_cal = (I + D) B_raw - b`` in the sensor's axes."""

    bias_nT: np.ndarray
    d: np.ndarray
    model: str = "full"

    def apply(self, b_raw_nT: np.ndarray) -> np.ndarray:
        """Calibrated readings, shape (N, 3), from raw readings (N, 3) [nT]."""
        # D is symmetric: rows times (I + D) are (I + D) times the columns.
        return np.asarray(b_raw_nT, float) @ (np.eye(3) + self.d) - self.bias_nT


@dataclass(frozen=True)
class CalibrationFit:
    """A fitted calibration with its covariance and residual statistics."""

    calibration: MagnetometerCalibration
    #: Covariance of the fitted parameters (PARAMETER_NAMES[:n]); scaled by ``variance_factor``
    #: when that exceeds 1.
    covariance: np.ndarray
    noise_nT: float
    iterations: int
    #: Chi-square of the normalized residuals per degree of freedom.
    variance_factor: float
    #: Of the information matrix scaled to unit diagonal.
    condition_number: float
    weakest_combination: str
    #: Per reading: |B_cal| - |H| [nT], and the residual of z over its sigma.
    magnitude_residual_nT: np.ndarray
    normalized_residual: np.ndarray
    field_magnitude_nT: np.ndarray
    raw_magnitude_nT: np.ndarray
    #: Why this model was chosen (auto) or that it was asked for.
    reason: str = ""

    @property
    def model(self) -> str:
        return self.calibration.model

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return PARAMETER_NAMES[: MODELS[self.model]]

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def bias_sigma_nT(self) -> np.ndarray:
        return self.sigma[:3]

    @property
    def d_sigma(self) -> np.ndarray:
        """Sigmas of D's elements as a symmetric 3 x 3 array (0 where not fitted)."""
        return _d_matrix(self.sigma[3:])

    @property
    def rms_residual_nT(self) -> float:
        return float(np.sqrt(np.mean(self.magnitude_residual_nT**2)))

    @property
    def raw_rms_residual_fraction(self) -> float:
        """The rms of ``(|B_raw| - |H|) / |H|``: the readings before calibration."""
        return float(np.sqrt(np.mean((self.raw_magnitude_nT / self.field_magnitude_nT - 1.0) ** 2)))

    @property
    def rms_residual_fraction(self) -> float:
        """The rms of ``(|B_cal| - |H|) / |H|``."""
        return float(np.sqrt(np.mean((self.magnitude_residual_nT / self.field_magnitude_nT) ** 2)))


def _d_matrix(elements) -> np.ndarray:
    """D from its elements in PARAMETER_NAMES order (fewer than six: the rest zero)."""
    d = np.zeros((3, 3))
    for value, (i, j) in zip(elements, _D_INDEX, strict=False):
        d[i, j] = d[j, i] = value
    return d


def _d_columns(b_raw: np.ndarray, left: np.ndarray, right: np.ndarray, count: int) -> np.ndarray:
    """Columns ``d(left' (I + D) right) / dD_e`` summed symmetrically: ``left_i right_i`` for a
    diagonal element, ``left_i right_j + left_j right_i`` for an off-diagonal one."""
    columns = np.empty((len(b_raw), count))
    for e, (i, j) in enumerate(_D_INDEX[:count]):
        columns[:, e] = (
            left[:, i] * right[:, i]
            if i == j
            else left[:, i] * right[:, j] + left[:, j] * right[:, i]
        )
    return columns


def _scaled_condition(information: np.ndarray, names) -> tuple[float, str, float]:
    """Condition number of the information scaled to unit diagonal, the weakest combination
    (in units of each parameter's own sigma) and how much that combination's sigma exceeds
    what its parameters would have alone."""
    diagonal = np.diag(information)
    if np.any(~np.isfinite(diagonal)) or np.any(diagonal <= 0.0):
        blind = [n for n, v in zip(names, diagonal, strict=True) if not v > 0.0]
        return np.inf, f"{', '.join(blind)} (no information at all)", np.inf
    scale = 1.0 / np.sqrt(diagonal)
    values, vectors = np.linalg.eigh(information * np.outer(scale, scale))
    smallest = max(values[0], 0.0)
    condition = np.inf if smallest == 0.0 else float(values[-1] / smallest)
    weakest = vectors[:, 0] * np.sign(vectors[np.argmax(np.abs(vectors[:, 0])), 0])
    order = np.argsort(-np.abs(weakest))
    terms = [f"{weakest[i]:+.2f} {names[i]}" for i in order if abs(weakest[i]) >= NAMED_WEIGHT]
    inflation = np.inf if smallest == 0.0 else float(1.0 / np.sqrt(smallest))
    return condition, " ".join(terms).lstrip("+"), inflation


def _check_observable(information: np.ndarray, model: str, step: str) -> tuple[float, str]:
    names = PARAMETER_NAMES[: MODELS[model]]
    condition, weakest, inflation = _scaled_condition(information, names)
    if not condition <= MAX_CONDITION_NUMBER:
        raise CalibrationError(
            f"the data cannot determine the {len(names)} parameters of the {model} model "
            f"({step}: the information matrix's condition number is {condition:.2e}, more than "
            f"{MAX_CONDITION_NUMBER:.0e}; the weakest combination is {weakest}, in units of "
            f"each parameter's own sigma); more varied field directions are needed, or a model "
            f"with fewer parameters"
        )
    return condition, f"{weakest} (sigma {inflation:.3g} times its parts' own)"


def _noise_moments(sigma_nT: float, scale: np.ndarray, j_nT: np.ndarray):
    """Mean and variance of v_k, with ``e = (I + D) n``: ``S = sigma^2 (I + D)^2``."""
    s = sigma_nT**2 * scale @ scale
    mean = np.trace(s)
    variance = 4.0 * np.einsum("ni,ij,nj->n", j_nT, s, j_nT) + 2.0 * np.trace(s @ s)
    return mean, variance


def _centred_step(b_raw, h2, sigma_nT: float, model: str) -> tuple[np.ndarray, np.ndarray]:
    """The first step: (b, D) from the centred linear problem in (c, E)."""
    n_d = MODELS[model] - 3
    z = np.einsum("ni,ni->n", b_raw, b_raw) - h2
    # Before D is known, the true field's magnitude |H| stands for |(I + D) h|.
    variance = 4.0 * sigma_nT**2 * h2 + 6.0 * sigma_nT**4
    weight = 1.0 / variance
    # B' E B: B_i^2 for a diagonal element of E, 2 B_i B_j for an off-diagonal one.
    coefficients = np.column_stack([2.0 * b_raw, -_d_columns(b_raw, b_raw, b_raw, n_d)])
    # The noise's mean is the same for every reading here, so centring removes it as well.
    mean_weight = weight / weight.sum()
    z_centred = z - mean_weight @ z
    coefficients_centred = coefficients - mean_weight @ coefficients
    information = coefficients_centred.T @ (coefficients_centred * weight[:, None])
    _check_observable(information, model, "centred first step")
    theta = np.linalg.solve(information, coefficients_centred.T @ (z_centred * weight))
    c = theta[:3]
    e = _d_matrix(theta[3:])
    values, vectors = np.linalg.eigh(np.eye(3) + e)
    if np.any(values <= 0.0):
        raise CalibrationError(
            f"the data cannot determine the {model} model: the centred first step gives an "
            f"(I + D)^2 that is not positive definite (eigenvalues "
            f"{', '.join(f'{v:.3g}' for v in values)}); try a model with fewer parameters"
        )
    scale = (vectors * np.sqrt(values)) @ vectors.T
    return np.linalg.solve(scale, c), scale - np.eye(3)


def _linearized(x, b_raw, h2, sigma_nT: float, model: str):
    """Residuals of z, their variances and the Jacobian at the parameters x."""
    n_d = MODELS[model] - 3
    bias = x[:3]
    scale = np.eye(3) + _d_matrix(x[3:])
    j = b_raw @ scale - bias
    mean, variance = _noise_moments(sigma_nT, scale, j)
    residual = np.einsum("ni,ni->n", j, j) - h2 - mean
    # d|J|^2/db = -2 J; d|J|^2/dD_e = 2 (J_i B_j + J_j B_i) (J_i B_i on the diagonal).
    jacobian = np.column_stack([-2.0 * j, 2.0 * _d_columns(b_raw, j, b_raw, n_d)])
    return residual, variance, jacobian, j


def fit_calibration(
    b_raw_nT, field_magnitude_nT, noise_nT: float, model: str = "full", reason: str = ""
) -> CalibrationFit:
    """Fit one model (``bias``, ``diagonal`` or ``full``) to raw readings (N, 3) [nT] and the
    model field's magnitude at the same times (N,) [nT]; ``noise_nT`` is the reading's 1-sigma
    noise per axis."""
    if model not in MODELS:
        raise CalibrationError(f"unknown calibration model {model!r}; one of {', '.join(MODELS)}")
    b_raw = np.asarray(b_raw_nT, float)
    h = np.asarray(field_magnitude_nT, float)
    if b_raw.ndim != 2 or b_raw.shape[1] != 3 or h.shape != (len(b_raw),):
        raise CalibrationError(
            f"expected readings of shape (N, 3) and N field magnitudes, got {b_raw.shape} and "
            f"{h.shape}"
        )
    if not (np.all(np.isfinite(b_raw)) and np.all(np.isfinite(h)) and np.all(h > 0)):
        raise CalibrationError("the readings and field magnitudes must be finite, |H| positive")
    if not (np.isfinite(noise_nT) and noise_nT > 0.0):
        raise CalibrationError(f"the noise must be a positive number of nT, got {noise_nT}")
    count = MODELS[model]
    if len(b_raw) <= count:
        raise CalibrationError(
            f"{len(b_raw)} readings cannot determine the {count} parameters of the {model} "
            f"model; more than {count} are needed"
        )
    h2 = h**2
    bias, d = _centred_step(b_raw, h2, noise_nT, model)
    x = np.concatenate([bias, [d[i, j] for i, j in _D_INDEX[: count - 3]]])
    natural_size = np.concatenate(
        [np.full(3, np.sqrt(np.mean(np.sum(b_raw**2, axis=1)))), np.ones(count - 3)]
    )
    for iteration in range(1, MAX_ITERATIONS + 1):
        residual, variance, jacobian, _ = _linearized(x, b_raw, h2, noise_nT, model)
        information = jacobian.T @ (jacobian / variance[:, None])
        _check_observable(information, model, f"Gauss-Newton iteration {iteration}")
        step = -np.linalg.solve(information, jacobian.T @ (residual / variance))
        x = x + step
        if step @ information @ step < CONVERGED_CHI2_DECREASE or np.all(
            np.abs(step) <= PRECISION_STEP * natural_size
        ):
            break
    else:
        raise CalibrationError(
            f"the {model} model's Gauss-Newton iterations did not converge in {MAX_ITERATIONS}"
        )
    residual, variance, jacobian, j = _linearized(x, b_raw, h2, noise_nT, model)
    information = jacobian.T @ (jacobian / variance[:, None])
    condition, weakest = _check_observable(information, model, "at the solution")
    normalized = residual / np.sqrt(variance)
    variance_factor = float(normalized @ normalized / (len(b_raw) - count))
    covariance = np.linalg.inv(information) * max(1.0, variance_factor)
    return CalibrationFit(
        calibration=MagnetometerCalibration(x[:3].copy(), _d_matrix(x[3:]), model),
        covariance=covariance,
        noise_nT=float(noise_nT),
        iterations=iteration,
        variance_factor=variance_factor,
        condition_number=condition,
        weakest_combination=weakest,
        magnitude_residual_nT=np.linalg.norm(j, axis=1) - h,
        normalized_residual=normalized,
        field_magnitude_nT=h,
        raw_magnitude_nT=np.linalg.norm(b_raw, axis=1),
        reason=reason or f"the {model} model was asked for",
    )


def calibrate(b_raw_nT, field_magnitude_nT, noise_nT: float, model: str = "auto") -> CalibrationFit:
    """As :func:`fit_calibration`; ``auto`` fits the full model and falls back to the diagonal
    one, then to the bias alone, while the data do not determine D's elements to
    :data:`D_SIGMA_LIMIT` (or cannot determine the model at all). The fit's ``reason`` says
    which model was kept and why."""
    if model != "auto":
        return fit_calibration(b_raw_nT, field_magnitude_nT, noise_nT, model)
    notes = []
    for candidate in ("full", "diagonal", "bias"):
        try:
            fit = fit_calibration(b_raw_nT, field_magnitude_nT, noise_nT, candidate)
        except CalibrationError as exc:
            notes.append(f"{candidate}: {exc}")
            continue
        worst = float(np.max(fit.sigma[3:])) if candidate != "bias" else 0.0
        if worst <= D_SIGMA_LIMIT:
            kept = (
                f"{candidate}: kept, every D element known to {worst:.2g} or better (limit "
                f"{D_SIGMA_LIMIT:g})"
                if candidate != "bias"
                else "bias: kept, the bias alone"
            )
            return replace(fit, reason="; ".join([*notes, kept]))
        index = 3 + int(np.argmax(fit.sigma[3:]))
        notes.append(
            f"{candidate}: {fit.parameter_names[index]} has sigma {worst:.2g}, more than "
            f"{D_SIGMA_LIMIT:g}"
        )
    raise CalibrationError("no calibration model is determined by the data: " + "; ".join(notes))


def model_field_magnitude_nT(orbit, times) -> np.ndarray:
    """|IGRF-14| [nT] at the spacecraft along ``orbit`` (anything with ``state_gcrs``) at
    ``times`` (a :class:`~attrecon.times.Time` array)."""
    from attrecon import frames
    from attrecon.environment import magfield

    r_gcrs, _ = orbit.state_gcrs(times)
    r_itrs = np.einsum("nij,nj->ni", frames.gcrs_to_itrs_matrix(times), r_gcrs)
    return np.linalg.norm(magfield.field_itrs_nT(r_itrs, times.decimal_year()), axis=1)


# --------------------------------------------------------------------------------------------
# The calibration file


def _number(value: float, digits: int) -> str:
    if not np.isfinite(value):
        raise CalibrationError(f"cannot write the non-finite value {value} into the calibration")
    text = f"{float(value):.{digits}g}"
    # TOML floats need a point or an exponent.
    return text if any(c in text for c in ".e") else text + ".0"


def _vector(values, digits: int) -> str:
    return "[" + ", ".join(_number(v, digits) for v in values) + "]"


def _matrix(values, digits: int) -> str:
    rows = ",\n".join(f"    {_vector(row, digits)}" for row in values)
    return "[\n" + rows + ",\n]"


def _string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'


#: Digits of the applied values (far below their sigmas) and of the sigmas and statistics.
VALUE_DIGITS = 10
SIGMA_DIGITS = 3


def calibration_toml(fit: CalibrationFit, provenance: dict[str, str | list[str]]) -> str:
    """The calibration as a TOML fragment of the spacecraft file: its ``[magnetometer.
    calibration]`` table (what reconstitution applies, with sigmas) and that table's ``fit``
    table (how it was found). ``provenance`` holds strings (or lists of strings) for the fit
    table: ``telemetry``, ``orbit``, ``span_utc``, ``software``."""
    c = fit.calibration
    normalized = fit.normalized_residual
    lines = [
        "# Magnetometer calibration (attrecon calibrate-mag), sensor axes:",
        "#     B = (I + D) B_raw - b",
        "# b the bias [nT], D symmetric: scale-factor errors on the diagonal, non-orthogonality",
        "# off it (axes i and j are 90 deg - 2 D_ij rad apart); docs/models/mag-calibration.md.",
        "# Append this file to the spacecraft file: reconstitute then applies it to the raw",
        "# readings, and the filter estimates what remains of the bias and misalignment.",
        "",
        "[magnetometer.calibration]",
        f"model = {_string(c.model)}",
        f"bias_nT = {_vector(c.bias_nT, VALUE_DIGITS)}",
        f"bias_sigma_nT = {_vector(fit.bias_sigma_nT, SIGMA_DIGITS)}",
        f"d = {_matrix(c.d, VALUE_DIGITS)}",
        f"d_sigma = {_matrix(fit.d_sigma, SIGMA_DIGITS)}",
        "",
        "[magnetometer.calibration.fit]",
    ]
    for key in ("software", "telemetry", "orbit"):
        if key in provenance:
            lines.append(f"{key} = {_string(str(provenance[key]))}")
    if "span_utc" in provenance:
        lines.append("span_utc = [" + ", ".join(_string(s) for s in provenance["span_utc"]) + "]")
    statistics = [
        ("field_model", _string("IGRF-14")),
        ("readings", str(len(normalized))),
        ("noise_nT", _number(fit.noise_nT, SIGMA_DIGITS)),
        ("iterations", str(fit.iterations)),
        ("rms_residual_nT", _number(fit.rms_residual_nT, SIGMA_DIGITS)),
        ("rms_residual_percent", _number(100.0 * fit.rms_residual_fraction, SIGMA_DIGITS)),
        ("raw_rms_residual_percent", _number(100.0 * fit.raw_rms_residual_fraction, SIGMA_DIGITS)),
        ("normalized_residual_rms", _number(np.sqrt(np.mean(normalized**2)), SIGMA_DIGITS)),
        ("normalized_residual_max", _number(np.max(np.abs(normalized)), SIGMA_DIGITS)),
        ("readings_beyond_3_sigma", str(int(np.sum(np.abs(normalized) > 3.0)))),
        ("variance_factor", _number(fit.variance_factor, SIGMA_DIGITS)),
        ("condition_number", _number(fit.condition_number, SIGMA_DIGITS)),
        ("weakest_combination", _string(fit.weakest_combination)),
        ("reason", _string(fit.reason)),
    ]
    lines += [f"{key} = {value}" for key, value in statistics]
    return "\n".join(lines) + "\n"


#: The keys of the fit table: what calibrate-mag writes, read back as a record only.
FIT_KEYS = (
    "software",
    "telemetry",
    "orbit",
    "span_utc",
    "field_model",
    "readings",
    "noise_nT",
    "iterations",
    "rms_residual_nT",
    "rms_residual_percent",
    "raw_rms_residual_percent",
    "normalized_residual_rms",
    "normalized_residual_max",
    "readings_beyond_3_sigma",
    "variance_factor",
    "condition_number",
    "weakest_combination",
    "reason",
)
