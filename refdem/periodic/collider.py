"""Potential sphere pairs across the periodic cell.

A pair is potential when some image of body 2 is within ``r1 + r2 + skin`` of body 1; as in the
walled scenes (refdem.collider, yade-facts §6) the collider only proposes pairs, a contact is made
by the geometry's overlap test, so the physics does not depend on how the pairs are found.

Search, for any cell (orthorhombic or sheared): the reduced coordinates ``s = H^-1 x`` wrapped
into [0, 1)^3 and scaled by the lengths of the base vectors, ``y = diag(|h_i|) s``, are points of an
orthorhombic periodic box with sides ``|h_i|``, where :class:`scipy.spatial.cKDTree` searches with
``boxsize``. A separation ``d = H Δs`` in space is ``Δy = diag(|h_i|) H^-1 d`` there, so every pair
within ``reach`` in space is within ``reach ||diag(|h_i|) H^-1||_2`` in y (= reach for a box, whose
matrix is the identity); the candidates are then kept by their true nearest-image distance.

The search runs every step: the test scenes are small, and a moving cell moves every image
(a Verlet skin bound for a deforming cell is left to the benchmark work).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from refdem.periodic.geometry import CELL_DIST


def periodic_pairs(cell, pos: np.ndarray, radius: np.ndarray, skin: float) -> np.ndarray:
    """(N,3), (N,) -> (P,2) int64 pairs ``i < j``, sorted, with an image within ``r_i + r_j + skin``.

    Raises ValueError if a sphere reaches more than half a period (YADE's collider refuses
    bodies larger than half the cell: a pair would then touch through two images at once).
    """
    n = len(pos)
    if n < 2:
        return np.zeros((0, 2), np.int64)
    lengths = cell.size
    reach_max = 2.0 * float(radius.max()) + skin
    # half the smallest distance between the lattice planes of the cell: 1 / (2 max |row of H^-1|)
    plane_gap = 1.0 / np.linalg.norm(cell.inverse, axis=1).max()
    if reach_max >= 0.5 * plane_gap:
        raise ValueError(f"periodic cell too small: a pair reach {reach_max:.6g} m needs planes of the cell "
                         f"more than {2 * reach_max:.6g} m apart (now {plane_gap:.6g} m)")
    s = cell.reduced(pos)
    y = (s - np.floor(s)) * lengths
    y = np.where(y >= lengths, 0.0, y)  # s - floor(s) can round up to 1 for a tiny negative s
    stretch = np.linalg.norm(np.diag(lengths) @ cell.inverse, ord=2)
    tree = cKDTree(y, boxsize=lengths)
    candidates = tree.query_pairs(reach_max * stretch * (1.0 + 1e-9), output_type="ndarray")
    if len(candidates) == 0:
        return np.zeros((0, 2), np.int64)
    i, j = np.minimum(candidates[:, 0], candidates[:, 1]), np.maximum(candidates[:, 0], candidates[:, 1])
    d = pos[j] - pos[i]
    d = d + cell.shift(cell.nearest_image(d))
    keep = np.einsum("ij,ij->i", d, d) < (radius[i] + radius[j] + skin) ** 2
    key = np.sort(i[keep].astype(np.int64) * n + j[keep])
    return np.stack((key // n, key % n), axis=1)


class PeriodicCollider:
    """Engine: the sphere–sphere table's potential pairs, searched again every step."""

    def __init__(self, cell, skin: float):
        if not skin >= 0.0:
            raise ValueError(f"collider skin: {skin!r} must be >= 0")
        self.cell, self.skin = cell, float(skin)

    def __call__(self, scene) -> None:
        table = scene.contacts["sphere_sphere"]
        table.add_field(CELL_DIST, (3,))
        b = scene.bodies
        table.set_pairs(periodic_pairs(self.cell, b.pos, b.radius, self.skin))
