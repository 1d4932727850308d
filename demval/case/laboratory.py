"""The laboratory kinds ``triaxial`` and ``biaxial``: a generated sample loaded by servo walls.

A laboratory case has no ``[[bodies]]``: its sample (``[sample]``) is a random cloud of spheres
in a box of six walls, and its ``[[stages]]`` drive the walls in order, as YADE's
``TriaxialStressController`` (TSC, yade-formulas §7.1) with its attributes changed between stages.
The loading axis is y. Everything in the file is **compression positive**: a stress goal is a
compressive stress, a positive strain rate shortens the axis, ``axial_strain`` is the shortening
-ln(L_y / L_y0) since the start of the run; the engines convert to TSC's tension-positive goals.

* ``triaxial``: 3D, six active walls; ``sample.box = [w, h, d]``; every stage controls x, y, z.
* ``biaxial``: 2D, spheres with blocked DOFs ``zXY`` in the plane z = 0, four active x / y walls,
  the two z walls idle at z = +-depth/2 with depth = 1 m (stresses are forces per unit length,
  N/m, yade-formulas §7.5); ``sample.box = [w, h]``; stages control x and y only.

``run.steps`` / ``run.duration`` are refused (the stages' stop rules set the run length) and
``numerics`` gains ``stress_update_every`` (TSC ``computeStressStrainInterval`` =
``stiffnessUpdateInterval``). Preparation stages (``prepare = true``) come first and build the
packing that the other stages share.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from demval.contract.protocol import (DEFAULT_MAX_STEPS, MULTIPLIER_RANGE, PREPARATION_DT_FACTOR_MAX,
                                      SERVO_DEFAULTS)

from .errors import Invalid
from .kinds import Kind, register_kind
from .model import NUMERICS, RUN
from .schema import (BOOL, FLOAT, INT, STRING, Choice, Interval, Key, Pattern, Refused, Rows,
                     Table, TableList, Vectors, fmt_number, index, join, show)

if TYPE_CHECKING:  # pragma: no cover
    from .model import Case

__all__ = ["Sample", "AxisControl", "StopRule", "Stage", "SAMPLE", "STAGE", "STOP", "STAGES",
           "LAB_KINDS", "BIAXIAL_DEPTH", "SIEVE_SUM_TOL", "WALL_COUNT", "AXES"]

#: Depth of the biaxial sample [m]: the idle z walls stand at z = +-BIAXIAL_DEPTH / 2.
BIAXIAL_DEPTH = 1.0
#: The sieve's volume fractions must sum to 1 within this.
SIEVE_SUM_TOL = 1e-9
#: Walls around a laboratory sample (TSC order: left, right, bottom, top, back, front).
WALL_COUNT = 6
#: Controlled axes of each laboratory kind.
AXES = {"triaxial": ("x", "y", "z"), "biaxial": ("x", "y")}
LAB_KINDS = tuple(AXES)

_POSITIVE = Interval(0, lo_open=True)
_FRACTION = Interval(0, 1, hi_open=True)
_MULTIPLIER = Interval(*MULTIPLIER_RANGE, lo_open=True)

#: Stage keys every laboratory kind shares (one definition, used by the shear kind too).
FRICTION_CHANGE = Key("friction_deg", FLOAT, default=None, check=Interval(0, 90, hi_open=True),
                      unit="deg",
                      doc="Friction angle set at the stage start on the sample material and every live "
                          "contact (YADE `setContactFriction`); absent: unchanged.")
RECORD_EVERY = Key("record_every", INT, default=100, check=Interval(1),
                   doc="Record every N steps (and the first and last step of the stage).")
PREPARATION_DT_FACTOR = Key(
    "dt_factor", FLOAT, default=None, check=Interval(0, PREPARATION_DT_FACTOR_MAX, lo_open=True),
    doc="A preparation stage only (prepare = true, no cohesion, the global-stiffness time "
        "stepper): the stepper's safety coefficient while the stage runs, in place of "
        "numerics.dt_factor. At 1 the step is YADE's own estimate of the critical step of the "
        "contact springs (every stiffness counted; without friction the shear springs carry no "
        "force at all); measured stable limit between 1.25 and 1.6, with and without friction. "
        "With friction the packing is another one: triaxial-loose's peak friction angle fell by "
        "2 deg at 1 (docs/preparation.md). Only refdem runs preparation stages; absent: "
        "numerics.dt_factor.")
PREPARATION_MOMENT_LAW = Key(
    "moment_law", BOOL, default=None,
    doc="false: a preparation stage without shear forces (prepare = true, friction 0, no cohesion) "
        "runs without the materials' rolling and twisting moments. No shear force and no normal "
        "force turns a sphere there, so no relative rotation arises and the moment law adds "
        "nothing (docs/preparation.md); its stiffness only shortens the time step. The loading "
        "gives the packing's contacts the moment law's physics of a new contact. Every "
        "preparation stage of the case must then say false; only refdem runs them. Absent (or "
        "true): the materials' moment law.")


# ----------------------------------------------------------------------------------------------
# Dataclasses


class SizeDistribution:
    """The radius distribution of a generated sample: ``radius`` with ``radius_spread``, or a ``sieve``."""

    radius: float | None
    radius_spread: float | None
    sieve: tuple[tuple[float, float], ...] | None

    @property
    def radius_range(self) -> tuple[float, float]:
        """Smallest and largest possible radius [m]."""
        if self.sieve is not None:
            radii = [r for r, _ in self.sieve]
            return min(radii), max(radii)
        return self.radius * (1.0 - self.radius_spread), self.radius * (1.0 + self.radius_spread)


@dataclass(frozen=True)
class Sample(SizeDistribution):
    """The generated sample: sphere sizes, initial wall box, materials.

    Exactly one of ``radius`` (with ``radius_spread``) and ``sieve`` is set, the other None.

    Attributes
    ----------
    count : int
        Number of spheres.
    file : str or None
        A packing to start from instead of a random cloud (path as written, relative to the case
        file): a demval packing or results file (``.h5``/``.hdf5``: its final state, walls,
        spheres and contacts) or a text file of ``x y z r`` rows (YADE's ``export.text``); read by
        :func:`demval.lab.sample_state`. None: a random cloud.
    radius : float or None
        Mean radius [m]; radii are uniform in ``radius (1 -+ radius_spread)``.
    radius_spread : float or None
        Relative half-width of the radius distribution, 0 <= s < 1 (None with a sieve).
    sieve : tuple of (radius [m], volume fraction) or None
        Discrete size classes; the fractions are > 0 and sum to 1.
    box : (3,) floats (triaxial), (2,) floats (biaxial), or None
        Initial inner size of the wall box [m]: (w, h, d) or (w, h); the biaxial depth is
        :data:`BIAXIAL_DEPTH`. None for an ``.h5`` sample file, whose walls come with it, and in
        a periodic cell.
    boundary : {None, "periodic"}
        None: the six walls (``boundary = "walls"``, the default, is stored as None so that a
        walled case keeps its dict and hash); ``"periodic"``: a periodic cell, no walls
        (:data:`PERIODIC_REFUSED`, :func:`check_periodic_stages`).
    material, wall_material : str
        Keys of ``Case.materials`` for the spheres and the six walls.
    wall_thickness : float
        Wall thickness [m] (TSC ``thickness``: 2 x the wall half size along its normal).
    disc_mass : bool
        Biaxial only: mass and inertia of discs of unit thickness (m = rho pi r^2,
        I_z = m r^2 / 2) instead of spheres.
    """

    count: int
    radius: float | None
    radius_spread: float | None
    sieve: tuple[tuple[float, float], ...] | None
    box: tuple[float, ...] | None
    material: str
    wall_material: str
    wall_thickness: float
    disc_mass: bool
    file: str | None = None
    boundary: str | None = None

    @property
    def periodic(self) -> bool:
        """``boundary = "periodic"``: the sample fills a periodic cell (no walls; None is walls)."""
        return self.boundary == "periodic"


@dataclass(frozen=True)
class AxisControl:
    """How a stage drives one axis (compression positive).

    Attributes
    ----------
    kind : {"stress", "strain_rate"}
        ``"stress"``: the walls servo to a compressive stress ``value`` [Pa; biaxial N/m];
        ``"strain_rate"``: the walls move at the shortening rate ``value`` [1/s]
        (positive compresses, negative extends).
    value : float
    """

    kind: str
    value: float

    def to_dict(self) -> dict:
        """As written in the case file: ``{"stress": 1e4}``."""
        return {self.kind: self.value}


@dataclass(frozen=True)
class StopRule:
    """When a stage ends: at the first rule that holds, and at ``max_steps`` in any case.

    Attributes
    ----------
    max_steps : int
        Upper bound on the stage length (ends it "ok" with a note).
    steps : int or None
        Exactly this many steps.
    axial_strain : float or None
        Strain_y (compression +, since the run start) >= this.
    unbalanced, stress_tolerance : float or None (both or neither)
        Unbalanced force <= ``unbalanced`` and every stress-controlled axis within
        ``stress_tolerance`` x |goal| of its goal, checked on stress-refresh steps.
    """

    max_steps: int
    steps: int | None
    axial_strain: float | None
    unbalanced: float | None
    stress_tolerance: float | None


@dataclass(frozen=True)
class Stage:
    """One loading stage: the TSC goals and parameters while it lasts.

    Attributes
    ----------
    name : str
    prepare : bool
        A preparation stage (they come first and build the packing the others share).
    x, y : AxisControl
    z : AxisControl or None
        None for the biaxial kind (idle z walls).
    method : {"walls", "growth"}
        Servo-controlled walls, or TSC internal compaction (radius growth, walls fixed).
    max_vel, stress_damping, strain_damping : float
        TSC ``max_vel`` [m/s], ``stressDamping``, ``strainDamping``.
    max_multiplier, final_max_multiplier : float
        TSC ``maxMultiplier``, ``finalMaxMultiplier`` (growth only).
    friction_deg : float or None
        Friction angle set at the stage start on the sample's material and every live contact
        (YADE ``setContactFriction``); None leaves it as it is.
    record_every : int
    stop : StopRule
    dt_factor : float or None
        The time stepper's safety coefficient in a preparation stage (None:
        ``numerics.dt_factor``; :func:`check_preparation_dt_factor`).
    moment_law : bool or None
        False: a frictionless preparation stage runs without the rolling and twisting moments
        (:func:`check_preparation_moment_law`); None (absent) or True: with the materials' law.
    """

    name: str
    prepare: bool
    x: AxisControl
    y: AxisControl
    z: AxisControl | None
    method: str
    max_vel: float
    stress_damping: float
    strain_damping: float
    max_multiplier: float
    final_max_multiplier: float
    friction_deg: float | None
    record_every: int
    stop: StopRule
    dt_factor: float | None = None
    moment_law: bool | None = None

    @property
    def axes(self) -> tuple[AxisControl | None, AxisControl | None, AxisControl | None]:
        """The controls of x, y, z (z None for biaxial)."""
        return (self.x, self.y, self.z)

    @property
    def control(self) -> tuple[tuple[str, float], ...]:
        """Per axis x, y, z: ``(kind, value)``, ``("idle", 0.0)`` for an uncontrolled axis
        (the ``control`` of a lab-job stage)."""
        return tuple((a.kind, a.value) if a is not None else ("idle", 0.0) for a in self.axes)


# ----------------------------------------------------------------------------------------------
# [sample]


#: file name endings of a demval packing / results file as a sample file (anything else is text)
HDF5_SUFFIXES = (".h5", ".hdf5")


def _build_sample_file(v: dict, path: str) -> Sample:
    """A sample read from a file: no size distribution; a wall box for a text file only."""
    if v["radius_spread"] is not None:
        where = join(path, "radius_spread")
        raise Invalid(f"{where} is not used with {join(path, 'file')} (the file gives the radii; remove it)",
                      where, join(path, "file"))
    hdf5 = v["file"].lower().endswith(HDF5_SUFFIXES)
    if hdf5 and v["box"] is not None:
        where = join(path, "box")
        raise Invalid(f"{where} is not used with the packing file {join(path, 'file')} = {show(v['file'])} (its "
                      "walls come with it; remove sample.box)", where)
    if not hdf5 and v["box"] is None:
        where = join(path, "box")
        raise Invalid(f"missing required key {where} (the wall box around the spheres of the text file "
                      f"{join(path, 'file')} = {show(v['file'])})", where)
    return Sample(**{**v, "wall_material": v["wall_material"] or v["material"]})


def build_sample(v: dict, path: str) -> Sample:
    """Size-distribution rules and the default wall material."""
    if v.get("boundary") == "periodic":
        return _build_periodic_sample(v, path)
    v = {**v, "boundary": None}
    if v["file"] is not None:
        return _build_sample_file(v, path)
    if v["box"] is None:
        where = join(path, "box")
        raise Invalid(f"missing required key {where} (the wall box the random cloud fills)", where)
    if v["sieve"] is not None:
        spread = v["radius_spread"]
        if spread not in (None, 0.0):
            where = join(path, "radius_spread")
            raise Invalid(f"{where} = {show(spread)} is not used with {join(path, 'sieve')} (the "
                          f"sieve gives the radii; remove it or set it to 0)", where)
        spread = None
        for i, (r, f) in enumerate(v["sieve"]):
            if not (r > 0 and f > 0):
                where = index(join(path, "sieve"), i)
                raise Invalid(f"{where} = {show([r, f])} is out of range (allowed [radius, "
                              f"volume fraction] with radius > 0 and volume fraction > 0)", where)
        total = math.fsum(f for _, f in v["sieve"])
        if not abs(total - 1.0) <= SIEVE_SUM_TOL:
            where = join(path, "sieve")
            raise Invalid(f"{where} volume fractions sum to {total:.12g} (allowed: they sum to 1 "
                          f"within {fmt_number(SIEVE_SUM_TOL)})", where)
    else:
        spread = 0.0 if v["radius_spread"] is None else v["radius_spread"]
    sample = Sample(**{**v, "radius_spread": spread,
                       "wall_material": v["wall_material"] or v["material"]})
    diameter = 2.0 * sample.radius_range[1]
    small = [s for s in sample.box if not s > diameter]
    if small:
        where = join(path, "box")
        raise Invalid(f"{where} = {show(list(sample.box))} is too small: every side must exceed "
                      f"the largest sphere diameter {diameter:g} m", where,
                      join(path, "radius"), join(path, "sieve"))
    return sample


#: the boundary of a laboratory sample: six walls, or a periodic cell (docs/periodic.md)
BOUNDARIES = ("walls", "periodic")
#: solid fraction of the random cloud in the periodic cell (the cell is the cube that holds it)
PERIODIC_CLOUD_FRACTION = 0.3
#: [sample] keys a periodic cell has no use for: {key: why}
PERIODIC_REFUSED = {
    "box": f"the cell is the cube that holds the random cloud at solid fraction {PERIODIC_CLOUD_FRACTION:g}",
    "file": "the periodic sample is a random cloud compacted in the cell",
    "sieve": "the periodic cloud draws radii from radius and radius_spread",
    "wall_material": "the cell has no walls (a sphere near a face touches the images of the spheres across it)",
    "wall_thickness": "the cell has no walls",
    "disc_mass": "the periodic cell is 3D (kind triaxial)",
}
#: the defaults that stand for "not given" among :data:`PERIODIC_REFUSED`
_WALL_DEFAULTS = {"wall_thickness": 0.01, "disc_mass": False}


def refuse_wall_keys(v: dict, path: str, refused: dict, defaults: dict) -> None:
    """Invalid for the first key of ``refused`` given in a periodic ``[sample]`` (file, field, why)."""
    for key, why in refused.items():
        if key in v and v[key] is not None and v[key] != defaults.get(key):
            where = join(path, key)
            raise Invalid(f'{where} is not used with {join(path, "boundary")} = "periodic" ({why}; remove it, or set '
                          f'boundary = "walls")', where, join(path, "boundary"))


def _build_periodic_sample(v: dict, path: str) -> Sample:
    refuse_wall_keys(v, path, PERIODIC_REFUSED, _WALL_DEFAULTS)
    if v["radius"] is None:
        where = join(path, "radius")
        raise Invalid(f'missing required key {where} (boundary = "periodic" draws radii uniform in radius '
                      "(1 -+ radius_spread))", where)
    spread = 0.0 if v["radius_spread"] is None else v["radius_spread"]
    return Sample(**{**v, "radius_spread": spread, "wall_material": None, "wall_thickness": None, "disc_mass": False,
                     "boundary": "periodic"})


SAMPLE = Table(
    "sample",
    title="[sample]",
    doc="The sample: a random cloud of `count` non-overlapping spheres inside the wall box, "
        "with seed `seed`, or spheres read from a file. Give exactly one of `radius` (with "
        "`radius_spread`), `sieve` and `file`.",
    exactly_one=(("radius", "sieve", "file"),),
    entries=(
        Key("count", INT, check=Interval(2, 1_000_000),
            doc="Number of spheres (with `file`: the number the file holds, checked)."),
        Key("file", STRING, default=None,
            doc="Start from the spheres of a file instead of a random cloud (path relative to the "
                "case file): a demval packing or results file (`.h5`, `.hdf5`: its final state, "
                "walls, spheres and live contacts; no `box`) or a text file of `x y z r` rows in "
                "metres (YADE's `export.text`, read as `ymport.text` does; `#` comments; `box` "
                "gives the walls). The case's materials apply; preparation stages, if any, run "
                "from this state. Spheres may not overlap by more than 5 % of the smaller radius "
                "nor stand out of the walls by more than 5 % of their radius."),
        Key("radius", FLOAT, default=None, check=_POSITIVE, unit="m",
            doc="Mean radius: radii uniform in radius (1 - radius_spread) .. radius "
                "(1 + radius_spread)."),
        Key("radius_spread", FLOAT, default=None, check=_FRACTION,
            doc="Relative half-width of the uniform radius distribution (with `radius`; "
                "default 0, i.e. equal spheres)."),
        Key("sieve", Rows(2, "[radius, volume fraction]"), default=None, unit="m, -",
            doc="Size classes as [radius, volume fraction] rows, radius > 0, fraction > 0, the "
                f"fractions summing to 1 within {fmt_number(SIEVE_SUM_TOL)}."),
        Key("box", Vectors(3, 2), default=None, unit="m",
            doc="Initial inner size of the wall box: [w, h, d] (triaxial) or [w, h] (biaxial, "
                f"depth {BIAXIAL_DEPTH:g} m); every side must exceed the largest diameter. "
                "Required, except with an `.h5` `file` (its walls come with it)."),
        Key("material", STRING, doc="Name of a `[materials.NAME]` table: the spheres."),
        Key("wall_material", STRING, default=None,
            doc="Name of a `[materials.NAME]` table: the six walls (default: `material`)."),
        Key("wall_thickness", FLOAT, default=0.01, check=_POSITIVE, unit="m",
            doc="Wall thickness (TSC `thickness`)."),
        Key("disc_mass", BOOL, default=False,
            doc="Biaxial only: masses of discs of unit thickness (m = rho pi r^2, "
                "I_z = m r^2 / 2) instead of spheres."),
        Key("boundary", STRING, default=None, check=Choice(BOUNDARIES),
            doc='"walls" (default): six servo-controlled walls; "periodic": a periodic cell '
                "(kind triaxial; YADE's O.periodic with PeriTriaxController, docs/periodic.md): no "
                "box, file, sieve or wall keys, one preparation stage (isotropic stresses) and one "
                "loading stage."),
    ),
    build=build_sample,
)


# ----------------------------------------------------------------------------------------------
# [[stages]]


#: Keys of an axis control, shared by the x, y and z tables of a stage.
_AXIS_ENTRIES = (
    Key("stress", FLOAT, default=None, check=_POSITIVE, unit="Pa",
        doc="Compressive stress goal (biaxial: N/m, force per unit length)."),
    Key("strain_rate", FLOAT, default=None, unit="1/s",
        doc="Shortening rate -d ln(L)/dt of the axis, compression positive; any finite value "
            "(negative extends, 0 brings the walls to rest)."),
)


def _axis_table(axis: str) -> Table:
    """``stages[i].<axis>``: ``{ stress = Pa }`` or ``{ strain_rate = 1/s }``; absent: None."""
    return Table(
        axis,
        title=f"[stages.{axis}]",
        required=False,
        nullable=True,
        doc="How a stage drives an axis, usually written inline (`y = { strain_rate = 0.1 }`): "
            "`stress` (servo-controlled walls, TSC stress mask bit set) or `strain_rate` "
            "(walls at a constant rate); exactly one of the two.",
        exactly_one=(("stress", "strain_rate"),),
        entries=_AXIS_ENTRIES,
        build=lambda v, path: (AxisControl("stress", v["stress"]) if v["stress"] is not None
                               else AxisControl("strain_rate", v["strain_rate"])),
    )


def check_stop_rules(v: dict, path: str, strain_rule: str, stressed: str) -> None:
    """The stop table of any laboratory stage: at least one of ``steps``, ``strain_rule`` and
    ``unbalanced``; ``unbalanced`` goes with ``stress_tolerance`` (``stressed`` says which stresses
    it judges); ``steps`` within ``max_steps``."""
    paired = ("unbalanced", "stress_tolerance")
    given = [k for k in paired if v[k] is not None]
    if len(given) == 1:
        other = next(k for k in paired if k != given[0])
        raise Invalid(f"{join(path, given[0])} requires {join(path, other)} (the rule is "
                      f"unbalanced force <= unbalanced and {stressed} within "
                      f"stress_tolerance of its goal)", join(path, given[0]), join(path, other))
    if all(v[k] is None for k in ("steps", strain_rule, "unbalanced")):
        raise Invalid(f"{path} has no stop rule (give at least one of {join(path, 'steps')}, "
                      f"{join(path, strain_rule)}, {join(path, 'unbalanced')} with "
                      f"{join(path, 'stress_tolerance')}; max_steps only bounds a stage)",
                      path)
    if v["steps"] is not None and v["steps"] > v["max_steps"]:
        raise Invalid(f"{join(path, 'steps')} = {v['steps']} exceeds {join(path, 'max_steps')} = "
                      f"{v['max_steps']} (the stage would always end at max_steps)",
                      join(path, "steps"), join(path, "max_steps"))


def _build_stop(v: dict, path: str) -> StopRule:
    check_stop_rules(v, path, "axial_strain", "every stressed axis")
    return StopRule(**v)


STOP = Table(
    "stop",
    title="[stages.stop]",
    required=False,
    doc="When the stage ends: at the first rule that holds; `max_steps` always applies. Give "
        "at least one of `steps`, `axial_strain`, `unbalanced` (with `stress_tolerance`).",
    entries=(
        Key("max_steps", INT, default=DEFAULT_MAX_STEPS, check=Interval(1, 10**9),
            doc="Upper bound on the stage length; reaching it ends the stage (status ok, "
                "with a note)."),
        Key("steps", INT, default=None, check=Interval(1, 10**9),
            doc="End after exactly this many steps in the stage (at most max_steps)."),
        Key("axial_strain", FLOAT, default=None, check=Interval(0, 1, lo_open=True, hi_open=True),
            doc="End when strain_y = -ln(h / h0) (compression +, since the start of the run) "
                "reaches this."),
        Key("unbalanced", FLOAT, default=None, check=_POSITIVE,
            doc="End when YADE's unbalanced force is at most this and every stress-controlled "
                "axis is within stress_tolerance (checked on stress-refresh steps); requires "
                "stress_tolerance."),
        Key("stress_tolerance", FLOAT, default=None, check=_POSITIVE,
            doc="Relative tolerance |sigma - goal| <= stress_tolerance |goal| of the "
                "unbalanced rule; requires unbalanced."),
    ),
    build=lambda v, path: _build_stop(v, path),
)


def _build_stage(v: dict, path: str) -> Stage:
    """x and y present; growth only with stresses; final multiplier within the first."""
    for axis in ("x", "y"):
        if v[axis] is None:
            where = join(path, axis)
            raise Invalid(f"missing required key {where} (allowed {{ stress = Pa }} with "
                          f"stress > 0, or {{ strain_rate = 1/s }})", where)
    if v["method"] == "growth":
        rated = [a for a in ("x", "y", "z") if v[a] is not None and v[a].kind != "stress"]
        if rated:
            raise Invalid(f'{join(path, "method")} = "growth" requires a stress on every axis '
                          f"({', '.join(join(path, a) for a in rated)} is a strain_rate; radius "
                          "growth servoes the mean stress, the walls stay fixed)",
                          join(path, "method"), *(join(path, a) for a in rated))
    if v["final_max_multiplier"] > v["max_multiplier"]:
        raise Invalid(f"{join(path, 'final_max_multiplier')} = {show(v['final_max_multiplier'])} "
                      f"exceeds {join(path, 'max_multiplier')} = {show(v['max_multiplier'])} "
                      "(allowed 1 < final_max_multiplier <= max_multiplier)",
                      join(path, "final_max_multiplier"), join(path, "max_multiplier"))
    return Stage(**v)


STAGE = Table(
    "stage",
    title="[[stages]]",
    doc="The stages, run in order; at least one. `x` and `y` are required; `z` is required "
        "for kind triaxial and not allowed for kind biaxial (idle z walls). A stage's goals, "
        "masks and friction take effect at the step after the previous stage ended; the "
        "servo's memory (wall velocities, stiffnesses) carries over. Preparation stages "
        "(`prepare = true`) come first, and at least one other stage follows them. Defaults "
        "are TSC's.",
    entries=(
        Key("name", STRING, check=Pattern(r"^[a-z0-9][a-z0-9_-]{0,31}$",
                                          "lower-case letters, digits, '_', '-', starting with "
                                          "a letter or digit, at most 32 characters"),
            doc="Stage name, unique in the case."),
        Key("prepare", BOOL, default=False,
            doc="A preparation stage: the preparation stages build the packing once, shared by "
                "the stages that follow."),
        _axis_table("x"),
        _axis_table("y"),
        _axis_table("z"),
        Key("method", STRING, default="walls", check=Choice(("walls", "growth")),
            doc='"walls": servo-controlled walls; "growth": TSC internal compaction (radii '
                "grow, walls fixed; every axis must be a stress)."),
        Key("max_vel", FLOAT, default=SERVO_DEFAULTS.max_vel, check=_POSITIVE, unit="m/s",
            doc="TSC `max_vel`: wall speed limit per step, scaled per axis by 3 L_i/(w+h+d)."),
        Key("stress_damping", FLOAT, default=SERVO_DEFAULTS.stress_damping, check=_FRACTION,
            doc="TSC `stressDamping`."),
        Key("strain_damping", FLOAT, default=SERVO_DEFAULTS.strain_damping, check=_FRACTION,
            doc="TSC `strainDamping`: strain-rate walls approach their speed like "
                "strain_damping^n."),
        Key("max_multiplier", FLOAT, default=SERVO_DEFAULTS.max_multiplier, check=_MULTIPLIER,
            doc="TSC `maxMultiplier`: largest radius factor per growth step (growth only)."),
        Key("final_max_multiplier", FLOAT, default=SERVO_DEFAULTS.final_max_multiplier,
            check=_MULTIPLIER,
            doc="TSC `finalMaxMultiplier`, used once the mean stress has reached the goal "
                "(growth only); at most max_multiplier."),
        FRICTION_CHANGE,
        RECORD_EVERY,
        STOP,
        PREPARATION_DT_FACTOR,
        PREPARATION_MOMENT_LAW,
    ),
    build=lambda v, path: _build_stage(v, path),
)

STAGES = TableList("stages", STAGE, title="[[stages]]")


# ----------------------------------------------------------------------------------------------
# Rules on the whole case


def check_sample_materials(case: "Case", keys=("material", "wall_material")) -> None:
    """The sample's material keys (``sample.material``, ``sample.wall_material``) name materials."""
    if getattr(case.sample, "periodic", False):
        keys = ("material",)
    for key in keys:
        name = getattr(case.sample, key)
        if name not in case.materials:
            where = join("sample", key)
            raise Invalid(f"{where} = {show(name)} names no material (allowed: "
                          f"{', '.join(case.materials)})", where)


