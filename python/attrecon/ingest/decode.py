"""``attrecon ingest``: CCSDS space packets to the telemetry table.

The packet files are split into packets by the library's CCSDS generator (each packet's
length field says where the next begins). A packet is dropped, and counted under its reason,
when

- the file ends inside it (a truncated file);
- its version number is not 0 (not a CCSDS space packet), or its APID is not the map's;
- its length is not the definition's frame length;
- its CRC, where the definition declares one, does not match;
- its sequence count fits neither neighbour while the two neighbours bracket it (the packets
  before and after it are one or two counts apart): a lone wrong count, not a gap;
- the definition cannot decode it (a value outside an enumeration, another container);
- an on-board time's fraction is not in [0, 1) s;
- it repeats the on-board time of a packet already taken (the same frame downlinked twice).

Everything else becomes rows: the frame time through the clock correlation, a sun and a
magnetometer row when their flags say so, a horizon row for each edge slot holding an
Earth-in or Earth-out label at the slot's own time tag, a coil row for a new command at its
time tag.
"""

from __future__ import annotations

import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from space_packet_parser import ccsds_generator
from space_packet_parser.generators.ccsds import CCSDSPacketBytes

from attrecon.errors import TelemetryError
from attrecon.ingest.clock import ClockCorrelation, read_clock_correlation
from attrecon.ingest.packet_map import OnBoardTime, PacketMap, read_packet_map
from attrecon.ingest.xtce import DecodeError, PacketDefinition
from attrecon.telemetry import Telemetry, write_telemetry
from attrecon.times import Time

#: The CCSDS sequence count is 14 bits wide.
SEQUENCE_MODULUS = 1 << 14


@dataclass
class IngestResult:
    telemetry: Telemetry
    files: int
    packets: int
    """Packets read (the truncated tail of a file counted as one)."""
    frames: int
    """Packets decoded into rows."""
    dropped: Counter = field(default_factory=Counter)

    def summary_lines(self) -> list[str]:
        counts = ", ".join(f"{kind} {n}" for kind, n in self.telemetry.counts().items())
        lines = [
            f"read      {self.packets} packets from {self.files} file{'s' * (self.files != 1)}",
            f"frames    {self.frames} decoded into rows: {counts}",
        ]
        lines += [f"dropped   {n} packets: {reason}" for reason, n in sorted(self.dropped.items())]
        return lines


def ingest(
    packet_paths,
    xtce_path: str | Path,
    map_path: str | Path,
    clock_path: str | Path,
    out_path: str | Path | None = None,
) -> IngestResult:
    """Decode the packet files into telemetry, written to ``out_path`` (``.csv`` or
    ``.parquet``) when given."""
    if out_path is not None and Path(out_path).suffix not in (".csv", ".parquet"):
        raise TelemetryError(f"{out_path}: telemetry files end in .csv or .parquet")
    pmap, definition = read_packet_map(map_path, xtce_path)
    clock = read_clock_correlation(clock_path)
    paths = [Path(p) for p in packet_paths]
    for path in paths:
        if not path.is_file():
            raise TelemetryError(f"the packet file {path} does not exist")
    dropped: Counter = Counter()
    packets = []
    for path in paths:
        packets += _split(path.read_bytes(), dropped)
    read = len(packets) + dropped.total()
    frames = _frames(packets, pmap, definition, dropped)
    telemetry = _rows(frames, pmap, clock)
    result = IngestResult(telemetry, len(paths), read, len(frames), dropped)
    if sum(telemetry.counts().values()) == 0:
        reasons = "; ".join(f"{n} {reason}" for reason, n in dropped.most_common())
        raise TelemetryError(
            f"the packet files hold no usable measurement ({reasons or 'no packets'})"
        )
    if out_path is not None:
        write_telemetry(out_path, telemetry)
    return result


def _split(data: bytes, dropped: Counter) -> list[bytes]:
    packets = []
    with warnings.catch_warnings():
        # The generator warns, then stops, at a file that ends inside a packet: counted below.
        warnings.simplefilter("ignore")
        packets = [bytes(p) for p in ccsds_generator(data)]
    if sum(len(p) for p in packets) < len(data):
        dropped["truncated (the file ends inside the packet)"] += 1
    return packets


