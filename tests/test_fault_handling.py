"""The estimator's fault handling on short simulated arcs with faults (docs/models/estimator.md,
"Fault handling"): failed sensor spans, the Moon's crossings, a restart after a lost filter
and a reinitialization after a long gap, each checked against the simulator's own list of the
faulty rows (truth_faults.csv)."""

import csv
import json
import re

import numpy as np
import pytest

from attrecon.errors import AttreconError, ConfigError
from attrecon.pipeline import reconstitute
from attrecon.products.aem import read_aem
from attrecon.products.evaluate import Truth, evaluate
from attrecon.products.solution import Solution, read_table
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import simulate
from attrecon.telemetry import read_telemetry
from attrecon.times import Time
from support import arcs

#: Good measurements a failed span may take with it: its recovery window (the default of
#: three consecutive consistent measurements), per span.
RECOVERY_MEASUREMENTS = 3
#: A span starts at the first rejected measurement of the run that opened it, which is the
#: fault's first faulty row or, for a stuck axis whose first readings still agree with the
#: truth within the noise, one of the next few seconds [s].
SPAN_START_SLACK_S = 5.0
#: It ends at the recovery window's last measurement, a few samples after the fault [s].
SPAN_END_SLACK_S = 2.0 + RECOVERY_MEASUREMENTS
#: After a restart the solution's attitude is good again: the arc's own floor on a 900 s arc of
#: alexis is 0.17 deg rms (the spin phase from 15 minutes of data); a lost filter is wrong by
#: tens of degrees.
RESTARTED_RMS_DEG = 0.3


def _scenario(tmp_path, text: str):
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return load_scenario(path)


def _set_ground(spacecraft, key: str, value: float) -> None:
    text = spacecraft.read_text()
    changed, count = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value!r}", text)
    assert count == 1, key
    spacecraft.write_text(changed)


def _rows(folder):
    """Per sensor: the kept telemetry rows' times (ISO) and whether the estimator used each;
    and the truth list's faulty rows (kind, ISO time, fault)."""
    telemetry = read_telemetry(folder / "sim" / "telemetry.csv")
    summary = json.loads((folder / "rec" / "summary.json").read_text())
    epoch = Time.from_utc(summary["epoch_utc"])
    residuals = read_table(folder / "rec" / "residuals.csv")
    sensor = np.asarray(residuals["sensor"]).astype(str)
    reason = np.array(["" if r is None else str(r) for r in residuals["reason"]])
    out = {}
    for kind, time in (
        ("sun", telemetry.sun_time),
        ("mag", telemetry.mag_time),
        ("horizon", telemetry.horizon_time),
    ):
        mine = sensor == kind
        t_res = residuals["t_s"][mine]
        index = np.searchsorted(t_res, time.seconds_since(epoch) - 1e-7)
        out[kind] = {
            "time_utc": time.utc_iso(6),
            "used": np.asarray(residuals["used"])[mine][index].astype(bool),
            "reason": reason[mine][index],
        }
    with open(folder / "sim" / "truth_faults.csv", newline="") as f:
        faulty = [
            (line["kind"], line["time_utc"], line["fault"])
            for line in csv.DictReader(f)
            if line["action"] in ("changed", "inserted")
        ]
    return out, faulty, summary


SENSOR_FAULTS = """
[scenario]
extends = "alexis"
name = "alexis-sensor-faults"

[[coils]]
start_s = 500.0
stop_s = 700.0
dipole_body_A_m2 = [0.0, 0.0, 1.0]

[[truth.faults]]
kind = "mag_stuck_axis"
start_s = 150.0
stop_s = 350.0
axis = "x"

[[truth.faults]]
kind = "mag_coil_offset"
start_s = 450.0
stop_s = 750.0
offset_nT = [150.0, -100.0, 400.0]

[[truth.faults]]
kind = "sun_glint"
start_s = 600.0
stop_s = 630.0
fraction = 1.0
offset_deg = 1.5
"""


