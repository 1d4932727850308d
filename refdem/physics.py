"""Contact physics of new contacts (YADE ``Ip2_FrictMat_FrictMat_FrictPhys``, yade-formulas §2.1).

Stiffnesses and friction are computed once, when a contact is created, and frozen:

    kn = 2 (E1 R1)(E2 R2) / (E1 R1 + E2 R2)                   harmonic mean of E_i R_i
    ks = 2 (E1 R1 a1)(E2 R2 a2) / (E1 R1 a1 + E2 R2 a2)       a_i = Ks/Kn ratio of material i
    tan(phi) = tan(min(phi1, phi2))

With equal materials and radii kn = E R and ks = a E R: the seed paper's macro -> micro stiffness
(Sect. 4.1) with YADE's choice of radius.
"""
from __future__ import annotations

import numpy as np

# the formulas are the contract's (one home for refdem, the resolution and validation)
from demval.contract.contact_physics import frictional_contact_physics, harmonic_mean2  # noqa: F401


class FrictionalPhysics:
    """Creates the physics of new contacts in a table (YADE's Ip2 step, run before the law)."""

    def __call__(self, scene, table, geom) -> None:
        if not geom.is_new.any():
            return
        new = geom.idx[geom.is_new]
        mats = scene.bodies.material
        kn, ks, tan_phi = frictional_contact_physics(
            scene.materials,
            mats[geom.id1[geom.is_new]],
            mats[geom.id2[geom.is_new]],
            geom.radius1[geom.is_new],
            geom.radius2[geom.is_new],
        )
        hist = table.history
        hist["kn"][new], hist["ks"][new], hist["tan_phi"][new] = kn, ks, tan_phi
        hist["shear_force"][new] = 0.0
        table.real[new] = True
