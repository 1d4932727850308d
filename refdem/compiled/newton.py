"""Newton's translational and rotational update in one compiled loop (Numba).

The arithmetic of :class:`refdem.integrator.NewtonIntegrator` (leapfrog with Cundall damping,
yade-formulas §4), element by element in its order; the per-DOF products of the work bookkeeping are
written to arrays and summed by NumPy as the reference sums them, so the energies are the same
bits too. In the orientation update only the sines and cosines stay NumPy (whether a compiled
``sin`` rounds as NumPy's does is not guaranteed on every machine): the angles before them and the
quaternion products after them are compiled (:func:`rotation_halves`, :func:`turn_orientations`).
"""
from __future__ import annotations

import math

import numba

_jit = numba.njit(cache=True, fastmath=False, boundscheck=False, error_model="numpy")
#: the same loops over bodies compiled with ``parallel=True`` (their ``prange`` then splits the
#: bodies over threads; each body's arithmetic is unchanged, so are the bits). Not cached on disk:
#: Numba's cache keys a function by its source, which both forms share.
_pjit = numba.njit(cache=False, fastmath=False, boundscheck=False, error_model="numpy", parallel=True)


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


def _advance_velocities(force, torque, mass, inertia, free_t, free_r, gravity, has_gravity, damp_gravity,
                       damping, dt, vel, angvel, pos, work_damping_t, work_gravity, work_damping_r):
    """vel, angvel and pos (N,3) advanced in place; ``work_*`` (N,3) receive m a_removed v_mean,
    m g v_mean and I alpha_removed w_mean per DOF (when damping / gravity are on)."""
    half_dt = 0.5 * dt
    damped = damping > 0.0
    for b in numba.prange(vel.shape[0]):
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


@_jit
def boundary_products(constrained, blocked_t, blocked_r, force, vel, torque, angvel, out_t, out_r):
    """The two arrays :meth:`refdem.integrator.NewtonIntegrator._boundary_work` sums: per constrained
    body c (row k of ``constrained``) and DOF, ``f v`` where that DOF is blocked, else 0 (its
    ``np.where``); NumPy then sums them as the reference does. -> True when every product is
    zero (+0 or -0: a fixed wall), whose sums add nothing to the work."""
    zero = True
    for k in range(constrained.shape[0]):
        c = constrained[k]
        for d in range(3):
            out_t[k, d] = force[c, d] * vel[c, d] if blocked_t[k, d] else 0.0
            out_r[k, d] = torque[c, d] * angvel[c, d] if blocked_r[k, d] else 0.0
            zero = zero and out_t[k, d] == 0.0 and out_r[k, d] == 0.0
    return zero


@_jit
def rotation_halves(angvel, dt, angle, half):
    """First half of :func:`refdem.integrator.advance_orientations`: ``angle`` = |w dt| and
    ``half`` = angle/2 per body, in its order (products and sqrt, exact in IEEE arithmetic);
    returns (some body spins, every body spins, every half finite). The sines and cosines of
    ``half`` are NumPy's."""
    some = False
    every = True
    finite = True
    for b in range(angvel.shape[0]):
        w0, w1, w2 = angvel[b, 0], angvel[b, 1], angvel[b, 2]
        spinning = ((w0 * w0 + w2 * w2) + w1 * w1) != 0.0
        some = some or spinning
        every = every and spinning
        p0, p1, p2 = w0 * dt, w1 * dt, w2 * dt
        angle[b] = math.sqrt((p0 * p0 + p1 * p1) + p2 * p2)
        half[b] = 0.5 * angle[b]
        finite = finite and math.isfinite(half[b])
    return some, every, finite


def _turn_orientations(ori, angvel, dt, angle, sin_half, cos_half):
    """Second half: ``q <- normalize(q(|w| dt, w/|w|) q)`` for every spinning body, in place, with
    the reference's products in its order (``sin_half``, ``cos_half``: NumPy's of ``half``)."""
    for b in numba.prange(ori.shape[0]):
        w0, w1, w2 = angvel[b, 0], angvel[b, 1], angvel[b, 2]
        if not ((w0 * w0 + w2 * w2) + w1 * w1) != 0.0:
            continue  # a body that does not spin keeps its orientation
        scale = sin_half[b] / angle[b] if angle[b] > 0.0 else 0.0
        aw = cos_half[b]
        ax, ay, az = (w0 * dt) * scale, (w1 * dt) * scale, (w2 * dt) * scale
        bw, bx, by, bz = ori[b, 0], ori[b, 1], ori[b, 2], ori[b, 3]
        o0 = aw * bw - ax * bx - ay * by - az * bz
        o1 = aw * bx + ax * bw + ay * bz - az * by
        o2 = aw * by - ax * bz + ay * bw + az * bx
        o3 = aw * bz + ax * by - ay * bx + az * bw
        norm = math.sqrt(((o0 * o0 + o1 * o1) + o2 * o2) + o3 * o3)
        ori[b, 0], ori[b, 1], ori[b, 2], ori[b, 3] = o0 / norm, o1 / norm, o2 / norm, o3 / norm


