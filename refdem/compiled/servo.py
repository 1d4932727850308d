"""The servo walls of :class:`refdem.lab.triaxial.TriaxialStressController` in one compiled call (Numba).

:meth:`~refdem.lab.triaxial.TriaxialStressController.control_walls` and
:func:`~refdem.lab.triaxial.box_size` are the reference (yade-formulas §7.1); :func:`control_walls`
does their arithmetic wall by wall, each product and sum in the reference's order and with NumPy's
rules (``np.sign``, ``np.minimum`` propagating a NaN, ``inf`` for a wall without stiffness), so the
wall velocities and the servo's memory are the same bits (tests/refdem/test_compiled_servo.py).
"""
from __future__ import annotations

import math

import numba

from refdem.compiled.newton import _sign  # np.sign (a NaN stays NaN), one home with Newton's damping

_jit = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy")


@_jit
def box_size(pos, walls, thickness, size):
    """``size`` (3,) = centre distance of each wall pair minus the thickness (walls in TSC order)."""
    size[0] = pos[walls[1], 0] - pos[walls[0], 0] - thickness
    size[1] = pos[walls[3], 1] - pos[walls[2], 1] - thickness
    size[2] = pos[walls[5], 2] - pos[walls[4], 2] - thickness


@_jit
def control_walls(force, vel, walls, servo, rate, still, axis, sign, normals, goal, size, stiffness, previous,
                  memory, max_vel, stress_damping, strain_damping, dt):
    """The velocity of every wall (``vel`` rows of ``walls``) and the memory ``previous`` (6,3) of
    the stress-controlled ones (``memory``: SERVO_MEMORY): stress servo (walls ``servo``),
    strain-rate ramp (``rate``), still."""
    w, h, d = size[0], size[1], size[2]
    per_axis0, per_axis1, per_axis2 = goal[0] * h * d, goal[1] * w * d, goal[2] * h * w  # target_forces
    total = h + w + d  # axis_max_velocities
    keep = 1.0 - stress_damping
    for q in range(servo.shape[0]):
        k = servo[q]
        a = axis[k]
        body = walls[k]
        per_axis = per_axis0 if a == 0 else (per_axis1 if a == 1 else per_axis2)
        excess = sign[k] * (force[body, a] - sign[k] * per_axis)
        max_step = 3.0 * size[a] / total * max_vel * dt
        by_stiffness = abs(excess) / stiffness[k] if stiffness[k] != 0.0 else math.inf  # servo_translation
        cap = by_stiffness if (by_stiffness <= max_step or by_stiffness != by_stiffness) else max_step
        tr = _sign(excess) * cap
        for j in range(3):  # servo_memory
            previous[k, j] = (keep * tr) * normals[k, j] + memory * previous[k, j]
            vel[body, j] = previous[k, j] / dt
    ramp = 1.0 - strain_damping
    for q in range(rate.shape[0]):  # strain_rate_velocity
        k = rate[q]
        a = axis[k]
        body = walls[k]
        v = vel[body, a]
        vel[body, a] = v + (-sign[k] * 0.5 * goal[a] * size[a] - v) * ramp
    for q in range(still.shape[0]):
        body = walls[still[q]]
        for j in range(3):
            vel[body, j] = 0.0
