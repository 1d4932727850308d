"""The simple-shear box: YADE's KinemSimpleShearBox engines (KinemCTD / KinemCNL / KinemCND).

Six fixed boxes in the laboratory order (left, right, bottom, top, back, front; the SimpleShear
geometry of :mod:`demval.shearbox`); shear along +x, normal along y. The engine runs **after
Newton**, as the SimpleShear preprocessor places the Kinem engines (yade-formulas §0, §7.4): it reads
the contact forces of the step just done and sets plate velocities that Newton integrates at the
next step (``x += v dt``, ``q <- q(|w| dt, w/|w|) q``; fixed bodies keep the velocity they are
given, yade-formulas §4). Formulas (pkg/dem/KinemSimpleShearBox.cpp, pkg/dem/KinemC__Engine.cpp)::

    S = (x_right - e_right,x - x_left - e_left,x)(z_front - e_front,z - z_back - e_back,z)   Scontact
    letMove(dX, dY):  v_top = (dX, dY, 0)/dt ;  v_left = v_right = (dX, dY, 0)/(2 dt)
                      alpha = pi/2 - angle(q_left)        (Eigen: angle = 2 atan2(|q_v|, |q_w|))
                      D = (y_top + dY) - (y_left + dY)
                      alpha == pi/2:  d_alpha = -atan(dX / D)                      (first tilt)
                      else:  A = 2 D tan(alpha) / (2 (y_top - y_left) + dX tan(alpha))
                             d_alpha = atan((A - tan(alpha)) / (1 + A tan(alpha)))  (tan(alpha') = A)
                      w_left = w_right = (0, 0, d_alpha / dt)
    compression (CTD):  sigma = F_top,y / (1000 S) [kPa] < target [kPa]  ->  letMove(0, -speed dt)
                        else, once: stop every plate (YADE also saves a snapshot there)
    cnl (CNL):  first step of the stage: f0 = F_top,y, y0 = y_top
                K_top = sum of kn over the top plate's contacts with |Fn| != 0
                dH = (1 - wall_damping)(F_top,y - f0) / K_top   (0 if K_top = 0), |dH| <= max_vel dt
                letMove(shear_speed dt, dH)
    cnd (CND):  letMove(shear_speed dt, 0)

The first tilt uses dX/D and every later one dX/(2D) (cot(alpha') = cot(alpha) + dX/(2D)): that is
YADE's law, kept as it is. Stresses here are compression positive; F is the contact force *on* a
plate (the sample pushes the top plate up: F_top,y > 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from demval.contract.bodies import BodyState
from demval.contract.protocol import DEFAULT_MAX_STEPS, SHEAR_CONTROL_NEEDS, SHEAR_SERVO_DEFAULTS
from demval.contract.fields import SHEAR_CONTROLS, SHEAR_SERIES  # noqa: F401
from refdem.engines import Simulation, build_pipeline
from refdem.lab.measures import coordination, love_weber_stress, unbalanced_force
from refdem.lab.protocol import (LabProtocol, LabRun, LabSpecError, StageLog, _Fields, check_scene,
                                 parse_dt_factor, set_contact_friction)
from refdem.lab.triaxial import WALL_NAMES
from refdem.runner import Runner, make_simulation
from refdem.scene import scene_from_state

__all__ = ["SHEAR_SERIES", "SHEAR_CONTROLS", "ShearSpec", "ShearStage", "ShearStopRule",
           "SimpleShearBox", "ShearMeasures", "ShearRun", "parse_shear_lab", "contact_area",
           "eigen_angle", "tilt_increment", "cnl_height_increment", "top_stiffness",
           "run_shear", "ShearProtocol"]

LEFT, RIGHT, BOTTOM, TOP, BACK, FRONT = range(6)



# ------------------------------------------------------------------------------------------------
# the lab dict of kind "shear"


@dataclass(frozen=True)
class ShearStopRule:
    """``steps``; ``shear_strain`` (u/h0 >= value); ``unbalanced`` with ``stress_tolerance``
    (unbalanced force <= u and |sigma_n - goal| <= tol goal); ``max_steps`` always."""

    max_steps: int
    steps: int | None = None
    shear_strain: float | None = None
    unbalanced: float | None = None
    stress_tolerance: float | None = None


@dataclass(frozen=True)
class ShearStage:
    """One stage: control ``compression`` (normal_stress [Pa], speed [m/s]), ``cnl`` or ``cnd``
    (shear_speed [m/s]; cnl also max_vel [m/s], wall_damping)."""

    name: str
    control: str
    normal_stress: float | None
    speed: float | None
    shear_speed: float | None
    max_vel: float
    wall_damping: float
    friction_deg: float | None
    record_every: int
    stop: ShearStopRule
    dt_factor: float | None = None


@dataclass(frozen=True)
class ShearSpec:
    """A validated shear lab dict; ``walls`` (6,) body ids (left, right, bottom, top, back, front)."""

    kind: str
    walls: tuple[int, ...]
    thickness: float
    stages: tuple[ShearStage, ...]


_NEEDS = SHEAR_CONTROL_NEEDS


def _parse_stage(raw, path: str, source: str) -> ShearStage:
    f = _Fields(raw, path, source)
    name = f.get("name")
    if not isinstance(name, str) or not name:
        f.fail(f"must be a non-empty string, got {name!r}", "name")
    control = f.get("control")
    if control not in SHEAR_CONTROLS:
        f.fail(f"must be one of {', '.join(SHEAR_CONTROLS)}, got {control!r}", "control")
    values = {}
    for key in ("normal_stress", "speed", "shear_speed"):
        needed = key in _NEEDS[control]
        values[key] = f.number(key, None, lo=0.0, lo_open=True)
        if needed and values[key] is None:
            f.fail(f"is required by a {control!r} stage (> 0)", key)
        if not needed and values[key] is not None:
            f.fail(f"is not used by a {control!r} stage, got {values[key]!r}", key)
    s = _Fields(f.get("stop"), f"{path}.stop", source)
    stop = ShearStopRule(
        max_steps=s.integer("max_steps", DEFAULT_MAX_STEPS),
        steps=s.integer("steps", None),
        shear_strain=s.number("shear_strain", None, lo=0.0, hi=1.0, lo_open=True),
        unbalanced=s.number("unbalanced", None, lo=0.0, lo_open=True),
        stress_tolerance=s.number("stress_tolerance", None, lo=0.0, lo_open=True),
    )
    s.finish()
    if (stop.unbalanced is None) != (stop.stress_tolerance is None):
        s.fail("'unbalanced' and 'stress_tolerance' must be given together")
    if control == "compression" and stop.shear_strain is not None:
        s.fail("a compression stage does not shear (use steps, unbalanced or max_steps)", "shear_strain")
    if control != "compression" and stop.unbalanced is not None:
        s.fail(f"the unbalanced rule belongs to compression stages, not {control!r}", "unbalanced")
    stage = ShearStage(
        name=name, control=control, **values,
        max_vel=f.number("max_vel", SHEAR_SERVO_DEFAULTS.max_vel, lo=0.0, lo_open=True),
        wall_damping=f.number("wall_damping", SHEAR_SERVO_DEFAULTS.wall_damping, lo=0.0, hi=1.0, hi_open=True),
        friction_deg=f.number("friction_deg", None, lo=0.0, hi=90.0, hi_open=True),
        record_every=f.integer("record_every"),
        stop=stop,
        dt_factor=parse_dt_factor(f),
    )
    f.finish()
    return stage


def parse_shear_lab(d, source: str = "<lab>") -> ShearSpec:
    """Validate a lab dict of kind ``shear``; :class:`LabSpecError` names ``source`` and the field."""
    f = _Fields(d, "lab", source)
    if f.get("kind") != "shear":
        f.fail(f"must be 'shear', got {d.get('kind')!r}", "kind")
    walls_raw = _Fields(f.get("walls"), "lab.walls", source)
    walls = tuple(walls_raw.integer(name, lo=0) for name in WALL_NAMES)
    walls_raw.finish()
    if len(set(walls)) != 6:
        walls_raw.fail(f"the six plates must be six different bodies, got {dict(zip(WALL_NAMES, walls))}")
    thickness = f.number("thickness", lo=0.0, lo_open=True)
    stages_raw = f.get("stages")
    if not isinstance(stages_raw, (list, tuple)) or not stages_raw:
        f.fail("must be a non-empty list of stage tables", "stages")
    stages = tuple(_parse_stage(s, f"lab.stages[{i}]", source) for i, s in enumerate(stages_raw))
    names = [s.name for s in stages]
    if len(set(names)) != len(names):
        f.fail(f"stage names must be unique, got {names}", "stages")
    f.finish()
    return ShearSpec(kind="shear", walls=walls, thickness=thickness, stages=stages)


# ------------------------------------------------------------------------------------------------
# the formulas (yade-formulas §7.4)


def contact_area(pos: np.ndarray, half_size: np.ndarray) -> float:
    """KinemSimpleShearBox Scontact from the plates' centres and half sizes (6,3) each [m^2]."""
    x_left = pos[LEFT, 0] + half_size[LEFT, 0]
    x_right = pos[RIGHT, 0] - half_size[RIGHT, 0]
    z_front = pos[FRONT, 2] - half_size[FRONT, 2]
    z_back = pos[BACK, 2] + half_size[BACK, 2]
    return float((x_right - x_left) * (z_front - z_back))