def check_sample_kind(case: "Case") -> None:
    """The box has one side per axis of the kind; disc masses only in 2D."""
    n = len(AXES[case.kind])
    box = case.sample.box
    if box is not None and len(box) != n:
        what = ("3 numbers [w, h, d]" if n == 3 else
                f"2 numbers [w, h] (the depth is {BIAXIAL_DEPTH:g} m)")
        raise Invalid(f"sample.box = {show(list(box))} has the wrong length for kind "
                      f'"{case.kind}": expected {what}', "sample.box")
    if case.sample.disc_mass and case.kind != "biaxial":
        raise Invalid(f'sample.disc_mass = true is for kind "biaxial" only (kind '
                      f'"{case.kind}" has sphere masses)', "sample.disc_mass")


def check_stage_axes(case: "Case") -> None:
    """Triaxial stages control x, y, z; biaxial stages x and y, never z."""
    for i, stage in enumerate(case.stages):
        where = join(index("stages", i), "z")
        if case.kind == "triaxial" and stage.z is None:
            raise Invalid(f'missing required key {where} (kind "triaxial" controls x, y and z: '
                          "allowed { stress = Pa } with stress > 0, or { strain_rate = 1/s })",
                          where)
        if case.kind == "biaxial" and stage.z is not None:
            raise Invalid(f'{where} is not allowed for kind "biaxial" (its z walls are idle at '
                          f"z = +-{BIAXIAL_DEPTH / 2:g} m; control x and y only)", where)


