"""A smooth random vector field standing for the geomagnetic model's error.

IGRF misses the crustal and external fields, some tens of nT along a low orbit, correlated
over minutes. The truth simulator adds to IGRF a stationary Gaussian process with a squared
exponential correlation, ``E[p(t) p(t + τ)] = σ² exp(-τ² / 2ℓ²)`` per component, drawn as a
sum of random Fourier features (Rahimi & Recht 2007): ``p(t) = σ √(2/M) Σ cos(ω_k t + φ_k)``,
``ω_k ~ N(0, 1/ℓ²)``, ``φ_k ~ U(0, 2π)``. It is smooth (every derivative exists), seeded, and
can be evaluated at any time with its exact derivative.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Number of random features per component: the process is Gaussian to within a few percent
#: in its marginal distribution and its correlation function.
FEATURES = 256
# Times evaluated at once (bounds the temporary arrays to a few tens of MB).
_BLOCK = 2048


@dataclass(frozen=True)
class FieldError:
    rms_nT: float
    frequencies_rad_s: np.ndarray  # (3, M)
    phases_rad: np.ndarray  # (3, M)

    #: The values already evaluated, by time (sorted times, (N, 3) values): the 10 s grid, the
    #: magnetometer's samples and the 1 Hz truth record share most of their times, and the
    #: cosines are most of a simulated day's cost.
    _known: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def draw(cls, rng: np.random.Generator, rms_nT: float, correlation_s: float) -> FieldError:
        frequencies = rng.normal(0.0, 1.0 / correlation_s, size=(3, FEATURES))
        phases = rng.uniform(0.0, 2.0 * np.pi, size=(3, FEATURES))
        return cls(float(rms_nT), frequencies, phases)

    def _amplitude(self) -> float:
        return self.rms_nT * np.sqrt(2.0 / FEATURES)

    def _evaluate(self, t_s, derivative: bool) -> np.ndarray:
        t_all = np.atleast_1d(np.asarray(t_s, dtype=float))
        out = np.empty((len(t_all), 3))
        for first in range(0, len(t_all), _BLOCK):
            t = t_all[first : first + _BLOCK, None, None]
            angle = self.frequencies_rad_s * t + self.phases_rad
            if derivative:
                block = -(self.frequencies_rad_s * np.sin(angle)).sum(-1)
            else:
                block = np.cos(angle).sum(-1)
            out[first : first + _BLOCK] = self._amplitude() * block
        return out

    def value_nT(self, t_s) -> np.ndarray:
        """(N, 3) perturbation at times ``t_s`` [s]. A time evaluated before is looked up (the
        value at a time does not depend on what else is evaluated with it)."""
        t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
        known_t = self._known.get("t_s", np.zeros(0))
        known_nT = self._known.get("value_nT", np.zeros((0, 3)))
        place = np.minimum(np.searchsorted(known_t, t_s), max(len(known_t) - 1, 0))
        found = (known_t[place] == t_s) if len(known_t) else np.zeros(len(t_s), dtype=bool)
        out = np.empty((len(t_s), 3))
        out[found] = known_nT[place[found]]
        new_t = t_s[~found]
        if len(new_t):
            out[~found] = self._evaluate(new_t, derivative=False)
            all_t = np.concatenate([known_t, new_t])
            order = np.argsort(all_t, kind="stable")
            keep = np.concatenate([[True], np.diff(all_t[order]) != 0])
            self._known["t_s"] = all_t[order][keep]
            self._known["value_nT"] = np.concatenate([known_nT, out[~found]])[order][keep]
        return out

    def rate_nT_s(self, t_s) -> np.ndarray:
        """(N, 3) time derivative of the perturbation."""
        return self._evaluate(t_s, derivative=True)
