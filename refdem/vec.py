"""Row-wise 3-vector products for (n,3) arrays, without ``np.cross``'s per-call overhead."""
from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b; shapes (n,3) (or broadcastable (3,)). Each component's difference is
    written straight into its column (no temporary per column)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a . b; (n,3),(n,3) -> (n,)."""
    return np.einsum("ij,ij->i", a, b)
