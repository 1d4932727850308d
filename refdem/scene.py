"""The scene: bodies and materials as arrays, the clock, and the contact tables.

Bodies are stored structure-of-arrays (one row per body, case order = body id), as the seed
paper's *BodyState* / *BodyConstitutiveParameters* split but vectorised. Spheres and boxes share
the arrays; ``is_sphere`` tells them apart (a box has ``radius = 0`` and a ``half_size``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from demval.contract.bodies import BodyState
from demval.contract.bodies import (blocked_mask, box_mass_inertia, disc_mass_inertia,  # noqa: F401
                                    sphere_mass_inertia)
from demval.contract.bodies import pwave_time_step as contract_pwave_time_step
from demval.contract.fields import DOF_LETTERS  # noqa: F401
from demval.contract.materials import MaterialTable
from demval.contract import quaternion


@dataclass
class Bodies:
    """State and constants of all bodies, shape ``(N, ...)`` each.

    pos, vel, angvel, force, torque : (N,3) — vel/angvel are the stored mid-step values
    ori : (N,4) unit quaternions (w,x,y,z), body -> global
    radius : (N,) sphere radius, 0 for boxes;  half_size : (N,3) box extents, 0 for spheres
    mass : (N,);  inertia : (N,3) principal moments;  material : (N,) index into MaterialTable
    blocked : (N,6) bool, per DOF ``x y z X Y Z``; a blocked DOF keeps its velocity (YADE semantics)
    """

    pos: np.ndarray
    vel: np.ndarray
    angvel: np.ndarray
    ori: np.ndarray
    radius: np.ndarray
    half_size: np.ndarray
    is_sphere: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    material: np.ndarray
    blocked: np.ndarray
    force: np.ndarray = field(init=False)
    torque: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.force = np.zeros_like(self.pos)
        self.torque = np.zeros_like(self.pos)

    def __len__(self) -> int:
        return len(self.pos)

    @property
    def sphere_ids(self) -> np.ndarray:
        return np.flatnonzero(self.is_sphere)

    @cached_property
    def box_ids(self) -> np.ndarray:
        """Indices of the boxes (``is_sphere`` is fixed when the bodies are made)."""
        return np.flatnonzero(~self.is_sphere)

    @property
    def dynamic(self) -> np.ndarray:
        """Bodies with at least one free DOF (YADE ``Body.isDynamic``)."""
        return ~self.blocked.all(axis=1)

    def rotation_matrices(self, ids: np.ndarray) -> np.ndarray:
        """(len(ids),3,3) rotation matrices of the given bodies."""
        return quaternion.to_matrix(self.ori[ids])


class BoxRotations:
    """``bodies.rotation_matrices(bodies.box_ids)``, computed again only when a box turned since the
    last call (walls do not): the same matrices without a quaternion-to-matrix pass every step.
    The array returned is shared: read it, do not write it."""

    def __init__(self):
        self._ori = self._rot = None

    def __call__(self, bodies) -> np.ndarray:
        ori = bodies.ori.take(bodies.box_ids, axis=0)
        if self._rot is None or ori.shape != self._ori.shape or not (ori == self._ori).all():
            self._ori, self._rot = ori, quaternion.to_matrix(ori)
        return self._rot


@dataclass
class Scene:
    """Everything the engines act on: bodies, materials, contact tables, the clock and the loads."""

    bodies: Bodies
    materials: MaterialTable
    dt: float
    gravity: np.ndarray
    damping: float = 0.0
    damp_gravity: bool = True
    time: float = 0.0
    step: int = 0
    contacts: dict = field(default_factory=dict)  # name -> refdem.interactions.ContactTable
    energy: dict = field(default_factory=dict)  # cumulative energy terms [J], see refdem.energy
    cell: object = None  # refdem.periodic.cell.PeriodicCell of a periodic scene, else None (walls)

    @classmethod
    def from_arrays(
        cls,
        *,
        pos,
        radius,
        material,
        materials: MaterialTable,
        dt: float,
        half_size=None,
        vel=None,
        angvel=None,
        ori=None,
        blocked=None,
        gravity=(0.0, 0.0, 0.0),
        damping: float = 0.0,
        damp_gravity: bool = True,
    ) -> "Scene":
        """Build a scene from plain arrays; bodies with ``radius == 0`` are boxes (need ``half_size``)."""
        pos = np.array(pos, dtype=float).reshape(-1, 3)
        n = len(pos)
        radius = np.array(radius, dtype=float).reshape(n)
        is_sphere = radius > 0.0
        half = np.zeros((n, 3)) if half_size is None else np.array(half_size, dtype=float).reshape(n, 3)
        material = np.array(material, dtype=np.int64).reshape(n)
        density = materials.density[material]
        mass = np.zeros(n)
        inertia = np.zeros((n, 3))
        m, i = sphere_mass_inertia(radius[is_sphere], density[is_sphere])
        mass[is_sphere], inertia[is_sphere] = m, i
        m, i = box_mass_inertia(half[~is_sphere], density[~is_sphere])
        mass[~is_sphere], inertia[~is_sphere] = m, i
        zeros3 = np.zeros((n, 3))
        bodies = Bodies(
            pos=pos,
            vel=zeros3.copy() if vel is None else np.array(vel, dtype=float).reshape(n, 3),
            angvel=zeros3.copy() if angvel is None else np.array(angvel, dtype=float).reshape(n, 3),
            ori=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)) if ori is None else quaternion.normalize(np.array(ori, dtype=float).reshape(n, 4)),
            radius=radius,
            half_size=half,
            is_sphere=is_sphere,
            mass=mass,
            inertia=inertia,
            material=material,
            blocked=np.zeros((n, 6), bool) if blocked is None else np.array(blocked, dtype=bool).reshape(n, 6),
        )
        return cls(
            bodies=bodies,
            materials=materials,
            dt=float(dt),
            gravity=np.array(gravity, dtype=float),
            damping=float(damping),
            damp_gravity=bool(damp_gravity),
        )


def scene_from_state(state: BodyState, materials: MaterialTable, dt: float, **loads) -> Scene:
    """The scene of a run's body state (``loads``: gravity, damping, damp_gravity); masses and
    inertias the state carries replace those of the shapes (discs of a biaxial test)."""
    scene = Scene.from_arrays(pos=state.pos, radius=state.radius, half_size=state.half_size, material=state.material,
                              materials=materials, dt=dt, vel=state.vel, angvel=state.angvel, ori=state.ori,
                              blocked=state.blocked, **loads)
    for key in ("mass", "inertia"):
        if getattr(state, key) is not None:
            getattr(scene.bodies, key)[:] = np.asarray(getattr(state, key), float)
    return scene


def pwave_time_step(bodies: Bodies, materials: MaterialTable) -> float:
    """Elastic critical step ``min_spheres R / sqrt(E/rho)`` of the scene's spheres
    (:func:`demval.contract.bodies.pwave_time_step`, YADE ``PWaveTimeStep``)."""
    s = bodies.is_sphere
    return contract_pwave_time_step(bodies.radius[s], bodies.mass[s], materials.young[bodies.material[s]])
