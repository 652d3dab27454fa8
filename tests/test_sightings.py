"""Payload sightings: the telemetry kind and its checks, the spacecraft file's sighting frames,
the simulator's truth sightings and their use by the filter."""

import csv
import json
import re

import numpy as np
import pytest

from attrecon import _core
from attrecon.errors import ConfigError
from attrecon.pipeline import reconstitute
from attrecon.rotations import compose, from_rotation_vector
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import simulate
from attrecon.simulation.sightings import load_catalog, radec_unit_vectors
from attrecon.telemetry import COLUMNS, SIGHTING_COLUMNS, off_boresight_deg, read_telemetry
from attrecon.times import Time

HEADER = ",".join((*COLUMNS, *SIGHTING_COLUMNS))
FRAMES = {"payload": 4.0}


def _sighting(time, frame="payload", ra=10.0, dec=-20.0, alpha=0.001, beta=-1.5):
    return ",".join(
        [time, "sighting", *[""] * (len(COLUMNS) - 2), frame, *map(str, (ra, dec, alpha, beta))]
    )


def _mag(time):
    return ",".join([time, "mag", "", "", "1.0", "2.0", "3.0", "", "", "", "", "", "", "", "", ""])


def _write(tmp_path, rows):
    path = tmp_path / "t.csv"
    path.write_text("\n".join([HEADER, *rows]) + "\n")
    return path


def test_sightings_are_read_with_their_frame_and_source(tmp_path):
    path = _write(
        tmp_path,
        [_mag("1993-07-15T00:00:00Z"), _sighting("1993-07-15T00:00:01.25Z", alpha=0.5, beta=-1.5)],
    )
    t = read_telemetry(path, sighting_fields_of_view_deg=FRAMES)
    assert t.counts() == {"sun": 0, "mag": 1, "horizon": 0, "coil": 0, "sighting": 1}
    assert list(t.sighting_frame) == ["payload"]
    assert t.sighting_alpha_deg[0] == 0.5 and t.sighting_beta_deg[0] == -1.5
    assert t.sighting_ref_ra_deg[0] == 10.0 and t.sighting_ref_dec_deg[0] == -20.0
    assert t.sighting_time[0].utc_iso(6) == "1993-07-15T00:00:01.250000Z"
    assert not t.rejected


def test_bad_sightings_are_dropped_and_counted_by_reason(tmp_path):
    rows = [_mag(f"1993-07-15T00:00:{s:02d}Z") for s in range(5)]
    rows += [
        _sighting("1993-07-15T00:00:01.5Z", frame="camera"),
        _sighting("1993-07-15T00:00:02.5Z", alpha=3.5, beta=3.5),  # 4.9 deg off the boresight
        _sighting("1993-07-15T00:00:03.5Z", ra=360.0),
        _sighting("1993-07-15T00:00:03.6Z", dec=-91.0),
        _sighting("1993-07-15T00:00:03.7Z", alpha="nan"),
        _sighting("1993-07-15T00:00:04.5Z", alpha=2.0, beta=-3.0),  # 3.6 deg: inside
    ]
    t = read_telemetry(_write(tmp_path, rows), sighting_fields_of_view_deg=FRAMES)
    assert len(t.sighting_time) == 1 and t.sighting_alpha_deg[0] == 2.0
    r = t.rejected
    assert r["sighting: frame not declared in the spacecraft file's [sighting_frames]"] == 1
    assert r["sighting: angles outside the frame's field of view"] == 1
    assert sum(n for k, n in r.items() if k.startswith("sighting: ref_ra_deg")) == 2
    assert (
        r["sighting: sight_alpha_deg or sight_beta_deg missing, not a number or beyond 90 deg"] == 1
    )
    # Without the spacecraft file's frames no sighting is used, and every one is counted.
    t = read_telemetry(_write(tmp_path, rows))
    assert len(t.sighting_time) == 0
    assert t.rejected.total() == r.total() + 1


