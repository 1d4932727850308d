"""Time steppers: YADE's ``GlobalStiffnessTimeStepper`` (yade-facts §5).

The elastic critical step of each body from the diagonal stiffness its contacts give it:

    K_t += (n_x^2, n_y^2, n_z^2)(kn - ks) + ks          translational, per contact and body
    K_r += (n_y^2+n_z^2, n_x^2+n_z^2, n_x^2+n_y^2) ks r^2  rotational (r = refR of that body)
    dt_b = 1.41044 * safety * sqrt(min(m / max K_t, min_i I_i / K_r,i))
    dt = min(min_b dt_b, 1.05 dt_previous)               at most 5 % growth per step

Only contacts with a nonzero normal force count; bodies with no stiffness are skipped; while
nothing has ever been computed the default step is used. The P-wave step lives with the scene
(:func:`refdem.scene.pwave_time_step`).
"""
from __future__ import annotations

import numpy as np

from refdem.laws.cundall_strack import accumulate

#: YADE's factor in front of safety * sqrt(m/K) (close to, but not, sqrt(2))
GSTS_FACTOR = 1.41044


class GlobalStiffnessTimeStepper:
    def __init__(self, safety: float, default_dt: float):
        self.safety = float(safety)
        self.default_dt = float(default_dt)
        self.previous_dt = np.inf
        self.computed_once = False

    def __call__(self, scene) -> None:
        b = scene.bodies
        kt = np.zeros((len(b), 3))
        kr = np.zeros((len(b), 3))
        for table in scene.contacts.values():
            h = table.history
            idx = np.flatnonzero(table.real)
            fn = h["normal_force"][idx]
            idx = idx[np.einsum("ij,ij->i", fn, fn) != 0.0]
            if len(idx) == 0:
                continue
            n2 = h["normal"][idx] ** 2
            kn, ks = h["kn"][idx, None], h["ks"][idx, None]
            k_trans = n2 * (kn - ks) + ks
            k_rot = (n2.sum(axis=1, keepdims=True) - n2) * ks
            r1, r2 = self._arms(scene, table, idx)
            accumulate(kt, table.id1[idx], k_trans)
            accumulate(kt, table.id2[idx], k_trans)
            accumulate(kr, table.id1[idx], k_rot * (r1**2)[:, None])
            accumulate(kr, table.id2[idx], k_rot * (r2**2)[:, None])
        bodies = np.flatnonzero(b.dynamic & kt.any(axis=1))
        if len(bodies):
            t2 = b.mass[bodies] / kt[bodies].max(axis=1)
            with np.errstate(divide="ignore"):
                t2_rot = np.where(kr[bodies] != 0.0, b.inertia[bodies] / kr[bodies], np.inf).min(axis=1)
            dt = GSTS_FACTOR * self.safety * np.sqrt(np.minimum(t2, t2_rot))
            self.previous_dt = min(float(dt.min()), 1.05 * self.previous_dt)
            scene.dt = self.previous_dt
            self.computed_once = True
        elif not self.computed_once:
            scene.dt = self.default_dt

    @staticmethod
    def _arms(scene, table, idx):
        """YADE refR1/refR2 of the contacts: sphere radii (the sphere's radius for both, on boxes)."""
        r2 = scene.bodies.radius[table.id2[idx]]
        r1 = scene.bodies.radius[table.id1[idx]]
        return np.where(r1 > 0.0, r1, r2), r2
