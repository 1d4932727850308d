"""The servo-controlled wall box of laboratory tests: YADE's ``TriaxialStressController`` (TSC).

Six fixed boxes, in TSC order (yade-formulas §7.1)::

    index  0 left (x-)  1 right (x+)  2 bottom (y-)  3 top (y+)  4 back (z-)  5 front (z+)

Each wall w acts along axis ``a_w`` with the inward normal ``n_w = s_w e_a`` (``s_w = +1`` for
left/bottom/back, ``-1`` for right/top/front). The engine runs after the interaction loop (and
after a time stepper) and before Newton, so it sees the contact forces of the current step and sets
the wall velocities that Newton then integrates (``x += v dt``; walls are fixed bodies that keep
the velocity they are given, yade-formulas §4).

Conventions: this engine works in TSC's own convention (tension positive): a stress goal is
``-sigma`` for a compressive ``sigma`` and a strain-rate goal is ``d ln(L)/dt`` (negative =
shortening). :meth:`TriaxialStressController.configure` converts from demval's compression-positive
stage controls.

Per step, with ``iter`` the number of steps completed before this one (``scene.step``)::

    L = (w, h, d) = centre distances of the wall pairs - thickness                   inner box size
    max_vel_a = 3 L_a / (w + h + d) max_vel                                          (yade-formulas §7.1)
    iter % interval == 0 or iter < 100   ->  stiffness_w = sum kn of wall w's contacts with |Fn| != 0
    iter % interval == 0  ->  refresh stress, strain, mean stress
    walls:  stress-controlled wall:  R_w = s_w goal_a A_a e_a  (A_x = h d, A_y = w d, A_z = h w)
                tr  = n_w . (F_w - R_w)  ->  sign(tr) min(|tr| / stiffness_w, max_vel_a dt)
                P_w = (1 - stress_damping) tr n_w + 0.8 P_w ;   v_w = P_w / dt
            strain-rate wall:  v_w,a += (-s_w 0.5 goal_a L_a - v_w,a)(1 - strain_damping)
            idle wall:  v_w = 0
    growth (TSC internal compaction): all walls still; every ``interval`` steps (TSC
            radiusControlInterval, 10 by default)
            s = mean goal of the stress axes;  |s| <= |mean stress|  ->  max_multiplier = final_max_multiplier
            m = 1 + (s - mean stress)/s (max_multiplier - 1)      (max_multiplier if mean stress == 0)
            grow every dynamic sphere by m (:func:`grow_particles`)

With no contact the servo moves at its cap, and the memory term makes that a steady speed of
``(1 - 0.25)/(1 - 0.8) = 3.75 max_vel_a``; a strain-rate wall reaches its target like ``0.99^n``.
"""
from __future__ import annotations

import numpy as np

from demval.contract.fields import WALL_NAMES  # noqa: F401  (TriaxialStressController's wall order)
from refdem.compiled import module as compiled_module  # refdem.compiled.<name>, imported once

#: axis of each wall
WALL_AXIS = np.array([0, 0, 1, 1, 2, 2])
#: sign of each wall's inward normal along its axis
WALL_SIGN = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
#: inward unit normals, (6,3)
WALL_NORMALS = WALL_SIGN[:, None] * np.eye(3)[WALL_AXIS]
#: factor on the previous translation in the servo's memory (TSC's "steady-flow" formula)
SERVO_MEMORY = 0.8
#: the servo's wall stiffness is refreshed every step while iter < this (TSC)
STIFFNESS_EVERY_STEP_BEFORE = 100


def box_size(wall_pos: np.ndarray, thickness: float) -> np.ndarray:
    """Inner box size ``(w, h, d)``: centre distance of each wall pair minus the thickness.

    wall_pos (6,3) wall centres in TSC order -> (3,) [m].
    """
    return np.array([
        wall_pos[1, 0] - wall_pos[0, 0] - thickness,
        wall_pos[3, 1] - wall_pos[2, 1] - thickness,
        wall_pos[5, 2] - wall_pos[4, 2] - thickness,
    ])


def face_areas(size: np.ndarray) -> np.ndarray:
    """Areas of the faces normal to x, y, z: ``(h d, w d, w h)`` for size (3,) = (w, h, d)."""
    w, h, d = size
    return np.array([h * d, w * d, w * h])


