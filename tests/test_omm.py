"""CCSDS OMM element sets (KVN, XML, JSON, CSV) against the TLE of the same elements, OMM
histories, and Alpha-5 catalogue numbers."""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from sgp4 import omm as sgp4_omm
from sgp4.alpha5 import from_alpha5
from sgp4.api import Satrec

from attrecon.cli import main
from attrecon.errors import TleError
from attrecon.orbit import TleOrbit, load_orbit, parse_omm, parse_tles, tle_checksum
from attrecon.times import Time

AUTHORITIES = Path(__file__).parent / "authorities"
SGP4_DIR = AUTHORITIES / "sgp4"
VANGUARD_TLE = SGP4_DIR / "vanguard_1.tle"
HISTORY = AUTHORITIES / "tle-history" / "sat000052191.txt"
#: The same elements through the same initialisation: the states must agree bit for bit.
IDENTICAL = 0.0
#: python-sgp4's OMM initialisation takes the epoch as one float of days since 1949 (about
#: 0.5 us of rounding, 4 mm along a 7.5 km/s orbit); attrecon keeps the day and its fraction.
SGP4_OMM_EPOCH_ROUNDING_KM = 1e-5

#: The KVN fields in the order of CCSDS 502.0-B-3's OMM table (metadata, mean elements, TLE
#: parameters).
KVN_ORDER = (
    "OBJECT_NAME",
    "OBJECT_ID",
    "CENTER_NAME",
    "REF_FRAME",
    "TIME_SYSTEM",
    "MEAN_ELEMENT_THEORY",
    "EPOCH",
    "MEAN_MOTION",
    "ECCENTRICITY",
    "INCLINATION",
    "RA_OF_ASC_NODE",
    "ARG_OF_PERICENTER",
    "MEAN_ANOMALY",
    "EPHEMERIS_TYPE",
    "CLASSIFICATION_TYPE",
    "NORAD_CAT_ID",
    "ELEMENT_SET_NO",
    "REV_AT_EPOCH",
    "BSTAR",
    "MEAN_MOTION_DOT",
    "MEAN_MOTION_DDOT",
)


def sample_fields() -> dict:
    with (SGP4_DIR / "sample_omm.csv").open() as file:
        return next(sgp4_omm.parse_csv(file))


def kvn_text(sets: list[dict]) -> str:
    messages = []
    for fields in sets:
        lines = ["CCSDS_OMM_VERS = 2.0", "CREATION_DATE = 2024-01-01T00:00:00", "ORIGINATOR = TEST"]
        lines.append("COMMENT written by the test from the tracking network's CSV fields")
        for key in KVN_ORDER:
            if key in fields:
                unit = {"MEAN_MOTION": " [rev/day]", "INCLINATION": " [deg]"}.get(key, "")
                lines.append(f"{key} = {fields[key]}{unit}")
        messages.append("\n".join(lines))
    return "\n\n".join(messages) + "\n"


def json_text(sets: list[dict]) -> str:
    """As the tracking network writes JSON: numbers as numbers, names and dates as strings."""
    text_keys = {"OBJECT_NAME", "OBJECT_ID", "EPOCH", "CLASSIFICATION_TYPE"}

    def number(text: str):
        return int(text) if text.lstrip("-").isdigit() else float(text)

    return json.dumps(
        [{k: v if k in text_keys else number(v) for k, v in fields.items()} for fields in sets]
    )


def csv_text(sets: list[dict]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(sets[0]))
    writer.writeheader()
    writer.writerows(sets)
    return buffer.getvalue()


def xml_text(sets: list[dict]) -> str:
    meta = ("OBJECT_NAME", "OBJECT_ID", "CENTER_NAME", "REF_FRAME", "TIME_SYSTEM")
    mean = KVN_ORDER[6:13]
    segments = []
    for fields in sets:
        fields = {"CENTER_NAME": "EARTH", "REF_FRAME": "TEME", "TIME_SYSTEM": "UTC", **fields}

        def block(keys, fields=fields):
            return "".join(f"<{k}>{fields[k]}</{k}>" for k in keys if k in fields)

        segments.append(
            f"<omm id='CCSDS_OMM_VERS' version='2.0'><header/><body><segment>"
            f"<metadata>{block(meta)}<MEAN_ELEMENT_THEORY>SGP4</MEAN_ELEMENT_THEORY></metadata>"
            f"<data><meanElements>{block(mean)}</meanElements>"
            f"<tleParameters>{block(KVN_ORDER[13:])}</tleParameters></data>"
            f"</segment></body></omm>"
        )
    return f"<?xml version='1.0'?><ndm>{''.join(segments)}</ndm>"


