"""The geomagnetic main field: IGRF-type spherical-harmonic models over arrays of points.

A :class:`FieldModel` holds Schmidt semi-normalised Gauss coefficients at a list of epochs and
interpolates them linearly in time (for IGRF-14 the last interval, 2025-2030, is the predicted
secular variation). Models are read from SHC files (:func:`load_shc`) or from the traditional
NOAA/IAGA ``g/h n m`` tables (:func:`load_noaa_table`); :func:`igrf14` is the bundled model.

Synthesis works in the geocentric spherical frame of ITRS: radius from the Earth's centre,
geocentric colatitude, east longitude. :func:`field_geocentric_nT` returns north, east and
down components there; :func:`field_itrs_nT` takes and returns Earth-fixed Cartesian vectors
and is what the environment table calls. :func:`igrf_ned_nT` is the user-facing function in
geodetic (WGS-84) coordinates and the geodetic north-east-down frame.

Only the internal (core) field is modelled; crustal anomalies and external (magnetospheric,
ionospheric) fields are not. See ``docs/models/magnetic-field.md``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property, lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from attrecon import _core
from attrecon.environment.earth import geodetic_to_itrs_km
from attrecon.errors import FieldModelError, FieldModelRangeError
from attrecon.times import Time, decimal_year_of_calendar

#: Reference radius of the IGRF potential [km] (the mean Earth radius the IGRF uses).
IGRF_REFERENCE_RADIUS_KM = 6371.2

# --------------------------------------------------------------------------------------------
# The model


@dataclass(frozen=True, eq=False)
class FieldModel:
    """A spherical-harmonic model of the internal field, piecewise linear in time.

    ``g_nT[k, n, m]`` and ``h_nT[k, n, m]`` are the Schmidt semi-normalised Gauss coefficients
    [nT] at ``epochs_yr[k]`` (decimal years); entries with ``m > n`` and ``h`` with ``m = 0``
    are zero, and the ``n = 0`` row is zero (no monopole). ``span_yr`` is the closed interval
    of dates the model may be evaluated at.
    """

    name: str
    epochs_yr: np.ndarray
    g_nT: np.ndarray
    h_nT: np.ndarray
    nmax: int
    span_yr: tuple[float, float]
    reference_radius_km: float = IGRF_REFERENCE_RADIUS_KM

    def __post_init__(self):
        epochs = np.array(self.epochs_yr, dtype=float)
        g = np.array(self.g_nT, dtype=float)
        h = np.array(self.h_nT, dtype=float)
        size = self.nmax + 1
        if epochs.ndim != 1 or len(epochs) < 2:
            raise FieldModelError(
                f"model {self.name}: expected a 1-D list of at least two epochs, got shape "
                f"{epochs.shape}"
            )
        if not np.all(np.isfinite(epochs)) or np.any(np.diff(epochs) <= 0.0):
            raise FieldModelError(
                f"model {self.name}: the epochs {epochs.tolist()} must be finite and strictly "
                f"increasing"
            )
        expected_shape = (len(epochs), size, size)
        if self.nmax < 1 or g.shape != expected_shape or h.shape != expected_shape:
            raise FieldModelError(
                f"model {self.name}: expected g and h of shape {expected_shape} for nmax "
                f"{self.nmax} and {len(epochs)} epochs, got {g.shape} and {h.shape}"
            )
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(h))):
            raise FieldModelError(f"model {self.name}: the coefficients must all be finite")
        upper = np.triu(np.ones((size, size), dtype=bool), k=1)
        if g[:, upper].any() or h[:, upper].any() or h[:, :, 0].any() or g[:, 0, 0].any():
            raise FieldModelError(
                f"model {self.name}: coefficients with m > n, h with m = 0 and g(0,0) must be zero"
            )
        start, end = (float(value) for value in self.span_yr)
        if not (epochs[0] <= start < end <= epochs[-1]):
            raise FieldModelError(
                f"model {self.name}: the valid span {start}-{end} must lie inside the epochs "
                f"{epochs[0]}-{epochs[-1]}"
            )
        if not (np.isfinite(self.reference_radius_km) and self.reference_radius_km > 0.0):
            raise FieldModelError(
                f"model {self.name}: the reference radius must be a positive number of km, got "
                f"{self.reference_radius_km}"
            )
        # Frozen in fact, not only in name: the arrays are shared by every caller.
        for array in (epochs, g, h):
            array.setflags(write=False)
        object.__setattr__(self, "epochs_yr", epochs)
        object.__setattr__(self, "g_nT", g)
        object.__setattr__(self, "h_nT", h)
        object.__setattr__(self, "span_yr", (start, end))

    @cached_property
    def _packed_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Start values and slopes [nT/yr] of each interval, in the packed (n, m <= n) layout
        of shape (L, K-1) the synthesis gathers from (half the size of the square arrays)."""
        rows, cols = np.tril_indices(self.nmax + 1)
        span_yr = np.diff(self.epochs_yr)
        tables = []
        for coefficient in (self.g_nT, self.h_nT):
            packed = coefficient[:, rows, cols].T
            tables += [
                np.ascontiguousarray(packed[:, :-1]),
                np.ascontiguousarray(np.diff(packed, axis=1) / span_yr),
            ]
        return tuple(tables)

    def check_span(self, decimal_year) -> None:
        """Raise :class:`FieldModelRangeError` unless every date lies inside the span."""
        years = np.asarray(decimal_year, dtype=float)
        start, end = self.span_yr
        # Written so that NaN counts as outside.
        outside = ~((years >= start) & (years <= end))
        if outside.any():
            bad = np.ravel(years[outside] if years.ndim else years)
            more = f" (and {bad.size - 1} more)" if bad.size > 1 else ""
            raise FieldModelRangeError(
                f"the date {bad[0]:.6g} (decimal year){more} is outside the span of the "
                f"{self.name} field model, {start:.1f} to {end:.1f}"
            )

    def coefficients(self, decimal_year) -> tuple[np.ndarray, np.ndarray]:
        """Gauss coefficients g, h [nT] at each date, linearly interpolated between epochs.

        Returns arrays of shape ``decimal_year.shape + (nmax + 1, nmax + 1)``.
        """
        years = np.asarray(decimal_year, dtype=float)
        self.check_span(years)
        epochs = self.epochs_yr
        index = np.clip(np.searchsorted(epochs, years, side="right") - 1, 0, len(epochs) - 2)
        weight = ((years - epochs[index]) / (epochs[index + 1] - epochs[index]))[..., None, None]
        g = self.g_nT[index] + weight * (self.g_nT[index + 1] - self.g_nT[index])
        h = self.h_nT[index] + weight * (self.h_nT[index + 1] - self.h_nT[index])
        return g, h