def test_sighting_rows_without_their_columns_are_refused(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(",".join(COLUMNS) + "\n1993-07-15T00:00:00Z,sighting" + "," * 9 + "\n")
    with pytest.raises(Exception, match="sighting rows but no frame column"):
        read_telemetry(path, sighting_fields_of_view_deg=FRAMES)


def test_off_boresight_angle():
    np.testing.assert_allclose(off_boresight_deg(np.array([3.0]), np.array([0.0])), [3.0])
    # s = (tan a, tan b, 1): 45 deg both ways is atan(sqrt 2) off the boresight.
    np.testing.assert_allclose(
        off_boresight_deg(np.array([45.0]), np.array([45.0])), np.degrees(np.arctan(np.sqrt(2)))
    )


@pytest.fixture(scope="module")
def nominal_arc(tmp_path_factory):
    """Ten minutes of alexis-sightings-nominal, seed 3, reconstituted with the payload's
    tables."""
    folder = tmp_path_factory.mktemp("sightings")
    simulate(load_scenario("alexis-sightings-nominal"), folder / "sim", duration_s=600.0, seed=3)
    reconstitute(
        folder / "sim" / "telemetry.csv",
        folder / "sim" / "orbit.tle",
        folder / "rec",
        frame="payload",
    )
    return folder


def test_simulated_sightings_cross_the_frames_centre_line_inside_its_field_of_view(nominal_arc):
    scenario = load_scenario("alexis-sightings-nominal")
    t = read_telemetry(nominal_arc / "sim" / "telemetry.csv", sighting_fields_of_view_deg=FRAMES)
    assert not t.rejected
    # About four stars a spin of 50 s in a band of +-4 deg.
    assert 20 < len(t.sighting_time) < 120
    noise = scenario.sighting_frames["payload"].noise_deg
    # At the crossing the scan angle is the noise alone.
    assert np.std(t.sighting_alpha_deg) < 2.0 * noise
    assert np.all(off_boresight_deg(t.sighting_alpha_deg, t.sighting_beta_deg) <= 4.0)
    catalog = load_catalog()
    sources = set(zip(catalog.ra_deg, catalog.dec_deg, strict=True))
    assert all(
        pair in sources for pair in zip(t.sighting_ref_ra_deg, t.sighting_ref_dec_deg, strict=True)
    )
    # The truth attitude puts each source on the frame's y-z plane at its time, to the
    # aberration (< 0.006 deg) and the truth record's interpolation.
    truth = np.genfromtxt(nominal_arc / "sim" / "truth.csv", delimiter=",", names=True)
    epoch = Time.from_utc(scenario.epoch.utc_iso(9))
    t_s = t.sighting_time.seconds_since(epoch)
    second = np.round(t_s).astype(int)
    q = np.column_stack([truth[f"q_{c}_body_gcrs"][second] for c in "wxyz"])
    omega = np.column_stack([truth[f"omega_{c}_body_rad_s"][second] for c in "xyz"])
    # Turn each sampled attitude to the sighting's time about the body rate (first order).
    q = compose(from_rotation_vector(omega * (t_s - second)[:, None]), q)
    q_frame = compose(np.array([0.5, 0.5, 0.5, 0.5]), q)
    u = radec_unit_vectors(t.sighting_ref_ra_deg, t.sighting_ref_dec_deg)
    s = np.einsum("nij,nj->ni", _core.quat_to_dcm(q_frame), u)
    scan_deg = np.degrees(np.arctan2(s[:, 0], s[:, 2]))
    assert np.max(np.abs(scan_deg - t.sighting_alpha_deg)) < 0.05


def test_the_filter_uses_the_sightings_and_reports_them(nominal_arc):
    summary = json.loads((nominal_arc / "rec" / "summary.json").read_text())
    counts = summary["measurements"]["sighting"]
    assert counts["available"] > 20 and counts["used"] >= 0.95 * counts["available"]
    assert summary["sensors_used"]["sighting"] is True
    with open(nominal_arc / "rec" / "residuals.csv", encoding="utf-8") as handle:
        rows = [r for r in csv.DictReader(handle) if r["sensor"] == "sighting"]
    used = [r for r in rows if r["used"] == "true"]
    assert {r["component"] for r in used} == {"alpha", "beta"}
    normalized = np.array([float(r["prefit"]) / float(r["innovation_sigma"]) for r in used])
    # Each prefit residual against its own 1-sigma: unit scatter when the models hold.
    assert 0.5 < np.sqrt(np.mean(normalized**2)) < 2.0


def test_an_uncertain_frame_beside_another_is_refused_clearly(nominal_arc, tmp_path):
    spacecraft = (nominal_arc / "sim" / "spacecraft.toml").read_text()
    path = tmp_path / "spacecraft.toml"
    second = spacecraft.split("[sighting_frames.payload]")[1].replace("= 0.0", "= 0.1", 1)
    path.write_text(
        spacecraft.replace("alignment_prior_deg = 0.0", "alignment_prior_deg = 0.1")
        + "\n[sighting_frames.camera]"
        + second
    )
    with pytest.raises(
        ConfigError, match=re.escape("or a single sighting frame with an uncertain")
    ):
        reconstitute(
            nominal_arc / "sim" / "telemetry.csv",
            nominal_arc / "sim" / "orbit.tle",
            tmp_path / "rec",
            spacecraft_path=path,
        )


def test_a_rotation_of_the_body_frame_moves_the_inertia_and_the_misalignments():
    from attrecon.estimation.config import frame_coupling, inertia_coupling, inertia_elements

    knowledge = load_scenario("alexis-sightings")
    inertia = knowledge.spacecraft.inertia_kg_m2
    epsilon = np.array([2e-6, -1e-6, 3e-6])
    a = _core.quat_to_dcm(from_rotation_vector(epsilon[None, :]))[0]
    moved = inertia_elements(a @ inertia @ a.T) - inertia_elements(inertia)
    np.testing.assert_allclose(inertia_coupling(inertia) @ epsilon, moved, rtol=1e-4, atol=1e-14)
    # A sensor's misalignment relative to the turned body: θ' = θ − A_s ε.
    coupling = frame_coupling(knowledge)
    q_sun = knowledge.sun_sensor.q_sensor_body
    a_sun = _core.quat_to_dcm(np.asarray(q_sun)[None, :])[0]
    np.testing.assert_allclose(coupling[9:12], -a_sun)


def test_an_uncertain_payload_mounting_is_estimated_with_the_body(tmp_path):
    from attrecon.estimation.config import aligning_frame
    from attrecon.products.solution import Solution, read_table

    scenario = load_scenario("alexis-sightings")
    assert aligning_frame(scenario).name == "payload"
    simulate(scenario, tmp_path / "sim", duration_s=600.0, seed=2)
    reconstitute(
        tmp_path / "sim" / "telemetry.csv",
        tmp_path / "sim" / "orbit.tle",
        tmp_path / "rec",
        frame="payload",
    )
    summary = json.loads((tmp_path / "rec" / "summary.json").read_text())
    turn = summary["body_from_sighting_frame"]
    assert turn["frame"] == "payload"
    # The body frame's turn is known no better than the payload's mounting prior (0.1 deg).
    sigma_deg = np.degrees(np.sqrt(np.diag(turn["covariance_body_rad2"])))
    assert np.all(sigma_deg <= 0.1 + 1e-9) and np.all(sigma_deg > 0.01)
    # The payload's table is the filter's own body with the nominal mounting: the body's table
    # turned back by ε.
    body = Solution.load(tmp_path / "rec")
    payload = read_table(tmp_path / "rec" / "attitude_payload.csv")
    q_payload = np.column_stack([payload[f"q_{c}_payload_gcrs"] for c in "wxyz"])
    epsilon = np.asarray(turn["rotation_vector_body_rad"])
    q_filter_body = compose(from_rotation_vector(epsilon[None, :]), body.q_body_gcrs)
    expected = compose(np.array([0.5, 0.5, 0.5, 0.5]), q_filter_body)
    expected = np.where(expected[:, :1] < 0, -expected, expected)
    np.testing.assert_allclose(q_payload, expected, atol=1e-12)
    # attitude-at in the payload frame: the body's turned by the payload's estimated mounting.
    from attrecon.cli import main

    out = tmp_path / "at.csv"
    arguments = ["attitude-at", str(tmp_path / "rec"), "--step", "60", "--frame", "payload"]
    assert main([*arguments, "--out", str(out)]) == 0
    at = read_table(out)
    q_at = np.column_stack([at[f"q_{c}_payload_gcrs"] for c in "wxyz"])[:3]
    np.testing.assert_allclose(q_at, q_payload[:121:60][:3], atol=1e-9)
    # The body's sigma holds the turn's, the payload's does not.
    sigma_body = body.sigma_att_body_deg
    sigma_payload = np.column_stack([payload[f"sigma_att_{a}_payload_deg"] for a in "xyz"])
    assert np.all(sigma_body[:, [1, 2, 0]] > sigma_payload)


@pytest.mark.parametrize(
    "table, message",
    [
        ("[sighting_frames.sun]\n", "a sighting frame's name is a lower-case identifier"),
        ("[sighting_frames.Payload]\n", "a sighting frame's name is a lower-case identifier"),
        (
            "[sighting_frames.payload]\nq_frame_body = [1, 0, 0, 0]\nalignment_prior_deg = 0\n"
            "noise_deg = 0\nfield_of_view_half_deg = 4\n",
            "needs a positive noise for every sighting frame",
        ),
        (
            "[sighting_frames.payload]\nq_frame_body = [1, 0, 0, 0]\nalignment_prior_deg = 0\n"
            "noise_deg = 0.01\nfield_of_view_half_deg = 4\nextra = 1\n",
            "unknown key sighting_frames.payload.extra",
        ),
    ],
)
def test_bad_sighting_frames_are_refused(nominal_arc, tmp_path, table, message):
    spacecraft = (nominal_arc / "sim" / "spacecraft.toml").read_text()
    path = tmp_path / "spacecraft.toml"
    path.write_text(spacecraft.split("[sighting_frames.payload]")[0] + table)
    with pytest.raises(ConfigError, match=message):
        load_knowledge(path)


def test_the_payload_frames_tables_are_the_body_turned_by_its_mounting(nominal_arc):
    from attrecon.products.solution import Solution, read_table

    solution = Solution.load(nominal_arc / "rec")
    table = read_table(nominal_arc / "rec" / "attitude_payload.csv")
    q_payload = np.column_stack([table[f"q_{c}_payload_gcrs"] for c in "wxyz"])
    expected = compose(np.array([0.5, 0.5, 0.5, 0.5]), solution.q_body_gcrs)
    expected = np.where(expected[:, :1] < 0, -expected, expected)
    np.testing.assert_allclose(q_payload, expected, atol=1e-15)
    # The payload's z is body x, its x body y: the sigmas are the body's, permuted.
    sigma = np.column_stack([table[f"sigma_att_{a}_payload_deg"] for a in "xyz"])
    np.testing.assert_allclose(sigma, solution.sigma_att_body_deg[:, [1, 2, 0]], rtol=1e-12)
    omega = np.column_stack([table[f"omega_{a}_payload_rad_s"] for a in "xyz"])
    np.testing.assert_allclose(omega, solution.omega_body_rad_s[:, [1, 2, 0]], atol=1e-18)
    aem = (nominal_arc / "rec" / "attitude_payload.aem").read_text()
    assert "REF_FRAME_B = PAYLOAD" in aem
    assert (nominal_arc / "rec" / "attitude_filter_payload.csv").is_file()


def test_attitude_at_in_a_named_frame(nominal_arc, tmp_path):
    from attrecon.cli import main
    from attrecon.products.solution import read_table

    out = tmp_path / "at.csv"
    arguments = ["attitude-at", str(nominal_arc / "rec"), "--step", "60", "--frame", "payload"]
    assert main([*arguments, "--out", str(out)]) == 0
    at = read_table(out)
    table = read_table(nominal_arc / "rec" / "attitude_payload.csv")
    # At the solution's own epochs attitude-at gives the epoch's attitude.
    for c in "wxyz":
        np.testing.assert_allclose(
            at[f"q_{c}_payload_gcrs"][:3], table[f"q_{c}_payload_gcrs"][:121:60][:3], atol=1e-9
        )
    bad = ["attitude-at", str(nominal_arc / "rec"), "--step", "60", "--frame", "camera"]
    assert main([*bad, "--out", str(tmp_path / "x.csv")]) == 2
    assert not (tmp_path / "x.csv").exists()


def test_sightings_round_trip_through_csv_and_parquet(nominal_arc, tmp_path):
    from attrecon.telemetry import write_telemetry

    t = read_telemetry(nominal_arc / "sim" / "telemetry.csv", sighting_fields_of_view_deg=FRAMES)
    for name in ("t.parquet", "t.csv"):
        write_telemetry(tmp_path / name, t)
        back = read_telemetry(tmp_path / name, sighting_fields_of_view_deg=FRAMES)
        assert back.counts() == t.counts()
        np.testing.assert_array_equal(back.sighting_time.tai_ns, t.sighting_time.tai_ns)
        np.testing.assert_array_equal(back.sighting_alpha_deg, t.sighting_alpha_deg)
        np.testing.assert_array_equal(back.sighting_ref_dec_deg, t.sighting_ref_dec_deg)
        assert list(back.sighting_frame) == list(t.sighting_frame)
    # A file without sightings keeps the columns it always had.
    t.sighting_time = t.sighting_time[:0]
    write_telemetry(tmp_path / "plain.csv", t)
    assert (tmp_path / "plain.csv").read_text().splitlines()[0] == ",".join(COLUMNS)
