"""Stress- or strain-controlled deformation of the cell (YADE ``PeriTriaxController``).

pkg/dem/PeriIsoCompressor.cpp ``PeriTriaxController::action`` and ``strainStressStiffUpdate``
(docs/periodic.md §5). The engine runs after the contact loop and before Newton, and writes the
diagonal of the cell's velocity gradient in place, so the rate it computes acts in this very step
(Newton's velocity jump) and moves the cell at the next step's prologue. Per axis i, with the
cell sizes l, the face areas A_i = l_j l_k, dt the step:

    every ``glob_update`` steps (and while some stiffness is 0):
        eps_i   = ln F_ii                                  total log strain                 (C1)
        K_i     = mean_c ( |n_i| kn + (1 - |n_i|) ks )      over the real contacts           (C2)
        sigma   = cell stress (refdem.periodic.stress, S1);  s_i = sigma_ii
    stress axis (bit i of stress_mask): r = (goal_i - s_i) A_i / K_i / dt   (K_i = 1 if 0)  (C3)
    strain axis:                        r = (exp(goal_i - eps_i) - 1) / dt                  (C4)
    r <- (1 - grow_damping) r + 0.8 r_prev ;  |r| <= max_strain_rate_i ;                    (C5)
    r >= -(l_i - 2.1 span_i)/dt  (the cell never shrinks below 2.1 body spans);  L_ii = r
    eps_i += r dt  (prediction between updates);  s_i += (r dt / l_i) K_i / A_i  (stress axes with K_i > 0)
    reached: every stress axis |s_i - goal_i| <= rel_stress_tol |goal_i| (goal != 0) and
             <= abs_stress_tol; every strain axis within 1e-6 (relative and absolute) of its goal;
    done when reached and the unbalanced force (refreshed on update steps) < max_unbalanced.

``max_body_span`` is taken as the largest sphere diameter (YADE reads the bodies' bounding boxes,
which the collider's Verlet distance may enlarge: it only matters for the 2.1-span limit).
"""
from __future__ import annotations

import math

import numpy as np

from refdem.compiled import module as compiled_module
from refdem.kernels import take_rows
from refdem.periodic.stress import cell_stress, unbalanced


