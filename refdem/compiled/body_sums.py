"""Per-body sums gathered from per-pair rows, in table order (Numba, ``parallel=True``).

The Hertz–Mindlin and cohesion-moment passes compute their pairs at once (each pair writes only its
own history row and its own rows here), then each body gathers what it receives, as the linear
pass does (:func:`refdem.compiled.sphere_contacts._gather_sides`, whose body groups
:class:`~refdem.compiled.sphere_contacts.BodyGroups` this gather reads): the pairs in which the body
is body 1, then those in which it is body 2, each list in table order. That is the order in which
the one-thread scatter (and the NumPy reference's ``bincount`` per body side) adds them, so the sums
have the same bits for any number of threads.

The linear pass keeps its own gather, which forms its torques from per-pair ``n x F`` and the two
arms inside the gather; these laws' torques come from the contact point and differ per side, so
they are written as rows.
"""
from __future__ import annotations

import types

import numba

from refdem.compiled.sphere_contacts import KEPT, _inline, _jit, _pjit  # noqa: F401  (KEPT: a kept pair's bit)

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
    ``scatter`` (the one-thread loops, whose pairs run in table order), added to ``out[k, body]`` at
    once: the same additions in the same order as the gather's, without the rows' memory traffic."""
    if scatter:
        out[k, body, 0] += x0
        out[k, body, 1] += x1
        out[k, body, 2] += x2
    else:
        rows[p, k, 0], rows[p, k, 1], rows[p, k, 2] = x0, x1, x2


#: from this many iterations a one-thread loop runs its parallel compilation (on one thread: one chunk,
#: the whole range in order): Numba outlines a ``prange`` body into a function of its own, which runs
#: these long loops faster than the serial compilation does (as in the linear pass); below it, the
#: parallel launch's fixed cost (some µs per call) is more than it saves (docs/performance.md)
PARALLEL_FROM = 1000


def _renamed(source, suffix: str):
    """``source`` as a function of its own named ``<qualname><suffix>``: Numba's cache files are named
    by a function's qualified name and line and do not tell a parallel compilation from a serial one,
    so two compilations of one function would load each other's code."""
    twin = types.FunctionType(source.__code__, source.__globals__, source.__name__ + suffix, source.__defaults__,
                              source.__closure__)
    twin.__qualname__ = source.__qualname__ + suffix
    return twin


class TwoForms:
    """A loop written with ``numba.prange``, compiled twice from the one source: serially (``prange``
    is ``range``) and with ``parallel=True``. ``form(threads, size)`` -> (loop, scatter) for a loop of
    ``size`` iterations: with more than one thread the parallel loop writing rows for
    :func:`_gather_rows`; with one (:func:`refdem.compiled.use_threads` set it, so the iterations run in
    table order) either form, adding its rows to the per-body sums at once (:func:`put_row`). They all
    give the same bits (tests/refdem/test_compiled_threads.py compares one thread with two)."""

    def __init__(self, source):
        self.one_thread = _jit(source)
        self.parallel = _pjit(_renamed(source, "_parallel"))

    def form(self, threads: int, size: int) -> tuple:
        if threads > 1:
            return self.parallel, False
        return (self.parallel if size >= PARALLEL_FROM else self.one_thread), True


gather_rows = _pjit(_gather_rows)