def eigen_angle(q: np.ndarray) -> float:
    """Rotation angle in [0, pi] of a unit quaternion (w, x, y, z), as Eigen's AngleAxis:
    ``2 atan2(|q_v|, |q_w|)`` (0 for a zero vector part)."""
    n = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return 2.0 * math.atan2(n, abs(q[0])) if n != 0.0 else 0.0


def tilt_increment(dx: float, dy: float, y_top: float, y_lateral: float, alpha: float) -> float:
    """Rotation of the lateral plates about +z for a top-plate step (dx, dy) (letMove).

    alpha : current angle from the bottom plate to the left plate (pi/2 when upright).
    """
    y_top_mod, y_lat_mod = y_top + dy, y_lateral + dy
    if alpha == math.pi / 2.0:
        return -math.atan(dx / (y_top_mod - y_lat_mod))
    t = math.tan(alpha)
    a = (y_top_mod - y_lat_mod) * 2.0 * t / (2.0 * (y_top - y_lateral) + dx * t)
    return math.atan((a - t) / (1.0 + a * t))


def cnl_height_increment(f_top_y: float, f0: float, stiffness: float, wall_damping: float,
                         max_vel: float, dt: float) -> float:
    """KinemCNLEngine's normal step dH of the top plate (computeDY with KnC = 0) [m].

    dH = (1 - wall_damping)(F_top,y - f0)/K_top (0 without stiffness), clamped to max_vel dt.
    """
    dh = 0.0 if stiffness == 0.0 else (f_top_y - f0) / stiffness
    dh = (1.0 - wall_damping) * dh
    cap = max_vel * dt
    if abs(dh) > cap:
        dh = dh / abs(dh) * cap
    return dh


