"""Reconstitution on a CCSDS OEM that covers the telemetry and no more, and the object the
orbit names carried into the products."""

import json

import pytest

from attrecon.cli import main
from attrecon.orbit import load_orbit, orbit_object, parse_tles
from attrecon.products.aem import read_aem
from attrecon.scenario import load_scenario
from attrecon.simulation.run import simulate
from attrecon.telemetry import read_telemetry
from support.orbits import write_oem

EXIT_USAGE = 2


@pytest.fixture(scope="module")
def arc(tmp_path_factory):
    folder = tmp_path_factory.mktemp("arc")
    simulate(load_scenario("alexis"), folder / "sim", duration_s=120.0, seed=8)
    first, last = read_telemetry(folder / "sim" / "telemetry.csv").span()
    return folder, load_orbit(folder / "sim" / "orbit.tle"), first, last


def _reconstitute(folder, orbit_path, out, capsys):
    sim = folder / "sim"
    code = main(
        ["reconstitute", str(sim / "telemetry.csv"), "--orbit", str(orbit_path), "--out", str(out)]
    )
    return code, capsys.readouterr().err


def test_an_oem_that_covers_the_telemetry_exactly_is_used(arc, capsys):
    folder, tle_orbit, first, last = arc
    oem = folder / "exact.oem"
    write_oem(oem, tle_orbit, first, last, "ALEXIS", "1993-026A")
    code, err = _reconstitute(folder, oem, folder / "solution", capsys)
    assert code == 0, err
    (segment,) = read_aem(folder / "solution" / "attitude.aem")
    assert segment.metadata["OBJECT_ID"] == "1993-026A"
    assert segment.metadata["OBJECT_NAME"] == "ALEXIS"
    summary = json.loads((folder / "solution" / "summary.json").read_text())
    assert summary["object_id"] == "1993-026A" and summary["object_name"] == "ALEXIS"
    # The folder alone serves attitude-at over the whole span, the OEM's ends included.
    out = folder / "at.csv"
    assert main(["attitude-at", str(folder / "solution"), "--step", "10", "--out", str(out)]) == 0


def test_an_oem_short_of_the_telemetry_is_refused_saying_what_it_must_cover(arc, capsys):
    folder, tle_orbit, first, last = arc
    oem = folder / "short.oem"
    write_oem(oem, tle_orbit, first, last - 2.0, "ALEXIS", "1993-026A")
    code, err = _reconstitute(folder, oem, folder / "refused", capsys)
    assert code == EXIT_USAGE
    # Progress lines come first; the error is one line.
    assert [line for line in err.splitlines() if not line.startswith("[")] == [
        line for line in err.splitlines() if line.startswith("attrecon: error: the orbit ")
    ]
    assert "Traceback" not in err
    assert f"it must cover at least {first.utc_iso(3)} .. {last.utc_iso(3)}" in err
    assert not (folder / "refused").exists()


def test_the_object_of_a_tle_file():
    line1 = "1 22638U 93026A   93196.00000000  .00000000  00000-0  10000-4 0  9994"
    line2 = "2 22638  69.8000 117.4946 0002808  90.0000   0.0000 14.44400583    19"

    class Sets:
        def __init__(self, text):
            self.element_sets = parse_tles(text)

    named = orbit_object(Sets(f"0 ALEXIS\n{line1}\n{line2}\n"))
    assert named == {"object_name": "ALEXIS", "object_id": "1993-026A", "catalogue_number": 22638}
    # No designator in columns 10-17 (so another checksum): the catalogue number stands in.
    blank = line1[:9] + " " * 8 + line1[17:68]
    blank += str(sum(int(c) if c.isdigit() else c == "-" for c in blank) % 10)
    anonymous = orbit_object(Sets(f"{blank}\n{line2}\n"))
    assert anonymous == {"object_name": None, "object_id": "22638", "catalogue_number": 22638}
