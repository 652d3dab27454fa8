"""CCSDS Attitude Ephemeris Messages (AEM, CCSDS 504.0-B-2 and -B-1), KVN layout.

The attitude is written as the quaternion of the body frame (``SC_BODY_1``) relative to
EME2000 (the frame bias from GCRS applied, 23 mas) or ICRF (GCRS axes as they are), with the
body-frame angular velocity:

- version 2.0: ``ATTITUDE_TYPE = QUATERNION/ANGVEL``, data lines ``epoch Q1 Q2 Q3 QC
  ANGVEL_X ANGVEL_Y ANGVEL_Z`` (deg/s), ``ANGVEL_FRAME = SC_BODY_1``; the scalar is last, as
  version 2 fixes it;
- version 1.0: ``ATTITUDE_TYPE = QUATERNION/RATE``, ``QUATERNION_TYPE = LAST``,
  ``ATTITUDE_DIR = A2B``, ``RATE_FRAME = REF_FRAME_B``, rates in deg/s.

The quaternion's matrix is the project's passive one: ``x_B = A(q) x_A``, A = EME2000 (or ICRF)
and B = the body; that is the attitude matrix of the CCSDS attitude standards.
"""

from __future__ import annotations

import datetime
import itertools
import re
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pa_csv

from attrecon import __version__, _core
from attrecon.errors import AttreconError
from attrecon.frames import eme2000_to_gcrs_matrix
from attrecon.io import atomic_path, table_from_columns
from attrecon.rotations import compose
from attrecon.textfiles import read_text
from attrecon.times import Time, parse_utc_labels

REF_FRAMES = ("EME2000", "ICRF")
_CCSDS_EPOCH = re.compile(r"^\d{4}-(\d{2}-\d{2}|\d{3})T\d{2}:\d{2}:\d{2}(\.\d*)?Z?$")
#: Digits printed: 1e-12 in a quaternion component is 2e-10 rad, far below any attitude
#: knowledge; rates to 1e-10 deg/s.
_QUATERNION_DIGITS = 12
_RATE_DIGITS = 10


def _q_frame_gcrs(ref_frame: str) -> np.ndarray:
    """q_ref_gcrs: identity for ICRF, the frame bias for EME2000."""
    if ref_frame == "ICRF":
        return np.array([1.0, 0.0, 0.0, 0.0])
    gcrs_from_eme2000 = eme2000_to_gcrs_matrix()
    return _core.dcm_to_quat(gcrs_from_eme2000.T)


def q_body_gcrs_from(q_body_ref: np.ndarray, ref_frame: str) -> np.ndarray:
    """The attitude from GCRS of quaternions read from an AEM whose REF_FRAME_A is
    ``ref_frame`` (EME2000 or ICRF): ``q_body_gcrs = q_body_ref ⊗ q_ref_gcrs``."""
    if ref_frame not in REF_FRAMES:
        raise AttreconError(
            f"the AEM's quaternions are from {ref_frame}; expected one of {', '.join(REF_FRAMES)}"
        )
    return compose(np.atleast_2d(q_body_ref), _q_frame_gcrs(ref_frame))


def _aem_time(time: Time) -> np.ndarray:
    """Time labels as AEM data lines print them: ISO UTC without the ``Z``, as ASCII bytes."""
    return time.utc_iso_bytes(6).astype("S26")  # the 27th byte is the Z


