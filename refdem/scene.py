"""The scene: bodies and materials as arrays, the clock, and the contact tables.

Bodies are stored structure-of-arrays (one row per body, case order = body id), as the seed
paper's *BodyState* / *BodyConstitutiveParameters* split but vectorised. Spheres and boxes share
the arrays; ``is_sphere`` tells them apart (a box has ``radius = 0`` and a ``half_size``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from refdem import quaternion

#: order of the degrees of freedom in ``Bodies.blocked`` (YADE ``State.blockedDOFs`` letters)
DOF_LETTERS = "xyzXYZ"


def sphere_mass_inertia(radius: np.ndarray, density: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mass ``4/3 pi R^3 rho`` and principal inertia ``2/5 m R^2`` of solid spheres (YADE utils.sphere)."""
    mass = 4.0 / 3.0 * np.pi * radius**3 * density
    inertia = 0.4 * mass * radius**2
    return mass, np.repeat(inertia[:, None], 3, axis=1)


def disc_mass_inertia(radius: np.ndarray, density: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mass ``rho pi R^2`` (unit thickness) and inertia ``m R^2 / 2`` on every axis of discs (2D tests;
    only I_z acts when X, Y rotations are blocked)."""
    mass = np.pi * radius**2 * density
    return mass, np.repeat((0.5 * mass * radius**2)[:, None], 3, axis=1)


def box_mass_inertia(half_size: np.ndarray, density: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mass ``8 ex ey ez rho`` and principal inertia ``m/3 (ey^2+ez^2, ...)`` of cuboids (YADE utils.box)."""
    ex, ey, ez = half_size.T
    mass = 8.0 * ex * ey * ez * density
    inertia = mass[:, None] / 3.0 * np.stack((ey**2 + ez**2, ex**2 + ez**2, ex**2 + ey**2), axis=1)
    return mass, inertia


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


@dataclass(frozen=True)
class MaterialTable:
    """Frictional elastic materials (YADE FrictMat), one row per material.

    young : contact modulus E [Pa];  stiffness_ratio : Ks/Kn (YADE ``poisson``) [-];
    friction_angle : [rad];  density : [kg/m3]
    moments : rolling / cohesion parameters (``refdem.physics_cohesive.CohesiveMaterials``,
        YADE CohFrictMat) when some material has them, else None (plain FrictMat)
    poisson : the real Poisson's ratio [-] (NaN where not given; Hertz–Mindlin only)
    contact : settings of the contact model when it is not the linear law (an entry of
        ``refdem.laws.CONTACT_MODELS``, e.g. ``HertzMindlinSettings``), else None
    """

    names: tuple[str, ...]
    young: np.ndarray
    stiffness_ratio: np.ndarray
    friction_angle: np.ndarray
    density: np.ndarray
    moments: object = None
    poisson: np.ndarray | None = None
    contact: object = None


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


def blocked_mask(dofs: str) -> np.ndarray:
    """``"xyzXYZ"``-style string -> (6,) bool mask in ``DOF_LETTERS`` order."""
    return np.array([letter in dofs for letter in DOF_LETTERS])


def pwave_time_step(bodies: Bodies, materials: MaterialTable) -> float:
    """Elastic critical step ``min_spheres R / sqrt(E/rho)`` (YADE ``PWaveTimeStep``, yade-facts §5).

    rho is recomputed from the current mass as YADE does (it differs from the material density
    only after radius growth).
    """
    s = bodies.is_sphere
    if not s.any():
        raise ValueError("the P-wave time step needs at least one sphere")
    r = bodies.radius[s]
    rho = bodies.mass[s] / (4.0 / 3.0 * np.pi * r**3)
    young = materials.young[bodies.material[s]]
    return float(np.min(r / np.sqrt(young / rho)))