def _advance_in_cell(force, mass, free_t, damping, dt, mean_vel, convective, jump, vel, pos, torque, inertia, free_r,
                     spin_jump, angvel):
    """The step of :class:`refdem.periodic.newton.PeriodicNewton` (N1-N4), per body in its order:
    vel, pos and angvel (N,3) advanced in place. The matrix products are the reference's, made by
    NumPy before the loop: ``mean_vel`` L_prev x (N1, no rows without damping), ``convective``
    L_prev v (N2, no rows unless homoDeform = 2), ``jump`` ΔL x (N3) and ``spin_jump`` (3,)
    axial(ΔL) (N4) (no rows for homoDeform = 0)."""
    half_dt = 0.5 * dt
    damped = damping > 0.0
    has_convective = convective.shape[0] > 0
    has_jump = jump.shape[0] > 0
    for b in numba.prange(vel.shape[0]):
        m = mass[b]
        for k in range(3):
            a = force[b, k] / m if free_t[b, k] else 0.0
            if damped:  # the sign of the fluctuation u = v - L_prev x (N1)
                u = vel[b, k] - mean_vel[b, k]
                a = a * (1.0 - damping * _sign(a * (u + half_dt * a)))
            if has_convective:
                a = a + convective[b, k]
            v = vel[b, k] + dt * a
            if has_jump:
                v = v + jump[b, k]
            vel[b, k] = v
        for k in range(3):
            pos[b, k] = pos[b, k] + dt * vel[b, k]
        for k in range(3):
            alpha = torque[b, k] / inertia[b, k] if free_r[b, k] else 0.0
            if damped:
                alpha = alpha * (1.0 - damping * _sign(alpha * (angvel[b, k] + half_dt * alpha)))
            w = angvel[b, k] + dt * alpha
            if has_jump:
                w = w + spin_jump[k]
            angvel[b, k] = w


_SOURCES = {"velocities": _advance_velocities, "orientations": _turn_orientations, "cell": _advance_in_cell}
_ONE_THREAD = {name: _jit(source) for name, source in _SOURCES.items()}
_PARALLEL = {}


def _loop(name: str):
    """The compiled loop ``name``, in its parallel form when :func:`refdem.compiled.threads` > 1."""
    from refdem.compiled import threads

    if threads() == 1:
        return _ONE_THREAD[name]
    if name not in _PARALLEL:
        _PARALLEL[name] = _pjit(_SOURCES[name])
    return _PARALLEL[name]


def loops(parallel: bool) -> tuple:
    """(velocities, orientations): the one-thread loops, or their parallel forms."""
    if not parallel:
        return _ONE_THREAD["velocities"], _ONE_THREAD["orientations"]
    for name, source in (("velocities", _advance_velocities), ("orientations", _turn_orientations)):
        if name not in _PARALLEL:
            _PARALLEL[name] = _pjit(source)
    return _PARALLEL["velocities"], _PARALLEL["orientations"]


_advance_velocities_one_thread = _ONE_THREAD["velocities"]


@_jit
def one_thread_update(constrained, blocked_t, blocked_r, force, torque, mass, inertia, free_t, free_r, gravity,
                      has_gravity, damp_gravity, damping, dt, vel, angvel, pos, works, boundary, angle, half):
    """The compiled part of :meth:`refdem.integrator.NewtonIntegrator._compiled_step` on one thread, in one
    call from Python, in its order: :func:`boundary_products` (``boundary`` (2,C,3), from the velocities
    before the update; only with constrained bodies), :func:`_advance_velocities` (``works`` (3,N,3)),
    :func:`rotation_halves`; -> (every boundary product zero, some body spins, every half finite)."""
    zero = True
    if constrained.shape[0] > 0:
        zero = boundary_products(constrained, blocked_t, blocked_r, force, vel, torque, angvel, boundary[0], boundary[1])
    _advance_velocities_one_thread(force, torque, mass, inertia, free_t, free_r, gravity, has_gravity, damp_gravity,
                                   damping, dt, vel, angvel, pos, works[0], works[1], works[2])
    some, _, finite = rotation_halves(angvel, dt, angle, half)
    return zero, some, finite


def advance_velocities(*args):
    """:func:`_advance_velocities` (one thread, or in parallel)."""
    return _loop("velocities")(*args)


def turn_orientations(*args):
    """:func:`_turn_orientations` (one thread, or in parallel)."""
    return _loop("orientations")(*args)


def advance_in_cell(*args):
    """:func:`_advance_in_cell` (one thread, or in parallel)."""
    return _loop("cell")(*args)


def cell_loop(parallel: bool):
    """:func:`_advance_in_cell` compiled for one thread, or its parallel form: chosen once by the
    periodic Newton (:class:`refdem.periodic.newton.PeriodicNewton`) instead of at every call."""
    if not parallel:
        return _ONE_THREAD["cell"]
    if "cell" not in _PARALLEL:
        _PARALLEL["cell"] = _pjit(_SOURCES["cell"])
    return _PARALLEL["cell"]
