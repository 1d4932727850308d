"""Laboratory protocols: the lab dict, its stages and stop rules, friction changes, the stage loop.

A lab run is an ordinary resolved run plus ``extra["lab"]`` (the laboratory-test contract)::

    {"kind": "triaxial" | "biaxial",
     "walls": {"left": id, "right": id, "bottom": id, "top": id, "back": id, "front": id},
     "thickness": 0.01, "stress_update_every": 10,
     "stages": [{"name", "control": [[kind, value]] * 3, "method": "walls" | "growth",
                 "max_vel", "stress_damping", "strain_damping", "max_multiplier",
                 "final_max_multiplier", "friction_deg", "record_every", "dt_factor" (optional),
                 "stop": {"max_steps", "steps", "axial_strain", "unbalanced", "stress_tolerance"}}]}

:func:`parse_lab` turns it into a :class:`LabSpec` (or raises :class:`LabSpecError` naming the
field and the allowed range); :class:`LabRun` runs its stages on a simulation whose pipeline holds
a :class:`~refdem.lab.triaxial.TriaxialStressController`.

Stage loop (per step, after the step):

* stop rules, the first that holds ends the stage: ``steps`` (that many steps in the stage),
  ``axial_strain`` (compression-positive strain_y since the run start >= value, every step),
  ``unbalanced`` with ``stress_tolerance`` (unbalanced force <= u and every stress axis
  |sigma_i - goal_i| <= tol |goal_i|, with the recorded wall stresses, reason ``unbalanced``;
  evaluated only after a step
  in which the servo refreshed its stresses, i.e. whose ``iter = step - 1`` is a multiple of
  ``stress_update_every``, see :func:`is_refresh_step`), then ``max_steps`` (ends the stage "ok"
  with a note);
* records: the initial state (stage 0); in each stage its first step, every ``record_every``
  steps counted from the stage start, and its last step;
* a new stage takes effect from the next step: servo goals, masks and caps change, the friction is
  set (:func:`set_contact_friction`), the servo's memory carries over; a stage's ``dt_factor`` (a
  frictionless preparation, demval.case.laboratory) is the global-stiffness stepper's safety
  coefficient while it runs (:meth:`LabRun.set_stage_dt_factor`).
"""
from __future__ import annotations

import dataclasses
import json
import math
import numbers
import time as _time
from dataclasses import dataclass, field

import numpy as np

from demval.contract.protocol import DEFAULT_MAX_STEPS, MULTIPLIER_RANGE, PREPARATION_DT_FACTOR_MAX, SERVO_DEFAULTS
from refdem.lab.measures import LabMeasures, unbalanced_force
from refdem.lab.triaxial import WALL_AXIS, WALL_NAMES, TriaxialStressController, box_size
from refdem.monitors import Instability, SentinelEngine, StabilityMonitor
from refdem.recorders import elastic_energies, kinetic_energy
from refdem.runner import Outcome, Protocol, make_simulation
from refdem.timestep import GlobalStiffnessTimeStepper

KINDS = ("triaxial", "biaxial")
METHODS = ("walls", "growth")
CONTROL_KINDS = ("stress", "strain_rate", "idle")
AXES = "xyz"


class LabSpecError(ValueError):
    """A lab dict that cannot run; the message names the source, the field and what is allowed."""


# ------------------------------------------------------------------------------------------------
# the lab dict


@dataclass(frozen=True)
class StopRule:
    """When a stage ends (see the module docstring); ``max_steps`` always applies."""

    max_steps: int
    steps: int | None = None
    axial_strain: float | None = None
    unbalanced: float | None = None
    stress_tolerance: float | None = None


@dataclass(frozen=True)
class Stage:
    """One stage: per-axis control (x, y, z) as ``(kind, value)``, compression positive."""

    name: str
    control: tuple[tuple[str, float], tuple[str, float], tuple[str, float]]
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

    @property
    def stress_axes(self) -> np.ndarray:
        """(3,) bool, the stress-controlled axes."""
        return np.array([k == "stress" for k, _ in self.control])

    @property
    def goals(self) -> np.ndarray:
        """(3,) control values (Pa or 1/s, compression +; 0 on idle axes)."""
        return np.array([float(v) for _, v in self.control])


@dataclass(frozen=True)
class LabSpec:
    """A validated lab dict. ``walls`` (6,) body ids in TSC order (left, right, bottom, top, back, front)."""

    kind: str
    walls: tuple[int, ...]
    thickness: float
    stress_update_every: int
    stages: tuple[Stage, ...]


