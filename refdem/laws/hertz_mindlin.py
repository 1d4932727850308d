"""Hertz–Mindlin contact with Mohr–Coulomb sliding and optional viscous damping (YADE
``Law2_ScGeom_MindlinPhys_Mindlin``, pkg/dem/HertzMindlin.cpp; the physics of new contacts is
:mod:`refdem.physics_hertz`). Per contact, in YADE's order:

    un < 0                                -> the contact ends (history erased)
    Fn = kno un^(3/2) n                                                   (M1) Hertz
    kn = 3/2 kno un^(1/2),  ks = kso un^(1/2)                             (M2) tangent stiffnesses
    m  = m1 m2 / (m1 + m2), or the dynamic body's mass against a fixed one   (M3) reduced mass
    cn = 2 beta_n sqrt(m kn),  cs = 2 beta_s sqrt(m ks)                   (M4) viscous coefficients
    Fe = rotate(Fe_old) - ks (dUs/dt) dt                                  (M5) elastic shear, incremental
    vn = (n.v) n,  v = relative velocity of the material points at the contact point (no ratcheting
         correction, ``ScGeom::getIncidentVel(..., false)``)
    Fn -= cn vn, but if that makes Fn.n < 0: Fn = 0 (no attraction; viscous = the elastic part) (M6)
    |Fe| > |Fn| tan(phi) -> Fe *= |Fn| tan(phi)/|Fe|, Fs = Fe (sliding: no shear viscosity)   (M7)
    else Fs = Fe - cs dUs/dt
    f = -Fn - Fs on body 1 at the contact point: torques (c - x1) x f and -(c - x2) x f   (M8)

Since kn grows as un^(1/2), cn = 2 beta_n sqrt(m 3/2 kno) un^(1/4): the damping force of Tsuji et
al. (1992), which makes the restitution coefficient independent of the impact velocity.

Energies (cumulative, in ``scene.energy``): ``friction_dissipation`` += -dUs . Fe of a sliding
step (YADE's ``(us_total - prevUs_total) . shearElastic``); ``viscous_dissipation`` += the work
of the viscous forces (cn vn) . vn dt + (cs vs) . vs dt (vs only on non-sliding steps). The stored
energies are read from the history by the recorder (:func:`elastic_energies`): normal
2/5 kno un^(5/2) (the integral of (M1)) and shear 1/2 |Fe|^2 / ks.
"""
from __future__ import annotations

import numpy as np

from refdem.geometry.scgeom import incident_velocity_at_point, rotate
from refdem.kernels import accumulate, dot3, libm_pow, scale_rows, take_rows
from refdem.kernels import cross3 as cross
from refdem.timestep import StiffnessInput

#: scene.energy keys this law adds (cumulative, like friction_dissipation)
ENERGY_KEYS = ("friction_dissipation", "viscous_dissipation")


def reduced_mass(mass1, mass2, dynamic1, dynamic2):
    """(M3): m1 m2/(m1 + m2), or the dynamic body's own mass when the other one is fixed."""
    both = mass1 * mass2 / (mass1 + mass2)
    return np.where(~dynamic1 & dynamic2, mass2, np.where(~dynamic2 & dynamic1, mass1, both))


def viscous_coefficients(mass, kn, ks, beta_n: float, beta_s: float):
    """(M4): cn = 2 beta_n sqrt(m kn), cs = 2 beta_s sqrt(m ks) — fractions of the critical damping
    of the tangent springs; with kn = 3/2 kno un^(1/2) they grow as un^(1/4)."""
    return 2.0 * np.sqrt(mass * kn) * beta_n, 2.0 * np.sqrt(mass * ks) * beta_s


def elastic_energies(table, idx):
    """(normal, shear) elastic energy [J] of the real contacts ``idx`` of a Hertz–Mindlin table:
    sum 2/5 kno un^(5/2) and sum 1/2 |Fe|^2 / ks (ks = 0 stores nothing)."""
    h = table.history
    normal = float(np.sum(0.4 * h["kno"][idx] * np.power(h["un"][idx], 2.5)))
    fe, ks = h["shear_elastic"][idx], h["ks"][idx]
    loaded = ks > 0.0
    shear = 0.5 * float(np.sum(dot3(fe, fe)[loaded] / ks[loaded]))
    return normal, shear