# --------------------------------------------------------------------------------------------
# Readers


def _file_error(path: Path, line_number: int | None, message: str) -> FieldModelError:
    where = f"{path}, line {line_number}" if line_number is not None else f"{path}"
    return FieldModelError(f"{where}: {message}")


def _read_lines(path: Path) -> list[tuple[int, str]]:
    """The numbered lines that are neither blank nor '#' comments."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FieldModelError(f"cannot read the field-model file {path}: {exc}") from exc
    numbered = []
    for line_number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            numbered.append((line_number, stripped))
    return numbered


def _floats(path: Path, line_number: int, fields: list[str], what: str) -> list[float]:
    try:
        return [float(field) for field in fields]
    except ValueError as exc:
        raise _file_error(path, line_number, f"{what} must be numbers, got {fields}") from exc


def _ints(path: Path, line_number: int, fields: list[str], what: str) -> list[int]:
    try:
        return [int(field) for field in fields]
    except ValueError as exc:
        raise _file_error(path, line_number, f"{what} must be integers, got {fields}") from exc


def _check_increasing(path: Path, line_number: int, epochs: list[float]) -> None:
    if np.any(np.diff(epochs) <= 0.0):
        raise _file_error(path, line_number, f"the epochs {epochs} must be strictly increasing")


def _missing_coefficient(seen_g: set, seen_h: set, nmin: int, nmax: int) -> str | None:
    for n in range(nmin, nmax + 1):
        for m in range(n + 1):
            if (n, m) not in seen_g:
                return f"g({n},{m})"
            if m > 0 and (n, m) not in seen_h:
                return f"h({n},{m})"
    return None


def load_shc(path, name: str | None = None) -> FieldModel:
    """Read a piecewise-linear model in SHC layout.

    The layout: '#' comment lines; a header ``N_min N_max N_times spline_order N_step
    [start end]`` (``1 13 27 2 1 1900.0 2030.0`` for IGRF-14); a line of the ``N_times`` epochs;
    then one row ``n m v_1 .. v_N_times`` per coefficient in the order g(n,0), g(n,1), h(n,1),
    g(n,2), h(n,2), ... A row with negative m is h(n,|m|) (the convention of some SHC
    writers); with m > 0 the first row of a pair is g and the second h (the IGRF files).
    """
    path = Path(path)
    lines = _read_lines(path)
    if not lines:
        raise _file_error(path, None, "the file holds no SHC header or coefficients")
    header_line, header = lines[0][0], lines[0][1].split()
    layout = "'N_min N_max N_times spline_order N_step [start end]' (e.g. '1 13 27 2 1 1900 2030')"
    if len(header) not in (5, 7):
        raise _file_error(
            path, header_line, f"expected the SHC header {layout}, got {lines[0][1]!r}"
        )
    nmin, nmax, n_times, order, step = _ints(path, header_line, header[:5], "the header counts")
    if not (1 <= nmin <= nmax) or n_times < 2:
        raise _file_error(
            path,
            header_line,
            f"expected 1 <= N_min <= N_max and at least two epochs, got N_min {nmin}, N_max "
            f"{nmax}, N_times {n_times}",
        )
    if order != 2 or step != 1:
        raise _file_error(
            path,
            header_line,
            f"only piecewise-linear models (spline order 2, step 1) are supported, got order "
            f"{order} and step {step}",
        )
    if len(lines) < 2:
        raise _file_error(path, header_line, "the header is not followed by a line of epochs")
    epoch_line, epoch_text = lines[1]
    epochs = _floats(path, epoch_line, epoch_text.split(), "the epochs")
    if len(epochs) != n_times:
        raise _file_error(
            path,
            epoch_line,
            f"expected {n_times} epochs (N_times in the header), got {len(epochs)}",
        )
    _check_increasing(path, epoch_line, epochs)
    if len(header) == 7:
        span = tuple(_floats(path, header_line, header[5:], "the header's start and end"))
        if not (epochs[0] <= span[0] < span[1] <= epochs[-1]):
            raise _file_error(
                path,
                header_line,
                f"the span {span[0]}-{span[1]} in the header must lie inside the epochs "
                f"{epochs[0]}-{epochs[-1]}",
            )
    else:
        span = (epochs[0], epochs[-1])

    g = np.zeros((n_times, nmax + 1, nmax + 1))
    h = np.zeros_like(g)
    seen_g: set[tuple[int, int]] = set()
    seen_h: set[tuple[int, int]] = set()
    for line_number, text in lines[2:]:
        fields = text.split()
        if len(fields) != 2 + n_times:
            raise _file_error(
                path,
                line_number,
                f"expected a coefficient row 'n m' and {n_times} values, got {len(fields)} "
                f"fields: {text!r}",
            )
        n, m = _ints(path, line_number, fields[:2], "the degree and order")
        values = _floats(path, line_number, fields[2:], "the coefficients")
        if not (nmin <= n <= nmax and abs(m) <= n):
            raise _file_error(
                path,
                line_number,
                f"degree {n} and order {m} are outside 'N_min <= n <= N_max, |m| <= n' with "
                f"N_min {nmin} and N_max {nmax}",
            )
        key = (n, abs(m))
        if m >= 0 and key not in seen_g:
            seen_g.add(key)
            g[:, n, m] = values
        elif m != 0 and key not in seen_h:
            seen_h.add(key)
            h[:, n, abs(m)] = values
        else:
            raise _file_error(
                path, line_number, f"the coefficient n={n}, m={m} appears more than expected"
            )
    missing = _missing_coefficient(seen_g, seen_h, nmin, nmax)
    if missing is not None:
        raise _file_error(
            path,
            None,
            f"coefficient {missing} is missing; expected all g and h for degrees {nmin} to {nmax}",
        )
    return FieldModel(
        name=name or path.stem,
        epochs_yr=np.array(epochs),
        g_nT=g,
        h_nT=h,
        nmax=nmax,
        span_yr=span,
    )


_SV_LABEL = re.compile(r"^(\d{4})-(\d{2})$")


def load_noaa_table(path, name: str | None = None) -> FieldModel:
    """Read the traditional IGRF table (``igrf13coeffs.txt`` layout) as a :class:`FieldModel`.

    Columns: ``g/h n m``, one column per epoch, and last the secular variation [nT/yr] over the
    interval its heading names (``2020-25``). The model gets one more epoch at the end of that
    interval, the last epoch's coefficients plus the secular variation times its length, so
    that linear interpolation reproduces the official extrapolation.
    """
    path = Path(path)
    lines = _read_lines(path)
    epochs: list[float] | None = None
    sv_years = 0.0
    rows: list[tuple[int, str, int, int, list[float]]] = []
    for line_number, text in lines:
        fields = text.split()
        if epochs is None:
            if fields[0] == "c/s":
                continue  # the line naming each column IGRF, DGRF or SV
            if fields[:3] != ["g/h", "n", "m"] or len(fields) < 6:
                raise _file_error(
                    path,
                    line_number,
                    f"expected the column heading 'g/h n m <epochs> <SV interval>', got {text!r}",
                )
            epochs = _floats(path, line_number, fields[3:-1], "the epoch headings")
            _check_increasing(path, line_number, epochs)
            found = _SV_LABEL.match(fields[-1])
            last = round(epochs[-1])
            if not found or int(found.group(1)) != last:
                raise _file_error(
                    path,
                    line_number,
                    f"expected the last heading to name the secular-variation interval from "
                    f"the last epoch, such as '{last}-{(last + 5) % 100:02d}', got "
                    f"{fields[-1]!r}",
                )
            start = int(found.group(1))
            end = start - start % 100 + int(found.group(2))
            end += 100 if end <= start else 0
            sv_years = float(end - start)
            continue
        if len(fields) != 3 + len(epochs) + 1 or fields[0] not in ("g", "h"):
            raise _file_error(
                path,
                line_number,
                f"expected a row 'g|h n m' with {len(epochs)} values and the secular "
                f"variation, got {len(fields)} fields: {text!r}",
            )
        n, m = _ints(path, line_number, fields[1:3], "the degree and order")
        values = _floats(path, line_number, fields[3:], "the coefficients")
        if not (n >= 1 and 0 <= m <= n) or (fields[0] == "h" and m == 0):
            raise _file_error(
                path,
                line_number,
                f"{fields[0]}({n},{m}) is not a Gauss coefficient; expected n >= 1, "
                f"0 <= m <= n and m >= 1 for h",
            )
        rows.append((line_number, fields[0], n, m, values))
    if epochs is None or not rows:
        raise _file_error(path, None, "no 'g/h n m' heading followed by coefficient rows")

    nmax = max(row[2] for row in rows)
    g = np.zeros((len(epochs) + 1, nmax + 1, nmax + 1))
    h = np.zeros_like(g)
    seen = {"g": set(), "h": set()}
    for line_number, kind, n, m, values in rows:
        if (n, m) in seen[kind]:
            raise _file_error(path, line_number, f"{kind}({n},{m}) appears twice")
        seen[kind].add((n, m))
        target = g if kind == "g" else h
        target[:-1, n, m] = values[:-1]
        target[-1, n, m] = values[-2] + sv_years * values[-1]
    missing = _missing_coefficient(seen["g"], seen["h"], 1, nmax)
    if missing is not None:
        raise _file_error(
            path,
            None,
            f"coefficient {missing} is missing; expected all g and h for degrees 1 to {nmax}",
        )
    all_epochs = np.array([*epochs, epochs[-1] + sv_years])
    return FieldModel(
        name=name or path.stem,
        epochs_yr=all_epochs,
        g_nT=g,
        h_nT=h,
        nmax=nmax,
        span_yr=(all_epochs[0], all_epochs[-1]),
    )


@lru_cache(maxsize=1)
def igrf14() -> FieldModel:
    """The bundled IGRF-14 model (1900.0-2030.0, degree 13), read once."""
    resource = resources.files("attrecon") / "data" / "igrf" / "IGRF14.SHC"
    with resources.as_file(resource) as path:
        return load_shc(path, name="IGRF-14")


# --------------------------------------------------------------------------------------------
# Synthesis


def _synthesize(model, radius_km, cos_t, sin_t, cos_p, sin_p, years, potential=False):
    """B_r, B_theta, B_phi [nT] (or the potential V [nT km] if ``potential``) over 1-D inputs of
    equal length N (years may have length 1): the core's synthesis
    (``attrecon_core::geomagnetic``), once for each interval of the model's time axis that
    the dates fall in."""
    start_g, slope_g, start_h, slope_h = model._packed_tables
    epochs = model.epochs_yr
    index = np.clip(np.searchsorted(epochs, years, side="right") - 1, 0, len(epochs) - 2)
    dt_yr = years - epochs[index]

    def synthesis(interval: int, points) -> tuple | np.ndarray:
        return _core.field_synthesis(
            model.nmax,
            model.reference_radius_km,
            start_g[:, interval],
            slope_g[:, interval],
            start_h[:, interval],
            slope_h[:, interval],
            radius_km[points],
            cos_t[points],
            sin_t[points],
            cos_p[points],
            sin_p[points],
            dt_yr if years.size == 1 else dt_yr[points],
            potential=potential,
        )

    intervals = np.unique(index)
    if len(intervals) == 1:
        return synthesis(int(intervals[0]), slice(None))
    out = np.zeros((1 if potential else 3, radius_km.size))
    for interval in intervals:
        points = index == interval
        out[:, points] = synthesis(int(interval), points)
    return out[0] if potential else tuple(out)


def _as_float_array(name: str, values) -> np.ndarray:
    try:
        array = np.atleast_1d(np.asarray(values, dtype=float))
    except (TypeError, ValueError) as exc:
        raise FieldModelError(f"{name} must be numbers, got {values!r}") from exc
    if not np.all(np.isfinite(array)):
        bad = array[~np.isfinite(array)][0]
        raise FieldModelError(f"{name} must be finite numbers, got {bad}")
    return array


def _broadcast_1d(names: list[str], arrays: list[np.ndarray]) -> list[np.ndarray]:
    try:
        shape = np.broadcast_shapes(*(array.shape for array in arrays))
    except ValueError as exc:
        shapes = ", ".join(f"{n} {a.shape}" for n, a in zip(names, arrays, strict=True))
        raise FieldModelError(
            f"the inputs do not broadcast to one length: {shapes}; expected scalars or arrays "
            f"of one common length N"
        ) from exc
    if len(shape) != 1:
        raise FieldModelError(f"expected scalars or 1-D arrays, got broadcast shape {shape}")
    return [np.ascontiguousarray(np.broadcast_to(array, shape)) for array in arrays]


def _years_array(decimal_year, model: FieldModel) -> np.ndarray:
    try:
        years = np.atleast_1d(np.asarray(decimal_year, dtype=float))
    except (TypeError, ValueError) as exc:
        raise FieldModelError(
            f"the dates must be decimal years (numbers), got {decimal_year!r}"
        ) from exc
    model.check_span(years)
    return years


def _geocentric_inputs(radius_km, colatitude_rad, longitude_rad, decimal_year, model):
    radius = _as_float_array("the radius [km]", radius_km)
    colatitude = _as_float_array("the colatitude [rad]", colatitude_rad)
    longitude = _as_float_array("the longitude [rad]", longitude_rad)
    years = _years_array(decimal_year, model)
    if np.any(radius <= 0.0):
        raise FieldModelError(
            f"the radius must be positive (km from the Earth's centre), got {radius.min()}"
        )
    if np.any((colatitude < 0.0) | (colatitude > np.pi)):
        bad = colatitude[(colatitude < 0.0) | (colatitude > np.pi)][0]
        raise FieldModelError(f"the colatitude must lie in [0, pi] rad, got {bad}")
    if years.size == 1:
        radius, colatitude, longitude = _broadcast_1d(
            ["radius", "colatitude", "longitude"], [radius, colatitude, longitude]
        )
    else:
        radius, colatitude, longitude, years = _broadcast_1d(
            ["radius", "colatitude", "longitude", "decimal_year"],
            [radius, colatitude, longitude, years],
        )
    return radius, colatitude, longitude, years


def field_geocentric_nT(
    radius_km, colatitude_rad, longitude_rad, decimal_year, model: FieldModel | None = None
) -> np.ndarray:
    """The main field [nT] in the geocentric spherical frame, shape (N, 3).

    Inputs broadcast to length N: radius from the Earth's centre [km], geocentric colatitude
    [rad] in [0, pi], east longitude [rad], date in decimal years (UTC). Columns are north X
    (towards decreasing colatitude), east Y and down Z (towards the centre). The default model
    is :func:`igrf14`.
    """
    model = igrf14() if model is None else model
    radius, colatitude, longitude, years = _geocentric_inputs(
        radius_km, colatitude_rad, longitude_rad, decimal_year, model
    )
    b_r, b_theta, b_phi = _synthesize(
        model,
        radius,
        np.cos(colatitude),
        np.sin(colatitude),
        np.cos(longitude),
        np.sin(longitude),
        years,
    )
    return np.stack([-b_theta, b_phi, -b_r], axis=-1)


def potential_nT_km(
    radius_km, colatitude_rad, longitude_rad, decimal_year, model: FieldModel | None = None
) -> np.ndarray:
    """The scalar potential V [nT km] of the internal field, shape (N,), with B = -grad V.

    Same inputs as :func:`field_geocentric_nT`.
    """
    model = igrf14() if model is None else model
    radius, colatitude, longitude, years = _geocentric_inputs(
        radius_km, colatitude_rad, longitude_rad, decimal_year, model
    )
    return _synthesize(
        model,
        radius,
        np.cos(colatitude),
        np.sin(colatitude),
        np.cos(longitude),
        np.sin(longitude),
        years,
        potential=True,
    )


def field_itrs_nT(r_itrs_km, decimal_year, model: FieldModel | None = None) -> np.ndarray:
    """The main field [nT] as Earth-fixed Cartesian components, shape (N, 3).

    ``r_itrs_km`` is the Earth-fixed position [km], shape (N, 3) or (3,); ``decimal_year`` a
    scalar or N dates (UTC decimal years). Points on the polar axis are handled exactly (the
    longitude is taken as 0 there, and the field vector does not depend on it).
    """
    model = igrf14() if model is None else model
    r = np.atleast_2d(_as_float_array("the position r_itrs_km", r_itrs_km))
    if r.ndim != 2 or r.shape[1] != 3:
        raise FieldModelError(f"expected positions of shape (N, 3) in km, got shape {r.shape}")
    years = _years_array(decimal_year, model)
    if years.size != 1 and years.shape != (len(r),):
        raise FieldModelError(
            f"expected one date or {len(r)} dates for {len(r)} positions, got shape {years.shape}"
        )
    rho = np.hypot(r[:, 0], r[:, 1])
    radius = np.hypot(rho, r[:, 2])
    if np.any(radius <= 0.0):
        raise FieldModelError("a position is at the Earth's centre, where the field is undefined")
    cos_t = r[:, 2] / radius
    sin_t = rho / radius
    on_axis = rho == 0.0
    cos_p = np.divide(r[:, 0], rho, out=np.ones_like(rho), where=~on_axis)
    sin_p = np.divide(r[:, 1], rho, out=np.zeros_like(rho), where=~on_axis)
    b_r, b_theta, b_phi = _synthesize(model, radius, cos_t, sin_t, cos_p, sin_p, years)
    # Unit vectors e_r = (st cp, st sp, ct), e_theta = (ct cp, ct sp, -st), e_phi = (-sp, cp, 0).
    horizontal = b_r * sin_t + b_theta * cos_t
    return np.stack(
        [
            horizontal * cos_p - b_phi * sin_p,
            horizontal * sin_p + b_phi * cos_p,
            b_r * cos_t - b_theta * sin_t,
        ],
        axis=-1,
    )


def _dates_as_years(dates) -> np.ndarray:
    """Decimal years of numbers (taken as decimal years already), a :class:`Time`, or
    calendar dates; the calendar is read without the leap-second table, which begins in 1972
    while the model reaches back to 1900."""
    if isinstance(dates, Time):
        return np.atleast_1d(dates.decimal_year())
    try:
        array = np.asarray(dates)
    except (TypeError, ValueError) as exc:
        raise FieldModelError(f"cannot read the dates {dates!r}") from exc
    if array.dtype.kind in "iuf":
        return np.atleast_1d(array.astype(float))
    try:
        return decimal_year_of_calendar(dates)
    except (TypeError, ValueError) as exc:
        raise FieldModelError(f"cannot read the dates {dates!r}: {exc}") from exc


def igrf_ned_nT(lat_deg, lon_deg, alt_km, utc, *, model: FieldModel | None = None) -> np.ndarray:
    """IGRF-14 main field [nT] in the local geodetic north-east-down frame, shape (N, 3).

    ``lat_deg``, ``lon_deg``: geodetic WGS-84 latitude and east longitude [deg]; ``alt_km``:
    height above the ellipsoid [km]; ``utc``: the dates, as decimal years (numbers), UTC
    calendar dates (anything :meth:`Time.from_utc` reads, before 1972 too) or a
    :class:`Time`, over the model's whole span (1900-2030 for IGRF-14). All broadcast to
    length N. The field is computed in ITRS and projected on
    the geodetic north, east and down directions (down is along the ellipsoid normal).
    """
    model = igrf14() if model is None else model
    lat = _as_float_array("the latitude [deg]", lat_deg)
    lon = _as_float_array("the longitude [deg]", lon_deg)
    alt = _as_float_array("the height [km]", alt_km)
    if np.any(np.abs(lat) > 90.0):
        raise FieldModelError(
            f"the geodetic latitude must lie in [-90, 90] deg, got {lat[np.abs(lat) > 90.0][0]}"
        )
    years = _dates_as_years(utc)
    lat, lon, alt, years = _broadcast_1d(
        ["lat_deg", "lon_deg", "alt_km", "utc"], [lat, lon, alt, years]
    )
    r_itrs_km = geodetic_to_itrs_km(lat, lon, alt)
    b_itrs_nT = field_itrs_nT(r_itrs_km, years, model)
    sin_lat, cos_lat = np.sin(np.radians(lat)), np.cos(np.radians(lat))
    sin_lon, cos_lon = np.sin(np.radians(lon)), np.cos(np.radians(lon))
    # Rows of the ITRS -> geodetic NED rotation.
    north = np.stack([-sin_lat * cos_lon, -sin_lat * sin_lon, cos_lat], axis=-1)
    east = np.stack([-sin_lon, cos_lon, np.zeros_like(lon)], axis=-1)
    down = np.stack([-cos_lat * cos_lon, -cos_lat * sin_lon, -sin_lat], axis=-1)
    return np.stack(
        [
            np.einsum("ij,ij->i", north, b_itrs_nT),
            np.einsum("ij,ij->i", east, b_itrs_nT),
            np.einsum("ij,ij->i", down, b_itrs_nT),
        ],
        axis=-1,
    )
