"""Time steppers: YADE's ``GlobalStiffnessTimeStepper`` (yade-formulas §5).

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

from dataclasses import dataclass

import numpy as np

from refdem.compiled import module as compiled_module  # refdem.compiled.<name>, imported once
from refdem.kernels import accumulate, dot3, repeat3, scale_rows, take_rows

#: YADE's factor in front of safety * sqrt(m/K) (close to, but not, sqrt(2))
GSTS_FACTOR = 1.41044


@dataclass
class StiffnessInput:
    """What the law of this step leaves on a contact table for the time stepper (no second gather).

    step : the scene step it was computed in;  pairs : the table's ``id1`` array it refers to
    id1, id2 : (A,) body ids;  normal : (A,3);  kn, ks : (A,);  loaded : (A,) bool, ``|Fn| != 0``
    radius1, radius2 : (A,) refR1/refR2;  body1_3, body2_3 : (3A,) flat indices ``3 id + k``
    sums : (K_t side 1, K_t side 2, K_r side 1, K_r side 2), each (N,3), when the law computed the
        stiffness sums of its loaded contacts per body side, in contact order (the compiled passes
        of :mod:`refdem.compiled.sphere_contacts`): the stepper then only adds them
    """

    step: int
    pairs: np.ndarray
    id1: np.ndarray
    id2: np.ndarray
    normal: np.ndarray
    kn: np.ndarray
    ks: np.ndarray
    loaded: np.ndarray
    radius1: np.ndarray
    radius2: np.ndarray
    body1_3: np.ndarray | None = None
    body2_3: np.ndarray | None = None
    sums: tuple | None = None

    def valid_for(self, scene, table) -> bool:
        return self.step == scene.step and self.pairs is table.id1


class GlobalStiffnessTimeStepper:
    """YADE's GlobalStiffnessTimeStepper with ``timeStepUpdateInterval = 1`` (its default, and
    what the YADE runner uses): dt is recomputed at every step, as YADE does."""

    def __init__(self, safety: float, default_dt: float, compiled: bool = False):
        self.safety = float(safety)
        self.default_dt = float(default_dt)
        self.previous_dt = np.inf
        self.computed_once = False
        self._dynamic = None  # (N,) bool, Body.isDynamic: blocked DOFs are fixed once the run starts (as in Newton)
        #: when every table's pass left its stiffness sums, reduce them in refdem.compiled.timestep (same bits)
        self.compiled = bool(compiled)

    @staticmethod
    def _gathered(scene, table):
        """(StiffnessInput, table rows) of the contacts with a nonzero normal force, read from the
        table's history; None if there are none."""
        h = table.history
        idx = np.flatnonzero(table.real)
        fn = take_rows(h["normal_force"], idx)
        idx = idx[dot3(fn, fn) != 0.0]
        if len(idx) == 0:
            return None
        r1, r2 = GlobalStiffnessTimeStepper._arms(scene, table, idx)
        return StiffnessInput(step=scene.step, pairs=table.id1, id1=table.id1[idx], id2=table.id2[idx],
                              normal=take_rows(h["normal"], idx), kn=h["kn"][idx], ks=h["ks"][idx],
                              loaded=np.ones(len(idx), bool), radius1=r1, radius2=r2), idx

    @staticmethod
    def _contacts(scene, table):
        """(StiffnessInput of the loaded contacts, their table rows or None), or None if there are none.

        The law's record of this step when there is one (all its contacts loaded: the usual case),
        else the history."""
        rec = getattr(table, "stiffness_input", None)
        if rec is None or not rec.valid_for(scene, table) or "kr" in table.history:
            return GlobalStiffnessTimeStepper._gathered(scene, table)
        if not rec.loaded.all():
            return GlobalStiffnessTimeStepper._gathered(scene, table)
        return rec, None

    def __call__(self, scene) -> None:
        if self.compiled and self._compiled_step(scene):
            return
        b = scene.bodies
        kt = np.zeros((len(b), 3))
        kr = np.zeros((len(b), 3))
        for table in scene.contacts.values():
            rec = getattr(table, "stiffness_input", None)
            if rec is not None and rec.sums is not None and rec.valid_for(scene, table):
                kt += rec.sums[0]  # the two side sums, added as the two bincounts below are
                kt += rec.sums[1]
                kr += rec.sums[2]
                kr += rec.sums[3]
                continue
            found = self._contacts(scene, table)
            if found is None:
                continue
            c, idx = found
            h = table.history
            n2 = c.normal ** 2
            ks3 = repeat3(c.ks)
            k_trans = n2 * repeat3(c.kn - c.ks) + ks3
            n2_sum = (n2[:, 0] + n2[:, 1]) + n2[:, 2]  # = n2.sum(axis=1), same order
            k_rot = (repeat3(n2_sum) - n2) * ks3
            accumulate(kt, c.id1, k_trans, c.body1_3)
            accumulate(kt, c.id2, k_trans, c.body2_3)
            rot1, rot2 = scale_rows(c.radius1**2, k_rot), scale_rows(c.radius2**2, k_rot)
            if "kr" in h:  # contact moments: + (ktw - kr) n n + kr (CohFrictPhys, yade-formulas §5)
                k_moment = n2 * repeat3(h["ktw"][idx] - h["kr"][idx]) + repeat3(h["kr"][idx])
                rot1, rot2 = rot1 + k_moment, rot2 + k_moment
            accumulate(kr, c.id1, rot1, c.body1_3)
            accumulate(kr, c.id2, rot2, c.body2_3)
        # (N,3) reductions over the short axis, written out per component (exact: max/min/any)
        has_k = (kt[:, 0] != 0.0) | (kt[:, 1] != 0.0) | (kt[:, 2] != 0.0)
        if self._dynamic is None or len(self._dynamic) != len(b):
            self._dynamic = b.dynamic
        bodies = np.flatnonzero(self._dynamic & has_k)
        if len(bodies):
            ktb = take_rows(kt, bodies)
            t2 = b.mass[bodies] / np.maximum(np.maximum(ktb[:, 0], ktb[:, 1]), ktb[:, 2])
            krb, inb = take_rows(kr, bodies), take_rows(b.inertia, bodies)
            with np.errstate(divide="ignore"):
                ratio = np.where(krb != 0.0, inb / krb, np.inf)
            t2_rot = np.minimum(np.minimum(ratio[:, 0], ratio[:, 1]), ratio[:, 2])
            dt = GSTS_FACTOR * self.safety * np.sqrt(np.minimum(t2, t2_rot))
            self.previous_dt = min(float(dt.min()), 1.05 * self.previous_dt)
            scene.dt = self.previous_dt
            self.computed_once = True
        elif not self.computed_once:
            scene.dt = self.default_dt

    def _compiled_step(self, scene) -> bool:
        """:meth:`__call__` with the sums and the per-body reductions compiled, when every table
        with real contacts has the stiffness sums of this step from its pass; False (nothing done)
        otherwise."""
        compiled = compiled_module("timestep")
        sums = []
        for table in scene.contacts.values():
            rec = getattr(table, "stiffness_input", None)
            if rec is not None and rec.sums is not None and rec.valid_for(scene, table):
                sums.append(rec.sums)
            elif table.real.any():  # contacts without sums: the reference gathers them
                return False
        b = scene.bodies
        kt = np.zeros((len(b), 3))
        kr = np.zeros((len(b), 3))
        for side_sums in sums:
            compiled.add_stiffness_sums(kt, kr, side_sums)
        if self._dynamic is None or len(self._dynamic) != len(b):
            self._dynamic = b.dynamic
        some, smallest = compiled.smallest_body_step(kt, kr, self._dynamic, b.mass, b.inertia, GSTS_FACTOR * self.safety)
        if some:
            self.previous_dt = min(float(smallest), 1.05 * self.previous_dt)
            scene.dt = self.previous_dt
            self.computed_once = True
        elif not self.computed_once:
            scene.dt = self.default_dt
        return True

    @staticmethod
    def _arms(scene, table, idx):
        """YADE refR1/refR2 of the contacts: sphere radii (the sphere's radius for both, on boxes)."""
        r2 = scene.bodies.radius[table.id2[idx]]
        r1 = scene.bodies.radius[table.id1[idx]]
        return np.where(r1 > 0.0, r1, r2), r2