def top_stiffness(scene, top: int) -> float:
    """Sum of kn over the real contacts of body ``top`` whose normal force is nonzero [N/m]."""
    total = 0.0
    for table in scene.contacts.values():
        idx = table.real_ids()
        if len(idx) == 0:
            continue
        idx = idx[(table.id1[idx] == top) | (table.id2[idx] == top)]
        fn = table.history["normal_force"][idx]
        total += float(np.sum(table.history["kn"][idx][np.einsum("ij,ij->i", fn, fn) != 0.0]))
    return total


# ------------------------------------------------------------------------------------------------
# the engine


class SimpleShearBox:
    """KinemCTD / KinemCNL / KinemCND on six plates; an engine placed after Newton.

    Parameters
    ----------
    walls : (6,) body ids (left, right, bottom, top, back, front), fixed boxes

    Attributes
    ----------
    control : "compression" | "cnl" | "cnd" | None (None: the plates are left alone)
    alpha : last tilt angle measured (pi/2 upright);  d_alpha : last tilt increment [rad]
    f0, y0 : CNL reference force [N] and top height [m] (set at the stage's first step)
    stiffness : last K_top [N/m];  delta_h : last normal step [m];  gamma : sum of shear_speed dt [m]
    reached : CTD latch (the plates were stopped at the goal and the goal still holds)
    """

    def __init__(self, walls):
        self.walls = np.asarray(walls, dtype=np.int64).reshape(6)
        self.control = None
        self.alpha = math.pi / 2.0
        self.d_alpha = 0.0
        self.stiffness = 0.0
        self.delta_h = 0.0
        self.configure(None)

    def configure(self, control, *, normal_stress=None, speed=None, shear_speed=None,
                  max_vel: float = 1.0, wall_damping: float = 0.2) -> None:
        """Settings of a new stage; a new stage is a new YADE engine (fresh f0, y0, gamma)."""
        self.control = control
        self.target_kpa = None if normal_stress is None else float(normal_stress) / 1000.0
        self.speed = speed
        self.shear_speed = shear_speed
        self.max_vel = float(max_vel)
        self.wall_damping = float(wall_damping)
        self.first_run = True
        self.f0 = self.y0 = 0.0
        self.gamma = 0.0
        self.reached = False

    def area(self, bodies) -> float:
        return contact_area(bodies.pos[self.walls], bodies.half_size[self.walls])

    def let_move(self, bodies, dx: float, dy: float, dt: float) -> None:
        """Top plate by (dx, dy) at the next step, lateral plates by half of it plus their tilt."""
        left, right, top = self.walls[LEFT], self.walls[RIGHT], self.walls[TOP]
        bodies.vel[top] = (dx / dt, dy / dt, 0.0)
        bodies.vel[left] = bodies.vel[right] = (dx / (2.0 * dt), dy / (2.0 * dt), 0.0)
        self.alpha = math.pi / 2.0 - eigen_angle(bodies.ori[left])
        self.d_alpha = tilt_increment(dx, dy, float(bodies.pos[top, 1]), float(bodies.pos[left, 1]), self.alpha)
        bodies.angvel[left] = bodies.angvel[right] = (0.0, 0.0, self.d_alpha / dt)

    def stop_movement(self, bodies) -> None:
        left, right, top = self.walls[LEFT], self.walls[RIGHT], self.walls[TOP]
        bodies.vel[top] = bodies.vel[left] = bodies.vel[right] = 0.0
        bodies.angvel[left] = bodies.angvel[right] = 0.0

    def __call__(self, scene) -> None:
        b, dt = scene.bodies, scene.dt
        top = self.walls[TOP]
        if self.control == "compression":
            sigma = float(b.force[top, 1]) / (1000.0 * self.area(b))
            if sigma < self.target_kpa:
                self.reached = False
                self.let_move(b, 0.0, -self.speed * dt, dt)
            elif not self.reached:
                self.stop_movement(b)
                self.reached = True
        elif self.control == "cnl":
            f_top = float(b.force[top, 1])
            if self.first_run:
                self.alpha = math.pi / 2.0
                self.y0, self.f0 = float(b.pos[top, 1]), f_top
                self.first_run = False
            self.stiffness = top_stiffness(scene, int(top))
            self.delta_h = cnl_height_increment(f_top, self.f0, self.stiffness, self.wall_damping, self.max_vel, dt)
            self.let_move(b, self.shear_speed * dt, self.delta_h, dt)
            self.gamma += self.shear_speed * dt
        elif self.control == "cnd":
            self.let_move(b, self.shear_speed * dt, 0.0, dt)
            self.gamma += self.shear_speed * dt

    def settings(self) -> dict:
        """The YADE attributes of the current stage's engine (compSpeed, targetSigma [kPa], ...)."""
        if self.control == "compression":
            return {"engine": "KinemCTDEngine", "compSpeed": self.speed, "targetSigma": self.target_kpa}
        return {"engine": "KinemCNLEngine" if self.control == "cnl" else "KinemCNDEngine",
                "shearSpeed": self.shear_speed, "max_vel": self.max_vel, "wallDamping": self.wall_damping,
                "f0": self.f0, "y0": self.y0, "gamma": self.gamma}