WRITERS = {"kvn": kvn_text, "json": json_text, "csv": csv_text, "xml": xml_text}


def day_of_states(orbit, start: Time):
    return orbit.state_teme(start + np.arange(0.0, 86400.0, 300.0))


def test_the_same_element_set_as_tle_and_as_omm_gives_identical_states(tmp_path):
    tle = load_orbit(VANGUARD_TLE)
    r_tle, v_tle = day_of_states(tle, tle.epochs[0])
    files = [SGP4_DIR / "sample_omm.csv", SGP4_DIR / "sample_omm.xml"]
    for layout in ("kvn", "json"):
        path = tmp_path / f"vanguard.{layout}"
        path.write_text(WRITERS[layout]([sample_fields()]))
        files.append(path)
    for path in files:
        orbit = load_orbit(path)
        assert isinstance(orbit, TleOrbit)
        assert orbit.satnum == 5 and orbit.element_sets[0].name == "VANGUARD 1"
        assert orbit.epochs[0] == tle.epochs[0]
        r, v = day_of_states(orbit, tle.epochs[0])
        np.testing.assert_allclose(r, r_tle, rtol=0, atol=IDENTICAL, err_msg=path.name)
        np.testing.assert_allclose(v, v_tle, rtol=0, atol=IDENTICAL, err_msg=path.name)


def test_the_json_sample_agrees_with_sgp4s_own_omm_reader(tmp_path):
    path = tmp_path / "vanguard.json"
    shutil.copyfile(SGP4_DIR / "sample_omm.json", path)
    orbit = TleOrbit(load_orbit(path).element_sets, opsmode="i")
    fields = json.loads(path.read_text())[0]
    reference = Satrec()
    sgp4_omm.initialize(reference, {k: str(v) for k, v in fields.items()})
    times = orbit.epochs[0] + np.arange(0.0, 86400.0, 600.0)
    r, _ = orbit.state_teme(times)
    jd, fraction = times.utc_jd()
    _, r_reference, _ = reference.sgp4_array(np.asarray(jd), np.asarray(fraction))
    np.testing.assert_allclose(r, r_reference, rtol=0, atol=SGP4_OMM_EPOCH_ROUNDING_KM)


def history_fields(count: int) -> tuple[list, list[dict]]:
    """The first ``count`` sets of a real TLE history and the same sets as OMM fields."""
    sets = parse_tles(HISTORY.read_text(), str(HISTORY))[:count]
    fields = []
    for s in sets:
        year = int(s.international_designator[:2])
        fields.append(
            {
                "OBJECT_NAME": "SUCHAI-3",
                "OBJECT_ID": f"{1900 + year + 100 * (year < 57)}-{s.international_designator[2:]}",
                "EPOCH": s.epoch.utc_iso(6)[:-1],
                "MEAN_MOTION": repr(s.mean_motion_rev_day),
                "ECCENTRICITY": repr(s.eccentricity),
                "INCLINATION": repr(s.inclination_deg),
                "RA_OF_ASC_NODE": repr(s.raan_deg),
                "ARG_OF_PERICENTER": repr(s.arg_perigee_deg),
                "MEAN_ANOMALY": repr(s.mean_anomaly_deg),
                "EPHEMERIS_TYPE": str(s.ephemeris_type),
                "CLASSIFICATION_TYPE": s.classification,
                "NORAD_CAT_ID": str(s.satnum),
                "ELEMENT_SET_NO": str(s.element_number),
                "REV_AT_EPOCH": str(s.revolution_number),
                "BSTAR": repr(s.bstar_per_earth_radius),
                "MEAN_MOTION_DOT": repr(s.ndot_over_2_rev_day2),
                "MEAN_MOTION_DDOT": repr(s.nddot_over_6_rev_day3),
            }
        )
    return sets, fields


