"""Linear contact with cohesion and contact moments (YADE ``Law2_ScGeom6D_CohFrictPhys_CohesionMoment``
with ``always_use_moment_law = True``; yade-formulas §1.6, §3.2).

The seed paper's moment law (Eq. 4-8) on top of Eq. 1-3, per contact (forces and moments on body 2):

    fn = kn (un - unp)                                                   (Eq. 1, scalar)
    fragile and -fn > a_n            -> the contact ends
    -fn > a_n (non-fragile)          -> fn = -a_n, unp = un + a_n/kn; ends if -unp > 0
    Fs = rotate(Fs_old) - ks dUs                                          (Eq. 2)
    Fs_max = a_s + fn tan(phi)  (a_s only while cohesive with ``disables_friction``), >= 0
    |Fs| > Fs_max -> fragile cohesion breaks (a_n = a_s = 0, Fs_max = max(0, fn tan(phi)));
                     Fs *= Fs_max/|Fs| ; Fn = 0 if fn < 0                 (Eq. 3 with cohesion)
    f = -Fn - Fs applied at the contact point: T_i = +-(c - x_i) x f

    moments (both materials with a rolling block):
    total form (Eq. 4-5):  V = rotation vector of (q1 q1_0*)(q2_0 q2*), split about n:
                           twist = V.n,  bending = V - twist n ;  Mb = kr bending, Mt = ktw twist n
    incremental form:      dw = w2 - w1 ;  Mb = rotate(Mb) - kr (dw - (n.dw) n) dt
                                           Mt = rotate(Mt) - ktw (n.dw) n dt
    caps (Eq. 7-8):        |Mb| <= max_roll |Fn|,  |Mt| <= max_twist |Fn|   (max_* >= 0 only)
    T1 -= Mb + Mt ;  T2 += Mb + Mt

In the total form the cap is applied to a moment recomputed from the rotation every step, so it
is reversible (YADE warns about this; we do not): the capped moment derives from the potential
U(theta) = 1/2 k theta^2 below the cap M_max = k theta_c and M_max theta - M_max^2/(2k) above it,
which is its elastic energy, and nothing is dissipated. In the incremental form the cap is
plastic: ``(|M_trial| - M_max) M_max / k`` per capped step goes to ``rolling_dissipation`` (YADE's
bendingDissip + twistDissip) and the elastic energy is 1/2 |M|^2/k. Shear slip
``((F_trial - F)/ks).F`` goes to ``friction_dissipation``. Per contact the elastic energy of the
moments is the history field ``rolling_energy`` (:func:`rolling_elastic_energy` sums it).
"""
from __future__ import annotations

import numpy as np

from refdem import quaternion
from refdem.geometry.scgeom import rotate
from refdem.laws.cundall_strack import accumulate
from refdem.vec import cross

#: scene.energy key this law adds (cumulative, like friction_dissipation)
ENERGY_KEYS = ("rolling_dissipation",)


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def relative_rotation(q1, q1_0, q2, q2_0, normal):
    """Bending vector (A,3) and twist angle (A,) since the reference orientations (yade-formulas §1.6).

    delta = normalize((q1 q1_0*)(q2_0 q2*)); angle = 2 atan2(|delta_v|, |delta_w|) in [0, pi],
    axis = sign(delta_w) delta_v/|delta_v| (Eigen's AngleAxis); V = angle axis;
    twist = V.n ; bending = V - twist n. A zero vector part gives V = 0.
    """
    delta = quaternion.normalize(quaternion.multiply(
        quaternion.multiply(q1, quaternion.conjugate(q1_0)),
        quaternion.multiply(q2_0, quaternion.conjugate(q2))))
    vec = delta[:, 1:]
    norm = np.sqrt(dot(vec, vec))
    nonzero = norm != 0.0
    angle = np.where(nonzero, 2.0 * np.arctan2(norm, np.abs(delta[:, 0])), 0.0)
    sign = np.where(delta[:, 0] < 0.0, -1.0, 1.0)
    axis = np.where(nonzero[:, None], sign[:, None] * vec / np.where(nonzero, norm, 1.0)[:, None], 0.0)
    rot = angle[:, None] * axis
    twist = dot(rot, normal)
    return rot - twist[:, None] * normal, twist