# ------------------------------------------------------------------------------------------------
# measurements


class ShearMeasures:
    """The shear series of one record (compression positive): ``measures(scene, stage) -> dict``.

    walls (6,) plate ids; thickness [m]; x_top0, height0: the top plate's x and the inner height
    at the run start (the references of shear_disp and shear_strain).
    """

    def __init__(self, walls, thickness: float, x_top0: float, height0: float):
        self.walls = np.asarray(walls, np.int64)
        self.thickness = float(thickness)
        self.x_top0 = float(x_top0)
        self.height0 = float(height0)

    def size(self, scene) -> np.ndarray:
        """(3,) inner (length, height, width): centre distances of the plate pairs - thickness."""
        p = scene.bodies.pos[self.walls]
        return np.array([p[RIGHT, 0] - p[LEFT, 0], p[TOP, 1] - p[BOTTOM, 1], p[FRONT, 2] - p[BACK, 2]]) - self.thickness

    def shear_strain(self, scene) -> float:
        return (float(scene.bodies.pos[self.walls[TOP], 0]) - self.x_top0) / self.height0

    def normal_stress(self, scene) -> float:
        b = scene.bodies
        return float(b.force[self.walls[TOP], 1]) / contact_area(b.pos[self.walls], b.half_size[self.walls])

    def __call__(self, scene, stage: int) -> dict[str, float]:
        with np.errstate(invalid="ignore", divide="ignore"):  # 0/0 before any force exists
            return self._values(scene, stage)

    def _values(self, scene, stage: int) -> dict[str, float]:
        b = scene.bodies
        walls = self.walls
        area = contact_area(b.pos[walls], b.half_size[walls])
        height = float(b.pos[walls[TOP], 1] - b.pos[walls[BOTTOM], 1] - self.thickness)
        f_top, f_bottom = b.force[walls[TOP]], b.force[walls[BOTTOM]]
        normal = float(f_top[1]) / area
        tau_top, tau_bottom = -float(f_top[0]) / area, float(f_bottom[0]) / area
        tau = 0.5 * (tau_top + tau_bottom)
        volume = area * height
        lw = love_weber_stress(scene, volume)
        disp = float(b.pos[walls[TOP], 0]) - self.x_top0
        return dict(
            stage=stage, shear_disp=disp, shear_strain=disp / self.height0, normal_stress=normal,
            shear_stress=tau, shear_stress_top=tau_top, shear_stress_bottom=tau_bottom,
            stress_ratio=tau / normal if normal != 0.0 else float("nan"),
            height=height,
            porosity=1.0 - float(np.sum(4.0 / 3.0 * np.pi * b.radius[b.is_sphere] ** 3)) / volume,
            coordination=coordination(scene), unbalanced=unbalanced_force(scene),
            lw_xx=lw[0, 0], lw_yy=lw[1, 1], lw_zz=lw[2, 2], lw_xy=lw[0, 1], lw_xz=lw[0, 2], lw_yz=lw[1, 2],
        )


