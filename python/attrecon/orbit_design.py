"""Synthetic two-line element sets for simulated scenarios.

A scenario states its orbit as perigee and apogee heights, inclination and the Sun's angle to
the orbit plane (beta); this module turns that into an element set that SGP4 flies, with valid
checksums, so a simulated arc has the same kind of orbit source as a real one.
"""

from __future__ import annotations

import numpy as np

from attrecon.environment.sun import sun_gcrs
from attrecon.errors import ConfigError
from attrecon.orbit.tle import tle_checksum
from attrecon.times import Time

# WGS-72, the constants SGP4 element sets are made with.
_GM_WGS72_KM3_S2 = 398600.8
_RADIUS_WGS72_KM = 6378.135


def _exponent_field(value: float) -> str:
    """The TLE's assumed-decimal exponent layout, e.g. 0.000012345 -> ' 12345-4'."""
    if value == 0.0:
        return " 00000-0"
    exponent = int(np.floor(np.log10(abs(value)))) + 1
    mantissa = round(abs(value) / 10.0**exponent * 1e5)
    if mantissa >= 100000:
        mantissa //= 10
        exponent += 1
    sign = "-" if value < 0 else " "
    return f"{sign}{mantissa:05d}{'-' if exponent < 0 else '+'}{abs(exponent)}"


def raan_for_beta_deg(epoch: Time, inclination_deg: float, beta_deg: float) -> float:
    """Right ascension of the ascending node [deg] that puts the Sun at ``beta_deg`` from the
    orbit plane at ``epoch`` (the solution on the orbit's day side ascending branch)."""
    s = sun_gcrs(Time(np.atleast_1d(epoch.tai_ns)))[0]
    i = np.radians(inclination_deg)
    # sin(beta) = n . s with orbit normal n = (sin i sin Ω, -sin i cos Ω, cos i):
    # sin i (s_x sin Ω - s_y cos Ω) = sin(beta) - cos i s_z.
    amplitude = np.sin(i) * np.hypot(s[0], s[1])
    target = (np.sin(np.radians(beta_deg)) - np.cos(i) * s[2]) / amplitude
    if abs(target) > 1.0:
        raise ConfigError(
            f"no node gives beta = {beta_deg} deg at inclination {inclination_deg} deg on "
            f"{epoch.utc_iso()}"
        )
    phase = np.arctan2(-s[1], s[0])
    raan = np.arcsin(target) - phase
    return float(np.degrees(raan) % 360.0)


def synthetic_tle(
    epoch: Time,
    perigee_height_km: float,
    apogee_height_km: float,
    inclination_deg: float,
    raan_deg: float,
    argument_of_perigee_deg: float = 0.0,
    mean_anomaly_deg: float = 0.0,
    bstar_per_earth_radius: float = 0.0,
    satellite_number: int = 99999,
    international_designator: str = "93026A",
) -> tuple[str, str]:
    """Two TLE lines for the given mean elements (heights above the WGS-72 equator)."""
    if apogee_height_km < perigee_height_km:
        raise ConfigError(
            f"apogee height {apogee_height_km} km is below perigee height {perigee_height_km} km"
        )
    if perigee_height_km < 100.0:
        raise ConfigError(f"perigee height {perigee_height_km} km is below 100 km")
    if not 0.0 <= inclination_deg <= 180.0:
        raise ConfigError(f"inclination {inclination_deg} deg is outside 0 .. 180 deg")
    a_km = _RADIUS_WGS72_KM + (perigee_height_km + apogee_height_km) / 2.0
    eccentricity = (apogee_height_km - perigee_height_km) / (2.0 * a_km)
    mean_motion_rev_day = np.sqrt(_GM_WGS72_KM3_S2 / a_km**3) * 86400.0 / (2.0 * np.pi)
    utc = np.datetime64(epoch.utc_iso().rstrip("Z"), "ns")
    year_start = utc.astype("datetime64[Y]")
    day_of_year = 1.0 + (utc - year_start.astype("datetime64[ns]")) / np.timedelta64(1, "D")
    year = int(year_start.astype(int)) + 1970
    line1 = (
        f"1 {satellite_number:05d}U {international_designator:<8s} "
        f"{year % 100:02d}{day_of_year:012.8f}  .00000000  00000-0 "
        f"{_exponent_field(bstar_per_earth_radius)} 0  999"
    )
    line2 = (
        f"2 {satellite_number:05d} {inclination_deg:8.4f} {raan_deg % 360.0:8.4f} "
        f"{round(eccentricity * 1e7):07d} {argument_of_perigee_deg % 360.0:8.4f} "
        f"{mean_anomaly_deg % 360.0:8.4f} {mean_motion_rev_day:11.8f}    1"
    )
    return line1 + str(tle_checksum(line1)), line2 + str(tle_checksum(line2))