def check_stage_order(case: "Case") -> None:
    """Unique names; preparation stages first, then at least one other stage."""
    seen: dict[str, int] = {}
    for i, stage in enumerate(case.stages):
        if stage.name in seen:
            first, again = index("stages", seen[stage.name]), index("stages", i)
            raise Invalid(f"{join(again, 'name')} = {show(stage.name)} repeats "
                          f"{join(first, 'name')} (stage names must be unique)",
                          join(again, "name"), join(first, "name"))
        seen[stage.name] = i
    flags = [s.prepare for s in case.stages]
    for i in range(1, len(flags)):
        if flags[i] and not flags[i - 1]:
            where = join(index("stages", i), "prepare")
            raise Invalid(f"{where} = true follows the non-preparation stage "
                          f"{index('stages', i - 1)} (preparation stages must come first)", where)
    if all(flags):
        raise Invalid(f"every stage is a preparation stage (prepare = true); at least one "
                      f"non-preparation stage must follow them (stages[{len(flags) - 1}] is "
                      "the last)", "stages")


#: the wall servo's stage keys (TSC), which a periodic cell has no use for, and their defaults
_SERVO_KEYS = {"max_vel": SERVO_DEFAULTS.max_vel, "stress_damping": SERVO_DEFAULTS.stress_damping,
               "strain_damping": SERVO_DEFAULTS.strain_damping, "max_multiplier": SERVO_DEFAULTS.max_multiplier,
               "final_max_multiplier": SERVO_DEFAULTS.final_max_multiplier}