# ------------------------------------------------------------------------------------------------
# the stage loop


class ShearRun(LabRun):
    """The stages of a shear spec on a simulation whose engine list ends with a
    :class:`SimpleShearBox` (after Newton). The loop, records and logs are :class:`LabRun`'s."""

    def __init__(self, sim, spec: ShearSpec, source: str = "<lab>"):
        self.sim, self.spec = sim, spec
        check_scene(spec, sim.scene, source)
        self.box = sim.engine(SimpleShearBox)
        b = sim.scene.bodies
        walls = list(spec.walls)
        height0 = float(b.pos[walls[TOP], 1] - b.pos[walls[BOTTOM], 1] - spec.thickness)
        self.measures = ShearMeasures(walls, spec.thickness, float(b.pos[walls[TOP], 0]), height0)
        self.stage_index = 0
        self.stage_start = sim.scene.step
        self.log: list[StageLog] = []

    def start_stage(self, index: int) -> None:
        """Apply stage ``index`` between two steps: the plate engine's settings, the friction."""
        scene = self.sim.scene
        self.stage_index = index
        self.stage_start = scene.step
        s = self.stage
        self.box.configure(s.control, normal_stress=s.normal_stress, speed=s.speed, shear_speed=s.shear_speed,
                           max_vel=s.max_vel, wall_damping=s.wall_damping)
        if s.friction_deg is not None:
            set_contact_friction(scene, math.radians(s.friction_deg))
        self.set_stage_dt_factor(s)
        self.log.append(StageLog(index, s.name, scene.step))

    def stop_reason(self) -> str | None:
        scene, s = self.sim.scene, self.stage
        stop = s.stop
        done = scene.step - self.stage_start
        if stop.steps is not None and done >= stop.steps:
            return "steps"
        if stop.shear_strain is not None and self.measures.shear_strain(scene) >= stop.shear_strain:
            return "shear_strain"
        if stop.unbalanced is not None:
            goal = s.normal_stress
            if abs(self.measures.normal_stress(scene) - goal) <= stop.stress_tolerance * goal:
                if unbalanced_force(scene) <= stop.unbalanced:
                    return "unbalanced"
        if done >= stop.max_steps:
            return "max_steps"
        return None


