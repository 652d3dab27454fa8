"""The environment product: the table along an orbit, sampled for people to read."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attrecon.environment.table import EnvironmentSample
from attrecon.times import Time

#: Illuminated fractions within this of 0 or 1 count as umbra or full sunlight.
_LIT_EPSILON = 1e-9


def environment_columns(times: Time, sample: EnvironmentSample) -> dict[str, np.ndarray]:
    """The columns of ``attrecon environment``'s CSV, units in the names."""
    columns = {"time_utc": times.utc_iso(3)}
    for name, values in (
        ("r_{}_gcrs_km", sample.r_gcrs_km),
        ("v_{}_gcrs_km_s", sample.v_gcrs_km_s),
        ("sun_{}_gcrs", sample.sun_gcrs),
    ):
        for axis, column in zip("xyz", values.T, strict=True):
            columns[name.format(axis)] = column
    columns["illuminated_fraction"] = sample.illuminated_fraction
    for axis, column in zip("xyz", sample.b_gcrs_nT.T, strict=True):
        columns[f"b_{axis}_gcrs_nT"] = column
    columns["density_kg_m3"] = sample.density_kg_m3
    columns["lat_deg"] = sample.lat_deg
    columns["lon_deg"] = sample.lon_deg
    columns["height_km"] = sample.height_km
    return columns


@dataclass(frozen=True)
class ShadowSpan:
    kind: str  # "umbra" or "penumbra"
    start_s: float
    stop_s: float


def shadow_spans(t_s: np.ndarray, lit: np.ndarray) -> list[ShadowSpan]:
    """Maximal runs of samples in umbra (lit == 0) and in shadow (lit < 1)."""
    spans = []
    for kind, mask in (("umbra", lit <= _LIT_EPSILON), ("shadow", lit < 1.0 - _LIT_EPSILON)):
        edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
        for first, after in zip(edges[::2], edges[1::2], strict=True):
            spans.append(ShadowSpan(kind, float(t_s[first]), float(t_s[after - 1])))
    return spans


def summary_lines(times: Time, sample: EnvironmentSample) -> list[str]:
    """A few lines an operator reads at a glance."""
    lit = sample.illuminated_fraction
    t_s = sample.t_s
    umbra = [s for s in shadow_spans(t_s, lit) if s.kind == "umbra"]
    b = np.linalg.norm(sample.b_gcrs_nT, axis=1)
    step = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    lines = [
        f"span      {times[0].utc_iso(0)} .. {times[-1].utc_iso(0)}, "
        f"{len(t_s)} rows every {step:g} s",
        f"orbit     height {sample.height_km.min():.1f} .. {sample.height_km.max():.1f} km, "
        f"latitude {sample.lat_deg.min():.1f} .. {sample.lat_deg.max():.1f} deg",
        f"sun       sunlit {np.mean(lit >= 1 - _LIT_EPSILON):.1%}, "
        f"penumbra {np.mean((lit > _LIT_EPSILON) & (lit < 1 - _LIT_EPSILON)):.2%}, "
        f"umbra {np.mean(lit <= _LIT_EPSILON):.1%}; {len(umbra)} umbra span(s)"
        + (f", longest {max(s.stop_s - s.start_s for s in umbra) / 60:.1f} min" if umbra else ""),
        f"field     |B| {b.min():,.0f} .. {b.max():,.0f} nT (IGRF-14)",
        f"density   {sample.density_kg_m3.min():.2e} .. {sample.density_kg_m3.max():.2e} kg/m^3",
    ]
    return lines
