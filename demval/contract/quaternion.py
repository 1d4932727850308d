"""Unit quaternions ``(w, x, y, z)``, vectorised over leading axes.

The one home of quaternion algebra (refdem, the case loader's orientation check, validation).
Conventions follow YADE/Eigen: ``q`` rotates body-frame vectors into the global frame,
``v_global = R(q) v_body``; composition ``q_b * q_a`` applies ``q_a`` first.
"""
from __future__ import annotations

import numpy as np


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b``; shapes ``(..., 4)`` (broadcast)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))  # written per component: no moveaxis / stack
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def conjugate(q: np.ndarray) -> np.ndarray:
    """``q*`` (the inverse of a unit quaternion); shape ``(..., 4)``."""
    out = np.array(q, dtype=float, copy=True)
    out[..., 1:] *= -1.0
    return out


def normalize(q: np.ndarray) -> np.ndarray:
    """``q / |q|``; shape ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def from_rotation_vector(phi: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation by angle ``|phi|`` about ``phi/|phi|``; ``(...,3) -> (...,4)``.

    A zero vector gives the identity.
    """
    phi = np.asarray(phi, dtype=float)
    angle = np.linalg.norm(phi, axis=-1)
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(angle > 0.0, np.sin(half) / np.where(angle > 0.0, angle, 1.0), 0.0)
    return np.concatenate((np.cos(half)[..., None], phi * scale[..., None]), axis=-1)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``R(q)`` (body -> global) of unit quaternions; ``(...,4) -> (...,3,3)``."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def rotation_angle(q: np.ndarray) -> np.ndarray:
    """Angle in ``[0, pi]`` of the rotation represented by unit quaternion ``q``; ``(...,4) -> (...)``."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))
