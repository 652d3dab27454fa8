"""Property-based tests of every reader of a file a user hands in: TLE, CCSDS OEM and AEM,
telemetry (CSV and Parquet), spacecraft and scenario TOML, IERS finals tables.

The property, for arbitrary input and for valid files mutated a few edits at a time: the
reader returns, or raises an :class:`AttreconError` (the documented errors, errors.py), within
a bounded time; what it returns holds no value that is not a number; and the command line,
given such a file, exits 0 or 2, and with 2 prints one line and no traceback. An input that
once broke a reader stays here as an ``@example``.

Profiles and budgets: conftest.py beside this file.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import signal
import tempfile
import warnings
from importlib import resources
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pa_parquet
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from attrecon import toml_writer
from attrecon.cli import main
from attrecon.errors import AttreconError, AttreconWarning
from attrecon.orbit import load_orbit
from attrecon.products.aem import read_aem, write_aem
from attrecon.scenario import load_knowledge, load_scenario
from attrecon.simulation.run import simulate, spacecraft_knowledge
from attrecon.telemetry import COLUMNS, read_telemetry
from attrecon.times import Time, _iers_data_dir, earth_orientation, use_earth_orientation_file

#: Examples per reader (the profile's, conftest.py) and per command: a reader call takes
#: milliseconds, a command tens to hundreds.
READER_EXAMPLES = settings.default.max_examples
COMMAND_EXAMPLES = max(READER_EXAMPLES // 12, 1)
#: Longer than any reader or command takes on these small files, by far: past it, a hang.
READER_SECONDS = 20
COMMAND_SECONDS = 120

START_UTC = "1993-07-15T00:00:00Z"
STOP_UTC = "1993-07-15T00:01:00Z"

# Tokens that readers tend to meet in the wild or choke on.
NASTY_TOKENS = (
    "",
    " ",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e309",
    "-1e309",
    "1e-320",
    "-0",
    "0",
    "99999999999999999999",
    "-1",
    "1.5",
    "x",
    "\t",
    ",",
    "=",
    "#",
    '"',
    "[",
    "]",
    "{",
    "}",
    "1993-02-30T00:00:00Z",
    "1969-12-31T23:59:59Z",
    "1899-01-01T00:00:00Z",
    "2300-01-01T00:00:00Z",
    "1993-07-15T23:59:60Z",
    "1993-196T00:00:00",
    "\x00",
    "é",
    "\ufeff",
    "META_START",
    "META_STOP",
    "DATA_START",
    "DATA_STOP",
    "COVARIANCE_START",
    "COMMENT",
    "1 ",
    "2 ",
    "true",
    "[1.0, 2.0]",
    "time_utc",
    "kind",
    "sun",
    "mag",
    "horizon",
    "in",
    "out",
)


@st.composite
def mutated(draw, text: str, max_edits: int = 4) -> str:
    """``text`` after a few line and token edits: what a hand edit, a truncated transfer or
    a misbehaving exporter makes of a valid file."""
    lines = text.split("\n")
    for _ in range(draw(st.integers(1, max_edits))):
        if not lines:
            lines = [""]
        at = draw(st.integers(0, len(lines) - 1))
        edit = draw(
            st.sampled_from(
                ("token", "token", "token", "delete", "duplicate", "swap", "char", "cut", "line")
            )
        )
        if edit == "token":
            tokens = lines[at].split(" ") if " " in lines[at] else lines[at].split(",")
            sep = " " if " " in lines[at] else ","
            k = draw(st.integers(0, len(tokens) - 1))
            tokens[k] = draw(st.sampled_from(NASTY_TOKENS) | st.text(max_size=6))
            lines[at] = sep.join(tokens)
        elif edit == "delete":
            del lines[at]
        elif edit == "duplicate":
            lines.insert(at, lines[at])
        elif edit == "swap":
            other = draw(st.integers(0, len(lines) - 1))
            lines[at], lines[other] = lines[other], lines[at]
        elif edit == "char":
            line = lines[at]
            k = draw(st.integers(0, len(line)))
            lines[at] = line[:k] + draw(st.characters()) + line[k + 1 :]
        elif edit == "cut":
            lines = lines[: at + 1]
            lines[at] = lines[at][: draw(st.integers(0, len(lines[at])))]
        else:
            lines[at] = draw(st.sampled_from(NASTY_TOKENS) | st.text(max_size=40))
    return "\n".join(lines)


def contents(seed: str) -> st.SearchStrategy:
    """Mutations of the seed (most examples), arbitrary text, and arbitrary bytes."""
    return st.one_of(
        mutated(seed),
        mutated(seed),
        mutated(seed),
        st.text(max_size=400),
        st.binary(max_size=400),
    )


@contextlib.contextmanager
def within(seconds: int):
    """Fail instead of hanging: SIGALRM interrupts a call that runs past ``seconds``."""

    def expire(signum, frame):
        raise TimeoutError(f"no answer within {seconds} s: the reader hangs")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@contextlib.contextmanager
def only_documented_errors(seconds: int = READER_SECONDS):
    """The block may raise an AttreconError (and warn of a stated fallback); anything else
    fails the test, and so does any other warning (numpy computing with what is not a
    number, a library's guess about a format): that is how a silent wrong number starts."""
    with within(seconds), warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", AttreconWarning)
        with contextlib.suppress(AttreconError):
            yield


def write(path: Path, content: str | bytes) -> Path:
    if isinstance(content, str):
        content = content.encode("utf-8", errors="surrogatepass")
    path.write_bytes(content)
    return path


# --------------------------------------------------------------------------------------------
# Inputs that broke a reader once (the regression examples)

_AEM_HEAD = (
    "CCSDS_AEM_VERS = 2.0\nMETA_START\nOBJECT_NAME = ALEXIS\nOBJECT_ID = 1993-026A\n"
    "CENTER_NAME = EARTH\nREF_FRAME_A = EME2000\nREF_FRAME_B = SC_BODY_1\n"
    "TIME_SYSTEM = {system}\nATTITUDE_TYPE = QUATERNION/ANGVEL\nMETA_STOP\n"
)
_AEM_LINE = "{epoch} 0.0 0.0 0.0 1.0 0.0 0.0 0.12\n"
_AEM_UTC = _AEM_HEAD.format(system="UTC")
_AEM_ROW = _AEM_LINE.format(epoch="1993-07-15T00:00:00.000000")
#: A data line too short for its type; data without DATA_START; a version line without its
#: "="; no version line; a TAI epoch past the years a label holds (it wrapped to 1815).
AEM_REGRESSIONS = (
    _AEM_UTC + "DATA_START\nnan\n" + _AEM_ROW + "DATA_STOP\n",
    _AEM_UTC + _AEM_ROW + "DATA_STOP\n",
    _AEM_UTC.replace("CCSDS_AEM_VERS = 2.0", "CCSDS_AEM_VERS  2.0")
    + "DATA_START\n"
    + _AEM_ROW
    + "DATA_STOP\n",
    _AEM_UTC.replace("CCSDS_AEM_VERS = 2.0", " = 2.0") + "DATA_START\n" + _AEM_ROW + "DATA_STOP\n",
    _AEM_HEAD.format(system="TAI")
    + "DATA_START\n"
    + _AEM_LINE.format(epoch="9999-01-01T00:00:00")
    + "DATA_STOP\n",
)


#: A valid spacecraft file and scenario, to change one value at a time: an integer too large
#: for a float (the finiteness check itself failed on it), nan and inf in arrays (a centre of
#: pressure of nan reached the simulator).
SPACECRAFT_TEXT = toml_writer.dumps(spacecraft_knowledge(load_scenario("alexis")))
SCENARIO_TEXT = resources.files("attrecon").joinpath("scenarios", "alexis.toml").read_text()


def _mag_rows(stamp: str) -> str:
    """Forty magnetometer rows, one a second, stamped ``stamp.format(second)``: enough for
    the reader's block parser (blocks of more than 32 stamps go to numpy whole)."""
    rows = [f"{stamp.format(k)},mag,,,100.0,200.0,300.0,,,," for k in range(40)]
    return "\n".join([",".join(COLUMNS), *rows]) + "\n"


#: Stamps with a UTC offset, which the format does not have: numpy's parser shifted them to
#: UTC with a warning and the rows were used five hours off. Stamps with trailing garbage:
#: numpy took it for a time zone and warned (a UserWarning on the terminal) before refusing.
TELEMETRY_OFFSET_STAMPS = _mag_rows("1993-07-15T00:00:{:02d}.000000+05:00")
TELEMETRY_GARBAGE_STAMPS = _mag_rows("1993-07-15T00:00:{:02d}.000000Zx")
#: A header naming a column twice (found by the coverage-guided fuzzer, benchmarks/fuzz/):
#: Arrow refuses to pick one of the two, with a KeyError.
TELEMETRY_TWICE_NAMED = _mag_rows("1993-07-15T00:00:{:02d}Z").replace("horizon_edge", "kind", 1)


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = io.BytesIO()
    pa_parquet.write_table(table, sink)
    return sink.getvalue()


def _not_utf8_text(data: bytes) -> pa.Array:
    """A string array whose one cell holds ``data`` as it is (Arrow checks nothing here)."""
    offsets = pa.py_buffer(np.array([0, len(data)], dtype=np.int32))
    return pa.Array.from_buffers(pa.string(), 1, [None, offsets, pa.py_buffer(data)])


#: A time cell that is not UTF-8: Parquet's reader passes it on, and decoding it failed.
PARQUET_TABLE_REGRESSION = pa.table({"time_utc": _not_utf8_text(b"\xb1\x99"), "kind": ["sun"]})
#: A column name that is not UTF-8 (the file's bytes changed in place).
PARQUET_BYTES_REGRESSION = _parquet_bytes(
    pa.table({"time_utc": ["1993-07-15T00:00:00Z"], "kind": ["mag"], "mag_x_nT": [1.0]})
).replace(b"mag_x_nT", b"mag_x_n\xff")


# --------------------------------------------------------------------------------------------
# Valid files of every kind, made once


_SEED_FOLDER = tempfile.TemporaryDirectory(prefix="attrecon-fuzz-seeds-")


@functools.cache
def seeds() -> dict[str, Path]:
    """One valid file of every kind (a 30 s simulation and what goes with it), made on first
    use: the strategies below draw from them only when a test runs."""
    folder = Path(_SEED_FOLDER.name)
    simulate(load_scenario("alexis"), folder / "sim", duration_s=30.0, seed=1)
    simulate(
        load_scenario("alexis"),
        folder / "psim",
        duration_s=30.0,
        seed=1,
        telemetry_format="parquet",
    )
    sim = folder / "sim"
    orbit = load_orbit(sim / "orbit.tle")
    times = Time.grid(Time.from_utc(START_UTC) - 120.0, Time.from_utc(STOP_UTC) + 120.0, 60.0)
    r, v = orbit.state_gcrs(times)
    stamps = [s.rstrip("Z") for s in times.utc_iso(3)]
    oem = [
        "CCSDS_OEM_VERS = 2.0",
        "CREATION_DATE = 2024-01-01T00:00:00",
        "ORIGINATOR = attrecon tests",
        "META_START",
        "OBJECT_NAME = ALEXIS",
        "OBJECT_ID = 1993-026A",
        "CENTER_NAME = EARTH",
        "REF_FRAME = EME2000",
        "TIME_SYSTEM = UTC",
        f"START_TIME = {stamps[0]}",
        f"STOP_TIME = {stamps[-1]}",
        "INTERPOLATION = HERMITE",
        "INTERPOLATION_DEGREE = 5",
        "META_STOP",
        *(
            f"{s} {' '.join(f'{x:.6f}' for x in rr)} {' '.join(f'{x:.9f}' for x in vv)}"
            for s, rr, vv in zip(stamps, r, v, strict=True)
        ),
    ]
    write(folder / "orbit.oem", "\n".join(oem) + "\n")
    spin = np.radians(7.2) * np.arange(len(times))
    q = np.column_stack([np.cos(spin / 2), 0 * spin, 0 * spin, np.sin(spin / 2)])
    omega = np.tile([0.0, 0.0, np.radians(7.2 / 60.0)], (len(times), 1))
    write_aem(folder / "attitude.aem", times, q, omega, "ALEXIS", "1993-026A")
    finals = (_iers_data_dir() / "finals2000A.all").read_text().splitlines()
    first = next(i for i, line in enumerate(finals) if line[7:12] == "49180")
    write(folder / "finals.all", "\n".join(finals[first : first + 8]) + "\n")
    write(folder / "scenario.toml", SCENARIO_TEXT)
    return {
        "tle": sim / "orbit.tle",
        "oem": folder / "orbit.oem",
        "aem": folder / "attitude.aem",
        "telemetry_csv": sim / "telemetry.csv",
        "telemetry_parquet": folder / "psim" / "telemetry.parquet",
        "spacecraft": sim / "spacecraft.toml",
        "scenario": folder / "scenario.toml",
        "finals": folder / "finals.all",
    }


def files_like(kind: str) -> st.SearchStrategy:
    """Contents for a file of ``kind``: mutations of the valid seed, arbitrary text or bytes."""
    return st.deferred(lambda: contents(seeds()[kind].read_text()))


# --------------------------------------------------------------------------------------------
# The readers


def _check_orbit(path: Path) -> None:
    orbit = load_orbit(path)
    span = orbit.span
    at = Time.from_utc(START_UTC) if span is None else span[0]
    r, v = orbit.state_gcrs(Time(np.atleast_1d(at.tai_ns)))
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(v))


