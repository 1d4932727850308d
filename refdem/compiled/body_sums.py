"""Per-body sums from per-pair rows, in table order, for the Hertz–Mindlin and moment passes (Numba).

These passes compute their pairs at once (each pair writes only its own history row and its own
rows here), then each body gathers what it receives, as the linear pass does
(:func:`refdem.compiled.sphere_contacts._gather_sides`, whose body groups
:class:`~refdem.compiled.sphere_contacts.BodyGroups` this gather reads): the pairs in which the body
is body 1, then those in which it is body 2, each list in table order. That is the order in which
the NumPy reference's ``bincount`` per body side adds them, so the sums have the same bits for any
number of threads. With one thread the loops (compiled with ``parallel=True``, as the linear pass's:
Numba's outlined ``prange`` body runs this long arithmetic faster than a serial compilation) add
each row to the sums at once (:func:`put_row`), in the same order.

The linear pass keeps its own gather, which forms its torques from per-pair ``n x F`` and the two
arms inside the gather; these laws' torques come from the contact point and differ per side, so
they are written as rows.
"""
from __future__ import annotations

import numba

from refdem.compiled.sphere_contacts import KEPT, _inline, _pjit  # noqa: F401  (KEPT: a kept pair's bit)

#: bits of a pair's ``flags`` (a kept pair has ``KEPT`` = 2, as its status): loaded (|Fn| != 0), in
#: the moment law, sliding
LOADED, MOMENT_LAW, SLIDING = 4, 8, 16


def _gather_rows(start1, order1, start2, order2, flags, sides, needs, rows, out):
    """Per body b (at once with threads): ``out[k, b]`` (K,N,3) += ``rows[p, k]`` (P,K,3) over the pairs p
    in which b is body 1 (``sides[k]`` = 0; pairs ``order1[start1[b]:start1[b+1]]``) or body 2
    (``sides[k]`` = 1, ``order2``) whose ``flags[p]`` have every bit of ``needs[k]``, in table order."""
    slots = out.shape[0]
    for b in numba.prange(out.shape[1]):
        for side in range(2):
            start, order = (start1, order1) if side == 0 else (start2, order2)
            for q in range(start[b], start[b + 1]):
                p = order[q]
                f = flags[p]
                for k in range(slots):
                    if sides[k] == side and (f & needs[k]) == needs[k]:
                        out[k, b, 0] += rows[p, k, 0]
                        out[k, b, 1] += rows[p, k, 1]
                        out[k, b, 2] += rows[p, k, 2]


@_inline
def put_row(scatter, rows, out, p, k, body, x0, x1, x2):
    """Row k of pair p, for body ``body``: stored in ``rows[p, k]`` for :func:`_gather_rows`, or, when
    ``scatter`` (one thread: the loop's single chunk runs the pairs in table order), added to
    ``out[k, body]`` at once: the same additions in the same order as the gather's, without the
    rows' memory traffic and the gather's second pass."""
    if scatter:
        out[k, body, 0] += x0
        out[k, body, 1] += x1
        out[k, body, 2] += x2
    else:
        rows[p, k, 0], rows[p, k, 1], rows[p, k, 2] = x0, x1, x2


gather_rows = _pjit(_gather_rows)
