"""Box–sphere contact geometry (YADE ``Ig2_Box_Sphere_ScGeom``, yade-formulas §1.3).

Body 1 is always the box. The sphere centre is expressed in the box frame and clamped to the
box extents: the clamped point is the closest point of the box.

* centre outside the box: ``un = R - |c_s|`` with ``c_s`` from the sphere centre to the closest
  point, normal ``-c_s/|c_s|`` (box -> sphere), contact point halfway between the closest box
  point and the deepest sphere point; relative velocity of the material points at the contact
  point (no anti-ratcheting term);
* centre inside the box: normal along the face nearest to the centre, ``un = d_face + R``,
  anti-ratcheting relative velocity with ``r1 = r2 = R``.
Both radii are the sphere radius (stiffness and torque arms).
"""
from __future__ import annotations

import numpy as np

from demval.contract.geometry import box_clamp
from refdem.geometry.scgeom import (
    ContactGeometry,
    incident_velocity_at_point,
    incident_velocity_ratcheting,
    plane_rotation,
    shear_increment,
)
from refdem.kernels import dot3, repeat3, scale_rows, take_rows
from refdem.scene import BoxRotations


def _unrotated(ori: np.ndarray, boxes: np.ndarray) -> bool:
    """True when every box has the identity orientation (1, 0, 0, 0) exactly: its rotation matrix
    is then I and the products with it return their operand (up to the sign of a zero)."""
    q = take_rows(ori, boxes)
    return bool(np.all(q[:, 0] == 1.0)) and not q[:, 1:].any()


def _pair_rotations(bodies, box_rot: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """(P,3,3) rotation matrices (box frame -> global) of the boxes ``ib`` of the pairs, from the
    boxes' (B,3,3) ``box_rot`` (:class:`refdem.scene.BoxRotations`)."""
    boxes = bodies.box_ids
    slot = np.zeros(len(bodies), np.int64)
    slot[boxes] = np.arange(len(boxes))
    return take_rows(box_rot, slot[ib])


def closest_box_points(bodies, ib: np.ndarray, js: np.ndarray, box_rotations):
    """The closest point of box ``ib[p]`` to the centre of sphere ``js[p]``, per pair.

    -> (rel, local, rot, ext, on_box, inside): sphere centre relative to the box centre, the same
    in the box frame (R^T rel), the (P,3,3) rotations box -> global (None when every box has the
    identity orientation; ``box_rotations`` a :class:`refdem.scene.BoxRotations`), the box extents, the closest box point relative to the box centre
    (R clamp(R^T rel, -ext, ext)) and whether the sphere centre is inside its box.
    """
    ext = take_rows(bodies.half_size, ib)
    rel = take_rows(bodies.pos, js) - take_rows(bodies.pos, ib)
    if _unrotated(bodies.ori, bodies.box_ids):  # every box frame is the global one (walls): R = I, R^T x = x exactly
        rot = None
        local = rel
    else:  # one rotation matrix per box (a few), then one row per pair
        rot = _pair_rotations(bodies, box_rotations(bodies), ib)  # (P,3,3) box -> global
        local = np.einsum("pji,pj->pi", rot, rel)  # R^T rel
    clamped, inside = box_clamp(local, ext)
    on_box = clamped if rot is None else np.einsum("pij,pj->pi", rot, clamped)
    return rel, local, rot, ext, on_box, inside


class BoxSphereGeometry:
    table = "box_sphere"

    def __init__(self):
        self.box_rotations = BoxRotations()

    def __call__(self, bodies, table, dt: float) -> ContactGeometry | None:
        if len(table) == 0:
            return None
        ib, js = table.id1, table.id2
        radius = bodies.radius[js]
        pos = bodies.pos
        rel, local, rot, ext, on_box, inside = closest_box_points(bodies, ib, js, self.box_rotations)
        to_box = on_box - rel  # from the sphere centre to that point
        gap = np.sqrt(dot3(to_box, to_box))
        un_all = np.where(inside, np.inf, radius - gap)
        idx = np.flatnonzero(table.real | (un_all >= 0.0))
        if len(idx) == 0:
            return None
        id1, id2 = ib[idx], js[idx]
        R = radius[idx]
        inside = inside[idx]
        any_inside = bool(inside.any())
        xb, xs = take_rows(pos, id1), take_rows(pos, id2)
        # outside: the usual case (every row is computed so; rows inside are overwritten below)
        with np.errstate(invalid="ignore", divide="ignore"):  # gap = 0 only for rows inside
            n = -take_rows(to_box, idx) / repeat3(take_rows(gap, idx))
        un = take_rows(un_all, idx)
        cp = 0.5 * ((xb + take_rows(on_box, idx)) + (xs - scale_rows(R, n)))
        if any_inside:  # centre inside the box: push out through the nearest face
            k = idx[inside]
            if rot is None:
                rot = _pair_rotations(bodies, self.box_rotations(bodies), ib)
            depth_to_face = ext[k] - np.abs(local[k])
            axis = np.argmin(depth_to_face, axis=1)
            rows = np.arange(len(k))
            n_local = np.zeros((len(k), 3))
            n_local[rows, axis] = np.where(local[k][rows, axis] > 0.0, 1.0, -1.0)
            n_in = np.einsum("pij,pj->pi", rot[k], n_local)
            n_in /= np.linalg.norm(n_in, axis=1)[:, None]
            d_face = depth_to_face[rows, axis]
            pt1 = xs[inside] + d_face[:, None] * n_in
            pt2 = xs[inside] - R[inside, None] * n_in
            n[inside] = n_in
            un[inside] = np.linalg.norm(pt1 - pt2, axis=1)
            cp[inside] = 0.5 * (pt1 + pt2)
        is_new = ~table.real[idx]
        v1, v2 = take_rows(bodies.vel, id1), take_rows(bodies.vel, id2)
        w1, w2 = take_rows(bodies.angvel, id1), take_rows(bodies.angvel, id2)
        orth, twist = plane_rotation(take_rows(table["normal"], idx), n, w1, w2, dt, is_new)
        vr = incident_velocity_at_point(v1, v2, w1, w2, xb, xs, cp)
        if any_inside:
            vr[inside] = incident_velocity_ratcheting(
                v1[inside], v2[inside], w1[inside], w2[inside], R[inside], R[inside], un[inside], n[inside]
            )
        return ContactGeometry(
            idx=idx,
            is_new=is_new,
            id1=id1,
            id2=id2,
            normal=n,
            un=un,
            contact_point=cp,
            radius1=R,
            radius2=R,
            orthonormal_axis=orth,
            twist_axis=twist,
            shear_inc=shear_increment(vr, n, dt),
        )