@settings(max_examples=READER_EXAMPLES)
@given(content=files_like("tle"))
def test_tle_files(tmp_path, content):
    path = write(tmp_path / "orbit.tle", content)
    with only_documented_errors():
        _check_orbit(path)


@settings(max_examples=READER_EXAMPLES)
@given(content=files_like("oem"))
def test_oem_files(tmp_path, content):
    path = write(tmp_path / "orbit.oem", content)
    with only_documented_errors():
        _check_orbit(path)


@settings(max_examples=READER_EXAMPLES)
@given(content=files_like("aem"))
@example(content=AEM_REGRESSIONS[0])
@example(content=AEM_REGRESSIONS[1])
@example(content=AEM_REGRESSIONS[2])
@example(content=AEM_REGRESSIONS[3])
@example(content=AEM_REGRESSIONS[4])
def test_aem_files(tmp_path, content):
    path = write(tmp_path / "attitude.aem", content)
    with only_documented_errors():
        for segment in read_aem(path):
            assert segment.q_body_ref.ndim == 2 and segment.q_body_ref.shape[1] == 4
            assert len(segment.times) == len(segment.q_body_ref)
            assert np.all(np.isfinite(segment.q_body_ref))


def _check_telemetry(path: Path) -> None:
    telemetry = read_telemetry(path)
    for times, values in (
        (telemetry.sun_time, telemetry.sun_alpha_deg),
        (telemetry.sun_time, telemetry.sun_beta_deg),
        (telemetry.mag_time, telemetry.mag_sensor_nT),
        (telemetry.horizon_time, telemetry.horizon_earth_in),
        (telemetry.coil_time, telemetry.coil_dipole_body_A_m2),
    ):
        assert len(times) == len(values)
        assert np.all(np.diff(times.tai_ns) > 0)
        assert np.all(np.isfinite(np.asarray(values, dtype=float)))


