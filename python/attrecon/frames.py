"""Reference frames: GCRS (inertial), ITRS (Earth-fixed) and SGP4's TEME.

GCRS to ITRS follows the IAU 2006/2000A CIO-based chain of the IERS Conventions 2010, ch. 5,
with ERFA doing the astronomy:

    x_itrs = W(xp, yp, s') R3(ERA) C(X, Y, s) x_gcrs

* ``C(X, Y, s)`` from the CIP coordinates X, Y and the CIO locator s (``erfa.xys06a``). These
  change slowly, so they are evaluated on a 30 min grid of TT instants and interpolated with a
  4-point (cubic) Lagrange polynomial. Interpolation error: for a series term of amplitude A and
  period P the cubic's error is at most (3/128) A (2 pi h / P)^4 with h = 1800 s. The shortest
  periods in X and Y are a few days (shorter ones belong to polar motion by the CIP's
  definition) with amplitudes under 0.1 arcsec, so the bound is below 1e-8 arcsec; measured
  against direct ERFA calls every 37 s over 30 days the error is float rounding, 4e-16 rad, as
  with a 60 s grid (1 h nodes give 3e-15 rad, 6 h 3e-12 rad), far below the 1 mas the design
  allows. A day needs 50 evaluations of the series rather than 1 440.
* ``ERA`` the Earth rotation angle from UT1 at each time exactly (``erfa.era00``).
* ``W`` polar motion with the TIO locator s' (``erfa.pom00``, ``erfa.sp00``).

The celestial pole offsets dX, dY of the IERS bulletins are not applied (they are below 1 mas,
3 cm at a low-orbit radius).

TEME (the frame of SGP4's output) follows Vallado et al. (2006): ``r_pef = R3(GMST82(UT1))
r_teme``, ``r_itrs = W r_pef`` and ``r_gcrs = C2T^T r_itrs``. PEF is taken equal to TIRS (they
differ by s', microarcseconds). Velocities pass through the Earth rotation with the
``omega x r`` term in PEF/TIRS, omega the rate of ERA; the slow rates of precession-nutation,
of GMST82 - ERA and of polar motion (about 1e-11 rad/s) are neglected: under 0.1 mm/s in low
orbit.

Earth orientation (UT1-TAI, xp, yp) comes from the bundled IERS table through
:meth:`attrecon.times.Time.earth_orientation`, or is passed as ``eop``.

Shapes: a time is a scalar or shape (N,); vectors are (3,) or (N, 3), time-major; a scalar time
with (3,) vectors gives (3,) results, anything else (N, 3). Matrices are (N, 3, 3), or (3, 3)
for a scalar time.
"""

from __future__ import annotations

import erfa
import numpy as np

from attrecon.errors import AttreconError
from attrecon.times import NS_PER_S, Time

#: Rate of the Earth rotation angle [rad/s] (IERS Conventions 2010, eq. 5.15), the rate of
#: TIRS/PEF about the CIP used in the ``omega x r`` velocity term (Vallado et al. 2006 use it).
OMEGA_ERA_RAD_S = 2.0 * np.pi * 1.00273781191135448 / 86400.0
#: Spacing of the TT grid on which X, Y and s are evaluated before interpolation [s].
CIP_GRID_STEP_S = 1800
_CIP_GRID_STEP_NS = CIP_GRID_STEP_S * NS_PER_S
_SECONDS_PER_DAY = 86400.0

EarthOrientation = tuple  # (ut1_minus_tai_s, xp_rad, yp_rad), scalars or arrays


# --------------------------------------------------------------------------------------------
# Inputs


def _as_1d_time(time: Time) -> Time:
    if not isinstance(time, Time):
        raise AttreconError(f"expected an attrecon Time, got {type(time).__name__}")
    return Time(np.atleast_1d(time.tai_ns))


