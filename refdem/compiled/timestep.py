"""The global-stiffness time step's per-body reductions in one compiled loop (Numba).

:class:`refdem.timestep.GlobalStiffnessTimeStepper` is the reference: when every contact table's
pass left its per-body stiffness sums for this step (:mod:`refdem.compiled.sphere_contacts`,
:mod:`refdem.compiled.moment_contacts`), the stepper adds them (:func:`add_stiffness_sums`, the
reference's ``kt += sums[0]; kt += sums[1]; kr += ...`` element by element in its order) and
:func:`smallest_body_step` does its per-body formulas (yade-formulas §5) with NumPy's rules:
``np.maximum`` / ``np.minimum`` propagate a NaN, ``np.where(kr != 0, I / kr, inf)``, the square
root is IEEE's, the minimum over bodies is exact. Same bits (tests/refdem/test_compiled.py runs the
global-stiffness step with both kernels).
"""
from __future__ import annotations

import math

import numba

_jit = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy")


@_jit
def _maximum(a, b):
    """np.maximum of two floats (a NaN wins)."""
    return a if (a >= b or a != a) else b


@_jit
def _minimum(a, b):
    """np.minimum of two floats (a NaN wins)."""
    return a if (a <= b or a != a) else b


@_jit
def add_stiffness_sums(kt, kr, sums):
    """kt += sums[0]; kt += sums[1]; kr += sums[2]; kr += sums[3] (all (N,3)), in that order."""
    for side in range(2):
        s = sums[side]
        for b in range(kt.shape[0]):
            for k in range(3):
                kt[b, k] = kt[b, k] + s[b, k]
    for side in range(2, 4):
        s = sums[side]
        for b in range(kr.shape[0]):
            for k in range(3):
                kr[b, k] = kr[b, k] + s[b, k]


@_jit
def smallest_body_step(kt, kr, dynamic, mass, inertia, factor):
    """(some body has a stiffness, min over those bodies of factor sqrt(min(m / max K_t, min_i I_i / K_r,i)))
    over the dynamic bodies with a nonzero K_t component; the minimum is NaN when one of them is."""
    some = False
    smallest = math.inf
    nan = False
    for b in range(kt.shape[0]):
        k0, k1, k2 = kt[b, 0], kt[b, 1], kt[b, 2]
        if not dynamic[b] or not (k0 != 0.0 or k1 != 0.0 or k2 != 0.0):
            continue
        some = True
        t2 = mass[b] / _maximum(_maximum(k0, k1), k2)
        r0 = inertia[b, 0] / kr[b, 0] if kr[b, 0] != 0.0 else math.inf
        r1 = inertia[b, 1] / kr[b, 1] if kr[b, 1] != 0.0 else math.inf
        r2 = inertia[b, 2] / kr[b, 2] if kr[b, 2] != 0.0 else math.inf
        dt = factor * math.sqrt(_minimum(t2, _minimum(_minimum(r0, r1), r2)))
        if dt != dt:
            nan = True
        elif dt < smallest:
            smallest = dt
    return some, (math.nan if nan else smallest)
