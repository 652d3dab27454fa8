"""Simulated telemetry as the space packets of the shipped XTCE example (``simulate --packets``).

One packet per frame: a frame at each sun or magnetometer sample time, holding the samples of
that time; each horizon edge and coil command rides in the first frame at or after it (the
next one with a free slot) with its own time tag. The on-board clock is a model clock whose
drift changes linearly with time (an ageing oscillator); the correlation table written beside
the packets samples it exactly, so ``attrecon ingest`` recovers the times to well under 1 us.
The files written:

- ``packets.bin``: the packets, one after another;
- ``clock_correlation.csv``: the clock correlation table;
- ``packets.xtce.xml``, ``packets.map.toml``: copies of the definition and map they follow.
"""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

import numpy as np

from attrecon.ingest import EXAMPLE_MAP, EXAMPLE_XTCE, read_packet_map, write_clock_correlation
from attrecon.ingest.clock import ClockCorrelation
from attrecon.telemetry import Telemetry
from attrecon.times import NS_PER_S, Time

PACKET_FILE = "packets.bin"
CLOCK_FILE = "clock_correlation.csv"
XTCE_FILE = "packets.xtce.xml"
MAP_FILE = "packets.map.toml"
PACKET_PRODUCTS = (PACKET_FILE, CLOCK_FILE, XTCE_FILE, MAP_FILE)

#: The model on-board clock: its reading at the scenario epoch, its drift there, and the drift's
#: change per second (0.1 ppm a day). The project's choices, of the size a quartz clock shows.
SCLK_AT_EPOCH_S = 8_000_000
DRIFT_AT_EPOCH_S_PER_S = 2.0e-6
DRIFT_CHANGE_PER_S = 1.0e-7 / 86400.0
#: Correlation entries every three hours of on-board time, the first and last this far outside
#: the arc.
CORRELATION_STEP_S = 3 * 3600
CORRELATION_MARGIN_S = 60


def model_clock(epoch: Time, start_s: float, stop_s: float) -> ClockCorrelation:
    """Entries of the model clock at whole on-board seconds covering [start_s, stop_s] from the
    epoch: TAI elapsed = (1 + d0) u + k u^2 / 2 at u on-board seconds from the epoch reading."""
    first = int(np.floor(start_s)) - CORRELATION_MARGIN_S
    last = int(np.ceil(stop_s)) + CORRELATION_MARGIN_S
    u = np.unique(np.append(np.arange(first, last, CORRELATION_STEP_S), last))
    elapsed_s = (1.0 + DRIFT_AT_EPOCH_S_PER_S) * u + 0.5 * DRIFT_CHANGE_PER_S * u.astype(float) ** 2
    tai_ns = int(epoch.tai_ns) + np.round(elapsed_s * NS_PER_S).astype(np.int64)
    return ClockCorrelation(
        (SCLK_AT_EPOCH_S + u).astype(np.int64) * NS_PER_S,
        tai_ns,
        DRIFT_AT_EPOCH_S_PER_S + DRIFT_CHANGE_PER_S * u,
        "the simulator's model clock",
    )


def _model_reading_s(epoch: Time, time: Time) -> np.ndarray:
    """On-board seconds since the epoch reading at ``time``: the model clock inverted."""
    elapsed_s = (np.asarray(time.tai_ns) - int(epoch.tai_ns)) / NS_PER_S
    rate = 1.0 + DRIFT_AT_EPOCH_S_PER_S
    return 2.0 * elapsed_s / (rate + np.sqrt(rate * rate + 2.0 * DRIFT_CHANGE_PER_S * elapsed_s))


