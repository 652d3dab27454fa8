"""The XTCE packet definition: decoding through ``space_packet_parser``, its CRC, and a writer.

Decoding is the library's (:meth:`PacketDefinition.decode`): it unpacks the fields, applies the
polynomial calibrators and looks up the enumerations. What this module adds:

- the packet's fixed length, from the field sizes of the header container and the frame
  container, so that a packet of the wrong length is told apart before decoding;
- the CRC that XTCE declares with ``<ErrorDetectCorrect><CRC>`` on the encoding of the packet's
  last field (the CCSDS packet error control), which the library reads past without checking:
  CRC-16-CCITT (polynomial 0x1021, no reflection, any initial value and final XOR) over every
  octet before that field, computed with :func:`binascii.crc_hqx`;
- :meth:`PacketDefinition.encode`, the inverse of the decoding for integer fields with linear
  (or no) calibrators and enumerations, used by the simulator to write packets.
"""

from __future__ import annotations

import binascii
import warnings
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import space_packet_parser
from space_packet_parser.exceptions import UnrecognizedPacketTypeError
from space_packet_parser.generators.ccsds import create_ccsds_packet
from space_packet_parser.xtce.calibrators import PolynomialCalibrator
from space_packet_parser.xtce.encodings import IntegerDataEncoding
from space_packet_parser.xtce.parameter_types import EnumeratedParameterType
from space_packet_parser.xtce.parameters import Parameter

from attrecon.errors import ConfigError

#: The CCSDS primary header: 6 octets, which the writer takes from the library.
PRIMARY_HEADER_BITS = 48
#: The one CRC the checker computes (``binascii.crc_hqx``): CRC-16 with polynomial 0x1021.
CRC_WIDTH = 16
CRC_POLYNOMIAL = 0x1021


class DecodeError(Exception):
    """A packet the definition cannot decode (its reason is the message)."""


@dataclass(frozen=True)
class Crc:
    """A CRC-16-CCITT over every octet of the packet before its last field."""

    parameter: str
    initial: int
    final_xor: int

    def of(self, octets: bytes) -> int:
        return binascii.crc_hqx(octets, self.initial) ^ self.final_xor


@dataclass
class PacketDefinition:
    """One frame container of an XTCE definition, with its header container and its CRC."""

    path: Path
    xtce: space_packet_parser.XtcePacketDefinition
    container: str
    header: list[Parameter]
    fields: list[Parameter]
    crc: Crc | None

    @property
    def octets(self) -> int:
        """The packet's length: header and frame fields (all of fixed size)."""
        return sum(_size_bits(p) for p in self.header + self.fields) // 8

    @property
    def parameter_names(self) -> list[str]:
        return [p.name for p in self.header + self.fields]

    def parameter(self, name: str) -> Parameter:
        return self.xtce.parameters[name]

    def labels(self, name: str) -> tuple[str, ...]:
        """The enumeration labels of a parameter (empty when it is not enumerated)."""
        kind = self.parameter(name).parameter_type
        return tuple(kind.enumeration.values()) if isinstance(kind, EnumeratedParameterType) else ()

    def decode(self, packet: bytes) -> dict:
        """The packet's calibrated values (labels for enumerations), by parameter name."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                values = self.xtce.parse_bytes(packet)
            except UnrecognizedPacketTypeError as exc:
                raise DecodeError("no container of the definition matches the packet") from exc
            except ValueError as exc:
                raise DecodeError("a field holds a value its definition does not allow") from exc
        if any(p.name not in values for p in self.fields):
            raise DecodeError(f"decoded as another container than {self.container}")
        return values

    def crc_ok(self, packet: bytes) -> bool:
        if self.crc is None:
            return True
        return self.crc.of(packet[:-2]) == int.from_bytes(packet[-2:], "big")

    def encode(self, values: dict, *, apid: int, sequence_count: int) -> bytes:
        """A packet of the frame container holding ``values`` (calibrated values or labels by
        parameter name; a field not given is zero), its header made by the library, its CRC
        computed. Raises ConfigError for a value the field cannot hold."""
        bits = 0
        size = 0
        for parameter in self.fields:
            width = _size_bits(parameter)
            raw = 0
            if parameter.name in values and (
                self.crc is None or parameter.name != self.crc.parameter
            ):
                raw = _raw_value(parameter, values[parameter.name])
            bits = (bits << width) | (raw & ((1 << width) - 1))
            size += width
        packet = bytes(
            create_ccsds_packet(
                bits.to_bytes(size // 8, "big"),
                apid=apid,
                sequence_count=sequence_count % 16384,
                secondary_header_flag=1,
            )
        )
        if self.crc is not None:
            packet = packet[:-2] + self.crc.of(packet[:-2]).to_bytes(2, "big")
        return packet


def load_definition(path: str | Path, container: str) -> PacketDefinition:
    """The frame ``container`` of the XTCE file at ``path``; ConfigError when the file cannot be
    read, lacks the container, or has fields this reader cannot size or a check it cannot make."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"the XTCE definition {path} does not exist")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            xtce = space_packet_parser.load_xtce(path)
    # The library raises whatever its XML walk meets (syntax errors, missing attributes, unknown
    # references); each is a definition this reader cannot use.
    except Exception as exc:
        raise ConfigError(f"{path} is not an XTCE definition that can be read: {exc}") from exc
    if container not in xtce.containers:
        raise ConfigError(
            f"{path} has no container {container!r}; it has {', '.join(xtce.containers)}"
        )
    frame = xtce.containers[container]
    chain = []
    base = frame.base_container_name
    while base is not None:
        chain.insert(0, xtce.containers[base])
        base = xtce.containers[base].base_container_name
    header = [entry for c in chain for entry in c.entry_list]
    fields = list(frame.entry_list)
    for entry in header + fields:
        if not isinstance(entry, Parameter) or _size_bits(entry) is None:
            raise ConfigError(
                f"{path}: container {container} holds {getattr(entry, 'name', entry)!r}, not a "
                f"fixed-size integer field; this reader takes fixed-length frames"
            )
    if sum(_size_bits(p) for p in header) != PRIMARY_HEADER_BITS:
        raise ConfigError(
            f"{path}: the containers {container} is based on hold "
            f"{sum(_size_bits(p) for p in header)} bits, not the 48-bit CCSDS primary header"
        )
    if sum(_size_bits(p) for p in fields) % 8:
        raise ConfigError(f"{path}: container {container} is not a whole number of octets")
    return PacketDefinition(path, xtce, container, header, fields, _crc(path, xtce, fields))


