"""Per-step checks whose answer is usually "nothing to do", in compiled loops (Numba).

Each function answers True only when the NumPy check it stands for would, provably, also find
nothing to do; otherwise the caller runs that check (so the decision is always the reference's):

* :func:`verlet_still_complete` — :meth:`refdem.collider.VerletCollider._search_reason` gives None:
  every body's bound ``|x - x_ref| + max(r - r_ref, 0)`` is at most the threshold (the reference's
  own expression, in its order), and every box's bound (translation, plus the turn for a turned
  box; a grown box is left to the reference) is clear of the threshold by more than rounding can
  move it: those bounds are sums of non-negative terms, square roots and an asin of a small
  argument, each within a few ulps of the reference's whatever order it sums in;
* :func:`finite_state` — every component finite (the sentinel's sums then hold no NaN or inf
  from the state);
* :func:`overlaps_within` — no real contact's ``un`` above the limit (a NaN is not within);
* :func:`inside_bounds` — every body centre within the escape bounds ``(lo, hi)`` that
  :meth:`refdem.monitors.EscapeDomain.bounds` computes, with its cached box extents.
"""
from __future__ import annotations

import math

import numba

_jit = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy")

#: a box translation at most (1 - this) x the threshold is below it whatever order a norm sums in
NORM_ROUNDING_MARGIN = 1e-9


#: codes of :func:`verlet_still_complete`
STILL_COMPLETE, UNDECIDED, NEEDS_ROTATIONS = 0, 1, 2


@_jit
def verlet_still_complete(pos, radius, ref_pos, ref_radius, threshold, box_ids, ori, ref_box_ori, half_size,
                          ref_box_half, ref_box_centre, box_rot, ref_box_rot):
    """STILL_COMPLETE when the Verlet lists of the last search are provably still complete (module
    docstring), UNDECIDED when the reference check must decide, NEEDS_ROTATIONS when a box turned
    and ``box_rot`` (the boxes' current rotation matrices, :class:`refdem.scene.BoxRotations`) has no
    rows: call again with them.

    A turned box adds the reference's bound angle(R R_ref^T) |h_ref|, the angle from the Frobenius
    norm (:func:`refdem.collider.rotation_angle`: 2 asin(||R - R_ref||_F / (2 sqrt 2))); it decides
    only while that asin's argument is at most 0.5, where asin amplifies a rounding by at most 1.2."""
    for i in range(pos.shape[0]):
        d0 = pos[i, 0] - ref_pos[i, 0]
        d1 = pos[i, 1] - ref_pos[i, 1]
        d2 = pos[i, 2] - ref_pos[i, 2]
        moved = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        grown = radius[i] - ref_radius[i]
        if grown > 0.0 or grown != grown:
            moved = moved + grown
        if not moved <= threshold:
            return UNDECIDED
    clear = threshold * (1.0 - NORM_ROUNDING_MARGIN)
    for k in range(box_ids.shape[0]):
        c = box_ids[k]
        for j in range(3):
            if not half_size[c, j] == ref_box_half[k, j]:
                return UNDECIDED
        x0 = pos[c, 0] - ref_box_centre[k, 0]
        x1 = pos[c, 1] - ref_box_centre[k, 1]
        x2 = pos[c, 2] - ref_box_centre[k, 2]
        moved = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        turned = False
        for j in range(4):
            if not ori[c, j] == ref_box_ori[k, j]:
                turned = True
        if turned:
            if box_rot.shape[0] == 0:
                return NEEDS_ROTATIONS
            frob = 0.0
            for a in range(3):
                for b in range(3):
                    e = box_rot[k, a, b] - ref_box_rot[k, a, b]
                    frob += e * e
            x = math.sqrt(frob) / (2.0 * math.sqrt(2.0))
            if not x <= 0.5:
                return UNDECIDED
            h0, h1, h2 = ref_box_half[k, 0], ref_box_half[k, 1], ref_box_half[k, 2]
            moved = moved + 2.0 * math.asin(x) * math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
        if not moved <= clear:
            return UNDECIDED
    return STILL_COMPLETE


@_jit
def finite_state(pos, vel, angvel):
    """True when every component of the three (N,3) arrays is finite."""
    for i in range(pos.shape[0]):
        for k in range(3):
            if not (math.isfinite(pos[i, k]) and math.isfinite(vel[i, k]) and math.isfinite(angvel[i, k])):
                return False
    return True