def axis_max_velocities(size: np.ndarray, max_vel: float) -> np.ndarray:
    """TSC's per-axis speed caps ``3 L_a / (w + h + d) max_vel`` (isotropic strain rate at the cap)."""
    w, h, d = size
    total = h + w + d
    return 3.0 * size / total * max_vel


def servo_translation(excess: np.ndarray, stiffness: np.ndarray, max_step: np.ndarray) -> np.ndarray:
    """Wall translation this step from the force excess ``n.(F - R)`` (TSC controlExternalStress).

    ``sign(e) min(|e|/k, max_step)``, or ``sign(e) max_step`` for a wall without stiffness;
    0 for a zero excess. All arrays (W,).
    """
    by_stiffness = np.divide(np.abs(excess), stiffness, out=np.full(len(excess), np.inf), where=stiffness != 0.0)
    return np.sign(excess) * np.minimum(by_stiffness, max_step)


def servo_memory(previous: np.ndarray, translation: np.ndarray, normals: np.ndarray, stress_damping: float) -> np.ndarray:
    """``P = (1 - stress_damping) tr n + 0.8 P_previous``: previous (W,3), translation (W,), normals (W,3)."""
    return ((1.0 - stress_damping) * translation)[:, None] * normals + SERVO_MEMORY * previous


def strain_rate_velocity(vel: np.ndarray, sign: np.ndarray, goal: np.ndarray, length: np.ndarray,
                         strain_damping: float) -> np.ndarray:
    """Velocity component of strain-rate walls: ``v + (-s 0.5 goal L - v)(1 - strain_damping)``.

    All arrays (W,); goal in TSC convention (d ln L/dt, negative = shortening).
    """
    return vel + (-sign * 0.5 * goal * length - vel) * (1.0 - strain_damping)


def growth_multiplier(sigma_iso: float, mean_stress: float, max_multiplier: float) -> float:
    """TSC internal compaction: radius multiplier from the goal and the mean wall stress (tension +)."""
    if mean_stress == 0.0:
        return max_multiplier
    if sigma_iso < 0.0:  # compression: grow while the mean stress is below the goal in magnitude
        return 1.0 + (sigma_iso - mean_stress) / sigma_iso * (max_multiplier - 1.0)
    return 1.0 + (mean_stress - sigma_iso) / sigma_iso * (max_multiplier - 1.0)


def grow_particles(scene, multiplier: float) -> None:
    """YADE ``growParticles(m, updateMass=True, dynamicOnly=True)`` (yade-formulas §7.1).

    Dynamic spheres: radius x m, mass x m^3, inertia x m^5; every real contact: kn, ks x m. The
    geometry functors read the radii again at the next step, so YADE's refR update is implicit.
    Adds an estimate of the elastic energy this injects (at fixed positions) to
    ``scene.energy["growth_work"]`` for the stability monitor.
    """
    b = scene.bodies
    grow = b.is_sphere & b.dynamic
    old_radius = b.radius.copy()
    b.radius[grow] *= multiplier
    b.mass[grow] *= multiplier**3
    b.inertia[grow] *= multiplier**5
    injected = 0.0
    for table in scene.contacts.values():
        idx = table.real_ids()
        if len(idx) == 0:
            continue
        h = table.history
        closing = (b.radius - old_radius)[table.id1[idx]] + (b.radius - old_radius)[table.id2[idx]]
        un = np.maximum(h["un"][idx], 0.0)
        kn = h["kn"][idx]
        injected += 0.5 * float(np.sum(multiplier * kn * (un + closing) ** 2 - kn * un**2))
        h["kn"][idx] *= multiplier
        h["ks"][idx] *= multiplier
    scene.energy["growth_work"] = scene.energy.get("growth_work", 0.0) + injected