def refuse_in_cell(where: str, why: str, *also: str) -> Invalid:
    return Invalid(f'{where} is not used with sample.boundary = "periodic" ({why}; remove it, or set '
                   'sample.boundary = "walls")', where, "sample.boundary", *also)


def check_periodic_stage_count(case: "Case") -> None:
    """One preparation stage, then one loading stage (a periodic run starts each from a fresh cell)."""
    flags = [s.prepare for s in case.stages]
    if flags != [True, False]:
        raise Invalid(f'sample.boundary = "periodic" takes two stages, a preparation (prepare = true) and one '
                      f"loading stage; the case has {len(flags)} ({sum(flags)} preparation)", "stages",
                      "sample.boundary")


def check_periodic_stages(case: "Case") -> None:
    """A periodic triaxial (docs/periodic.md): the preparation compacts isotropically (the three
    axes at one stress) to the unbalanced rule; the loading drives y at a strain rate to
    ``stop.axial_strain`` with x and z at one confining stress. Wall-servo keys, radius
    growth (internal compaction), the global-stiffness stepper and the other stop rules are
    refused, naming the key."""
    if not getattr(case.sample, "periodic", False):
        return
    if case.kind != "triaxial":
        raise Invalid(f'sample.boundary = "periodic" is for kind "triaxial" (and "shear"); kind "{case.kind}" '
                      "has walls only", "sample.boundary")
    if case.numerics.timestepper != "fixed":
        raise refuse_in_cell("numerics.timestepper", 'the cell runs a fixed step: timestepper = "fixed"')
    if case.numerics.stress_update_every != 10:
        raise refuse_in_cell("numerics.stress_update_every", "the wall servo's refresh interval; the cell's "
                             "controller refreshes every step (PeriTriaxController globUpdate = 1, "
                             "demval.lab.CELL_GLOB_UPDATE)")
    check_periodic_stage_count(case)
    for i, stage in enumerate(case.stages):
        path = index("stages", i)
        for key, default in _SERVO_KEYS.items():
            if getattr(stage, key) != default:
                raise refuse_in_cell(join(path, key), "a wall-servo setting of TriaxialStressController; the cell "
                                     "is driven by PeriTriaxController")
        if stage.method != "walls":
            raise refuse_in_cell(join(path, "method"), "internal compaction grows radii between walls; the cell "
                                 "compacts by its own deformation")
        kinds = [a.kind for a in stage.axes]
        if stage.prepare:
            if kinds != ["stress"] * 3 or len({a.value for a in stage.axes}) != 1:
                raise Invalid(f"{path}: the periodic preparation is isotropic: x, y and z at one stress (allowed "
                              "{ stress = Pa } on every axis, the same value)", join(path, "x"), join(path, "y"),
                              join(path, "z"))
            for rule in ("steps", "axial_strain"):
                if getattr(stage.stop, rule) is not None:
                    raise refuse_in_cell(join(join(path, "stop"), rule), "the periodic preparation ends on its unbalanced "
                                         "rule (PeriTriaxController maxUnbalanced) or at max_steps")
            if stage.stop.unbalanced is None:
                where = join(join(path, "stop"), "unbalanced")
                raise Invalid(f"missing required key {where} (the periodic preparation ends when the unbalanced "
                              "force is at most this and the stresses are within stress_tolerance)", where)
            continue
        rated = [k for k, kind in enumerate(kinds) if kind == "strain_rate"]
        stresses = {stage.axes[k].value for k in range(3) if kinds[k] == "stress"}
        if rated != [1] or not stage.y.value > 0 or len(stresses) != 1:
            raise Invalid(f"{path}: the periodic loading drives y (the loading axis) at a strain rate > 0 "
                          "(compression) and x and z at one confining stress (allowed x = { stress = Pa }, "
                          "y = { strain_rate = 1/s }, z = { stress = Pa }, the two stresses equal)",
                          join(path, "x"), join(path, "y"), join(path, "z"))
        for rule in ("steps", "unbalanced"):
            if getattr(stage.stop, rule) is not None:
                raise refuse_in_cell(join(join(path, "stop"), rule), "the periodic loading ends at stop.axial_strain "
                                     "(the cell's log strain on the loaded axis) or at max_steps")
        if stage.stop.axial_strain is None:
            where = join(join(path, "stop"), "axial_strain")
            raise Invalid(f"missing required key {where} (the periodic loading ends at this shortening of the "
                          "loaded axis)", where)


