"""Contact physics of new Hertz–Mindlin contacts (YADE ``Ip2_FrictMat_FrictMat_MindlinPhys``,
pkg/dem/HertzMindlin.cpp, as the installed 2023.02a computes it — each line checked on the binary).

On creation of a contact between materials a, b (Young's moduli E, real Poisson's ratios nu) with
the geometry's radii Ra = refR1, Rb = refR2 (a box contact gives the sphere's radius for *both*,
so R* = R/2 against a wall, not the Hertz plane's R):

    G_i = E_i / (2 (1 + nu_i))                                      shear moduli
    E*  = Ea Eb / ((1 - nu_a^2) Eb + (1 - nu_b^2) Ea)               (H1) effective modulus
    G*  = 1 / ((2 - nu_a) / Ga + (2 - nu_b) / Gb)                   (H2) effective shear modulus
    R*  = Ra Rb / (Ra + Rb)                                         (H3)
    kno = 4/3 E* sqrt(R*)           Fn = kno un^(3/2)               (H4) Hertz
    kso = 8 G* sqrt(R*)             ks = kso un^(1/2)               (H5) Mindlin, no slip
    tan(phi) = tan(min(phi_a, phi_b))

For equal materials (H2) is G / (2 (2 - nu)), i.e. kso = 2 sqrt(4 R*) G / (2 - nu), the form of
YADE's 2022 sources; the installed binary uses (H2) for unequal ones (measured: aluminium sphere on
a steel box, kso 6.675e9 N/m^1.5, not the 8.91e9 of the averaged-G form).

Viscous damping ratios (case level, the same for every contact): ``beta_n``/``beta_s`` as given,
or from restitution coefficients by Thornton, Cummins & Cleary (2013) Eq. (B7) and (B6):

    a(e)  = e (h1 + e (h2 + ... + e h10))                           (B7) fit, Table 2
    beta  = sqrt(1 / (1 - (1 + e)^2 exp(a)) - 1),   beta(1) = 0     (B6)

(YADE's ``en`` -> ``betan``, ``es`` -> ``betas``; a missing ``es`` is ``en``, a missing ``betas``
is ``betan``.) The law turns them into c = 2 beta sqrt(m k) every step (refdem.laws.hertz_mindlin).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from demval.contract.fields import HERTZ_FIELDS
from demval.contract.materials import contact_choice
from refdem.laws.hertz_mindlin import HertzMindlin

#: Thornton et al. (2013) Table 2: coefficients h1..h10 of the fit (B7)
THORNTON_H = (-6.918798, -16.41105, 146.8049, -796.4559, 2928.711, -7206.864, 11494.29, -11342.18,
              6276.757, -1489.915)


def thornton_damping_ratio(e: float) -> float:
    """Damping ratio beta giving the restitution coefficient ``e`` to a Hertz contact (B6, B7).

    Plain Python floats (``math.exp``, the C library's, as YADE): the same bits as the binary's
    ``betan`` (measured: e = 0.9, 0.5, 0.2 -> 0.031306565990159074, 0.2330248576834424,
    0.6668142947865054, identical)."""
    e = float(e)
    if e == 1.0:
        return 0.0
    poly = THORNTON_H[-1]
    for h in reversed(THORNTON_H[:-1]):  # Horner: h1 + e (h2 + e (... + e h10))
        poly = h + e * poly
    a = e * poly
    return math.sqrt(1.0 / (1.0 - (1.0 + e) ** 2 * math.exp(a)) - 1.0)


@dataclass(frozen=True)
class HertzMindlinSettings:
    """The case's Hertz–Mindlin choices as the law needs them: the damping ratios (0 = no damping)
    and, for the YADE job, the keys the case gave (``restitution`` ... ``beta_s`` or None)."""

    beta_n: float = 0.0
    beta_s: float = 0.0
    given: tuple = ()  # ((key, value), ...) of the case's [contact] damping keys

    @classmethod
    def from_given(cls, given: tuple) -> "HertzMindlinSettings":
        """From the case's damping keys as given (:class:`demval.contract.materials.ContactChoice`;
        YADE's rules for missing keys)."""
        keys = dict(given)
        restitution, restitution_shear = keys.get("restitution"), keys.get("restitution_shear")
        if restitution is not None or restitution_shear is not None:
            en = restitution if restitution is not None else restitution_shear
            es = restitution_shear if restitution_shear is not None else en
            return cls(thornton_damping_ratio(en), thornton_damping_ratio(es), tuple(given))
        beta_n = keys["beta_n"] if keys.get("beta_n") is not None else 0.0
        beta_s = keys["beta_s"] if keys.get("beta_s") is not None else beta_n
        return cls(float(beta_n), float(beta_s), tuple(given))

    @classmethod
    def from_contact(cls, contact) -> "HertzMindlinSettings":
        """From a case's :class:`demval.case.model.Contact`."""
        return cls.from_given(contact_choice(contact).given)

    @property
    def damped(self) -> bool:
        return self.beta_n != 0.0 or self.beta_s != 0.0

    # what refdem.engines.contact_loop asks of a contact model (refdem.laws.CONTACT_MODELS)
    fields = HERTZ_FIELDS

    def physics(self) -> "HertzMindlinPhysics":
        return HertzMindlinPhysics()

    def law(self, scene):
        return HertzMindlin(scene, self.beta_n, self.beta_s)

    def compiled_passes(self) -> list:
        """The compiled passes of both tables (refdem.compiled.hertz_contacts, bit-identical)."""
        from refdem.compiled import threads
        from refdem.compiled.hertz_contacts import HertzBoxPass, HertzSpherePass

        return [cls(self.beta_n, self.beta_s, threads()) for cls in (HertzSpherePass, HertzBoxPass)]


def hertz_mindlin_contact_physics(materials, mat1, mat2, radius1, radius2):
    """kno, kso, tan_phi (A,) of new contacts between materials ``mat1``/``mat2`` (A,) with the
    YADE radii ``radius1``/``radius2`` (A,); Eq. (H1)-(H5), in YADE's order of operations."""
    ea, eb = materials.young[mat1], materials.young[mat2]
    va, vb = materials.poisson[mat1], materials.poisson[mat2]
    ga = ea / (2.0 * (1.0 + va))
    gb = eb / (2.0 * (1.0 + vb))
    g_eff = 1.0 / ((2.0 - va) / ga + (2.0 - vb) / gb)  # (H2)
    e_eff = ea * eb / ((1.0 - va * va) * eb + (1.0 - vb * vb) * ea)  # (H1)
    r_eff = radius1 * radius2 / (radius1 + radius2)  # (H3)
    kno = 4.0 / 3.0 * e_eff * np.sqrt(r_eff)  # (H4)
    kso = 8.0 * np.sqrt(r_eff) * g_eff  # (H5)
    tan_phi = np.tan(np.minimum(materials.friction_angle[mat1], materials.friction_angle[mat2]))
    return kno, kso, tan_phi


class HertzMindlinPhysics:
    """Creates the physics of new contacts in a table (YADE's Ip2 step, run before the law)."""

    def __call__(self, scene, table, geom) -> None:
        if not geom.is_new.any():
            return
        new = geom.idx[geom.is_new]
        mats = scene.bodies.material
        kno, kso, tan_phi = hertz_mindlin_contact_physics(
            scene.materials, mats[geom.id1[geom.is_new]], mats[geom.id2[geom.is_new]],
            geom.radius1[geom.is_new], geom.radius2[geom.is_new])
        hist = table.history
        hist["kno"][new], hist["kso"][new], hist["tan_phi"][new] = kno, kso, tan_phi
        hist["shear_force"][new] = 0.0
        hist["shear_elastic"][new] = 0.0
        table.real[new] = True
