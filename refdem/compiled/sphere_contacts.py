"""The contacts of one step in compiled loops (Numba): one loop per contact table.

Per potential pair, in table order, exactly what the NumPy reference does in three functors:

1. geometry — sphere–sphere (:class:`refdem.geometry.SphereSphereGeometry`, yade-formulas §1.1) or
   box–sphere with the sphere centre outside (:class:`refdem.geometry.BoxSphereGeometry`,
   §1.3); then what every ScGeom shares (§1.5): plane rotation of the old normal, shear increment;
2. physics of a new contact (:func:`refdem.physics.frictional_contact_physics`, yade-formulas §2.1);
3. the law (:class:`refdem.laws.CundallStrack`, seed Eq. 1–3): end a contact with ``un < 0``,
   ``Fn = kn un n``, rotate and increment ``Fs``, Mohr–Coulomb radial return, force and torque sums;
   and, for the global-stiffness time step, each body's stiffness sums (:mod:`refdem.timestep`).

Every product and sum is written in the reference's order (its einsum order for dot products,
``(a0 b0 + a2 b2) + a1 b1``; sums per body side in contact order, as ``bincount`` adds them; Numba
compiles without fast-math, so no fused multiply-adds): the results are bit-identical
(``tests/refdem/test_compiled.py``). What the two tables share (items 2, 3 and the plane rotation)
is one compiled function each, called from both loops.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from demval.contract import quaternion
from refdem.compiled import use_threads
from refdem.geometry.box_sphere import closest_box_points
from refdem.scene import Bodies, BoxRotations
from refdem.timestep import StiffnessInput

_jit = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy")
#: the parallel loops (``numba.prange``; refdem.compiled.threads)
_pjit = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy", parallel=True)


@_jit
def _add_row(a, i, x0, x1, x2):
    """a[i] += (x0, x1, x2) for an (N,3) array."""
    a[i, 0] += x0
    a[i, 1] += x1
    a[i, 2] += x2


#: the geometry a loop computes
SPHERE_SPHERE, BOX_SPHERE = 0, 1
#: helpers inlined into the loops at Numba IR level (a call per contact would cost more than the step)
_inline = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy", inline="always")


@_inline
def _pair_geometry(kind, p, i, j, is_new, pos, vel, angvel, radius, half_size, closest):
    """Geometry of pair p = (i, j) (``kind``): (contact?, un, n, contact point, relative velocity for
    the shear increment, r1, r2, torque arms r_i - un/2); "contact?" is False for a new pair with
    un < 0. ``closest``: for box–sphere pairs with rotated boxes, each pair's closest box point
    relative to the box centre (:func:`refdem.geometry.box_sphere.closest_box_points`); no rows when
    every box has the identity orientation (the loop clamps in the global frame). For sphere–sphere
    pairs in a periodic cell, each pair's image terms (:mod:`refdem.compiled.periodic_contacts`):
    the shift H c of body 2 (columns 0-2) and its velocity L H_prev c (3-5); no rows outside a cell."""
    wa0, wa1, wa2 = angvel[j, 0], angvel[j, 1], angvel[j, 2]
    wb0, wb1, wb2 = angvel[i, 0], angvel[i, 1], angvel[i, 2]
    if kind == SPHERE_SPHERE:  # yade-formulas §1.1
        x0, x1, x2 = pos[j, 0], pos[j, 1], pos[j, 2]
        u0, u1, u2 = vel[j, 0], vel[j, 1], vel[j, 2]
        if closest.shape[0] > 0:  # the image of body 2 in a periodic cell: x2 + H c, v2 + L H_prev c
            x0, x1, x2 = x0 + closest[p, 0], x1 + closest[p, 1], x2 + closest[p, 2]
            u0, u1, u2 = u0 + closest[p, 3], u1 + closest[p, 4], u2 + closest[p, 5]
        d0 = x0 - pos[i, 0]
        d1 = x1 - pos[i, 1]
        d2 = x2 - pos[i, 2]
        dist = math.sqrt((d0 * d0 + d2 * d2) + d1 * d1)
        r1 = radius[i]
        r2 = radius[j]
        un = r1 + r2 - dist
        if is_new and not un >= 0.0:
            return False, un, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, r1, r2, 0.0, 0.0
        n0, n1, n2 = d0 / dist, d1 / dist, d2 / dist
        arm1 = r1 - 0.5 * un  # contact point x1 + (r1 - un/2) n; torque arms r_i - un/2
        arm2 = r2 - 0.5 * un
        c0, c1, c2 = pos[i, 0] + arm1 * n0, pos[i, 1] + arm1 * n1, pos[i, 2] + arm1 * n2
        # relative velocity, anti-ratcheting (§1.5): alpha (v2 - v1) - w2 x (r2 n) - w1 x (r1 n)
        reach = r1 + r2
        alpha = reach / (reach - un)
        a0, a1, a2 = r2 * n0, r2 * n1, r2 * n2
        b0, b1, b2 = r1 * n0, r1 * n1, r1 * n2
        v0 = (alpha * (u0 - vel[i, 0]) - (wa1 * a2 - wa2 * a1)) - (wb1 * b2 - wb2 * b1)
        v1 = (alpha * (u1 - vel[i, 1]) - (wa2 * a0 - wa0 * a2)) - (wb2 * b0 - wb0 * b2)
        v2 = (alpha * (u2 - vel[i, 2]) - (wa0 * a1 - wa1 * a0)) - (wb0 * b1 - wb1 * b0)
    else:  # box i, sphere j with its centre outside (yade-formulas §1.3)
        r1 = r2 = radius[j]
        x0, x1, x2 = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
        if closest.shape[0] > 0:  # rotated boxes: R clamp(R^T x), from the reference's function
            k0, k1, k2 = closest[p, 0], closest[p, 1], closest[p, 2]
        else:  # closest box point, relative to the box centre (R = I)
            e0, e1, e2 = half_size[i, 0], half_size[i, 1], half_size[i, 2]
            k0 = min(max(x0, -e0), e0)
            k1 = min(max(x1, -e1), e1)
            k2 = min(max(x2, -e2), e2)
        s0, s1, s2 = k0 - x0, k1 - x1, k2 - x2  # sphere centre -> that point
        gap = math.sqrt((s0 * s0 + s2 * s2) + s1 * s1)
        un = r2 - gap
        if is_new and not un >= 0.0:
            return False, un, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, r1, r2, 0.0, 0.0
        n0, n1, n2 = -s0 / gap, -s1 / gap, -s2 / gap
        arm1 = arm2 = r2 - 0.5 * un
        # contact point 0.5 ((x_box + closest) + (x_sphere - R n))
        c0 = 0.5 * ((pos[i, 0] + k0) + (pos[j, 0] - r2 * n0))
        c1 = 0.5 * ((pos[i, 1] + k1) + (pos[j, 1] - r2 * n1))
        c2 = 0.5 * ((pos[i, 2] + k2) + (pos[j, 2] - r2 * n2))
        # material points at the contact point: (v2 + w2 x (c - x2)) - (v1 + w1 x (c - x1))
        a0, a1, a2 = c0 - pos[j, 0], c1 - pos[j, 1], c2 - pos[j, 2]
        b0, b1, b2 = c0 - pos[i, 0], c1 - pos[i, 1], c2 - pos[i, 2]
        v0 = (vel[j, 0] + (wa1 * a2 - wa2 * a1)) - (vel[i, 0] + (wb1 * b2 - wb2 * b1))
        v1 = (vel[j, 1] + (wa2 * a0 - wa0 * a2)) - (vel[i, 1] + (wb2 * b0 - wb0 * b2))
        v2 = (vel[j, 2] + (wa0 * a1 - wa1 * a0)) - (vel[i, 2] + (wb0 * b1 - wb1 * b0))
    return True, un, n0, n1, n2, c0, c1, c2, v0, v1, v2, r1, r2, arm1, arm2


@_inline
def _plane_rotation_and_shear(is_new, h_normal, p, n0, n1, n2, v0, v1, v2, wb, wa, dt):
    """What every ScGeom shares (§1.5): plane rotation axes o, t and the shear increment u of pair p
    (wb, wa: angular velocities of bodies 1 and 2)."""
    wb0, wb1, wb2 = wb[0], wb[1], wb[2]
    wa0, wa1, wa2 = wa[0], wa[1], wa[2]
    half_dt = 0.5 * dt
    if is_new:
        o0 = o1 = o2 = t0 = t1 = t2 = 0.0
    else:  # n_old x n ; (dt/2 n_old.(w1 + w2)) n_old
        m0, m1, m2 = h_normal[p, 0], h_normal[p, 1], h_normal[p, 2]
        o0, o1, o2 = m1 * n2 - m2 * n1, m2 * n0 - m0 * n2, m0 * n1 - m1 * n0
        s = half_dt * ((m0 * (wb0 + wa0) + m2 * (wb2 + wa2)) + m1 * (wb1 + wa1))
        t0, t1, t2 = s * m0, s * m1, s * m2
    vn = (n0 * v0 + n2 * v2) + n1 * v1
    u0, u1, u2 = (v0 - vn * n0) * dt, (v1 - vn * n1) * dt, (v2 - vn * n2) * dt
    return o0, o1, o2, t0, t1, t2, u0, u1, u2


#: what :func:`_linear_pair` found: not a contact, a contact that ended, a contact kept
NO_CONTACT, ENDED, KEPT = 0, 1, 2


@_inline
def _linear_pair(kind, p, i, j, pos, vel, angvel, radius, half_size, closest, material, young, stiffness_ratio,
                 tan_phi_table, real, h_normal, h_shear, h_kn, h_ks, h_tan, h_un, h_fn, h_cp, dt):
    """Geometry (``kind``), new-contact physics and Cundall–Strack law of pair p = (i, j); writes
    only row p of the history and ``real`` (so pairs may run in any order, or at once).

    -> (NO_CONTACT / ENDED / KEPT, n (3), kn, ks, r1, r2, arm1, arm2, force on body 1 (3),
    n x force (3), |Fn| != 0, sliding, slip work ((F_trial - F)/ks) . F)."""
    ok, un, n0, n1, n2, c0, c1, c2, v0, v1, v2, r1, r2, arm1, arm2 = _pair_geometry(
        kind, p, i, j, not real[p], pos, vel, angvel, radius, half_size, closest)
    if not ok:  # not (yet) a contact
        return (NO_CONTACT, 0.0, 0.0, 0.0, 0.0, 0.0, r1, r2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False,
                0.0)
    is_new = not real[p]
    o0, o1, o2, t0, t1, t2, u0, u1, u2 = _plane_rotation_and_shear(
        is_new, h_normal, p, n0, n1, n2, v0, v1, v2, angvel[i], angvel[j], dt)
    # --- physics of a new contact (yade-formulas §2.1) ---
    if is_new:
        ma, mb = material[i], material[j]
        kna = young[ma] * r1
        knb = young[mb] * r2
        h_kn[p] = 2.0 * kna * knb / (kna + knb)
        ksa = kna * stiffness_ratio[ma]
        ksb = knb * stiffness_ratio[mb]
        h_ks[p] = 2.0 * ksa * ksb / (ksa + ksb)
        h_tan[p] = tan_phi_table[ma, mb]
        h_shear[p, 0] = h_shear[p, 1] = h_shear[p, 2] = 0.0
        real[p] = True
    # --- law (seed Eq. 1-3) ---
    if un < 0.0:  # the contact ends: a potential pair again, with a fresh history
        real[p] = False
        h_kn[p] = h_ks[p] = h_tan[p] = h_un[p] = 0.0
        for k in range(3):
            h_normal[p, k] = h_shear[p, k] = h_fn[p, k] = h_cp[p, k] = 0.0
        return (ENDED, 0.0, 0.0, 0.0, 0.0, 0.0, r1, r2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False, 0.0)
    kn, ks, tan_phi = h_kn[p], h_ks[p], h_tan[p]
    knun = kn * un
    fn0, fn1, fn2 = knun * n0, knun * n1, knun * n2  # Eq. 1
    e0, e1, e2 = h_shear[p, 0], h_shear[p, 1], h_shear[p, 2]  # Eq. 2: F -= F x o; F -= F x t; F -= ks dUs
    g0 = e0 - (e1 * o2 - e2 * o1)
    g1 = e1 - (e2 * o0 - e0 * o2)
    g2 = e2 - (e0 * o1 - e1 * o0)
    fs0 = (g0 - (g1 * t2 - g2 * t1)) - ks * u0
    fs1 = (g1 - (g2 * t0 - g0 * t2)) - ks * u1
    fs2 = (g2 - (g0 * t1 - g1 * t0)) - ks * u2
    fs_sq = (fs0 * fs0 + fs2 * fs2) + fs1 * fs1
    fn_sq = (fn0 * fn0 + fn2 * fn2) + fn1 * fn1
    max_sq = fn_sq * (tan_phi * tan_phi)
    sliding = fs_sq > max_sq
    work = 0.0
    if sliding:  # Eq. 3, radial return; dissipation ((F_trial - F)/ks) . F
        ratio = math.sqrt(max_sq) / math.sqrt(fs_sq)
        q0, q1, q2 = ratio * fs0, ratio * fs1, ratio * fs2
        y0, y1, y2 = (fs0 - q0) / ks, (fs1 - q1) / ks, (fs2 - q2) / ks
        work = (y0 * q0 + y2 * q2) + y1 * q1
        fs0, fs1, fs2 = q0, q1, q2
    h_normal[p, 0], h_normal[p, 1], h_normal[p, 2] = n0, n1, n2
    h_un[p] = un
    h_fn[p, 0], h_fn[p, 1], h_fn[p, 2] = fn0, fn1, fn2
    h_shear[p, 0], h_shear[p, 1], h_shear[p, 2] = fs0, fs1, fs2
    h_cp[p, 0], h_cp[p, 1], h_cp[p, 2] = c0, c1, c2
    f0, f1, f2 = -fn0 - fs0, -fn1 - fs1, -fn2 - fs2  # on body 1
    x0, x1, x2 = n1 * f2 - n2 * f1, n2 * f0 - n0 * f2, n0 * f1 - n1 * f0  # n x f (times the arms: the torques)
    return (KEPT, n0, n1, n2, kn, ks, r1, r2, arm1, arm2, f0, f1, f2, x0, x1, x2, fn_sq != 0.0, sliding, work)


@_inline
def _stiffness_terms(n0, n1, n2, kn, ks):
    """refdem.timestep, per loaded contact: K_t (both bodies) and K_r / r^2 (3 each)."""
    a0, a1, a2 = n0 * n0, n1 * n1, n2 * n2
    dk = kn - ks
    n2_sum = (a0 + a1) + a2
    b0, b1, b2 = (n2_sum - a0) * ks, (n2_sum - a1) * ks, (n2_sum - a2) * ks
    return a0 * dk + ks, a1 * dk + ks, a2 * dk + ks, b0, b1, b2


def _contact_pairs(kind, pos, vel, angvel, radius, half_size, closest, material, young, stiffness_ratio,
                   tan_phi_table, id1, id2, real, h_normal, h_shear, h_kn, h_ks, h_tan, h_un, h_fn, h_cp, dt,
                   status, force, nxf, arms, loaded, slid, work):
    """Geometry (``kind``), new-contact physics and law of every pair of one table
    (:func:`_linear_pair`, which writes only its own row of the history and ``real``, so the pairs
    may run at once): per pair its status, and for a kept contact its force on body 1, n x force,
    the arms and radii (arm1, arm2, r1, r2), whether it is loaded, whether it slid and its slip work."""
    for p in numba.prange(id1.shape[0]):
        (st, n0, n1, n2, kn, ks, r1, r2, arm1, arm2, f0, f1, f2, x0, x1, x2, ld, sl,
         w) = _linear_pair(kind, p, id1[p], id2[p], pos, vel, angvel, radius, half_size, closest, material, young,
                           stiffness_ratio, tan_phi_table, real, h_normal, h_shear, h_kn, h_ks, h_tan, h_un, h_fn,
                           h_cp, dt)
        status[p] = st
        if st != KEPT:
            continue
        force[p, 0], force[p, 1], force[p, 2] = f0, f1, f2
        nxf[p, 0], nxf[p, 1], nxf[p, 2] = x0, x1, x2
        arms[p, 0], arms[p, 1], arms[p, 2], arms[p, 3] = arm1, arm2, r1, r2
        loaded[p] = ld
        slid[p] = sl
        work[p] = w


def _gather_sides(start1, order1, start2, order2, status, force, nxf, arms, loaded, h_normal, h_kn, h_ks,
                  f_side1, f_side2, t_side1, t_side2, kt_side1, kt_side2, kr_side1, kr_side2):
    """Per body (at once with threads): the per-side sums (N,3) of the force, the torque and (when
    ``kt_side1`` has rows) the stiffness, gathered from the kept pairs in which the body is body 1
    (pairs ``order1[start1[b]:start1[b+1]]``) and body 2 (``order2``), each list in table order, so
    that the sums do not depend on the number of threads."""
    stiffness_sums = kt_side1.shape[0] > 0
    for b in numba.prange(f_side1.shape[0]):
        for side in range(2):
            start, order = (start1, order1) if side == 0 else (start2, order2)
            for q in range(start[b], start[b + 1]):
                p = order[q]
                if status[p] != KEPT:
                    continue
                x0, x1, x2 = nxf[p, 0], nxf[p, 1], nxf[p, 2]
                arm, r = arms[p, side], arms[p, 2 + side]
                if side == 0:
                    _add_row(f_side1, b, force[p, 0], force[p, 1], force[p, 2])
                    _add_row(t_side1, b, arm * x0, arm * x1, arm * x2)
                else:
                    _add_row(f_side2, b, -force[p, 0], -force[p, 1], -force[p, 2])
                    _add_row(t_side2, b, arm * x0, arm * x1, arm * x2)
                if loaded[p] and stiffness_sums:
                    z0, z1, z2, b0, b1, b2 = _stiffness_terms(h_normal[p, 0], h_normal[p, 1], h_normal[p, 2],
                                                              h_kn[p], h_ks[p])
                    rr = r * r
                    kt, kr = (kt_side1, kr_side1) if side == 0 else (kt_side2, kr_side2)
                    _add_row(kt, b, z0, z1, z2)
                    _add_row(kr, b, rr * b0, rr * b1, rr * b2)


#: the two loops over pairs and bodies, compiled with ``parallel=True`` (cached): Numba outlines a
#: ``prange`` body into a function of its own, which runs this long inlined pair arithmetic about
#: 1.7x faster than the same loop compiled serially, even on one thread (docs/performance.md)
_contact_pairs_loop = _pjit(_contact_pairs)
_gather_sides_loop = _pjit(_gather_sides)


def _loops(threads: int):
    """(pairs, gather), run on ``threads`` threads (the same bits for any number)."""
    use_threads(threads)
    return _contact_pairs_loop, _gather_sides_loop


@_jit
def _one_thread_table(kind, pos, vel, angvel, radius, half_size, closest, material, young, stiffness_ratio,
                      tan_phi_table, id1, id2, real, h_normal, h_shear, h_kn, h_ks, h_tan, h_un, h_fn, h_cp, dt,
                      status, force, nxf, arms, loaded, slid, work, start1, order1, start2, order2, sums, stiffness,
                      out_idx, out_normal, out_kn, out_ks, out_loaded, out_r1, out_r2, slip, body_force, body_torque):
    """One table's pass on one thread in one call from Python (each call of a compiled function costs
    ≈ 0.1-0.2 µs per argument): :func:`_contact_pairs`, :func:`_gather_sides`, :func:`_compact`, then
    the side sums into the bodies' force and torque when a contact was kept (:func:`_publish_sums`);
    -> (kept, sliding). The same loops as the threaded path, called in its order."""
    _contact_pairs_loop(kind, pos, vel, angvel, radius, half_size, closest, material, young, stiffness_ratio,
                        tan_phi_table, id1, id2, real, h_normal, h_shear, h_kn, h_ks, h_tan, h_un, h_fn, h_cp, dt,
                        status, force, nxf, arms, loaded, slid, work)
    _gather_sides_loop(start1, order1, start2, order2, status, force, nxf, arms, loaded, h_normal, h_kn, h_ks,
                       sums[0], sums[1], sums[2], sums[3], stiffness[0], stiffness[1], stiffness[2], stiffness[3])
    kept, sliding = _compact(status, slid, work, loaded, arms, h_normal, h_kn, h_ks, out_idx, out_normal, out_kn,
                             out_ks, out_loaded, out_r1, out_r2, slip)
    if kept:
        _publish_sums(body_force, body_torque, sums)
    return kept, sliding


@_jit
def _compact(status, slid, work, loaded, arms, h_normal, h_kn, h_ks, out_idx, out_normal, out_kn, out_ks, out_loaded,
             out_r1, out_r2, slip):
    """The kept contacts' record and the slip works in table order;
    -> (kept, sliding)."""
    kept = 0
    sliding = 0
    for p in range(status.shape[0]):
        if status[p] != KEPT:
            continue
        if slid[p]:
            slip[sliding] = work[p]
            sliding += 1
        out_idx[kept] = p
        out_normal[kept, 0], out_normal[kept, 1], out_normal[kept, 2] = h_normal[p, 0], h_normal[p, 1], h_normal[p, 2]
        out_kn[kept] = h_kn[p]
        out_ks[kept] = h_ks[p]
        out_loaded[kept] = loaded[p]
        out_r1[kept] = arms[p, 2]
        out_r2[kept] = arms[p, 3]
        kept += 1
    return kept, sliding


class BodyGroups:
    """Each body's pairs as body 1 and as body 2, in table order (``start``/``order`` arrays of
    :func:`_gather_sides`), computed again only when the collider replaced the table's pairs."""

    def __init__(self):
        self._key = None
        self.groups = None

    def __call__(self, table, n_bodies: int) -> tuple:
        if self._key is None or self._key[0] is not table.id1 or self._key[1] != n_bodies:
            bounds = np.arange(n_bodies + 1)
            groups = []
            for ids in (table.id1, table.id2):
                order = np.argsort(ids, kind="stable")
                groups += [np.searchsorted(ids[order], bounds).astype(np.int64), order.astype(np.int64)]
            self._key, self.groups = (table.id1, n_bodies), tuple(groups)
        return self.groups


