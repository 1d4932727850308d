"""Potential contact pairs with a Verlet skin: the collider of refdem.

YADE's collider only decides which pairs are *potential*; a pair becomes a contact purely by the
geometric overlap test of the Ig2 functors (yade-formulas §6). Any collider that never misses an
overlapping pair therefore gives the same physics. This one lists, at a *search*,

* sphere pairs ``(i, j)`` with ``|x_i - x_j| < r_i + r_j + skin``                  (:func:`pair_within_reach`)
* box–sphere pairs ``(b, s)`` with ``dist(x_s, box_b) < r_s + skin``, the distance to the solid
  oriented box (0 when the centre is inside)                                      (:func:`box_point_distance`)

and keeps the lists until a body may have moved far enough to create a contact that is not listed.

Re-search rule and why no overlap is ever missed
------------------------------------------------
At a search the collider stores the reference state: sphere centres ``x_ref`` and radii
``r_ref``, box centres ``c_ref``, rotations ``R_ref`` and extents ``e_ref``. Between searches it
computes, for every sphere and box,

* sphere:  ``m_s = |x - x_ref| + max(r - r_ref, 0)``
* box:     ``m_b = |c - c_ref| + theta(R R_ref^T) |e_ref| + |max(e - e_ref, 0)|``

and searches again as soon as any ``m > skin/2`` (also on the first call, when the number of
bodies, the set of spheres or the set of boxes changes).

*Sphere pairs.* Let a pair not be listed: ``|x_ref_i - x_ref_j| >= r_ref_i + r_ref_j + skin``.
By the triangle inequality, and because ``r <= r_ref + max(r - r_ref, 0)``::

    |x_i - x_j| - r_i - r_j >= |x_ref_i - x_ref_j| - |x_i - x_ref_i| - |x_j - x_ref_j| - r_i - r_j
                            >= skin - m_i - m_j >= skin - skin/2 - skin/2 = 0,

so the spheres do not overlap: two bodies that each moved (or grew) by at most skin/2 cannot close
a gap of more than skin. Shrinking radii only open gaps, hence the ``max(., 0)``.

*Box–sphere pairs.* A point of the box at local coordinates ``u`` (``|u_k| <= e_k``) is at
``c + R u``. Every point ``p'`` of the current box has a point ``p`` of the reference box within
``m_b``: take ``u = clamp(u', -e_ref, e_ref)``, then
``|p' - p| <= |c - c_ref| + |(R - R_ref) u| + |u' - u| <= |c - c_ref| + theta |e_ref| + |max(e - e_ref, 0)|``
because ``||R - R_ref||_2 = ||R R_ref^T - I||_2 = 2 sin(theta/2) <= theta``. Hence the distance
from a point to the box changes by at most ``m_b`` when the box moves, and by at most
``|x - x_ref|`` when the point moves. For a pair not listed, ``dist_ref >= r_ref + skin`` and::

    dist(x, box) - r >= dist_ref - |x - x_ref| - m_b - r_ref - max(r - r_ref, 0)
                     >= skin - m_s - m_b >= 0,

so the sphere does not reach the box (an overlap is ``dist < r``; a centre inside the box has
``dist = 0``). The argument is exact arithmetic; the threshold is ``skin/2 (1 - 1e-9)`` so that
rounding (1e-16 relative to the coordinates) cannot turn a bound equality into a missed contact
while coordinates stay below ~1e6 skin.

The rotation angle is computed as ``2 arcsin(||R - R_ref||_F / (2 sqrt 2))`` (exact for rotation
matrices, accurate for small angles where ``arccos((tr - 1)/2)`` loses half the digits).

Search methods
--------------
``SPHERE_PAIR_SEARCHES`` maps a method name to a function
``search(pos (M,3), radius (M,), skin) -> (P,2) int64`` returning local indices ``i < j`` of *every*
pair satisfying :func:`pair_within_reach` and no other. A cell grid or sort-and-sweep search is
added by writing such a function and adding it to the dict (:func:`register_sphere_pair_search`).
Box–sphere candidates are few boxes times all spheres and are computed the same way for every
method (:func:`search_box_pairs`).

* ``"kdtree"`` (default): spheres are binned in radius classes (radius ratio < 3 within a class);
  one ``scipy.spatial.cKDTree`` per class; pairs within a class from ``query_pairs`` with cutoff
  ``2 r_max,a + skin``, pairs across classes from ``sparse_distance_matrix`` with cutoff
  ``r_max,a + r_max,b + skin``; then the exact filter. A polydisperse sample is never searched
  with the largest cutoff for its smallest spheres.
* ``"kdtree_single"``: one tree, ``query_pairs(2 r_max + skin)``, exact filter. As fast as
  ``"kdtree"`` for monodisperse samples, hopeless for a few large spheres among many small ones.
* ``"grid"``: a uniform cell grid of side ``2 r_max + skin`` (sort by cell key, neighbour cells by
  ``searchsorted``), exact filter. Pure NumPy; like ``"kdtree_single"`` it suffers from a few large
  spheres among many small ones.
* ``"sweep"``: sort-and-sweep on x with the y and z interval tests (the idea of YADE's
  InsertionSortCollider, re-sorted at every search), exact filter.
* ``"brute"``: all ``M (M-1)/2`` pairs in blocks, exact filter; for tests and tiny scenes.

Tree cutoffs are enlarged by ``1e-9`` relative plus a few ulps of the coordinates, so the tree
candidates are a superset of the exact pairs and every method returns exactly the same list.

Measured with ``python3 -m refdem.collider`` (seconds per search, best of 3, one core, scipy 1.17;
random centres at solid fraction 0.6, skin = 0.5 r_min). Kinds: mono r = 1; "1:20 eq.-vol." one
sphere of r = 20 per 8001 (equal solid volume of both sizes); "1:20 10 %" 10 % of the spheres
r = 20, the rest r = 1; "poly" r log-uniform in [1, 20]::

    kind             N        kdtree   kdtree_single   pairs
    mono             1e3      0.0009   0.0008            4018
    mono             1e4      0.011    0.010            43734
    mono             1e5      0.15     0.14            454806
    1:20 eq.-vol.    1e3      0.0006   0.036              728
    1:20 eq.-vol.    1e4      0.0085   10.5             26255
    1:20 eq.-vol.    1e5      0.11     (not run: ~1e9 candidates)
    1:20 10 %        1e3      0.0007   0.0019             750
    1:20 10 %        1e4      0.0079   0.025             8476
    1:20 10 %        1e5      0.098    0.40             89141
    poly             1e4      0.017    0.023            14630
    poly             1e5      0.22     0.37            152217

Also measured and not kept: ``query_ball_point`` with per-point radii ``r_i + r_max + skin``
(0.54 s mono 1e5, 0.045 s 10 % 1e4: Python lists per point), ``sparse_distance_matrix`` of one
tree with itself (0.24 s mono 1e5); class ratio 1.5 / 2 / 3 / 4 on poly 1e5: 0.35 / 0.26 / 0.21 /
0.22 s. An :meth:`VerletCollider.update` that does not search costs 42 us / 91 us / 1.0 ms for
N = 1e3 / 1e4 / 1e5 (six boxes).

Choice: ``"kdtree"`` with radius classes of ratio 3 — within 10 % of the single tree for
monodisperse samples, 1.4x to 4x faster for the polydisperse and 10 % mixes and >1000x for a few
large spheres among many small ones.

Output: ``sphere_pairs`` (P,2) int64 global ids, ``i < j``, rows sorted lexicographically;
``box_pairs`` (Q,2) int64 ``(box id, sphere id)`` sorted lexicographically (body 1 = box, as in
YADE, yade-formulas §1.3).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from demval.contract.geometry import box_frame_clamp

#: a sphere-pair search: (pos (M,3), radius (M,), skin) -> (P,2) int64 local indices, i < j
SphereSearch = Callable[[np.ndarray, np.ndarray, float], np.ndarray]

#: relative enlargement of tree cutoffs so that tree candidates contain every exact pair
_TREE_MARGIN = 1e-9
#: relative reduction of the re-search threshold against rounding of the displacement bounds
_TRIGGER_MARGIN = 1e-9


# --------------------------------------------------------------------------------------------
# geometry: the two exact candidate criteria (one home each)


def pair_within_reach(pos: np.ndarray, radius: np.ndarray, i: np.ndarray, j: np.ndarray,
                      skin: float) -> np.ndarray:
    """Mask of the pairs ``(i, j)`` with ``|x_i - x_j| < r_i + r_j + skin``.

    pos (M,3), radius (M,), i and j (P,) int -> (P,) bool. Squared form, componentwise, so the
    result of a pair does not depend on which other pairs are tested with it.
    """
    d = pos[j] - pos[i]
    dist2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
    reach = radius[i] + radius[j] + skin
    return dist2 < reach * reach


def box_point_distance(points: np.ndarray, centre: np.ndarray, rot: np.ndarray,
                       half: np.ndarray) -> np.ndarray:
    """Distance from points to a solid oriented box, 0 inside (yade-formulas §1.3 closest point).

    points (M,3); centre (3,); rot (3,3) box frame -> global; half (3,) extents -> (M,).
    In the box frame ``c = R^T (x - centre)``; the closest box point is ``clamp(c, -e, e)``.
    """
    local, clamped = box_frame_clamp(points, centre, rot, half)
    outside = local - clamped
    return np.sqrt(np.einsum("ij,ij->i", outside, outside))


def rotation_angle(rot: np.ndarray, rot_ref: np.ndarray) -> np.ndarray:
    """Angle of the rotations ``rot rot_ref^T``: (B,3,3), (B,3,3) -> (B,) in [0, pi].

    Uses ``||R - R_ref||_F = ||R R_ref^T - I||_F = 2 sqrt(2) sin(theta/2)``.
    """
    frob = np.sqrt(np.sum((rot - rot_ref) ** 2, axis=(1, 2)))
    return 2.0 * np.arcsin(np.minimum(frob / (2.0 * np.sqrt(2.0)), 1.0))


# --------------------------------------------------------------------------------------------
# sphere-pair searches (registry)


def _tree_cutoff(cutoff: float, pos: np.ndarray) -> float:
    """Cutoff enlarged so that rounding in the tree never drops an exact pair."""
    scale = float(np.max(np.abs(pos))) if len(pos) else 0.0
    return cutoff * (1.0 + _TREE_MARGIN) + 16.0 * np.finfo(float).eps * scale


def _filter_pairs(pos: np.ndarray, radius: np.ndarray, pairs: np.ndarray, skin: float) -> np.ndarray:
    """Keep the candidate pairs (P,2) that pass :func:`pair_within_reach`, oriented ``i < j``."""
    pairs = np.sort(np.asarray(pairs, dtype=np.int64).reshape(-1, 2), axis=1)
    keep = pair_within_reach(pos, radius, pairs[:, 0], pairs[:, 1], skin)
    return pairs[keep]


def search_sphere_pairs_brute(pos: np.ndarray, radius: np.ndarray, skin: float) -> np.ndarray:
    """All pairs tested, O(M^2) in row blocks: (M,3), (M,) -> (P,2) int64 local ``i < j``."""
    m = len(pos)
    block = max(1, (1 << 22) // max(m, 1))
    cols = np.arange(m)
    found = [np.zeros((0, 2), np.int64)]
    for start in range(0, m, block):
        rows = np.arange(start, min(start + block, m))
        ii, jj = np.nonzero(cols[None, :] > rows[:, None])
        ii = ii + start
        keep = pair_within_reach(pos, radius, ii, jj, skin)
        found.append(np.stack((ii[keep], jj[keep]), axis=1).astype(np.int64))
    return np.concatenate(found)


def search_sphere_pairs_kdtree_single(pos: np.ndarray, radius: np.ndarray, skin: float) -> np.ndarray:
    """One tree, cutoff ``2 r_max + skin``, exact filter: (M,3), (M,) -> (P,2) int64 local."""
    if len(pos) < 2:
        return np.zeros((0, 2), np.int64)
    cutoff = _tree_cutoff(2.0 * float(radius.max()) + skin, pos)
    pairs = cKDTree(pos).query_pairs(cutoff, output_type="ndarray")
    return _filter_pairs(pos, radius, pairs, skin)


def radius_classes(radius: np.ndarray, ratio: float = 3.0) -> list[np.ndarray]:
    """Split spheres into classes with ``r_max / r_min < ratio`` inside each: (M,) -> [index arrays]."""
    level = np.floor(np.log(radius / radius.min()) / np.log(ratio)).astype(np.int64)
    order = np.argsort(level, kind="stable")
    _, starts = np.unique(level[order], return_index=True)
    return np.split(order, starts[1:])


def search_sphere_pairs_kdtree(pos: np.ndarray, radius: np.ndarray, skin: float,
                               class_ratio: float = 3.0) -> np.ndarray:
    """Trees per radius class, exact filter: (M,3), (M,) -> (P,2) int64 local ``i < j``.

    Within class a the cutoff is ``2 r_max,a + skin``; between classes a and b it is
    ``r_max,a + r_max,b + skin``; both bound ``r_i + r_j + skin`` from above.
    """
    if len(pos) < 2:
        return np.zeros((0, 2), np.int64)
    classes = radius_classes(radius, class_ratio)
    trees = [cKDTree(pos[idx]) for idx in classes]
    rmax = [float(radius[idx].max()) for idx in classes]
    found = []
    for a, (idx_a, tree_a) in enumerate(zip(classes, trees)):
        local = tree_a.query_pairs(_tree_cutoff(2.0 * rmax[a] + skin, pos), output_type="ndarray")
        found.append(idx_a[local])
        for b in range(a + 1, len(classes)):
            cutoff = _tree_cutoff(rmax[a] + rmax[b] + skin, pos)
            near = tree_a.sparse_distance_matrix(trees[b], cutoff, output_type="ndarray")
            found.append(np.stack((idx_a[near["i"]], classes[b][near["j"]]), axis=1))
    return _filter_pairs(pos, radius, np.concatenate(found), skin)


def _ragged_pairs(first: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each k, the pairs ``(first[k], t)`` for t in ``[lo[k], hi[k])``: -> (Q,), (Q,) int64."""
    counts = np.maximum(hi - lo, 0)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    rows = np.repeat(np.arange(len(first)), counts)
    offset = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    return first[rows], lo[rows] + offset