def write_packets(folder: str | Path, telemetry: Telemetry, epoch: Time, duration_s: float) -> None:
    """Write the telemetry as packets, with the clock table and the definition's copies."""
    folder = Path(folder)
    with resources.as_file(EXAMPLE_XTCE) as xtce, resources.as_file(EXAMPLE_MAP) as pmap_path:
        pmap, definition = read_packet_map(pmap_path, xtce)
        shutil.copyfile(xtce, folder / XTCE_FILE)
        shutil.copyfile(pmap_path, folder / MAP_FILE)
    fine_step = {
        tag.fine: definition.parameter(tag.fine).parameter_type.encoding.default_calibrator
        for tag in [pmap.time, pmap.coil.time, *(s.time for s in pmap.horizon)]
    }

    def reading(tag, time: Time) -> list[dict]:
        """The on-board clock at ``time`` as the tag's two fields, the fraction on its grid."""
        step = next(c.coefficient for c in fine_step[tag.fine].coefficients if c.exponent == 1)
        u = _model_reading_s(epoch, time)
        whole = np.floor(u)
        counts = np.round((u - whole) / step)
        carry = counts * step >= 1.0
        whole[carry] += 1
        counts[carry] = 0
        return [
            {tag.coarse: SCLK_AT_EPOCH_S + int(w), tag.fine: c * step}
            for w, c in zip(whole, counts, strict=True)
        ]

    sun_ns = np.atleast_1d(telemetry.sun_time.tai_ns)
    mag_ns = np.atleast_1d(telemetry.mag_time.tai_ns)
    frame_ns = np.union1d(sun_ns, mag_ns)
    if frame_ns.size == 0:
        frame_ns = np.union1d(telemetry.horizon_time.tai_ns, telemetry.coil_time.tai_ns)
    frames = reading(pmap.time, Time(frame_ns))

    def other_label(parameter: str, *taken: str) -> str:
        return next(label for label in definition.labels(parameter) if label not in taken)

    for sensor in (pmap.sun, pmap.mag, pmap.coil):
        absent = other_label(sensor.present.parameter, sensor.present.label)
        for frame in frames:
            frame[sensor.present.parameter] = absent
    for sensor, stamps, samples in (
        (pmap.sun, sun_ns, np.column_stack([telemetry.sun_alpha_deg, telemetry.sun_beta_deg])),
        (pmap.mag, mag_ns, telemetry.mag_sensor_nT),
    ):
        for index, sample in zip(np.searchsorted(frame_ns, stamps), samples, strict=True):
            frames[index][sensor.present.parameter] = sensor.present.label
            frames[index].update(zip(sensor.values, sample, strict=True))

    def carrier(event_ns: int, slots: list[str]) -> tuple[dict, int]:
        """The first frame at or after the event with a free slot, and the slot."""
        index = min(int(np.searchsorted(frame_ns, event_ns)), len(frames) - 1)
        while index < len(frames):
            for slot, key in enumerate(slots):
                if key not in frames[index]:
                    return frames[index], slot
            index += 1
        raise ValueError("more events at the arc's end than its last frame has slots")

    edge_keys = [slot.edge for slot in pmap.horizon]
    tag_fields = pmap.horizon[0].time
    edge_tags = reading(tag_fields, telemetry.horizon_time)
    for event_ns, earth_in, tag in zip(
        np.atleast_1d(telemetry.horizon_time.tai_ns),
        telemetry.horizon_earth_in,
        edge_tags,
        strict=True,
    ):
        frame, slot = carrier(int(event_ns), edge_keys)
        edge = pmap.horizon[slot]
        frame[edge.edge] = pmap.earth_in if earth_in else pmap.earth_out
        frame[edge.time.coarse] = tag[tag_fields.coarse]
        frame[edge.time.fine] = tag[tag_fields.fine]
    coil_tags = reading(pmap.coil.time, telemetry.coil_time)
    taken = "coil slot taken"  # a marker, not a field: the encoder writes fields only
    for event_ns, dipole, tag in zip(
        np.atleast_1d(telemetry.coil_time.tai_ns),
        telemetry.coil_dipole_body_A_m2,
        coil_tags,
        strict=True,
    ):
        frame, _ = carrier(int(event_ns), [taken])
        frame[taken] = True
        frame[pmap.coil.present.parameter] = pmap.coil.present.label
        frame.update(tag)
        frame.update(zip(pmap.coil.values, dipole, strict=True))
    for frame in frames:
        for edge in pmap.horizon:
            frame.setdefault(edge.edge, other_label(edge.edge, pmap.earth_in, pmap.earth_out))

    with (folder / PACKET_FILE).open("wb") as out:
        for count, frame in enumerate(frames):
            out.write(definition.encode(frame, apid=pmap.apid, sequence_count=count))
    write_clock_correlation(
        folder / CLOCK_FILE,
        model_clock(epoch, 0.0, duration_s),
        "Clock correlation of the simulated on-board clock (attrecon simulate --packets):\n"
        "sclk_s the on-board reading, utc the same instant, drift_s_per_s the clock's rate\n"
        "error there (ground seconds per on-board second, minus one).",
    )