def check_preparation_dt_factor(case: "Case") -> None:
    """A stage's ``dt_factor``: preparation stages only (refdem alone runs them), with the
    global-stiffness time stepper, and without cohesion (its stable limit is measured on the
    frictional and frictionless compactions only, docs/preparation.md)."""
    material = case.materials[case.sample.material]
    for i, stage in enumerate(case.stages):
        if stage.dt_factor is None:
            continue
        where = join(index("stages", i), "dt_factor")
        if not stage.prepare:
            raise Invalid(f"{where} is for preparation stages only (prepare = true): the other stages run on "
                          "both engines with numerics.dt_factor", where)
        if case.numerics.timestepper != "global_stiffness":
            raise Invalid(f"{where} needs numerics.timestepper = \"global_stiffness\" (it is the stepper's "
                          f"safety coefficient), not {show(case.numerics.timestepper)}", where, "numerics.timestepper")
        if material.cohesion is not None:
            raise Invalid(f"{where} is for a preparation without cohesion; the sample material "
                          f"{show(case.sample.material)} is cohesive (remove dt_factor)", where)


def stage_frictions(case: "Case") -> list[float]:
    """The sample material's friction angle [deg] in each stage, as the stages up to it set it."""
    phi, out = case.materials[case.sample.material].friction_deg, []
    for stage in case.stages:
        if stage.friction_deg is not None:
            phi = stage.friction_deg
        out.append(phi)
    return out


