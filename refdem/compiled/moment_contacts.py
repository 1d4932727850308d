"""The cohesion-moment contacts of one step in compiled loops (Numba), one pass per contact table.

The same arithmetic as the NumPy reference, term by term and in its order, for the scenes whose
materials have a rolling or cohesion block (YADE ``Law2_ScGeom6D_CohFrictPhys_CohesionMoment``,
yade-formulas §1.6, §2.2, §3.2):

1. :func:`_cohesive_force_pairs`, per potential pair (at once with threads): the geometry and the plane
   rotation of the linear pass (:func:`refdem.compiled.sphere_contacts._pair_geometry`,
   ``_plane_rotation_and_shear``); the physics of a new contact and the cohesion of YADE's Ip2
   (:class:`refdem.physics_cohesive.CohesiveFrictionalPhysics`: kn, ks, tan(phi), kr, ktw, caps,
   adhesions, fragility, reference orientations); the normal and shear part of
   :class:`refdem.laws.cohesion_moment.CohesionMoment` (fragile end, normal plasticity, adhesion in
   the shear strength, cohesion breaking, radial return) and the force and torque rows.
2. The total form's relative rotation (:func:`~refdem.laws.cohesion_moment.relative_rotation`,
   yade-formulas §1.6): :func:`_rotation_deltas` makes the quaternions
   delta = normalize((q1 q1_0*)(q2_0 q2*)) and |delta_v| with the reference's products and sums in
   its order (``np.linalg.norm`` over 4 components adds them left to right, einsum's three-term dot
   as ``(a0 b0 + a2 b2) + a1 b1``); ``arctan2`` stays NumPy's, called on the same arrays as the
   reference calls it (whether a compiled ``atan2`` rounds as NumPy's is not guaranteed).
3. :func:`_moment_contacts`, per contact of the moment law (at once with threads): the rotation
   vector from those (total form) or the incremental moments, the rolling and twisting caps
   (Eq. 7-8), the elastic energy and the moment rows.

The rows become per-body sums in table order (:mod:`refdem.compiled.body_sums`: gathered per body
with threads, added at once by one thread), as the linear pass makes its sums, so any number of
threads (``REFDEM_THREADS``) gives the same bits.

Sums over contacts that NumPy does with ``np.sum`` (the dissipations) are left to NumPy on the
per-contact arrays the loops write; the torque sums keep the reference's four additions per body
(contact-force torques of sides 1 and 2, then the moments of sides 1 and 2). The time stepper reads
the stiffness sums the force loop makes (with the moment stiffnesses), as after the linear pass.
Bit identity: ``tests/refdem/test_compiled_moment.py``, ``test_compiled_threads.py``.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from demval.contract.contact_physics import cap_lengths
from refdem.compiled import threads, use_threads
from refdem.compiled.body_sums import KEPT, LOADED, MOMENT_LAW, SLIDING, gather_rows, put_row
from refdem.compiled.sphere_contacts import (ENDED, NO_CONTACT, SPHERE_SPHERE, BodyGroups, BoxPairs, ContactPass,
                                             _add_sums, _compact, _inline, _jit, _pair_geometry, _pjit,
                                             _plane_rotation_and_shear, _stiffness_terms, publish)
from refdem.interactions import BASE_FIELDS
from refdem.physics_cohesive import MOMENT_FIELDS, CohesiveMaterials, harmonic_or_zero

#: history fields the force loop reads and writes, in its argument order
HISTORY = ("normal", "shear_force", "kn", "ks", "tan_phi", "un", "normal_force", "contact_point",
           "ori1_0", "ori2_0", "moment_bending", "moment_twist", "kr", "ktw", "max_roll", "max_twist", "moment_law",
           "cohesive", "normal_adhesion", "shear_adhesion", "fragile", "unp", "disables_friction", "rolling_energy")
#: the cohesion the force loop sets: none, on new contacts (``set_on = "new_contacts"``), on every
#: active contact of this step (``set_on = "initial"``, the first step of the run)
NO_COHESION, COHESION_ON_NEW, COHESION_ON_ALL = 0, 1, 2
#: rows of the per-material table :func:`material_rows` builds
ETA_ROLL, ETA_TWIST, ROLLING, COHESIVE, NORMAL_COHESION, SHEAR_COHESION, FRAGILE, DISABLES_FRICTION = range(8)


@_jit
def _min(a, b):
    """np.minimum of two floats (NaN propagates)."""
    if a < b or a != a:
        return a
    return b


def _cohesive_force_pairs(kind, pos, vel, angvel, ori, radius, half_size, closest, material, young, stiffness_ratio,
                          tan_phi_table, alpha_table, per_material, cohesion, id1, id2, real,
                          h_normal, h_shear, h_kn, h_ks, h_tan, h_un, h_fn, h_cp, h_ori1, h_ori2, h_mb, h_mt, h_kr,
                          h_ktw, h_max_roll, h_max_twist, h_law, h_cohesive, h_adh_n, h_adh_s, h_fragile, h_unp,
                          h_disables, h_energy, dt, status, flags, rows, arms, loaded, slid, work, law_axes, law_fresh,
                          scatter, out):
    """Geometry, physics, cohesion and the force part of the cohesion-moment law of every pair, at
    once with threads: pair p writes only its history row, ``real[p]`` and row p of the outputs.

    Updates the history and ``real`` in place (an ending contact gets the zero history of
    ``ContactTable.erase``). Per pair: ``status`` (NO_CONTACT / ENDED / KEPT of
    :mod:`refdem.compiled.sphere_contacts`) and ``flags`` (KEPT and the bits of
    :mod:`refdem.compiled.body_sums`: loaded, in the moment law, sliding); for a kept contact
    ``rows[p]`` = its force on body 1, on body 2, its contact-point torque on body 1, on body 2 and,
    when ``rows`` has 8 slots, the time stepper's stiffnesses of bodies 1 and 2 (K_t, K_t, K_r of
    body 1, of body 2, with the moment stiffnesses, as
    :class:`refdem.timestep.GlobalStiffnessTimeStepper` sums them; written for loaded contacts; with
    ``scatter``, one thread, added to ``out`` at once: :func:`~refdem.compiled.body_sums.put_row`);
    ``arms[p, 2:4]`` = r1, r2 and ``loaded[p]`` (the record of
    :func:`refdem.compiled.sphere_contacts._compact`); ``slid[p]`` when it slid with a positive slip
    work ``work[p]``; for a contact of the moment law its plane-rotation axes (o, t) in
    ``law_axes[p]`` and whether its reference orientations were set in this step in ``law_fresh[p]``.
    """
    stiffness_sums = rows.shape[1] > 4
    for p in numba.prange(id1.shape[0]):
        status[p] = NO_CONTACT
        flags[p] = 0
        slid[p] = False
        i = id1[p]
        j = id2[p]
        is_new = not real[p]
        ok, un, n0, n1, n2, c0, c1, c2, v0, v1, v2, r1, r2, arm1, arm2 = _pair_geometry(
            kind, p, i, j, is_new, pos, vel, angvel, radius, half_size, closest)
        if not ok:
            continue
        o0, o1, o2, t0, t1, t2, u0, u1, u2 = _plane_rotation_and_shear(
            is_new, h_normal, p, n0, n1, n2, v0, v1, v2, angvel[i], angvel[j], dt)
        ma, mb = material[i], material[j]
        fresh = is_new
        if is_new:  # Ip2 (yade-formulas §2.1, §2.2)
            kna = young[ma] * r1
            knb = young[mb] * r2
            h_kn[p] = 2.0 * kna * knb / (kna + knb)
            ksa = kna * stiffness_ratio[ma]
            ksb = knb * stiffness_ratio[mb]
            ks = 2.0 * ksa * ksb / (ksa + ksb)
            h_ks[p] = ks
            h_tan[p] = tan_phi_table[ma, mb]
            h_kr[p] = r1 * r2 * ks * alpha_table[0, ma, mb]
            h_ktw[p] = r1 * r2 * ks * alpha_table[1, ma, mb]
            h_max_roll[p] = _min(per_material[ETA_ROLL, ma] * r1, per_material[ETA_ROLL, mb] * r2)
            h_max_twist[p] = _min(per_material[ETA_TWIST, ma] * r1, per_material[ETA_TWIST, mb] * r2)
            h_law[p] = 1.0 if per_material[ROLLING, ma] != 0.0 and per_material[ROLLING, mb] != 0.0 else 0.0
            h_unp[p] = h_energy[p] = h_adh_n[p] = h_adh_s[p] = h_cohesive[p] = 0.0
            h_fragile[p] = 1.0
            h_disables[p] = 0.0
            for k in range(3):
                h_shear[p, k] = h_mb[p, k] = h_mt[p, k] = 0.0
            for k in range(4):
                h_ori1[p, k] = ori[i, k]
                h_ori2[p, k] = ori[j, k]
            real[p] = True
        if (cohesion == COHESION_ON_ALL or (cohesion == COHESION_ON_NEW and is_new)) and (
                per_material[COHESIVE, ma] != 0.0 and per_material[COHESIVE, mb] != 0.0):
            h_cohesive[p] = 1.0
            r_min = _min(r1, r2)
            r_sq = r_min * r_min
            h_adh_n[p] = _min(per_material[NORMAL_COHESION, ma], per_material[NORMAL_COHESION, mb]) * r_sq
            h_adh_s[p] = _min(per_material[SHEAR_COHESION, ma], per_material[SHEAR_COHESION, mb]) * r_sq
            h_fragile[p] = 1.0 if per_material[FRAGILE, ma] != 0.0 or per_material[FRAGILE, mb] != 0.0 else 0.0
            h_disables[p] = (1.0 if per_material[DISABLES_FRICTION, ma] != 0.0
                             or per_material[DISABLES_FRICTION, mb] != 0.0 else 0.0)
            for k in range(4):
                h_ori1[p, k] = ori[i, k]
                h_ori2[p, k] = ori[j, k]
            fresh = True
        # --- the law's normal part (Eq. 1, fragile end, normal plasticity) ---
        kn = h_kn[p]
        fn = kn * (un - h_unp[p])
        adh_n = h_adh_n[p]
        fragile = h_fragile[p] != 0.0
        tension = -fn > adh_n
        ending = fragile and tension
        if tension and not fragile:
            fn = -adh_n
            h_unp[p] = un + adh_n / kn
            ending = -h_unp[p] > 0.0
        if ending:  # ContactTable.erase: a potential pair again, every history field zero
            real[p] = False
            h_kn[p] = h_ks[p] = h_tan[p] = h_un[p] = h_kr[p] = h_ktw[p] = h_max_roll[p] = h_max_twist[p] = 0.0
            h_law[p] = h_cohesive[p] = h_adh_n[p] = h_adh_s[p] = h_fragile[p] = h_unp[p] = 0.0
            h_disables[p] = h_energy[p] = 0.0
            for k in range(3):
                h_normal[p, k] = h_shear[p, k] = h_fn[p, k] = h_cp[p, k] = h_mb[p, k] = h_mt[p, k] = 0.0
            for k in range(4):
                h_ori1[p, k] = h_ori2[p, k] = 0.0
            status[p] = ENDED
            continue
        # --- shear (Eq. 2-3 with cohesion) ---
        ks, tan_phi = h_ks[p], h_tan[p]
        fn0, fn1, fn2 = fn * n0, fn * n1, fn * n2
        e0, e1, e2 = h_shear[p, 0], h_shear[p, 1], h_shear[p, 2]  # F -= F x o; F -= F x t; F -= ks dUs
        g0 = e0 - (e1 * o2 - e2 * o1)
        g1 = e1 - (e2 * o0 - e0 * o2)
        g2 = e2 - (e0 * o1 - e1 * o0)
        fs0 = (g0 - (g1 * t2 - g2 * t1)) - ks * u0
        fs1 = (g1 - (g2 * t0 - g0 * t2)) - ks * u1
        fs2 = (g2 - (g0 * t1 - g1 * t0)) - ks * u2
        max_fs = h_adh_s[p]
        if h_disables[p] == 0.0 or max_fs == 0.0:
            max_fs += fn * tan_phi
        max_fs = 0.0 if 0.0 >= max_fs else max_fs  # np.maximum(0, x)
        size = math.sqrt((fs0 * fs0 + fs2 * fs2) + fs1 * fs1)
        if size > max_fs:
            if fragile and h_cohesive[p] != 0.0:  # the cohesion breaks for good
                h_cohesive[p] = h_adh_n[p] = h_adh_s[p] = 0.0
                max_fs = fn * tan_phi
                max_fs = 0.0 if 0.0 >= max_fs else max_fs
            ratio = max_fs / size
            q0, q1, q2 = fs0 * ratio, fs1 * ratio, fs2 * ratio
            y0, y1, y2 = (fs0 - q0) / ks, (fs1 - q1) / ks, (fs2 - q2) / ks
            slip_work = (y0 * q0 + y2 * q2) + y1 * q1
            if slip_work > 0.0:
                work[p] = slip_work
                slid[p] = True
            flags[p] |= SLIDING
            fs0, fs1, fs2 = q0, q1, q2
            if fn < 0.0:
                fn0 = fn1 = fn2 = 0.0
        h_normal[p, 0], h_normal[p, 1], h_normal[p, 2] = n0, n1, n2
        h_un[p] = un
        h_fn[p, 0], h_fn[p, 1], h_fn[p, 2] = fn0, fn1, fn2
        h_shear[p, 0], h_shear[p, 1], h_shear[p, 2] = fs0, fs1, fs2
        h_cp[p, 0], h_cp[p, 1], h_cp[p, 2] = c0, c1, c2
        f0, f1, f2 = -fn0 - fs0, -fn1 - fs1, -fn2 - fs2  # on body 1, at the contact point
        put_row(scatter, rows, out, p, 0, i, f0, f1, f2)
        put_row(scatter, rows, out, p, 1, j, -f0, -f1, -f2)
        b0, b1, b2 = c0 - pos[i, 0], c1 - pos[i, 1], c2 - pos[i, 2]
        put_row(scatter, rows, out, p, 2, i, b1 * f2 - b2 * f1, b2 * f0 - b0 * f2, b0 * f1 - b1 * f0)
        a0, a1, a2 = c0 - pos[j, 0], c1 - pos[j, 1], c2 - pos[j, 2]
        put_row(scatter, rows, out, p, 3, j, -(a1 * f2 - a2 * f1), -(a2 * f0 - a0 * f2), -(a0 * f1 - a1 * f0))
        is_loaded = ((fn0 * fn0 + fn2 * fn2) + fn1 * fn1) != 0.0
        if is_loaded and stiffness_sums:  # K_t; K_r + (ktw - kr) n n + kr (yade-formulas §5)
            z0, z1, z2, b0, b1, b2 = _stiffness_terms(n0, n1, n2, kn, ks)
            put_row(scatter, rows, out, p, 4, i, z0, z1, z2)
            put_row(scatter, rows, out, p, 5, j, z0, z1, z2)
            kr, dk = h_kr[p], h_ktw[p] - h_kr[p]
            m0, m1, m2 = n0 * n0 * dk + kr, n1 * n1 * dk + kr, n2 * n2 * dk + kr
            rr1, rr2 = r1 * r1, r2 * r2
            put_row(scatter, rows, out, p, 6, i, rr1 * b0 + m0, rr1 * b1 + m1, rr1 * b2 + m2)
            put_row(scatter, rows, out, p, 7, j, rr2 * b0 + m0, rr2 * b1 + m1, rr2 * b2 + m2)
        arms[p, 2], arms[p, 3] = r1, r2
        loaded[p] = is_loaded
        if is_loaded:
            flags[p] |= LOADED
        if h_law[p] != 0.0:
            law_axes[p, 0], law_axes[p, 1], law_axes[p, 2] = o0, o1, o2
            law_axes[p, 3], law_axes[p, 4], law_axes[p, 5] = t0, t1, t2
            law_fresh[p] = fresh
            flags[p] |= MOMENT_LAW
        flags[p] |= KEPT
        status[p] = KEPT


@_jit
def _law_contacts(status, flags, law_row):
    """After the force loop: (pairs that are contacts, even ending ones; sliding contacts; contacts of the
    moment law), the last written to ``law_row`` in table order."""
    active = sliding = laws = 0
    for p in range(status.shape[0]):
        if status[p] == NO_CONTACT:
            continue
        active += 1
        if flags[p] & SLIDING:
            sliding += 1
        if flags[p] & MOMENT_LAW:
            law_row[laws] = p
            laws += 1
    return active, sliding, laws


#: the force loop, compiled with ``parallel=True`` and run on ``threads`` threads (one too)
_cohesive_force_pairs_loop = _pjit(_cohesive_force_pairs)
#: the per-side sums of the force loop's rows (:func:`refdem.compiled.body_sums.gather_rows`): force
#: and torque of body sides 1 and 2 from the kept contacts (the ``sums`` of ContactPass), then K_t and
#: K_r of sides 1 and 2 from the loaded ones (the time stepper's stiffness sums)
FORCE_SIDES = np.array([0, 1, 0, 1, 0, 1, 0, 1], np.int64)
FORCE_NEEDS = np.array([KEPT] * 4 + [KEPT | LOADED] * 4, np.int64)
#: the moment loop's rows: -M on body 1, +M on body 2, from the contacts of the moment law
MOMENT_SIDES = np.array([0, 1], np.int64)
MOMENT_NEEDS = np.array([MOMENT_LAW, MOMENT_LAW], np.int64)


@_inline
def _cap(m0, m1, m2, limit, stiffness, active):
    """:func:`refdem.laws.cohesion_moment.cap` of one moment: (scaled moment, dissipation >= 0)."""
    size = math.sqrt((m0 * m0 + m2 * m2) + m1 * m1)
    if not (active and size > limit):
        return m0, m1, m2, 0.0
    ratio = limit / size
    d = (size - limit) * limit / stiffness
    return m0 * ratio, m1 * ratio, m2 * ratio, d if d > 0.0 else 0.0


@_inline
def _capped_potential(angle, stiffness, limit, active):
    """:func:`refdem.laws.cohesion_moment.capped_potential` of one contact."""
    angle = abs(angle)
    if active and stiffness * angle > limit:
        return limit * angle - 0.5 * (limit * limit) / stiffness
    return 0.5 * stiffness * (angle * angle)


@_inline
def _product(aw, ax, ay, az, bw, bx, by, bz):
    """Hamilton product a b, as :func:`refdem.quaternion.multiply` writes it."""
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _rotation_deltas(laws, law_row, id1, id2, ori, h_ori1, h_ori2, delta, vector_norm):
    """delta = normalize((q1 q1_0*)(q2_0 q2*)) (L,4) and |delta_v| (L,) of the moment-law contacts, in
    the order of :func:`refdem.laws.cohesion_moment.relative_rotation` (* = conjugate: the vector
    part negated, then the same product); every contact at once with threads."""
    for k in numba.prange(laws):
        p = law_row[k]
        i, j = id1[p], id2[p]
        a = _product(ori[i, 0], ori[i, 1], ori[i, 2], ori[i, 3], h_ori1[p, 0], -h_ori1[p, 1], -h_ori1[p, 2], -h_ori1[p, 3])
        b = _product(h_ori2[p, 0], h_ori2[p, 1], h_ori2[p, 2], h_ori2[p, 3], ori[j, 0], -ori[j, 1], -ori[j, 2], -ori[j, 3])
        d0, d1, d2, d3 = _product(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])
        norm = math.sqrt(((d0 * d0 + d1 * d1) + d2 * d2) + d3 * d3)  # np.linalg.norm's order
        d0, d1, d2, d3 = d0 / norm, d1 / norm, d2 / norm, d3 / norm
        delta[k, 0], delta[k, 1], delta[k, 2], delta[k, 3] = d0, d1, d2, d3
        vector_norm[k] = math.sqrt((d1 * d1 + d3 * d3) + d2 * d2)  # einsum's order


def _moment_contacts(incremental, laws, law_row, law_axes, law_fresh, delta, vector_norm, half_angle, id1, id2,
                     angvel, dt, h_normal, h_fn, h_kr, h_ktw, h_max_roll, h_max_twist, h_mb, h_mt, h_energy, rows,
                     dissip, scatter, out):
    """Moments of the contacts of the moment law (Eq. 4-8): total form from the rotation vector of
    ``delta``, ``vector_norm`` (:func:`_rotation_deltas`) and ``half_angle`` = NumPy's
    arctan2(|delta_v|, |delta_w|): angle 2 half_angle about sign(delta_w) delta_v/|delta_v|, split about
    n into twist and bending; or incremental from the angular velocities and the plane-rotation
    axes (``law_axes``, ``law_fresh``: per pair, from the force loop); caps, elastic energy (history
    ``rolling_energy``), ``dissip`` (L,) per contact (rolling + twisting cap), and per contact p its
    rows (``rows[p]``: -M on body 1, +M on body 2; with ``scatter`` added to ``out`` at once) of the
    per-side moment sums. Every contact at once
    with threads (each writes only its own rows)."""
    for k in numba.prange(laws):
        p = law_row[k]
        i, j = id1[p], id2[p]
        n0, n1, n2 = h_normal[p, 0], h_normal[p, 1], h_normal[p, 2]
        kr, ktw = h_kr[p], h_ktw[p]
        if incremental:  # Mb = rotate(Mb) - kr (dw - (n.dw) n) dt ; Mt = rotate(Mt) - ktw (n.dw) n dt
            o0, o1, o2 = law_axes[p, 0], law_axes[p, 1], law_axes[p, 2]
            t0, t1, t2 = law_axes[p, 3], law_axes[p, 4], law_axes[p, 5]
            w0, w1, w2 = angvel[j, 0] - angvel[i, 0], angvel[j, 1] - angvel[i, 1], angvel[j, 2] - angvel[i, 2]
            s = (n0 * w0 + n2 * w2) + n1 * w1
            x0, x1, x2 = s * n0, s * n1, s * n2
            e0, e1, e2 = h_mb[p, 0], h_mb[p, 1], h_mb[p, 2]
            g0 = e0 - (e1 * o2 - e2 * o1)
            g1 = e1 - (e2 * o0 - e0 * o2)
            g2 = e2 - (e0 * o1 - e1 * o0)
            mb0 = (g0 - (g1 * t2 - g2 * t1)) - kr * ((w0 - x0) * dt)
            mb1 = (g1 - (g2 * t0 - g0 * t2)) - kr * ((w1 - x1) * dt)
            mb2 = (g2 - (g0 * t1 - g1 * t0)) - kr * ((w2 - x2) * dt)
            e0, e1, e2 = h_mt[p, 0], h_mt[p, 1], h_mt[p, 2]
            g0 = e0 - (e1 * o2 - e2 * o1)
            g1 = e1 - (e2 * o0 - e0 * o2)
            g2 = e2 - (e0 * o1 - e1 * o0)
            mt0 = (g0 - (g1 * t2 - g2 * t1)) - ktw * (x0 * dt)
            mt1 = (g1 - (g2 * t0 - g0 * t2)) - ktw * (x1 * dt)
            mt2 = (g2 - (g0 * t1 - g1 * t0)) - ktw * (x2 * dt)
        else:  # Mb = kr bending, Mt = ktw twist n; zero rotation where the references were just set
            if law_fresh[p]:  # YADE: initRotations sets them to 0
                be0 = be1 = be2 = tw = 0.0
            else:  # relative_rotation: V = angle axis ; twist = V.n ; bending = V - twist n
                norm = vector_norm[k]
                r0 = r1 = r2 = 0.0
                if norm != 0.0:
                    angle = 2.0 * half_angle[k]
                    sign = -1.0 if delta[k, 0] < 0.0 else 1.0
                    r0 = angle * (sign * delta[k, 1] / norm)
                    r1 = angle * (sign * delta[k, 2] / norm)
                    r2 = angle * (sign * delta[k, 3] / norm)
                tw = (r0 * n0 + r2 * n2) + r1 * n1
                be0, be1, be2 = r0 - tw * n0, r1 - tw * n1, r2 - tw * n2
            s = tw * ktw
            mt0, mt1, mt2 = s * n0, s * n1, s * n2
            mb0, mb1, mb2 = be0 * kr, be1 * kr, be2 * kr
        f0, f1, f2 = h_fn[p, 0], h_fn[p, 1], h_fn[p, 2]
        fn_size = math.sqrt((f0 * f0 + f2 * f2) + f1 * f1)
        max_roll, max_twist = h_max_roll[p], h_max_twist[p]
        roll_cap, twist_cap = max_roll * fn_size, max_twist * fn_size
        mb0, mb1, mb2, d_roll = _cap(mb0, mb1, mb2, roll_cap, kr, max_roll >= 0.0)  # Eq. 7-8
        mt0, mt1, mt2, d_twist = _cap(mt0, mt1, mt2, twist_cap, ktw, max_twist >= 0.0)
        dissip[k] = d_roll + d_twist
        if incremental:
            eb = ((mb0 * mb0 + mb2 * mb2) + mb1 * mb1) / kr if kr > 0 else 0.0
            et = ((mt0 * mt0 + mt2 * mt2) + mt1 * mt1) / ktw if ktw > 0 else 0.0
            h_energy[p] = 0.5 * (eb + et)
        else:
            angle = math.sqrt((be0 * be0 + be2 * be2) + be1 * be1)
            h_energy[p] = (_capped_potential(angle, kr, roll_cap, max_roll >= 0.0)
                           + _capped_potential(tw, ktw, twist_cap, max_twist >= 0.0))
        h_mb[p, 0], h_mb[p, 1], h_mb[p, 2] = mb0, mb1, mb2
        h_mt[p, 0], h_mt[p, 1], h_mt[p, 2] = mt0, mt1, mt2
        m0, m1, m2 = mt0 + mb0, mt1 + mb1, mt2 + mb2
        put_row(scatter, rows, out, p, 0, i, -m0, -m1, -m2)
        put_row(scatter, rows, out, p, 1, j, m0, m1, m2)


#: the relative rotations and the moment loop, as the force loop
_rotation_deltas_loop = _pjit(_rotation_deltas)
_moment_contacts_loop = _pjit(_moment_contacts)


def material_rows(cm: CohesiveMaterials) -> np.ndarray:
    """(8, M) per-material parameters in the rows ``ETA_ROLL`` ... ``DISABLES_FRICTION`` (flags 0/1);
    a missing cap is -1, as the reference's contact fields have it (cap_lengths)."""
    return np.array([cap_lengths(cm.eta_roll), cap_lengths(cm.eta_twist), cm.rolling, cm.cohesive, cm.normal_cohesion, cm.shear_cohesion,
                     cm.fragile, cm.disables_friction], float)


