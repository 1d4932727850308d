"""Initial-overlap geometry: sphere pairs and spheres against oriented boxes.

The rule (kind ``dynamics``, unless ``run.allow_initial_overlap``): listed spheres may touch but
not overlap, and no sphere may penetrate a box. A tolerance of ``1e-12`` relative to the radii
lets bodies placed exactly in contact pass despite rounding. Box-box overlaps are not checked:
boxes are walls and walls do not interact with each other.

The sphere-box distance is the one YADE's ``Ig2_Box_Sphere_ScGeom`` uses (yade-formulas §1.3): the
sphere centre expressed in the box frame, clamped to the box extents.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from demval.contract.geometry import box_frame_clamp

from .errors import Invalid
from .quaternion import quaternion_to_matrix

if TYPE_CHECKING:  # pragma: no cover
    from .model import Case

__all__ = ["closest_point_on_box", "sphere_sphere_overlaps", "sphere_box_overlaps",
           "check_initial_overlap", "OVERLAP_RTOL"]

#: Relative tolerance of the overlap rule: r1 + r2 - |d| must exceed OVERLAP_RTOL (r1 + r2).
OVERLAP_RTOL = 1e-12


def closest_point_on_box(center: np.ndarray, rotation: np.ndarray, half_size: np.ndarray,
                         points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of a solid oriented box to each of ``points``.

    The point is expressed in the box frame, ``c = R^T (p - center)``, each component is clamped
    to ``[-e_i, e_i]`` and the result is mapped back (yade-formulas §1.3).

    Parameters
    ----------
    center : array_like, shape (3,)
        Box centre, global frame.
    rotation : array_like, shape (3, 3)
        Box orientation, body -> global (``quaternion_to_matrix(q)``).
    half_size : array_like, shape (3,)
        Half extents ``e`` along the box axes, each > 0.
    points : array_like, shape (N, 3)
        Query points, global frame.

    Returns
    -------
    closest : numpy.ndarray, shape (N, 3)
        Closest point of the box (the point itself for points inside), global frame.
    inside : numpy.ndarray of bool, shape (N,)
        True where nothing was clamped, i.e. the point is inside the box or on its surface.
    """
    center = np.asarray(center, dtype=float)
    rotation = np.asarray(rotation, dtype=float)
    e = np.asarray(half_size, dtype=float)
    local, clamped = box_frame_clamp(np.asarray(points, dtype=float).reshape(-1, 3), center, rotation, e)
    inside = np.all(clamped == local, axis=1)
    return center + clamped @ rotation.T, inside


def sphere_sphere_overlaps(centers: np.ndarray, radii: np.ndarray,
                           rtol: float = OVERLAP_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping sphere pairs, found with a k-d tree.

    Parameters
    ----------
    centers : array_like, shape (N, 3)
    radii : array_like, shape (N,)
    rtol : float
        Pairs with ``r_i + r_j - |x_i - x_j| > rtol (r_i + r_j)`` overlap.

    Returns
    -------
    pairs : numpy.ndarray of int, shape (M, 2)
        Index pairs ``i < j``, sorted by ``(i, j)``.
    depth : numpy.ndarray, shape (M,)
        Overlap ``r_i + r_j - |x_i - x_j|`` [m].
    """
    centers = np.asarray(centers, dtype=float).reshape(-1, 3)
    radii = np.asarray(radii, dtype=float)
    if len(radii) < 2:
        return np.zeros((0, 2), dtype=int), np.zeros(0)
    candidates = cKDTree(centers).query_pairs(2.0 * radii.max(), output_type="ndarray")
    i, j = candidates.T
    reach = radii[i] + radii[j]
    depth = reach - np.linalg.norm(centers[j] - centers[i], axis=1)
    hit = depth > rtol * reach
    pairs, depth = candidates[hit], depth[hit]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order], depth[order]


def sphere_box_overlaps(centers: np.ndarray, radii: np.ndarray, box_center: np.ndarray,
                        box_rotation: np.ndarray, half_size: np.ndarray,
                        rtol: float = OVERLAP_RTOL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spheres that penetrate one oriented box.

    Parameters
    ----------
    centers : array_like, shape (N, 3)
    radii : array_like, shape (N,)
    box_center, box_rotation, half_size
        As in :func:`closest_point_on_box`.
    rtol : float
        A sphere whose centre is at distance ``< R (1 - rtol)`` from the box, or inside it,
        penetrates.

    Returns
    -------
    which : numpy.ndarray of int, shape (K,)
        Indices of the penetrating spheres, increasing.
    depth : numpy.ndarray, shape (K,)
        Penetration [m]: ``R - distance`` outside, ``R + distance to the nearest face`` inside.
    inside : numpy.ndarray of bool, shape (K,)
        Whether the centre is inside the box.
    """
    centers = np.asarray(centers, dtype=float).reshape(-1, 3)
    radii = np.asarray(radii, dtype=float)
    closest, inside = closest_point_on_box(box_center, box_rotation, half_size, centers)
    depth = radii - np.linalg.norm(centers - closest, axis=1)
    if inside.any():
        local = (centers[inside] - np.asarray(box_center, dtype=float)) @ np.asarray(box_rotation)
        depth[inside] = radii[inside] + np.min(np.asarray(half_size) - np.abs(local), axis=1)
    hit = depth > rtol * radii          # always true inside, where depth >= R
    which = np.flatnonzero(hit)
    return which, depth[which], inside[which]


def check_initial_overlap(case: Case) -> None:
    """Refuse initial overlaps unless ``case.run.allow_initial_overlap``.

    Raises
    ------
    Invalid
        Naming the first offending pair (lowest body ids) and how many there are in all.
    """
    if case.run.allow_initial_overlap:
        return
    ids = np.array([i for i, b in enumerate(case.bodies) if b.shape == "sphere"], dtype=int)
    centers = np.array([case.bodies[i].center for i in ids], dtype=float).reshape(-1, 3)
    radii = np.array([case.bodies[i].radius for i in ids], dtype=float)
    hint = "set run.allow_initial_overlap = true to allow it"

    pairs, depth = sphere_sphere_overlaps(centers, radii)
    if len(pairs):
        a, b = ids[pairs[0]]
        raise Invalid(f"bodies[{a}] and bodies[{b}] overlap by {depth[0]:.3g} m "
                      f"({len(pairs)} overlapping sphere pair(s) in all; {hint})",
                      f"bodies[{a}]", f"bodies[{b}]", "run.allow_initial_overlap")

    for k, box in enumerate(case.bodies):
        if box.shape != "box" or not len(ids):
            continue
        which, depth, inside = sphere_box_overlaps(centers, radii, box.center,
                                                   quaternion_to_matrix(box.orientation),
                                                   box.half_size)
        if len(which):
            s = ids[which[0]]
            where = "its centre is inside the box; " if inside[0] else ""
            raise Invalid(f"bodies[{s}] (sphere) penetrates bodies[{k}] (box) by {depth[0]:.3g} m "
                          f"({where}{len(which)} sphere(s) penetrate this box; {hint})",
                          f"bodies[{s}]", f"bodies[{k}]", "run.allow_initial_overlap")
