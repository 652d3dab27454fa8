"""The Moon's geocentric position in GCRS, for the simulator's Moon-in-the-horizon-sensor fault.

ERFA ``moon98`` (Meeus's series, *Astronomical Algorithms* 2nd ed., ch. 47): within 18 arcsec
of ELP/MPP02 in direction and 32 km in distance over 1950-2100 (ERFA's notes), a few
thousandths of the Moon's 0.26 deg angular radius. It takes TT; the result is in GCRS axes.
"""

from __future__ import annotations

import erfa
import numpy as np

from attrecon.environment.sun import AU_KM
from attrecon.times import Time

#: IAU mean radius of the Moon [km] (Archinal et al. 2018, the IAU WGCCRE report of 2015).
MOON_RADIUS_KM = 1737.4


def moon_gcrs_km(time: Time) -> np.ndarray:
    """The Moon's geocentric position [km], (N, 3) in GCRS axes."""
    tt1, tt2 = Time(np.atleast_1d(time.tai_ns)).tt_jd()
    return erfa.moon98(tt1, tt2)["p"] * AU_KM