def search_sphere_pairs_grid(pos: np.ndarray, radius: np.ndarray, skin: float) -> np.ndarray:
    """Uniform cell grid of side ``2 r_max + skin``, 13 half-space neighbours + own cell, exact
    filter: (M,3), (M,) -> (P,2) int64 local ``i < j``.

    Spheres are sorted by cell key; the members of a neighbour cell are found with ``searchsorted``
    on the sorted keys, so the whole search is a handful of sorts and vectorised passes.
    """
    m = len(pos)
    if m < 2:
        return np.zeros((0, 2), np.int64)
    h = _tree_cutoff(2.0 * float(radius.max()) + skin, pos)
    lo = pos.min(axis=0)
    cell = np.floor((pos - lo) / h).astype(np.int64)
    dims = cell.max(axis=0) + 3  # one empty layer on each side: neighbours never wrap
    cell += 1
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    found = []
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
    half = [o for o in offsets if o > (0, 0, 0)]  # 13 neighbour cells, each pair of cells once
    ranks = np.arange(m)
    # own cell: pairs of sorted positions r < t with equal keys
    first, second = _ragged_pairs(ranks, ranks + 1, np.searchsorted(skey, skey, side="right"))
    found.append(np.stack((order[first], order[second]), axis=1))
    for a, b, c in half:
        nkey = skey + (a * dims[1] + b) * dims[2] + c
        first, second = _ragged_pairs(ranks, np.searchsorted(skey, nkey, side="left"),
                                      np.searchsorted(skey, nkey, side="right"))
        found.append(np.stack((order[first], order[second]), axis=1))
    return _filter_pairs(pos, radius, np.concatenate(found), skin)