#: marker of a required key
REQUIRED = object()


class _Fields:
    """Reads one table of the lab dict, with errors naming ``source: lab.path.key``."""

    def __init__(self, d, path: str, source: str):
        self.path, self.source = path, source
        if not isinstance(d, dict):
            self.fail(f"must be a table (dict), got {type(d).__name__}")
        self.d = d
        self.used: set[str] = set()

    def fail(self, message: str, key: str | None = None):
        where = f"{self.path}.{key}" if key else self.path
        raise LabSpecError(f"{self.source}: {where}: {message}")

    def get(self, key: str, default=REQUIRED):
        """The value of ``key``; a missing (or null) key gives ``default`` or fails if it is REQUIRED."""
        self.used.add(key)
        value = self.d.get(key)
        if value is None:
            if default is REQUIRED:
                self.fail("is required", key)
            return default
        return value

    def number(self, key, default=REQUIRED, *, lo=None, hi=None, lo_open=False, hi_open=False):
        """A finite real in the given range (bounds open or closed) -> float."""
        value = self.get(key, default)
        if value is None:
            return None
        if not _is_real(value):
            self.fail(f"must be a finite number, got {value!r}", key)
        value = float(value)
        bad_lo = lo is not None and (value <= lo if lo_open else value < lo)
        bad_hi = hi is not None and (value >= hi if hi_open else value > hi)
        if bad_lo or bad_hi:
            self.fail(f"must be{_range_text(lo, hi, lo_open, hi_open)}, got {value!r}", key)
        return value

    def integer(self, key, default=REQUIRED, *, lo=1):
        """An integer >= lo -> int."""
        value = self.get(key, default)
        if value is None:
            return None
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < lo:
            self.fail(f"must be an integer >= {lo}, got {value!r}", key)
        return int(value)

    def finish(self) -> None:
        unknown = sorted(set(self.d) - self.used)
        if unknown:
            self.fail(f"unknown key(s) {', '.join(map(repr, unknown))} (allowed: {', '.join(sorted(self.used))})")


def _is_real(value) -> bool:
    """A finite real number (Python or NumPy), not a bool."""
    return (not isinstance(value, (bool, np.bool_)) and isinstance(value, numbers.Real)
            and math.isfinite(float(value)))


def _range_text(lo, hi, lo_open, hi_open) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " " + " and ".join(parts)


def _parse_control(raw, path: str, source: str, kind: str) -> tuple:
    if not isinstance(raw, (list, tuple)) or len(raw) != 3:
        raise LabSpecError(f"{source}: {path}: must list 3 entries [kind, value] for x, y, z, got {raw!r}")
    out = []
    for axis, entry in zip(AXES, raw):
        where = f"{source}: {path}[{AXES.index(axis)}] (axis {axis})"
        if not isinstance(entry, (list, tuple)) or len(entry) != 2 or entry[0] not in CONTROL_KINDS:
            raise LabSpecError(f"{where}: must be [kind, value] with kind one of {', '.join(CONTROL_KINDS)}, got {entry!r}")
        ctl, value = entry
        if not _is_real(value):
            raise LabSpecError(f"{where}: value must be a finite number, got {value!r}")
        if ctl == "stress" and not value > 0:
            raise LabSpecError(f"{where}: a stress goal must be > 0 Pa (compression positive), got {value!r}")
        if kind == "biaxial" and axis == "z":
            if ctl != "idle" or value != 0:
                raise LabSpecError(f"{where}: a biaxial test has idle z walls: must be ['idle', 0], got {entry!r}")
        elif ctl == "idle":
            raise LabSpecError(f"{where}: only the z axis of a biaxial test is idle; use 'stress' or 'strain_rate'")
        out.append((str(ctl), float(value)))
    return tuple(out)