def alpha_tables(cm: CohesiveMaterials) -> np.ndarray:
    """(2, M, M): the pair values of alpha_kr and alpha_ktw, by the reference's
    :func:`~refdem.physics_cohesive.harmonic_or_zero` (the same elementwise arithmetic)."""
    return np.array([harmonic_or_zero(a[:, None], a[None, :]) for a in (cm.alpha_kr, cm.alpha_ktw)])


_NO_ROTATION = (np.empty((0, 4)), np.empty(0), np.empty(0))


class _MomentPass(ContactPass):
    """A table's geometry, cohesive physics and cohesion-moment law in the two compiled loops.

    ``physics`` is the loop's :class:`~refdem.physics_cohesive.CohesiveFrictionalPhysics` (the
    reference functor of the steps a pass declines): its materials, and the first step of the run
    that ``set_on = "initial"`` refers to, are shared with it.
    """

    def __init__(self, physics, incremental: bool, stiffness_sums: bool = False, threads: int = 1):
        super().__init__()
        self.physics = physics
        self.incremental = bool(incremental)
        #: compute the per-body stiffness sums of the global-stiffness time step in the same loop
        self.stiffness_sums = bool(stiffness_sums)
        self.threads = int(threads)
        self.per_material = material_rows(physics.cm)
        self.alpha = alpha_tables(physics.cm)
        self._groups = BodyGroups()
        self._buffers = None

    def _cohesion_mode(self, scene) -> int:
        """What :meth:`CohesiveFrictionalPhysics.__call__` would set in this step."""
        cm = self.physics.cm
        if not cm.cohesive.any():
            return NO_COHESION
        if cm.set_on == "new_contacts":
            return COHESION_ON_NEW
        first = self.physics.first_step
        return COHESION_ON_ALL if first is None or first == scene.step else NO_COHESION

    def _pair_buffers(self, n_pairs: int) -> tuple:
        """Per-pair outputs of the force and moment loops, kept while the number of pairs is the same."""
        if self._buffers is None or len(self._buffers[0]) != n_pairs:
            slots = 8 if self.stiffness_sums else 4
            self._buffers = (np.empty(n_pairs, np.int64), np.empty(n_pairs, np.int64), np.empty((n_pairs, slots, 3)),
                             np.empty((n_pairs, 4)), np.empty(n_pairs, bool), np.empty(n_pairs, bool),
                             np.empty(n_pairs), np.empty((n_pairs, 6)), np.empty(n_pairs, bool), np.empty(n_pairs),
                             np.empty((n_pairs, 2, 3)), np.empty(n_pairs, np.int64))
        return self._buffers

    def run(self, scene, table, tan_phi_table, sums, record) -> None:
        b, m, h = scene.bodies, scene.materials, table.history
        use_threads(self.threads)
        n_pairs = len(table)
        # one thread: the rows added at once (body_sums.put_row); Numba's count is per Python thread,
        # and use_threads sets it once per process, so it is asked here (else: rows and the gather)
        scatter = self.threads == 1 and numba.get_num_threads() == 1
        (status, flags, rows, arms, loaded, slid, work, law_axes, law_fresh, slip, moment_rows,
         law_row) = self._pair_buffers(n_pairs)
        if self.stiffness_sums:  # force, torque; K_t, K_r; body sides 1 and 2
            out = np.zeros((8, len(b), 3))
            sums, stiffness = out[:4], out[4:]
        else:
            out, stiffness = sums, None
        _cohesive_force_pairs_loop(
            self.kind, b.pos, b.vel, b.angvel, b.ori, b.radius, b.half_size, self.closest_points(scene, table),
            b.material, np.asarray(m.young, float), np.asarray(m.stiffness_ratio, float), tan_phi_table, self.alpha,
            self.per_material, self._cohesion_mode(scene), table.id1, table.id2, table.real,
            *(h[name] for name in HISTORY), float(scene.dt), status, flags, rows, arms, loaded, slid, work, law_axes,
            law_fresh, scatter, out)
        if not scatter:
            gather_rows(*self._groups(table, len(b)), flags, FORCE_SIDES, FORCE_NEEDS, rows, out)
        kept, slips = _compact(status, slid, work, loaded, arms, h["normal"], h["kn"], h["ks"], *record, slip)
        active, sliding, laws = _law_contacts(status, flags, law_row)
        if active and self.physics.first_step is None:
            self.physics.first_step = scene.step  # the reference physics ran in this step
        if sliding:
            scene.energy["friction_dissipation"] = (scene.energy.get("friction_dissipation", 0.0)
                                                    + float(slip[:slips].sum()))
        if kept == 0:
            return
        publish(scene, table, sums, record, kept, tuple(stiffness) if self.stiffness_sums else None)
        if laws == 0:
            return
        rotation = _NO_ROTATION
        if not self.incremental:  # relative rotations: compiled products, NumPy's arctan2
            delta, vector_norm = np.empty((laws, 4)), np.empty(laws)
            _rotation_deltas_loop(laws, law_row, table.id1, table.id2, b.ori, h["ori1_0"], h["ori2_0"], delta,
                                  vector_norm)
            rotation = (delta, vector_norm, np.arctan2(vector_norm, np.abs(delta[:, 0])))
        dissip = np.empty(laws)
        moments = np.zeros((2, len(b), 3))
        _moment_contacts_loop(
            self.incremental, laws, law_row, law_axes, law_fresh, *rotation, table.id1, table.id2, b.angvel,
            float(scene.dt), h["normal"], h["normal_force"], h["kr"], h["ktw"], h["max_roll"], h["max_twist"],
            h["moment_bending"], h["moment_twist"], h["rolling_energy"], moment_rows, dissip, scatter, moments)
        if not scatter:
            gather_rows(*self._groups(table, len(b)), flags, MOMENT_SIDES, MOMENT_NEEDS, moment_rows, moments)
        if self.incremental:
            scene.energy["rolling_dissipation"] += float(dissip.sum())
        _add_sums(b.torque, moments[0], moments[1])


class MomentSpherePass(_MomentPass):
    """Geometry, physics and cohesion-moment law of the ``sphere_sphere`` table."""

    table = "sphere_sphere"
    kind = SPHERE_SPHERE


class MomentBoxPass(BoxPairs, _MomentPass):
    """The same for ``box_sphere`` (:class:`~refdem.compiled.sphere_contacts.BoxPairs`: the steps it
    declines, rotated boxes)."""


#: the history a table of a moment-law scene has (a table with other fields keeps the reference)
FIELDS = {**BASE_FIELDS, **MOMENT_FIELDS}


def moment_passes(scene, physics, incremental: bool, stiffness_sums: bool = False) -> list:
    """The compiled passes of the tables of ``scene`` that carry exactly the moment-law history, on
    :func:`refdem.compiled.threads` threads."""
    count = threads()
    return [cls(physics, incremental, stiffness_sums, count) for cls in (MomentSpherePass, MomentBoxPass)
            if cls.table in scene.contacts and scene.contacts[cls.table].fields == FIELDS]