def _eop_arrays(time: Time, eop, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(UT1-TAI [s], xp [rad], yp [rad]) as arrays of ``count`` elements."""
    if eop is None:
        values = time.earth_orientation()
    else:
        if len(eop) != 3:
            raise AttreconError(
                f"eop must be (ut1_minus_tai_s, xp_rad, yp_rad), got {len(eop)} values"
            )
        values = eop
    out = []
    for name, value in zip(("ut1_minus_tai_s", "xp_rad", "yp_rad"), values, strict=True):
        array = np.asarray(value, dtype=float)
        if array.ndim > 1 or (array.ndim == 1 and array.shape[0] not in (1, count)):
            raise AttreconError(
                f"eop {name} has shape {array.shape}; expected a scalar or ({count},) to match "
                f"the times"
            )
        if not np.isfinite(array).all():
            raise AttreconError(f"eop {name} holds a value that is not finite: {array}")
        out.append(np.broadcast_to(array, (count,)))
    ut1_minus_tai, xp, yp = out
    implausible = (ut1_minus_tai < -60.0) | (ut1_minus_tai > -5.0)
    if implausible.any():
        # UT1-TAI has run from -10 s (1972) to -37 s; a value near 0 is UT1-UTC by mistake.
        raise AttreconError(
            f"eop UT1-TAI of {ut1_minus_tai[implausible][0]} s is not plausible (it has been "
            f"between -10 and -37 s since 1972); was UT1-UTC passed instead?"
        )
    return ut1_minus_tai, xp, yp


def _vectors(name: str, values, count: int) -> np.ndarray:
    """A (3,) or (N, 3) array as (count or 1, 3) floats."""
    array = np.asarray(values, dtype=float)
    if array.ndim not in (1, 2) or array.shape[-1] != 3:
        raise AttreconError(f"{name} must have shape (3,) or (N, 3), got {array.shape}")
    array = np.atleast_2d(array)
    if array.shape[0] not in (1, count) and count != 1:
        raise AttreconError(
            f"{name} has {array.shape[0]} rows but there are {count} times; expected one row "
            f"per time (or a single time)"
        )
    return array


def _shape_out(time: Time, *vectors) -> bool:
    """True when the result is a single (3,) vector."""
    return time.is_scalar and all(np.ndim(v) == 1 for v in vectors if v is not None)


def _apply(matrix: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nj->ni", matrix, vectors)


def _apply_transposed(matrix: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    return np.einsum("nji,nj->ni", matrix, vectors)


def _rotation_z(angle_rad: np.ndarray) -> np.ndarray:
    """R3(angle) as a passive rotation (axes turned by +angle), shape (N, 3, 3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = np.zeros((angle_rad.shape[0], 3, 3))
    out[:, 0, 0] = c
    out[:, 0, 1] = s
    out[:, 1, 0] = -s
    out[:, 1, 1] = c
    out[:, 2, 2] = 1.0
    return out


def _omega_cross(r_km: np.ndarray) -> np.ndarray:
    """omega x r for omega = OMEGA_ERA_RAD_S along +z."""
    out = np.empty_like(r_km)
    out[:, 0] = -OMEGA_ERA_RAD_S * r_km[:, 1]
    out[:, 1] = OMEGA_ERA_RAD_S * r_km[:, 0]
    out[:, 2] = 0.0
    return out


# --------------------------------------------------------------------------------------------
# The pieces of the celestial-to-terrestrial matrix


# CIP values at grid nodes already computed, by node time (TAI ns): the orbit's TEME -> GCRS
# step and the environment table's GCRS -> ITRS matrix ask for the same nodes.
_XYS_CACHE: dict[int, tuple[float, float, float]] = {}
_XYS_CACHE_MAX_NODES = 20_000  # about a year of 30 min nodes


def _xys_nodes(node_tai_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    missing = np.array([n for n in node_tai_ns.tolist() if n not in _XYS_CACHE], dtype=np.int64)
    if missing.size:
        tt1, tt2 = Time(missing).tt_jd()
        values = np.column_stack(erfa.xys06a(tt1, tt2))
        if len(_XYS_CACHE) + missing.size > _XYS_CACHE_MAX_NODES:
            _XYS_CACHE.clear()
        _XYS_CACHE.update(zip(missing.tolist(), map(tuple, values.tolist()), strict=True))
    table = np.array([_XYS_CACHE[n] for n in node_tai_ns.tolist()])
    return table[:, 0], table[:, 1], table[:, 2]


def _cip_xys(time: Time) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CIP X, Y and CIO locator s [rad], interpolated from a 30 min TT grid."""
    tai_ns = time.tai_ns
    if tai_ns.size == 0:
        return np.empty(0), np.empty(0), np.empty(0)
    # The grid is aligned on TAI multiples of its step (TT is TAI + 32.184 s, a constant); only the
    # nodes that some time needs are evaluated, so sparse times over years stay cheap.
    base_ns = (int(tai_ns.min()) // _CIP_GRID_STEP_NS) * _CIP_GRID_STEP_NS
    offset = tai_ns - base_ns
    cell = offset // _CIP_GRID_STEP_NS
    u = (offset - cell * _CIP_GRID_STEP_NS) / _CIP_GRID_STEP_NS
    stencil = cell[:, None] + np.arange(-1, 3)[None, :]
    nodes, inverse = np.unique(stencil, return_inverse=True)
    x_node, y_node, s_node = _xys_nodes(base_ns + nodes * _CIP_GRID_STEP_NS)
    inverse = inverse.reshape(stencil.shape)
    # Cubic Lagrange weights for nodes -1, 0, 1, 2 at fraction u of the cell [0, 1).
    weights = np.stack(
        [
            -u * (u - 1.0) * (u - 2.0) / 6.0,
            (u + 1.0) * (u - 1.0) * (u - 2.0) / 2.0,
            -(u + 1.0) * u * (u - 2.0) / 2.0,
            (u + 1.0) * u * (u - 1.0) / 6.0,
        ],
        axis=1,
    )
    x = np.sum(weights * x_node[inverse], axis=1)
    y = np.sum(weights * y_node[inverse], axis=1)
    s = np.sum(weights * s_node[inverse], axis=1)
    return x, y, s


def _ut1_jd(time: Time, ut1_minus_tai_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tai1, tai2 = time.tai_jd()
    return tai1, tai2 + ut1_minus_tai_s / _SECONDS_PER_DAY


def _chain(time: Time, eop):
    """The three factors of x_itrs = W R3(era) C x_gcrs: C (N,3,3), era (N,), W (N,3,3)."""
    count = time.shape[0]
    ut1_minus_tai, xp, yp = _eop_arrays(time, eop, count)
    x, y, s = _cip_xys(time)
    c2i = erfa.c2ixys(x, y, s)
    ut1_1, ut1_2 = _ut1_jd(time, ut1_minus_tai)
    era = erfa.era00(ut1_1, ut1_2)
    tt1, tt2 = time.tt_jd()
    w = erfa.pom00(xp, yp, erfa.sp00(tt1, tt2))
    return c2i, era, w, (ut1_1, ut1_2)


# --------------------------------------------------------------------------------------------
# Public API


def cip_xys(time: Time) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CIP coordinates X, Y and CIO locator s [rad] (IAU 2006/2000A) as used by this module:
    interpolated from the 30 min grid. Shape (N,), or scalars for a scalar time."""
    t = _as_1d_time(time)
    x, y, s = _cip_xys(t)
    if time.is_scalar:
        return x[0], y[0], s[0]
    return x, y, s


def gcrs_to_itrs_matrix(time: Time, eop: EarthOrientation | None = None) -> np.ndarray:
    """Celestial-to-terrestrial matrix M with ``x_itrs = M x_gcrs``, shape (N, 3, 3) ((3, 3)
    for a scalar time). ``eop`` = (UT1-TAI [s], xp [rad], yp [rad]), scalars or (N,) arrays;
    by default from the bundled IERS table."""
    t = _as_1d_time(time)
    c2i, era, w, _ = _chain(t, eop)
    matrix = erfa.c2tcio(c2i, era, w)
    return matrix[0] if time.is_scalar else matrix


def eme2000_to_gcrs_matrix() -> np.ndarray:
    """The constant frame-bias matrix B^T with ``x_gcrs = B^T x_eme2000`` (IAU 2006 bias,
    ``erfa.bp06``; about 23 mas about x and y, 0.1 m per 1000 km)."""
    bias, _, _ = erfa.bp06(2451545.0, 0.0)
    return np.ascontiguousarray(bias.T)


def gcrs_to_itrs(
    time: Time, r_gcrs_km, v_gcrs_km_s=None, eop: EarthOrientation | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """GCRS position [km] (and velocity [km/s]) to ITRS; the velocity is the Earth-fixed one
    (``v_tirs = R3(era) C v_gcrs - omega x r_tirs``). Returns (r_itrs_km, v_itrs_km_s or None)."""
    t = _as_1d_time(time)
    single = _shape_out(time, r_gcrs_km, v_gcrs_km_s)
    r = _vectors("r_gcrs_km", r_gcrs_km, t.shape[0])
    count = max(t.shape[0], r.shape[0])
    t = _broadcast_time(t, count)
    c2i, era, w, _ = _chain(t, eop)
    rotation = erfa.rxr(_rotation_z(era), c2i)
    r_tirs = _apply(rotation, _broadcast_rows(r, count))
    r_itrs = _apply(w, r_tirs)
    v_itrs = None
    if v_gcrs_km_s is not None:
        v = _broadcast_rows(_vectors("v_gcrs_km_s", v_gcrs_km_s, count), count)
        v_tirs = _apply(rotation, v) - _omega_cross(r_tirs)
        v_itrs = _apply(w, v_tirs)
    return _finish(single, r_itrs, v_itrs)


def itrs_to_gcrs(
    time: Time, r_itrs_km, v_itrs_km_s=None, eop: EarthOrientation | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """ITRS position [km] (and Earth-fixed velocity [km/s]) to GCRS
    (``v_gcrs = C^T R3(-era) (v_tirs + omega x r_tirs)``). Returns (r_gcrs_km, v_gcrs_km_s or
    None)."""
    t = _as_1d_time(time)
    single = _shape_out(time, r_itrs_km, v_itrs_km_s)
    r = _vectors("r_itrs_km", r_itrs_km, t.shape[0])
    count = max(t.shape[0], r.shape[0])
    t = _broadcast_time(t, count)
    c2i, era, w, _ = _chain(t, eop)
    r_tirs = _apply_transposed(w, _broadcast_rows(r, count))
    rotation = erfa.rxr(_rotation_z(era), c2i)
    r_gcrs = _apply_transposed(rotation, r_tirs)
    v_gcrs = None
    if v_itrs_km_s is not None:
        v = _broadcast_rows(_vectors("v_itrs_km_s", v_itrs_km_s, count), count)
        v_tirs = _apply_transposed(w, v)
        v_gcrs = _apply_transposed(rotation, v_tirs + _omega_cross(r_tirs))
    return _finish(single, r_gcrs, v_gcrs)


def teme_to_itrs(
    time: Time, r_teme_km, v_teme_km_s, eop: EarthOrientation | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """SGP4's TEME position [km] and velocity [km/s] to ITRS (Vallado et al. 2006):
    ``r_pef = R3(GMST82(UT1)) r_teme``, ``v_pef = R3(GMST82) v_teme - omega x r_pef``,
    ``r_itrs = W r_pef``, ``v_itrs = W v_pef``."""
    t = _as_1d_time(time)
    single = _shape_out(time, r_teme_km, v_teme_km_s)
    r = _vectors("r_teme_km", r_teme_km, t.shape[0])
    v = _vectors("v_teme_km_s", v_teme_km_s, t.shape[0])
    count = max(t.shape[0], r.shape[0], v.shape[0])
    t = _broadcast_time(t, count)
    r_itrs, v_itrs, _ = _teme_to_itrs_rows(
        t, _broadcast_rows(r, count), _broadcast_rows(v, count), eop
    )
    return _finish(single, r_itrs, v_itrs)


def teme_to_gcrs(
    time: Time, r_teme_km, v_teme_km_s, eop: EarthOrientation | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """SGP4's TEME position [km] and velocity [km/s] to GCRS: through PEF and ITRS as in
    :func:`teme_to_itrs`, then ``r_gcrs = C2T^T r_itrs`` with the velocity through the Earth
    rotation. (Polar motion cancels on the way; UT1 enters only through GMST82 - ERA.)"""
    t = _as_1d_time(time)
    single = _shape_out(time, r_teme_km, v_teme_km_s)
    r = _vectors("r_teme_km", r_teme_km, t.shape[0])
    v = _vectors("v_teme_km_s", v_teme_km_s, t.shape[0])
    count = max(t.shape[0], r.shape[0], v.shape[0])
    t = _broadcast_time(t, count)
    r_itrs, v_itrs, (c2i, era, w) = _teme_to_itrs_rows(
        t, _broadcast_rows(r, count), _broadcast_rows(v, count), eop
    )
    r_tirs = _apply_transposed(w, r_itrs)
    v_tirs = _apply_transposed(w, v_itrs)
    rotation = erfa.rxr(_rotation_z(era), c2i)
    r_gcrs = _apply_transposed(rotation, r_tirs)
    v_gcrs = _apply_transposed(rotation, v_tirs + _omega_cross(r_tirs))
    return _finish(single, r_gcrs, v_gcrs)


# --------------------------------------------------------------------------------------------
# Helpers


def _teme_to_itrs_rows(t: Time, r: np.ndarray, v: np.ndarray, eop):
    c2i, era, w, (ut1_1, ut1_2) = _chain(t, eop)
    gmst = erfa.gmst82(ut1_1, ut1_2)
    spin = _rotation_z(gmst)
    r_pef = _apply(spin, r)
    v_pef = _apply(spin, v) - _omega_cross(r_pef)
    return _apply(w, r_pef), _apply(w, v_pef), (c2i, era, w)


def _broadcast_time(t: Time, count: int) -> Time:
    if t.shape[0] == count:
        return t
    return Time(np.broadcast_to(t.tai_ns, (count,)).copy())


def _broadcast_rows(vectors: np.ndarray, count: int) -> np.ndarray:
    if vectors.shape[0] == count:
        return vectors
    return np.ascontiguousarray(np.broadcast_to(vectors, (count, 3)))


def _finish(single: bool, r: np.ndarray, v: np.ndarray | None):
    if single:
        return r[0], None if v is None else v[0]
    return r, v