@_jit
def _identity_orientations(ori, ids):
    """True when every body of ``ids`` has the orientation (1, 0, 0, 0) exactly (a NaN is not)."""
    for k in range(ids.shape[0]):
        b = ids[k]
        if not (ori[b, 0] == 1.0 and ori[b, 1] == 0.0 and ori[b, 2] == 0.0 and ori[b, 3] == 0.0):
            return False
    return True


@_jit
def _box_sphere_inside(pos, half_size, radius, id1, id2):
    """True when some sphere centre of the pairs is inside its box (the reference path handles that)."""
    for p in range(id1.shape[0]):
        b = id1[p]
        s = id2[p]
        inside = True
        for k in range(3):
            x = pos[s, k] - pos[b, k]
            if x < -half_size[b, k] or x > half_size[b, k]:
                inside = False
        if inside:
            return True
    return False


@_jit
def _add_sums(out, side1, side2):
    """out += side1; out += side2 (the two bincounts of the reference, in its order)."""
    for b in range(out.shape[0]):
        for k in range(3):
            out[b, k] = out[b, k] + side1[b, k]
    for b in range(out.shape[0]):
        for k in range(3):
            out[b, k] = out[b, k] + side2[b, k]


@_jit
def _publish_sums(force, torque, sums):
    """:func:`_add_sums` of the force (sums 0, 1) and of the torque (sums 2, 3), in one call."""
    _add_sums(force, sums[0], sums[1])
    _add_sums(torque, sums[2], sums[3])


