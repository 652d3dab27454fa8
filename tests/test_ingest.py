"""attrecon ingest: space packets with the shipped XTCE example, the packet map, the clock
correlation, the drop reasons, and the round trip simulate --packets -> ingest ->
reconstitute."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from space_packet_parser.generators.ccsds import create_ccsds_packet
from space_packet_parser.xtce.validation import validate_xtce

from attrecon.cli import main
from attrecon.errors import ConfigError
from attrecon.ingest import (
    EXAMPLE_MAP,
    EXAMPLE_XTCE,
    ClockCorrelation,
    ingest,
    read_clock_correlation,
    read_packet_map,
)
from attrecon.products.compare import compare, load_history
from attrecon.simulation import packets as simulated
from attrecon.telemetry import Telemetry, read_telemetry
from attrecon.times import NS_PER_S, Time

#: The telemetry CSV writes stamps to the microsecond; the packets' clock fields resolve
#: 2^-24 s, so the two agree to the CSV's rounding.
CSV_STAMP_NS = 1000
#: The model clock's correlation entries and the interpolated instants are each rounded to
#: the nanosecond.
CLOCK_ROUNDING_NS = 2
#: CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF) of the nine ASCII digits
#: "123456789": the check value of the CRC catalogue (Greg Cook, "Catalogue of parametrised
#: CRC algorithms", entry CRC-16/IBM-3740, formerly CRC-16/CCITT-FALSE).
CRC_CHECK_INPUT = b"123456789"
CRC_CHECK_VALUE = 0x29B1


def example_paths():
    return resources.as_file(EXAMPLE_XTCE), resources.as_file(EXAMPLE_MAP)


@pytest.fixture(scope="module")
def example():
    xtce_context, map_context = example_paths()
    with xtce_context as xtce, map_context as pmap:
        yield Path(xtce), Path(pmap)


def half_count(definition, name: str) -> float:
    """Half the step of a field's linear calibrator: the packet's quantization."""
    calibrator = definition.parameter(name).parameter_type.encoding.default_calibrator
    return 0.5 * abs(next(c.coefficient for c in calibrator.coefficients if c.exponent == 1))


def test_the_example_definition_is_valid_xtce(example):
    import space_packet_parser.xtce as xtce_package

    schema = Path(xtce_package.__file__).parent / "schemas" / "SpaceSystem.xsd"
    result = validate_xtce(
        example[0],
        level="all",
        local_xsd=schema,
        allow_schema_download=False,
        raise_on_error=False,
        print_results=False,
    )
    assert result.valid, result


def test_the_crc_is_crc16_ccitt_with_the_catalogue_check_value(example):
    _, definition = read_packet_map(example[1], example[0])
    assert definition.crc.of(CRC_CHECK_INPUT) == CRC_CHECK_VALUE


# --------------------------------------------------------------------------------------------
# Clock correlation


def test_the_interpolation_follows_a_clock_whose_drift_changes_linearly():
    epoch = Time.from_utc("1993-07-15T00:00:00Z")
    clock = simulated.model_clock(epoch, 0.0, 86400.0)
    assert len(clock.sclk_ns) > 8
    # On-board seconds from the epoch reading, between the entries and beyond both ends.
    u = np.linspace(-300.0, 86700.0, 1001) + 0.123456789
    whole = np.floor(u)
    time = clock.time_of(simulated.SCLK_AT_EPOCH_S + whole.astype(np.int64), u - whole)
    rate = 1.0 + simulated.DRIFT_AT_EPOCH_S_PER_S
    inside = (u >= -simulated.CORRELATION_MARGIN_S) & (u <= 86400 + simulated.CORRELATION_MARGIN_S)
    model_s = rate * u + 0.5 * simulated.DRIFT_CHANGE_PER_S * u**2
    expected = int(epoch.tai_ns) + np.round(model_s * NS_PER_S).astype(np.int64)
    assert np.abs(time.tai_ns[inside] - expected[inside]).max() <= CLOCK_ROUNDING_NS
    # Outside the table each end entry's own rate carries on.
    first = np.flatnonzero(~inside)[0]
    since_s = u[first] - (clock.sclk_ns[0] / NS_PER_S - simulated.SCLK_AT_EPOCH_S)
    extrapolated = clock.tai_ns[0] + since_s * (1.0 + clock.drift_s_per_s[0]) * NS_PER_S
    assert abs(time.tai_ns[first] - extrapolated) <= CLOCK_ROUNDING_NS


def test_a_leap_second_between_entries_is_one_more_utc_second(tmp_path):
    path = tmp_path / "clock.csv"
    path.write_text(
        "# across the leap second at the end of 1993-06-30\n"
        "sclk_s,utc,drift_s_per_s\n"
        "1000.0,1993-06-30T23:59:00Z,0\n"
        "1120,1993-07-01T00:00:59Z,0.0\n"
    )
    clock = read_clock_correlation(path)
    inside_leap = clock.time_of([1060], [0.5])
    after = clock.time_of([1061], [0.0])
    assert inside_leap.utc_iso(6)[0] == "1993-06-30T23:59:60.500000Z"
    assert after.utc_iso(6)[0] == "1993-07-01T00:00:00.000000Z"


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        (["10,1993-07-15T00:00:00Z,0", "10,1993-07-15T00:00:10Z,0"], "does not follow"),
        (["20,1993-07-15T00:00:00Z,0", "10,1993-07-15T00:00:10Z,0"], "does not follow"),
        (["10,1993-07-15T00:00:10Z,0", "20,1993-07-15T00:00:00Z,0"], "does not follow"),
        (["10,1993-07-15T00:00:00Z,2.0"], "2 ppm is 2e-6"),
        (["ten,1993-07-15T00:00:00Z,0"], "must be numbers"),
        (["10,yesterday,0"], "is not a UTC time"),
        ([], "only its header"),
    ],
)
def test_a_bad_clock_table_names_the_line(tmp_path, rows, message):
    path = tmp_path / "clock.csv"
    path.write_text("\n".join(["sclk_s,utc,drift_s_per_s", *rows]) + "\n")
    with pytest.raises(ConfigError, match=message):
        read_clock_correlation(path)


# --------------------------------------------------------------------------------------------
# Packets of a small synthetic arc: every kind of row, crowded edges, corruptions


EPOCH = Time.from_utc("1993-07-15T00:00:00Z")


def synthetic_telemetry() -> Telemetry:
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 120.0, 1.0)
    telemetry = Telemetry.empty()
    sun = t[(t < 40) | (t > 70)]  # an eclipse: frames without a sun sample
    telemetry.sun_time = EPOCH + sun
    telemetry.sun_alpha_deg = rng.uniform(-30, 30, len(sun))
    telemetry.sun_beta_deg = rng.uniform(-30, 30, len(sun))
    telemetry.mag_time = EPOCH + t
    telemetry.mag_sensor_nT = rng.uniform(-40000, 40000, (len(t), 3))
    # Six edges within one second: more than a frame's four slots.
    edges = np.sort(np.concatenate([rng.uniform(0, 119, 20), 50.1 + 0.1 * np.arange(6)]))
    telemetry.horizon_time = EPOCH + edges
    telemetry.horizon_earth_in = np.arange(len(edges)) % 2 == 0
    telemetry.coil_time = EPOCH + np.array([10.25, 10.5, 90.0])
    telemetry.coil_dipole_body_A_m2 = np.array([[0, 0, 2.0], [0, 0, 0.0], [-1.5, 0.25, 0]])
    return telemetry


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory, example):
    folder = tmp_path_factory.mktemp("packets")
    telemetry = synthetic_telemetry()
    simulated.write_packets(folder, telemetry, EPOCH, 120.0)
    return folder, telemetry


def ingest_folder(folder: Path, files=None, out=None):
    return ingest(
        files or [folder / simulated.PACKET_FILE],
        folder / simulated.XTCE_FILE,
        folder / simulated.MAP_FILE,
        folder / simulated.CLOCK_FILE,
        out,
    )


def assert_same_rows(a: Telemetry, b: Telemetry, definition, stamp_ns: int) -> None:
    for kind in ("sun", "mag", "horizon", "coil"):
        ta = np.sort(getattr(a, f"{kind}_time").tai_ns)
        tb = np.sort(getattr(b, f"{kind}_time").tai_ns)
        assert len(ta) == len(tb), kind
        # In integers: TAI nanoseconds are beyond a float's exact range.
        assert len(ta) == 0 or np.abs(ta - tb).max() <= stamp_ns, kind
    np.testing.assert_array_equal(a.horizon_earth_in, b.horizon_earth_in)
    for values_a, values_b, field in (
        (a.sun_alpha_deg, b.sun_alpha_deg, "FSS_ALPHA"),
        (a.sun_beta_deg, b.sun_beta_deg, "FSS_BETA"),
        (a.mag_sensor_nT[:, 0], b.mag_sensor_nT[:, 0], "MAG_X"),
        (a.mag_sensor_nT[:, 1], b.mag_sensor_nT[:, 1], "MAG_Y"),
        (a.mag_sensor_nT[:, 2], b.mag_sensor_nT[:, 2], "MAG_Z"),
        (a.coil_dipole_body_A_m2, b.coil_dipole_body_A_m2, "COIL_X"),
    ):
        # A relative margin of 1e-12 for the calibration's own floating-point rounding.
        limit = half_count(definition, field) * (1 + 1e-12)
        np.testing.assert_allclose(values_a, values_b, rtol=0, atol=limit, err_msg=field)


def test_every_row_comes_back_from_the_packets(synthetic):
    folder, telemetry = synthetic
    result = ingest_folder(folder)
    _, definition = read_packet_map(folder / simulated.MAP_FILE, folder / simulated.XTCE_FILE)
    assert result.dropped.total() == 0
    assert result.frames == result.packets == len(telemetry.mag_time)
    # The writer's time fields resolve 2^-24 s; the correlation adds nanosecond rounding.
    fine_ns = 1e9 * 2 * half_count(definition, "OBT_FINE")
    assert_same_rows(result.telemetry, telemetry, definition, fine_ns + CLOCK_ROUNDING_NS)


def packet_stream(folder: Path) -> list[bytes]:
    """The packets of the writer's file (all of the definition's one length)."""
    _, definition = read_packet_map(folder / simulated.MAP_FILE, folder / simulated.XTCE_FILE)
    data = (folder / simulated.PACKET_FILE).read_bytes()
    size = definition.octets
    return [data[i : i + size] for i in range(0, len(data), size)]


def test_corrupt_packets_are_dropped_by_reason_and_nothing_else_is_lost(synthetic, tmp_path):
    folder, _ = synthetic
    _, definition = read_packet_map(folder / simulated.MAP_FILE, folder / simulated.XTCE_FILE)
    clean = packet_stream(folder)
    assert all(len(packet) == definition.octets for packet in clean)
    values = definition.decode(clean[20])
    corrupt = list(clean)
    flipped = bytearray(clean[10])
    flipped[30] ^= 0x04  # one bit inside the packet
    corrupt[10] = bytes(flipped)
    corrupt[20] = definition.encode(values, apid=321, sequence_count=20 + 700)
    extra_apid = definition.encode(values, apid=322, sequence_count=0)
    longer = bytes(create_ccsds_packet(clean[40][6:] + b"\x00", apid=321, sequence_count=40))
    not_ccsds = bytes([clean[60][0] | 0x20]) + clean[60][1:]
    corrupt = [
        *corrupt[:31],
        extra_apid,
        *corrupt[31:41],
        longer,
        *corrupt[41:51],
        clean[50],
        not_ccsds,
        *corrupt[51:],
    ]
    first, second = corrupt[:80], corrupt[80:]
    (tmp_path / "a.bin").write_bytes(b"".join(first))
    (tmp_path / "b.bin").write_bytes(b"".join(second)[:-30])  # ends inside its last packet
    result = ingest_folder(folder, [tmp_path / "a.bin", tmp_path / "b.bin"])
    assert dict(result.dropped) == {
        "CRC error": 1,
        "sequence count out of order": 1,
        "APID 322 (the map's is 321)": 1,
        f"wrong length (the definition's packet has {definition.octets} octets)": 1,
        "repeated frame (the on-board time of a packet already taken)": 1,
        "not a CCSDS space packet (version number not 0)": 1,
        "truncated (the file ends inside the packet)": 1,
    }
    # Exactly the rows of the good packets: the clean stream without packets 10, 20 and the
    # truncated last one.
    kept = [p for i, p in enumerate(clean) if i not in (10, 20, len(clean) - 1)]
    (tmp_path / "kept.bin").write_bytes(b"".join(kept))
    expected = ingest_folder(folder, [tmp_path / "kept.bin"])
    assert expected.dropped.total() == 0
    assert_same_rows(result.telemetry, expected.telemetry, definition, 0)


def test_a_lone_gap_in_the_sequence_loses_no_packet(synthetic, tmp_path):
    folder, _ = synthetic
    clean = packet_stream(folder)
    (tmp_path / "gap.bin").write_bytes(b"".join(clean[:30] + clean[45:]))
    result = ingest_folder(folder, [tmp_path / "gap.bin"])
    assert result.dropped.total() == 0 and result.frames == len(clean) - 15


# --------------------------------------------------------------------------------------------
# Bad map, bad definition: one line at the command line, exit 2


def write_bad_map(folder: Path, tmp_path: Path, old: str, new: str) -> Path:
    text = (folder / simulated.MAP_FILE).read_text()
    assert old in text
    path = tmp_path / "bad.map.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('alpha_deg = "FSS_ALPHA"', 'alpha_deg = "FSS_ALPHA_X"', "FSS_ALPHA_X, which"),
        ('alpha_deg = "FSS_ALPHA"', 'alpha_deg = "VERSION_X"', "does not define"),
        ('label = "SUN_PRESENT"', 'label = "SUN"', "FSS_STATUS has no label 'SUN'"),
        ('in = "EARTH_IN"', 'in = "IN"', "'IN' is not a label of HCI_EDGE_1"),
        ("apid = 321", "apid = 4000", "apid must be an APID"),
        ('container = "AttitudeFrame"', 'container = "Frame"', "has no container 'Frame'"),
        ('x_nT = "MAG_X"', 'x_nt = "MAG_X"', "has no key 'x_nt'"),
    ],
)
def test_a_bad_map_is_one_line_and_exit_2(synthetic, tmp_path, capsys, old, new, message):
    folder, _ = synthetic
    bad = write_bad_map(folder, tmp_path, old, new)
    status = main(
        [
            "ingest",
            str(folder / simulated.PACKET_FILE),
            "--xtce",
            str(folder / simulated.XTCE_FILE),
            "--map",
            str(bad),
            "--clock",
            str(folder / simulated.CLOCK_FILE),
            "--out",
            str(tmp_path / "t.csv"),
        ]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "t.csv").exists()


def test_a_clock_table_out_of_order_is_one_line_and_exit_2(synthetic, tmp_path, capsys):
    folder, _ = synthetic
    lines = (folder / simulated.CLOCK_FILE).read_text().splitlines()
    entries = [i for i, line in enumerate(lines) if line[:1].isdigit()]
    lines[entries[0]], lines[entries[1]] = lines[entries[1]], lines[entries[0]]
    clock = tmp_path / "clock.csv"
    clock.write_text("\n".join(lines) + "\n")
    status = main(
        [
            "ingest",
            str(folder / simulated.PACKET_FILE),
            "--xtce",
            str(folder / simulated.XTCE_FILE),
            "--map",
            str(folder / simulated.MAP_FILE),
            "--clock",
            str(clock),
            "--out",
            str(tmp_path / "t.csv"),
        ]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "does not follow" in err, err


def test_a_definition_with_an_unchecked_crc_is_refused(synthetic, tmp_path):
    folder, _ = synthetic
    text = (folder / simulated.XTCE_FILE).read_text()
    bad = tmp_path / "bad.xtce.xml"
    bad.write_text(text.replace("<xtce:Polynomial>1021", "<xtce:Polynomial>8005"))
    with pytest.raises(ConfigError, match="polynomial 8005"):
        read_packet_map(folder / simulated.MAP_FILE, bad)


def test_a_clock_correlation_object_maps_whole_and_fractional_seconds():
    clock = ClockCorrelation(
        np.array([100 * NS_PER_S]), np.array([int(EPOCH.tai_ns)]), np.array([0.0]), "one entry"
    )
    assert clock.time_of([101], [0.25]).tai_ns[0] - int(EPOCH.tai_ns) == 1_250_000_000


# --------------------------------------------------------------------------------------------
# The round trip through the command line


@pytest.mark.slow
def test_simulate_packets_ingest_reconstitute_round_trip(tmp_path, capsys):
    sim = tmp_path / "sim"
    assert main(["simulate", "--duration", "600", "--packets", "--out", str(sim)]) == 0
    ingested = tmp_path / "ingested.parquet"
    status = main(
        [
            "ingest",
            str(sim / simulated.PACKET_FILE),
            "--xtce",
            str(sim / simulated.XTCE_FILE),
            "--map",
            str(sim / simulated.MAP_FILE),
            "--clock",
            str(sim / simulated.CLOCK_FILE),
            "--out",
            str(ingested),
        ]
    )
    assert status == 0
    assert "dropped" not in capsys.readouterr().out
    _, definition = read_packet_map(sim / simulated.MAP_FILE, sim / simulated.XTCE_FILE)
    from_csv = read_telemetry(sim / "telemetry.csv")
    from_packets = read_telemetry(ingested)
    assert from_packets.rejected.total() == 0
    assert_same_rows(from_packets, from_csv, definition, CSV_STAMP_NS)

    for name, telemetry in (("csv", sim / "telemetry.csv"), ("packets", ingested)):
        args = ["reconstitute", str(telemetry), "--orbit", str(sim / "orbit.tle")]
        args += ["--spacecraft", str(sim / "spacecraft.toml"), "--out", str(tmp_path / name)]
        assert main(args) == 0
    difference = compare(load_history(tmp_path / "packets"), load_history(tmp_path / "csv"))
    # The solutions differ by what the packets' quantization moves: at most the sun angles'
    # half count.
    sun_half_count_deg = half_count(definition, "FSS_ALPHA")
    assert difference["epochs"] == 601
    assert difference["attitude_difference_deg"]["max"] < sun_half_count_deg


def test_the_writer_refuses_a_value_its_field_cannot_hold(example):
    _, definition = read_packet_map(example[1], example[0])
    with pytest.raises(ConfigError, match=r"FSS_ALPHA: 95\.0 does not fit its 16-bit field"):
        definition.encode({"FSS_ALPHA": 95.0}, apid=321, sequence_count=0)
    with pytest.raises(ConfigError, match="HCI_EDGE_1 has no label 'IN'"):
        definition.encode({"HCI_EDGE_1": "IN"}, apid=321, sequence_count=0)