@pytest.mark.parametrize("layout", sorted(WRITERS))
def test_a_file_of_several_omms_is_read_as_a_history(tmp_path, layout):
    sets, fields = history_fields(6)
    tle = TleOrbit(sets)
    path = tmp_path / f"history.{layout}"
    path.write_text(WRITERS[layout](fields))
    orbit = load_orbit(path)
    assert len(orbit.element_sets) == len(tle.element_sets)
    np.testing.assert_array_equal(orbit.epochs.tai_ns, tle.epochs.tai_ns)
    # Across the history's span, so that every set serves some of the times.
    times = tle.epochs[0] + np.linspace(0.0, tle.epochs[-1] - tle.epochs[0] + 3600.0, 97)
    np.testing.assert_array_equal(orbit.set_index(times), tle.set_index(times))
    r, v = orbit.state_teme(times)
    r_tle, v_tle = tle.state_teme(times)
    np.testing.assert_allclose(r, r_tle, rtol=0, atol=IDENTICAL)
    np.testing.assert_allclose(v, v_tle, rtol=0, atol=IDENTICAL)


def test_several_satellites_in_one_omm_need_a_choice(tmp_path):
    other = {**sample_fields(), "NORAD_CAT_ID": "6", "OBJECT_NAME": "OTHER"}
    path = tmp_path / "two.csv"
    path.write_text(csv_text([sample_fields(), other]))
    with pytest.raises(Exception, match="satellites 5, 6"):
        load_orbit(path)
    assert load_orbit(path, satnum=6).element_sets[0].name == "OTHER"


def alpha5_pair(text: str) -> str:
    """The Vanguard TLE with its catalogue number written as ``text`` (checksums redone)."""
    lines = VANGUARD_TLE.read_text().splitlines()[1:]
    out = []
    for line in lines:
        body = line[:2] + text + line[7:68]
        out.append(body + str(tle_checksum(body)))
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("alpha5", ["A0005", "H1234", "J0000", "P4321", "Z9999"])
def test_alpha5_catalogue_numbers_parse_as_sgp4s_alpha5_reader_reads_them(alpha5):
    (element_set,) = parse_tles(alpha5_pair(alpha5), "alpha5.tle")
    assert element_set.satnum == from_alpha5(alpha5)


def test_an_alpha5_tle_and_the_omm_of_its_number_give_the_states_of_the_plain_set(tmp_path):
    plain = load_orbit(VANGUARD_TLE)
    path = tmp_path / "alpha5.tle"
    path.write_text(alpha5_pair("A0005"))
    alpha = load_orbit(path)
    kvn = tmp_path / "alpha5.omm"
    kvn.write_text(kvn_text([{**sample_fields(), "NORAD_CAT_ID": str(from_alpha5("A0005"))}]))
    r_plain, _ = day_of_states(plain, plain.epochs[0])
    for orbit in (alpha, load_orbit(kvn)):
        assert orbit.satnum == from_alpha5("A0005")
        r, _ = day_of_states(orbit, plain.epochs[0])
        np.testing.assert_allclose(r, r_plain, rtol=0, atol=IDENTICAL)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"MEAN_MOTION": ""}, "lacks MEAN_MOTION"),
        ({"BSTAR": "", "EPOCH": ""}, "lacks EPOCH, BSTAR"),
        ({"ECCENTRICITY": "1.5"}, "ECCENTRICITY is 1.5"),
        ({"INCLINATION": "north"}, "INCLINATION reads 'north'"),
        ({"EPOCH": "2020-13-45T00:00:00"}, "EPOCH '2020-13-45T00:00:00' is not a UTC time"),
        ({"MEAN_ELEMENT_THEORY": "SGP4-XP"}, "MEAN_ELEMENT_THEORY is SGP4-XP"),
    ],
)
def test_a_bad_omm_names_its_field(change, message):
    fields = {**sample_fields(), **change}
    fields = {k: v for k, v in fields.items() if v}
    with pytest.raises(TleError, match=message):
        parse_omm(kvn_text([fields]), "bad.omm")


def test_an_omm_missing_a_field_is_one_line_and_exit_2_at_the_command_line(tmp_path, capsys):
    fields = sample_fields()
    del fields["MEAN_MOTION"]
    path = tmp_path / "bad.json"
    path.write_text(json_text([fields]))
    status = main(
        [
            "environment",
            "--tle",
            str(path),
            "--start",
            "2020-10-13T05:00:00Z",
            "--stop",
            "2020-10-13T06:00:00Z",
            "--out",
            str(tmp_path / "env.csv"),
        ]
    )
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and "lacks MEAN_MOTION" in err and "VANGUARD 1" in err
    assert not (tmp_path / "env.csv").exists()