_NO_ROWS = np.empty((0, 3))
_NO_STIFFNESS = np.zeros((4, 0, 3))


def kept_record(n_pairs: int) -> tuple:
    """The loop's record of the contacts it keeps: index, normal, kn, ks, loaded, radius1, radius2."""
    return (np.empty(n_pairs, np.int64), np.empty((n_pairs, 3)), np.empty(n_pairs), np.empty(n_pairs),
            np.empty(n_pairs, bool), np.empty(n_pairs), np.empty(n_pairs))


def publish(scene, table, sums, record, kept: int, stiffness=None) -> None:
    """After a compiled pass: its per-side sums into the bodies' force and torque, and its ``kept``
    contacts (with the per-body stiffness sums, where it made them) for the time stepper."""
    b = scene.bodies
    _publish_sums(b.force, b.torque, sums)
    table.stiffness_input = stiffness_record(scene, table, record, kept, stiffness)


def stiffness_record(scene, table, record, kept: int, stiffness=None) -> StiffnessInput:
    """The time stepper's record of a pass's ``kept`` contacts (:func:`kept_record` rows), with the
    per-body stiffness sums where the pass made them."""
    idx, normal, kn, ks, loaded, r1, r2 = record
    idx = idx[:kept]
    return StiffnessInput(scene.step, table.id1, table.id1.take(idx), table.id2.take(idx), normal[:kept], kn[:kept],
                          ks[:kept], loaded[:kept], r1[:kept], r2[:kept], None, None, stiffness)