def search_sphere_pairs_sweep(pos: np.ndarray, radius: np.ndarray, skin: float) -> np.ndarray:
    """Sort-and-sweep on x (YADE's InsertionSortCollider idea, sorted from scratch): bounds
    ``x -+ (r + skin/2)``; a pair is a candidate when its x intervals overlap, then its y and z
    intervals, then the exact filter: (M,3), (M,) -> (P,2) int64 local ``i < j``."""
    m = len(pos)
    if m < 2:
        return np.zeros((0, 2), np.int64)
    reach = radius + 0.5 * skin
    reach = reach * (1.0 + _TREE_MARGIN) + 8.0 * np.finfo(float).eps * float(np.max(np.abs(pos)))
    lower = pos - reach[:, None]
    upper = pos + reach[:, None]
    order = np.argsort(lower[:, 0], kind="stable")
    lo_sorted = lower[order, 0]
    ranks = np.arange(m)
    # sorted position t > r overlaps r in x when lower_t <= upper_r
    end = np.searchsorted(lo_sorted, upper[order, 0], side="right")
    first, second = _ragged_pairs(ranks, ranks + 1, end)
    i, j = order[first], order[second]
    keep = ((lower[j, 1] <= upper[i, 1]) & (lower[i, 1] <= upper[j, 1])
            & (lower[j, 2] <= upper[i, 2]) & (lower[i, 2] <= upper[j, 2]))
    return _filter_pairs(pos, radius, np.stack((i[keep], j[keep]), axis=1), skin)


