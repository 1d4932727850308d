"""The sphere–sphere contacts of a periodic cell in the compiled linear pass (Numba).

The reference is the NumPy path of :class:`refdem.periodic.run.PeriodicRun`:
:class:`refdem.periodic.geometry.PeriodicSphereGeometry`, ``FrictionalPhysics``, ``CundallStrack``.
A periodic contact is the walled one between body 1 and the image of body 2 (docs/periodic.md §2,
refdem.periodic.cell P4-P5)::

    d  = (x2 + H c) - x1                 the branch with the shift
    vr = alpha ((v2 + L H_prev c) - v1) + ...   the relative velocity with the shift velocity

so this pass is :class:`refdem.compiled.sphere_contacts.SphereContactPass` (the same loops, the same
physics and law, one or more threads) with each pair's image terms as its per-pair geometry input
(the ``closest`` argument of ``sphere_contacts._pair_geometry``: H c in columns 0-2, L H_prev c in
3-5). Those terms are the cell's own product :meth:`refdem.periodic.cell.PeriodicCell.image_terms`
on the whole table, of which the reference geometry reads the columns, after the same nearest-image update of the pairs that are not contacts
(:func:`refdem.periodic.geometry.update_images`): the results are the reference's bits
(tests/periodic/test_compiled_periodic.py). That update runs first in the compiled loop
:func:`refdem.compiled.periodic_cell.nearest_images`, which takes a pair's image only where no
rounding can change it, and leaves the step to the reference otherwise (tests/periodic/test_compiled_cell.py).
"""
from __future__ import annotations

import numpy as np

from refdem.compiled import module as compiled_module
from refdem.compiled.sphere_contacts import SphereContactPass
from refdem.periodic.geometry import CELL_DIST, update_images


class PeriodicContactPass(SphereContactPass):
    """Geometry, physics and Cundall–Strack law of a periodic scene's ``sphere_sphere`` table in the
    compiled loops; a drop-in for the three functors of :class:`refdem.periodic.run.PeriodicRun`."""

    def __init__(self, cell, threads: int = 1):
        super().__init__(stiffness_sums=False, threads=threads)
        self.cell = cell
        self._was_contact = None

    def closest_points(self, scene, table) -> np.ndarray:
        """(P,6) the image terms of every pair: H c, L H_prev c (P4, P5)."""
        cell, cell_dist = self.cell, table[CELL_DIST]
        if not compiled_module("periodic_cell").nearest_images(scene.bodies.pos, table.id1, table.id2, table.real,
                                                               cell.inverse, cell.hsize, cell.sheared, cell_dist):
            cell_dist = update_images(cell, scene.bodies.pos, table)  # a pair near a rounding tie: the reference
        self._was_contact = table.real.copy()
        return self.cell.image_terms(cell_dist)

    def run(self, scene, table, tan_phi_table, sums, record) -> None:
        super().run(scene, table, tan_phi_table, sums, record)
        # a contact that ended gets a fresh history, its cell distance included (ContactTable.erase)
        ended = np.flatnonzero(self._was_contact & ~table.real)
        if len(ended):
            table[CELL_DIST][ended] = 0.0

