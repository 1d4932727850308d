"""Newton's translational and rotational update in one compiled loop (Numba).

The arithmetic of :class:`refdem.integrator.NewtonIntegrator` (leapfrog with Cundall damping,
yade-facts §4), element by element in its order; the per-DOF products of the work bookkeeping are
written to arrays and summed by NumPy as the reference sums them, so the energies are the same
bits too. The orientation update (sines and cosines) stays NumPy: whether a compiled ``sin``
rounds as NumPy's does is not guaranteed on every machine.
"""
from __future__ import annotations

import numba

_jit = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy")


@_jit
def _sign(x):
    """np.sign: -1, 0, 1 (NaN stays NaN)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return x


@_jit
def advance_velocities(force, torque, mass, inertia, free_t, free_r, gravity, has_gravity, damp_gravity,
                       damping, dt, vel, angvel, pos, work_damping_t, work_gravity, work_damping_r):
    """vel, angvel and pos (N,3) advanced in place; ``work_*`` (N,3) receive m a_removed v_mean,
    m g v_mean and I alpha_removed w_mean per DOF (when damping / gravity are on)."""
    half_dt = 0.5 * dt
    damped = damping > 0.0
    for b in range(vel.shape[0]):
        m = mass[b]
        for k in range(3):
            free = free_t[b, k]
            g = gravity[k] if free else 0.0
            a = force[b, k] / m if free else 0.0
            if has_gravity and damp_gravity:
                a = a + g
            removed = 0.0
            if damped:  # a (1 - lambda sign(a (v + dt/2 a)))
                d = a * (1.0 - damping * _sign(a * (vel[b, k] + half_dt * a)))
                removed = a - d
                a = d
            if has_gravity and not damp_gravity:
                a = a + g
            v_mean = vel[b, k] + half_dt * a
            if damped:
                work_damping_t[b, k] = m * removed * v_mean
            if has_gravity:
                work_gravity[b, k] = m * g * v_mean
            vel[b, k] = vel[b, k] + dt * a
        for k in range(3):
            alpha = torque[b, k] / inertia[b, k] if free_r[b, k] else 0.0
            if damped:
                undamped = alpha
                alpha = alpha * (1.0 - damping * _sign(alpha * (angvel[b, k] + half_dt * alpha)))
                work_damping_r[b, k] = inertia[b, k] * (undamped - alpha) * (angvel[b, k] + half_dt * alpha)
            angvel[b, k] = angvel[b, k] + dt * alpha
        for k in range(3):
            pos[b, k] = pos[b, k] + dt * vel[b, k]
