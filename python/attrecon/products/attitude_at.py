"""Attitude at any time: propagated with the filter's dynamics from the solution epoch at or
before each requested time.

The body turns about 7 deg/s, so interpolating quaternions between 1 s epochs would be wrong
by a good fraction of a degree; the dynamics (the same model the filter used, with the
solution's own disturbance torque and eddy factor) carry the state across the gap exactly.
The 1-sigma values are interpolated linearly between the two neighbouring epochs: they
change slowly compared with one output step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from attrecon import _core
from attrecon.environment.table import EnvironmentTable
from attrecon.errors import AttreconError
from attrecon.estimation.config import filter_config
from attrecon.estimation.layout import (
    INERTIA_ELEMENTS,
    STATE_NAMES,
    X_B_ERR,
    X_B_MAG,
    X_CO2_HEIGHT,
    X_D_INERTIA,
    X_K_E,
    X_N_D,
    X_OMEGA,
    X_Q,
    X_Q_HOR,
    X_Q_MAG,
    X_Q_SUN,
)
from attrecon.orbit import load_orbit
from attrecon.products.solution import (
    ORBIT_COPY,
    SPACECRAFT_COPY,
    Solution,
    spans_without_solution_s,
)
from attrecon.scenario import load_knowledge
from attrecon.textfiles import read_text
from attrecon.times import Time


def solution_state(solution: Solution) -> np.ndarray:
    """The reference state at every solution epoch, from the attitude and parameter tables.
    The parameters are kept every ``parameter_step_s`` (10 s by default) and interpolated
    linearly to the attitude's epochs: they drift over hours, and only the torque's and the
    inertia's change across one such step (parts in 1e6) enters the propagation."""
    table = solution.parameters
    t_s = np.asarray(solution.t_s, dtype=float)

    def p(name: str) -> np.ndarray:
        return np.interp(t_s, np.asarray(table["t_s"], float), np.asarray(table[name], float))

    def vector(names) -> np.ndarray:
        return np.column_stack([p(name) for name in names])

    x = np.empty((len(t_s), len(STATE_NAMES)))
    x[:, X_OMEGA] = solution.omega_body_rad_s
    x[:, X_Q] = solution.q_body_gcrs
    x[:, X_N_D] = vector(f"n_d_{a}_body_N_m" for a in "xyz")
    x[:, X_K_E] = p("k_e_N_m_s_T2")
    x[:, X_D_INERTIA] = vector(f"d_inertia_{e}_body_kg_m2" for e in INERTIA_ELEMENTS)
    x[:, X_B_ERR] = vector(f"field_error_{a}_gcrs_nT" for a in "xyz")
    x[:, X_B_MAG] = vector(f"b_mag_{a}_nT" for a in "xyz")
    for sensor, block in (("mag", X_Q_MAG), ("sun", X_Q_SUN), ("hor", X_Q_HOR)):
        x[:, block] = vector(f"dq_{c}_{sensor}" for c in "wxyz")
    # The horizon's height profile does not enter the dynamics; folders written before it was
    # estimated have no columns for it.
    for i, term in enumerate(("bias", "latitude")):
        name = f"co2_height_{term}_km"
        x[:, X_CO2_HEIGHT.start + i] = p(name) if name in table else 0.0
    return x


class AttitudePropagator:
    """The attitude at any times inside a solution's span: the orbit, the environment and the
    epochs' states are set up once, then :meth:`at` answers request after request (a long,
    high-rate request goes through in chunks)."""

    def __init__(self, solution: Solution):
        folder = solution.folder
        orbit_files = sorted(folder.glob(f"{ORBIT_COPY}*"))
        if not orbit_files or not (folder / SPACECRAFT_COPY).is_file():
            raise AttreconError(
                f"{folder} does not hold the orbit and spacecraft files it was made from"
            )
        self.solution = solution
        self.config = filter_config(load_knowledge(folder / SPACECRAFT_COPY))
        table = EnvironmentTable.build(
            load_orbit(orbit_files[0]), solution.epoch, solution.epoch + float(solution.t_s[-1])
        )
        self.grid = table.filter_grid()
        coil = solution.summary.get("coils")
        self.coil_args = {}
        if coil and len(coil["t_s"]):
            self.coil_args = {
                "coil_t_s": np.array(coil["t_s"]),
                "coil_dipole_body_A_m2": np.array(coil["dipole_body_A_m2"]),
            }
        self.states = solution_state(solution)

    def check_span(self, times: Time) -> None:
        """A clear error for a time outside the solution's span."""
        solution = self.solution
        t_s = np.atleast_1d(times.seconds_since(solution.epoch))
        first, last = solution.t_s[0], solution.t_s[-1]
        outside = (t_s < first - 1e-9) | (t_s > last + 1e-9)
        if outside.any():
            bad = (solution.epoch + t_s[outside][0]).utc_iso(6)
            raise AttreconError(
                f"{bad} is outside the solution's span {(solution.epoch + first).utc_iso(6)} .. "
                f"{(solution.epoch + last).utc_iso(6)}"
            )
        for from_s, to_s in spans_without_solution_s(solution.summary):
            # The last epoch before the span is the lost segment's neighbour, not a solution
            # to propagate across it.
            inside = (t_s > from_s - 1e-9) & (t_s < to_s - 1e-9)
            if inside.any():
                raise AttreconError(
                    f"{(solution.epoch + t_s[inside][0]).utc_iso(6)} has no solution: the filter "
                    f"was lost from its first fix from {(solution.epoch + from_s).utc_iso(6)} to "
                    f"the restart at {(solution.epoch + to_s).utc_iso(6)}"
                )

    def at(self, times: Time):
        """(q_body_gcrs (N, 4), omega_body_rad_s (N, 3), sigma_att_body_deg (N, 3)) at
        ``times`` (any order)."""
        self.check_span(times)
        solution = self.solution
        t_s = np.atleast_1d(times.seconds_since(solution.epoch))
        order = np.argsort(t_s, kind="stable")
        # Within rounding of the first epoch counts as at it.
        wanted = np.maximum(t_s[order], solution.t_s[0])
        x = _core.estimator_propagate_from_epochs(
            *self.grid, self.config, solution.t_s, self.states, wanted, **self.coil_args
        )
        q = np.empty((len(t_s), 4))
        omega = np.empty((len(t_s), 3))
        q[order] = x[:, X_Q]
        omega[order] = x[:, X_OMEGA]
        q = np.where(q[:, :1] < 0.0, -q, q)
        sigma = np.column_stack(
            [np.interp(t_s, solution.t_s, solution.sigma_att_body_deg[:, i]) for i in range(3)]
        )
        return q, omega, sigma