class TriaxialStressController:
    """TSC on six wall bodies; an engine of the step pipeline (``engine(scene)``).

    Parameters
    ----------
    walls : (6,) int body ids in TSC order (left, right, bottom, top, back, front); fixed boxes
    thickness : wall thickness [m] (TSC ``thickness``)
    interval : TSC ``computeStressStrainInterval = stiffnessUpdateInterval = radiusControlInterval``
        [steps] (the refresh interval of the stresses, of the wall stiffness and of growth)
    compiled : box size and wall velocities by :mod:`refdem.compiled.servo` (the same bits as
        :func:`box_size` and :meth:`control_walls`); None: when Numba is there
        (:func:`refdem.compiled.use_compiled`)

    Attributes (TSC's memory, carried over from stage to stage)
    ----------
    previous_translation : (6,3) P_w [m];  stiffness : (6,) [N/m]
    size0 : (3,) TSC width0/height0/depth0 (set at the first refresh) or None
    strain : (3,) ln(L/L0) (tension +);  stress : (6,3) wall stress vectors (tension +);
    mean_stress : mean of the six normal wall stresses (tension +), refreshed every ``interval`` steps
    max_multiplier, previous_multiplier : internal compaction state

    Stage settings (:meth:`configure`): goal (3,) TSC convention, stress_mask (3,) bool,
    active (6,) bool, internal_compaction, max_vel, stress_damping, strain_damping,
    max_multiplier, final_max_multiplier.
    """

    def __init__(self, walls, thickness: float, interval: int = 10, compiled: bool | None = None):
        from refdem.compiled import use_compiled

        self.compiled = use_compiled() if compiled is None else bool(compiled)
        self.walls = np.asarray(walls, dtype=np.int64).reshape(6)
        self.thickness = float(thickness)
        self.interval = int(interval)
        self.previous_translation = np.zeros((6, 3))
        self.stiffness = np.zeros(6)
        self.size0 = None
        self.strain = np.zeros(3)
        self.stress = np.zeros((6, 3))
        self.mean_stress = 0.0
        self.previous_multiplier = 1.0
        self.previous_stress = 0.0
        self._wall_index = None  # body id -> wall index (or -1), built on first use
        self.configure([("stress", 0.0)] * 3)  # TSC defaults until a stage is set

    # -- stage settings --------------------------------------------------------------------------

    def configure(self, control, *, method: str = "walls", max_vel: float = 1.0, stress_damping: float = 0.25,
                  strain_damping: float = 0.99, max_multiplier: float = 1.001,
                  final_max_multiplier: float = 1.00001) -> None:
        """Set goals and masks from compression-positive controls, as TSC attributes between stages.

        control : three ``(kind, value)`` per axis x, y, z with kind ``"stress"`` [Pa, compression +],
        ``"strain_rate"`` [1/s, compression +] or ``"idle"`` (both walls of that axis stay still).
        method : ``"walls"`` (servo walls) or ``"growth"`` (internal compaction).
        """
        kinds = [str(k) for k, _ in control]
        values = np.array([float(v) for _, v in control])
        self.stress_mask = np.array([k == "stress" for k in kinds])
        idle = np.array([k == "idle" for k in kinds])
        self.goal = np.where(idle, 0.0, -values)  # compression + -> TSC tension +
        self.active = ~idle[WALL_AXIS]
        self.internal_compaction = method == "growth"
        masked = self.stress_mask[WALL_AXIS]
        self._servo = np.flatnonzero(self.active & masked)  # stress-controlled walls
        self._rate = np.flatnonzero(self.active & ~masked)  # strain-rate walls
        self._still = np.flatnonzero(~self.active)  # idle walls
        self.max_vel = float(max_vel)
        self.stress_damping = float(stress_damping)
        self.strain_damping = float(strain_damping)
        self.max_multiplier = float(max_multiplier)
        self.final_max_multiplier = float(final_max_multiplier)

    # -- the engine ------------------------------------------------------------------------------

    def __call__(self, scene) -> None:
        b = scene.bodies
        it = scene.step
        if self.compiled:
            servo = compiled_module("servo")
            size = np.empty(3)
            servo.box_size(b.pos, self.walls, self.thickness, size)
        else:
            size = box_size(b.pos[self.walls], self.thickness)
        if it % self.interval == 0 or it < STIFFNESS_EVERY_STEP_BEFORE:
            self.update_stiffness(scene)
        refresh = it % self.interval == 0  # also TSC's radius-control steps (same interval)
        if refresh:
            self.compute_stress_strain(b.force[self.walls], size)
        if not self.internal_compaction:
            if self.compiled:
                servo.control_walls(b.force, b.vel, self.walls, self._servo, self._rate, self._still, WALL_AXIS, WALL_SIGN,
                                    WALL_NORMALS, self.goal, size, self.stiffness, self.previous_translation,
                                    SERVO_MEMORY, self.max_vel, self.stress_damping, self.strain_damping, float(scene.dt))
            else:
                self.control_walls(scene, size)
        else:
            b.vel[self.walls] = 0.0
            if refresh:
                self.previous_multiplier = self.growth_step_multiplier()
                self.previous_stress = self.mean_stress
                grow_particles(scene, self.previous_multiplier)

    def wall_index(self, n_bodies: int) -> np.ndarray:
        """(N,) wall index of each body id, -1 for bodies that are not walls."""
        if self._wall_index is None or len(self._wall_index) != n_bodies:
            index = np.full(n_bodies, -1, np.int64)
            index[self.walls] = np.arange(6)
            self._wall_index = index
        return self._wall_index

    def update_stiffness(self, scene) -> None:
        """stiffness_w = sum of kn over the real contacts of wall w with a nonzero normal force."""
        index = self.wall_index(len(scene.bodies))
        stiffness = np.zeros(6)
        walls_are_spheres = bool(scene.bodies.is_sphere[self.walls].any())
        for name, table in scene.contacts.items():
            if name == "sphere_sphere" and not walls_are_spheres:
                continue  # no wall in this table: it would add nothing
            idx = table.real_ids()
            if len(idx) == 0:
                continue
            fn = table.history["normal_force"][idx]
            idx = idx[np.einsum("ij,ij->i", fn, fn) != 0.0]
            kn = table.history["kn"][idx]
            for ids in (table.id1[idx], table.id2[idx]):
                w = index[ids]
                on_wall = w >= 0
                stiffness += np.bincount(w[on_wall], weights=kn[on_wall], minlength=6)
        self.stiffness = stiffness

    def compute_stress_strain(self, wall_force: np.ndarray, size: np.ndarray) -> None:
        """TSC computeStressStrain: strain ln(L/L0), wall stress vectors ±F/A (tension +), mean stress."""
        if self.size0 is None:
            self.size0 = size.copy()
        self.size0 = np.where(self.size0 == 0.0, size, self.size0)
        self.strain = np.log(size / self.size0)
        inv_area = 1.0 / face_areas(size)
        self.stress = WALL_SIGN[:, None] * wall_force * inv_area[WALL_AXIS][:, None]
        normal_stress = self.stress[np.arange(6), WALL_AXIS]
        self.mean_stress = float(np.sum(normal_stress)) / 6.0

    def target_forces(self, size: np.ndarray) -> np.ndarray:
        """(6,) component along its axis of the force R_w each stress-controlled wall should carry."""
        w, h, d = size
        g = self.goal
        per_axis = np.array([g[0] * h * d, g[1] * w * d, g[2] * h * w])
        return WALL_SIGN * per_axis[WALL_AXIS]

    def control_walls(self, scene, size: np.ndarray) -> None:
        """Set the velocity of every wall: stress servo, strain-rate ramp, or still (idle)."""
        b, dt = scene.bodies, scene.dt
        servo, rate, still = self._servo, self._rate, self._still
        if len(servo):
            axes = WALL_AXIS[servo]
            excess = WALL_SIGN[servo] * (b.force[self.walls[servo], axes] - self.target_forces(size)[servo])
            max_step = axis_max_velocities(size, self.max_vel)[axes] * dt
            tr = servo_translation(excess, self.stiffness[servo], max_step)
            self.previous_translation[servo] = servo_memory(
                self.previous_translation[servo], tr, WALL_NORMALS[servo], self.stress_damping)
            b.vel[self.walls[servo]] = self.previous_translation[servo] / dt
        if len(rate):
            ids, axes = self.walls[rate], WALL_AXIS[rate]
            b.vel[ids, axes] = strain_rate_velocity(
                b.vel[ids, axes], WALL_SIGN[rate], self.goal[axes], size[axes], self.strain_damping)
        if len(still):
            b.vel[self.walls[still]] = 0.0

    def growth_step_multiplier(self) -> float:
        """The multiplier of one internal-compaction step (switches to the final cap once reached)."""
        mask = self.stress_mask
        sigma_iso = float(np.sum(np.where(mask, self.goal, 0.0))) / max(int(mask.sum()), 1)
        if abs(sigma_iso) <= abs(self.mean_stress):
            self.max_multiplier = self.final_max_multiplier
        return growth_multiplier(sigma_iso, self.mean_stress, self.max_multiplier)

    def strain_rate(self, scene) -> np.ndarray:
        """TSC strainRate(): ((v_right - v_left)/w, (v_top - v_bottom)/h, (v_front - v_back)/d) [1/s]."""
        b = scene.bodies
        v = b.vel[self.walls]
        size = box_size(b.pos[self.walls], self.thickness)
        return np.array([v[1, 0] - v[0, 0], v[3, 1] - v[2, 1], v[5, 2] - v[4, 2]]) / size