def fixed_point(values: np.ndarray, decimals: int) -> pa.Array:
    """``f"{v:.{decimals}f}"`` of every value as an Arrow string array, the same text as
    Python's formatting (correctly rounded, exact ties to even), without a loop over the
    values: a day of AEM lines took half a second through numpy.savetxt."""
    values = np.asarray(values, dtype=float)
    scale = 10**decimals
    scaled = np.abs(values) * scale
    if not np.all(scaled < 2.0**42):  # NaN, inf or huge: too rare to be worth a fast path
        return pa.array([f"{v:.{decimals}f}" for v in values.tolist()], type=pa.string())
    units = np.rint(scaled)
    # The product is rounded once, by half an ulp (2**-12 below 2**42) at most: only where
    # it lies that close to a half can the rounding go the wrong way; there the exact
    # value decides.
    unsure = np.flatnonzero(np.abs(np.abs(scaled - units) - 0.5) < 1e-3)
    units[unsure] = [round(Fraction(abs(v)) * scale) for v in values[unsure].tolist()]
    whole, fraction = np.divmod(units.astype(np.int64), scale)
    # The sign as Python prints it: also for -0.0 and for what rounds to zero.
    sign = pc.if_else(pa.array(np.signbit(values)), "-", "")
    number = pc.binary_join_element_wise(sign, pc.cast(whole, pa.string()), "")
    if decimals == 0:
        return number
    padded = pc.utf8_lpad(pc.cast(fraction, pa.string()), width=decimals, padding="0")
    return pc.binary_join_element_wise(number, padded, ".")


def write_aem(
    path: str | Path,
    times: Time,
    q_body_gcrs: np.ndarray,
    omega_body_rad_s: np.ndarray,
    object_name: str,
    object_id: str,
    version: int = 2,
    ref_frame: str = "EME2000",
    comments: tuple[str, ...] = (),
    stamps_utc: np.ndarray | None = None,
    segment_starts: tuple[int, ...] = (0,),
    frame_b: str = "SC_BODY_1",
) -> None:
    """Write the epochs as AEM segments (UTC time system), a new one at each index of
    ``segment_starts`` (a span without a solution lies between two segments; nothing may
    interpolate across it). ``stamps_utc`` may pass the ISO strings of ``times`` when the
    caller has them already."""
    if version not in (1, 2):
        raise AttreconError(f"AEM version must be 1 or 2, got {version}")
    if ref_frame not in REF_FRAMES:
        raise AttreconError(f"the AEM reference frame must be one of {REF_FRAMES}, got {ref_frame}")
    bounds = [*segment_starts, len(times)]
    if bounds[0] != 0 or any(b - a < 2 for a, b in itertools.pairwise(bounds)):
        raise AttreconError("an AEM segment needs at least two epochs")
    # q_body_ref = q_body_gcrs ⊗ q_gcrs_ref.
    q_gcrs_ref = _q_frame_gcrs(ref_frame) * np.array([1.0, -1.0, -1.0, -1.0])
    q = compose(q_body_gcrs, q_gcrs_ref)
    q = np.where(q[:, :1] < 0.0, -q, q)
    rate_deg_s = np.degrees(omega_body_rad_s)
    if stamps_utc is None:
        stamps = _aem_time(times)
    else:
        stamps = np.char.rstrip(np.asarray(stamps_utc).astype("S"), b"Z")
    created = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%S")
    header = [
        f"CCSDS_AEM_VERS = {version}.0",
        f"COMMENT Produced by attrecon {__version__}: attitude reconstitution from sun sensor, "
        f"horizon crossings and magnetometer",
        f"CREATION_DATE = {created}",
        "ORIGINATOR = ATTRECON",
    ]

    def metadata(first: str, last: str) -> list[str]:
        lines = [
            "",
            "META_START",
            *(f"COMMENT {c}" for c in comments),
            f"OBJECT_NAME = {object_name}",
            f"OBJECT_ID = {object_id}",
            "CENTER_NAME = EARTH",
            f"REF_FRAME_A = {ref_frame}",
            f"REF_FRAME_B = {frame_b}",
        ]
        if version == 1:
            lines.append("ATTITUDE_DIR = A2B")
        lines += [
            "TIME_SYSTEM = UTC",
            f"START_TIME = {first}",
            f"USEABLE_START_TIME = {first}",
            f"USEABLE_STOP_TIME = {last}",
            f"STOP_TIME = {last}",
        ]
        if version == 2:
            lines += ["ATTITUDE_TYPE = QUATERNION/ANGVEL", f"ANGVEL_FRAME = {frame_b}"]
        else:
            lines += [
                "ATTITUDE_TYPE = QUATERNION/RATE",
                "QUATERNION_TYPE = LAST",
                "RATE_FRAME = REF_FRAME_B",
            ]
        return [
            *lines,
            "INTERPOLATION_METHOD = HERMITE",
            "INTERPOLATION_DEGREE = 3",
            "META_STOP",
            "",
            "DATA_START",
        ]

    # The data lines are a space-separated table without a header, written by Arrow.
    options = pa_csv.WriteOptions(include_header=False, delimiter=" ", quoting_style="none")
    with atomic_path(path) as temporary, open(temporary, "wb") as out:
        out.write("\n".join(header).encode())
        for a, b in itertools.pairwise(bounds):
            out.write(
                (
                    "\n" + "\n".join(metadata(stamps[a].decode(), stamps[b - 1].decode())) + "\n"
                ).encode()
            )
            lines = {"epoch": stamps[a:b]}
            for name, k in (("q1", 1), ("q2", 2), ("q3", 3), ("qc", 0)):
                lines[name] = fixed_point(q[a:b, k], _QUATERNION_DIGITS)
            for axis in range(3):
                lines[f"rate_{axis}"] = fixed_point(rate_deg_s[a:b, axis], _RATE_DIGITS)
            pa_csv.write_csv(table_from_columns(lines), out, options)
            out.write(b"DATA_STOP\n")