class FrictionTable:
    """tan(min(phi1, phi2)) per material pair (yade-formulas §2.1), computed again only when a friction
    angle changed since the last step (a laboratory stage may change them)."""

    def __init__(self):
        self._phi = self._table = None

    def __call__(self, materials) -> np.ndarray:
        phi = np.asarray(materials.friction_angle, float)
        key = phi.tobytes()  # the angles' bits: any change (a sign of zero too) computes the table again
        if self._table is None or key != self._phi:
            self._phi, self._table = key, np.tan(np.minimum(phi[:, None], phi[None, :]))
        return self._table

HISTORY = ("normal", "shear_force", "kn", "ks", "tan_phi", "un", "normal_force", "contact_point")


class ContactPass:
    """What every compiled contact pass shares: its table and geometry kind, when it declines a
    step, the closest box points it is given, the friction table and the gate of a call. A law's
    pass implements :meth:`run`."""

    table = ""
    kind = SPHERE_SPHERE

    def __init__(self):
        self.friction_table = FrictionTable()
        self._record = None  # kept_record(n_pairs), kept while the number of pairs is the same

    def declines(self, scene, table) -> bool:
        """True when this step needs the reference functors (the geometry is not one the loop has)."""
        return False

    def closest_points(self, scene, table) -> np.ndarray:
        """The ``closest`` argument of :func:`_pair_geometry` for this step (no rows: none needed)."""
        return _NO_ROWS

    def __call__(self, scene, table) -> bool:
        """Run the pass; False when it declines this step (then nothing was changed)."""
        n_pairs = len(table)
        if n_pairs == 0:
            return True
        if self.declines(scene, table):
            return False
        sums = np.zeros((4, len(scene.bodies), 3))  # force and torque, body sides 1 and 2 (one allocation)
        if self._record is None or len(self._record[0]) != n_pairs:
            self._record = kept_record(n_pairs)  # read by the time stepper in this step only (StiffnessInput.step)
        self.run(scene, table, self.friction_table(scene.materials), sums, self._record)
        return True

    def run(self, scene, table, tan_phi_table, sums, record) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class _CompiledPass(ContactPass):
    """A table's geometry, physics and law, pair by pair (:func:`_contact_pairs`); then each body
    gathers its sums (:func:`_gather_sides`) in table order, and the kept contacts are compacted in
    table order (:func:`_compact`). With ``threads`` > 1 (:func:`refdem.compiled.threads`) both loops
    run in parallel and give the same bits (tests/refdem/test_compiled_threads.py)."""

    def __init__(self, stiffness_sums: bool = False, threads: int = 1):
        super().__init__()
        #: the pipeline has the global-stiffness time step: compute its per-body stiffness sums in the same
        #: loop and leave it the kept contacts (StiffnessInput); without it no engine reads either
        self.stiffness_sums = bool(stiffness_sums)
        self.threads = int(threads)
        self._groups = BodyGroups()
        self._buffers = None

    def _pair_buffers(self, n_pairs: int) -> tuple:
        """Per-pair outputs of :func:`_contact_pairs` and the slip works, kept while the number of
        pairs is the same."""
        if self._buffers is None or len(self._buffers[0]) != n_pairs:
            self._buffers = (np.empty(n_pairs, np.int64), np.empty((n_pairs, 3)), np.empty((n_pairs, 3)),
                             np.empty((n_pairs, 4)), np.empty(n_pairs, bool), np.empty(n_pairs, bool), np.empty(n_pairs),
                             np.empty(n_pairs))
        return self._buffers

    def run(self, scene, table, tan_phi_table, sums, record) -> None:
        b, m, h = scene.bodies, scene.materials, table.history
        # K_t and K_r, body sides 1 and 2 (no rows, nothing written, without the time stepper)
        stiffness = np.zeros((4, len(b), 3)) if self.stiffness_sums else _NO_STIFFNESS
        status, force, nxf, arms, loaded, slid, work, slip = self._pair_buffers(len(table))
        pair_args = (self.kind, b.pos, b.vel, b.angvel, b.radius, b.half_size, self.closest_points(scene, table),
                     b.material, np.asarray(m.young, float), np.asarray(m.stiffness_ratio, float), tan_phi_table,
                     table.id1, table.id2, table.real, h["normal"], h["shear_force"], h["kn"], h["ks"], h["tan_phi"],
                     h["un"], h["normal_force"], h["contact_point"], float(scene.dt), status, force, nxf, arms, loaded,
                     slid, work)
        if self.threads == 1:  # the same loops in one call (they ran on one thread before it too)
            use_threads(1)
            kept, sliding = _one_thread_table(*pair_args, *self._groups(table, len(b)), sums, stiffness, *record, slip,
                                              b.force, b.torque)
        else:
            pairs, gather = _loops(self.threads)
            pairs(*pair_args)
            gather(*self._groups(table, len(b)), status, force, nxf, arms, loaded, h["normal"], h["kn"], h["ks"],
                   *sums, *stiffness)
            kept, sliding = _compact(status, slid, work, loaded, arms, h["normal"], h["kn"], h["ks"], *record, slip)
            if kept:
                _publish_sums(b.force, b.torque, sums)
        if sliding:
            scene.energy["friction_dissipation"] = (scene.energy.get("friction_dissipation", 0.0)
                                                    + float(slip[:sliding].sum()))
        if kept and self.stiffness_sums:  # the time stepper's record (only the global-stiffness step reads it)
            table.stiffness_input = stiffness_record(scene, table, record, kept, tuple(stiffness))


