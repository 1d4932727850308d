"""Leapfrog integration with Cundall non-viscous damping (YADE ``NewtonIntegrator``, yade-formulas §4).

Per body and per DOF i (stored velocities are mid-step values v^{n-1/2}):

    a_i = f_i/m + g_i                   (free DOF; 0 on a blocked DOF, whose velocity is kept)
    a_i *= 1 - lambda sign(a_i (v_i + dt/2 a_i))          Cundall damping (yade-formulas §4)
    v += dt a ;   x += dt v             (x moves for every body, blocked or not)
    omega likewise with torque/inertia; q <- q(|omega| dt, omega/|omega|) q, normalised

With ``damp_gravity = False`` gravity is added after damping. Work bookkeeping uses the exact
discrete identity  1/2 m (v_new^2 - v_old^2) = m a dt (v_old + v_new)/2  per DOF, so the kinetic
energy changes by exactly (contact work + gravity work - damping dissipation).
"""
from __future__ import annotations

import math

import numpy as np

from refdem.compiled import module as compiled_module  # refdem.compiled.<name>, imported once
from refdem.kernels import repeat3, take_rows


def cundall_damping(acc: np.ndarray, vel: np.ndarray, dt: float, damping: float) -> np.ndarray:
    """Damped acceleration a (1 - lambda sign(a (v + dt/2 a))), per component; sign(0) = 0."""
    return acc * (1.0 - damping * np.sign(acc * (vel + 0.5 * dt * acc)))


def advance_orientations(ori: np.ndarray, angvel: np.ndarray, dt: float) -> None:
    """``q <- normalize(q(|w| dt, w/|w|) q)`` in place for every body with ``w != 0``.

    ori (N,4), angvel (N,3). The same arithmetic as :func:`demval.contract.quaternion.from_rotation_vector`,
    :func:`~demval.contract.quaternion.multiply` and :func:`~demval.contract.quaternion.normalize`, term by term
    (bit-identical), without their stacking and fancy-indexing overheads; bodies that do not spin
    (walls, bodies at rest) are left untouched.
    """
    w0, w1, w2 = angvel[:, 0], angvel[:, 1], angvel[:, 2]
    spin_sq = (w0 * w0 + w2 * w2) + w1 * w1  # = einsum("ij,ij->i", w, w)
    spinning = spin_sq != 0.0
    if not spinning.any():
        return
    # every row is computed (a row that does not spin would come out as q / |q|), and only the
    # spinning rows are written back: cheaper than gathering and scattering them
    every = bool(spinning.all())
    phi = angvel * dt
    q = ori
    p0, p1, p2 = phi[:, 0], phi[:, 1], phi[:, 2]
    angle = np.sqrt((p0 * p0 + p1 * p1) + p2 * p2)  # = np.linalg.norm(phi, axis=-1), same order
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(angle > 0.0, np.sin(half) / np.where(angle > 0.0, angle, 1.0), 0.0)
    aw = np.cos(half)
    ax, ay, az = p0 * scale, p1 * scale, p2 * scale
    bw, bx, by, bz = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.empty((len(q), 4))
    out[:, 0] = aw * bw - ax * bx - ay * by - az * bz
    out[:, 1] = aw * bx + ax * bw + ay * bz - az * by
    out[:, 2] = aw * by - ax * bz + ay * bw + az * bx
    out[:, 3] = aw * bz + ax * by - ay * bx + az * bw
    o0, o1, o2, o3 = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
    norm = np.sqrt(((o0 * o0 + o1 * o1) + o2 * o2) + o3 * o3)  # = np.linalg.norm(out, axis=-1)
    out /= np.repeat(norm, 4).reshape(-1, 4)
    if every:
        ori[...] = out
    else:
        np.copyto(ori, out, where=np.repeat(spinning, 4).reshape(-1, 4))


