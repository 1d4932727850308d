"""Point-to-box geometry both the case loader and refdem's collider use (one home).

A solid oriented box of centre ``c``, rotation ``R`` (box frame -> global) and half extents ``e``:
a point ``p`` is ``x = R^T (p - c)`` in the box frame, and the closest point of the box is
``clamp(x, -e, e)`` there (docs/yade-formulas.md §1.3, YADE's Ig2_Box_Sphere_ScGeom). refdem's
box–sphere geometry functor rotates per contact (one rotation per pair, each pair its own box:
:func:`refdem.geometry.box_sphere.closest_box_points`) and clamps with :func:`box_clamp`.
"""
from __future__ import annotations

import numpy as np


def box_frame_clamp(points: np.ndarray, centre: np.ndarray, rotation: np.ndarray,
                    half_size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x, clamp(x, -e, e))`` of points (M,3) in the frame of one box (centre (3,), rotation
    (3,3) box -> global, half_size (3,)): both (M,3)."""
    local = (points - centre) @ rotation  # rows R^T (p - c)
    return local, box_clamp(local, half_size)[0]


def box_clamp(local: np.ndarray, half_size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closest box point ``clamp(x, -e, e)`` of points ``local`` (M,3) in the box frame, and
    whether nothing was clamped (the point is inside the box or on its surface), (M,3) and (M,);
    ``half_size`` (3,) or one row per point (M,3)."""
    clamped = np.clip(local, -half_size, half_size)
    return clamped, np.all(clamped == local, axis=1)
