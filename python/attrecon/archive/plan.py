"""What each arc is made from, and where it stands: the keys ``archive run`` compares and the
states ``archive status`` shows, both from the catalog alone.

- An arc's *inputs key* hashes its telemetry rows, its orbit (:mod:`.orbits`), the spacecraft
  file and the software version.
- Its *forward key* adds the calibration it starts from: the one the last arc before it that
  did not fail ended with (the spacecraft file's priors for the first).
- Its smoothed products were made from its inputs key and a leave-one-out prior; they are
  current while that inputs key is the arc's and the satellite's forward calibrations are
  those the prior was judged against (the *basis*: a hash of their list).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from . import orbits
from .layout import SOFTWARE
from .storage import key_of
from .tasks import SPACECRAFT_PRIORS


@dataclass
class ArcPlan:
    row: dict
    inputs_key: str | None
    orbit_path: str | None
    expected_forward_key: str | None = None
    forward_current: bool = False
    state: str = "pending"
    reason: str = ""
    results: dict = field(default_factory=dict)

    @property
    def arc_id(self) -> str:
        return self.row["arc_id"]

    @property
    def days(self) -> float:
        return (self.row["last_tai_ns"] - self.row["first_tai_ns"]) / 86400e9


@dataclass
class SatellitePlan:
    satellite: dict
    arcs: list[ArcPlan]
    #: The hash of the forward calibrations of the arcs at the chain's head whose forward
    #: pass is current; ``basis`` is the same when that head is the whole chain, else None.
    prefix_basis: str | None = None
    basis: str | None = None


def satellite_plan(catalog, satellite) -> SatellitePlan:
    name = satellite["name"]
    sources = orbits.load_sources(catalog, name)
    arcs = []
    for row in catalog.query(
        "SELECT * FROM arcs WHERE satellite = ? ORDER BY first_tai_ns", (name,)
    ):
        row = dict(row)
        chosen = orbits.choose(sources, row["first_tai_ns"], row["last_tai_ns"])
        if chosen is None:
            arcs.append(ArcPlan(row, None, None, state="failed", reason="no orbit for its span"))
            continue
        source, orbit_key = chosen
        inputs_key = key_of(
            "inputs", row["rows_sha256"], orbit_key, satellite["spacecraft_sha256"], SOFTWARE
        )
        arcs.append(ArcPlan(row, inputs_key, source.path))
    plan = SatellitePlan(dict(satellite), arcs)
    _forward_states(plan)
    return plan


def _forward_states(plan: SatellitePlan) -> None:
    """Walk the forward pass as the catalog has it: an arc is current when its stored forward
    key is the one its inputs and the calibration carried to it give."""
    carry, chain_ok = SPACECRAFT_PRIORS, True
    shas = []
    for arc in plan.arcs:
        row = arc.row
        if arc.inputs_key is None:
            continue
        arc.expected_forward_key = key_of("forward", arc.inputs_key, carry) if chain_ok else None
        arc.forward_current = chain_ok and row["forward_key"] == arc.expected_forward_key
        if not arc.forward_current:
            chain_ok = False
            continue
        if row["forward_error"] is None:
            carry = row["forward_calibration_sha256"]
            shas.append(carry)
    plan.prefix_basis = key_of("basis", *shas)
    plan.basis = plan.prefix_basis if chain_ok else None


def arc_states(plan: SatellitePlan) -> None:
    """Each arc's state for the status table: done, pending (and why) or failed (and why)."""
    for arc in plan.arcs:
        row = arc.row
        arc.results = json.loads(row["results_json"]) if row["results_json"] else {}
        if arc.state == "failed":
            continue
        if arc.forward_current and row["forward_error"] is not None:
            arc.state, arc.reason = "failed", row["forward_error"]
        elif (
            row["product_path"]
            and row["smooth_inputs_key"] == arc.inputs_key
            and plan.basis is not None
            and row["smooth_basis"] == plan.basis
        ):
            arc.state, arc.reason = "done", ""
        elif row["smooth_error"] is not None and row["smooth_inputs_key"] == arc.inputs_key:
            arc.state, arc.reason = "failed", row["smooth_error"]
        elif row["forward_error"] is not None and row["forward_key"] is None:
            arc.state, arc.reason = "pending", f"to retry: {row['forward_error']}"
        elif row["product_path"] is None:
            arc.state, arc.reason = "pending", "not run yet"
        elif row["smooth_inputs_key"] != arc.inputs_key:
            arc.state, arc.reason = "pending", "its inputs changed"
        elif plan.basis is None:
            arc.state, arc.reason = "pending", "other arcs' forward pass is not run yet"
        else:
            arc.state, arc.reason = "pending", "another arc changed the calibration"