#: method name -> sphere-pair search
SPHERE_PAIR_SEARCHES: dict[str, SphereSearch] = {
    "kdtree": search_sphere_pairs_kdtree,
    "kdtree_single": search_sphere_pairs_kdtree_single,
    "grid": search_sphere_pairs_grid,
    "sweep": search_sphere_pairs_sweep,
    "brute": search_sphere_pairs_brute,
}


def register_sphere_pair_search(name: str, search: SphereSearch) -> None:
    """Make ``search`` available as ``VerletCollider(method=name)``.

    ``search(pos (M,3), radius (M,), skin) -> (P,2) int64`` must return local indices ``i < j``
    of exactly the pairs passing :func:`pair_within_reach` (order free; the collider sorts).
    """
    if not callable(search):
        raise TypeError(f"sphere-pair search {name!r} must be callable, got {type(search).__name__}")
    SPHERE_PAIR_SEARCHES[name] = search


def search_box_pairs(points: np.ndarray, radius: np.ndarray, box_centre: np.ndarray,
                     box_rot: np.ndarray, box_half: np.ndarray, skin: float) -> tuple[np.ndarray, np.ndarray]:
    """Box–sphere candidates ``dist(x_s, box_b) < r_s + skin``.

    points (M,3), radius (M,) spheres; box_centre (B,3), box_rot (B,3,3), box_half (B,3)
    -> (box index (Q,), sphere index (Q,)) local int64 indices.
    """
    boxes, spheres = [], []
    for b in range(len(box_centre)):
        near = box_point_distance(points, box_centre[b], box_rot[b], box_half[b]) < radius + skin
        hit = np.flatnonzero(near)
        boxes.append(np.full(len(hit), b, np.int64))
        spheres.append(hit.astype(np.int64))
    if not boxes:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(boxes), np.concatenate(spheres)


