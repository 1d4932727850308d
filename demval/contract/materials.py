"""The materials of a run as arrays, one row per material (``None`` where a quantity is absent,
never a sentinel value)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from demval.contract.fields import CONTACT_MODEL_FIELDS

FORMS = ("total", "incremental")
COHESION_SET_ON = ("new_contacts", "initial")


@dataclass(frozen=True)
class CohesiveMaterials:
    """Per-material rolling and cohesion parameters (YADE CohFrictMat), ``(M,)`` each, plus
    scene-wide choices.

    alpha_kr, alpha_ktw : dimensionless rolling / twist stiffness (0 without a rolling block)
    eta_roll, eta_twist : dimensionless strengths per material, None: elastic (no cap)
    rolling : bool, the material has a rolling block (YADE ``momentRotationLaw``)
    cohesive : bool, the material has a cohesion block (YADE ``isCohesive``)
    normal_cohesion, shear_cohesion : [Pa] (0 without cohesion)
    fragile, disables_friction : bool
    form : "total" (seed Eq. 4, YADE's default) or "incremental" (``useIncrementalForm``)
    set_on : "new_contacts" or "initial" (refdem.physics_cohesive's docstring)
    """

    alpha_kr: np.ndarray
    alpha_ktw: np.ndarray
    eta_roll: tuple
    eta_twist: tuple
    rolling: np.ndarray
    cohesive: np.ndarray
    normal_cohesion: np.ndarray
    shear_cohesion: np.ndarray
    fragile: np.ndarray
    disables_friction: np.ndarray
    form: str = "total"
    set_on: str = "new_contacts"

    @property
    def incremental(self) -> bool:
        return self.form == "incremental"


def cohesive_materials(materials: list) -> CohesiveMaterials | None:
    """The table of materials (objects with ``rolling`` / ``cohesion`` blocks as the case schema's
    ``Material``, in material-index order), or None when no material has either block (then no
    moment code runs)."""
    if not any(m.rolling is not None or m.cohesion is not None for m in materials):
        return None
    rolls = [m.rolling for m in materials]
    cohs = [m.cohesion for m in materials]
    forms = {r.form for r in rolls if r is not None}
    set_on = {c.set_on for c in cohs if c is not None}
    if len(forms) > 1 or len(set_on) > 1:  # the case validation refuses this first
        raise ValueError("all rolling blocks must share one form and all cohesion blocks one set_on")
    arr = lambda values: np.array(values, float)  # noqa: E731
    cap = lambda value: None if value is None else float(value)  # noqa: E731
    return CohesiveMaterials(
        alpha_kr=arr([r.alpha_kr if r else 0.0 for r in rolls]),
        alpha_ktw=arr([r.alpha_ktw if r else 0.0 for r in rolls]),
        eta_roll=tuple(cap(r.eta_roll) if r else None for r in rolls),
        eta_twist=tuple(cap(r.eta_twist) if r else None for r in rolls),
        rolling=np.array([r is not None for r in rolls]),
        cohesive=np.array([c is not None for c in cohs]),
        normal_cohesion=arr([c.normal if c else 0.0 for c in cohs]),
        shear_cohesion=arr([c.shear if c else 0.0 for c in cohs]),
        fragile=np.array([c.fragile if c else True for c in cohs]),
        disables_friction=np.array([c.disables_friction if c else False for c in cohs]),
        form=forms.pop() if forms else "total",
        set_on=set_on.pop() if set_on else "new_contacts",
    )


@dataclass(frozen=True)
class ContactChoice:
    """A contact model other than the linear law: its name (a key of
    :data:`~demval.contract.fields.CONTACT_MODEL_FIELDS`) and the case's keys for it as given
    (``((key, value), ...)``, e.g. the Hertz–Mindlin damping keys); each engine builds its law from it."""

    model: str
    given: tuple = ()

    @property
    def fields(self) -> dict[str, tuple[int, ...]]:
        """The history fields the model's contacts carry besides the base ones."""
        return CONTACT_MODEL_FIELDS[self.model]


#: the case keys of a contact model the engines read, in the order a job lists them
CONTACT_KEYS = {"hertz_mindlin": ("restitution", "restitution_shear", "beta_n", "beta_s")}


def contact_choice(contact) -> ContactChoice | None:
    """A case's ``[contact]`` table (the schema's ``Contact``) as the contract's choice (None: the
    linear law)."""
    if contact.model == "linear":
        return None
    given = tuple((k, getattr(contact, k)) for k in CONTACT_KEYS[contact.model] if getattr(contact, k) is not None)
    return ContactChoice(contact.model, given)


@dataclass(frozen=True)
class MaterialTable:
    """Frictional elastic materials (YADE FrictMat), one row per material.

    young : contact modulus E [Pa];  stiffness_ratio : Ks/Kn (YADE ``poisson``) [-];
    friction_angle : [rad];  density : [kg/m3]
    moments : rolling / cohesion parameters (:class:`CohesiveMaterials`) when some material has
        them, else None (plain FrictMat)
    poisson : the real Poisson's ratio [-] (NaN where not given; Hertz–Mindlin only)
    contact : the contact model when it is not the linear law (:class:`ContactChoice`), else None
    """

    names: tuple[str, ...]
    young: np.ndarray
    stiffness_ratio: np.ndarray
    friction_angle: np.ndarray
    density: np.ndarray
    moments: CohesiveMaterials | None = None
    poisson: np.ndarray | None = None
    contact: ContactChoice | None = None
