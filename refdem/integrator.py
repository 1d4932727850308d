"""Leapfrog integration with Cundall non-viscous damping (YADE ``NewtonIntegrator``, yade-facts §4).

Per body and per DOF i (stored velocities are mid-step values v^{n-1/2}):

    a_i = f_i/m + g_i                   (free DOF; 0 on a blocked DOF, whose velocity is kept)
    a_i *= 1 - lambda sign(a_i (v_i + dt/2 a_i))          Cundall damping (yade-facts §4)
    v += dt a ;   x += dt v             (x moves for every body, blocked or not)
    omega likewise with torque/inertia; q <- q(|omega| dt, omega/|omega|) q, normalised

With ``damp_gravity = False`` gravity is added after damping. Work bookkeeping uses the exact
discrete identity  1/2 m (v_new^2 - v_old^2) = m a dt (v_old + v_new)/2  per DOF, so the kinetic
energy changes by exactly (contact work + gravity work - damping dissipation).
"""
from __future__ import annotations

import numpy as np

from refdem import quaternion


def cundall_damping(acc: np.ndarray, vel: np.ndarray, dt: float, damping: float) -> np.ndarray:
    """Damped acceleration a (1 - lambda sign(a (v + dt/2 a))), per component; sign(0) = 0."""
    return acc * (1.0 - damping * np.sign(acc * (vel + 0.5 * dt * acc)))


class NewtonIntegrator:
    """Advance velocities, positions and orientations by one step.

    The damping and gravity passes exist only when the scene has them (``damping > 0``,
    ``gravity != 0``): the choice is made once, when the pipeline is built.
    """

    def __init__(self, scene):
        b = scene.bodies
        self.damping = float(scene.damping)
        self.gravity = np.asarray(scene.gravity, dtype=float)
        self.has_gravity = bool(np.any(self.gravity != 0.0))
        self.damp_gravity = bool(scene.damp_gravity)
        self.free_t = ~b.blocked[:, :3]
        self.free_r = ~b.blocked[:, 3:]
        for key in ("damping_dissipation", "gravity_work", "boundary_work"):
            scene.energy.setdefault(key, 0.0)

    def __call__(self, scene) -> None:
        b, dt = scene.bodies, scene.dt
        m = b.mass[:, None]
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
        spinning = np.flatnonzero(np.einsum("ij,ij->i", b.angvel, b.angvel) != 0.0)
        if len(spinning):
            dq = quaternion.from_rotation_vector(b.angvel[spinning] * dt)
            b.ori[spinning] = quaternion.normalize(quaternion.multiply(dq, b.ori[spinning]))

    def _boundary_work(self, scene) -> None:
        """Work of whatever imposes the velocity of blocked DOFs: -(contact force) . v dt."""
        b = scene.bodies
        moving_t = ~self.free_t & (b.vel != 0.0)
        moving_r = ~self.free_r & (b.angvel != 0.0)
        if moving_t.any() or moving_r.any():
            w = -np.sum(np.where(moving_t, b.force * b.vel, 0.0)) - np.sum(np.where(moving_r, b.torque * b.angvel, 0.0))
            scene.energy["boundary_work"] += float(w) * scene.dt
