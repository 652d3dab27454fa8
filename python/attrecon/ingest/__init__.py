"""From the antenna to the table: CCSDS space packets decoded with an XTCE definition, mapped
to the telemetry table's columns, their on-board times converted to UTC through the clock
correlation (docs/telemetry.md, "From packets").

The worked example, an ALEXIS-like attitude packet, ships in ``examples/``:
:data:`EXAMPLE_XTCE` and :data:`EXAMPLE_MAP`.
"""

from importlib import resources

from attrecon.ingest.clock import ClockCorrelation, read_clock_correlation, write_clock_correlation
from attrecon.ingest.decode import IngestResult, ingest
from attrecon.ingest.packet_map import PacketMap, read_packet_map
from attrecon.ingest.xtce import PacketDefinition, load_definition

_EXAMPLES = resources.files("attrecon.ingest") / "examples"
EXAMPLE_XTCE = _EXAMPLES / "alexis_attitude.xtce.xml"
EXAMPLE_MAP = _EXAMPLES / "alexis_attitude.map.toml"

__all__ = [
    "EXAMPLE_MAP",
    "EXAMPLE_XTCE",
    "ClockCorrelation",
    "IngestResult",
    "PacketDefinition",
    "PacketMap",
    "ingest",
    "load_definition",
    "read_clock_correlation",
    "read_packet_map",
    "write_clock_correlation",
]