@_jit
def overlaps_within(un, real, limit):
    """True when no real contact has ``un > limit`` (or a NaN ``un``)."""
    for p in range(un.shape[0]):
        if real[p] and not un[p] <= limit:
            return False
    return True


@_jit
def inside_bounds(pos, ori, box_ids, ext_ori, ext, margin):
    """True when every row of ``pos`` lies within ``lo = min_b(x_b - ext_b) - margin`` and
    ``hi = max_b(x_b + ext_b) + margin`` per axis (the boxes ``box_ids`` with half extents ``ext``,
    computed for the orientations ``ext_ori``: False when a box turned since), each bound computed
    as :meth:`refdem.monitors.EscapeDomain.bounds` computes it."""
    for j in range(box_ids.shape[0]):
        for k in range(4):
            if not ori[box_ids[j], k] == ext_ori[j, k]:
                return False
    for k in range(3):
        lo = math.inf
        hi = -math.inf
        nan = False
        for j in range(box_ids.shape[0]):
            c = box_ids[j]
            a = pos[c, k] - ext[j, k]
            b = pos[c, k] + ext[j, k]
            if a != a or b != b:
                nan = True
            lo = min(lo, a)
            hi = max(hi, b)
        if nan:
            return False
        lo = lo - margin
        hi = hi + margin
        for i in range(pos.shape[0]):
            if not (pos[i, k] >= lo and pos[i, k] <= hi):
                return False
    return True


@_jit
def cell_reach_clear(inverse, reach):
    """True when :func:`refdem.periodic.collider.check_cell_reach` would pass: ``reach`` below half
    the distance between the cell's lattice planes (1 / max |row of H^-1|) by more than
    :data:`NORM_ROUNDING_MARGIN` (a row norm is within a few ulps of NumPy's whatever order it sums in)."""
    largest = 0.0
    for k in range(3):
        largest = max(largest, math.sqrt(inverse[k, 0] * inverse[k, 0] + inverse[k, 1] * inverse[k, 1]
                                         + inverse[k, 2] * inverse[k, 2]))
    return reach * largest * (1.0 + NORM_ROUNDING_MARGIN) < 0.5 * (1.0 - NORM_ROUNDING_MARGIN)


@_jit
def cell_pairs_still_complete(pos, ref_pos, hsize, ref_inverse, reach, skin):
    """True when :meth:`refdem.periodic.collider.PeriodicCollider.needs_search` would answer False
    (no search), provably; False when the reference must decide.

    The reference's bound is ``2 max|u| + max(0, 1 - s_min(A)) reach`` with A = H H_ref^-1 and
    u_i = x_i - A x_ref_i (BLAS products, the smallest singular value from LAPACK). Here
    1 - s_min(A) <= ||A - I||_2 <= ||A - I||_F (Weyl's inequality), and every product is bounded
    by the sums of the absolute values of its terms, within which any two evaluations differ by a
    few ulps (and LAPACK's singular values by a few ulps of ||A||): the loop answers True only when
    its bound plus :data:`NORM_ROUNDING_MARGIN` times those sums stays at or below the reference's
    threshold ``skin (1 - 1e-9)``."""
    a = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    a_abs = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    deviation_sq = 0.0
    a_norm = 0.0
    for r in range(3):
        for c in range(3):
            value, size = 0.0, 0.0
            for k in range(3):
                term = hsize[r, k] * ref_inverse[k, c]
                value += term
                size += abs(term)
            a[r][c], a_abs[r][c] = value, size
            e = value - (1.0 if r == c else 0.0)
            deviation_sq += e * e
            a_norm += size
    u_sq = 0.0
    scale = 0.0
    for i in range(pos.shape[0]):
        x0, x1, x2 = ref_pos[i, 0], ref_pos[i, 1], ref_pos[i, 2]
        row_sq, row_scale = 0.0, 0.0
        for r in range(3):
            affine = a[r][0] * x0 + a[r][1] * x1 + a[r][2] * x2
            d = pos[i, r] - affine
            row_sq += d * d
            row_scale += abs(pos[i, r]) + a_abs[r][0] * abs(x0) + a_abs[r][1] * abs(x1) + a_abs[r][2] * abs(x2)
        u_sq = max(u_sq, row_sq)
        scale = max(scale, row_scale)
    bound = 2.0 * math.sqrt(u_sq) + math.sqrt(deviation_sq) * reach
    slack = NORM_ROUNDING_MARGIN * (2.0 * scale + (1.0 + a_norm) * reach)
    return bound + slack <= skin * (1.0 - 1e-9)
