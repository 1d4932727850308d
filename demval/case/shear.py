"""The laboratory kind ``shear``: Duriez' simple-shear box (YADE ``SimpleShear``, seed Fig. 14).

A random cloud of spheres (``[sample]``) in a box of six plates, body ids in the laboratory order
left (x-), right (x+), bottom (y-), top (y+), back (z-), front (z+); shear along +x, normal along
y. The bottom and top plates have their own material (``plate_material``, frictional), the
lateral (left/right) and front/back plates ``wall_material``. The ``[[stages]]`` drive the top
plate as YADE's KinemSimpleShearBox engines (yade-formulas §7.4):

* ``control = "compression"``: KinemCTDEngine, the top plate moves down at ``speed`` until the
  normal stress F_top,y / S reaches ``normal_stress`` (S = inner length x inner width), then stops
  (and moves again whenever the stress falls below it);
* ``control = "cnl"``: KinemCNLEngine, shear at ``shear_speed`` under the constant normal load
  measured at the first step of the stage (servo ``wall_damping``, ``max_vel``);
* ``control = "cnd"``: KinemCNDEngine, shear at ``shear_speed`` at constant height.

The lateral plates follow the top plate's shear and tilt so that they stay straight lines
between the bottom and the top plate. ``sample.box = [length, height, width]`` is the inner box
of the cloud before the compression; the compression shortens the height. Compression positive
throughout; ``shear_strain`` = u / h0 with u the top plate's x displacement and h0 the height at
the start of the run. ``run.steps`` / ``run.duration`` are refused (the stages set the length).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

from demval.contract.protocol import (DEFAULT_MAX_STEPS, SHEAR_CONTROL_NEEDS, SHEAR_SERVO_DEFAULTS,
                                      SHEAR_STOP_RULES)

from .errors import Invalid
from .kinds import Kind, register_kind
from .laboratory import SAMPLE as _LAB_SAMPLE
from .laboratory import (BOUNDARIES, FRICTION_CHANGE, PREPARATION_DT_FACTOR, RECORD_EVERY, SizeDistribution,
                         build_sample, check_periodic_stage_count, check_preparation_dt_factor, check_sample_materials,
                         check_stage_order, check_stop_rules, refuse_in_cell, refuse_wall_keys)
from .model import RUN
from .schema import (BOOL, FLOAT, INT, STRING, Choice, Interval, Key, Pattern, Refused, Table,
                     TableList, Vector, index, join, show)

if TYPE_CHECKING:  # pragma: no cover
    from .model import Case

__all__ = ["ShearSample", "ShearStop", "ShearStage", "SHEAR_SAMPLE", "SHEAR_STAGES",
           "SHEAR_CONTROLS", "SHEAR"]

#: the stage controls: normal compression, shear under constant normal load / constant height
SHEAR_CONTROLS = ("compression", "cnl", "cnd")

_POSITIVE = Interval(0, lo_open=True)
_FRACTION = Interval(0, 1, hi_open=True)


@dataclass(frozen=True)
class ShearSample(SizeDistribution):
    """The generated shear-box sample (exactly one of ``radius`` and ``sieve`` is set).

    Attributes
    ----------
    count : int
    radius, radius_spread : float or None
        Mean radius [m] and relative half-width of the uniform distribution.
    sieve : tuple of (radius [m], volume fraction) or None
    box : (3,) floats
        Initial inner box (length along x, height along y, width along z) [m].
    material, plate_material, wall_material : str
        Materials of the spheres, of the bottom and top plates, of the four other plates.
    wall_thickness : float
        Thickness of every plate [m] (SimpleShear ``thickness``).
    """

    count: int
    radius: float | None
    radius_spread: float | None
    sieve: tuple[tuple[float, float], ...] | None
    box: tuple[float, float, float]
    material: str
    plate_material: str
    wall_material: str
    wall_thickness: float
    boundary: str | None = None

    @property
    def periodic(self) -> bool:
        """``boundary = "periodic"``: simple shear of a periodic cell (no plates; None is the box)."""
        return self.boundary == "periodic"


@dataclass(frozen=True)
class ShearStop:
    """When a stage ends: the first rule that holds, ``max_steps`` in any case.

    ``steps``: that many steps in the stage; ``shear_strain``: u / h0 >= value (shear stages);
    ``unbalanced`` with ``stress_tolerance`` (compression stages): unbalanced force <= value and
    |sigma_n - normal_stress| <= tolerance x normal_stress, checked after every step.
    """

    max_steps: int
    steps: int | None
    shear_strain: float | None
    unbalanced: float | None
    stress_tolerance: float | None


@dataclass(frozen=True)
class ShearStage:
    """One stage of the shear box (see the module docstring for the controls)."""

    name: str
    prepare: bool
    control: str
    normal_stress: float | None
    speed: float | None
    shear_speed: float | None
    max_vel: float
    wall_damping: float
    friction_deg: float | None
    record_every: int
    stop: ShearStop
    dt_factor: float | None = None


#: [sample] keys of the shear box a periodic cell has no use for: {key: why}
PERIODIC_SHEAR_REFUSED = {
    "box": "the cell is the cube that holds the random cloud (demval.lab.periodic_preparation)",
    "sieve": "the periodic cloud draws radii from radius and radius_spread",
    "plate_material": "the cell has no plates: the shear is the cell's velocity gradient L_xy",
    "wall_material": "the cell has no plates",
    "wall_thickness": "the cell has no plates",
}


def _build_shear_sample(v: dict, path: str) -> ShearSample:
    """The size-distribution rules of the laboratory sample, plus the plate materials."""
    if v["boundary"] == "periodic":
        refuse_wall_keys(v, path, PERIODIC_SHEAR_REFUSED, {"wall_thickness": 0.001})
        checked = build_sample({**{k: v[k] for k in ("count", "radius", "radius_spread", "sieve", "material")},
                                "box": None, "file": None, "wall_material": None, "wall_thickness": 0.01,
                                "disc_mass": False, "boundary": "periodic"}, path)
        return ShearSample(count=checked.count, radius=checked.radius, radius_spread=checked.radius_spread,
                           sieve=None, box=None, material=checked.material, plate_material=None, wall_material=None,
                           wall_thickness=None, boundary="periodic")
    if v["box"] is None:
        where = join(path, "box")
        raise Invalid(f"missing required key {where} (the inner box of the cloud: [length, height, width])", where)
    lab = {k: v[k] for k in ("count", "radius", "radius_spread", "sieve", "box", "material",
                             "wall_thickness")}
    checked = build_sample({**lab, "wall_material": None, "disc_mass": False, "file": None}, path)
    return ShearSample(
        count=checked.count, radius=checked.radius, radius_spread=checked.radius_spread,
        sieve=checked.sieve, box=tuple(checked.box), material=checked.material,
        plate_material=v["plate_material"] or v["material"],
        wall_material=v["wall_material"] or v["material"], wall_thickness=checked.wall_thickness)


def _lab_key(name: str) -> Key:
    return next(e for e in _LAB_SAMPLE.entries if e.name == name)


SHEAR_SAMPLE = Table(
    "sample",
    title="[sample]",
    doc="The generated shear-box sample: a random cloud of `count` non-overlapping spheres in "
        "the initial box, with seed `seed`. Give exactly one of `radius` (with `radius_spread`) "
        "and `sieve`.",
    exactly_one=(("radius", "sieve"),),
    entries=(
        _lab_key("count"), _lab_key("radius"), _lab_key("radius_spread"), _lab_key("sieve"),
        Key("box", Vector(3), default=None, unit="m",
            doc="Initial inner box [length (x), height (y), width (z)] of the cloud; the "
                "compression stage shortens the height. Every side must exceed the largest "
                "diameter. Required, except with boundary = \"periodic\"."),
        Key("material", STRING, doc="Name of a `[materials.NAME]` table: the spheres."),
        Key("plate_material", STRING, default=None,
            doc="Name of a `[materials.NAME]` table: the bottom and top plates (SimpleShear "
                "gives them the spheres' friction; default: `material`)."),
        Key("wall_material", STRING, default=None,
            doc="Name of a `[materials.NAME]` table: the left, right, back and front plates "
                "(SimpleShear makes them frictionless; default: `material`)."),
        Key("wall_thickness", FLOAT, default=0.001, check=_POSITIVE, unit="m",
            doc="Thickness of every plate (SimpleShear `thickness`)."),
        Key("boundary", STRING, default=None, check=Choice(BOUNDARIES),
            doc='"walls" (default): the box of six plates; "periodic": simple shear of a periodic cell '
                "(YADE's O.periodic, L_xy = shear_speed / h0, PeriTriaxController on y; docs/periodic.md): "
                "no box, sieve or plate keys, one compression stage (prepare = true) and one cnl stage."),
    ),
    build=_build_shear_sample,
)


def _build_shear_stop(v: dict, path: str) -> ShearStop:
    check_stop_rules(v, path, "shear_strain", "the normal stress")
    return ShearStop(**v)


SHEAR_STOP = Table(
    "stop",
    title="[stages.stop]",
    required=False,
    doc="When a shear-box stage ends: at the first rule that holds; `max_steps` always applies. "
        "Give at least one of `steps`, `shear_strain` (shear stages), `unbalanced` with "
        "`stress_tolerance` (compression stages).",
    entries=(
        Key("max_steps", INT, default=DEFAULT_MAX_STEPS, check=Interval(1, 10**9),
            doc="Upper bound on the stage length; reaching it ends the stage (status ok, with "
                "a note)."),
        Key("steps", INT, default=None, check=Interval(1, 10**9),
            doc="End after exactly this many steps in the stage (at most max_steps)."),
        Key("shear_strain", FLOAT, default=None, check=Interval(0, 1, lo_open=True),
            doc="Shear stages: end when u / h0 (top-plate x displacement over the height at "
                "the start of the run) reaches this."),
        Key("unbalanced", FLOAT, default=None, check=_POSITIVE,
            doc="Compression stages: end when YADE's unbalanced force is at most this and the "
                "normal stress is within stress_tolerance of its goal; requires "
                "stress_tolerance."),
        Key("stress_tolerance", FLOAT, default=None, check=_POSITIVE,
            doc="Relative tolerance |sigma_n - normal_stress| <= stress_tolerance normal_stress "
                "of the unbalanced rule; requires unbalanced."),
    ),
    build=lambda v, path: _build_shear_stop(v, path),
)

#: keys each control needs (the others must be absent)
_NEEDS = SHEAR_CONTROL_NEEDS
_RULES = SHEAR_STOP_RULES


def _build_shear_stage(v: dict, path: str) -> ShearStage:
    """Each control with its own keys and stop rules."""
    control = v["control"]
    for key in ("normal_stress", "speed", "shear_speed"):
        where = join(path, key)
        if key in _NEEDS[control] and v[key] is None:
            raise Invalid(f"missing required key {where} (a {control!r} stage needs "
                          f"{', '.join(_NEEDS[control])})", where)
        if key not in _NEEDS[control] and v[key] is not None:
            raise Invalid(f"{where} is not used by a {control!r} stage (it needs "
                          f"{', '.join(_NEEDS[control])}); remove it", where)
    stop = v["stop"]
    for rule in ("shear_strain", "unbalanced"):
        if getattr(stop, rule) is not None and rule not in _RULES[control]:
            where = join(join(path, "stop"), rule)
            raise Invalid(f"{where} is not a stop rule of a {control!r} stage (allowed: "
                          f"{', '.join(_RULES[control])}, max_steps)", where)
    return ShearStage(**v)


SHEAR_STAGE = Table(
    "stage",
    title="[[stages]]",
    doc="Shear-box stages, run in order: `compression` (KinemCTDEngine: top plate down at "
        "`speed` until `normal_stress`), `cnl` (KinemCNLEngine: shear at `shear_speed` under the "
        "normal load of the stage's first step) or `cnd` (KinemCNDEngine: shear at constant "
        "height). Preparation stages (`prepare = true`) come first and build the shared "
        "packing; at least one other stage follows. Defaults are YADE's.",
    entries=(
        Key("name", STRING, check=Pattern(r"^[a-z0-9][a-z0-9_-]{0,31}$",
                                          "lower-case letters, digits, '_', '-', starting with "
                                          "a letter or digit, at most 32 characters"),
            doc="Stage name, unique in the case."),
        Key("prepare", BOOL, default=False,
            doc="A preparation stage: builds the packing once, shared by the stages that "
                "follow."),
        Key("control", STRING, check=Choice(SHEAR_CONTROLS),
            doc='"compression" (KinemCTDEngine), "cnl" (constant normal load, KinemCNLEngine) '
                'or "cnd" (constant height, KinemCNDEngine).'),
        Key("normal_stress", FLOAT, default=None, check=_POSITIVE, unit="Pa",
            doc="Compression: the normal stress goal F_top,y / S (YADE targetSigma, in kPa "
                "there)."),
        Key("speed", FLOAT, default=None, check=_POSITIVE, unit="m/s",
            doc="Compression: speed of the top plate downwards (YADE compSpeed)."),
        Key("shear_speed", FLOAT, default=None, check=_POSITIVE, unit="m/s",
            doc="cnl / cnd: speed of the top plate along +x (YADE shearSpeed)."),
        Key("max_vel", FLOAT, default=SHEAR_SERVO_DEFAULTS.max_vel, check=_POSITIVE, unit="m/s",
            doc="cnl: cap on the normal servo's plate speed (YADE max_vel)."),
        Key("wall_damping", FLOAT, default=SHEAR_SERVO_DEFAULTS.wall_damping, check=_FRACTION,
            doc="cnl: the normal servo moves by (1 - wall_damping) of the stiffness estimate "
                "(YADE wallDamping)."),
        FRICTION_CHANGE,
        RECORD_EVERY,
        SHEAR_STOP,
        PREPARATION_DT_FACTOR,
    ),
    build=lambda v, path: _build_shear_stage(v, path),
)

SHEAR_STAGES = TableList("stages", SHEAR_STAGE, title="[[stages]]")


def check_shear_materials(case: "Case") -> None:
    """The sample's three material keys name materials."""
    check_sample_materials(case, ("material", "plate_material", "wall_material"))  # periodic: material only