def _sorted_pairs(first: np.ndarray, second: np.ndarray, n: int) -> np.ndarray:
    """(P,) and (P,) global ids in [0, n) -> (P,2) int64, rows sorted lexicographically."""
    key = np.sort(first.astype(np.int64) * n + second.astype(np.int64))
    return np.stack((key // n, key % n), axis=1)


# --------------------------------------------------------------------------------------------
# the collider


class VerletCollider:
    """Potential contact pairs with a Verlet skin, searched again only when needed.

    Parameters
    ----------
    skin : float >= 0 [m]
        Extra distance added to the contact reach; bodies may move (or grow) by ``skin/2``
        before the lists are searched again (see the module docstring for the proof).
    method : str
        Name of the sphere-pair search in ``SPHERE_PAIR_SEARCHES`` (``"kdtree"``, ``"brute"``...).

    Attributes
    ----------
    sphere_pairs : (P,2) int64 global ids, ``i < j``, rows sorted; every pair with
        ``|x_i - x_j| < r_i + r_j + skin`` at the last search.
    box_pairs : (Q,2) int64 ``(box id, sphere id)``, sorted; every sphere whose centre was within
        ``r + skin`` of the oriented box at the last search (inside counts).
    n_searches : int, number of searches so far.
    last_reason : str or None, why the last search happened (``"first call"``, ``"sphere moved"``...).

    Example
    -------
    >>> col = VerletCollider(skin=1e-4)
    >>> col.update(pos, radius, is_sphere, box_ids, box_rot, box_half)   # doctest: +SKIP
    True
    """

    def __init__(self, skin: float, method: str = "kdtree", *, _trigger_fraction: float = 0.5):
        skin = float(skin)
        if not np.isfinite(skin) or skin < 0.0:
            raise ValueError(f"VerletCollider: skin must be a finite length >= 0 [m], got {skin!r}")
        if method not in SPHERE_PAIR_SEARCHES:
            raise ValueError(f"VerletCollider: unknown method {method!r}; "
                             f"choose one of {sorted(SPHERE_PAIR_SEARCHES)}")
        self.skin = skin
        self.method = method
        # 0.5 is the proven rule; other values exist only to show that the tests catch a wrong rule
        self._threshold = _trigger_fraction * skin * (1.0 - _TRIGGER_MARGIN)
        self.sphere_pairs = np.zeros((0, 2), np.int64)
        self.box_pairs = np.zeros((0, 2), np.int64)
        self.n_searches = 0
        self.last_reason: str | None = None
        self._ref: dict[str, np.ndarray] | None = None

    # -- public ---------------------------------------------------------------------------------

    def update(self, pos, radius, is_sphere, box_ids, box_rot, box_half) -> bool:
        """Search again if any body may have moved enough; return True when the lists were rebuilt.

        pos (N,3) body centres; radius (N,) (0 for boxes); is_sphere (N,) bool;
        box_ids (B,) int; box_rot (B,3,3) box frame -> global; box_half (B,3) extents.
        """
        pos, radius, is_sphere, box_ids, box_rot, box_half = _as_arrays(
            pos, radius, is_sphere, box_ids, box_rot, box_half)
        reason = self._search_reason(pos, radius, is_sphere, box_ids, box_rot, box_half)
        if reason is None:
            return False
        _check_values(pos, radius, is_sphere, box_ids, box_rot, box_half)
        self._search(pos, radius, is_sphere, box_ids, box_rot, box_half)
        self.last_reason = reason
        return True

    # -- internals ------------------------------------------------------------------------------

    def _search_reason(self, pos, radius, is_sphere, box_ids, box_rot, box_half) -> str | None:
        """Why the lists must be searched again, or None if they are still complete."""
        ref = self._ref
        if ref is None:
            return "first call"
        if len(pos) != len(ref["pos"]):
            return "number of bodies changed"
        if not np.array_equal(is_sphere, ref["is_sphere"]):
            return "set of spheres changed"
        if not np.array_equal(box_ids, ref["box_ids"]):
            return "set of boxes changed"
        # sphere bound |x - x_ref| + max(r - r_ref, 0); boxes have r = 0 and are bounded below too
        d = pos - ref["pos"]
        moved = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        moved += np.maximum(radius - ref["radius"], 0.0)
        if len(moved) and not np.max(moved) <= self._threshold:  # NaN triggers a search (-> error)
            return "sphere moved"
        if len(box_ids):
            # box bound |x - x_ref| + angle(R R_ref^T) |h_ref| + |max(h - h_ref, 0)|; a term whose
            # inputs are exactly the reference's is exactly 0 and adding 0 to a norm changes nothing,
            # so it is left out (walls that only translate, as servo walls do, skip the rotation term)
            centre = pos[box_ids]
            turned = not (box_rot == ref["box_rot"]).all()  # NaN counts as turned (-> the check)
            grown = not (box_half == ref["box_half"]).all()
            if turned or grown or not (centre == ref["box_centre"]).all():
                box_moved = np.linalg.norm(centre - ref["box_centre"], axis=1)
                if turned:
                    box_moved = box_moved + rotation_angle(box_rot, ref["box_rot"]) * np.linalg.norm(ref["box_half"], axis=1)
                if grown:
                    box_moved = box_moved + np.linalg.norm(np.maximum(box_half - ref["box_half"], 0.0), axis=1)
                if not np.max(box_moved) <= self._threshold:
                    return "box moved"
        return None

    def _search(self, pos, radius, is_sphere, box_ids, box_rot, box_half) -> None:
        """Rebuild both lists and store the reference state."""
        n = len(pos)
        sphere_ids = np.flatnonzero(is_sphere)
        sph_pos, sph_rad = pos[sphere_ids], radius[sphere_ids]
        local = SPHERE_PAIR_SEARCHES[self.method](sph_pos, sph_rad, self.skin)
        self.sphere_pairs = _sorted_pairs(sphere_ids[local[:, 0]], sphere_ids[local[:, 1]], n)
        b, s = search_box_pairs(sph_pos, sph_rad, pos[box_ids], box_rot, box_half, self.skin)
        self.box_pairs = _sorted_pairs(box_ids[b], sphere_ids[s], n)
        self.n_searches += 1
        self._ref = {
            "pos": pos.copy(),
            "radius": radius.copy(),
            "is_sphere": is_sphere.copy(),
            "box_ids": box_ids.copy(),
            "box_centre": pos[box_ids],
            "box_rot": box_rot.copy(),
            "box_half": box_half.copy(),
        }


def _as_arrays(pos, radius, is_sphere, box_ids, box_rot, box_half):
    """Arrays of the documented shapes (views when possible); ValueError naming the argument."""
    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"VerletCollider.update: pos must have shape (N,3), got {pos.shape}")
    n = len(pos)
    radius = np.asarray(radius, dtype=float)
    if radius.shape != (n,):
        raise ValueError(f"VerletCollider.update: radius must have shape ({n},), got {radius.shape}")
    is_sphere = np.asarray(is_sphere)
    if is_sphere.shape != (n,) or is_sphere.dtype != bool:
        raise ValueError(f"VerletCollider.update: is_sphere must be a bool array of shape ({n},), "
                         f"got {is_sphere.dtype} {is_sphere.shape}")
    box_ids = np.asarray(box_ids)
    if box_ids.size == 0:
        box_ids = box_ids.astype(np.int64).reshape(0)
    if box_ids.ndim != 1 or not np.issubdtype(box_ids.dtype, np.integer):
        raise ValueError(f"VerletCollider.update: box_ids must be a 1-d integer array, "
                         f"got {box_ids.dtype} {box_ids.shape}")
    nb = len(box_ids)
    box_rot = np.asarray(box_rot, dtype=float).reshape(-1, 3, 3) if nb == 0 else np.asarray(box_rot, dtype=float)
    if box_rot.shape != (nb, 3, 3):
        raise ValueError(f"VerletCollider.update: box_rot must have shape ({nb},3,3), got {box_rot.shape}")
    box_half = np.asarray(box_half, dtype=float).reshape(-1, 3) if nb == 0 else np.asarray(box_half, dtype=float)
    if box_half.shape != (nb, 3):
        raise ValueError(f"VerletCollider.update: box_half must have shape ({nb},3), got {box_half.shape}")
    return pos, radius, is_sphere, box_ids, box_rot, box_half


def _check_values(pos, radius, is_sphere, box_ids, box_rot, box_half) -> None:
    """Value checks done at every search (the per-step test is kept lean)."""
    n = len(pos)
    if not np.isfinite(pos).all():
        bad = np.flatnonzero(~np.isfinite(pos).all(axis=1))
        raise ValueError(f"VerletCollider.update: pos is not finite for bodies {bad[:10].tolist()}")
    sph_r = radius[is_sphere]
    if not (np.isfinite(sph_r).all() and (sph_r > 0.0).all()):
        bad = np.flatnonzero(is_sphere & ~(np.isfinite(radius) & (radius > 0.0)))
        raise ValueError("VerletCollider.update: sphere radius must be finite and > 0 [m]; "
                         f"bad bodies {bad[:10].tolist()}")
    if len(box_ids):
        if box_ids.min() < 0 or box_ids.max() >= n:
            raise ValueError(f"VerletCollider.update: box_ids must lie in [0, {n - 1}], "
                             f"got range [{box_ids.min()}, {box_ids.max()}]")
        if len(np.unique(box_ids)) != len(box_ids):
            raise ValueError("VerletCollider.update: box_ids contains duplicates")
        if is_sphere[box_ids].any():
            raise ValueError(f"VerletCollider.update: bodies {box_ids[is_sphere[box_ids]].tolist()} "
                             "are listed in box_ids but flagged is_sphere")
        if not (np.isfinite(box_half).all() and (box_half >= 0.0).all()):
            raise ValueError("VerletCollider.update: box_half must be finite and >= 0 [m]")
        ortho = np.einsum("bki,bkj->bij", box_rot, box_rot) - np.eye(3)
        det = np.linalg.det(box_rot)
        if not (np.isfinite(ortho).all() and np.abs(ortho).max() < 1e-9 and (det > 0).all()):
            raise ValueError("VerletCollider.update: box_rot must be rotation matrices "
                             "(R^T R = I within 1e-9, det R = +1)")


# --------------------------------------------------------------------------------------------
# benchmark (``python3 -m refdem.collider``)


def random_packing(n: int, kind: str, seed: int = 0, solid_fraction: float = 0.6):
    """Random centres in a cube at the given solid fraction (overlaps allowed): -> pos (n,3), radius (n,).

    kind: ``"mono"`` (r = 1); ``"equal-volume"`` (r = 1 and 20, one large sphere per 8001, i.e.
    equal solid volume of both sizes, at least one large); ``"ten-percent-large"`` (r = 1 and 20,
    10 % of the spheres large); ``"polydisperse"`` (r log-uniform in [1, 20]).
    """
    rng = np.random.default_rng(seed)
    radius = np.ones(n)
    if kind == "equal-volume":
        radius[: max(1, round(n / 8001))] = 20.0
    elif kind == "ten-percent-large":
        radius[: n // 10] = 20.0
    elif kind == "polydisperse":
        radius = np.exp(rng.uniform(0.0, np.log(20.0), n))
    elif kind != "mono":
        raise ValueError(f"random_packing: unknown kind {kind!r}")
    side = (np.sum(4.0 / 3.0 * np.pi * radius**3) / solid_fraction) ** (1.0 / 3.0)
    return rng.uniform(0.0, side, size=(n, 3)), radius


def benchmark(sizes=(1000, 10_000, 100_000),
              kinds=("mono", "equal-volume", "ten-percent-large", "polydisperse"),
              methods=("kdtree", "kdtree_single"), repeats: int = 3, max_seconds: float = 2.0) -> list[dict]:
    """Time one search per method; a method that once took longer than ``max_seconds`` is skipped
    for larger sizes of the same kind. Returns rows ``{kind, n, method, seconds, pairs}``."""
    import time

    rows = []
    for kind in kinds:
        slow: set[str] = set()
        for n in sizes:
            pos, radius = random_packing(n, kind)
            skin = 0.5 * radius.min()
            for method in methods:
                if method in slow:
                    rows.append(dict(kind=kind, n=n, method=method, seconds=float("nan"), pairs=-1))
                    continue
                best = np.inf
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    pairs = SPHERE_PAIR_SEARCHES[method](pos, radius, skin)
                    best = min(best, time.perf_counter() - t0)
                    if best > max_seconds:
                        break
                if best > max_seconds:
                    slow.add(method)
                rows.append(dict(kind=kind, n=n, method=method, seconds=best, pairs=len(pairs)))
    return rows


def benchmark_check(n: int, n_boxes: int = 6, repeats: int = 200) -> float:
    """Seconds of one :meth:`VerletCollider.update` that finds no reason to search (N = n + n_boxes)."""
    import time

    pos, radius = random_packing(n, "mono")
    pos = np.concatenate((np.zeros((n_boxes, 3)), pos))
    radius = np.concatenate((np.zeros(n_boxes), radius))
    is_sphere = radius > 0.0
    box_ids = np.arange(n_boxes)
    box_rot, box_half = np.tile(np.eye(3), (n_boxes, 1, 1)), np.ones((n_boxes, 3))
    col = VerletCollider(skin=0.5)
    col.update(pos, radius, is_sphere, box_ids, box_rot, box_half)
    t0 = time.perf_counter()
    for _ in range(repeats):
        col.update(pos, radius, is_sphere, box_ids, box_rot, box_half)
    return (time.perf_counter() - t0) / repeats


if __name__ == "__main__":
    for row in benchmark():
        print(f"{row['kind']:>18} N={row['n']:>7} {row['method']:>14} "
              f"{row['seconds']:9.4f} s  {row['pairs']:>9} pairs")
    for n in (1000, 10_000, 100_000):
        print(f"update without search, N={n:>7}: {benchmark_check(n) * 1e6:9.1f} us")
