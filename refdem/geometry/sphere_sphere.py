"""Sphere–sphere contact geometry (YADE ``Ig2_Sphere_Sphere_ScGeom``, yade-formulas §1.1)."""
from __future__ import annotations

import numpy as np

from refdem.geometry.scgeom import (
    ContactGeometry,
    incident_velocity_ratcheting,
    plane_rotation,
    shear_increment,
)
from refdem.kernels import dot3, scale_rows, take_rows


class SphereSphereGeometry:
    """Penetration ``un = r1 + r2 - |x2 - x1|``, normal ``(x2 - x1)/|x2 - x1|``,
    contact point ``x1 + (r1 - un/2) n``; shear increment with the anti-ratcheting correction.

    A pair becomes a contact when ``un >= 0``; once real it is updated every step until the law
    erases it (``un < 0``). The overlap test runs over every potential pair (P); everything else
    only over the active ones (A), gathered once with ``np.take`` (:mod:`refdem.kernels`).
    """

    table = "sphere_sphere"

    def __call__(self, bodies, table, dt: float) -> ContactGeometry | None:
        if len(table) == 0:
            return None
        i1, i2 = table.id1, table.id2
        pos = bodies.pos
        d = self.separation(bodies, table)  # (P,3)
        dist = np.sqrt(dot3(d, d))
        radius = bodies.radius
        r1, r2 = radius[i1], radius[i2]
        un_all = r1 + r2 - dist
        active = un_all >= 0.0
        active |= table.real
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            return None
        id1, id2 = i1[idx], i2[idx]
        r1, r2, un, dist = r1[idx], r2[idx], un_all[idx], dist[idx]
        n = take_rows(d, idx) / dist.repeat(3).reshape(-1, 3)
        is_new = ~table.real[idx]
        w1, w2 = take_rows(bodies.angvel, id1), take_rows(bodies.angvel, id2)
        orth, twist = plane_rotation(take_rows(table["normal"], idx), n, w1, w2, dt, is_new)
        vr = incident_velocity_ratcheting(take_rows(bodies.vel, id1), self.velocity2(bodies, table, idx), w1, w2,
                                          r1, r2, un, n)
        return ContactGeometry(
            idx=idx,
            is_new=is_new,
            id1=id1,
            id2=id2,
            normal=n,
            un=un,
            contact_point=take_rows(pos, id1) + scale_rows(r1 - 0.5 * un, n),
            radius1=r1,
            radius2=r2,
            orthonormal_axis=orth,
            twist_axis=twist,
            shear_inc=shear_increment(vr, n, dt),
        )

    # the two places a periodic cell enters (refdem.periodic.geometry overrides them)

    def separation(self, bodies, table):
        """(P,3) x2 - x1 of every potential pair."""
        return take_rows(bodies.pos, table.id2) - take_rows(bodies.pos, table.id1)

    def velocity2(self, bodies, table, idx):
        """(A,3) velocity of body 2 of the active rows ``idx``."""
        return take_rows(bodies.vel, table.id2.take(idx))
