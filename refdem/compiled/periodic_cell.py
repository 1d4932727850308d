"""The periodic loop's per-step NumPy work in compiled loops (Numba), with the reference's answers.

Two kinds of function, as in :mod:`refdem.compiled.checks`:

* :func:`nearest_images` decides the cell distance of each potential pair (the reference:
  :meth:`refdem.periodic.cell.PeriodicCell.nearest_image`, called by
  :func:`refdem.periodic.geometry.update_images`) only where rounding cannot change the answer,
  and otherwise says so, and the caller runs the reference on the whole table. The reference
  rounds s = H^-1 d (a BLAS product: any order of the three terms, with or without fused
  multiply-adds) and in a sheared cell compares |d + H c|^2 over 27 neighbours (BLAS again, then
  an einsum). Any evaluation of a sum of k products is within gamma_k sum |terms| of the exact
  value (gamma_k = k u / (1 - k u), u = 2^-53; Higham, *Accuracy and Stability of Numerical
  Algorithms*, 2nd ed., eq. (3.5)); so two evaluations differ by at most 2 gamma_k sum |terms|,
  here < 1e-15 sum |terms|. The loop decides a pair only when every component of s is farther
  than :data:`IMAGE_ROUNDING_MARGIN` sum |terms| from a half-integer (both roundings then give
  the same integer), in a box also that far from 0 (the reference's ``-round`` keeps the sign of
  a zero: -0.0 or 0.0), and in a sheared cell when the best distance beats the second best by
  more than that margin times the largest sum of squared terms (both comparisons then pick the
  same image, whatever order they sum in). The margin (1e-9) is a million times those bounds.
  In a sheared cell the rounded image c (offset 0) is taken without the other 26 when any other
  image is provably farther by more than the margin: every lattice vector H m (m != 0) is at
  least the smallest distance g between lattice planes long (it crosses |m_k| >= 1 planes of
  some family k, g_k = 1 / |row k of H^-1| apart), so any other image is at least g - |d + H c|
  away; the reference's running minimum over the 27 then ends at c as well. That is the case for
  every pair within the collider's reach (below g/2, refdem.periodic.collider.check_cell_reach).
  The bound takes |d + H c|^2 at most its computed value plus the margin times the terms' bound
  (for c and its 26 neighbours), and g from NumPy's H^-1 reduced by the margin (LAPACK's inverse
  is within a few ulps times cond(H) of the exact one: 1e-9 covers any cell that holds a sphere).
* :func:`stress_sum` and :func:`stiffness_sum` are the sums of :func:`refdem.periodic.stress.cell_stress`
  (Love–Weber, S1) and :meth:`refdem.periodic.controller.PeriTriaxController.update` (C2), term by
  term in the reference's order: NumPy's ``einsum("ci,cj->ij")`` and ``np.sum(axis=0)`` of a
  C-ordered (C,3) array both add the contacts one after the other to an output that starts at
  +0.0 (the reduction runs along the slow axis: no pairwise summation; einsum without
  ``optimize`` is NumPy's own loop, no BLAS). tests/periodic/test_compiled_cell.py compares them
  with the reference on random arrays of 1 to 300 and 5000 rows, zeros and negative zeros included.
* :func:`body_force_norm_sum` and :func:`contact_force_norm_sum` are the two sums of
  :func:`refdem.lab.measures.unbalanced_force` (yade-formulas §7.6), each a ``np.sum`` (or
  ``np.mean``) of a contiguous 1D array, which NumPy adds by pairwise summation: :func:`pairwise_sum`
  is that algorithm (compared with ``np.sum`` on 0 to 1500 values and larger arrays, tests/periodic/test_compiled_cell.py).
"""
from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy")

#: a rounding decision is left to the reference within this fraction of the sum of |terms|
IMAGE_ROUNDING_MARGIN = 1e-9


@_jit
def _round_decided(s, scale, box):
    """(decided, -round(s)) for a reduced coordinate s whose terms sum to ``scale`` in absolute value:
    decided when s is clear of every half-integer (and in a box of 0) by the margin."""
    r = np.floor(s + 0.5)
    margin = IMAGE_ROUNDING_MARGIN * scale
    if not abs(abs(s - r) - 0.5) > margin:
        return False, 0.0
    if r == 0.0:
        if box and not abs(s) > margin:
            return False, 0.0
        r = math.copysign(0.0, s)  # np.round keeps the sign of a zero
    return True, -r


