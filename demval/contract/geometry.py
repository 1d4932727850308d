"""Point-to-box geometry both the case loader and refdem's collider use (one home).

A solid oriented box of centre ``c``, rotation ``R`` (box frame -> global) and half extents ``e``:
a point ``p`` is ``x = R^T (p - c)`` in the box frame, and the closest point of the box is
``clamp(x, -e, e)`` there (docs/yade-formulas.md §1.3, YADE's Ig2_Box_Sphere_ScGeom). refdem's
box–sphere geometry functor does the same per contact with one rotation per pair
(:func:`refdem.geometry.box_sphere.closest_box_points`).
"""
from __future__ import annotations

import numpy as np


def box_frame_clamp(points: np.ndarray, centre: np.ndarray, rotation: np.ndarray,
                    half_size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x, clamp(x, -e, e))`` of points (M,3) in the frame of one box (centre (3,), rotation
    (3,3) box -> global, half_size (3,)): both (M,3)."""
    local = (points - centre) @ rotation  # rows R^T (p - c)
    return local, np.clip(local, -half_size, half_size)