@settings(max_examples=READER_EXAMPLES)
@given(content=files_like("telemetry_csv"))
@example(content=TELEMETRY_OFFSET_STAMPS)
@example(content=TELEMETRY_GARBAGE_STAMPS)
@example(content=TELEMETRY_TWICE_NAMED)
def test_telemetry_csv_files(tmp_path, content):
    path = write(tmp_path / "telemetry.csv", content)
    with only_documented_errors():
        _check_telemetry(path)


# Parquet: whole tables of any column types and values, and the bytes of a valid file cut or
# changed.
_CELL = {
    "string": st.one_of(st.none(), st.sampled_from(NASTY_TOKENS), st.text(max_size=30)),
    "float": st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
    "int": st.one_of(st.none(), st.integers(-(2**63), 2**63 - 1)),
    "bool": st.one_of(st.none(), st.booleans()),
}
_ARROW = {
    "string": [pa.string(), pa.large_string()],
    "float": [pa.float64(), pa.float32()],
    "int": [pa.int64(), pa.int8()],
    "bool": [pa.bool_()],
}
_TIMESTAMP_TYPES = [
    pa.timestamp("s"),
    pa.timestamp("ms", "UTC"),
    pa.timestamp("us"),
    pa.timestamp("ns", "Europe/Paris"),
]