class SphereContactPass(_CompiledPass):
    """Geometry, physics and Cundall–Strack law of the ``sphere_sphere`` table in one compiled loop.

    A drop-in for ``SphereSphereGeometry`` + ``FrictionalPhysics`` + ``CundallStrack`` on that
    table, for scenes whose contacts carry only the frictional history (no rolling or cohesion
    fields); :func:`refdem.engines.contact_loop` chooses it.
    """

    table = "sphere_sphere"
    kind = SPHERE_SPHERE


@_jit
def _clip(x, lo, hi):
    """np.clip of one float: NumPy's max then min, each keeping a NaN first argument and otherwise
    ``a if a > b else b`` (``a if a < b else b``), so the sign of a zero comes out as NumPy's."""
    if x == x:
        x = x if x > lo else lo
    if x == x:
        x = x if x < hi else hi
    return x


@_jit
def _rotated_closest_points(pos, half_size, box_rot, box_slot, id1, id2, on_box):
    """:func:`refdem.geometry.box_sphere.closest_box_points` for rotated boxes, pair by pair: ``on_box``
    (P,3) receives R clamp(R^T x, -e, e) of each pair (box ``id1``, sphere ``id2``; x the sphere centre
    relative to the box centre; R = ``box_rot[box_slot[box]]``); -> whether some sphere centre is
    inside its box (nothing clamped).

    The two products are NumPy's einsums of the reference term by term, in the order this machine's
    einsum sums them (:func:`rotated_closest_points_exact` checks that order before the loop is
    used): R^T x ("pji,pj->pi") as ((0 + R0i x0) + R1i x1) + R2i x2, R c ("pij,pj->pi") as
    0 + ((Ri0 c0 + Ri2 c2) + Ri1 c1)."""
    some_inside = False
    for p in range(id1.shape[0]):
        b, s = id1[p], id2[p]
        r = box_rot[box_slot[b]]
        x0, x1, x2 = pos[s, 0] - pos[b, 0], pos[s, 1] - pos[b, 1], pos[s, 2] - pos[b, 2]
        l0 = ((0.0 + r[0, 0] * x0) + r[1, 0] * x1) + r[2, 0] * x2
        l1 = ((0.0 + r[0, 1] * x0) + r[1, 1] * x1) + r[2, 1] * x2
        l2 = ((0.0 + r[0, 2] * x0) + r[1, 2] * x1) + r[2, 2] * x2
        c0 = _clip(l0, -half_size[b, 0], half_size[b, 0])
        c1 = _clip(l1, -half_size[b, 1], half_size[b, 1])
        c2 = _clip(l2, -half_size[b, 2], half_size[b, 2])
        for i in range(3):
            on_box[p, i] = 0.0 + ((r[i, 0] * c0 + r[i, 2] * c2) + r[i, 1] * c1)
        some_inside = some_inside or (c0 == l0 and c1 == l1 and c2 == l2)
    return some_inside


