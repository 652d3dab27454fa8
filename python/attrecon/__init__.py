"""attrecon: attitude reconstitution of a small spinning satellite.

The public functions for users and for checks:

- :func:`load_scenario`, :func:`simulate` — a scenario and its simulated arc (telemetry, orbit,
  truth, the ground's spacecraft file);
- :func:`reconstitute` — telemetry and an orbit to an attitude history (a solution folder);
- :class:`Solution` — a solution folder read back, with :meth:`Solution.attitude_at`;
- :func:`compare`, :func:`load_history` — two attitude histories (solutions, truths, AEMs)
  against each other;
- :func:`sun_gcrs` — apparent geocentric Sun direction in GCRS;
- :func:`igrf_ned_nT` — IGRF-14 field, geodetic north/east/down, nT;
- :class:`Time` — the one time type (TAI nanoseconds, UTC at the edges).

They are imported on first use, so that ``import attrecon`` (and the command line) starts fast.
"""

from importlib import import_module

__version__ = "0.1.0"

_PUBLIC = {
    "AttreconError": "attrecon.errors",
    "Solution": "attrecon.products.solution",
    "Time": "attrecon.times",
    "compare": "attrecon.products.compare",
    "igrf_ned_nT": "attrecon.environment.magfield",
    "load_history": "attrecon.products.compare",
    "load_scenario": "attrecon.scenario",
    "reconstitute": "attrecon.pipeline",
    "simulate": "attrecon.simulation.run",
    "sun_gcrs": "attrecon.environment.sun",
}

__all__ = [*_PUBLIC, "__version__"]


def __getattr__(name):
    if name in _PUBLIC:
        return getattr(import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'attrecon' has no attribute {name!r}")