def test_persistent_sensor_faults_are_failed_spans_and_good_rows_stay_in_use(tmp_path):
    # A stuck magnetometer axis, the coils' offset on it and a burst of sun glints: each a run
    # of readings the filter would partly accept one by one (the stuck axis agrees with the
    # truth twice a spin; the offset, 440 nT, once the attitude's uncertainty has grown).
    scenario = _scenario(tmp_path, SENSOR_FAULTS)
    folder = arcs.simulate_and_reconstitute(scenario, tmp_path / "arc", 1000.0, 1, False)
    rows, faulty, summary = _rows(folder)
    spans = summary["fault_handling"]["failed_spans"]
    expected = [("mag", 150.0, 350.0), ("mag", 500.0, 700.0), ("sun", 600.0, 630.0)]
    assert [s["sensor"] for s in spans] == [e[0] for e in expected]
    for span, (_, start_s, stop_s) in zip(spans, expected, strict=True):
        assert start_s <= span["start_s"] <= start_s + SPAN_START_SLACK_S, span
        assert stop_s <= span["end_s"] <= stop_s + SPAN_END_SLACK_S, span
        assert span["recovered"]
    # Every faulty row is excluded; of the good ones at most the recovery windows.
    assert faulty
    for kind, time, fault in faulty:
        i = np.flatnonzero(rows[kind]["time_utc"] == time)
        assert len(i) == 1 and not rows[kind]["used"][i[0]], (kind, time, fault)
    faulty_times = {(kind, time) for kind, time, _ in faulty}
    good_excluded = sum(
        1
        for kind, r in rows.items()
        for time, used in zip(r["time_utc"], r["used"], strict=True)
        if not used and (kind, time) not in faulty_times
    )
    assert good_excluded <= RECOVERY_MEASUREMENTS * len(spans)
    counts = summary["measurements"]["mag"]["by_reason"]
    assert counts["failed span"] == sum(
        s["measurements_excluded"] for s in spans if s["sensor"] == "mag"
    )


MOON = """
[scenario]
extends = "alexis-faults"
name = "alexis-moon"

[[truth.faults]]
kind = "moon_in_horizon"
start_s = 0.0
stop_s = 1500.0
"""


def test_the_moons_crossings_are_predicted_and_dropped_as_the_moons(tmp_path):
    # The fault scenario's epoch, near last quarter: the Moon crosses the horizon sensor's
    # sweep (seed 2: twice in the first 1500 s).
    scenario = _scenario(tmp_path, MOON)
    folder = arcs.simulate_and_reconstitute(scenario, tmp_path / "arc", 1500.0, 2, False)
    rows, faulty, summary = _rows(folder)
    moon = {time for kind, time, fault in faulty if fault == "moon_in_horizon"}
    assert len(moon) >= 2
    horizon = rows["horizon"]
    is_moon = np.isin(horizon["time_utc"], list(moon))
    assert np.all(horizon["reason"][is_moon] == "moon")
    # The Earth's crossings are not the Moon's, and are used.
    assert not np.any(horizon["reason"][~is_moon] == "moon")
    assert np.all(horizon["used"][~is_moon])
    assert summary["measurements"]["horizon"]["by_reason"] == {"moon": len(moon)}


BAD_START = """
[scenario]
extends = "alexis"
name = "alexis-bad-start"

[[truth.faults]]
kind = "mag_spike"
time_s = 0.0
size_nT = 20000.0

[[truth.faults]]
kind = "mag_spike"
time_s = 5.0
size_nT = 20000.0
"""


def test_the_start_takes_no_reading_a_fault_changed(tmp_path):
    # The magnetometer's readings at 0 s and 5 s, where the first fixes would be, are 20 000 nT
    # off: their angle to the Sun disagrees with the models' by far more than the knowledge
    # allows, and the start takes the first pair of fixes whose readings agree.
    scenario = _scenario(tmp_path, BAD_START)
    folder = arcs.simulate_and_reconstitute(scenario, tmp_path / "arc", 900.0, 1, True)
    summary = json.loads((folder / "rec" / "summary.json").read_text())
    assert summary["start"]["t_s"] not in (0.0, 5.0)
    assert 0.0 < summary["start"]["t_s"] < 10.0
    assert summary["fault_handling"]["restarts"] == []
    metrics = evaluate(Solution.load(folder / "rec"), Truth.load(folder / "sim"), after_s=100.0)
    assert metrics["attitude_error_deg"]["rms"] < RESTARTED_RMS_DEG