@_jit
def _orientations_unchanged(ori, ids, previous):
    """True when the rows ``ids`` of ``ori`` equal ``previous`` (len(ids),4) element by element (NumPy's
    ``==``: a NaN never equals)."""
    for k in range(ids.shape[0]):
        for c in range(4):
            if not ori[ids[k], c] == previous[k, c]:
                return False
    return True


class BoxSlots:
    """Each body's row among the boxes (``slot[box_ids] = 0, 1, ...``), computed once per body set
    (``box_ids`` is fixed when the bodies are made)."""

    def __init__(self):
        self._ids = self.slot = None

    def __call__(self, bodies) -> np.ndarray:
        ids = bodies.box_ids
        if self._ids is not ids:
            self.slot = np.zeros(len(bodies), np.int64)
            self.slot[ids] = np.arange(len(ids))
            self._ids = ids
        return self.slot


def _random_rotated_pairs(rng, n_boxes: int, n_pairs: int):
    """Bodies of ``n_boxes`` turned boxes and ``n_pairs`` spheres near them (centres inside and
    outside, on faces, at exact zeros), each sphere paired with a random box: (bodies, id1, id2)."""
    q = rng.normal(size=(n_boxes, 4))
    q[: n_boxes // 3, 1:3] = 0.0  # turned about one axis only: exact zeros in R
    q /= np.linalg.norm(q, axis=1)[:, None]
    n = n_boxes + n_pairs
    half = np.zeros((n, 3))
    half[:n_boxes] = rng.uniform(0.1, 2.0, (n_boxes, 3))
    box = rng.integers(0, n_boxes, n_pairs)
    rot = quaternion.to_matrix(q)
    local = rng.uniform(-1.5, 1.5, (n_pairs, 3)) * half[box]
    local[rng.random((n_pairs, 3)) < 0.15] = 0.0
    on_face = rng.random((n_pairs, 3)) < 0.1
    local[on_face] = half[box][on_face]
    pos = np.zeros((n, 3))
    pos[:n_boxes] = rng.normal(size=(n_boxes, 3)) * 10.0 ** rng.integers(-3, 2)
    pos[n_boxes:] = pos[box] + np.einsum("pij,pj->pi", rot[box], local)
    ori = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    ori[:n_boxes] = q
    is_sphere = np.arange(n) >= n_boxes
    bodies = Bodies(pos=pos, vel=np.zeros((n, 3)), angvel=np.zeros((n, 3)), ori=ori,
                    radius=np.where(is_sphere, 0.1, 0.0), half_size=half, is_sphere=is_sphere, mass=np.ones(n),
                    inertia=np.ones((n, 3)), material=np.zeros(n, np.int64), blocked=np.zeros((n, 6), bool))
    return bodies, box.astype(np.int64), np.arange(n_boxes, n, dtype=np.int64)


def compiled_closest_points(bodies, id1, id2, box_rotations, slots) -> tuple:
    """(on_box, inside.any()) of :func:`_rotated_closest_points`, as :func:`closest_box_points` gives them."""
    on_box = np.empty((len(id1), 3))
    inside = _rotated_closest_points(bodies.pos, bodies.half_size, box_rotations(bodies), slots(bodies), id1, id2,
                                     on_box)
    return on_box, bool(inside)


_EXACT = []  # the answer of rotated_closest_points_exact, once found


def rotated_closest_points_exact() -> bool:
    """Whether :func:`_rotated_closest_points` gives the bits of the reference's
    :func:`~refdem.geometry.box_sphere.closest_box_points` on this machine (NumPy's einsum may sum in
    another order with other SIMD loops): checked once per process on a few thousand random pairs
    (1 to 500 pairs per call, turned boxes, centres inside, outside, on faces, exact zeros). When
    False the box passes keep the reference's call."""
    if not _EXACT:
        rng = np.random.default_rng(20261217)
        exact = True
        for n_pairs in (1, 2, 3, 4, 5, 7, 8, 9, 16, 31, 64, 500):
            for n_boxes in (1, 2, 6):
                bodies, id1, id2 = _random_rotated_pairs(rng, n_boxes, n_pairs)
                _, _, _, _, reference, inside = closest_box_points(bodies, id1, id2, BoxRotations())
                on_box, some_inside = compiled_closest_points(bodies, id1, id2, BoxRotations(), BoxSlots())
                exact = exact and on_box.tobytes() == reference.tobytes() and some_inside == bool(inside.any())
        _EXACT.append(exact)
    return _EXACT[0]


class BoxPairs:
    """What a box–sphere pass does before its loop: decline a step where some sphere centre is
    inside its box (the reference functors handle that), and with a rotated box give the loop each
    pair's closest box point, R clamp(R^T x): from :func:`_rotated_closest_points`, the reference's
    :func:`~refdem.geometry.box_sphere.closest_box_points` term by term, when
    :func:`rotated_closest_points_exact` holds on this machine, else from the reference's call (its
    two rotations, NumPy's einsum). With every box in the identity orientation (walls) the loop
    clamps in the global frame itself. The boxes' rotation matrices come from
    :class:`~refdem.scene.BoxRotations`, asked again only when a box turned."""

    table = "box_sphere"
    kind = BOX_SPHERE
    _closest = None
    _box_rotations = None
    _rotated = None  # (box orientations, their rotation matrices, BoxSlots, on_box buffer) of the compiled path

    def declines(self, scene, table) -> bool:
        b = scene.bodies
        self._closest = None
        if _identity_orientations(b.ori, b.box_ids):
            return bool(_box_sphere_inside(b.pos, b.half_size, b.radius, table.id1, table.id2))
        if self._box_rotations is None:
            self._box_rotations = BoxRotations()
        if not rotated_closest_points_exact():
            _, _, _, _, on_box, inside = closest_box_points(b, table.id1, table.id2, self._box_rotations)
            self._closest = on_box
            return bool(inside.any())
        kept = self._rotated
        if kept is None or len(kept[0]) != len(b.box_ids) or not _orientations_unchanged(b.ori, b.box_ids, kept[0]):
            rot = self._box_rotations(b)
            kept = self._rotated = (b.ori.take(b.box_ids, axis=0), rot, BoxSlots() if kept is None else kept[2],
                                    None if kept is None else kept[3])
        ori, rot, slots, on_box = kept
        if on_box is None or len(on_box) != len(table):
            on_box = np.empty((len(table), 3))
            self._rotated = (ori, rot, slots, on_box)
        inside = _rotated_closest_points(b.pos, b.half_size, rot, slots(b), table.id1, table.id2, on_box)
        self._closest = on_box
        return bool(inside)

    def closest_points(self, scene, table) -> np.ndarray:
        return _NO_ROWS if self._closest is None else self._closest


class BoxContactPass(BoxPairs, _CompiledPass):
    """The same for the ``box_sphere`` table (:class:`BoxPairs`: the steps it declines, rotated boxes)."""