class PeriTriaxController:
    """Engine driving the diagonal of ``scene.cell.vel_grad`` (YADE ``PeriTriaxController``, defaults alike).

    Parameters
    ----------
    goal : (3,) stress [Pa, tension positive] on stress axes, total log strain on the others
    stress_mask : int, bit i set = axis i is stress-controlled
    max_strain_rate : (3,) [1/s];  max_unbalanced, abs_stress_tol [Pa], rel_stress_tol [-]
    grow_damping : the 0.75 of (C5) is 1 - grow_damping;  glob_update : steps between updates

    Attributes (as YADE's): stress, strain, stiff, strain_rate, prev_grow (3,); stress_tensor (3,3);
    curr_unbalanced; ``done`` is True from the first step the goal is reached and balanced,
    ``done_step`` that step. ``compiled`` (set by :class:`refdem.periodic.run.PeriodicRun` with
    compiled kernels): the sums of (C2), (S1) and the unbalanced force in the compiled loops of
    refdem.compiled.periodic_cell, with the same bits.
    """

    def __init__(self, goal=(0.0, 0.0, 0.0), stress_mask: int = 0, max_strain_rate=(1.0, 1.0, 1.0),
                 max_unbalanced: float = 1e-4, abs_stress_tol: float = 1e3, rel_stress_tol: float = 3e-5,
                 grow_damping: float = 0.25, glob_update: int = 5):
        self.goal = _vector3("goal", goal)
        if not (isinstance(stress_mask, int) and 0 <= stress_mask <= 7):
            raise ValueError(f"controller stress_mask: {stress_mask!r} must be an integer in [0, 7]")
        self.stress_mask = stress_mask
        self.max_strain_rate = _vector3("max_strain_rate", max_strain_rate, positive=True)
        for name, value in (("max_unbalanced", max_unbalanced), ("abs_stress_tol", abs_stress_tol),
                            ("rel_stress_tol", rel_stress_tol)):
            if not value > 0.0:
                raise ValueError(f"controller {name}: {value!r} must be > 0")
        if not 0.0 <= grow_damping <= 1.0:
            raise ValueError(f"controller grow_damping: {grow_damping!r} must be in [0, 1]")
        if not (isinstance(glob_update, int) and glob_update >= 1):
            raise ValueError(f"controller glob_update: {glob_update!r} must be an integer >= 1")
        self.max_unbalanced, self.abs_stress_tol, self.rel_stress_tol = max_unbalanced, abs_stress_tol, rel_stress_tol
        self.grow_damping, self.glob_update = float(grow_damping), glob_update
        self.stress = np.zeros(3)
        self.strain = np.zeros(3)
        self.stiff = np.zeros(3)
        self.strain_rate = np.zeros(3)
        self.prev_grow = np.zeros(3)
        self.stress_tensor = np.zeros((3, 3))
        self.max_body_span = np.zeros(3)
        self.curr_unbalanced = math.nan
        self.done, self.done_step = False, None
        self.compiled = False

    def stress_controlled(self, axis: int) -> bool:
        return bool(self.stress_mask & (1 << axis))

    def update(self, scene) -> None:
        """(C1), (C2) and the cell stress (YADE ``strainStressStiffUpdate``)."""
        cell = scene.cell
        self.strain = np.log(np.diag(cell.trsf))
        table = scene.contacts.get("sphere_sphere")
        idx = table.real_ids() if table is not None else np.zeros(0, np.int64)
        if len(idx) and self.compiled:
            total = np.empty(3)
            h = table.history
            compiled_module("periodic_cell").stiffness_sum(idx, h["normal"], h["kn"], h["ks"], total)
            self.stiff = total / len(idx)
        elif len(idx):
            n = np.abs(take_rows(table.history["normal"], idx))
            kn, ks = table.history["kn"].take(idx)[:, None], table.history["ks"].take(idx)[:, None]
            self.stiff = np.sum(n * kn + (1.0 - n) * ks, axis=0) / len(idx)
        else:
            self.stiff = np.zeros(3)
        self.stress_tensor = cell_stress(scene, self.compiled, idx)
        self.stress = np.diag(self.stress_tensor).copy()

    def __call__(self, scene) -> None:
        # the per-axis arithmetic on Python floats: the IEEE operations of NumPy's float64 scalars,
        # in the same order, without their per-operation cost
        cell, dt = scene.cell, scene.dt
        size = cell.size.tolist()
        area = (size[1] * size[2], size[0] * size[2], size[0] * size[1])
        if self.max_body_span[0] <= 0.0:
            self.max_body_span[:] = 2.0 * float(scene.bodies.radius.max())
        span = self.max_body_span.tolist()
        if any(2.1 * span[axis] > size[axis] for axis in range(3)):
            raise ValueError(f"periodic cell {cell.size} smaller than 2.1 body spans {2.1 * self.max_body_span}")
        do_update = scene.step % self.glob_update == 0
        if do_update or self.stiff.min() <= 0.0:
            self.update(scene)
        stress, strain, stiff = self.stress.tolist(), self.strain.tolist(), self.stiff.tolist()
        goals, prev_grow, max_rate = self.goal.tolist(), self.prev_grow.tolist(), self.max_strain_rate.tolist()
        rates = [0.0, 0.0, 0.0]
        reached = True
        for axis in range(3):
            goal = goals[axis]
            if self.stress_mask & (1 << axis):  # (C3)
                axis_stiff = stiff[axis] if stiff[axis] > 0.0 else 1.0
                rate = 1.0 / dt * (goal - stress[axis]) * area[axis] / axis_stiff
            else:  # (C4)
                rate = (math.exp(goal - strain[axis]) - 1.0) / dt
            rate = (1.0 - self.grow_damping) * rate + 0.8 * prev_grow[axis]  # (C5)
            if abs(rate) > max_rate[axis]:
                rate = math.copysign(max_rate[axis], rate)
            rate = max(rate, -(size[axis] - 2.1 * span[axis]) / dt)
            cell.vel_grad[axis, axis] = rates[axis] = rate
            strain[axis] += rate * dt
            if self.stress_mask & (1 << axis):
                current, rel_tol, abs_tol = stress[axis], self.rel_stress_tol, self.abs_stress_tol
            else:
                current, rel_tol, abs_tol = strain[axis], 1e-6, 1e-6
            if (goal != 0.0 and abs((current - goal) / goal) > rel_tol) or abs(current - goal) > abs_tol:
                reached = False
        for axis in range(3):
            if stiff[axis] > 0.0:
                stress[axis] += (rates[axis] * dt / size[axis]) * (stiff[axis] / area[axis])
        self.stress[:], self.strain[:] = stress, strain
        self.strain_rate = np.array(rates)
        self.prev_grow = self.strain_rate.copy()
        if reached:
            if do_update or self.curr_unbalanced < 0.0:
                self.curr_unbalanced = unbalanced(scene, self.compiled)
            if self.curr_unbalanced < self.max_unbalanced and not self.done:
                self.done, self.done_step = True, scene.step


def _vector3(name: str, value, positive: bool = False) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"controller {name}: expected 3 finite numbers, got {value!r}")
    if positive and not np.all(v > 0.0):
        raise ValueError(f"controller {name}: {value!r} must be > 0 on every axis")
    return v
