"""Sphere–sphere contact geometry (YADE ``Ig2_Sphere_Sphere_ScGeom``, yade-facts §1.1)."""
from __future__ import annotations

import numpy as np

from refdem.geometry.scgeom import (
    ContactGeometry,
    incident_velocity_ratcheting,
    plane_rotation,
    shear_increment,
)


class SphereSphereGeometry:
    """Penetration ``un = r1 + r2 - |x2 - x1|``, normal ``(x2 - x1)/|x2 - x1|``,
    contact point ``x1 + (r1 - un/2) n``; shear increment with the anti-ratcheting correction.

    A pair becomes a contact when ``un >= 0``; once real it is updated every step until the law
    erases it (``un < 0``).
    """

    table = "sphere_sphere"

    def __call__(self, bodies, table, dt: float) -> ContactGeometry | None:
        if len(table) == 0:
            return None
        i1, i2 = table.id1, table.id2
        d = bodies.pos[i2] - bodies.pos[i1]  # (P,3)
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        r1, r2 = bodies.radius[i1], bodies.radius[i2]
        un_all = r1 + r2 - dist
        idx = np.flatnonzero(table.real | (un_all >= 0.0))
        if len(idx) == 0:
            return None
        id1, id2 = i1[idx], i2[idx]
        r1, r2, un = r1[idx], r2[idx], un_all[idx]
        n = d[idx] / dist[idx, None]
        is_new = ~table.real[idx]
        w1, w2 = bodies.angvel[id1], bodies.angvel[id2]
        orth, twist = plane_rotation(table["normal"][idx], n, w1, w2, dt, is_new)
        vr = incident_velocity_ratcheting(bodies.vel[id1], bodies.vel[id2], w1, w2, r1, r2, un, n)
        return ContactGeometry(
            idx=idx,
            is_new=is_new,
            id1=id1,
            id2=id2,
            normal=n,
            un=un,
            contact_point=bodies.pos[id1] + (r1 - 0.5 * un)[:, None] * n,
            radius1=r1,
            radius2=r2,
            orthonormal_axis=orth,
            twist_axis=twist,
            shear_inc=shear_increment(vr, n, dt),
        )