def check_preparation_moment_law(case: "Case") -> None:
    """``moment_law = false``: on preparation stages only (refdem alone runs them), on all of them
    (the preparation runs with one material table), in a case whose materials have a moment law
    and no cohesion, with six walls and a generated or text sample (no restart contacts whose
    moments would be dropped), each stage without friction (no shear force: the contacts'
    forces then pass through the sphere centres and nothing turns a sphere)."""
    off = [i for i, s in enumerate(case.stages) if s.moment_law is False]
    if not off:
        return
    first = join(index("stages", off[0]), "moment_law")
    for i in off:
        if not case.stages[i].prepare:
            where = join(index("stages", i), "moment_law")
            raise Invalid(f"{where} = false is for preparation stages only (prepare = true): the other stages run "
                          "on both engines with the materials' moment law", where)
    for i, stage in enumerate(case.stages):
        if stage.prepare and stage.moment_law is not False:
            where = join(index("stages", i), "moment_law")
            raise Invalid(f"{where} must be false as {first} is: the preparation runs with one moment law "
                          "(set moment_law = false on every preparation stage, or on none)", where, first)
    mats = case.materials.values()
    if not any(m.rolling is not None for m in mats):
        raise Invalid(f"{first} = false: no material has a rolling block, there is no moment law to leave out "
                      "(remove moment_law)", first)
    cohesive = [name for name, m in case.materials.items() if m.cohesion is not None]
    if cohesive:
        raise Invalid(f"{first} = false is for a preparation without shear forces; material {show(cohesive[0])} is "
                      "cohesive (remove moment_law)", first)
    if case.sample.periodic:
        raise Invalid(f"{first} = false is for the walled preparation; the periodic cell's does not read it "
                      "(remove moment_law)", first, "sample.boundary")
    if case.sample.file is not None and case.sample.file.lower().endswith(HDF5_SUFFIXES):
        raise Invalid(f"{first} = false starts from a cloud or a text sample; the sample file "
                      f"{show(case.sample.file)} brings contacts whose moments it would drop (remove moment_law)",
                      first, "sample.file")
    for i, phi in zip(off, (stage_frictions(case)[i] for i in off)):
        if phi != 0:
            where = join(index("stages", i), "moment_law")
            raise Invalid(f"{where} = false is for a frictionless preparation only; the stage compacts with friction "
                          f"{show(phi)} deg (set {join(index('stages', i), 'friction_deg')} = 0, or remove "
                          "moment_law)", where)