@st.composite
def parquet_tables(draw) -> pa.Table:
    rows = draw(st.integers(0, 12))
    names = draw(
        st.lists(st.sampled_from([*COLUMNS, "extra"]), min_size=1, max_size=12, unique=True)
    )
    columns = {}
    for name in names:
        if name == "time_utc" and draw(st.booleans()):
            kind = draw(st.sampled_from(_TIMESTAMP_TYPES))
            cells = draw(
                st.lists(
                    st.one_of(st.none(), st.integers(-(2**62), 2**62)), min_size=rows, max_size=rows
                )
            )
            array = pa.array(cells, type=pa.int64())
            columns[name] = array.cast(kind, safe=False)
            continue
        kind = draw(st.sampled_from(list(_CELL)))
        cells = draw(st.lists(_CELL[kind], min_size=rows, max_size=rows))
        arrow_type = draw(st.sampled_from(_ARROW[kind]))
        try:
            columns[name] = pa.array(cells, type=arrow_type)
        except (pa.ArrowInvalid, OverflowError):
            columns[name] = pa.array(cells, type=_ARROW[kind][0])
    return pa.table(columns)


@settings(max_examples=READER_EXAMPLES)
@given(table=parquet_tables())
@example(table=PARQUET_TABLE_REGRESSION)
def test_telemetry_parquet_tables(tmp_path, table):
    path = tmp_path / "telemetry.parquet"
    try:
        pa_parquet.write_table(table, path)
    except pa.ArrowInvalid:  # a timestamp Parquet cannot store: no file to read
        assume(False)
    with only_documented_errors():
        _check_telemetry(path)


