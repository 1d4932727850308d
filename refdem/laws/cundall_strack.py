"""Linear elastic contact with Mohr–Coulomb sliding (YADE ``Law2_ScGeom_FrictPhys_CundallStrack``).

Seed paper Eq. (1)-(3), in YADE's form (yade-facts §3.1), per contact:

    un < 0                         -> the contact ends (history erased)
    Fn = kn un n                                                     (Eq. 1)
    Fs = rotate(Fs_old) - ks dUs                                      (Eq. 2, incremental)
    |Fs| > |Fn| tan(phi)  ->  Fs *= |Fn| tan(phi) / |Fs|              (Eq. 3, radial return)
    f = -Fn - Fs  on body 1,  -f on body 2
    torques (r_i - un/2) n x f on both bodies (YADE's spherical arms; r = refR1/refR2)

Fn and Fs are the forces *on body 2*. Frictional dissipation of a sliding step is YADE's
``((F_trial - F)/ks) . F``.
"""
from __future__ import annotations

import numpy as np

from refdem.vec import cross

from refdem.geometry.scgeom import rotate


def torque_arms(radius1, radius2, un):
    """YADE's lever arms of a spherical contact: r_i - un/2 (yade-facts §3.1)."""
    return radius1 - 0.5 * un, radius2 - 0.5 * un


def accumulate(out: np.ndarray, ids: np.ndarray, values: np.ndarray) -> None:
    """out[ids] += values with repeated ids summed (bincount per component; (N,3) += (A,3))."""
    n = len(out)
    for k in range(out.shape[1]):
        out[:, k] += np.bincount(ids, weights=values[:, k], minlength=n)


class CundallStrack:
    """The frictional linear law; acts on one contact table at a time."""

    def __call__(self, scene, table, geom) -> None:
        hist = table.history
        ending = geom.un < 0.0
        if ending.any():
            table.erase(geom.idx[ending])
        keep = ~ending
        idx = geom.idx[keep]
        if len(idx) == 0:
            return
        n, un = geom.normal[keep], geom.un[keep]
        kn, ks, tan_phi = hist["kn"][idx], hist["ks"][idx], hist["tan_phi"][idx]

        fn = (kn * un)[:, None] * n  # Eq. 1
        fs = rotate(hist["shear_force"][idx], geom.orthonormal_axis[keep], geom.twist_axis[keep])
        fs -= ks[:, None] * geom.shear_inc[keep]  # Eq. 2
        fs_sq = np.einsum("ij,ij->i", fs, fs)
        max_sq = np.einsum("ij,ij->i", fn, fn) * tan_phi**2
        sliding = fs_sq > max_sq
        if sliding.any():  # Eq. 3
            trial = fs[sliding].copy()
            fs[sliding] *= (np.sqrt(max_sq[sliding]) / np.sqrt(fs_sq[sliding]))[:, None]
            slip = np.einsum("ij,ij->i", (trial - fs[sliding]) / ks[sliding, None], fs[sliding])
            scene.energy["friction_dissipation"] = scene.energy.get("friction_dissipation", 0.0) + float(slip.sum())

        hist["normal"][idx] = n
        hist["un"][idx] = un
        hist["normal_force"][idx] = fn
        hist["shear_force"][idx] = fs
        hist["contact_point"][idx] = geom.contact_point[keep]

        f = -fn - fs  # on body 1
        id1, id2 = geom.id1[keep], geom.id2[keep]
        b = scene.bodies
        accumulate(b.force, id1, f)
        accumulate(b.force, id2, -f)
        nxf = cross(n, f)
        arm1, arm2 = torque_arms(geom.radius1[keep], geom.radius2[keep], un)
        accumulate(b.torque, id1, arm1[:, None] * nxf)
        accumulate(b.torque, id2, arm2[:, None] * nxf)