class HertzMindlin:
    """The Hertz–Mindlin law; acts on one contact table at a time.

    ``beta_n``, ``beta_s`` : the case's damping ratios (:class:`refdem.physics_hertz.HertzMindlinSettings`).
    """

    def __init__(self, scene, beta_n: float = 0.0, beta_s: float = 0.0):
        self.beta_n, self.beta_s = float(beta_n), float(beta_s)
        self.damped = self.beta_n != 0.0 or self.beta_s != 0.0
        for key in ENERGY_KEYS:
            scene.energy.setdefault(key, 0.0)

    def __call__(self, scene, table, geom) -> None:
        hist, b = table.history, scene.bodies
        ending = geom.un < 0.0
        if ending.any():
            table.erase(geom.idx[ending])
        keep = np.flatnonzero(~ending)
        if len(keep) == 0:
            return
        row = lambda a: take_rows(a, keep)  # noqa: E731
        idx, id1, id2 = geom.idx[keep], geom.id1[keep], geom.id2[keep]
        n, un, cp = row(geom.normal), geom.un[keep], row(geom.contact_point)
        kno, kso, tan_phi = hist["kno"][idx], hist["kso"][idx], hist["tan_phi"][idx]
        dt = scene.dt

        fn = scale_rows(kno * libm_pow(un, 1.5), n)  # (M1)
        root = libm_pow(un, 0.5)  # the C library's pow, as YADE (not sqrt, not NumPy's power)
        kn = 1.5 * kno * root  # (M2)
        ks = kso * root
        shear_inc = row(geom.shear_inc)
        vs = shear_inc / dt
        fe = rotate(take_rows(hist["shear_elastic"], idx), row(geom.orthonormal_axis), row(geom.twist_axis))
        fe = fe - scale_rows(ks, vs * dt)  # (M5)
        viscous_work = 0.0
        if self.damped:
            x1, x2 = take_rows(b.pos, id1), take_rows(b.pos, id2)
            v = incident_velocity_at_point(take_rows(b.vel, id1), take_rows(b.vel, id2),
                                           take_rows(b.angvel, id1), take_rows(b.angvel, id2), x1, x2, cp)
            vn = scale_rows(dot3(n, v), n)
            mass = reduced_mass(b.mass[id1], b.mass[id2], b.dynamic[id1], b.dynamic[id2])  # (M3)
            cn, cs = viscous_coefficients(mass, kn, ks, self.beta_n, self.beta_s)  # (M4)
            f_visc = scale_rows(cn, vn)
            trial = fn - f_visc
            attractive = dot3(trial, n) < 0.0  # (M6)
            if attractive.any():
                f_visc[attractive] = f_visc[attractive] + trial[attractive]
                trial[attractive] = 0.0
            fn = trial
            viscous_work += float(np.sum(dot3(f_visc, vn * dt)))
        fn_size = np.sqrt(dot3(fn, fn))
        max_fs = fn_size * tan_phi
        fe_sq = dot3(fe, fe)
        sliding = fe_sq > max_fs * max_fs  # (M7)
        if sliding.any():
            ratio = max_fs[sliding] / np.sqrt(fe_sq[sliding])
            fe[sliding] = scale_rows(ratio, fe[sliding])
            slip = dot3(-(vs[sliding] * dt), fe[sliding])
            scene.energy["friction_dissipation"] += float(slip.sum())
        fs = fe.copy()
        if self.damped:
            stick = ~sliding
            fs_visc = scale_rows(cs[stick], vs[stick])
            fs[stick] = fe[stick] - fs_visc
            viscous_work += float(np.sum(dot3(fs_visc, vs[stick] * dt)))
            scene.energy["viscous_dissipation"] += viscous_work

        hist["normal"][idx] = n
        hist["un"][idx] = un
        hist["kn"][idx], hist["ks"][idx] = kn, ks
        hist["normal_force"][idx] = fn
        hist["shear_elastic"][idx] = fe
        hist["shear_force"][idx] = fs
        hist["contact_point"][idx] = cp

        f = -fn - fs  # on body 1 (M8)
        x1, x2 = take_rows(b.pos, id1), take_rows(b.pos, id2)
        accumulate(b.force, id1, f)
        accumulate(b.force, id2, -f)
        accumulate(b.torque, id1, cross(cp - x1, f))
        accumulate(b.torque, id2, -cross(cp - x2, f))
        r1, r2 = geom.radius1[keep], geom.radius2[keep]
        table.stiffness_input = StiffnessInput(
            step=scene.step, pairs=table.id1, id1=id1, id2=id2, normal=n, kn=kn, ks=ks,
            loaded=fn_size != 0.0, radius1=r1, radius2=r2)


__all__ = ["HertzMindlin", "reduced_mass", "viscous_coefficients", "elastic_energies", "ENERGY_KEYS"]