def _size_bits(parameter: Parameter) -> int | None:
    encoding = parameter.parameter_type.encoding
    return encoding.size_in_bits if isinstance(encoding, IntegerDataEncoding) else None


def _crc(path: Path, xtce, fields: list[Parameter]) -> Crc | None:
    """The CRC declared on a field's encoding, read from the XML (the library keeps none)."""
    root = ElementTree.parse(path).getroot()
    declared = {}
    for kind in root.iter():
        if not isinstance(kind.tag, str) or not kind.tag.endswith("ParameterType"):
            continue
        check = kind.find(".//{*}ErrorDetectCorrect")
        if check is not None:
            declared[kind.get("name")] = check
    checked = [p for p in fields if p.parameter_type.name in declared]
    if not checked:
        return None
    where = f"{path}: field {checked[0].name}"
    if len(checked) > 1 or checked[0] is not fields[-1]:
        raise ConfigError(
            f"{where}: only a CRC in the packet's last field (the packet error control) is checked"
        )
    crc = declared[checked[0].parameter_type.name].find("{*}CRC")
    if crc is None:
        raise ConfigError(f"{where}: only a CRC is checked, not a checksum or parity")

    def hex_value(tag: str, default: int) -> int:
        element = crc.find(f"{{*}}{tag}")
        return default if element is None else int(element.text.strip(), 16)

    width = int(crc.get("width", _size_bits(checked[0])))
    reflected = "true" in (crc.get("reflectData", "false"), crc.get("reflectRemainder", "false"))
    if width != CRC_WIDTH or hex_value("Polynomial", 0) != CRC_POLYNOMIAL or reflected:
        raise ConfigError(
            f"{where}: the CRC checked is CRC-16-CCITT (width 16, polynomial 1021, no "
            f"reflection); this one is width {width}, polynomial "
            f"{hex_value('Polynomial', 0):X}{', reflected' if reflected else ''}"
        )
    if _size_bits(checked[0]) != CRC_WIDTH:
        raise ConfigError(f"{where}: a 16-bit CRC needs a 16-bit field")
    return Crc(checked[0].name, hex_value("InitRemainder", 0), hex_value("FinalXOR", 0))


def _raw_value(parameter: Parameter, value) -> int:
    kind = parameter.parameter_type
    encoding = kind.encoding
    if isinstance(kind, EnumeratedParameterType):
        codes = {label: code for code, label in kind.enumeration.items()}
        if value not in codes:
            raise ConfigError(f"{parameter.name} has no label {value!r} (it has {list(codes)})")
        raw = codes[value]
    else:
        calibrator = encoding.default_calibrator
        if calibrator is None:
            raw = round(value)
        else:
            terms = {c.exponent: c.coefficient for c in calibrator.coefficients}
            if not isinstance(calibrator, PolynomialCalibrator) or set(terms) - {0, 1}:
                raise ConfigError(f"{parameter.name}: the writer inverts linear calibrators only")
            raw = round((value - terms.get(0, 0.0)) / terms[1])
    width = encoding.size_in_bits
    signed = encoding.encoding != "unsigned"
    low, high = (-(1 << (width - 1)), (1 << (width - 1)) - 1) if signed else (0, (1 << width) - 1)
    if not low <= raw <= high:
        raise ConfigError(
            f"{parameter.name}: {value!r} does not fit its {width}-bit field (counts {low} to "
            f"{high})"
        )
    return raw