def check_shear_after_compression(case: "Case") -> None:
    """A shear stage needs a compressed sample: some compression stage comes before it."""
    for i, stage in enumerate(case.stages):
        if stage.control == "compression":
            return
        where = join(index("stages", i), "control")
        raise Invalid(f"{where} = {show(stage.control)} comes before any compression stage "
                      '(the first stage must be control = "compression": the sample must be '
                      "loaded before it is sheared)", where)


def check_periodic_shear(case: "Case") -> None:
    """Simple shear of a periodic cell: a compression stage (prepare = true: the cell compacts
    isotropically to ``normal_stress``, each face at most at ``speed`` at the start), then a
    ``cnl`` stage (L_xy = shear_speed / h0 under that normal stress, to ``stop.shear_strain`` =
    F_xy); constant height (cnd), the normal servo's keys and the other stop rules are refused."""
    if not case.sample.periodic:
        return
    if case.numerics.timestepper != "fixed":
        raise refuse_in_cell("numerics.timestepper", 'the cell runs a fixed step: timestepper = "fixed"')
    check_periodic_stage_count(case)
    prep, shear = case.stages
    if prep.stop.steps is not None:
        raise refuse_in_cell("stages[0].stop.steps", "the periodic compaction ends on its unbalanced rule or at "
                             "max_steps")
    if prep.stop.unbalanced is None:
        raise Invalid("missing required key stages[0].stop.unbalanced (the periodic compaction ends when the "
                      "unbalanced force is at most this and the stresses are within stress_tolerance)",
                      "stages[0].stop.unbalanced")
    if shear.control != "cnl":
        raise refuse_in_cell("stages[1].control", f"{shear.control!r}: the cell shears under the constant normal "
                             'stress of its compaction, control = "cnl"')
    for key, default in (("max_vel", SHEAR_SERVO_DEFAULTS.max_vel), ("wall_damping", SHEAR_SERVO_DEFAULTS.wall_damping)):
        for i, stage in enumerate(case.stages):
            if getattr(stage, key) != default:
                raise refuse_in_cell(join(index("stages", i), key), "a setting of the top plate's normal servo; "
                                     "the cell's normal stress is PeriTriaxController's")
    if shear.stop.steps is not None:
        raise refuse_in_cell("stages[1].stop.steps", "the periodic shear ends at stop.shear_strain or max_steps")
    if shear.stop.shear_strain is None or not shear.stop.shear_strain <= 0.5:
        raise Invalid(f"stages[1].stop.shear_strain = {show(shear.stop.shear_strain)} is out of range for a periodic "
                      "cell (allowed 0 < shear_strain <= 0.5: the cell is not flipped)", "stages[1].stop.shear_strain")


def _refusals() -> tuple:
    length = "its stages set the run length (use stages[i].stop)"
    run_entries = tuple(Refused(e.name, e.type, default=None, unit=e.unit, doc=e.doc,
                                kind="shear", why=length) if e.name in ("duration", "steps")
                        else e for e in RUN.entries)
    run = dataclasses.replace(
        RUN, entries=run_entries, exactly_one=(), required=False,
        doc="Optional for the laboratory kinds; `duration` and `steps` are refused (the stages "
            "set the run length).")
    bodies = Refused("bodies", STRING, default=(), kind="shear",
                     why="the sample is generated from [sample] (remove the [[bodies]] tables)")
    return (bodies, run)


SHEAR = register_kind(Kind(
    name="shear",
    doc="Simple-shear box (YADE SimpleShear, KinemCTD/CNL/CND engines): a generated sample "
        "compressed along y to a normal stress, then sheared along +x under constant normal "
        "load or constant height; compression positive.",
    sections=(SHEAR_SAMPLE, SHEAR_STAGES),
    replaces=_refusals(),
    checks=(check_shear_materials, check_stage_order, check_shear_after_compression, check_periodic_shear,
            check_preparation_dt_factor),
))
