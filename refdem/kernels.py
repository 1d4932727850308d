"""Fast, bit-identical forms of the few array operations the step spends its time in.

Measured on NumPy 2.4 (one core, A = 10 500 rows, see docs/performance.md): row gathers and
scatters of ``(P,3)`` arrays by an index array, and products of an ``(A,)`` factor broadcast over an
``(A,3)`` array, take the slow general paths of NumPy's indexing and broadcasting machinery:

=======================================  =========  ======================================  =========
operation                                 µs         replacement                              µs
=======================================  =========  ======================================  =========
``a[idx]`` (gather rows)                  200        ``np.take(a, idx, axis=0)``              15
``a[idx] = v`` (scatter rows)             210        flat 1-d scatter on ``3 idx + k``        45
``a[mask]`` (boolean rows)                380        ``np.take(a, flatnonzero(mask), 0)``     50
``s[:, None] * v``                        55-70      ``v * s3`` with ``s3`` repeated          30
``einsum("ij,ij->i", a, b)``              45-85      columns, same summation order            25-45
=======================================  =========  ======================================  =========

Every function here returns exactly the same bits as the plain expression it replaces (same
products, same summation order); ``tests/refdem/test_perf_kernels.py`` checks that.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

from refdem.vec import cross as cross3  # noqa: F401  (the one home of the cross product)


def take_rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` for an integer index array: (P, ...) , (A,) -> (A, ...).

    The array method, not ``np.take``: the same call without the two Python-level wrappers of
    ``np.take`` (≈ 1 µs a call, ~50 calls a step)."""
    return a.take(idx, axis=0)


def mask_rows(a: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``a[mask]`` for a boolean mask of the rows: (P, ...), (P,) bool -> (A, ...)."""
    return a.take(np.flatnonzero(mask), axis=0)


def flat_index(idx: np.ndarray, width: int) -> np.ndarray:
    """Flat element indices of rows ``idx`` of a C-ordered (P, width) array: (A,) -> (width A,),
    ``width idx + k`` row by row."""
    out = np.empty((len(idx), width), np.int64)
    np.multiply(idx, width, out=out[:, 0])
    for k in range(1, width):
        np.add(out[:, 0], k, out=out[:, k])
    return out.reshape(-1)


def flat_index3(idx: np.ndarray) -> np.ndarray:
    """Flat element indices of rows ``idx`` of a C-ordered (P,3) array: (A,) -> (3A,) ``3 idx + k``."""
    return flat_index(idx, 3)


def put_rows(a: np.ndarray, idx: np.ndarray, values, flat3: np.ndarray | None = None) -> None:
    """``a[idx] = values`` for a C-contiguous (P,) or (P,3) array ``a``.

    ``flat3`` (from :func:`flat_index3`) may be passed when several (P,3) arrays are scattered with
    the same ``idx``. Falls back to plain indexing for any other shape or layout.
    """
    if a.ndim == 1:
        a[idx] = values
        return
    if a.ndim == 2 and a.shape[1] == 3 and a.flags.c_contiguous:
        flat3 = flat_index3(idx) if flat3 is None else flat3
        values = np.asarray(values, dtype=a.dtype)
        if values.ndim == 0:
            a.reshape(-1)[flat3] = values
        else:
            a.reshape(-1)[flat3] = np.ascontiguousarray(values).reshape(-1)
        return
    a[idx] = values


def repeat3(s: np.ndarray) -> np.ndarray:
    """(A,) -> (A,3), each value three times (the broadcast of ``s[:, None]``, materialised)."""
    return s.repeat(3).reshape(len(s), 3)


def scale_rows(s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``s[:, None] * v`` for (A,) and (A,3) (same products, no broadcasting)."""
    return repeat3(s) * v


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (A,3) arrays, bit-identical to ``einsum("ij,ij->i", a, b)``.

    NumPy's einsum sums three terms as ``(a0 b0 + a2 b2) + a1 b1``; so does this.
    """
    return (a[:, 0] * b[:, 0] + a[:, 2] * b[:, 2]) + a[:, 1] * b[:, 1]


def accumulate(out: np.ndarray, ids: np.ndarray, values: np.ndarray, flat: np.ndarray | None = None) -> None:
    """``out[ids] += values`` with repeated ids summed; (N,3) += (A,3), one ``bincount`` in all.

    One bincount over the flat element index ``3 id + k`` (:func:`flat_index3`, which may be
    passed as ``flat`` when the same ids are reduced again): every element ``(id, k)`` sums its
    contributions in the order of ``ids``, exactly as one bincount per component does, so the
    result is bit-identical to that; the weights are read contiguously (a component column
    ``values[:, k]`` is strided and bincount copies it first).
    """
    n, width = out.shape
    if width != 3 or not out.flags.c_contiguous:
        for k in range(width):
            out[:, k] += np.bincount(ids, weights=values[:, k], minlength=n)
        return
    flat = flat_index3(ids) if flat is None else flat
    weights = np.ascontiguousarray(values, dtype=float).reshape(-1)
    out.reshape(-1)[:] += np.bincount(flat, weights=weights, minlength=3 * n)


def libm_pow(x: np.ndarray, exponent: float) -> np.ndarray:
    """``pow(x_i, exponent)`` of the C library, elementwise (A,) -> (A,).

    Not ``np.power``: NumPy 2.x computes it with its own SIMD routine, which differs from the C
    library's ``pow`` (what YADE's ``math::pow`` and Numba call) in the last bit for 5.3 % of
    overlaps x^1.5 and 0.1 % of x^0.5 (measured on 1e5 values in [1e-7, 1e-4]); ``math.pow`` is the
    C library's. About 50 ns a value (measured: 48 ns on 1e4 values, np.power 2.4 ns)."""
    return np.fromiter(map(math.pow, x.tolist(), itertools.repeat(float(exponent))), float, len(x))