def _turn_about_the_sun(telemetry, times_utc, angle_deg: float) -> None:
    """The magnetometer's readings at ``times_utc`` turned about the Sun's direction of the
    same instant (sensor axes; both sensors are mounted along the body axes): the angle to the
    Sun and the magnitude stay, so nothing but the filter can tell them wrong, and a fix made
    of them is ``angle_deg`` off about the Sun line."""
    with telemetry.open(newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    time, kind = header.index("time_utc"), header.index("kind")
    sun = {r[time]: r for r in rows[1:] if r[kind] == "sun"}
    columns = [header.index(f"mag_{a}_nT") for a in "xyz"]
    alpha, beta = header.index("sun_alpha_deg"), header.index("sun_beta_deg")
    turned = 0
    for r in rows[1:]:
        if r[kind] != "mag" or r[time] not in times_utc:
            continue
        s = sun[r[time]]
        axis = np.array(
            [np.tan(np.radians(float(s[alpha]))), np.tan(np.radians(float(s[beta]))), 1]
        )
        axis /= np.linalg.norm(axis)
        m = np.array([float(r[c]) for c in columns])
        a = np.radians(angle_deg)
        m = m * np.cos(a) + np.cross(axis, m) * np.sin(a) + axis * (axis @ m) * (1 - np.cos(a))
        for c, value in zip(columns, m, strict=True):
            r[c] = repr(float(value))
        turned += 1
    assert turned == len(times_utc)
    with telemetry.open("w", newline="") as f:
        csv.writer(f).writerows(rows)


def test_a_filter_lost_from_its_first_fix_restarts_and_keeps_no_outputs_of_it(tmp_path):
    # The two readings the start's fixes are made of are turned 90 deg about the Sun, which
    # keeps the angle between the Sun and the field that the start checks: the filter starts
    # that far from the truth, every sensor's residuals fail, and after lost_filter_s
    # (shortened to a minute here) the run starts again from a fix of later data. Nothing the
    # lost segment made was right, so the products begin at the restart's fix.
    folder = tmp_path / "arc"
    sim = folder / "sim"
    simulate(load_scenario("alexis"), sim, duration_s=900.0, seed=1)
    _set_ground(sim / "spacecraft.toml", "lost_filter_s", 60.0)
    epoch = read_telemetry(sim / "telemetry.csv").span()[0]
    _turn_about_the_sun(sim / "telemetry.csv", set((epoch + np.array([0.0, 5.0])).utc_iso(6)), 90.0)
    reconstitute(sim / "telemetry.csv", sim / "orbit.tle", folder / "rec")
    summary = json.loads((folder / "rec" / "summary.json").read_text())
    (restart, *_) = summary["fault_handling"]["restarts"]
    assert restart["lost_from_start"]
    assert restart["lost_start"]["t_s"] == 0.0
    assert restart["t_s"] > 0.0
    assert restart["outputs_dropped_utc"] == [
        restart["lost_start"]["time_utc"],
        restart["time_utc"],
    ]
    # The arc's start is the fix that held; the outputs run from it, one a second, none twice.
    assert summary["start"]["t_s"] == restart["t_s"]
    for name in ("attitude.csv", "attitude_filter.csv"):
        t_s = read_table(folder / "rec" / name)["t_s"]
        assert t_s[0] == np.ceil(restart["t_s"]), name
        assert np.all(np.diff(t_s) == 1.0) and t_s[-1] == 900.0, name
    # One record per measurement the stream held; the lost segment's are before the start.
    residuals = read_table(folder / "rec" / "residuals.csv")
    per_measurement = {
        (s, t) for s, t in zip(np.asarray(residuals["sensor"]), residuals["t_s"], strict=True)
    }
    counts = summary["measurements"]
    assert len(per_measurement) == sum(c["available"] for c in counts.values())
    before = np.asarray(residuals["t_s"]) < restart["t_s"]
    assert before.any() and set(np.asarray(residuals["reason"])[before]) == {"before start"}
    metrics = evaluate(Solution.load(folder / "rec"), Truth.load(folder / "sim"), after_s=100.0)
    assert metrics["attitude_error_deg"]["rms"] < RESTARTED_RMS_DEG


LONG_GAP = """
[scenario]
extends = "alexis"
name = "alexis-long-gap"

[[truth.faults]]
kind = "gap"
start_s = 1200.0
stop_s = 2400.0
"""


def test_after_a_long_gap_the_attitude_starts_again_and_the_constants_are_kept(tmp_path):
    # A 20-minute gap against a threshold of 10 minutes (reinitialization_gap_s): the attitude
    # and rate start again at the first fix after it (in the eclipse that follows, from the
    # magnetometer and the limb), the constants carry what the data before the gap told of them.
    scenario = _scenario(tmp_path, LONG_GAP)
    folder = arcs.simulate_and_reconstitute(
        scenario,
        tmp_path / "arc",
        3600.0,
        1,
        True,
        lambda spacecraft: _set_ground(spacecraft, "reinitialization_gap_s", 600.0),
    )
    summary = json.loads((folder / "rec" / "summary.json").read_text())
    (entry,) = summary["fault_handling"]["reinitializations"]
    assert entry["gap_s"] > 1200.0 and entry["t_s"] >= 2400.0
    attitude = read_table(folder / "rec" / "attitude.csv")
    assert np.all(np.diff(attitude["t_s"]) == 1.0)
    parameters = read_table(folder / "rec" / "parameters.csv")
    after = np.flatnonzero(parameters["t_s"] >= entry["t_s"])[0]
    prior_sigma_nT = float(
        re.search(
            r"(?m)^mag_bias_prior_sigma_nT = (.*)$",
            (folder / "sim" / "spacecraft.toml").read_text(),
        ).group(1)
    )
    # The bias is known to a tenth of its prior at the new start: the first segment's
    # information, not the prior's.
    assert parameters["sigma_b_mag_z_nT"][after] < 0.1 * prior_sigma_nT


def test_a_fault_free_arc_has_no_fault_handling_to_report(one_orbit):
    summary = json.loads((one_orbit / "rec" / "summary.json").read_text())
    assert summary["fault_handling"] == {
        "failed_spans": [],
        "restarts": [],
        "reinitializations": [],
    }
    for counts in summary["measurements"].values():
        assert counts["rejected"] == 0


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("failed_span_rejections", 2.5, "whole number"),
        ("recovery_measurements", 4.0, "outside its range"),
        ("lost_filter_s", -1.0, "outside its range"),
    ],
)
def test_fault_handling_knobs_outside_their_ranges_are_refused(tmp_path, key, value, message):
    scenario = load_scenario("alexis")
    folder = tmp_path / "sim"
    simulate(scenario, folder, duration_s=20.0, seed=1)
    _set_ground(folder / "spacecraft.toml", key, value)
    with pytest.raises(ConfigError, match=message):
        load_knowledge(folder / "spacecraft.toml")