def _parse_stop(raw, path: str, source: str) -> StopRule:
    f = _Fields(raw, path, source)
    rule = StopRule(
        max_steps=f.integer("max_steps", DEFAULT_MAX_STEPS),
        steps=f.integer("steps", None),
        axial_strain=f.number("axial_strain", None, lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        unbalanced=f.number("unbalanced", None, lo=0.0, lo_open=True),
        stress_tolerance=f.number("stress_tolerance", None, lo=0.0, lo_open=True),
    )
    f.finish()
    if (rule.unbalanced is None) != (rule.stress_tolerance is None):
        f.fail("'unbalanced' and 'stress_tolerance' must be given together (the equilibrium rule needs both)")
    return rule


def _parse_stage(raw, path: str, source: str, kind: str) -> Stage:
    f = _Fields(raw, path, source)
    name = f.get("name")
    if not isinstance(name, str) or not name:
        f.fail(f"must be a non-empty string, got {name!r}", "name")
    control = _parse_control(f.get("control"), f"{path}.control", source, kind)
    method = f.get("method", "walls")
    if method not in METHODS:
        f.fail(f"must be one of {', '.join(METHODS)}, got {method!r}", "method")
    if method == "growth" and any(k == "strain_rate" for k, _ in control):
        f.fail("growth (internal compaction) needs a stress goal on every active axis, not a strain rate", "method")
    lo, hi = MULTIPLIER_RANGE
    max_mult = f.number("max_multiplier", SERVO_DEFAULTS.max_multiplier, lo=lo, hi=hi, lo_open=True)
    final_mult = f.number("final_max_multiplier", SERVO_DEFAULTS.final_max_multiplier, lo=lo, hi=hi, lo_open=True)
    if final_mult > max_mult:
        f.fail(f"must be <= max_multiplier ({max_mult!r}), got {final_mult!r}", "final_max_multiplier")
    stage = Stage(
        name=name,
        control=control,
        method=method,
        max_vel=f.number("max_vel", SERVO_DEFAULTS.max_vel, lo=0.0, lo_open=True),
        stress_damping=f.number("stress_damping", SERVO_DEFAULTS.stress_damping, lo=0.0, hi=1.0, hi_open=True),
        strain_damping=f.number("strain_damping", SERVO_DEFAULTS.strain_damping, lo=0.0, hi=1.0, hi_open=True),
        max_multiplier=max_mult,
        final_max_multiplier=final_mult,
        friction_deg=f.number("friction_deg", None, lo=0.0, hi=90.0, hi_open=True),
        record_every=f.integer("record_every"),
        stop=_parse_stop(f.get("stop"), f"{path}.stop", source),
        dt_factor=parse_dt_factor(f),
    )
    f.finish()
    return stage


def parse_lab(d, source: str = "<lab>") -> LabSpec:
    """Validate the lab dict of the contract; :class:`LabSpecError` names ``source`` and the field."""
    f = _Fields(d, "lab", source)
    kind = f.get("kind")
    if kind not in KINDS:
        f.fail(f"must be one of {', '.join(KINDS)}, got {kind!r}", "kind")
    walls_raw = _Fields(f.get("walls"), "lab.walls", source)
    walls = tuple(walls_raw.integer(name, lo=0) for name in WALL_NAMES)
    walls_raw.finish()
    if len(set(walls)) != 6:
        walls_raw.fail(f"the six walls must be six different bodies, got {dict(zip(WALL_NAMES, walls))}")
    thickness = f.number("thickness", lo=0.0, lo_open=True)
    every = f.integer("stress_update_every", 10)
    disc_mass = f.get("disc_mass", False)  # applied to the state by demval.lab (masses travel in it)
    if not isinstance(disc_mass, bool) or (disc_mass and kind != "biaxial"):
        f.fail(f"must be true or false, and true only for biaxial tests, got {disc_mass!r}", "disc_mass")
    stages_raw = f.get("stages")
    if not isinstance(stages_raw, (list, tuple)) or not stages_raw:
        f.fail("must be a non-empty list of stage tables", "stages")
    stages = tuple(_parse_stage(s, f"lab.stages[{i}]", source, kind) for i, s in enumerate(stages_raw))
    names = [s.name for s in stages]
    if len(set(names)) != len(names):
        f.fail(f"stage names must be unique, got {names}", "stages")
    f.finish()
    return LabSpec(kind=kind, walls=walls, thickness=thickness, stress_update_every=every, stages=stages)


def parse_dt_factor(f: _Fields) -> float | None:
    """A stage's optional ``dt_factor``: 0 < value <= PREPARATION_DT_FACTOR_MAX (the case schema's
    rules say where)."""
    return f.number("dt_factor", None, lo=0.0, hi=PREPARATION_DT_FACTOR_MAX, lo_open=True)


def check_scene(spec: LabSpec, scene, source: str = "<lab>") -> None:
    """The scene can carry the lab: walls are fixed boxes of the declared thickness; biaxial spheres
    have the DOFs z, X, Y blocked."""
    b = scene.bodies
    n = len(b)
    for name, wid, axis in zip(WALL_NAMES, spec.walls, WALL_AXIS):
        where = f"{source}: lab.walls.{name}"
        if wid >= n:
            raise LabSpecError(f"{where}: body {wid} does not exist (the scene has {n} bodies, ids 0..{n - 1})")
        if b.is_sphere[wid]:
            raise LabSpecError(f"{where}: body {wid} is a sphere; walls must be boxes")
        if not b.blocked[wid].all():
            raise LabSpecError(f"{where}: body {wid} must be fixed (all DOFs 'xyzXYZ' blocked); the servo drives it")
        own = 2.0 * float(b.half_size[wid, axis])
        if abs(own - spec.thickness) > 1e-9 * max(own, spec.thickness):
            raise LabSpecError(
                f"{source}: lab.thickness: {spec.thickness!r} m differs from the {name} wall's "
                f"2 x half_size[{'xyz'[axis]}] = {own!r} m (body {wid})")
    size = box_size(b.pos[list(spec.walls)], spec.thickness)
    if not (size > 0).all():
        raise LabSpecError(f"{source}: lab.walls: inner box size {size.tolist()} m must be > 0 on every axis "
                           "(left < right, bottom < top, back < front)")
    if spec.kind == "biaxial":
        spheres = np.flatnonzero(b.is_sphere)
        bad = spheres[~b.blocked[spheres][:, [2, 3, 4]].all(axis=1)]
        if len(bad):
            raise LabSpecError(f"{source}: lab.kind: biaxial spheres must have the DOFs 'zXY' blocked; "
                               f"bodies {bad[:10].tolist()} do not")


# ------------------------------------------------------------------------------------------------
# friction change, stop rules, monitor


def set_contact_friction(scene, angle_rad: float) -> None:
    """YADE ``setContactFriction`` (yade-formulas §7.6): the materials of dynamic bodies get the angle
    (a wall sharing such a material gets it too); every live contact gets tan(min(phi_1, phi_2)).

    New contacts take the new angle from the material table.
    """
    b = scene.bodies
    angles = scene.materials.friction_angle.copy()
    angles[np.unique(b.material[b.dynamic])] = angle_rad
    scene.materials = dataclasses.replace(scene.materials, friction_angle=angles)
    phi = angles[b.material]
    for table in scene.contacts.values():
        idx = table.real_ids()
        table.history["tan_phi"][idx] = np.tan(np.minimum(phi[table.id1[idx]], phi[table.id2[idx]]))


def is_refresh_step(step_done: int, every: int) -> bool:
    """True after the step in which the servo refreshed its stresses: that step ran with
    ``iter = step_done - 1`` and TSC refreshes when ``iter % every == 0``."""
    return (step_done - 1) % every == 0


def stress_within_tolerance(stress: np.ndarray, stage: Stage) -> bool:
    """Every stress-controlled axis: |sigma_i - goal_i| <= tol |goal_i| (compression +)."""
    axes = stage.stress_axes
    goal = stage.goals
    tol = stage.stop.stress_tolerance
    return bool(np.all(np.abs(stress[axes] - goal[axes]) <= tol * np.abs(goal[axes])))


def check_walls(scene, size: np.ndarray) -> None:
    """Raise :class:`~refdem.monitors.Instability` once two opposite walls have crossed (size (3,) <= 0)."""
    if not (size > 0.0).all():
        raise Instability(f"step {scene.step}: the walls crossed: inner box size (w, h, d) = {size.tolist()} m")


class LabStabilityMonitor(StabilityMonitor):
    """The usual monitors; the energy reference also counts what radius growth puts in, and a run
    continuing a scene already stepped takes its energy at the first check as the initial one."""

    def reference_energy(self, scene, kinetic: float, elastic: float) -> float:
        if self.initial_energy is None and scene.step > 1:
            self.initial_kinetic = kinetic
            self.initial_energy = kinetic + elastic
        return super().reference_energy(scene, kinetic, elastic) + abs(scene.energy.get("growth_work", 0.0))


# ------------------------------------------------------------------------------------------------
# the stage loop


@dataclass
class StageLog:
    """How a stage went: it covers steps ``start_step + 1 .. end_step`` of the run.

    reason : the stop rule that ended it (``steps``, ``axial_strain``, ``unbalanced``,
    ``max_steps``) or the run cap (``run.steps``, ``run.duration``); None while it runs.
    """

    index: int
    name: str
    start_step: int
    end_step: int | None = None
    steps: int | None = None
    reason: str | None = None
    note: str | None = None

    def text(self) -> str:
        if self.end_step is None:
            return f"{self.name}: not finished"
        return f"{self.name}: {self.reason} at step {self.end_step} ({self.steps} steps)"


@dataclass
class LabOutcome:
    status: str  # ok | unstable | timeout
    message: str
    stages: list[StageLog] = field(default_factory=list)


class LabRun:
    """Runs the stages of ``spec`` on ``sim`` (whose pipeline holds the servo engine).

    Build with :func:`lab_engine` + ``build_pipeline(boundary_engines=[engine])``, then
    ``LabRun(sim, spec).run(recorder, monitor)``. ``measures(scene, stage)`` gives the lab series
    of a record (the recorder's ``extra``).
    """

    def __init__(self, sim, spec: LabSpec, source: str = "<lab>"):
        self.sim, self.spec = sim, spec
        check_scene(spec, sim.scene, source)
        self.tsc = sim.engine(TriaxialStressController)
        scene = sim.scene
        size0 = box_size(scene.bodies.pos[list(spec.walls)], spec.thickness)
        self.measures = LabMeasures(spec.walls, spec.thickness, spec.kind, size0)
        self.stage_index = 0
        self.stage_start = scene.step
        self.log: list[StageLog] = []

    @property
    def stage(self) -> Stage:
        return self.spec.stages[self.stage_index]

    def record_values(self, scene) -> dict:
        """The lab series of a record (for :class:`refdem.recorders.Recorder`'s ``extra``)."""
        return self.measures(scene, self.stage_index)

    def start_stage(self, index: int) -> None:
        """Apply stage ``index`` between two steps: servo settings, then the friction change."""
        scene = self.sim.scene
        self.stage_index = index
        self.stage_start = scene.step
        s = self.stage
        self.tsc.configure(s.control, method=s.method, max_vel=s.max_vel, stress_damping=s.stress_damping,
                           strain_damping=s.strain_damping, max_multiplier=s.max_multiplier,
                           final_max_multiplier=s.final_max_multiplier)
        if s.friction_deg is not None:
            set_contact_friction(scene, math.radians(s.friction_deg))
        self.set_stage_dt_factor(s)
        self.log.append(StageLog(index, s.name, scene.step))

    #: the run's own stepper safety (numerics.dt_factor) and first step, kept when a stage first sets its own
    run_dt_factor: float | None = None
    run_default_dt: float | None = None

    def set_stage_dt_factor(self, stage) -> None:
        """The global-stiffness stepper's safety coefficient from the next step: the stage's
        ``dt_factor`` (a frictionless preparation, demval.case.laboratory), or the run's own
        (``numerics.dt_factor``) for a stage without one; the stepper's first step (safety x the
        P-wave step, demval.resolve.time_step) scales with it until the stepper has computed one."""
        stepper = next((e for e in self.sim.engines if isinstance(e, GlobalStiffnessTimeStepper)), None)
        if stepper is None:
            if stage.dt_factor is not None:
                raise LabSpecError(f"stage {stage.name!r}: dt_factor needs the global-stiffness time stepper")
            return
        if self.run_dt_factor is None:
            self.run_dt_factor, self.run_default_dt = stepper.safety, stepper.default_dt
        factor = self.run_dt_factor if stage.dt_factor is None else stage.dt_factor
        stepper.safety = factor
        stepper.default_dt = self.run_default_dt * factor / self.run_dt_factor
        if not stepper.computed_once:
            self.sim.scene.dt = stepper.default_dt

    def end_stage(self, reason: str) -> None:
        """Close the current stage after the step just done."""
        log, stage = self.log[-1], self.stage
        log.end_step, log.reason = self.sim.scene.step, reason
        log.steps = log.end_step - log.start_step
        if reason == "max_steps":
            log.note = f"stage {stage.name!r} ended at max_steps = {stage.stop.max_steps} before its stop rule held"
        elif reason.startswith("run."):
            log.note = f"the {reason} cap ended the run in stage {stage.name!r}"

    def stop_reason(self) -> str | None:
        """The first stop rule of the current stage that holds after the last step, or None."""
        scene, s = self.sim.scene, self.stage
        stop = s.stop
        done = scene.step - self.stage_start
        if stop.steps is not None and done >= stop.steps:
            return "steps"
        if stop.axial_strain is not None and self.measures.strains(scene)[1] >= stop.axial_strain:
            return "axial_strain"
        if stop.unbalanced is not None and is_refresh_step(scene.step, self.spec.stress_update_every):
            if unbalanced_force(scene) <= stop.unbalanced and stress_within_tolerance(self.measures.stresses(scene), s):
                return "unbalanced"
        if done >= stop.max_steps:
            return "max_steps"
        return None

    def run(self, recorder, monitor, *, deadline: float = math.inf, max_steps: int | None = None,
            max_time: float | None = None, bar=None) -> LabOutcome:
        """Run every stage (or until an instability, the wall-clock ``deadline`` or a run cap)."""
        sim, scene = self.sim, self.sim.scene
        status, notes = "ok", []
        self.start_stage(0)
        try:
            monitor.check(scene, *recorder(scene))
            while True:
                sim.step()
                if bar is not None:
                    bar.update(1)
                check_walls(scene, self.measures.size(scene))
                stage = self.stage
                reason = self.stop_reason()
                capped = (max_steps is not None and scene.step >= max_steps) or (
                    max_time is not None and scene.time >= max_time * (1 - 1e-12))
                done = scene.step - self.stage_start
                if reason is not None or capped or done == 1 or done % stage.record_every == 0:
                    monitor.check(scene, *recorder(scene))
                elif scene.step % monitor.check_every == 0 or scene.step == 1:
                    monitor.check(scene, kinetic_energy(scene.bodies), sum(elastic_energies(scene)[:2]))
                if reason is None and capped:
                    reason = "run.steps" if max_steps is not None and scene.step >= max_steps else "run.duration"
                if reason is not None:
                    self.end_stage(reason)
                    last = self.stage_index + 1 == len(self.spec.stages)
                    if capped and not last and self.log[-1].note is None:
                        self.log[-1].note = f"the {reason} cap ended the run in stage {stage.name!r}"
                    if self.log[-1].note:
                        notes.append(self.log[-1].note)
                    if capped or last:
                        break
                    self.start_stage(self.stage_index + 1)
                if _time.perf_counter() > deadline:
                    status = "timeout"
                    notes.append(f"wall-clock limit reached at step {scene.step} in stage {stage.name}")
                    recorder(scene)
                    break
        except Instability as exc:
            status = "unstable"
            notes.append(str(exc))
            recorder(scene)
        summary = "; ".join(log.text() for log in self.log)
        message = " | ".join([summary, *notes]) if notes else summary
        return LabOutcome(status, message, self.log)


def lab_engine(spec: LabSpec) -> TriaxialStressController:
    """The servo engine of a lab spec (configured for its first stage when the run starts)."""
    return TriaxialStressController(spec.walls, spec.thickness, spec.stress_update_every)


class LabProtocol(Protocol):
    """The stages of a triaxial or biaxial test as a :class:`refdem.runner.Runner` protocol.

    The servo engine sits after the interaction loop (and the time stepper) and before Newton; a
    sentinel engine does the per-step checks between the stage loop's full ones; the run length
    comes from the stages (``resolved.steps`` / ``resolved.duration``, when set, cap it); the root
    attribute ``lab_stages`` holds the stages as run (:class:`StageLog`, JSON).
    """

    monitor_class = LabStabilityMonitor
    #: root attributes of this kind of test
    kind_attrs: dict = {}

    def __init__(self, resolved):
        self.source = str(getattr(resolved.case, "source", None) or f"case {resolved.case.name}")
        self.spec = self.parse(resolved.extra["lab"])

    def parse(self, lab: dict):
        return parse_lab(lab, self.source)

    def simulation(self, resolved):
        sim = make_simulation(resolved, boundary_engines=[lab_engine(self.spec)])
        self.lab = LabRun(sim, self.spec, self.source)
        return sim

    @property
    def record_values(self):
        return self.lab.record_values

    def prepare(self, runner) -> None:
        runner.sim.engines.insert(0, SentinelEngine(runner.monitor))

    def advance(self, runner) -> Outcome:
        r = runner.resolved
        out = self.lab.run(runner.recorder, runner.monitor, deadline=runner.deadline, max_steps=r.steps,
                           max_time=r.duration, bar=runner.bar)
        stages = json.dumps([dataclasses.asdict(log) for log in out.stages])
        return Outcome(out.status, out.message, dict(lab_stages=stages, **self.kind_attrs))
