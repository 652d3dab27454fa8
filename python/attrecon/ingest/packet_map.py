"""The packet map: which decoded parameter makes which telemetry column.

A TOML file (docs/telemetry.md, "From packets"; the shipped example is
``attrecon/ingest/examples/alexis_attitude.map.toml``). Every table but ``[packet]`` and
``[time]`` is optional: a sensor the spacecraft lacks is left out. Every name is checked
against the XTCE definition when the map is read, so that a typing error is one clear message
and not a column of empty cells.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from attrecon.errors import ConfigError
from attrecon.ingest.xtce import PacketDefinition, load_definition


@dataclass(frozen=True)
class OnBoardTime:
    """An on-board clock reading: whole seconds and the fraction (calibrated to seconds)."""

    coarse: str
    fine: str


@dataclass(frozen=True)
class Flag:
    """A sample is there when the enumerated ``parameter`` reads ``label``."""

    parameter: str
    label: str


@dataclass(frozen=True)
class Sensor:
    """One reading per frame (sun, magnetometer) or per command (coil): its value parameters in
    the column order of the telemetry table, and where its time comes from."""

    values: tuple[str, ...]
    present: Flag | None
    time: OnBoardTime | None
    """None: the frame's own time."""


@dataclass(frozen=True)
class HorizonEdge:
    edge: str
    time: OnBoardTime


@dataclass(frozen=True)
class PacketMap:
    source: str
    apid: int
    container: str
    time: OnBoardTime
    sun: Sensor | None
    mag: Sensor | None
    coil: Sensor | None
    horizon: tuple[HorizonEdge, ...]
    earth_in: str
    earth_out: str

    def parameters(self) -> list[str]:
        """Every parameter the map names."""
        names = [self.time.coarse, self.time.fine]
        for sensor in (self.sun, self.mag, self.coil):
            if sensor is None:
                continue
            names += list(sensor.values)
            names += [sensor.present.parameter] if sensor.present else []
            names += [sensor.time.coarse, sensor.time.fine] if sensor.time else []
        for slot in self.horizon:
            names += [slot.edge, slot.time.coarse, slot.time.fine]
        return names


_VALUE_KEYS = {
    "sun": ("alpha_deg", "beta_deg"),
    "mag": ("x_nT", "y_nT", "z_nT"),
    "coil": ("x_A_m2", "y_A_m2", "z_A_m2"),
}
_KEYS = {
    "packet": {"apid", "container"},
    "time": {"coarse", "fine"},
    "sun": {"present", *_VALUE_KEYS["sun"]},
    "mag": {"present", *_VALUE_KEYS["mag"]},
    "coil": {"present", "coarse", "fine", *_VALUE_KEYS["coil"]},
    "horizon": {"in", "out", "edges"},
}


def read_packet_map(path: str | Path, xtce_path: str | Path) -> tuple[PacketMap, PacketDefinition]:
    """The map at ``path`` and the definition it decodes with, checked against each other."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"the packet map {path} does not exist")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path} is not readable TOML: {exc}") from exc
    where = str(path)

    def table(name: str, required: bool) -> dict | None:
        value = data.get(name)
        if value is None:
            if required:
                raise ConfigError(f"{where} has no [{name}] table")
            return None
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: {name} must be a table")
        unknown = set(value) - _KEYS[name]
        if unknown:
            raise ConfigError(
                f"{where}: [{name}] has no key {sorted(unknown)[0]!r}; its keys are "
                f"{', '.join(sorted(_KEYS[name]))}"
            )
        return value

    def text(section: dict, key: str, label: str) -> str:
        value = section.get(key)
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{where}: {label} {key} must name a parameter")
        return value

    unknown = set(data) - set(_KEYS)
    if unknown:
        raise ConfigError(
            f"{where}: no table [{sorted(unknown)[0]}]; the tables are {', '.join(_KEYS)}"
        )
    packet = table("packet", True)
    apid = packet.get("apid")
    if not isinstance(apid, int) or not 0 <= apid < 2047:
        raise ConfigError(f"{where}: [packet] apid must be an APID, 0 to 2046; got {apid!r}")
    container = text(packet, "container", "[packet]")
    definition = load_definition(xtce_path, container)
    clock = table("time", True)
    time = OnBoardTime(text(clock, "coarse", "[time]"), text(clock, "fine", "[time]"))

    def flag(section: dict, name: str) -> Flag | None:
        value = section.get("present")
        if value is None:
            return None
        if not (isinstance(value, dict) and set(value) == {"parameter", "label"}):
            raise ConfigError(
                f'{where}: [{name}] present must be {{ parameter = "...", label = "..." }}'
            )
        return Flag(value["parameter"], value["label"])

    sensors = {}
    for name in ("sun", "mag", "coil"):
        section = table(name, False)
        if section is None:
            sensors[name] = None
            continue
        values = tuple(text(section, key, f"[{name}]") for key in _VALUE_KEYS[name])
        tag = None
        if name == "coil":
            tag = OnBoardTime(text(section, "coarse", "[coil]"), text(section, "fine", "[coil]"))
        sensors[name] = Sensor(values, flag(section, name), tag)
    horizon = table("horizon", False) or {}
    edges = []
    for number, slot in enumerate(horizon.get("edges", []), start=1):
        label = f"[[horizon.edges]] number {number}:"
        if not isinstance(slot, dict) or set(slot) != {"edge", "coarse", "fine"}:
            raise ConfigError(f"{where}: {label} needs exactly edge, coarse and fine")
        edges.append(
            HorizonEdge(
                text(slot, "edge", label),
                OnBoardTime(text(slot, "coarse", label), text(slot, "fine", label)),
            )
        )
    if horizon and not edges:
        raise ConfigError(f"{where}: [horizon] has no [[horizon.edges]]")
    pmap = PacketMap(
        where,
        apid,
        container,
        time,
        sensors["sun"],
        sensors["mag"],
        sensors["coil"],
        tuple(edges),
        str(horizon.get("in", "")),
        str(horizon.get("out", "")),
    )
    _check_against(pmap, definition)
    return pmap, definition


def _check_against(pmap: PacketMap, definition: PacketDefinition) -> None:
    known = set(definition.parameter_names)
    for name in pmap.parameters():
        if name in known:
            continue
        elsewhere = name in definition.xtce.parameters
        raise ConfigError(
            f"{pmap.source} names the parameter {name}, which "
            + (
                f"is not in container {definition.container}"
                if elsewhere
                else f"{definition.path} does not define"
            )
            + f" (its fields: {', '.join(p.name for p in definition.fields)})"
        )
    flags = [(n, s.present) for n, s in (("sun", pmap.sun), ("mag", pmap.mag), ("coil", pmap.coil))]
    for name, flag in flags:
        if flag is not None and flag.label not in definition.labels(flag.parameter):
            raise ConfigError(
                f"{pmap.source}: [{name}] present: {flag.parameter} has no label {flag.label!r} "
                f"(its labels: {', '.join(definition.labels(flag.parameter)) or 'none'})"
            )
    for slot in pmap.horizon:
        labels = definition.labels(slot.edge)
        for key, label in (("in", pmap.earth_in), ("out", pmap.earth_out)):
            if label not in labels:
                raise ConfigError(
                    f"{pmap.source}: [horizon] {key} = {label!r} is not a label of {slot.edge} "
                    f"(its labels: {', '.join(labels) or 'none'})"
                )
