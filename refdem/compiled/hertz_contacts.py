"""The Hertz–Mindlin contacts of one step in compiled loops (Numba), one pass per contact table.

The same arithmetic as the NumPy reference, term by term and in its order: the geometry and the
plane rotation are the linear pass's (:func:`refdem.compiled.sphere_contacts._pair_geometry`,
``_plane_rotation_and_shear``), the physics of a new contact is
:func:`refdem.physics_hertz.hertz_mindlin_contact_physics` (H1)-(H5), and the law is
:class:`refdem.laws.hertz_mindlin.HertzMindlin` (M1)-(M8). As in the linear pass, the pairs are
computed at once (:func:`_hertz_pairs`), then each body gathers its force and torque sums in table
order (:func:`refdem.compiled.body_sums.gather_rows`), then the kept contacts are compacted in
table order; on ``REFDEM_THREADS`` threads, with the bits of one. Sums over contacts that NumPy
does with ``np.sum`` (the energies) are left to NumPy on per-contact arrays, and the time stepper
reads the kept contacts' record as it does the reference law's: the results are bit-identical
(``tests/refdem/test_compiled_hertz.py``, ``test_compiled_threads.py``).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from refdem.compiled import use_threads
from refdem.compiled.body_sums import gather_rows, put_row
from refdem.compiled.sphere_contacts import (ENDED, KEPT, NO_CONTACT, SPHERE_SPHERE, BodyGroups, BoxPairs, ContactPass,
                                             _compact, _pair_geometry, _pjit, _plane_rotation_and_shear, publish)


def _hertz_pairs(kind, pos, vel, angvel, radius, half_size, closest, mass, dynamic, material, young, poisson,
                 tan_phi_table, id1, id2, real, h_normal, h_shear, h_kn, h_ks, h_tan, h_un, h_fn, h_cp,
                 h_kno, h_kso, h_fe, dt, beta_n, beta_s, exponents, status, rows, arms, loaded, slid, slip, sticks,
                 visc_n, visc_s, scatter, out):
    """Geometry (``kind``), new-contact physics and Hertz–Mindlin law of every pair of one table, at
    once with threads: pair p writes only its history row, ``real[p]`` and row p of the outputs.

    Per pair: ``status`` (NO_CONTACT / ENDED / KEPT); for a kept contact ``rows[p]`` (4,3) = the force
    on body 1, on body 2, the torque on body 1, on body 2 (the per-side sums of
    :func:`refdem.compiled.body_sums.gather_rows`; with ``scatter``, one thread, added to ``out`` at
    once: :func:`~refdem.compiled.body_sums.put_row`), ``arms[p, 2:4]`` = r1, r2, whether it is loaded,
    whether it slid and its friction dissipation ``slip``, whether it sticks (damped: viscous shear)
    and its viscous work ``visc_n`` (normal) and ``visc_s`` (shear, sticking only).

    ``exponents`` = (1.5, 0.5) is an argument, not a constant: with a constant exponent 0.5 the
    compiler turns ``pow`` into ``sqrt``, which differs from the C library's ``pow`` (YADE's, and
    the reference's :func:`refdem.kernels.libm_pow`) in the last bit for 0.1 % of overlaps."""
    damped = beta_n != 0.0 or beta_s != 0.0
    for p in numba.prange(id1.shape[0]):
        status[p] = NO_CONTACT
        i = id1[p]
        j = id2[p]
        is_new = not real[p]
        ok, un, n0, n1, n2, c0, c1, c2, v0, v1, v2, r1, r2, arm1, arm2 = _pair_geometry(
            kind, p, i, j, is_new, pos, vel, angvel, radius, half_size, closest)
        if not ok:
            continue
        o0, o1, o2, t0, t1, t2, u0, u1, u2 = _plane_rotation_and_shear(
            is_new, h_normal, p, n0, n1, n2, v0, v1, v2, angvel[i], angvel[j], dt)
        if is_new:  # (H1)-(H5)
            ma, mb = material[i], material[j]
            ea, eb, va, vb = young[ma], young[mb], poisson[ma], poisson[mb]
            ga = ea / (2.0 * (1.0 + va))
            gb = eb / (2.0 * (1.0 + vb))
            g_eff = 1.0 / ((2.0 - va) / ga + (2.0 - vb) / gb)
            e_eff = ea * eb / ((1.0 - va * va) * eb + (1.0 - vb * vb) * ea)
            r_eff = r1 * r2 / (r1 + r2)
            h_kno[p] = 4.0 / 3.0 * e_eff * math.sqrt(r_eff)
            h_kso[p] = 8.0 * math.sqrt(r_eff) * g_eff
            h_tan[p] = tan_phi_table[ma, mb]
            for k in range(3):
                h_shear[p, k] = h_fe[p, k] = 0.0
            real[p] = True
        if un < 0.0:  # the contact ends: a potential pair again, with a fresh history
            real[p] = False
            h_kn[p] = h_ks[p] = h_tan[p] = h_un[p] = h_kno[p] = h_kso[p] = 0.0
            for k in range(3):
                h_normal[p, k] = h_shear[p, k] = h_fn[p, k] = h_cp[p, k] = h_fe[p, k] = 0.0
            status[p] = ENDED
            continue
        kno, kso, tan_phi = h_kno[p], h_kso[p], h_tan[p]
        s = kno * math.pow(un, exponents[0])  # (M1)
        fn0, fn1, fn2 = s * n0, s * n1, s * n2
        root = math.pow(un, exponents[1])  # (M2)
        kn = 1.5 * kno * root
        ks = kso * root
        w0, w1, w2 = u0 / dt, u1 / dt, u2 / dt  # shear velocity dUs/dt
        e0, e1, e2 = h_fe[p, 0], h_fe[p, 1], h_fe[p, 2]  # (M5): rotate, then - ks (dUs/dt) dt
        g0 = e0 - (e1 * o2 - e2 * o1)
        g1 = e1 - (e2 * o0 - e0 * o2)
        g2 = e2 - (e0 * o1 - e1 * o0)
        fe0 = (g0 - (g1 * t2 - g2 * t1)) - ks * (w0 * dt)
        fe1 = (g1 - (g2 * t0 - g0 * t2)) - ks * (w1 * dt)
        fe2 = (g2 - (g0 * t1 - g1 * t0)) - ks * (w2 * dt)
        cs = 0.0
        if damped:  # (M3), (M4), (M6)
            a0, a1, a2 = c0 - pos[j, 0], c1 - pos[j, 1], c2 - pos[j, 2]
            b0, b1, b2 = c0 - pos[i, 0], c1 - pos[i, 1], c2 - pos[i, 2]
            wa = angvel[j]
            wb = angvel[i]
            q0 = (vel[j, 0] + (wa[1] * a2 - wa[2] * a1)) - (vel[i, 0] + (wb[1] * b2 - wb[2] * b1))
            q1 = (vel[j, 1] + (wa[2] * a0 - wa[0] * a2)) - (vel[i, 1] + (wb[2] * b0 - wb[0] * b2))
            q2 = (vel[j, 2] + (wa[0] * a1 - wa[1] * a0)) - (vel[i, 2] + (wb[0] * b1 - wb[1] * b0))
            d = (n0 * q0 + n2 * q2) + n1 * q1
            vn0, vn1, vn2 = d * n0, d * n1, d * n2
            if not dynamic[i] and dynamic[j]:
                m = mass[j]
            elif not dynamic[j] and dynamic[i]:
                m = mass[i]
            else:
                m = mass[i] * mass[j] / (mass[i] + mass[j])
            cn = 2.0 * math.sqrt(m * kn) * beta_n
            cs = 2.0 * math.sqrt(m * ks) * beta_s
            x0, x1, x2 = cn * vn0, cn * vn1, cn * vn2
            y0, y1, y2 = fn0 - x0, fn1 - x1, fn2 - x2
            if (y0 * n0 + y2 * n2) + y1 * n1 < 0.0:  # no attraction
                x0, x1, x2 = x0 + y0, x1 + y1, x2 + y2
                y0 = y1 = y2 = 0.0
            fn0, fn1, fn2 = y0, y1, y2
            visc_n[p] = (x0 * (vn0 * dt) + x2 * (vn2 * dt)) + x1 * (vn1 * dt)
        fn_size = math.sqrt((fn0 * fn0 + fn2 * fn2) + fn1 * fn1)
        max_fs = fn_size * tan_phi
        fe_sq = (fe0 * fe0 + fe2 * fe2) + fe1 * fe1
        slid[p] = sticks[p] = False
        if fe_sq > max_fs * max_fs:  # (M7)
            ratio = max_fs / math.sqrt(fe_sq)
            fe0, fe1, fe2 = ratio * fe0, ratio * fe1, ratio * fe2
            z0, z1, z2 = -(w0 * dt), -(w1 * dt), -(w2 * dt)
            slip[p] = (z0 * fe0 + z2 * fe2) + z1 * fe1
            slid[p] = True
            fs0, fs1, fs2 = fe0, fe1, fe2
        elif damped:
            x0, x1, x2 = cs * w0, cs * w1, cs * w2
            fs0, fs1, fs2 = fe0 - x0, fe1 - x1, fe2 - x2
            visc_s[p] = (x0 * (w0 * dt) + x2 * (w2 * dt)) + x1 * (w1 * dt)
            sticks[p] = True
        else:
            fs0, fs1, fs2 = fe0, fe1, fe2
        h_normal[p, 0], h_normal[p, 1], h_normal[p, 2] = n0, n1, n2
        h_un[p] = un
        h_kn[p], h_ks[p] = kn, ks
        h_fn[p, 0], h_fn[p, 1], h_fn[p, 2] = fn0, fn1, fn2
        h_fe[p, 0], h_fe[p, 1], h_fe[p, 2] = fe0, fe1, fe2
        h_shear[p, 0], h_shear[p, 1], h_shear[p, 2] = fs0, fs1, fs2
        h_cp[p, 0], h_cp[p, 1], h_cp[p, 2] = c0, c1, c2
        f0, f1, f2 = -fn0 - fs0, -fn1 - fs1, -fn2 - fs2  # (M8), on body 1 at the contact point
        put_row(scatter, rows, out, p, 0, i, f0, f1, f2)
        put_row(scatter, rows, out, p, 1, j, -f0, -f1, -f2)
        b0, b1, b2 = c0 - pos[i, 0], c1 - pos[i, 1], c2 - pos[i, 2]
        put_row(scatter, rows, out, p, 2, i, b1 * f2 - b2 * f1, b2 * f0 - b0 * f2, b0 * f1 - b1 * f0)
        a0, a1, a2 = c0 - pos[j, 0], c1 - pos[j, 1], c2 - pos[j, 2]
        put_row(scatter, rows, out, p, 3, j, -(a1 * f2 - a2 * f1), -(a2 * f0 - a0 * f2), -(a0 * f1 - a1 * f0))
        arms[p, 2], arms[p, 3] = r1, r2
        loaded[p] = fn_size != 0.0
        status[p] = KEPT


