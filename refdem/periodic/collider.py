"""Potential sphere pairs across the periodic cell, with a Verlet skin.

A pair is potential when some image of body 2 is within ``r1 + r2 + skin`` of body 1; as in the
walled scenes (refdem.collider, yade-formulas §6) the collider only proposes pairs, a contact is made
by the geometry's overlap test, so the physics does not depend on how the pairs are found.

Search, for any cell (orthorhombic or sheared): the reduced coordinates ``s = H^-1 x`` wrapped
into [0, 1)^3 and scaled by the lengths of the base vectors, ``y = diag(|h_i|) s``, are points of an
orthorhombic periodic box with sides ``|h_i|``, where :class:`scipy.spatial.cKDTree` searches with
``boxsize``. A separation ``d = H Δs`` in space is ``Δy = diag(|h_i|) H^-1 d`` there, so every pair
within ``reach`` in space is within ``reach ||diag(|h_i|) H^-1||_2`` in y (= reach for a box, whose
matrix is the identity); the candidates are then kept by their true nearest-image distance.

Re-search rule in a deforming cell, and why no overlap is missed
----------------------------------------------------------------
At a search the collider keeps the positions ``x_ref`` and the cell ``H_ref``. Later, with the
cell's deformation since then ``A = H H_ref^-1`` and each body's departure from the affine motion
``u_i = x_i - A x_ref_i``, the separation of any image c of a pair is

    d = x_j + H c - x_i = A (x_ref_j + H_ref c - x_ref_i) + (u_j - u_i) = A d_ref + u_j - u_i,

so |d| >= s_min(A) |d_ref| - |u_i| - |u_j| (s_min the smallest singular value). A pair not listed
has |d_ref| >= r_i + r_j + skin for every image, hence

    |d| - (r_i + r_j) >= skin - (1 - s_min)(r_i + r_j + skin) - 2 max|u|
                      >= skin - max(0, 1 - s_min)(2 r_max + skin) - 2 max|u| ,

and the collider searches again as soon as that bound could go below zero:
``2 max|u| + max(0, 1 - s_min)(2 r_max + skin) > skin (1 - 1e-9)`` (the margin keeps rounding from
turning an equality into a missed contact). With skin = 0 it searches whenever anything moved.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from refdem.compiled import module as compiled_module
from refdem.periodic.cell import rows_times
from refdem.periodic.geometry import CELL_DIST


def check_cell_reach(cell, reach: float) -> None:
    """Raise ValueError unless a pair reach is below half the distance between the cell's lattice
    planes (1 / max |row of H^-1|): a pair would otherwise touch through two images at once
    (YADE's collider refuses bodies larger than half the cell)."""
    plane_gap = 1.0 / np.linalg.norm(cell.inverse, axis=1).max()
    if reach >= 0.5 * plane_gap:
        raise ValueError(f"periodic cell too small: a pair reach {reach:.6g} m needs planes of the cell "
                         f"more than {2 * reach:.6g} m apart (now {plane_gap:.6g} m)")


def periodic_pairs(cell, pos: np.ndarray, radius: np.ndarray, skin: float) -> np.ndarray:
    """(N,3), (N,) -> (P,2) int64 pairs ``i < j``, sorted, with an image within ``r_i + r_j + skin`` (inclusive)."""
    n = len(pos)
    if n < 2:
        return np.zeros((0, 2), np.int64)
    lengths = cell.size
    reach_max = 2.0 * float(radius.max()) + skin
    check_cell_reach(cell, reach_max)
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
    keep = np.einsum("ij,ij->i", d, d) <= (radius[i] + radius[j] + skin) ** 2
    key = np.sort(i[keep].astype(np.int64) * n + j[keep])
    return np.stack((key // n, key % n), axis=1)


class PeriodicCollider:
    """Engine: the sphere–sphere table's potential pairs, searched again by the rule above.

    ``compiled``: the per-step checks (the cell's reach, the re-search rule) first in the compiled
    loops of refdem.compiled.checks, which answer only where the NumPy check here would provably
    answer the same ("nothing to do"); otherwise these decide. Attributes: ``n_searches``."""

    def __init__(self, cell, skin: float, compiled: bool = False):
        if not skin >= 0.0:
            raise ValueError(f"collider skin: {skin!r} must be >= 0")
        self.cell, self.skin = cell, float(skin)
        self.compiled = bool(compiled)
        self.n_searches = 0
        self._pos_ref = self._inverse_ref = None

    def needs_search(self, pos: np.ndarray, radius: np.ndarray) -> bool:
        if self._pos_ref is None or self._pos_ref.shape != pos.shape:
            return True
        deformation = self.cell.hsize @ self._inverse_ref  # A
        departure = pos - rows_times(deformation, self._pos_ref)  # u_i
        u_max = float(np.sqrt(np.einsum("ij,ij->i", departure, departure).max()))
        s_min = float(np.linalg.svd(deformation, compute_uv=False).min())
        reach = 2.0 * float(radius.max()) + self.skin
        return 2.0 * u_max + max(0.0, 1.0 - s_min) * reach > self.skin * (1.0 - 1e-9)

    def still_complete(self, pos: np.ndarray, reach: float) -> bool:
        """True when the compiled check shows that :meth:`needs_search` would answer False."""
        if not self.compiled or self._pos_ref is None or self._pos_ref.shape != pos.shape:
            return False
        return compiled_module("checks").cell_pairs_still_complete(pos, self._pos_ref, self.cell.hsize,
                                                                   self._inverse_ref, reach, self.skin)

    def __call__(self, scene) -> None:
        b = scene.bodies
        reach = 2.0 * float(b.radius.max()) + self.skin
        if not (self.compiled and compiled_module("checks").cell_reach_clear(self.cell.inverse, reach)):
            check_cell_reach(self.cell, reach)
        if self.still_complete(b.pos, reach) or not self.needs_search(b.pos, b.radius):
            return
        table = scene.contacts["sphere_sphere"]
        table.add_field(CELL_DIST, (3,))
        table.set_pairs(periodic_pairs(self.cell, b.pos, b.radius, self.skin))
        self._pos_ref, self._inverse_ref = b.pos.copy(), self.cell.inverse.copy()
        self.n_searches += 1