def capped_potential(angle: np.ndarray, stiffness: np.ndarray, limit: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Potential of the total-form moment min(k |angle|, limit) (A,): 1/2 k angle^2 below the cap,
    limit |angle| - limit^2/(2k) above it (``active`` marks the capped contacts' rows)."""
    angle = np.abs(angle)
    elastic = 0.5 * stiffness * angle**2
    with np.errstate(divide="ignore", invalid="ignore"):
        above = limit * angle - 0.5 * limit**2 / stiffness
    return np.where(active & (stiffness * angle > limit), above, elastic)


def cap(moment: np.ndarray, limit: np.ndarray, stiffness: np.ndarray, active: np.ndarray):
    """Scale moments (A,3) down to ``limit`` (A,) where ``active``; returns the dissipation (A,)
    ``(|M_trial| - limit) limit / k`` of the capped ones (YADE's estimate, only if > 0)."""
    size = np.sqrt(dot(moment, moment))
    over = active & (size > limit)
    dissip = np.zeros(len(moment))
    if over.any():
        ratio = limit[over] / size[over]
        moment[over] *= ratio[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            d = (size[over] - limit[over]) * limit[over] / stiffness[over]
        dissip[over] = np.where(d > 0.0, d, 0.0)
    return dissip


class CohesionMoment:
    """The cohesive-frictional law with contact moments; acts on one contact table at a time.

    ``physics`` is the :class:`refdem.physics_cohesive.CohesiveFrictionalPhysics` of the same loop
    (it tells which contacts got new reference orientations in this step); ``incremental`` picks
    the form of the moment law.
    """

    def __init__(self, scene, physics, incremental: bool):
        self.physics = physics
        self.incremental = bool(incremental)
        for key in ENERGY_KEYS:
            scene.energy.setdefault(key, 0.0)

    def __call__(self, scene, table, geom) -> None:
        hist, b = table.history, scene.bodies
        idx = geom.idx
        n, un = geom.normal, geom.un
        kn = hist["kn"][idx]
        fn = kn * (un - hist["unp"][idx])  # Eq. 1
        adh_n = hist["normal_adhesion"][idx]
        fragile = hist["fragile"][idx] != 0.0
        tension = -fn > adh_n
        ending = fragile & tension
        plastic = tension & ~fragile
        if plastic.any():  # non-fragile: normal plasticity; YADE's unpMax = 0 ends it at once
            rows = idx[plastic]
            fn[plastic] = -adh_n[plastic]
            hist["unp"][rows] = un[plastic] + adh_n[plastic] / kn[plastic]
            ending |= plastic & (-hist["unp"][idx] > 0.0)
        if ending.any():
            table.erase(idx[ending])
        keep = ~ending
        if not keep.all():
            idx, n, un, fn = idx[keep], n[keep], un[keep], fn[keep]
        if len(idx) == 0:
            return
        sel = np.flatnonzero(keep)
        ks, tan_phi = hist["ks"][idx], hist["tan_phi"][idx]
        normal_force = fn[:, None] * n
        fs = rotate(hist["shear_force"][idx], geom.orthonormal_axis[sel], geom.twist_axis[sel])
        fs -= ks[:, None] * geom.shear_inc[sel]  # Eq. 2
        cohesive = hist["cohesive"][idx] != 0.0
        max_fs = hist["shear_adhesion"][idx].copy()
        with_friction = (hist["disables_friction"][idx] == 0.0) | (max_fs == 0.0)
        max_fs[with_friction] += fn[with_friction] * tan_phi[with_friction]
        max_fs = np.maximum(0.0, max_fs)
        size = np.sqrt(dot(fs, fs))
        sliding = size > max_fs
        if sliding.any():  # Eq. 3, with cohesion
            breaking = sliding & fragile[keep] & cohesive
            if breaking.any():
                rows = idx[breaking]
                hist["cohesive"][rows] = 0.0
                hist["normal_adhesion"][rows] = 0.0
                hist["shear_adhesion"][rows] = 0.0
                max_fs[breaking] = np.maximum(0.0, fn[breaking] * tan_phi[breaking])
            trial = fs[sliding].copy()
            fs[sliding] *= (max_fs[sliding] / size[sliding])[:, None]
            slip = dot((trial - fs[sliding]) / ks[sliding, None], fs[sliding])
            scene.energy["friction_dissipation"] = (scene.energy.get("friction_dissipation", 0.0)
                                                    + float(slip[slip > 0.0].sum()))
            normal_force[sliding & (fn < 0.0)] = 0.0

        hist["normal"][idx] = n
        hist["un"][idx] = un
        hist["normal_force"][idx] = normal_force
        hist["shear_force"][idx] = fs
        cp = geom.contact_point[sel]
        hist["contact_point"][idx] = cp

        f = -normal_force - fs  # on body 1, applied at the contact point
        id1, id2 = geom.id1[sel], geom.id2[sel]
        accumulate(b.force, id1, f)
        accumulate(b.force, id2, -f)
        accumulate(b.torque, id1, cross(cp - b.pos[id1], f))
        accumulate(b.torque, id2, -cross(cp - b.pos[id2], f))

        law = hist["moment_law"][idx] != 0.0
        if not law.any():
            return
        rows, sel_m = idx[law], sel[law]
        nm, i1, i2 = n[law], id1[law], id2[law]
        kr, ktw = hist["kr"][rows], hist["ktw"][rows]
        if self.incremental:
            dw = b.angvel[i2] - b.angvel[i1]
            dw_n = dot(nm, dw)[:, None] * nm
            o, t = geom.orthonormal_axis[sel_m], geom.twist_axis[sel_m]
            mb = rotate(hist["moment_bending"][rows], o, t) - kr[:, None] * ((dw - dw_n) * scene.dt)
            mt = rotate(hist["moment_twist"][rows], o, t) - ktw[:, None] * (dw_n * scene.dt)
        else:  # Eq. 4-5
            bending, twist = relative_rotation(b.ori[i1], hist["ori1_0"][rows], b.ori[i2], hist["ori2_0"][rows], nm)
            fresh = np.isin(rows, self.physics.reinitialised)
            bending[fresh], twist[fresh] = 0.0, 0.0  # YADE: initRotations sets them to 0
            mt = (twist * ktw)[:, None] * nm
            mb = bending * kr[:, None]
        fn_size = np.sqrt(dot(normal_force[law], normal_force[law]))
        max_roll, max_twist = hist["max_roll"][rows], hist["max_twist"][rows]
        roll_cap, twist_cap = max_roll * fn_size, max_twist * fn_size
        dissip = cap(mb, roll_cap, kr, max_roll >= 0.0)  # Eq. 7-8
        dissip += cap(mt, twist_cap, ktw, max_twist >= 0.0)
        if self.incremental:
            scene.energy["rolling_dissipation"] += float(dissip.sum())
            with np.errstate(divide="ignore", invalid="ignore"):
                energy = 0.5 * (np.where(kr > 0, dot(mb, mb) / kr, 0.0) + np.where(ktw > 0, dot(mt, mt) / ktw, 0.0))
        else:
            energy = (capped_potential(np.sqrt(dot(bending, bending)), kr, roll_cap, max_roll >= 0.0)
                      + capped_potential(twist, ktw, twist_cap, max_twist >= 0.0))
        hist["rolling_energy"][rows] = energy
        hist["moment_bending"][rows] = mb
        hist["moment_twist"][rows] = mt
        moment = mt + mb
        accumulate(b.torque, i1, -moment)
        accumulate(b.torque, i2, moment)


def rolling_elastic_energy(scene) -> float:
    """Elastic energy of the contact moments over the real contacts of all tables [J] (0 when
    the scene has no moment law)."""
    total = 0.0
    for table in scene.contacts.values():
        if "rolling_energy" in table.history:
            total += float(np.sum(table.history["rolling_energy"][table.real_ids()]))
    return total