@_jit
def _image_sq(hsize, d0, d1, d2, c0, c1, c2, spread):
    """(|d + H c|^2, sum_k (|d_k| + sum_m |H_km| (|c_m| + spread))^2): the squared distance of the
    image c and a bound of its terms (``spread`` 1: a bound for every image within c +- 1 as well)."""
    d_sq, terms = 0.0, 0.0
    for k in range(3):
        dk = d0 if k == 0 else (d1 if k == 1 else d2)
        shifted = ((hsize[k, 0] * c0 + hsize[k, 1] * c1) + hsize[k, 2] * c2) + dk
        size = ((abs(hsize[k, 0]) * (abs(c0) + spread) + abs(hsize[k, 1]) * (abs(c1) + spread))
                + abs(hsize[k, 2]) * (abs(c2) + spread)) + abs(dk)
        d_sq += shifted * shifted
        terms += size * size
    return d_sq, terms


@_jit
def _reduced(inverse, k, d0, d1, d2, box):
    """(decided, -round(s_k)) of the reduced separation's component k (:func:`_round_decided`)."""
    t0, t1, t2 = inverse[k, 0] * d0, inverse[k, 1] * d1, inverse[k, 2] * d2
    return _round_decided((t0 + t1) + t2, (abs(t0) + abs(t1)) + abs(t2), box)


@_jit
def nearest_images(pos, id1, id2, real, inverse, hsize, sheared, cell_dist):
    """The cell distances of the pairs that are not contacts, written into ``cell_dist`` (P,3) as
    :func:`refdem.periodic.geometry.update_images` writes them; False as soon as one pair is not
    decided (module docstring: the caller then runs the reference, which writes every such row).
    The 27 offsets are taken in the reference's order, ``itertools.product((-1, 0, 1), repeat=3)``."""
    box = not sheared
    largest_row = 0.0
    for k in range(3):
        largest_row = max(largest_row, math.sqrt(inverse[k, 0] * inverse[k, 0] + inverse[k, 1] * inverse[k, 1]
                                                 + inverse[k, 2] * inverse[k, 2]))
    plane_gap = (1.0 - IMAGE_ROUNDING_MARGIN) / largest_row  # the smallest distance between lattice planes
    for p in range(id1.shape[0]):
        if real[p]:
            continue
        i, j = id1[p], id2[p]
        d0 = pos[j, 0] - pos[i, 0]
        d1 = pos[j, 1] - pos[i, 1]
        d2 = pos[j, 2] - pos[i, 2]
        ok0, a0 = _reduced(inverse, 0, d0, d1, d2, box)
        ok1, a1 = _reduced(inverse, 1, d0, d1, d2, box)
        ok2, a2 = _reduced(inverse, 2, d0, d1, d2, box)
        if not (ok0 and ok1 and ok2):
            return False
        if box:
            cell_dist[p, 0], cell_dist[p, 1], cell_dist[p, 2] = a0, a1, a2
            continue
        # the rounded image first: well inside half the plane gap, no other image can be nearer
        near_sq, terms = _image_sq(hsize, d0, d1, d2, a0, a1, a2, 1.0)
        near_upper = near_sq + IMAGE_ROUNDING_MARGIN * terms  # >= |d + H c|^2, and >= the reference's
        other = plane_gap - math.sqrt(near_upper)  # <= the distance of any other image
        if other > 0.0 and other * other - near_upper > IMAGE_ROUNDING_MARGIN * terms:
            cell_dist[p, 0], cell_dist[p, 1], cell_dist[p, 2] = a0 + 0.0, a1 + 0.0, a2 + 0.0
            continue
        best = math.inf
        second = math.inf
        largest = 0.0
        b0 = b1 = b2 = 0.0
        for o0 in (-1.0, 0.0, 1.0):
            for o1 in (-1.0, 0.0, 1.0):
                for o2 in (-1.0, 0.0, 1.0):
                    c0, c1, c2 = a0 + o0, a1 + o1, a2 + o2
                    d_sq, terms = _image_sq(hsize, d0, d1, d2, c0, c1, c2, 0.0)
                    largest = max(largest, terms)
                    if d_sq < best:
                        second, best = best, d_sq
                        b0, b1, b2 = c0, c1, c2
                    elif d_sq < second:
                        second = d_sq
        if not second - best > IMAGE_ROUNDING_MARGIN * largest:
            return False
        cell_dist[p, 0], cell_dist[p, 1], cell_dist[p, 2] = b0, b1, b2
    return True


@_jit
def stress_sum(pos, id1, id2, idx, normal_force, shear_force, shift, total):
    """``total`` (3,3) = sum_c F_i (x1 - x2 - H c)_j over the contacts ``idx`` (S1 before 1/V), with
    ``shift`` (C,3) the reference's H c of those contacts; F = Fn + Fs and the branch in the
    reference's order."""
    for a in range(3):
        for b in range(3):
            total[a, b] = 0.0
    for q in range(idx.shape[0]):
        p = idx[q]
        i, j = id1[p], id2[p]
        f0 = normal_force[p, 0] + shear_force[p, 0]
        f1 = normal_force[p, 1] + shear_force[p, 1]
        f2 = normal_force[p, 2] + shear_force[p, 2]
        l0 = (pos[i, 0] - pos[j, 0]) - shift[q, 0]
        l1 = (pos[i, 1] - pos[j, 1]) - shift[q, 1]
        l2 = (pos[i, 2] - pos[j, 2]) - shift[q, 2]
        total[0, 0] += f0 * l0
        total[0, 1] += f0 * l1
        total[0, 2] += f0 * l2
        total[1, 0] += f1 * l0
        total[1, 1] += f1 * l1
        total[1, 2] += f1 * l2
        total[2, 0] += f2 * l0
        total[2, 1] += f2 * l1
        total[2, 2] += f2 * l2


