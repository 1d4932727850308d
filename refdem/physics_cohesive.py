"""Contact physics with rolling resistance and cohesion (YADE ``CohFrictMat`` and
``Ip2_CohFrictMat_CohFrictMat_CohFrictPhys``, yade-formulas §2.2).

Used only when a case has a ``rolling`` or ``cohesion`` block on some material; otherwise the
plain :class:`refdem.physics.FrictionalPhysics` runs. On creation of a contact between materials
a, b with YADE radii Da = radius1, Db = radius2 (kn, ks, tan(phi) exactly as §2.1):

    alpha_kr  = harm(alpha_kr_a, alpha_kr_b)   (0 if either is 0);   alpha_ktw likewise
    kr  = Da Db ks alpha_kr        ktw = Da Db ks alpha_ktw               [N m / rad]
    max_roll  = min(eta_roll_a Da, eta_roll_b Db)     (< 0: elastic, eta = -1 without a cap)
    max_twist = min(eta_twist_a Da, eta_twist_b Db)
    moment_law = rolling_a and rolling_b
    cohesive contact (both materials cohesive, and cohesion set for it, see below):
        normal_adhesion = min(c_n,a, c_n,b) min(Da, Db)^2 ;  shear_adhesion likewise
        fragile = fragile_a or fragile_b ;  reference orientations taken now

When cohesion is set (YADE's Ip2 flags): ``set_on = "new_contacts"`` makes every new contact
between cohesive materials cohesive (``setCohesionOnNewContacts``); ``"initial"`` makes the
contacts that exist in the first step of a run cohesive, those that are new in that step included,
and no later one (``setCohesionNow``); an existing contact made cohesive gets new reference
orientations, so its total-form moment restarts from zero.

Seed-paper link (Eq. 6): YADE's kr = alpha_kr R1 R2 Ks. If the seed's beta_r is read as
Kr = beta_r r^2 Ks (the calibration literature), alpha_kr = beta_r; if read literally as
beta_r = r^2 Ks / Kr, alpha_kr = 1 / beta_r (r^2 = R1 R2 either way, yade-formulas §11).
"""
from __future__ import annotations

import numpy as np

# the field table and the material arrays are the run contract's (demval.contract)
from demval.contract.fields import MOMENT_FIELDS  # noqa: F401
from demval.contract.fields import MOMENT_RESTART_FIELDS as RESTART_FIELDS  # noqa: F401
from demval.contract.materials import COHESION_SET_ON, FORMS, CohesiveMaterials, cohesive_materials  # noqa: F401
from demval.contract.contact_physics import (NEW_MOMENT_HISTORY, cap_lengths, frictional_contact_physics,  # noqa: F401
                                             harmonic_or_zero, rotational_physics)


def adhesions(cm: CohesiveMaterials, mat1, mat2, radius1, radius2):
    """normal_adhesion, shear_adhesion [N] = min(cohesion) min(R1, R2)^2; (A,) arrays."""
    r2 = np.minimum(radius1, radius2) ** 2
    return (np.minimum(cm.normal_cohesion[mat1], cm.normal_cohesion[mat2]) * r2,
            np.minimum(cm.shear_cohesion[mat1], cm.shear_cohesion[mat2]) * r2)


class CohesiveFrictionalPhysics:
    """YADE's Ip2 step for the moment law: frozen stiffnesses of new contacts, and cohesion.

    ``reinitialised`` (rows of the table) lists the contacts whose reference orientations were
    reset in this step; the law takes their rotation as exactly zero, as YADE does.
    """

    def __init__(self, materials: CohesiveMaterials):
        self.cm = materials
        self.first_step = None  # scene.step of the first step this functor ran in
        self.reinitialised = np.zeros(0, np.int64)

    def __call__(self, scene, table, geom) -> None:
        cm, hist, mats = self.cm, table.history, scene.bodies.material
        new = geom.idx[geom.is_new]
        self.reinitialised = new
        if len(new):
            m1, m2 = mats[geom.id1[geom.is_new]], mats[geom.id2[geom.is_new]]
            r1, r2 = geom.radius1[geom.is_new], geom.radius2[geom.is_new]
            kn, ks, tan_phi = frictional_contact_physics(scene.materials, m1, m2, r1, r2)
            hist["kn"][new], hist["ks"][new], hist["tan_phi"][new] = kn, ks, tan_phi
            hist["shear_force"][new] = 0.0
            (hist["kr"][new], hist["ktw"][new], hist["max_roll"][new], hist["max_twist"][new],
             hist["moment_law"][new]) = rotational_physics(cm, m1, m2, r1, r2, ks)
            for key, value in NEW_MOMENT_HISTORY.items():
                hist[key][new] = value
            hist["ori1_0"][new] = scene.bodies.ori[geom.id1[geom.is_new]]
            hist["ori2_0"][new] = scene.bodies.ori[geom.id2[geom.is_new]]
            table.real[new] = True
        if cm.cohesive.any():
            if cm.set_on == "new_contacts":
                self._set_cohesion(scene, table, geom, geom.is_new)
            else:  # "initial": every contact of the first step of the run (all tables), new or not
                if self.first_step is None:
                    self.first_step = scene.step
                if scene.step == self.first_step:
                    self._set_cohesion(scene, table, geom, np.ones(len(geom.idx), bool))

    def _set_cohesion(self, scene, table, geom, sel) -> None:
        """Make the selected active contacts between cohesive materials cohesive (YADE Ip2)."""
        cm, hist, b = self.cm, table.history, scene.bodies
        m1, m2 = b.material[geom.id1], b.material[geom.id2]
        sel = sel & cm.cohesive[m1] & cm.cohesive[m2]
        if not sel.any():
            return
        rows = geom.idx[sel]
        m1, m2 = m1[sel], m2[sel]
        hist["cohesive"][rows] = 1.0
        hist["normal_adhesion"][rows], hist["shear_adhesion"][rows] = adhesions(
            cm, m1, m2, geom.radius1[sel], geom.radius2[sel])
        hist["fragile"][rows] = (cm.fragile[m1] | cm.fragile[m2]).astype(float)
        hist["disables_friction"][rows] = (cm.disables_friction[m1] | cm.disables_friction[m2]).astype(float)
        hist["ori1_0"][rows] = b.ori[geom.id1[sel]]
        hist["ori2_0"][rows] = b.ori[geom.id2[sel]]
        self.reinitialised = np.union1d(self.reinitialised, rows)
