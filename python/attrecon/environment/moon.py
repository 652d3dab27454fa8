"""The Moon's geocentric position in GCRS: for the simulator's Moon-in-the-horizon-sensor fault,
and in the environment table for the estimator's prediction of such crossings.

ERFA ``moon98`` (Meeus's series, *Astronomical Algorithms* 2nd ed., ch. 47): within 18 arcsec
of ELP/MPP02 in direction and 32 km in distance over 1950-2100 (ERFA's notes), a few
thousandths of the Moon's 0.26 deg angular radius. It takes TT; the result is in GCRS axes.
"""

from __future__ import annotations

from collections.abc import Callable

import erfa
import numpy as np

from attrecon.environment.sun import AU_KM
from attrecon.times import Time

#: IAU mean radius of the Moon [km] (Archinal et al. 2018, the IAU WGCCRE report of 2015).
MOON_RADIUS_KM = 1737.4
#: Step of :func:`moon_track`'s samples [s]: the cubic Hermite interpolant of the position and
#: velocity stays within 0.1 m of ``moon98`` itself at 60 s (tests/test_simulation_faults.py),
#: which is good to tens of km.
MOON_TRACK_STEP_S = 60.0
_DAY_S = 86_400.0


def moon_gcrs_km(time: Time) -> tuple[np.ndarray, np.ndarray]:
    """The Moon's geocentric position [km] and velocity [km/s], each (N, 3) in GCRS axes."""
    tt1, tt2 = Time(np.atleast_1d(time.tai_ns)).tt_jd()
    pv = erfa.moon98(tt1, tt2)
    return pv["p"] * AU_KM, pv["v"] * (AU_KM / _DAY_S)


def moon_track(epoch: Time, start_s: float, stop_s: float) -> Callable[[np.ndarray], np.ndarray]:
    """The Moon's geocentric position [km] at seconds since ``epoch`` within
    ``[start_s, stop_s]``, interpolated between ``moon98`` samples (``moon98`` costs about
    30 us a call, too much for the horizon sensor's millisecond sampling)."""
    count = max(2, int(np.ceil((stop_s - start_s) / MOON_TRACK_STEP_S)) + 1)
    t = np.linspace(start_s, stop_s, count)
    r, v = moon_gcrs_km(epoch + t)
    step = t[1] - t[0]

    def at(t_s: np.ndarray) -> np.ndarray:
        x = (np.asarray(t_s, dtype=float) - start_s) / step
        k = np.clip(np.floor(x).astype(np.int64), 0, count - 2)
        s = (x - k)[:, None]
        s2, s3 = s * s, s * s * s
        return (
            (2 * s3 - 3 * s2 + 1) * r[k]
            + (s3 - 2 * s2 + s) * step * v[k]
            + (-2 * s3 + 3 * s2) * r[k + 1]
            + (s3 - s2) * step * v[k + 1]
        )

    return at