@dataclass(frozen=True)
class AemSegment:
    metadata: dict
    times: Time
    q_body_ref: np.ndarray
    rate_body_deg_s: np.ndarray | None


#: The attitude types read, and the numbers after the epoch on each of their data lines.
_DATA_FIELDS = {
    "QUATERNION": 4,
    "QUATERNION/ANGVEL": 7,
    "QUATERNION/RATE": 7,
    "QUATERNION/DERIVATIVE": 8,
}


def read_aem(path: str | Path) -> list[AemSegment]:
    """Read the quaternion segments of a KVN AEM (versions 1 and 2; UTC or TAI): the header
    (``CCSDS_AEM_VERS`` first), then segments of ``META_START`` ... ``META_STOP`` and
    ``DATA_START`` ... ``DATA_STOP``. Anything out of that order, a data line that is not an
    epoch and the attitude type's numbers, or a value that is not a finite number raises an
    :class:`AttreconError` naming the line."""
    path = Path(path)
    if not path.is_file():
        raise AttreconError(f"the AEM file {path} does not exist")
    version = None
    segments, metadata, rows, state, meta_line = [], {}, [], "header", 0
    for number, raw in enumerate(read_text(path).lstrip("\ufeff").splitlines(), start=1):
        line = raw.strip()
        if not line or line == "COMMENT" or line.startswith("COMMENT "):
            continue
        where = f"{path}, line {number}"
        if version is None:
            key, equals, value = line.partition("=")
            if key.strip() != "CCSDS_AEM_VERS" or not equals:
                raise AttreconError(
                    f"{path} is not an AEM: its first line is {line[:60]!r}, not "
                    "CCSDS_AEM_VERS = <version>"
                )
            if value.strip() not in ("1.0", "2.0"):
                raise AttreconError(
                    f"{where}: CCSDS_AEM_VERS is {value.strip()!r}; attrecon reads 1.0 and 2.0"
                )
            version = float(value)
        elif line == "META_START":
            if state not in ("header", "between"):
                raise AttreconError(f"{where}: META_START inside a {state} block")
            metadata, state, meta_line = {}, "meta", number
        elif line == "META_STOP":
            if state != "meta":
                raise AttreconError(f"{where}: META_STOP without a META_START before it")
            state = "after meta"
        elif line == "DATA_START":
            if state != "after meta":
                raise AttreconError(f"{where}: DATA_START must follow a META_STOP")
            rows, state = [], "data"
        elif line == "DATA_STOP":
            if state != "data":
                raise AttreconError(f"{where}: DATA_STOP without a DATA_START before it")
            segments.append(_segment(path, version, metadata, rows, meta_line))
            state = "between"
        elif state in ("header", "meta"):
            key, equals, value = line.partition("=")
            if not equals or not key.strip():
                raise AttreconError(f"{where}: expected KEYWORD = value, found {line[:60]!r}")
            if state == "meta":
                metadata[key.strip()] = value.strip()
        elif state == "data":
            rows.append((number, line.split()))
        else:
            raise AttreconError(
                f"{where}: expected {'DATA_START' if state == 'after meta' else 'META_START'}, "
                f"found {line[:60]!r}"
            )
    if version is None:
        raise AttreconError(f"{path} is not an AEM (no CCSDS_AEM_VERS line)")
    if state not in ("header", "between"):
        raise AttreconError(f"{path} ends inside a {state} block")
    if not segments:
        raise AttreconError(f"{path} holds no segment (META_START ... DATA_STOP)")
    return segments


