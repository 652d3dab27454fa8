"""Quaternion helpers over arrays, on top of the Rust core's algebra.

The convention is the project's one (docs/conventions.md): scalar first, passive,
``A(p ⊗ q) = A(p) A(q)``; the product, rotation and matrix conversions are the core's
(``attrecon._core``); this module adds the few array helpers the Python side needs.
"""

from __future__ import annotations

import numpy as np

from attrecon import _core

_CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])


def compose(q_c_b, q_b_a) -> np.ndarray:
    """``q_c_a = q_c_b ⊗ q_b_a`` (rows broadcast)."""
    return _core.quat_multiply(q_c_b, q_b_a)


def conjugate(q) -> np.ndarray:
    """The inverse of a unit quaternion."""
    return np.asarray(q, dtype=float) * _CONJUGATE


def from_rotation_vector(rotation_vector_rad) -> np.ndarray:
    """Unit quaternions of rotation vectors (angle times axis), (N, 3) or (3,)."""
    v = np.asarray(rotation_vector_rad, dtype=float)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x tends to 1/2: the series keeps tiny angles exact.
    scale = np.where(
        angle > 1e-8, np.sin(half) / np.where(angle > 0, angle, 1.0), 0.5 - angle**2 / 48
    )
    return np.concatenate([np.cos(half), scale * v], axis=-1)


def rotation_vector(q) -> np.ndarray:
    """Rotation vectors (rad) of unit quaternions, the shorter way round (|angle| <= pi)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0.0, -q, q)
    v = q[..., 1:]
    sine = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(sine, q[..., :1])
    scale = np.where(sine > 1e-12, angle / np.where(sine > 0, sine, 1.0), 2.0)
    return scale * v


def error_rotation_vector(q_estimate, q_truth) -> np.ndarray:
    """The multiplicative error ``δθ`` with ``q_estimate = δq(δθ) ⊗ q_truth``, in the body
    frame, (N, 3) rad."""
    return rotation_vector(compose(q_estimate, conjugate(q_truth)))


def sensor_frame_from_line_of_sight(line_of_sight_body: np.ndarray) -> np.ndarray:
    """``q_sensor_body`` for a sensor whose boresight (sensor +z) is the given body direction,
    with sensor +x towards the spin axis (body +z) where that is defined."""
    z = np.asarray(line_of_sight_body, float) / np.linalg.norm(line_of_sight_body)
    spin_axis = np.array([0.0, 0.0, 1.0])
    helper = spin_axis if abs(z @ spin_axis) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = helper - (helper @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return _core.dcm_to_quat(np.array([x, y, z]))


def major_principal_axis(inertia_kg_m2) -> np.ndarray:
    """The unit axis of largest inertia, on the +z side: a spinner turns about it, and with
    products of inertia it is not body +z (1.7 deg off for the default nominal inertia)."""
    values, vectors = np.linalg.eigh(np.asarray(inertia_kg_m2, float))
    axis = vectors[:, np.argmax(values)]
    return axis if axis[2] >= 0.0 else -axis