@st.composite
def damaged_bytes(draw, data: bytes) -> bytes:
    edit = draw(st.sampled_from(("cut", "flip", "splice")))
    at = draw(st.integers(0, len(data) - 1))
    if edit == "cut":
        return data[:at]
    if edit == "flip":
        return data[:at] + bytes([data[at] ^ draw(st.integers(1, 255))]) + data[at + 1 :]
    return data[:at] + draw(st.binary(max_size=64)) + data[at:]


@settings(max_examples=READER_EXAMPLES // 3)
@given(content=st.deferred(lambda: damaged_bytes(seeds()["telemetry_parquet"].read_bytes())))
@example(content=PARQUET_BYTES_REGRESSION)
def test_telemetry_parquet_bytes(tmp_path, content):
    path = write(tmp_path / "telemetry.parquet", content)
    with only_documented_errors():
        _check_telemetry(path)


def assert_finite_everywhere(value, where="") -> None:
    """Every number a configuration reader returned is finite (TOML reads nan and inf)."""
    if dataclasses.is_dataclass(value):
        for item in dataclasses.fields(value):
            assert_finite_everywhere(getattr(value, item.name), f"{where}.{item.name}")
    elif isinstance(value, dict):
        for key, item in value.items():
            assert_finite_everywhere(item, f"{where}.{key}")
    elif isinstance(value, list | tuple):
        for k, item in enumerate(value):
            assert_finite_everywhere(item, f"{where}[{k}]")
    elif isinstance(value, float | np.ndarray) and np.asarray(value).dtype.kind == "f":
        assert np.all(np.isfinite(value)), f"{where} = {value!r}"


@settings(max_examples=READER_EXAMPLES)
@given(content=files_like("spacecraft"))
@example(content=SPACECRAFT_TEXT.replace("rate_hz = 1.0", "rate_hz = 99999999999999999999", 1))
@example(content=SPACECRAFT_TEXT.replace("[[9.0,", "[[nan,", 1))
@example(content=SPACECRAFT_TEXT.replace("[1.0, 0.0, 0.0, 0.0]", "[inf, 0.0, 0.0, 0.0]", 1))
def test_spacecraft_files(tmp_path, content):
    path = write(tmp_path / "spacecraft.toml", content)
    with only_documented_errors():
        assert_finite_everywhere(load_knowledge(path))


@settings(max_examples=READER_EXAMPLES)
@given(content=files_like("scenario"))
@example(
    content=SCENARIO_TEXT.replace(
        "centre_of_pressure_body_m = [0.02,", "centre_of_pressure_body_m = [nan,"
    )
)
def test_scenario_files(tmp_path, content):
    path = write(tmp_path / "scenario.toml", content)
    with only_documented_errors():
        scenario = load_scenario(path)
        assert_finite_everywhere(scenario)
        scenario.orbit.tle_lines(scenario.epoch)


@settings(max_examples=READER_EXAMPLES)
@given(content=files_like("finals"))
def test_finals_files(tmp_path, content):
    path = write(tmp_path / "finals.all", content)
    try:
        with only_documented_errors():
            use_earth_orientation_file(path)
            table = earth_orientation()
            assert np.all(np.diff(table.mjd_utc) > 0)
            for values in (table.ut1_minus_tai_s, table.xp_arcsec, table.yp_arcsec):
                assert np.all(np.isfinite(values))
    finally:
        use_earth_orientation_file(None)


# --------------------------------------------------------------------------------------------
# The command line


def run_command(args: list[str]) -> tuple[int, str]:
    """Exit status and standard error of ``attrecon ARGS``."""
    err = io.StringIO()
    with (
        within(COMMAND_SECONDS),
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
        warnings.catch_warnings(),
    ):
        code = main(args)
    use_earth_orientation_file(None)
    return code, err.getvalue()


def assert_clean_exit(code: int, err: str) -> None:
    """0, or 2 with one error line (progress and warning lines aside), and no traceback. The
    one documented exception: a bad TLE line is shown under the TLE layout, on indented
    lines that follow the error's (docs/conventions.md)."""
    assert code in (0, 2), err
    assert "Traceback" not in err
    if code == 0:  # progress and stated fallbacks only: no library's warning
        assert all(line.startswith(("[", "attrecon: warning:")) for line in err.splitlines()), err
    else:
        lines = [
            line for line in err.splitlines() if not line.startswith(("[", "attrecon: warning:"))
        ]
        assert lines[0].startswith("attrecon: error: "), err
        assert len(lines) == 1 or "A TLE line" in lines[1], err
        assert sum(line.startswith("attrecon: error:") for line in lines) == 1, err


def environment_args(out: Path) -> list[str]:
    return ["--start", START_UTC, "--stop", STOP_UTC, "--step", "30", "--out", str(out)]


@settings(max_examples=COMMAND_EXAMPLES)
@given(content=files_like("tle"))
def test_command_on_tle_files(tmp_path, content):
    path = write(tmp_path / "orbit.tle", content)
    assert_clean_exit(
        *run_command(["environment", "--tle", str(path), *environment_args(tmp_path / "e.csv")])
    )


@settings(max_examples=COMMAND_EXAMPLES)
@given(content=files_like("oem"))
def test_command_on_oem_files(tmp_path, content):
    path = write(tmp_path / "orbit.oem", content)
    assert_clean_exit(
        *run_command(["environment", "--oem", str(path), *environment_args(tmp_path / "e.csv")])
    )


@settings(max_examples=COMMAND_EXAMPLES)
@given(content=files_like("finals"))
def test_command_on_finals_files(tmp_path, content):
    path = write(tmp_path / "finals.all", content)
    args = ["--eop", str(path), "environment", "--tle", str(seeds()["tle"])]
    assert_clean_exit(*run_command([*args, *environment_args(tmp_path / "e.csv")]))


@settings(max_examples=COMMAND_EXAMPLES)
@given(content=files_like("aem"))
def test_command_on_aem_files(tmp_path, content):
    path = write(tmp_path / "attitude.aem", content)
    assert_clean_exit(*run_command(["compare", str(path), str(seeds()["aem"])]))


def reconstitute_args(tmp_path, telemetry=None, spacecraft=None) -> list[str]:
    return [
        "reconstitute",
        str(telemetry or seeds()["telemetry_csv"]),
        "--orbit",
        str(seeds()["tle"]),
        "--spacecraft",
        str(spacecraft or seeds()["spacecraft"]),
        "--no-smooth",
        "--out",
        str(tmp_path / "solution"),
    ]


@settings(max_examples=COMMAND_EXAMPLES)
@given(content=files_like("telemetry_csv"))
def test_command_on_telemetry_files(tmp_path, content):
    path = write(tmp_path / "telemetry.csv", content)
    assert_clean_exit(*run_command(reconstitute_args(tmp_path, telemetry=path)))


@settings(max_examples=COMMAND_EXAMPLES)
@given(table=parquet_tables())
def test_command_on_parquet_telemetry(tmp_path, table):
    path = tmp_path / "telemetry.parquet"
    try:
        pa_parquet.write_table(table, path)
    except pa.ArrowInvalid:
        assume(False)
    assert_clean_exit(*run_command(reconstitute_args(tmp_path, telemetry=path)))


@settings(max_examples=COMMAND_EXAMPLES)
@given(content=files_like("spacecraft"))
def test_command_on_spacecraft_files(tmp_path, content):
    path = write(tmp_path / "sc.toml", content)
    assert_clean_exit(*run_command(reconstitute_args(tmp_path, spacecraft=path)))


@settings(max_examples=COMMAND_EXAMPLES)
@given(content=files_like("scenario"))
def test_command_on_scenario_files(tmp_path, content):
    path = write(tmp_path / "scenario.toml", content)
    args = ["simulate", "--scenario", str(path), "--duration", "20", "--out", str(tmp_path / "s")]
    assert_clean_exit(*run_command(args))