# ----------------------------------------------------------------------------------------------
# The kinds


def _refusals(kind: str) -> tuple:
    """The core entries a laboratory kind reads differently."""
    length = "its stages set the run length (use stages[i].stop)"
    run_entries = tuple(Refused(e.name, e.type, default=None, unit=e.unit, doc=e.doc,
                                kind=kind, why=length) if e.name in ("duration", "steps") else e
                        for e in RUN.entries)
    run = dataclasses.replace(
        RUN, entries=run_entries, exactly_one=(), required=False,
        doc="Optional for the laboratory kinds; `duration` and `steps` are refused (the stages "
            "set the run length).")
    numerics = dataclasses.replace(NUMERICS, entries=NUMERICS.entries + (
        Key("stress_update_every", INT, default=10, check=Interval(1),
            doc="Laboratory kinds: wall-servo refresh interval, TSC "
                "`computeStressStrainInterval` = `stiffnessUpdateInterval` (stresses, strains "
                "and wall stiffnesses are refreshed every N steps)."),))
    bodies = Refused("bodies", STRING, default=(), kind=kind,
                     why="the sample is generated from [sample] (remove the [[bodies]] tables)")
    return (bodies, numerics, run)


_LAB_CHECKS = (check_sample_materials, check_sample_kind, check_stage_axes, check_stage_order,
               check_periodic_stages, check_preparation_dt_factor, check_preparation_moment_law)

TRIAXIAL = register_kind(Kind(
    name="triaxial",
    doc="3D laboratory test: a generated sample in six servo-controlled walls (YADE "
        "TriaxialStressController), loaded in stages along y; compression positive.",
    sections=(SAMPLE, STAGES),
    replaces=_refusals("triaxial"),
    checks=_LAB_CHECKS,
))

BIAXIAL = register_kind(Kind(
    name="biaxial",
    doc="2D laboratory test: spheres in the plane z = 0 (blocked DOFs zXY), four active x / y "
        f"walls and two idle z walls {BIAXIAL_DEPTH:g} m apart (stresses in N/m), loaded in "
        "stages along y; compression positive.",
    sections=(SAMPLE, STAGES),
    replaces=_refusals("biaxial"),
    checks=_LAB_CHECKS,
))
