"""The body state of a run (typed arrays, one row per body, case order = body id) and the mass
properties of the shapes."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from demval.contract.fields import DOF_LETTERS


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


def shape_mass_inertia(radius: np.ndarray, half_size: np.ndarray, density: np.ndarray,
                       sphere_rule=sphere_mass_inertia) -> tuple[np.ndarray, np.ndarray]:
    """(N,) masses and (N,3) inertias of spheres (``radius > 0``, by ``sphere_rule``) and boxes."""
    s = radius > 0.0
    mass, inertia = np.zeros(len(radius)), np.zeros((len(radius), 3))
    mass[s], inertia[s] = sphere_rule(radius[s], density[s])
    mass[~s], inertia[~s] = box_mass_inertia(half_size[~s], density[~s])
    return mass, inertia


def blocked_mask(dofs: str) -> np.ndarray:
    """``"xyzXYZ"``-style string -> (6,) bool mask in ``DOF_LETTERS`` order."""
    return np.array([letter in dofs for letter in DOF_LETTERS])


def pwave_time_step(radius: np.ndarray, mass: np.ndarray, young: np.ndarray) -> float:
    """Elastic critical step ``min R / sqrt(E/rho)`` over spheres of ``radius``, ``mass`` and
    modulus ``young`` (YADE ``PWaveTimeStep``, docs/yade-formulas.md §5). rho is recomputed from
    the mass as YADE does (it differs from the material density only after radius growth)."""
    if not len(radius):
        raise ValueError("the P-wave time step needs at least one sphere")
    rho = mass / (4.0 / 3.0 * np.pi * radius**3)
    return float(np.min(radius / np.sqrt(young / rho)))


@dataclass
class BodyState:
    """The bodies a run starts from, shape ``(N, ...)`` each, case order.

    pos, vel, angvel : (N,3) [m, m/s, rad/s] (vel/angvel: the stored mid-step values of a restart)
    ori : (N,4) unit quaternions (w,x,y,z), body -> global
    radius : (N,) sphere radius, 0 for boxes;  half_size : (N,3) box extents, 0 for spheres
    material : (N,) int64 index into the material table;  blocked : (N,6) bool, DOF_LETTERS order
    mass, inertia : (N,) / (N,3) overriding the masses of the shapes (discs of a biaxial test), or None
    """

    pos: np.ndarray
    radius: np.ndarray
    half_size: np.ndarray
    ori: np.ndarray
    vel: np.ndarray
    angvel: np.ndarray
    material: np.ndarray
    blocked: np.ndarray
    mass: np.ndarray | None = None
    inertia: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.pos)

    @property
    def is_sphere(self) -> np.ndarray:
        return self.radius > 0

    def with_masses(self, mass: np.ndarray, inertia: np.ndarray) -> "BodyState":
        return replace(self, mass=mass, inertia=inertia)

    @classmethod
    def boxes_then_spheres(cls, box_pos, box_half, box_material, sphere_pos, sphere_radius, sphere_material: int,
                           sphere_blocked=None) -> "BodyState":
        """Fixed boxes (walls, plates) at rest, then spheres at rest: a laboratory sample.

        box_pos, box_half (W,3), box_material (W,) ints; sphere_pos (S,3), sphere_radius (S,), one
        sphere_material; sphere_blocked (6,) the spheres' blocked DOFs (None: free).
        """
        n_w, n_s = len(box_pos), len(sphere_radius)
        n = n_w + n_s
        blocked = np.zeros((n, 6), bool)
        blocked[:n_w] = True
        if sphere_blocked is not None:
            blocked[n_w:] = sphere_blocked
        return cls(
            pos=np.concatenate((box_pos, sphere_pos)),
            radius=np.concatenate((np.zeros(n_w), sphere_radius)),
            half_size=np.concatenate((box_half, np.zeros((n_s, 3)))),
            ori=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            vel=np.zeros((n, 3)),
            angvel=np.zeros((n, 3)),
            material=np.concatenate((box_material, np.full(n_s, sphere_material))).astype(np.int64),
            blocked=blocked,
        )

    @classmethod
    def from_final(cls, bodies: dict) -> "BodyState":
        """From a results file's ``final/bodies`` group (either engine's; masses recomputed)."""
        return cls(
            pos=np.asarray(bodies["pos"], float), radius=np.asarray(bodies["radius"], float),
            half_size=np.asarray(bodies["half_size"], float), ori=np.asarray(bodies["orientation"], float),
            vel=np.asarray(bodies["vel"], float), angvel=np.asarray(bodies["angvel"], float),
            material=np.asarray(bodies["material"], np.int64), blocked=np.asarray(bodies["blocked"], bool),
        )
