"""A periodic scene and its step: ``PeriodicRun(...)``, ``run.run(steps)``.

The step, in YADE's order (core/Scene.cpp ``moveToNextTimeStep``; docs/periodic.md §0)::

    cell prologue (refdem.periodic.cell P1-P3) -> ForceResetter -> collider (images)
    -> contact loop (periodic sphere geometry, FrictPhys, Cundall-Strack) -> [PeriTriaxController]
    -> Newton with the homogeneous deformation

Spheres only, linear frictional contacts (YADE FrictMat). The NumPy functors are the reference;
with compiled kernels (``kernels``, chosen as in the walled runs: ``auto`` = compiled when Numba
imports unless ``REFDEM_KERNELS=numpy``, refdem.compiled.use_compiled) the contact loop runs
:class:`refdem.compiled.periodic_contacts.PeriodicContactPass` instead, on ``REFDEM_THREADS``
threads, with the same bits. This is the engine-level API the periodic tests use.
"""
from __future__ import annotations

import numpy as np

from refdem import compiled
from refdem.engines import ForceResetter, InteractionLoop, Simulation
from refdem.interactions import ContactTable
from refdem.laws import CundallStrack
from refdem.periodic.cell import PeriodicCell
from refdem.periodic.collider import PeriodicCollider
from refdem.periodic.geometry import CELL_DIST, PeriodicSphereGeometry
from refdem.periodic.newton import PeriodicNewton
from refdem.periodic.stress import cell_stress, unbalanced_force
from refdem.physics import FrictionalPhysics
from refdem.scene import MaterialTable, Scene


class CellPrologue:
    """Engine: the cell's integration at the start of the step (YADE's prologue, before every engine)."""

    def __call__(self, scene) -> None:
        scene.cell.integrate(scene.dt)


def periodic_scene(pos, radius, materials: MaterialTable, cell: PeriodicCell, dt: float, *, material=None,
                   vel=None, angvel=None, damping: float = 0.0) -> Scene:
    """A scene of spheres in ``cell`` (positions unwrapped, as YADE keeps them)."""
    pos = np.array(pos, dtype=float).reshape(-1, 3)
    radius = np.array(radius, dtype=float).reshape(-1)
    if len(radius) != len(pos) or not np.all(radius > 0.0):
        raise ValueError("periodic scene: one radius > 0 per sphere is needed (boxes and walls have no place in a periodic cell)")
    if not dt > 0.0:
        raise ValueError(f"periodic scene: dt = {dt!r} must be > 0")
    if materials.moments is not None or materials.contact is not None:
        raise ValueError("periodic scene: only the linear frictional contact (FrictMat) is supported in the cell")
    scene = Scene.from_arrays(pos=pos, radius=radius, material=np.zeros(len(pos), int) if material is None else material,
                              materials=materials, dt=dt, vel=vel, angvel=angvel, damping=damping)
    scene.cell = cell
    table = ContactTable("sphere_sphere")
    table.add_field(CELL_DIST, (3,))
    scene.contacts["sphere_sphere"] = table
    return scene


def contact_passes(cell, kernels: str = "auto") -> list:
    """The compiled passes of the periodic contact loop: none with NumPy kernels, else the periodic
    pass (refdem.compiled.periodic_contacts) on ``REFDEM_THREADS`` threads."""
    if not compiled.use_compiled(kernels):
        return []
    from refdem.compiled.periodic_contacts import PeriodicContactPass

    return [PeriodicContactPass(cell, compiled.threads())]


class PeriodicRun:
    """A periodic scene with its pipeline; ``controller`` a :class:`~refdem.periodic.controller.PeriTriaxController` or None."""

    def __init__(self, scene: Scene, *, skin: float = 0.0, controller=None, kernels: str = "auto"):
        if scene.cell is None:
            raise ValueError("PeriodicRun needs a scene with a cell (refdem.periodic.run.periodic_scene)")
        self.scene = scene
        self.controller = controller
        cell = scene.cell
        engines = [CellPrologue(), ForceResetter(), PeriodicCollider(cell, skin, compiled=compiled.use_compiled(kernels)),
                   InteractionLoop([PeriodicSphereGeometry(cell)], FrictionalPhysics(), CundallStrack(),
                                   passes=contact_passes(cell, kernels))]
        if controller is not None:
            controller.compiled = compiled.use_compiled(kernels)
            engines.append(controller)
        engines.append(PeriodicNewton(scene, compiled=compiled.use_compiled(kernels)))
        self.simulation = Simulation(scene, engines)

    def run(self, steps: int, record_every: int = 0, stop_when_done: bool = False) -> list[dict]:
        """Run ``steps`` steps; -> the records (:func:`record`) every ``record_every`` steps (none if 0)."""
        records = []
        for k in range(1, int(steps) + 1):
            self.simulation.step()
            if record_every and k % record_every == 0:
                records.append(record(self.scene))
            if stop_when_done and self.controller is not None and self.controller.done:
                break
        return records


def record(scene) -> dict:
    """What a cross-engine comparison reads after a step: positions, velocities, body forces, the
    cell, the stress (S1), the unbalanced force, and the contacts (sorted by body ids)."""
    b, cell = scene.bodies, scene.cell
    table = scene.contacts["sphere_sphere"]
    idx = table.real_ids()
    h = table.history
    return dict(
        step=scene.step, pos=b.pos.copy(), vel=b.vel.copy(), angvel=b.angvel.copy(), force=b.force.copy(),
        torque=b.torque.copy(), hsize=cell.hsize.copy(), trsf=cell.trsf.copy(), vel_grad=cell.vel_grad.copy(),
        stress=cell_stress(scene), unbalanced=unbalanced_force(scene),
        contacts=dict(id1=table.id1[idx].copy(), id2=table.id2[idx].copy(), cell_dist=h[CELL_DIST][idx].copy(),
                      normal_force=h["normal_force"][idx].copy(), shear_force=h["shear_force"][idx].copy()),
    )