def attitude_at(solution: Solution, times: Time):
    """(q_body_gcrs (N, 4), omega_body_rad_s (N, 3), sigma_att_body_deg (N, 3)) at ``times``."""
    return AttitudePropagator(solution).at(times)


class ArcsPropagator:
    """The attitude at any times across several solutions of one spacecraft (arcs in time
    order, not overlapping: an archive satellite's history). Each time is answered by the
    arc whose span holds it; a time between two arcs is an error naming them. One arc's
    propagator is kept at a time, so the memory does not grow with the number of arcs."""

    def __init__(self, folders):
        self.folders = [Path(f) for f in folders]
        if not self.folders:
            raise AttreconError("no solution to take the attitude from")
        self.spans = []
        for folder in self.folders:
            solution = Solution.load(folder)
            self.spans.append(
                (
                    int((solution.epoch + float(solution.t_s[0])).tai_ns),
                    int((solution.epoch + float(solution.t_s[-1])).tai_ns),
                )
            )
        self._current = (None, None)

    def _arc_of(self, times: Time) -> np.ndarray:
        t = np.atleast_1d(times.tai_ns)
        starts = np.array([a for a, _ in self.spans])
        arc = np.searchsorted(starts, t, side="right") - 1
        inside = (arc >= 0) & (t <= np.array([b for _, b in self.spans])[np.maximum(arc, 0)])
        if not inside.all():
            bad = int(np.flatnonzero(~inside)[0])
            k = int(arc[bad])
            before = (
                f"after {self.folders[k]} ends {Time(self.spans[k][1]).utc_iso(6)}"
                if k >= 0
                else "before the first arc"
            )
            raise AttreconError(f"{Time(int(t[bad])).utc_iso(6)} is in no arc's span ({before})")
        return arc

    def check_span(self, times: Time) -> None:
        self._arc_of(times)

    def at(self, times: Time):
        """As :meth:`AttitudePropagator.at`, over all the arcs."""
        arc = self._arc_of(times)
        q, omega, sigma = np.empty((len(arc), 4)), np.empty((len(arc), 3)), np.empty((len(arc), 3))
        for k in np.unique(arc):
            if self._current[0] != k:
                self._current = (k, AttitudePropagator(Solution.load(self.folders[k])))
            rows = arc == k
            q[rows], omega[rows], sigma[rows] = self._current[1].at(
                Time(np.atleast_1d(times.tai_ns)[rows])
            )
        return q, omega, sigma


def attitude_at_columns(times: Time, q, omega, sigma) -> dict[str, np.ndarray]:
    columns = {"time_utc": times.utc_iso(6)}
    for i, a in enumerate("wxyz"):
        columns[f"q_{a}_body_gcrs"] = q[:, i]
    for i, a in enumerate("xyz"):
        columns[f"omega_{a}_body_rad_s"] = omega[:, i]
    for i, a in enumerate("xyz"):
        columns[f"sigma_att_{a}_body_deg"] = sigma[:, i]
    return columns


def read_times_file(path: str | Path) -> Time:
    """Requested times: one ISO 8601 UTC time per line ('#' comments and blank lines skipped;
    a CSV with a ``time_utc`` column is read too)."""
    path = Path(path)
    if not path.is_file():
        raise AttreconError(f"the times file {path} does not exist")
    lines = [line.strip() for line in read_text(path).splitlines()]
    lines = [line for line in lines if line and not line.startswith("#")]
    if lines and lines[0].split(",")[0] == "time_utc":
        lines = [line.split(",")[0] for line in lines[1:]]
    if not lines:
        raise AttreconError(f"{path} holds no time")
    return Time.from_utc(lines)
