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

from refdem.geometry.scgeom import rotate
from refdem.kernels import accumulate as _accumulate
from refdem.kernels import dot3, flat_index3, put_rows, repeat3, scale_rows, take_rows
from refdem.kernels import cross3 as cross


def torque_arms(radius1, radius2, un):
    """YADE's lever arms of a spherical contact: r_i - un/2 (yade-facts §3.1)."""
    return radius1 - 0.5 * un, radius2 - 0.5 * un


def accumulate(out: np.ndarray, ids: np.ndarray, values: np.ndarray) -> None:
    """out[ids] += values with repeated ids summed (bincount per component; (N,3) += (A,3))."""
    _accumulate(out, ids, values)


def _keep_rows(a: np.ndarray, keep: np.ndarray | None) -> np.ndarray:
    return a if keep is None else take_rows(a, keep)


class CundallStrack:
    """The frictional linear law; acts on one contact table at a time.

    Hot-path layout: nothing is copied when no contact ends this step (the usual case); history
    rows are gathered with ``np.take`` and written back through one flat index shared by the
    (A,3) fields (:mod:`refdem.kernels`); the results are bit-identical to the plain indexing.
    """

    def __call__(self, scene, table, geom) -> None:
        hist = table.history
        ending = geom.un < 0.0
        keep = None
        if ending.any():
            table.erase(geom.idx[ending])
            keep = np.flatnonzero(~ending)
        idx = _keep_rows(geom.idx, keep)
        if len(idx) == 0:
            return
        n, un = _keep_rows(geom.normal, keep), _keep_rows(geom.un, keep)
        kn, ks, tan_phi = hist["kn"][idx], hist["ks"][idx], hist["tan_phi"][idx]
        flat3 = flat_index3(idx)

        fn = scale_rows(kn * un, n)  # Eq. 1
        fs = rotate(take_rows(hist["shear_force"], idx), _keep_rows(geom.orthonormal_axis, keep),
                    _keep_rows(geom.twist_axis, keep))
        fs -= scale_rows(ks, _keep_rows(geom.shear_inc, keep))  # Eq. 2
        fs_sq = dot3(fs, fs)
        max_sq = dot3(fn, fn) * tan_phi**2
        sliding = fs_sq > max_sq
        if sliding.any():  # Eq. 3
            slide = np.flatnonzero(sliding)
            trial = take_rows(fs, slide)
            ratio = np.sqrt(max_sq[slide]) / np.sqrt(fs_sq[slide])
            returned = scale_rows(ratio, trial)
            put_rows(fs, slide, returned)
            slip = dot3((trial - returned) / repeat3(ks[slide]), returned)
            scene.energy["friction_dissipation"] = scene.energy.get("friction_dissipation", 0.0) + float(slip.sum())

        put_rows(hist["normal"], idx, n, flat3)
        put_rows(hist["un"], idx, un)
        put_rows(hist["normal_force"], idx, fn, flat3)
        put_rows(hist["shear_force"], idx, fs, flat3)
        put_rows(hist["contact_point"], idx, _keep_rows(geom.contact_point, keep), flat3)

        f = -fn - fs  # on body 1
        id1, id2 = _keep_rows(geom.id1, keep), _keep_rows(geom.id2, keep)
        b = scene.bodies
        _accumulate(b.force, id1, f)
        _accumulate(b.force, id2, -f)
        nxf = cross(n, f)
        arm1, arm2 = torque_arms(_keep_rows(geom.radius1, keep), _keep_rows(geom.radius2, keep), un)
        _accumulate(b.torque, id1, scale_rows(arm1, nxf))
        _accumulate(b.torque, id2, scale_rows(arm2, nxf))