class ShearProtocol(LabProtocol):
    """The stages of a shear-box test (``resolved.extra["lab"]``, kind "shear") as a
    :class:`refdem.runner.Runner` protocol: the plate engine after Newton (as in SimpleShear), no
    sentinel engine, records as :class:`~refdem.lab.protocol.LabProtocol`'s with the series
    :data:`SHEAR_SERIES` after the dynamics series; the root attribute ``kind = "shear"``."""

    kind_attrs = {"kind": "shear"}

    def parse(self, lab: dict):
        return parse_shear_lab(lab, self.source)

    def simulation(self, resolved):
        sim = make_simulation(resolved)
        sim.engines.append(SimpleShearBox(self.spec.walls))  # after NewtonIntegrator, as in SimpleShear
        self.lab = ShearRun(sim, self.spec, self.source)
        return sim

    def prepare(self, runner) -> None:
        pass


def run_shear(resolved, out_path, *, progress: bool = True):
    """Run the stages of a shear-box test and write ``out_path`` (:class:`ShearProtocol`)."""
    return Runner(resolved, ShearProtocol(resolved), progress=progress).run(out_path)


def shear_simulation(state: BodyState, materials, lab: dict, *, dt: float, damping: float = 0.0, skin: float | None = None,
                     timestepper: str = "fixed") -> ShearRun:
    """A :class:`ShearRun` on a scene built from state arrays (tests; no case file)."""

    spec = parse_shear_lab(lab)
    scene = scene_from_state(state, materials, dt, damping=damping)
    if skin is None:
        skin = 0.5 * float(scene.bodies.radius[scene.bodies.is_sphere].min())
    engines = build_pipeline(scene, skin=skin, timestepper=timestepper)
    engines.append(SimpleShearBox(spec.walls))
    return ShearRun(Simulation(scene, engines), spec)


__all__ += ["shear_simulation", "LabSpecError"]
