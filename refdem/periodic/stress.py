"""Stress and balance of a periodic packing (YADE ``Shop::getStress``, ``Shop::unbalancedForce``).

Love–Weber stress over the cell (preprocessing/dem/Shop_02.cpp ``getStress``; docs/periodic.md §4)::

    sigma_ij = 1/V sum_c F_i (x1 - x2 - H c)_j ,   V = det H                              (S1)

F = Fn + Fs the force on body 2, c the contact's cell distance, x the current (unwrapped)
positions and H the current cell. Tension is positive and the tensor is not symmetrised: YADE's
convention (refdem.lab.measures.love_weber_stress, for walled samples, is compression positive and
symmetric). V is the volume of the cell, voids included — the volume whose boundary the
contact forces cross; the volume of the solid would overstate the stress by 1/(1 - porosity).
"""
from __future__ import annotations

import numpy as np

from refdem.compiled import module as compiled_module
from refdem.kernels import take_rows
from refdem.lab.measures import unbalanced_force
from refdem.periodic.geometry import CELL_DIST

__all__ = ["cell_stress", "stress_volume", "solid_volume", "unbalanced_force", "unbalanced", "porosity"]


def stress_volume(scene) -> float:
    """V of (S1): the volume of the cell [m^3]."""
    return scene.cell.volume


def solid_volume(scene) -> float:
    """sum 4/3 pi r^3 over the spheres [m^3]."""
    r = scene.bodies.radius[scene.bodies.is_sphere]
    return float(np.sum(4.0 / 3.0 * np.pi * r**3))


def porosity(scene) -> float:
    """(V - V_solid)/V with V the cell volume (YADE ``porosity()`` in a periodic scene)."""
    volume = scene.cell.volume
    return (volume - solid_volume(scene)) / volume


def cell_stress(scene, compiled: bool = False, idx=None) -> np.ndarray:
    """(3,3) stress (S1) from the real sphere–sphere contacts [Pa], tension positive; ``compiled``:
    the sum in the compiled loop :func:`refdem.compiled.periodic_cell.stress_sum` (the same bits;
    the shifts H c are this function's own product); ``idx``: the table's ``real_ids()`` when the
    caller has them."""
    table = scene.contacts.get("sphere_sphere")
    total = np.zeros((3, 3))
    if table is not None and len(table):
        idx = table.real_ids() if idx is None else idx
        h = table.history
        pos = scene.bodies.pos
        shift = scene.cell.shift(take_rows(h[CELL_DIST], idx))
        if compiled:
            compiled_module("periodic_cell").stress_sum(pos, table.id1, table.id2, idx, h["normal_force"],
                                                        h["shear_force"], shift, total)
        else:
            # gathers by ``take`` (the values of fancy indexing, several times faster)
            force = take_rows(h["normal_force"], idx) + take_rows(h["shear_force"], idx)
            branch = take_rows(pos, table.id1.take(idx)) - take_rows(pos, table.id2.take(idx)) - shift
            total = np.einsum("ci,cj->ij", force, branch)
    return total / stress_volume(scene)


def unbalanced(scene, compiled: bool = False) -> float:
    """:func:`refdem.lab.measures.unbalanced_force`; ``compiled``: its two sums in the compiled loops
    of refdem.compiled.periodic_cell (NumPy's pairwise order: the same bits), then the same divisions."""
    if not compiled:
        return unbalanced_force(scene)
    b = scene.bodies
    kernels = compiled_module("periodic_cell")
    body_sum, n_dynamic = kernels.body_force_norm_sum(b.force, b.mass, np.asarray(scene.gravity, float), b.blocked,
                                                      np.empty(len(b.force)))
    if n_dynamic == 0:
        return float("nan")
    mean_body = float(body_sum / n_dynamic)
    total, count = 0.0, 0
    for table in scene.contacts.values():
        idx = table.real_ids()
        if len(idx) == 0:
            continue
        total += float(kernels.contact_force_norm_sum(idx, table.history["normal_force"], table.history["shear_force"],
                                                      np.empty(len(idx))))
        count += len(idx)
    if count == 0 or total == 0.0:
        return float("nan")
    return mean_body / (total / count)