def _segment(path, version, metadata, rows, meta_line) -> AemSegment:
    where = f"{path}, segment at line {meta_line}"
    kind = metadata.get("ATTITUDE_TYPE", "")
    if kind not in _DATA_FIELDS:
        raise AttreconError(
            f"{where}: ATTITUDE_TYPE is {kind or 'missing'}; attrecon reads "
            f"{', '.join(_DATA_FIELDS)}"
        )
    system = metadata.get("TIME_SYSTEM")
    if system not in ("UTC", "TAI"):
        raise AttreconError(f"{where}: TIME_SYSTEM {system} is not UTC or TAI")
    if not rows:
        raise AttreconError(f"{where}: the segment has no data lines")
    order = metadata.get("QUATERNION_TYPE", "LAST")
    if version < 2 and order not in ("FIRST", "LAST"):
        raise AttreconError(f"{where}: QUATERNION_TYPE is {order}; expected FIRST or LAST")
    scalar_first = version < 2 and order == "FIRST"
    count = _DATA_FIELDS[kind]
    stamps, values = [], np.empty((len(rows), count))
    for k, (number, fields) in enumerate(rows):
        if len(fields) != count + 1:
            raise AttreconError(
                f"{path}, line {number}: a {kind} data line has an epoch and {count} numbers, "
                f"found {len(fields)} fields"
            )
        try:
            values[k] = [float(v) for v in fields[1:]]
        except ValueError as exc:
            raise AttreconError(
                f"{path}, line {number}: not a number in {' '.join(fields)}"
            ) from exc
        if not np.all(np.isfinite(values[k])):
            raise AttreconError(f"{path}, line {number}: a value is not finite")
        stamps.append(fields[0])
    try:
        times = _to_time(stamps, system, where)
    except AttreconError as exc:
        raise AttreconError(f"{path}: {exc}") from exc
    four = values[:, :4]
    q = four if scalar_first else np.column_stack([four[:, 3], four[:, :3]])
    rates = values[:, 4:7] if count >= 7 and kind != "QUATERNION/DERIVATIVE" else None
    return AemSegment(metadata, times, q, rates)


def _to_time(stamps: list[str], system: str, where: str) -> Time:
    """CCSDS epochs (calendar or day-of-year) on UTC or TAI."""
    for stamp in stamps:
        if not _CCSDS_EPOCH.match(stamp):
            raise AttreconError(
                f"{where}: the epoch {stamp!r} is not a CCSDS epoch (YYYY-MM-DDThh:mm:ss[.d] or "
                "YYYY-DDDThh:mm:ss[.d])"
            )
    if system == "UTC":
        return Time.from_utc(stamps)
    labels, leap = parse_utc_labels(stamps)
    if leap.any():
        raise AttreconError(f"{where}: a TAI epoch reads second 60; TAI has no leap seconds")
    # TAI labels count uniformly from the TAI epoch of Time.
    return Time((labels - np.datetime64("2000-01-01T00:00:00", "ns")).astype(np.int64))
