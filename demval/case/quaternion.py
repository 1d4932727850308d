"""Unit quaternions as rotations.

Convention (as YADE's ``State.ori`` and Eigen): ``q = (w, x, y, z)`` with ``w`` the scalar part;
``R(q)`` maps a vector from the body frame to the global frame, ``v_global = R(q) @ v_body``, and
``R(q1 q2) = R(q1) R(q2)`` for the Hamilton product.
"""

from __future__ import annotations

import numpy as np

from demval.contract.quaternion import normalize, to_matrix

__all__ = ["quaternion_to_matrix"]


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (body -> global) of quaternion(s) ``q``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Quaternions ``(w, x, y, z)``. They are normalised here, so any non-zero quaternion gives
        a proper rotation; a zero quaternion gives NaN.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
        ``R`` with ``R @ v`` the rotated vector ``q v q*``.
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternions must have shape (..., 4), got {q.shape}")

    return to_matrix(normalize(q))
