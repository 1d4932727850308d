"""Leapfrog in a deforming periodic cell (YADE ``NewtonIntegrator`` with ``Cell.homoDeform``).

The step of refdem.integrator (yade-formulas §4) with the terms of the homogeneous deformation
(pkg/dem/NewtonIntegrator.cpp ``action``, ``leapfrogTranslate``, ``leapfrogSphericalRotate``;
docs/periodic.md §3). With L the velocity gradient of this step (a deferred assignment
``next_vel_grad`` takes effect first), L_prev that of the previous step, ΔL = L - L_prev:

    u   = v - L_prev x                       fluctuation velocity: the damping sign uses it   (N1)
    a   = damp(f/m, u) + L_prev v            convective term, homo_deform = 2                 (N2)
    v  += dt a ;  v += ΔL x                  velocity jump of the mean field, homo_deform >= 1 (N3)
    x  += dt v
    ω  += dt α ;  ω += axial(ΔL)             the cell's change of spin, homo_deform >= 1      (N4)
    q  <- q(|ω| dt, ω/|ω|) q

then L_prev <- L. With L = const from the first step, (N2)-(N3) give every body the affine
velocity v = L x on the first step and keep x^n = (I + dt L)^n x^0, the same product as the cell's
H^n (refdem.periodic.cell P2): a lattice deforms affinely. Gravity and energy bookkeeping are not
part of the periodic step (a periodic scene has no gravity here; refused when set).
"""
from __future__ import annotations

import numpy as np

from refdem.compiled import module as compiled_module  # refdem.compiled.<name>, imported once
from refdem.compiled import threads
from refdem.integrator import advance_orientations, compiled_orientations, cundall_damping
from refdem.periodic.cell import axial_vector, rows_times


def gradient_times(matrix: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """(3,3), (N,3) -> (N,3) rows M v: L_prev x of (N1), L_prev v of (N2)."""
    return rows_times(matrix, vectors)


def mean_field_jump(d_vel_grad: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(N,3) ΔL x, the velocity jump of (N3) when the velocity gradient changes."""
    return gradient_times(d_vel_grad, pos)


class PeriodicNewton:
    """Advance velocities, positions and orientations of every body by one step in the cell;
    ``compiled``: the same step in the compiled loops of refdem.compiled.newton (the same bits):
    :func:`~refdem.compiled.newton.advance_in_cell`, then ``NewtonIntegrator``'s compiled
    orientation update."""

    def __init__(self, scene, compiled: bool = False):
        if np.any(np.asarray(scene.gravity) != 0.0):
            raise ValueError("periodic scene: gravity must be (0, 0, 0) (not supported in the periodic cell)")
        self.cell = scene.cell
        self.compiled = bool(compiled)
        self.damping = float(scene.damping)
        self.free_t = ~scene.bodies.blocked[:, :3]
        self.free_r = ~scene.bodies.blocked[:, 3:]
        self._parallel = self._angle = self._half = None  # the loops' form and the orientations' work arrays

    def __call__(self, scene) -> None:
        cell, b, dt = self.cell, scene.bodies, scene.dt
        if cell.next_vel_grad is not None:  # YADE: nextVelGrad applied here, after the contact loop
            cell.vel_grad, cell.next_vel_grad = cell.next_vel_grad, None
        homo = cell.homo_deform
        d_vel_grad = cell.vel_grad - cell.prev_vel_grad
        if self.compiled:
            self._compiled_step(b, homo, d_vel_grad, float(dt))
            cell.prev_vel_grad = cell.vel_grad.copy()
            return
        acc = np.where(self.free_t, b.force / b.mass[:, None], 0.0)
        if self.damping > 0.0:
            fluctuation = b.vel - gradient_times(cell.prev_vel_grad, b.pos)  # (N1)
            acc = cundall_damping(acc, fluctuation, dt, self.damping)
        if homo > 1:
            acc = acc + gradient_times(cell.prev_vel_grad, b.vel)  # (N2)
        b.vel += dt * acc
        if homo > 0:
            b.vel += mean_field_jump(d_vel_grad, b.pos)  # (N3)
        b.pos += dt * b.vel

        alpha = np.where(self.free_r, b.torque / b.inertia, 0.0)
        if self.damping > 0.0:
            alpha = cundall_damping(alpha, b.angvel, dt, self.damping)
        b.angvel += dt * alpha
        if homo > 0:
            b.angvel += axial_vector(d_vel_grad)  # (N4)
        advance_orientations(b.ori, b.angvel, dt)
        cell.prev_vel_grad = cell.vel_grad.copy()

    def _compiled_step(self, b, homo: int, d_vel_grad: np.ndarray, dt: float) -> None:
        """The same step in the compiled loop (refdem.compiled.newton.advance_in_cell, chosen once:
        ``cell_loop``), given the matrix products above, made here by the same NumPy calls on the
        same arrays (same bits); the orientation update's work arrays are kept."""
        n = len(b.ori)
        if self._angle is None or len(self._angle) != n:  # chosen at the first step, kept
            self._parallel = threads() > 1
            self._angle, self._half = np.empty(n), np.empty(n)
        newton = compiled_module("newton")
        prev = self.cell.prev_vel_grad
        mean_vel = gradient_times(prev, b.pos) if self.damping > 0.0 else _NO_ROWS
        convective = gradient_times(prev, b.vel) if homo > 1 else _NO_ROWS
        jump = mean_field_jump(d_vel_grad, b.pos) if homo > 0 else _NO_ROWS
        spin_jump = axial_vector(d_vel_grad) if homo > 0 else np.zeros(3)
        newton.cell_loop(self._parallel)(b.force, b.mass, self.free_t, self.damping, dt, mean_vel, convective, jump,
                                         b.vel, b.pos, b.torque, b.inertia, self.free_r, spin_jump, b.angvel)
        compiled_orientations(newton, b.ori, b.angvel, dt, self._angle, self._half, self._parallel)


_NO_ROWS = np.empty((0, 3))
