"""Linear elastic contact with Mohr–Coulomb sliding (YADE ``Law2_ScGeom_FrictPhys_CundallStrack``).

Seed paper Eq. (1)-(3), in YADE's form (yade-formulas §3.1), per contact:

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
from refdem.timestep import StiffnessInput


def torque_arms(radius1, radius2, un):
    """YADE's lever arms of a spherical contact: r_i - un/2 (yade-formulas §3.1)."""
    return radius1 - 0.5 * un, radius2 - 0.5 * un


def accumulate(out: np.ndarray, ids: np.ndarray, values: np.ndarray) -> None:
    """out[ids] += values with repeated ids summed (bincount per component; (N,3) += (A,3))."""
    _accumulate(out, ids, values)


def _keep_rows(a: np.ndarray, keep: np.ndarray | None) -> np.ndarray:
    return a if keep is None else take_rows(a, keep)


class _Layout:
    """Flat element indices of one table's active contacts, kept while that set is unchanged.

    idx : (A,) table rows;  rows3 : (3A,) ``3 idx + k`` (history scatters);
    body1_3, body2_3 : (3A,) ``3 id + k`` of bodies 1 and 2 (force, torque and stiffness sums).
    ``pairs`` is the table's ``id1`` array the rows refer to (a re-search replaces it).
    """

    def __init__(self, pairs, idx, id1, id2):
        self.pairs, self.idx = pairs, idx
        self.rows3 = flat_index3(idx)
        self.body1_3, self.body2_3 = flat_index3(id1), flat_index3(id2)

    def matches(self, pairs, idx) -> bool:
        return pairs is self.pairs and np.array_equal(idx, self.idx)


class CundallStrack:
    """The frictional linear law; acts on one contact table at a time.

    Hot-path layout: nothing is copied when no contact ends this step (the usual case); history
    rows are gathered with ``np.take`` and written back through one flat index shared by the
    (A,3) fields; force and torque sums are one ``bincount`` per body side over flat element
    indices (:mod:`refdem.kernels`), and those indices are kept while the active set does not
    change. The per-contact arrays the time stepper needs are left on the table
    (:class:`refdem.timestep.StiffnessInput`), so it gathers nothing again. Results are
    bit-identical to the plain indexing.
    """

    def __init__(self):
        self._layouts: dict[str, _Layout] = {}

    def _layout(self, table, idx, id1, id2) -> _Layout:
        layout = self._layouts.get(table.name)
        if layout is None or not layout.matches(table.id1, idx):
            layout = self._layouts[table.name] = _Layout(table.id1, idx, id1, id2)
        return layout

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
        id1, id2 = _keep_rows(geom.id1, keep), _keep_rows(geom.id2, keep)
        layout = self._layout(table, idx, id1, id2)
        n, un = _keep_rows(geom.normal, keep), _keep_rows(geom.un, keep)
        kn, ks, tan_phi = hist["kn"].take(idx), hist["ks"].take(idx), hist["tan_phi"].take(idx)
        flat3 = layout.rows3

        fn = scale_rows(kn * un, n)  # Eq. 1
        fs = rotate(take_rows(hist["shear_force"], idx), _keep_rows(geom.orthonormal_axis, keep),
                    _keep_rows(geom.twist_axis, keep))
        fs -= scale_rows(ks, _keep_rows(geom.shear_inc, keep))  # Eq. 2
        fs_sq = dot3(fs, fs)
        fn_sq = dot3(fn, fn)
        max_sq = fn_sq * tan_phi**2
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
        b = scene.bodies
        _accumulate(b.force, id1, f, layout.body1_3)
        _accumulate(b.force, id2, -f, layout.body2_3)
        nxf = cross(n, f)
        r1, r2 = _keep_rows(geom.radius1, keep), _keep_rows(geom.radius2, keep)
        arm1, arm2 = torque_arms(r1, r2, un)
        _accumulate(b.torque, id1, scale_rows(arm1, nxf), layout.body1_3)
        _accumulate(b.torque, id2, scale_rows(arm2, nxf), layout.body2_3)
        table.stiffness_input = StiffnessInput(
            step=scene.step, pairs=table.id1, id1=id1, id2=id2, normal=n, kn=kn, ks=ks,
            loaded=fn_sq != 0.0, radius1=r1, radius2=r2, body1_3=layout.body1_3, body2_3=layout.body2_3,
        )
