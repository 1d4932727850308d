"""The stiffnesses a contact gets when it is created (YADE's Ip2 functors), in one home.

refdem's physics functors apply them to new contacts; the resolution applies them to restart
contacts whose materials changed (:func:`demval.lab.refit_moment_contacts`), and validation to its
closed forms. All arguments are (A,) arrays unless said otherwise.

``Ip2_FrictMat_FrictMat_FrictPhys`` (docs/yade-formulas.md §2.1), YADE radii R1, R2::

    kn = 2 (E1 R1)(E2 R2) / (E1 R1 + E2 R2)                   harmonic mean of E_i R_i
    ks = 2 (E1 R1 a1)(E2 R2 a2) / (E1 R1 a1 + E2 R2 a2)       a_i = Ks/Kn ratio of material i
    tan(phi) = tan(min(phi1, phi2))

``Ip2_CohFrictMat_CohFrictMat_CohFrictPhys`` (§2.2)::

    kr  = R1 R2 ks harm(alpha_kr_1, alpha_kr_2)   (0 if either is 0);   ktw likewise
    max_roll  = min(eta_roll_1 R1, eta_roll_2 R2)   (-1 per material without a cap: elastic)

A new contact of the moment law starts with no moment, no cohesion and no plastic history
(:data:`NEW_MOMENT_HISTORY`), its reference orientations the bodies' own at its creation
(ScGeom6D ``initialOrientation1/2``).
"""
from __future__ import annotations

import numpy as np


#: the moment-law history of a new contact before its cohesion is set (CohFrictPhys defaults: no
#: moment, intact = not cohesive, fragile, friction kept), besides its references and stiffnesses
NEW_MOMENT_HISTORY = {"moment_bending": 0.0, "moment_twist": 0.0, "unp": 0.0, "rolling_energy": 0.0,
                      "normal_adhesion": 0.0, "shear_adhesion": 0.0, "cohesive": 0.0, "fragile": 1.0,
                      "disables_friction": 0.0}


def harmonic_mean2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2ab/(a+b), elementwise."""
    return 2.0 * a * b / (a + b)


def frictional_contact_physics(materials, mat1, mat2, radius1, radius2):
    """kn, ks, tan_phi of contacts between materials ``mat1``/``mat2`` (indices into the material
    table ``materials``) with YADE radii ``radius1/2``; three (A,) arrays."""
    kna = materials.young[mat1] * radius1
    knb = materials.young[mat2] * radius2
    kn = harmonic_mean2(kna, knb)
    ks = harmonic_mean2(kna * materials.stiffness_ratio[mat1], knb * materials.stiffness_ratio[mat2])
    tan_phi = np.tan(np.minimum(materials.friction_angle[mat1], materials.friction_angle[mat2]))
    return kn, ks, tan_phi


def harmonic_or_zero(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2ab/(a+b) where both are nonzero, else 0 (YADE's rule for alpha_kr, alpha_ktw)."""
    both = (a != 0.0) & (b != 0.0)
    return np.where(both, harmonic_mean2(np.where(both, a, 1.0), np.where(both, b, 1.0)), 0.0)


def cap_lengths(eta) -> np.ndarray:
    """(M,) strengths per material with -1 where there is no cap (``None``): the ``< 0: none``
    convention of the contact fields ``max_roll`` / ``max_twist``."""
    return np.array([-1.0 if e is None else e for e in eta], float)


def rotational_physics(cm, mat1, mat2, radius1, radius2, ks):
    """kr, ktw, max_roll, max_twist, moment_law of new contacts of the moment law (``cm``: the
    :class:`~demval.contract.materials.CohesiveMaterials`); all (A,) arrays."""
    kr = radius1 * radius2 * ks * harmonic_or_zero(cm.alpha_kr[mat1], cm.alpha_kr[mat2])
    ktw = radius1 * radius2 * ks * harmonic_or_zero(cm.alpha_ktw[mat1], cm.alpha_ktw[mat2])
    eta_roll, eta_twist = cap_lengths(cm.eta_roll), cap_lengths(cm.eta_twist)
    max_roll = np.minimum(eta_roll[mat1] * radius1, eta_roll[mat2] * radius2)
    max_twist = np.minimum(eta_twist[mat1] * radius1, eta_twist[mat2] * radius2)
    moment_law = (cm.rolling[mat1] & cm.rolling[mat2]).astype(float)
    return kr, ktw, max_roll, max_twist, moment_law
