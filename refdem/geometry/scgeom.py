"""What every sphere contact geometry shares (YADE ``ScGeom``, yade-formulas §1.5).

Array shapes: A = number of active contacts; vectors are (A,3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from refdem.kernels import dot3, put_rows, scale_rows
from refdem.kernels import cross3 as cross


@dataclass
class ContactGeometry:
    """Geometry of the active contacts of one table for one step.

    idx : (A,) rows of the contact table;  is_new : (A,) contacts created this step
    normal : (A,3) unit normal from body 1 to body 2;  un : (A,) penetration depth (> 0 overlap)
    contact_point : (A,3);  radius1, radius2 : (A,) YADE refR1/refR2 (stiffness radii, torque arms)
    orthonormal_axis, twist_axis : (A,3) first-order rotation of the old contact plane
    shear_inc : (A,3) tangential relative displacement of this step [m]
    """

    idx: np.ndarray
    is_new: np.ndarray
    id1: np.ndarray
    id2: np.ndarray
    normal: np.ndarray
    un: np.ndarray
    contact_point: np.ndarray
    radius1: np.ndarray
    radius2: np.ndarray
    orthonormal_axis: np.ndarray
    twist_axis: np.ndarray
    shear_inc: np.ndarray


def plane_rotation(n_old, n_new, w1, w2, dt, is_new):
    """Axes of the first-order rotation of the contact plane over one step (yade-formulas §1.5).

    orthonormal_axis = n_old x n_new ;  twist_axis = (dt/2 n_old.(w1 + w2)) n_old ; both 0 for new contacts.
    """
    orth = cross(n_old, n_new)
    twist = scale_rows(0.5 * dt * dot3(n_old, w1 + w2), n_old)
    if is_new.any():
        new = np.flatnonzero(is_new)
        put_rows(orth, new, 0.0)
        put_rows(twist, new, 0.0)
    return orth, twist


def rotate(vectors, orthonormal_axis, twist_axis):
    """Carry tangential vectors (shear force, moments) onto the new plane: F -= F x o ; F -= F x t.

    Sequential, first order, not re-normalised — exactly YADE's ``ScGeom::rotate``.
    """
    vectors = vectors - cross(vectors, orthonormal_axis)
    return vectors - cross(vectors, twist_axis)


def incident_velocity_ratcheting(v1, v2, w1, w2, r1, r2, un, n):
    """Relative velocity of 2 w.r.t. 1 with McNamara's anti-ratcheting factor (yade-formulas §1.5).

    vr = alpha (v2 - v1) + w2 x (-r2 n) - w1 x (r1 n),   alpha = (r1 + r2) / (r1 + r2 - un)
    """
    reach = r1 + r2
    alpha = reach / (reach - un)
    # w2 x (-r2 n) written as -(w2 x (r2 n)): negation is exact, so the sum is the same bits
    return scale_rows(alpha, v2 - v1) - cross(w2, scale_rows(r2, n)) - cross(w1, scale_rows(r1, n))


def incident_velocity_at_point(v1, v2, w1, w2, x1, x2, point):
    """Relative velocity of the material points of 2 and 1 at ``point``: (v2 + w2 x c2) - (v1 + w1 x c1)."""
    return (v2 + cross(w2, point - x2)) - (v1 + cross(w1, point - x1))


def shear_increment(vr, n, dt):
    """Tangential part of the relative velocity times dt: (vr - (n.vr) n) dt."""
    return (vr - scale_rows(dot3(n, vr), n)) * dt