SUNLIT_GAP = """
[scenario]
extends = "alexis"
name = "alexis-sunlit-gap"

[[truth.faults]]
kind = "gap"
start_s = 1600.0
stop_s = 2900.0
"""


def test_a_segment_lost_from_its_fix_inside_the_arc_leaves_a_span_without_a_solution(tmp_path):
    # A long gap that ends in sunlight (the eclipse of alexis's first orbit ends at 2861 s),
    # with the two readings of the reinitialization's fix turned 90 deg about the Sun: that
    # segment is lost from its own fix and restarts. The span from its fix to the restart has
    # no solution: the tables skip it, the AEM has a segment on each side, and attitude-at
    # refuses a time inside it and answers on both sides.
    scenario = _scenario(tmp_path, SUNLIT_GAP)

    def shorter_tests(spacecraft):
        _set_ground(spacecraft, "reinitialization_gap_s", 600.0)
        _set_ground(spacecraft, "lost_filter_s", 60.0)

    clean = arcs.simulate_and_reconstitute(
        scenario, tmp_path / "clean", 3600.0, 1, False, shorter_tests
    )
    (reinit,) = json.loads((clean / "rec" / "summary.json").read_text())["fault_handling"][
        "reinitializations"
    ]
    sim = clean / "sim"
    epoch = read_telemetry(sim / "telemetry.csv").span()[0]
    separation_s = load_knowledge(sim / "spacecraft.toml").ground.start_fix_separation_s
    fix_s = np.array([reinit["t_s"], reinit["t_s"] + separation_s])
    _turn_about_the_sun(sim / "telemetry.csv", set((epoch + fix_s).utc_iso(6)), 90.0)
    rec = tmp_path / "rec"
    reconstitute(sim / "telemetry.csv", sim / "orbit.tle", rec, smooth=True)
    summary = json.loads((rec / "summary.json").read_text())
    (restart,) = [r for r in summary["fault_handling"]["restarts"] if r["lost_from_start"]]
    from_s, to_s = restart["lost_start"]["t_s"], restart["t_s"]
    assert from_s == reinit["t_s"] and to_s > from_s
    t_s = read_table(rec / "attitude.csv")["t_s"]
    assert not np.any((t_s >= from_s) & (t_s < to_s - 1e-9))
    segments = read_aem(rec / "attitude.aem")
    assert len(segments) == 2
    assert segments[0].times[-1].seconds_since(epoch) < from_s
    assert abs(segments[1].times[0].seconds_since(epoch) - np.ceil(to_s)) < 1e-6
    solution = Solution.load(rec)
    with pytest.raises(AttreconError, match="has no solution: the filter was lost"):
        solution.attitude_at(epoch + np.array([(from_s + to_s) / 2]))
    q, _, _ = solution.attitude_at(epoch + np.array([from_s - 10.0, to_s + 10.0]))
    assert np.all(np.isfinite(q))
