"""The sections of a case besides its kind's: typed, frozen dataclasses and their schema tables.

Each core section of a case file has a dataclass (:class:`Material` with its :class:`Rolling` and
:class:`Cohesion` blocks, :class:`Contact`, :class:`Body`, :class:`Numerics`,
:class:`RunSettings`, :class:`Monitors`) and a :class:`~.schema.Table` describing its keys
(``MATERIAL``, ``BODY``, ...). The case itself and its root table are in :mod:`demval.case.model`,
which re-exports these names; the sections of the laboratory kinds are in
:mod:`demval.case.laboratory` and :mod:`demval.case.shear`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from demval.contract.fields import AUTO_RECORD_MAX_BODIES

from .errors import Invalid
from .schema import (BOOL, DOFS, FLOAT, INT, STRING, STRING_OR_BOOL, VEC3, VEC4, Choice, DofString,
                     Each, Interval, Key, Table, UnitQuaternion, join, show)

Vec3 = tuple[float, float, float]

# ----------------------------------------------------------------------------------------------
# Dataclasses


@dataclass(frozen=True)
class Material:
    """Linear elastic-frictional contact material (YADE ``FrictMat``, yade-formulas §2.1).

    Attributes
    ----------
    young : float
        Contact modulus E [Pa]; kn = harmonic mean of E_i R_i of the two bodies.
    stiffness_ratio : float or None
        Ks/Kn [-] (YADE's ``poisson`` reused by the linear law); ks = harmonic mean of E_i R_i
        ratio_i. Linear law only (None with ``[contact] model = "hertz_mindlin"``).
    friction_deg : float
        Local friction angle [deg]; a contact uses tan(min(phi_1, phi_2)).
    density : float
        [kg/m^3].
    poisson : float or None
        The real Poisson's ratio [-], Hertz–Mindlin only (YADE ``FrictMat.poisson`` read by
        ``Ip2_FrictMat_FrictMat_MindlinPhys``); None for the linear law.
    rolling, cohesion : Rolling, Cohesion or None
        The optional ``[materials.NAME.rolling]`` / ``[materials.NAME.cohesion]`` blocks; with
        either on some material the engines use the cohesion-moment law (YADE ``CohFrictMat``).
    """

    young: float
    stiffness_ratio: float | None
    friction_deg: float
    density: float
    poisson: float | None = None
    rolling: Rolling | None = None
    cohesion: Cohesion | None = None

    @property
    def friction_rad(self) -> float:
        """Friction angle in radians (YADE ``FrictMat.frictionAngle``)."""
        return math.radians(self.friction_deg)


#: the contact models a case may choose (``[contact] model``); "linear" is the default
CONTACT_MODELS = ("linear", "hertz_mindlin")


@dataclass(frozen=True)
class Contact:
    """The case's contact law (``[contact]``): YADE's linear ``FrictPhys``/``CundallStrack`` (the
    default) or ``MindlinPhys``/``Law2_ScGeom_MindlinPhys_Mindlin`` (refdem.laws.hertz_mindlin).

    Viscous damping of the Hertz–Mindlin law, one family at most: the restitution coefficients
    ``restitution`` / ``restitution_shear`` (YADE ``en`` / ``es``, converted to damping ratios by
    Thornton et al. 2013 Eq. B6-B7) or the damping ratios ``beta_n`` / ``beta_s`` (YADE
    ``betan`` / ``betas``); None = not given.
    """

    model: str = "linear"
    restitution: float | None = None
    restitution_shear: float | None = None
    beta_n: float | None = None
    beta_s: float | None = None

    @property
    def is_default(self) -> bool:
        return self == Contact()


@dataclass(frozen=True)
class Rolling:
    """Contact moments of a material (YADE ``CohFrictMat`` with ``momentRotationLaw``, yade-formulas §2.2).

    kr = alpha_kr R1 R2 ks and ktw = alpha_ktw R1 R2 ks (harmonic means of the two materials'
    alphas); |M_bending| <= min(eta_roll_1 R1, eta_roll_2 R2) |Fn| and likewise for twist, no cap
    when None. The seed's beta_r (Eq. 6): alpha_kr = beta_r if Kr = beta_r r^2 Ks, alpha_kr =
    1/beta_r under the literal beta_r = r^2 Ks/Kr.
    """

    alpha_kr: float
    alpha_ktw: float
    eta_roll: float | None = None
    eta_twist: float | None = None
    form: str = "total"


@dataclass(frozen=True)
class Cohesion:
    """Cohesion of a material (YADE ``CohFrictMat.normalCohesion/shearCohesion/fragile``).

    Adhesions a_n = min(normal_1, normal_2) min(R1, R2)^2 and a_s likewise [N]."""

    normal: float
    shear: float
    fragile: bool = True
    disables_friction: bool = False
    set_on: str = "new_contacts"


@dataclass(frozen=True)
class Body:
    """One sphere or box; its index in ``Case.bodies`` is its body id.

    Vectors are tuples of plain floats, so a body is hashable and JSON-able. ``blocked_dofs`` is
    stored resolved: characters in ``"xyzXYZ"`` order, ``"xyzXYZ"`` when ``fixed`` (and
    ``fixed`` is true exactly when all six are blocked), so equivalent inputs give equal bodies.

    Attributes
    ----------
    shape : {"sphere", "box"}
    center : (3,) floats [m]
    material : str
        Key of ``Case.materials``.
    radius : float or None
        Sphere radius [m] (None for a box).
    half_size : (3,) floats or None
        Box half extents along its axes [m] (None for a sphere).
    orientation : (4,) floats
        Unit quaternion (w, x, y, z), body -> global.
    velocity, angular_velocity : (3,) floats [m/s], [rad/s]
    fixed : bool
    blocked_dofs : str
        Blocked degrees of freedom, YADE ``State.blockedDOFs``: a blocked component gets no
        acceleration but keeps its velocity (yade-formulas §4).
    """

    shape: str
    center: Vec3
    material: str
    radius: float | None = None
    half_size: Vec3 | None = None
    orientation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)
    angular_velocity: Vec3 = (0.0, 0.0, 0.0)
    fixed: bool = False
    blocked_dofs: str = ""

    @property
    def blocked(self) -> str:
        """Effective blocked-DOF string (``"xyzXYZ"`` when fixed)."""
        return self.blocked_dofs


@dataclass(frozen=True)
class Numerics:
    """Time integration (YADE ``NewtonIntegrator``, ``GlobalStiffnessTimeStepper``).

    Exactly one of ``dt`` and ``dt_factor`` is set (the other is None).
    ``stress_update_every`` is the wall-servo refresh interval of the laboratory kinds (YADE
    ``TriaxialStressController.computeStressStrainInterval = stiffnessUpdateInterval``); None
    for the other kinds.
    """

    dt: float | None
    dt_factor: float | None
    timestepper: str
    damping: float
    damp_gravity: bool
    gravity: Vec3
    skin: float
    stress_update_every: int | None = None


@dataclass(frozen=True)
class RunSettings:
    """Run length and recording.

    Exactly one of ``duration`` and ``steps`` is set, except for the laboratory kinds, whose
    stages set the length (both None; each stage has its own ``record_every`` too).
    """

    duration: float | None
    steps: int | None
    record_every: int
    record_bodies: str | bool
    timeout_s: float
    allow_initial_overlap: bool


@dataclass(frozen=True)
class Monitors:
    """Stability monitors, applied by both engines."""

    check_every: int
    max_overlap_fraction: float
    energy_growth_factor: float



# ----------------------------------------------------------------------------------------------
# Schema


#: what a double-precision simulation can represent (products of these stay far from overflow;
#: a step below MIN_DT is lost in the rounding of any time of order 1 s)
MAX_DENSITY = 1e12  # kg/m^3
MAX_EXTENT = 1e6  # m, |centre component|
MAX_SPEED = 1e6  # m/s
MAX_SPIN = 1e9  # rad/s
MIN_DT, MAX_DT = 1e-15, 1e3  # s
#: the most steps a run may take (run.steps, run.duration / dt)
MAX_STEPS = 10**9


def _positive(**kw) -> Interval:
    return Interval(0, lo_open=True, **kw)


ROLLING = Table(
    "rolling",
    title="[materials.NAME.rolling]",
    required=False,
    nullable=True,
    doc="Rolling resistance: the seed paper's contact moment (Eq. 4-8), YADE `CohFrictMat` with "
        "`momentRotationLaw = True` and `Law2_ScGeom6D_CohFrictPhys_CohesionMoment` "
        "(`always_use_moment_law = True`), yade-formulas §2.2, §3.2. A contact has moments only if "
        "both its materials have this block. The seed's beta_r (Eq. 6) is alpha_kr when read "
        "as Kr = beta_r r^2 Ks, and 1/alpha_kr under the literal beta_r = r^2 Ks / Kr.",
    entries=(
        Key("alpha_kr", FLOAT, check=Interval(0, 1e6, lo_open=True),
            doc="Rolling stiffness kr = alpha_kr R1 R2 ks (harmonic mean of both materials' "
                "values; YADE `alphaKr`)."),
        Key("alpha_ktw", FLOAT, default=None, check=Interval(0, 1e6, lo_open=True),
            doc="Twist stiffness ktw = alpha_ktw R1 R2 ks (YADE `alphaKtw`); default alpha_kr, "
                "i.e. one Kr for every component of the relative rotation, as the seed's Eq. 4."),
        Key("eta_roll", FLOAT, default=None, check=Interval(0, 1e3),
            doc="Rolling strength: |M_bending| <= min(eta_roll_1 R1, eta_roll_2 R2) |Fn| (YADE "
                "`etaRoll`, seed Eq. 7-8 with YADE's radius rule); absent: elastic."),
        Key("eta_twist", FLOAT, default=None, check=Interval(0, 1e3),
            doc="Twist strength, the same rule about the contact normal (YADE `etaTwist`); "
                "absent: elastic."),
        Key("form", STRING, default="total", check=Choice(("total", "incremental")),
            doc='"total": moment from the rotation since contact creation (seed Eq. 4, YADE\'s '
                'default; a cap is reversible); "incremental": moment increments from the '
                "relative spin, a cap is true plasticity (YADE `useIncrementalForm`). One form "
                "for the whole case."),
    ),
    build=lambda values, path: Rolling(**{**values, "alpha_ktw": values["alpha_kr"]
                                          if values["alpha_ktw"] is None else values["alpha_ktw"]}),
)

COHESION = Table(
    "cohesion",
    title="[materials.NAME.cohesion]",
    required=False,
    nullable=True,
    doc="Cohesive contacts (YADE `CohFrictMat.normalCohesion/shearCohesion`, "
        "`Ip2_CohFrictMat_CohFrictMat_CohFrictPhys`, yade-formulas §2.2, §3.2): a contact between "
        "two cohesive materials holds a tension up to a_n = min(normal) min(R1, R2)^2 and a "
        "shear force up to a_s + Fn tan(phi), a_s = min(shear) min(R1, R2)^2.",
    entries=(
        Key("normal", FLOAT, check=Interval(0, 1e13), unit="Pa",
            doc="Tensile strength (YADE `normalCohesion`)."),
        Key("shear", FLOAT, check=Interval(0, 1e13), unit="Pa",
            doc="Cohesive part of the shear strength (YADE `shearCohesion`)."),
        Key("fragile", BOOL, default=True,
            doc="Cohesion is lost for good once either strength is exceeded (YADE `fragile`); "
                "false: perfectly plastic in shear (in tension YADE's unpMax = 0 still ends "
                "the contact)."),
        Key("disables_friction", BOOL, default=False,
            doc="While cohesive, the shear strength is a_s alone (YADE "
                "`CohFrictPhys.cohesionDisablesFriction`; refdem only: the YADE runner "
                "refuses it)."),
        Key("set_on", STRING, default="new_contacts", check=Choice(("new_contacts", "initial")),
            doc='"new_contacts": every new contact between cohesive materials is cohesive (YADE '
                '`setCohesionOnNewContacts`); "initial": the contacts of the first step of the '
                "run are, later ones are not (YADE `setCohesionNow`). One value per case."),
    ),
    build=lambda values, path: Cohesion(**values),
)

MATERIAL = Table(
    "NAME",
    title="[materials.NAME]",
    doc="One table per material; bodies refer to it by NAME (a letter or `_`, then letters, "
        "digits, `_`, `-`). Optional sub-tables `[materials.NAME.rolling]` and "
        "`[materials.NAME.cohesion]` add contact moments and cohesion (see below).",
    entries=(
        Key("young", FLOAT, check=Interval(0, 1e13, lo_open=True), unit="Pa",
            doc="Contact modulus E: a contact's normal stiffness kn is the harmonic mean of "
                "E_i R_i of its two bodies (YADE `FrictMat.young`, yade-formulas §2.1)."),
        Key("stiffness_ratio", FLOAT, default=None, check=Interval(0, 100, lo_open=True),
            doc="Ks/Kn of the linear law, required by it: ks is the harmonic mean of E_i R_i "
                "ratio_i (YADE `FrictMat.poisson` reused; 0 is refused because YADE then computes "
                'ks = 0/0 = NaN). Not allowed with `[contact] model = "hertz_mindlin"`.'),
        Key("friction_deg", FLOAT, check=Interval(0, 90, hi_open=True), unit="deg",
            doc="Local friction angle phi; a contact slides at |Fs| = |Fn| tan(min(phi_1, "
                "phi_2)) (YADE `FrictMat.frictionAngle`, in radians there)."),
        Key("density", FLOAT, check=Interval(0, MAX_DENSITY, lo_open=True), unit="kg/m^3",
            doc="Mass density (sphere mass 4/3 pi R^3 rho, box mass 8 e_x e_y e_z rho); at most "
                "1e12 (scaled densities included; beyond it masses and energies overflow)."),
        Key("poisson", FLOAT, default=None, check=Interval(-1, 0.5, lo_open=True),
            doc='The real Poisson\'s ratio nu, required by `[contact] model = "hertz_mindlin"` '
                "and not allowed with the linear law (YADE `FrictMat.poisson` as "
                "`Ip2_FrictMat_FrictMat_MindlinPhys` reads it: G = E / (2 (1 + nu)), "
                "E* = 1 / ((1 - nu_1^2)/E_1 + (1 - nu_2^2)/E_2))."),
        ROLLING,
        COHESION,
    ),
    build=lambda values, path: Material(**values),
)

_SHAPE_KEYS = {"sphere": "radius", "box": "half_size"}

BODY = Table(
    "body",
    title="[[bodies]]",
    doc="One table per body, in body-id order (the first is body 0). A sphere has `radius`, a "
        "box has `half_size`. A box must have its rotations blocked (`X`, `Y`, `Z` in "
        "`blocked_dofs`, or `fixed = true`): boxes are walls, only spheres rotate.",
    entries=(
        Key("shape", STRING, check=Choice(("sphere", "box")), doc="Body shape."),
        Key("center", VEC3, check=Each(Interval(-MAX_EXTENT, MAX_EXTENT)), unit="m",
            doc="Centre position (integers are converted), within 1e6 m of the origin."),
        Key("radius", FLOAT, default=None, check=_positive(), unit="m",
            doc="Sphere radius (spheres only, required for them)."),
        Key("half_size", VEC3, default=None, check=Each(_positive()), unit="m",
            doc="Box half extents along its own axes (boxes only, required for them)."),
        Key("orientation", VEC4, default=(1.0, 0.0, 0.0, 0.0),
            check=UnitQuaternion(),
            doc="Unit quaternion (w, x, y, z), body to global frame; normalised when accepted."),
        Key("velocity", VEC3, default=(0.0, 0.0, 0.0), check=Each(Interval(-MAX_SPEED, MAX_SPEED)),
            unit="m/s", doc="Initial velocity (components within 1e6 m/s)."),
        Key("angular_velocity", VEC3, default=(0.0, 0.0, 0.0), check=Each(Interval(-MAX_SPIN, MAX_SPIN)),
            unit="rad/s", doc="Initial angular velocity (global frame; components within 1e9 rad/s)."),
        Key("material", STRING, doc="Name of a `[materials.NAME]` table."),
        Key("fixed", BOOL, default=False,
            doc='Same as blocked_dofs = "xyzXYZ" (YADE `fixed`); the body keeps its velocity.'),
        Key("blocked_dofs", STRING, default="", check=DofString(),
            doc="Blocked degrees of freedom, YADE `State.blockedDOFs`: x y z translations, "
                "X Y Z rotations. A blocked component gets no acceleration but keeps its "
                "initial velocity."),
    ),
    build=lambda values, path: _build_body(values, path),
)


def _build_body(v: dict, path: str) -> Body:
    """Shape-specific keys, the fixed / blocked_dofs rule and the box-rotation rule."""
    shape = v["shape"]
    own = _SHAPE_KEYS[shape]
    other = _SHAPE_KEYS["box" if shape == "sphere" else "sphere"]
    if v[other] is not None:
        raise Invalid(f"{join(path, other)} = {show(v[other])} is not allowed for shape "
                      f'"{shape}" (a {shape} has {own})', join(path, other))
    if v[own] is None:
        raise Invalid(f'missing required key {join(path, own)} (required for shape "{shape}"; '
                      f"allowed {BODY.entry(own).allowed()})", join(path, own))
    blocked = v["blocked_dofs"]
    if v["fixed"] and blocked not in ("", DOFS):
        raise Invalid(f"{join(path, 'fixed')} = true conflicts with {join(path, 'blocked_dofs')}"
                      f' = "{blocked}" (fixed = true means blocked_dofs = "{DOFS}"; give one '
                      f"or the other)", join(path, "fixed"), join(path, "blocked_dofs"))
    if v["fixed"]:
        blocked = DOFS
    if shape == "box" and not set("XYZ") <= set(blocked):
        raise Invalid(f'{path} is a box with rotation not blocked (blocked_dofs = "{blocked}"): '
                      f'a box must have X, Y and Z blocked (boxes are walls; only spheres rotate) '
                      f'- set fixed = true or add "XYZ" to blocked_dofs',
                      join(path, "blocked_dofs"), join(path, "fixed"))
    return Body(**{**v, "blocked_dofs": blocked, "fixed": blocked == DOFS})


NUMERICS = Table(
    "numerics",
    title="[numerics]",
    doc="Give exactly one of `dt` and `dt_factor`.",
    exactly_one=(("dt", "dt_factor"),),
    entries=(
        Key("dt", FLOAT, default=None, check=Interval(MIN_DT, MAX_DT), unit="s",
            doc="Fixed time step (1e-15 s to 1000 s)."),
        Key("dt_factor", FLOAT, default=None, check=Interval(0, 10, lo_open=True),
            doc="Time step as a fraction of the elastic critical step, the P-wave step "
                "min_spheres R / sqrt(E / rho) (YADE `PWaveTimeStep`, yade-formulas §5); with "
                'timestepper = "global_stiffness" it is the stepper\'s safety coefficient '
                "(YADE `timestepSafetyCoefficient`)."),
        Key("timestepper", STRING, default="fixed", check=Choice(("fixed", "global_stiffness")),
            doc='"fixed": one dt for the whole run; "global_stiffness": YADE '
                "`GlobalStiffnessTimeStepper` recomputes dt from the contact stiffnesses every "
                "step (requires dt_factor)."),
        Key("damping", FLOAT, default=0.0, check=Interval(0, 1, hi_open=True),
            doc="Cundall non-viscous damping coefficient (YADE `NewtonIntegrator.damping`, whose "
                "own default 0.2 is not used)."),
        Key("damp_gravity", BOOL, default=True,
            doc="Whether damping also acts on gravity (YADE `NewtonIntegrator.dampGravity`)."),
        Key("gravity", VEC3, default=(0.0, 0.0, 0.0), unit="m/s^2", doc="Gravity vector."),
        Key("skin", FLOAT, default=0.5, check=Interval(0, 10, lo_open=True),
            doc="Verlet skin as a fraction of the smallest sphere radius (YADE "
                "`InsertionSortCollider.verletDist = -skin`); affects speed, not physics."),
    ),
    build=lambda values, path: _build_numerics(values, path),
)


def _build_numerics(v: dict, path: str) -> Numerics:
    if v["timestepper"] == "global_stiffness" and v["dt_factor"] is None:
        raise Invalid(f'{join(path, "timestepper")} = "global_stiffness" requires '
                      f"{join(path, 'dt_factor')} (the stepper's safety coefficient) instead of "
                      f"{join(path, 'dt')}", join(path, "timestepper"), join(path, "dt"))
    return Numerics(**v)


RUN = Table(
    "run",
    title="[run]",
    doc="Give exactly one of `duration` and `steps`. Step 0 and the last step are always "
        "recorded.",
    exactly_one=(("duration", "steps"),),
    entries=(
        Key("duration", FLOAT, default=None, check=_positive(), unit="s",
            doc="Simulated time to run."),
        Key("steps", INT, default=None, check=Interval(1, MAX_STEPS), doc="Number of time steps."),
        Key("record_every", INT, default=1, check=Interval(1),
            doc="Record every N steps."),
        Key("record_bodies", STRING_OR_BOOL, default="auto", check=Choice(("auto", True, False)),
            doc=f'Record per-body state; "auto": when the case has at most '
                f"{AUTO_RECORD_MAX_BODIES} bodies."),
        Key("timeout_s", FLOAT, default=3600.0, check=_positive(), unit="s",
            doc="Wall-clock limit per engine run."),
        Key("allow_initial_overlap", BOOL, default=False,
            doc="Allow listed bodies to overlap at the start (otherwise an overlap is an error)."),
    ),
    build=lambda values, path: RunSettings(**values),
)

MONITORS = Table(
    "monitors",
    title="[monitors]",
    required=False,
    doc="Stability monitors, applied by both engines; the whole table is optional.",
    entries=(
        Key("check_every", INT, default=100, check=Interval(1), doc="Check every N steps."),
        Key("max_overlap_fraction", FLOAT, default=0.5, check=Interval(0, 1, lo_open=True),
            doc="A contact overlap above this fraction of the smaller radius marks the run "
                "unstable."),
        Key("energy_growth_factor", FLOAT, default=1000.0, check=Interval(1, lo_open=True),
            doc="A kinetic energy above this factor times the reference energy marks the run "
                "unstable."),
    ),
    build=lambda values, path: Monitors(**values),
)

CONTACT = Table(
    "contact",
    title="[contact]",
    required=False,
    doc="The contact law of the whole case. `linear` (the default, and what a case without this "
        "table runs): YADE `Ip2_FrictMat_FrictMat_FrictPhys` + `Law2_ScGeom_FrictPhys_CundallStrack`. "
        "`hertz_mindlin`: YADE `Ip2_FrictMat_FrictMat_MindlinPhys` + `Law2_ScGeom_MindlinPhys_Mindlin` "
        "(refdem.laws.hertz_mindlin): Fn = kno un^1.5, kno = 4/3 E* sqrt(R*), tangent ks = kso "
        "sqrt(un), kso = 8 G* sqrt(R*), G* = 1 / ((2 - nu_1)/G_1 + (2 - nu_2)/G_2); materials give "
        "`poisson` instead of `stiffness_ratio`. Viscous damping (Hertz-Mindlin only): give "
        "`restitution` (and optionally `restitution_shear`) or `beta_n` (and optionally `beta_s`), "
        "not keys of both families.",
    entries=(
        Key("model", STRING, default="linear", check=Choice(CONTACT_MODELS),
            doc="The contact law."),
        Key("restitution", FLOAT, default=None, check=Interval(0.05, 1),
            doc="Normal coefficient of restitution e_n (YADE `en`): beta_n from Thornton et al. "
                "(2013) Eq. B6-B7, the Hertz no-slip fit (0.05 <= e_n, where the fit is smooth)."),
        Key("restitution_shear", FLOAT, default=None, check=Interval(0.05, 1),
            doc="Shear coefficient of restitution e_s (YADE `es`), the same conversion to beta_s; "
                "default e_n."),
        Key("beta_n", FLOAT, default=None, check=Interval(0, 10),
            doc="Normal viscous damping ratio: c_n = 2 beta_n sqrt(m kn) with the tangent kn and "
                "the reduced mass m (the dynamic body's mass against a fixed one; YADE `betan`)."),
        Key("beta_s", FLOAT, default=None, check=Interval(0, 10),
            doc="Shear viscous damping ratio, c_s = 2 beta_s sqrt(m ks) (YADE `betas`); default "
                "beta_n."),
    ),
    build=lambda values, path: _build_contact(values, path),
)

_DAMPING_FAMILIES = (("restitution", "restitution_shear"), ("beta_n", "beta_s"))


def _build_contact(v: dict, path: str) -> Contact:
    given = [k for family in _DAMPING_FAMILIES for k in family if v[k] is not None]
    if v["model"] == "linear" and given:
        where = join(path, given[0])
        raise Invalid(f'{where} is not allowed with {join(path, "model")} = "linear" (viscous '
                      f'damping belongs to model = "hertz_mindlin"; the linear law uses '
                      f"numerics.damping)", where)
    families = [f for f in _DAMPING_FAMILIES if any(v[k] is not None for k in f)]
    if len(families) > 1:
        paths = [join(path, k) for k in given]
        raise Invalid(f"{' and '.join(paths)} mix the two damping families (allowed: "
                      f"restitution / restitution_shear, or beta_n / beta_s)", *paths)
    return Contact(**v)