@_jit
def stiffness_sum(idx, normal, kn, ks, total):
    """``total`` (3,) = sum_c |n_i| kn + (1 - |n_i|) ks over the contacts ``idx`` (C2 before the mean)."""
    total[0] = total[1] = total[2] = 0.0
    for q in range(idx.shape[0]):
        p = idx[q]
        for k in range(3):
            n = abs(normal[p, k])
            total[k] += n * kn[p] + (1.0 - n) * ks[p]


#: NumPy's pairwise summation: blocks of at most this many values summed with 8 accumulators
PAIRWISE_BLOCK = 128


@_jit
def _block_sum(a, start, n):
    """NumPy's sum of at most :data:`PAIRWISE_BLOCK` values (:func:`pairwise_sum`)."""
    if n < 8:
        res = -0.0
        for i in range(start, start + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        k = start + i
        r0 += a[k]
        r1 += a[k + 1]
        r2 += a[k + 2]
        r3 += a[k + 3]
        r4 += a[k + 4]
        r5 += a[k + 5]
        r6 += a[k + 6]
        r7 += a[k + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@_jit
def pairwise_sum(a, start, n):
    """sum of ``a[start:start + n]`` in the order of NumPy's ``np.add.reduce`` over a contiguous
    float64 array (numpy/_core/src/umath/loops_utils.h.src ``pairwise_sum``): fewer than 8 values
    one after the other from -0.0; up to 128 with 8 interleaved partial sums, combined as
    ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), then the rest; more: the two halves (the
    first a multiple of 8 long) summed so and added. NumPy recurses; here an explicit stack does
    (a recursive function loaded from Numba's cache can crash)."""
    if n <= PAIRWISE_BLOCK:
        return _block_sum(a, start, n)
    depth = 64  # > log2 of any array's length
    first = np.empty(depth, np.int64)
    length = np.empty(depth, np.int64)
    stage = np.zeros(depth, np.int64)  # 0: left half next, 1: right half next, 2: both summed
    left = np.empty(depth)
    first[0], length[0], stage[0] = start, n, 0
    top, value = 1, 0.0
    while top > 0:
        f = top - 1
        m = length[f]
        if m <= PAIRWISE_BLOCK:
            value = _block_sum(a, first[f], m)
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if stage[f] == 0:
            stage[f] = 1
            first[top], length[top], stage[top] = first[f], half, 0
            top += 1
        elif stage[f] == 1:
            left[f], stage[f] = value, 2
            first[top], length[top], stage[top] = first[f] + half, m - half, 0
            top += 1
        else:
            value = left[f] + value
            top -= 1
    return value


@_jit
def body_force_norm_sum(force, mass, gravity, blocked, norms):
    """(sum over the dynamic bodies of |f + m g|, their count): the numerator of
    :func:`refdem.lab.measures.unbalanced_force` before its mean, in its order (a row's
    ``einsum("ij,ij->i")`` is (f0^2 + f2^2) + f1^2, as in refdem.integrator); a body is dynamic
    when one of its six DOFs (``blocked`` (N,6)) is free (``Bodies.dynamic``); ``norms`` (N,) work."""
    n = 0
    for b in range(force.shape[0]):
        free = False
        for k in range(6):
            free = free or not blocked[b, k]
        if free:
            f0 = force[b, 0] + mass[b] * gravity[0]
            f1 = force[b, 1] + mass[b] * gravity[1]
            f2 = force[b, 2] + mass[b] * gravity[2]
            norms[n] = math.sqrt((f0 * f0 + f2 * f2) + f1 * f1)
            n += 1
    return pairwise_sum(norms, 0, n), n


@_jit
def contact_force_norm_sum(idx, normal_force, shear_force, norms):
    """sum over the contacts ``idx`` of |Fn + Fs| in :func:`refdem.lab.measures.unbalanced_force`'s
    order; ``norms`` (at least len(idx),) work."""
    for q in range(idx.shape[0]):
        p = idx[q]
        c0 = normal_force[p, 0] + shear_force[p, 0]
        c1 = normal_force[p, 1] + shear_force[p, 1]
        c2 = normal_force[p, 2] + shear_force[p, 2]
        norms[q] = math.sqrt((c0 * c0 + c2 * c2) + c1 * c1)
    return pairwise_sum(norms, 0, idx.shape[0])
