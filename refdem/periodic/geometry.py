"""Sphere–sphere contacts across the periodic cell (YADE ``Ig2_Sphere_Sphere_ScGeom`` with shift2).

The plain geometry (:class:`refdem.geometry.SphereSphereGeometry`) with the image of body 2 (docs/periodic.md §2)::

    d  = (x2 + H c) - x1                              branch with the shift (P4 of refdem.periodic.cell)
    vr = alpha (v2 + L H_prev c - v1) + ...            relative velocity with the shift velocity (P5)

(pkg/dem/Ig2_Sphere_Sphere_ScGeom.cpp ``go``; pkg/dem/ScGeom.cpp ``getIncidentVel`` adds
``alpha shiftVel`` to the ratcheting-corrected velocity). The cell distance ``c`` of a pair is the
nearest image while the pair is only potential (the collider's choice, YADE
``InsertionSortCollider::spatialOverlapPeri``) and frozen while it is a contact (YADE keeps
``Interaction.cellDist`` for the life of the interaction), in the table field ``cell_dist``.
"""
from __future__ import annotations

import numpy as np

from refdem.geometry.sphere_sphere import SphereSphereGeometry
from refdem.kernels import take_rows

#: the history field of a contact's cell distance (integers, stored as floats)
CELL_DIST = "cell_dist"


def image_velocity(velocity2: np.ndarray, shift_velocity: np.ndarray) -> np.ndarray:
    """Velocity of the image of body 2: v2 + L H_prev c (pkg/dem/ScGeom.cpp ``getIncidentVel``)."""
    return velocity2 + shift_velocity


def update_images(cell, pos: np.ndarray, table) -> np.ndarray:
    """The table's cell distances after the nearest image of every pair that is not a contact has
    been taken (the collider's choice; a contact keeps its own): -> ``table[CELL_DIST]`` (P,3).
    The periodic geometry and the compiled periodic pass (refdem.compiled.periodic_contacts) call it."""
    cell_dist = table[CELL_DIST]
    potential = np.flatnonzero(~table.real)
    if len(potential):
        separation = take_rows(pos, table.id2.take(potential)) - take_rows(pos, table.id1.take(potential))
        cell_dist[potential] = cell.nearest_image(separation)
    return cell_dist


class PeriodicSphereGeometry(SphereSphereGeometry):
    """Sphere–sphere geometry between body 1 and the image of body 2 shifted by its cell distance."""

    def __init__(self, cell):
        self.cell = cell

    def separation(self, bodies, table):
        cell_dist = update_images(self.cell, bodies.pos, table)
        # (x2 + H c) - x1 in YADE's order of the sums (the overlap is a small difference of these)
        return (take_rows(bodies.pos, table.id2) + self.cell.shift(cell_dist)) - take_rows(bodies.pos, table.id1)

    def velocity2(self, bodies, table, idx):
        # the shift velocity of every pair, then the active rows: the compiled pass reads the same array
        return image_velocity(super().velocity2(bodies, table, idx),
                              take_rows(self.cell.shift_velocity(table[CELL_DIST]), idx))