class NewtonIntegrator:
    """Advance velocities, positions and orientations by one step.

    The damping and gravity passes exist only when the scene has them (``damping > 0``,
    ``gravity != 0``): the choice is made once, when the pipeline is built.
    """

    def __init__(self, scene, compiled: bool = False):
        b = scene.bodies
        #: velocities and positions by :func:`refdem.compiled.newton.advance_velocities` (same bits)
        self.compiled = bool(compiled)
        self.damping = float(scene.damping)
        self.gravity = np.asarray(scene.gravity, dtype=float)
        self.has_gravity = bool(np.any(self.gravity != 0.0))
        self.damp_gravity = bool(scene.damp_gravity)
        self.free_t = ~b.blocked[:, :3]
        self.free_r = ~b.blocked[:, 3:]
        #: bodies with a blocked DOF and their blocked masks (fixed when the pipeline is built)
        self.constrained = np.flatnonzero(b.blocked.any(axis=1))
        self.blocked_t = ~self.free_t[self.constrained]
        self.blocked_r = ~self.free_r[self.constrained]
        for key in ("damping_dissipation", "gravity_work", "boundary_work"):
            scene.energy.setdefault(key, 0.0)
        self._buffers = None  # the compiled step's work arrays, kept while the number of bodies is the same
        if self.compiled:  # the loops of the thread count the pipeline is built with, as the contact passes
            from refdem.compiled import threads

            self._parallel = threads() > 1

    def __call__(self, scene) -> None:
        if self.compiled:
            self._compiled_step(scene)
            return
        b, dt = scene.bodies, scene.dt
        m = repeat3(b.mass)  # (N,3), the broadcast of mass[:, None] written out
        gravity = np.where(self.free_t, self.gravity, 0.0) if self.has_gravity else None
        acc = np.where(self.free_t, b.force / m, 0.0)
        if gravity is not None and self.damp_gravity:
            acc += gravity
        if self.damping > 0.0:
            damped = cundall_damping(acc, b.vel, dt, self.damping)
            removed, acc = acc - damped, damped
        if gravity is not None and not self.damp_gravity:
            acc += gravity
        v_mean = b.vel + 0.5 * dt * acc  # (v_old + v_new)/2
        if self.damping > 0.0:
            scene.energy["damping_dissipation"] += float(np.sum(m * removed * v_mean)) * dt
        if gravity is not None:
            scene.energy["gravity_work"] += float(np.sum(m * gravity * v_mean)) * dt
        self._boundary_work(scene)
        b.vel += dt * acc

        alpha = np.where(self.free_r, b.torque / b.inertia, 0.0)
        if self.damping > 0.0:
            undamped = alpha
            alpha = cundall_damping(alpha, b.angvel, dt, self.damping)
            w_mean = b.angvel + 0.5 * dt * alpha
            scene.energy["damping_dissipation"] += float(np.sum(b.inertia * (undamped - alpha) * w_mean) * dt)
        b.angvel += dt * alpha

        b.pos += dt * b.vel
        advance_orientations(b.ori, b.angvel, dt)

    def _compiled_step(self, scene) -> None:
        """The same step with the per-DOF loop compiled; the sums and the orientations as above
        (each ``np.add.reduce`` is the ``np.sum`` of the reference, without its Python wrapper)."""
        b, dt = scene.bodies, float(scene.dt)
        n = len(b)
        if self._buffers is None or self._buffers[0].shape[1] != n:
            self._buffers = (np.empty((3, n, 3)), np.empty(n), np.empty(n), np.empty((2, len(self.constrained), 3)))
        works, angle, half, boundary = self._buffers
        newton = compiled_module("newton")
        if not self._parallel:  # the same loops in one call (newton.one_thread_update), then the sums
            zero, some, finite = newton.one_thread_update(
                self.constrained, self.blocked_t, self.blocked_r, b.force, b.torque, b.mass, b.inertia, self.free_t,
                self.free_r, self.gravity, self.has_gravity, self.damp_gravity, self.damping, dt, b.vel, b.angvel, b.pos,
                works, boundary, angle, half)
            if len(self.constrained):
                self._add_boundary_work(scene, boundary, zero)
        else:
            if len(self.constrained):  # reads the velocities before the update, as above
                self._compiled_boundary_work(newton, scene, boundary)
            newton.loops(True)[0](b.force, b.torque, b.mass, b.inertia, self.free_t, self.free_r, self.gravity,
                                  self.has_gravity, self.damp_gravity, self.damping, dt, b.vel, b.angvel, b.pos, works[0],
                                  works[1], works[2])
        energy, add = scene.energy, np.add.reduce
        if self.damping > 0.0:
            energy["damping_dissipation"] += float(add(works[0], None)) * dt
        if self.has_gravity:
            energy["gravity_work"] += float(add(works[1], None)) * dt
        if self.damping > 0.0:
            energy["damping_dissipation"] += float(add(works[2], None) * dt)
        if self._parallel:
            compiled_orientations(newton, b.ori, b.angvel, dt, angle, half, True)
        elif some:
            turn_with_numpy_sines(newton, b.ori, b.angvel, dt, angle, half, finite, False)

    def _compiled_boundary_work(self, newton, scene, products) -> None:
        """:meth:`_boundary_work` with the products of its two ``np.where`` compiled; the same sums.

        When every product is zero (walls at rest) the work added is -(+-0) - (+-0) = +-0, which
        leaves every total but -0 with its bits (x + +-0 = x for x != 0, +0 + +-0 = +0): nothing to add."""
        b = scene.bodies
        zero = newton.boundary_products(self.constrained, self.blocked_t, self.blocked_r, b.force, b.vel, b.torque,
                                        b.angvel, products[0], products[1])
        self._add_boundary_work(scene, products, zero)

    @staticmethod
    def _add_boundary_work(scene, products, zero: bool) -> None:
        """The sums of the boundary ``products`` (2,C,3) into the work; ``zero``: every product is zero."""
        total = scene.energy["boundary_work"]
        if zero and (total != 0.0 or math.copysign(1.0, total) > 0.0):
            return
        w = -np.add.reduce(products[0], None) - np.add.reduce(products[1], None)
        scene.energy["boundary_work"] += float(w) * scene.dt

    def _boundary_work(self, scene) -> None:
        """Work of whatever imposes the velocity of blocked DOFs: -(contact force) . v dt.

        Only the bodies with a blocked DOF (the walls, a few) are looked at."""
        c = self.constrained
        if len(c) == 0:
            return
        b = scene.bodies
        # a DOF at rest adds f 0 = 0 in its place of the sum (the same sum as leaving it out by a
        # mask of the moving DOFs; finite forces: a non-finite one is an instability anyway)
        vel, angvel = take_rows(b.vel, c), take_rows(b.angvel, c)
        w = -np.sum(np.where(self.blocked_t, take_rows(b.force, c) * vel, 0.0)) - np.sum(
            np.where(self.blocked_r, take_rows(b.torque, c) * angvel, 0.0))
        scene.energy["boundary_work"] += float(w) * scene.dt


def compiled_orientations(newton, ori, angvel, dt: float, angle, half, parallel: bool) -> None:
    """:func:`advance_orientations` with its products compiled and NumPy's sin and cos (same bits);
    ``newton``: refdem.compiled.newton, ``angle``/``half``: (N,) work arrays, ``parallel``: the loops' form."""
    some, _, finite = newton.rotation_halves(angvel, dt, angle, half)
    if some:
        turn_with_numpy_sines(newton, ori, angvel, dt, angle, half, finite, parallel)


def turn_with_numpy_sines(newton, ori, angvel, dt: float, angle, half, finite: bool, parallel: bool) -> None:
    """The second half of :func:`compiled_orientations`, after ``newton.rotation_halves`` found a body
    spinning: NumPy's sin and cos of ``half`` (``finite``: every half finite, else NumPy's warnings off),
    then the compiled quaternion products."""
    if finite:
        sin_half = np.sin(half)
    else:
        with np.errstate(invalid="ignore", divide="ignore"):
            sin_half = np.sin(half)
    newton.loops(parallel)[1](ori, angvel, dt, angle, sin_half, np.cos(half))
