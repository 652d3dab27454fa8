"""``attrecon compare``: two attitude histories against each other, at the epochs they share.

Either side may be a solution folder (its ``attitude.csv``), an attitude table (a solution's
``attitude.csv`` or ``attitude_filter.csv``), a simulator's output folder (its ``truth.csv``)
or a CCSDS AEM (any solution's, ours or another tool's). The differences are those of
``attrecon evaluate`` with B in the truth's place: the principal angle of ``q_A ⊗ q_B⁻¹``,
the angle between the body +z axes and the twist about +z; and the rates' difference
relative to B's rate where both carry rates.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attrecon.errors import AttreconError
from attrecon.products.aem import q_body_gcrs_from, read_aem
from attrecon.products.evaluate import attitude_difference, common_epochs, statistics
from attrecon.products.solution import AXES, read_table
from attrecon.rotations import conjugate
from attrecon.times import Time


@dataclass(frozen=True)
class AttitudeHistory:
    """Attitude (and rate, when known) of the body against time."""

    source: str
    times: Time
    q_body_gcrs: np.ndarray
    omega_body_rad_s: np.ndarray | None


def _from_table(path: Path, source: str) -> AttitudeHistory:
    table = read_table(path)
    quaternion = [f"q_{a}_body_gcrs" for a in "wxyz"]
    missing = [c for c in ("time_utc", *quaternion) if c not in table]
    if missing:
        raise AttreconError(f"{path} has no column {missing[0]}: not an attitude table")
    rates = [f"omega_{a}_body_rad_s" for a in AXES]
    return AttitudeHistory(
        source=source,
        times=Time.from_utc(table["time_utc"].astype(str)),
        q_body_gcrs=np.column_stack([table[c] for c in quaternion]).astype(float),
        omega_body_rad_s=(
            np.column_stack([table[c] for c in rates]).astype(float)
            if all(c in table for c in rates)
            else None
        ),
    )


def _from_aem(path: Path) -> AttitudeHistory:
    segments = read_aem(path)
    if not segments:
        raise AttreconError(f"{path} holds no attitude segment")
    quaternions, rates = [], []
    for segment in segments:
        # A2B (the default, and all of version 2) rotates the inertial frame into the body;
        # B2A the other way.
        body_to_ref = segment.metadata.get("ATTITUDE_DIR", "A2B") == "B2A"
        q_body_ref = conjugate(segment.q_body_ref) if body_to_ref else segment.q_body_ref
        frame = segment.metadata.get("REF_FRAME_A", "")
        try:
            quaternions.append(q_body_gcrs_from(q_body_ref, frame))
        except AttreconError as exc:
            raise AttreconError(f"{path}: {exc}") from exc
        in_body = segment.metadata.get("RATE_FRAME", "REF_FRAME_B") == "REF_FRAME_B"
        if segment.rate_body_deg_s is not None and in_body and not body_to_ref:
            rates.append(np.radians(segment.rate_body_deg_s))
    return AttitudeHistory(
        source=str(path),
        times=Time(np.concatenate([np.atleast_1d(s.times.tai_ns) for s in segments])),
        q_body_gcrs=np.concatenate(quaternions),
        omega_body_rad_s=np.concatenate(rates) if len(rates) == len(segments) else None,
    )


#: How far a quaternion read back may be from unit norm: the tables' 17 digits and an AEM's
#: printed ones are far inside it; anything outside is a corrupt row.
UNIT_NORM_TOLERANCE = 1e-6


def _checked(history: AttitudeHistory) -> AttitudeHistory:
    """The history with every quaternion checked and the epochs in time order (a table may
    come sorted otherwise; the common epochs are found on sorted times)."""
    norm = np.linalg.norm(history.q_body_gcrs, axis=1)
    bad = np.flatnonzero(~(np.abs(norm - 1.0) <= UNIT_NORM_TOLERANCE))
    if bad.size:
        raise AttreconError(
            f"{history.source}: data row {bad[0] + 1} holds a quaternion of norm "
            f"{norm[bad[0]]:.6g}; expected unit quaternions (within {UNIT_NORM_TOLERANCE:g})"
        )
    tai_ns = np.atleast_1d(history.times.tai_ns)
    if np.all(np.diff(tai_ns) >= 0):
        return history
    order = np.argsort(tai_ns, kind="stable")
    omega = history.omega_body_rad_s
    return AttitudeHistory(
        source=history.source,
        times=Time(tai_ns[order]),
        q_body_gcrs=history.q_body_gcrs[order],
        omega_body_rad_s=None if omega is None else omega[order],
    )


def load_history(path: str | Path) -> AttitudeHistory:
    """An attitude history from a solution or simulator folder, an attitude table or an AEM."""
    return _checked(_load_history(Path(path)))


def _load_history(path: Path) -> AttitudeHistory:
    if path.is_dir():
        for name in ("attitude.csv", "truth.csv"):
            if (path / name).is_file():
                return _from_table(path / name, f"{path / name}")
        raise AttreconError(f"{path} holds neither attitude.csv (a solution) nor truth.csv")
    if not path.is_file():
        raise AttreconError(f"{path} does not exist")
    if path.suffix.lower() == ".aem":
        return _from_aem(path)
    if path.suffix.lower() in (".csv", ".parquet"):
        return _from_table(path, str(path))
    raise AttreconError(
        f"{path}: compare reads a solution or simulator folder, an attitude table (.csv, "
        f".parquet) or a CCSDS AEM (.aem)"
    )


def compare(a: AttitudeHistory, b: AttitudeHistory, after_s: float = 0.0) -> dict:
    """The differences of A from B at their common epochs from ``after_s`` after the later of
    the two starts."""
    ia, ib = common_epochs(a.times, b.times)
    if ia.size == 0:
        raise AttreconError(
            f"{a.source} and {b.source} share no epoch (to the microsecond); resample one at the "
            f"other's times with attrecon attitude-at --times"
        )
    start_ns = max(np.atleast_1d(a.times.tai_ns)[0], np.atleast_1d(b.times.tai_ns)[0])
    late = np.atleast_1d(a.times.tai_ns)[ia] >= start_ns + round(after_s * 1e9)
    ia, ib = ia[late], ib[late]
    if ia.size == 0:
        raise AttreconError(f"no common epoch is {after_s:g} s or more after the later start")
    _, angle, spin_axis, phase = attitude_difference(a.q_body_gcrs[ia], b.q_body_gcrs[ib])
    times = Time(np.atleast_1d(a.times.tai_ns)[ia])
    result = {
        "a": a.source,
        "b": b.source,
        "after_s": after_s,
        "epochs": int(ia.size),
        "first_utc": times[0].utc_iso(6),
        "last_utc": times[-1].utc_iso(6),
        "attitude_difference_deg": statistics(angle),
        "spin_axis_difference_deg": statistics(spin_axis),
        "spin_phase_difference_deg": statistics(phase),
        "rate_difference_rel": None,
    }
    if a.omega_body_rad_s is not None and b.omega_body_rad_s is not None:
        omega_b = b.omega_body_rad_s[ib]
        delta = np.linalg.norm(a.omega_body_rad_s[ia] - omega_b, axis=1)
        result["rate_difference_rel"] = statistics(delta / np.linalg.norm(omega_b, axis=1))
    return result
