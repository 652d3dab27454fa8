"""The environment table: everything that depends on time only, on a grid, interpolated.

Orbit, Sun, geomagnetic field and the Earth's orientation do not depend on the attitude, so
they are computed once, as arrays, on a uniform grid (10 s by default), and interpolated
anywhere in between by cubic Hermite polynomials through the values and their time
derivatives. Derivatives are exact where the model gives them (velocity for position) and
fourth-order central differences of the grid values elsewhere, so the interpolation error is
of fourth order in the step: with 10 s it is below 1e-7 km in position and below 0.1 nT in the
field, far below every sensor's noise.

Quantities that are not smooth (the illuminated fraction, with its kinks at the shadow
contacts) or cheap to recompute (density from height) are evaluated from interpolated
positions at each query time, not interpolated themselves.

The estimator and the truth simulator both read this table; the Rust core receives the grid
arrays (time-major, C-contiguous) and interpolates them with the same Hermite scheme.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attrecon import frames
from attrecon.environment import magfield
from attrecon.environment.atmosphere import exponential_density_kg_m3
from attrecon.environment.earth import itrs_to_geodetic
from attrecon.environment.eclipse import illuminated_fraction
from attrecon.environment.moon import MOON_RADIUS_KM, moon_gcrs_km
from attrecon.environment.sun import apparent_direction, sun_state_gcrs
from attrecon.errors import AttreconError, OrbitError
from attrecon.times import Time

#: Default grid step [s] (the design asks for 10 s or finer).
DEFAULT_STEP_S = 10.0
# Grid points added beyond each end so that the difference stencils and the interpolation at
# the arc's ends use real samples.
_MARGIN_STEPS = 3


@dataclass(frozen=True)
class EnvironmentSample:
    """The environment at a set of times (all arrays time-major)."""

    t_s: np.ndarray
    r_gcrs_km: np.ndarray
    v_gcrs_km_s: np.ndarray
    sun_gcrs: np.ndarray
    """Apparent direction of the Sun from the spacecraft (parallax and aberration included)."""
    sun_distance_km: np.ndarray
    illuminated_fraction: np.ndarray
    b_gcrs_nT: np.ndarray
    gcrs_to_itrs: np.ndarray
    """(N, 3, 3) rotation matrices, ``x_itrs = M x_gcrs``."""
    density_kg_m3: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_km: np.ndarray


def _derivative(values: np.ndarray, step_s: float) -> np.ndarray:
    """Fourth-order central difference along axis 0 (third order at the two outer points)."""
    d = np.empty_like(values)
    d[2:-2] = (values[:-4] - 8.0 * values[1:-3] + 8.0 * values[3:-1] - values[4:]) / (12.0 * step_s)
    # One-sided fourth-order stencils at the ends.
    d[0] = (-25 * values[0] + 48 * values[1] - 36 * values[2] + 16 * values[3] - 3 * values[4]) / (
        12.0 * step_s
    )
    d[1] = (-3 * values[0] - 10 * values[1] + 18 * values[2] - 6 * values[3] + values[4]) / (
        12.0 * step_s
    )
    d[-1] = -(
        -25 * values[-1] + 48 * values[-2] - 36 * values[-3] + 16 * values[-4] - 3 * values[-5]
    ) / (12.0 * step_s)
    d[-2] = -(-3 * values[-1] - 10 * values[-2] + 18 * values[-3] - 6 * values[-4] + values[-5]) / (
        12.0 * step_s
    )
    return d


# The Sun and the Moon are evaluated every this many grid steps and Hermite-interpolated
# between with their exact velocities: the geocentric Sun's fastest wobble (the Moon's pull on
# the Earth, 27 days) makes the interpolation error below 1e-6 km at 600 s, the Moon's is
# below 1 km (1e-4 deg seen from the Earth), and ERFA's epv00 and moon98 are the table's most
# expensive calls.
_SUN_STRIDE = 60


def _sun_and_moon_on_grid(start: Time, t0_s: float, step_s: float, count: int):
    """Sun position and velocity, Earth barycentric velocity and acceleration, and the
    geocentric Moon's position and velocity on the grid."""
    # At least five nodes: the difference stencil of the Earth's acceleration needs them.
    coarse_count = max((count - 1) // _SUN_STRIDE + 2, 5)
    coarse_step = _SUN_STRIDE * step_s
    coarse = start + (t0_s + coarse_step * np.arange(coarse_count))
    sun_km, sun_velocity, earth_velocity = sun_state_gcrs(coarse)
    earth_acceleration = _derivative(earth_velocity, coarse_step)
    moon_km, moon_velocity = moon_gcrs_km(coarse)
    x = np.arange(count) / _SUN_STRIDE
    k = np.minimum(np.floor(x).astype(np.int64), coarse_count - 2)
    s = x - k
    h00, h10, h01, h11 = _hermite_basis(s, coarse_step)
    fine = []
    for values, rates in (
        (sun_km, sun_velocity),
        (earth_velocity, earth_acceleration),
        (moon_km, moon_velocity),
    ):
        fine.append(
            h00[:, None] * values[k]
            + h10[:, None] * rates[k]
            + h01[:, None] * values[k + 1]
            + h11[:, None] * rates[k + 1]
        )
        # The rate at the fine points: the derivative of the same cubic.
        d00, d10, d01, d11 = _hermite_basis_derivative(s, coarse_step)
        fine.append(
            d00[:, None] * values[k]
            + d10[:, None] * rates[k]
            + d01[:, None] * values[k + 1]
            + d11[:, None] * rates[k + 1]
        )
    return tuple(fine)


def _hermite_basis(s: np.ndarray, step_s: float):
    s2, s3 = s * s, s * s * s
    return 2 * s3 - 3 * s2 + 1, (s3 - 2 * s2 + s) * step_s, -2 * s3 + 3 * s2, (s3 - s2) * step_s


def _hermite_basis_derivative(s: np.ndarray, step_s: float):
    s2 = s * s
    return (
        (6 * s2 - 6 * s) / step_s,
        3 * s2 - 4 * s + 1,
        (-6 * s2 + 6 * s) / step_s,
        3 * s2 - 2 * s,
    )


def _orbit_span(orbit, start: Time, stop: Time) -> tuple[float, float] | None:
    """The orbit's span in seconds since ``start``, None when unbounded (SGP4); an error
    saying what the orbit must cover when it does not hold ``start`` .. ``stop``."""
    span = getattr(orbit, "span", None)
    if span is None:
        return None
    first, last = span
    if int(first.tai_ns) > int(start.tai_ns) or int(last.tai_ns) < int(stop.tai_ns):
        message = getattr(orbit, "message", None)
        source = f" {message.source}" if message is not None else ""
        raise OrbitError(
            f"the orbit{source} covers {first.utc_iso(3)} .. {last.utc_iso(3)}; it must cover "
            f"at least {start.utc_iso(3)} .. {stop.utc_iso(3)} (the span to tabulate; "
            f"{_MARGIN_STEPS * DEFAULT_STEP_S:g} s more at each end are used where the orbit "
            "has them)"
        )
    return first - start, last - start


def _clipped_grid(lo_s: float, hi_s: float, span_s: float, step_s: float):
    """``(t0_s, step_s, count)`` of a grid with nodes at ``lo_s`` and ``hi_s`` (which hold
    ``0 .. span_s``), its step at most ``step_s``: the margin cut to what the orbit covers."""
    hi_s = min(hi_s, span_s + _MARGIN_STEPS * step_s)
    # Four intervals at least: the difference stencils need five nodes.
    cells = max(int(np.ceil((hi_s - lo_s) / step_s - 1e-9)), 4)
    return lo_s, (hi_s - lo_s) / cells, cells + 1


@dataclass(frozen=True)
class EnvironmentTable:
    """Time-only quantities on a uniform grid ``t_s = t0_s + k * step_s`` (seconds since
    ``epoch``), with their time derivatives for Hermite interpolation."""

    epoch: Time
    t0_s: float
    step_s: float
    r_gcrs_km: np.ndarray
    v_gcrs_km_s: np.ndarray
    a_gcrs_km_s2: np.ndarray
    sun_gcrs_km: np.ndarray
    """Geometric geocentric Sun position."""
    sun_velocity_gcrs_km_s: np.ndarray
    earth_velocity_bcrs_km_s: np.ndarray
    earth_acceleration_bcrs_km_s2: np.ndarray
    b_gcrs_nT: np.ndarray
    b_rate_gcrs_nT_s: np.ndarray
    gcrs_to_itrs: np.ndarray
    gcrs_to_itrs_rate: np.ndarray
    start_s: float
    stop_s: float
    #: The geocentric Moon and its velocity (ERFA ``moon98``), for the horizon sensor's model
    #: of what the Moon does to it; None in a table built without them.
    moon_gcrs_km: np.ndarray | None = None
    moon_velocity_gcrs_km_s: np.ndarray | None = None

    def filter_grid(self) -> tuple:
        """The grid as the core's filter and propagators take it: ``(t0_s, step_s,
        r_gcrs_km, v_gcrs_km_s, b_gcrs_nT, b_rate_gcrs_nT_s)``."""
        return (
            self.t0_s,
            self.step_s,
            self.r_gcrs_km,
            self.v_gcrs_km_s,
            self.b_gcrs_nT,
            self.b_rate_gcrs_nT_s,
        )

    def stream_grid(self) -> tuple:
        """The grid as the core's measurement stream takes it (``_core.measurement_stream``):
        ``(t0_s, step_s)`` and the columns the measurement models read, matrices as (M, 9)."""
        count = len(self.r_gcrs_km)
        return (
            self.t0_s,
            self.step_s,
            self.r_gcrs_km,
            self.v_gcrs_km_s,
            self.a_gcrs_km_s2,
            self.sun_gcrs_km,
            self.sun_velocity_gcrs_km_s,
            self.earth_velocity_bcrs_km_s,
            self.earth_acceleration_bcrs_km_s2,
            self.b_gcrs_nT,
            self.b_rate_gcrs_nT_s,
            self.gcrs_to_itrs.reshape(count, 9),
            self.gcrs_to_itrs_rate.reshape(count, 9),
        )

    def moon_grid(self) -> dict[str, np.ndarray]:
        """The Moon's columns as the core's measurement stream takes them (keywords; none
        when the table has no Moon)."""
        if self.moon_gcrs_km is None:
            return {}
        return {
            "moon_gcrs_km": self.moon_gcrs_km,
            "moon_velocity_gcrs_km_s": self.moon_velocity_gcrs_km_s,
        }

    @property
    def t_s(self) -> np.ndarray:
        return self.t0_s + self.step_s * np.arange(len(self.r_gcrs_km))

    @property
    def start(self) -> Time:
        return self.epoch + self.start_s

    @property
    def stop(self) -> Time:
        return self.epoch + self.stop_s

    @classmethod
    def build(
        cls,
        orbit,
        start: Time,
        stop: Time,
        step_s: float = DEFAULT_STEP_S,
        field_model: magfield.FieldModel | None = None,
    ) -> EnvironmentTable:
        """Tabulate the environment along ``orbit`` (anything with ``state_gcrs(time)``) from
        ``start`` to ``stop``; ``start`` becomes the epoch of the table's time axis."""
        span_s = stop - start
        if not np.isfinite(span_s) or span_s <= 0:
            raise AttreconError(
                f"the stop time {stop.utc_iso()} must be after the start time {start.utc_iso()}"
            )
        if not (0 < step_s <= DEFAULT_STEP_S):
            raise AttreconError(
                f"the environment grid step must be in (0, {DEFAULT_STEP_S}] s, got {step_s}"
            )
        count = int(np.ceil(span_s / step_s)) + 1 + 2 * _MARGIN_STEPS
        t0_s = -_MARGIN_STEPS * step_s
        covered = _orbit_span(orbit, start, stop)
        if covered is not None and (t0_s < covered[0] or t0_s + step_s * (count - 1) > covered[1]):
            # The orbit ends within the margin: the grid spans the orbit's part of it, its
            # step shortened so that nodes fall on both ends.
            t0_s, step_s, count = _clipped_grid(max(t0_s, covered[0]), covered[1], span_s, step_s)
        grid = start + (t0_s + step_s * np.arange(count))
        if covered is not None:
            # Rounding to whole nanoseconds must not put an end node outside the orbit.
            lo_ns, hi_ns = (int(t.tai_ns) for t in orbit.span)
            grid = Time(np.clip(grid.tai_ns, lo_ns, hi_ns))
        try:
            r, v = orbit.state_gcrs(grid)
        except OrbitError as exc:  # a gap between segments
            raise OrbitError(
                f"the orbit must cover {start.utc_iso(3)} .. {stop.utc_iso(3)} without a gap: {exc}"
            ) from exc
        (
            sun_km,
            sun_velocity,
            earth_velocity,
            earth_acceleration,
            moon_km,
            moon_velocity,
        ) = _sun_and_moon_on_grid(start, t0_s, step_s, count)
        m = frames.gcrs_to_itrs_matrix(grid)
        r_itrs = np.einsum("nij,nj->ni", m, r)
        b_itrs = magfield.field_itrs_nT(r_itrs, grid.decimal_year(), model=field_model)
        b_gcrs = np.einsum("nji,nj->ni", m, b_itrs)
        return cls(
            epoch=start,
            t0_s=t0_s,
            step_s=float(step_s),
            r_gcrs_km=r,
            v_gcrs_km_s=v,
            a_gcrs_km_s2=_derivative(v, step_s),
            sun_gcrs_km=sun_km,
            sun_velocity_gcrs_km_s=sun_velocity,
            earth_velocity_bcrs_km_s=earth_velocity,
            earth_acceleration_bcrs_km_s2=earth_acceleration,
            b_gcrs_nT=b_gcrs,
            b_rate_gcrs_nT_s=_derivative(b_gcrs, step_s),
            gcrs_to_itrs=m,
            gcrs_to_itrs_rate=_derivative(m, step_s),
            start_s=0.0,
            stop_s=float(span_s),
            moon_gcrs_km=moon_km,
            moon_velocity_gcrs_km_s=moon_velocity,
        )

    # ---- interpolation ---------------------------------------------------------------------

    def _basis(self, t_s: np.ndarray, check_span: bool = True):
        t_s = np.asarray(t_s, dtype=float)
        if (
            check_span
            and t_s.size
            and (np.nanmin(t_s) < self.start_s - 1e-9 or np.nanmax(t_s) > self.stop_s + 1e-9)
        ):
            bad = t_s[(t_s < self.start_s) | (t_s > self.stop_s)][0]
            raise AttreconError(
                f"time {bad:.3f} s after {self.epoch.utc_iso()} is outside the environment "
                f"table's span 0 .. {self.stop_s:.3f} s"
            )
        x = (t_s - self.t0_s) / self.step_s
        k = np.clip(np.floor(x).astype(np.int64), 0, len(self.r_gcrs_km) - 2)
        return k, _hermite_basis(x - k, self.step_s)

    @staticmethod
    def _hermite(values, rates, k, basis):
        # h00 v[k] + h10 r[k] + h01 v[k+1] + h11 r[k+1], summed in that order in two buffers
        # (a day's 86 400 samples: the temporaries were most of the time).
        h00, h10, h01, h11 = (b.reshape(b.shape + (1,) * (values.ndim - 1)) for b in basis)
        out = np.take(values, k, axis=0)
        out *= h00
        term = np.take(rates, k, axis=0)
        term *= h10
        out += term
        k1 = k + 1
        for table, weight in ((values, h01), (rates, h11)):
            np.take(table, k1, axis=0, out=term)
            term *= weight
            out += term
        return out

    def position_velocity(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated ``r_gcrs_km``, ``v_gcrs_km_s`` at ``t_s`` (seconds since the epoch)."""
        k, basis = self._basis(t_s)
        r = self._hermite(self.r_gcrs_km, self.v_gcrs_km_s, k, basis)
        v = self._hermite(self.v_gcrs_km_s, self.a_gcrs_km_s2, k, basis)
        return r, v

    def gcrs_to_itrs_at(self, t_s) -> np.ndarray:
        """Interpolated (N, 3, 3) GCRS -> ITRS matrices at ``t_s``."""
        k, basis = self._basis(np.atleast_1d(t_s))
        return self._hermite(self.gcrs_to_itrs, self.gcrs_to_itrs_rate, k, basis)

    def sun_direction_at(self, t_s) -> np.ndarray:
        """The apparent Sun direction from the spacecraft (GCRS unit vectors) at ``t_s``: the
        ``sun_gcrs`` of :meth:`at` alone, for callers that need nothing else."""
        k, basis = self._basis(np.atleast_1d(t_s))
        r = self._hermite(self.r_gcrs_km, self.v_gcrs_km_s, k, basis)
        v = self._hermite(self.v_gcrs_km_s, self.a_gcrs_km_s2, k, basis)
        sun_km = self._hermite(self.sun_gcrs_km, self.sun_velocity_gcrs_km_s, k, basis)
        earth_velocity = self._hermite(
            self.earth_velocity_bcrs_km_s, self.earth_acceleration_bcrs_km_s2, k, basis
        )
        return apparent_direction(sun_km - r, earth_velocity + v)

    def observer_velocity_bcrs_at(self, t_s) -> np.ndarray:
        """The spacecraft's barycentric velocity (km/s, GCRS axes) at ``t_s``: the Earth's
        plus the orbit's, the velocity the aberration of a distant source's direction uses."""
        k, basis = self._basis(np.atleast_1d(t_s))
        v = self._hermite(self.v_gcrs_km_s, self.a_gcrs_km_s2, k, basis)
        earth_velocity = self._hermite(
            self.earth_velocity_bcrs_km_s, self.earth_acceleration_bcrs_km_s2, k, basis
        )
        return earth_velocity + v

    def moon_direction_at(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """The Moon's geometric direction from the spacecraft (GCRS unit vectors) and the
        angular radius of its disc [rad] at ``t_s``, as the measurement stream gives them to
        the horizon rows."""
        if self.moon_gcrs_km is None:
            raise AttreconError("this environment table was built without the Moon")
        k, basis = self._basis(np.atleast_1d(t_s))
        r = self._hermite(self.r_gcrs_km, self.v_gcrs_km_s, k, basis)
        moon = self._hermite(self.moon_gcrs_km, self.moon_velocity_gcrs_km_s, k, basis)
        line_of_sight = moon - r
        distance = np.linalg.norm(line_of_sight, axis=1)
        return line_of_sight / distance[:, None], np.arcsin(MOON_RADIUS_KM / distance)

    def field_at(self, t_s) -> np.ndarray:
        """The model field ``b_gcrs_nT`` of :meth:`at` alone."""
        k, basis = self._basis(np.atleast_1d(t_s))
        return self._hermite(self.b_gcrs_nT, self.b_rate_gcrs_nT_s, k, basis)

    def at_grid(self) -> EnvironmentSample:
        """The environment at every grid point, the margins beyond the span included."""
        return self._sample(self.t_s, check_span=False)

    def at(self, t_s) -> EnvironmentSample:
        """The whole environment at ``t_s`` (seconds since the epoch, 1-D)."""
        return self._sample(np.atleast_1d(np.asarray(t_s, dtype=float)))

    def _sample(self, t_s: np.ndarray, check_span: bool = True) -> EnvironmentSample:
        k, basis = self._basis(t_s, check_span)
        r = self._hermite(self.r_gcrs_km, self.v_gcrs_km_s, k, basis)
        v = self._hermite(self.v_gcrs_km_s, self.a_gcrs_km_s2, k, basis)
        sun_km = self._hermite(self.sun_gcrs_km, self.sun_velocity_gcrs_km_s, k, basis)
        earth_velocity = self._hermite(
            self.earth_velocity_bcrs_km_s, self.earth_acceleration_bcrs_km_s2, k, basis
        )
        b = self._hermite(self.b_gcrs_nT, self.b_rate_gcrs_nT_s, k, basis)
        m = self._hermite(self.gcrs_to_itrs, self.gcrs_to_itrs_rate, k, basis)
        to_sun = sun_km - r
        sun_distance = np.linalg.norm(to_sun, axis=-1)
        sun_direction = apparent_direction(to_sun, earth_velocity + v)
        pole_gcrs = m[:, 2, :]
        lit = illuminated_fraction(r, sun_direction * sun_distance[:, None], pole_gcrs)
        r_itrs = np.einsum("nij,nj->ni", m, r)
        lat, lon, height = itrs_to_geodetic(r_itrs)
        return EnvironmentSample(
            t_s=t_s,
            r_gcrs_km=r,
            v_gcrs_km_s=v,
            sun_gcrs=sun_direction,
            sun_distance_km=sun_distance,
            illuminated_fraction=lit,
            b_gcrs_nT=b,
            gcrs_to_itrs=m,
            density_kg_m3=exponential_density_kg_m3(height),
            lat_deg=lat,
            lon_deg=lon,
            height_km=height,
        )