def _frames(
    packets: list[bytes], pmap: PacketMap, definition: PacketDefinition, dropped: Counter
) -> list[dict]:
    ours = []
    for raw in packets:
        packet = CCSDSPacketBytes(raw)
        if packet.version_number != 0:
            dropped["not a CCSDS space packet (version number not 0)"] += 1
        elif packet.apid != pmap.apid:
            dropped[f"APID {packet.apid} (the map's is {pmap.apid})"] += 1
        else:
            ours.append(packet)
    counts = np.array([p.sequence_count for p in ours], dtype=np.int64)
    out_of_order = np.zeros(len(ours), dtype=bool)
    if len(ours) > 2:
        after_previous = (counts[1:-1] - counts[:-2]) % SEQUENCE_MODULUS
        before_next = (counts[2:] - counts[1:-1]) % SEQUENCE_MODULUS
        across = (counts[2:] - counts[:-2]) % SEQUENCE_MODULUS
        out_of_order[1:-1] = (after_previous != 1) & (before_next != 1) & np.isin(across, (1, 2))

    frames = []
    seen = set()
    for packet, wrong_count in zip(ours, out_of_order, strict=True):
        if len(packet) != definition.octets:
            dropped[f"wrong length (the definition's packet has {definition.octets} octets)"] += 1
            continue
        if not definition.crc_ok(packet):
            dropped["CRC error"] += 1
            continue
        if wrong_count:
            dropped["sequence count out of order"] += 1
            continue
        try:
            values = definition.decode(packet)
        except DecodeError as exc:
            dropped[str(exc)] += 1
            continue
        tags = [pmap.time] + [s.time for s in pmap.horizon]
        tags += [pmap.coil.time] if pmap.coil else []
        if any(not 0.0 <= float(values[tag.fine]) < 1.0 for tag in tags):
            dropped["on-board time fraction outside [0, 1) s"] += 1
            continue
        stamp = (int(values[pmap.time.coarse]), float(values[pmap.time.fine]))
        if stamp in seen:
            dropped["repeated frame (the on-board time of a packet already taken)"] += 1
            continue
        seen.add(stamp)
        frames.append(values)
    return frames


def _time(clock: ClockCorrelation, values: list[dict], tag: OnBoardTime) -> Time:
    coarse = np.array([int(v[tag.coarse]) for v in values], dtype=np.int64)
    fine = np.array([float(v[tag.fine]) for v in values])
    return clock.time_of(coarse, fine)


def _rows(frames: list[dict], pmap: PacketMap, clock: ClockCorrelation) -> Telemetry:
    telemetry = Telemetry.empty()
    frame_time = _time(clock, frames, pmap.time)

    def sensor(sensor) -> tuple[np.ndarray, np.ndarray]:
        """The frames with a sample, and the samples (rows, columns)."""
        if sensor.present is None:
            rows = np.ones(len(frames), dtype=bool)
        else:
            flag = sensor.present
            rows = np.array([str(f[flag.parameter]) == flag.label for f in frames], dtype=bool)
        chosen = [f for f, keep in zip(frames, rows, strict=True) if keep]
        values = np.array([[float(f[n]) for n in sensor.values] for f in chosen])
        return rows, values.reshape(len(chosen), len(sensor.values))

    if pmap.sun is not None:
        rows, values = sensor(pmap.sun)
        telemetry.sun_time = frame_time[rows]
        telemetry.sun_alpha_deg, telemetry.sun_beta_deg = values.T.copy()
    if pmap.mag is not None:
        rows, values = sensor(pmap.mag)
        telemetry.mag_time = frame_time[rows]
        telemetry.mag_sensor_nT = values
    if pmap.coil is not None:
        rows, values = sensor(pmap.coil)
        chosen = [f for f, keep in zip(frames, rows, strict=True) if keep]
        telemetry.coil_time = _time(clock, chosen, pmap.coil.time)
        telemetry.coil_dipole_body_A_m2 = values
    stamps, earth_in = [], []
    for slot in pmap.horizon:
        edges = np.array([str(f[slot.edge]) for f in frames], dtype=object)
        rows = (edges == pmap.earth_in) | (edges == pmap.earth_out)
        chosen = [f for f, keep in zip(frames, rows, strict=True) if keep]
        stamps.append(_time(clock, chosen, slot.time).tai_ns)
        earth_in.append(edges[rows] == pmap.earth_in)
    if stamps:
        tai_ns = np.concatenate(stamps)
        order = np.argsort(tai_ns, kind="stable")
        telemetry.horizon_time = Time(tai_ns[order])
        telemetry.horizon_earth_in = np.concatenate(earth_in)[order].astype(bool)
    return telemetry