#: the Hertz pair loop, compiled with ``parallel=True`` and run on ``threads`` threads (one too)
_hertz_pairs_loop = _pjit(_hertz_pairs)
#: the per-side sums the pair rows go to: force and torque of body sides 1 and 2 (``sums`` of
#: :class:`~refdem.compiled.sphere_contacts.ContactPass`), each from the kept pairs
ROW_SIDES = np.array([0, 1, 0, 1], np.int64)
ROW_NEEDS = np.full(4, KEPT, np.int64)


#: the powers of un in (M1) and (M2), passed at run time (see :func:`_hertz_pairs`)
EXPONENTS = np.array([1.5, 0.5])

#: history fields the loop reads and writes, in its argument order
HISTORY = ("normal", "shear_force", "kn", "ks", "tan_phi", "un", "normal_force", "contact_point", "kno", "kso",
           "shear_elastic")


class _HertzPass(ContactPass):
    """A table's geometry, Hertz–Mindlin physics and law, pair by pair (:func:`_hertz_pairs`); then
    each body gathers its sums in table order (:func:`refdem.compiled.body_sums.gather_rows`; one
    thread adds them in the pair loop, in the same order) and the kept contacts are compacted in
    table order (:func:`refdem.compiled.sphere_contacts._compact`). The loops run on ``threads``
    threads (:func:`refdem.compiled.threads`) and give the same bits for any number
    (tests/refdem/test_compiled_threads.py)."""

    def __init__(self, beta_n: float, beta_s: float, threads: int = 1):
        super().__init__()
        self.beta_n, self.beta_s = float(beta_n), float(beta_s)
        self.threads = int(threads)
        self._groups = BodyGroups()
        self._buffers = None

    def _pair_buffers(self, n_pairs: int) -> tuple:
        """Per-pair outputs of :func:`_hertz_pairs`, kept while the number of pairs is the same."""
        if self._buffers is None or len(self._buffers[0]) != n_pairs:
            flags = np.empty(n_pairs, bool)
            self._buffers = (np.empty(n_pairs, np.int64), np.empty((n_pairs, 4, 3)), np.empty((n_pairs, 4)),
                             flags, flags.copy(), np.empty(n_pairs), flags.copy(), np.empty(n_pairs),
                             np.empty(n_pairs), np.empty(n_pairs))
        return self._buffers

    def run(self, scene, table, tan_phi_table, sums, record) -> None:
        b, m, h = scene.bodies, scene.materials, table.history
        use_threads(self.threads)
        n_pairs = len(table)
        # one thread: the rows added at once (body_sums.put_row); Numba's count is per Python thread,
        # and use_threads sets it once per process, so it is asked here (else: rows and the gather)
        scatter = self.threads == 1 and numba.get_num_threads() == 1
        status, rows, arms, loaded, slid, work, sticks, visc_n, visc_s, slip = self._pair_buffers(n_pairs)
        _hertz_pairs_loop(
            self.kind, b.pos, b.vel, b.angvel, b.radius, b.half_size, self.closest_points(scene, table), b.mass,
            b.dynamic, b.material, np.asarray(m.young, float), np.asarray(m.poisson, float), tan_phi_table,
            table.id1, table.id2, table.real, *(h[name] for name in HISTORY), float(scene.dt),
            self.beta_n, self.beta_s, EXPONENTS, status, rows, arms, loaded, slid, work, sticks, visc_n, visc_s,
            scatter, sums)
        if not scatter:
            gather_rows(*self._groups(table, len(b)), status, ROW_SIDES, ROW_NEEDS, rows, sums)
        kept, sliding = _compact(status, slid, work, loaded, arms, h["normal"], h["kn"], h["ks"], *record, slip)
        if kept == 0:
            return
        if sliding:
            scene.energy["friction_dissipation"] += float(slip[:sliding].sum())
        if self.beta_n != 0.0 or self.beta_s != 0.0:  # the reference's two np.sum, in its order
            work = float(np.sum(visc_n.take(record[0][:kept])))
            work += float(np.sum(visc_s[(status == KEPT) & sticks]))
            scene.energy["viscous_dissipation"] += work
        publish(scene, table, sums, record, kept)


class HertzSpherePass(_HertzPass):
    """Geometry, physics and Hertz–Mindlin law of the ``sphere_sphere`` table in one compiled loop."""

    table = "sphere_sphere"
    kind = SPHERE_SPHERE


class HertzBoxPass(BoxPairs, _HertzPass):
    """The same for ``box_sphere`` (:class:`~refdem.compiled.sphere_contacts.BoxPairs`: the steps it
    declines, rotated boxes)."""
