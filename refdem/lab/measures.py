"""What a laboratory test records: strains, wall stresses, porosity, coordination, unbalanced force
and the Love–Weber stress of the sample (the laboratory-test contract, yade-formulas §7.6).

Everything here is **compression positive**: a shortening strain, a pushing wall and a
contraction are positive. Each quantity is computed from the scene as it is at a record (positions
after the step, the contact forces and wall forces of that step), never from the servo's cached
values.

Array shapes: ``size`` is the inner box size (3,) = (w, h, d) [m] (centre distance of each wall pair
minus the wall thickness); walls are (6,) body ids in TSC order (see :mod:`refdem.lab.triaxial`).
"""
from __future__ import annotations

import numpy as np

from demval.contract.fields import LAB_SERIES  # noqa: F401
from refdem.compiled import module as compiled_module  # refdem.compiled.<name>, imported once
from refdem.lab.triaxial import box_size, face_areas


def log_strains(size: np.ndarray, size0: np.ndarray) -> np.ndarray:
    """True strains ``-ln(L/L0)`` per axis (shortening positive): (3,), (3,) -> (3,)."""
    return -np.log(size / size0)


def wall_stresses(wall_force: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Normal stress on each axis from the two walls' contact forces, compression positive.

    ``sigma_xx = (F_right,x - F_left,x) / (2 A_x)`` with ``A_x = h d`` (likewise y: top/bottom,
    z: front/back): the sample pushes the left wall towards -x and the right wall towards +x.
    wall_force (6,3) contact force *on* each wall [N], size (3,) -> (3,) [Pa] (biaxial with an
    inner depth of 1 m: N/m).
    """
    area = face_areas(size)
    return np.array([
        (wall_force[1, 0] - wall_force[0, 0]) / (2.0 * area[0]),
        (wall_force[3, 1] - wall_force[2, 1]) / (2.0 * area[1]),
        (wall_force[5, 2] - wall_force[4, 2]) / (2.0 * area[2]),
    ])


def invariants(stress: np.ndarray, strain: np.ndarray, kind: str) -> dict[str, float]:
    """Deviator q, mean stress p, lateral and volumetric strain of a triaxial or biaxial test.

    triaxial: q = s_yy - (s_xx + s_zz)/2, p = tr/3, e_lat = (e_x + e_z)/2, e_vol = e_x + e_y + e_z
    biaxial:  q = s_yy - s_xx,            p = (s_xx + s_yy)/2, e_lat = e_x, e_vol = e_x + e_y
    """
    sx, sy, sz = stress
    ex, ey, ez = strain
    if kind == "triaxial":
        return dict(q=sy - 0.5 * (sx + sz), p=(sx + sy + sz) / 3.0, strain_lateral=0.5 * (ex + ez), strain_vol=ex + ey + ez)
    return dict(q=sy - sx, p=0.5 * (sx + sy), strain_lateral=ex, strain_vol=ex + ey)


def porosity(radius: np.ndarray, size: np.ndarray, kind: str) -> float:
    """1 - V_spheres/(w h d) (triaxial) or 1 - sum pi r^2/(w h) (biaxial); radius of the spheres (M,)."""
    w, h, d = size
    if kind == "triaxial":
        return 1.0 - float(np.sum(4.0 / 3.0 * np.pi * radius**3)) / (w * h * d)
    return 1.0 - float(np.sum(np.pi * radius**2)) / (w * h)


def coordination(scene) -> float:
    """2 x (sphere–sphere contacts with |Fn| > 0) / number of spheres."""
    table = scene.contacts.get("sphere_sphere")
    n_spheres = int(np.count_nonzero(scene.bodies.is_sphere))
    if table is None or n_spheres == 0:
        return 0.0
    idx = table.real_ids()
    fn = table.history["normal_force"][idx]
    loaded = int(np.count_nonzero(np.einsum("ij,ij->i", fn, fn) > 0.0))
    return 2.0 * loaded / n_spheres


def unbalanced_force(scene) -> float:
    """YADE ``unbalancedForce()``: mean over dynamic bodies of |f + m g| over the mean |Fn + Fs| of
    the real contacts (NaN without contacts, yade-formulas §7.6)."""
    b = scene.bodies
    dyn = b.dynamic
    if not dyn.any():
        return float("nan")
    f = b.force[dyn] + b.mass[dyn, None] * np.asarray(scene.gravity, float)
    mean_body = float(np.mean(np.sqrt(np.einsum("ij,ij->i", f, f))))
    total, count = 0.0, 0
    for table in scene.contacts.values():
        idx = table.real_ids()
        if len(idx) == 0:
            continue
        c = table.history["normal_force"][idx] + table.history["shear_force"][idx]
        total += float(np.sum(np.sqrt(np.einsum("ij,ij->i", c, c))))
        count += len(idx)
    if count == 0 or total == 0.0:
        return float("nan")
    return mean_body / (total / count)


def love_weber_stress(scene, volume: float) -> np.ndarray:
    """Love–Weber stress (1/V) sum_c sym(f ⊗ l), compression positive: -> (3,3) [Pa].

    Sphere–sphere contacts: l = x2 - x1, f = contact force on body 2 (Fn + Fs); box–sphere contacts
    (body 1 = the box): l = sphere centre - contact point, f = contact force on the sphere. A pushing
    contact has f parallel to l, hence a positive contribution. Positions are the current ones, the
    forces and contact points those of the last interaction loop.
    """
    b = scene.bodies
    total = np.zeros((3, 3))
    for name, table in scene.contacts.items():
        idx = table.real_ids()
        if len(idx) == 0:
            continue
        h = table.history
        f = h["normal_force"][idx] + h["shear_force"][idx]
        if name == "box_sphere":
            branch = b.pos[table.id2[idx]] - h["contact_point"][idx]
        else:
            branch = b.pos[table.id2[idx]] - b.pos[table.id1[idx]]
        total += np.einsum("ci,cj->ij", f, branch)
    return 0.5 * (total + total.T) / volume


class LabMeasures:
    """The lab series of one record, from the scene: ``measures(scene, stage) -> dict``.

    Parameters
    ----------
    walls : (6,) wall body ids in TSC order;  thickness : [m];  kind : "triaxial" | "biaxial"
    size0 : (3,) inner box size at the start of the run (the reference of every strain)
    """

    def __init__(self, walls, thickness: float, kind: str, size0: np.ndarray):
        self.walls = np.asarray(walls, np.int64)
        self.thickness = float(thickness)
        self.kind = kind
        self.size0 = np.asarray(size0, float).copy()
        from refdem.compiled import use_compiled

        self._compiled = use_compiled()  # refdem.compiled.servo's box_size: the same bits, without the NumPy calls

    def size(self, scene) -> np.ndarray:
        if self._compiled:
            size = np.empty(3)
            compiled_module("servo").box_size(scene.bodies.pos, self.walls, self.thickness, size)
            return size
        return box_size(scene.bodies.pos[self.walls], self.thickness)

    def strains(self, scene) -> np.ndarray:
        """(3,) compression-positive log strains of the current box."""
        return log_strains(self.size(scene), self.size0)

    def stresses(self, scene) -> np.ndarray:
        """(3,) compression-positive wall stresses of the current forces and box."""
        return wall_stresses(scene.bodies.force[self.walls], self.size(scene))

    def __call__(self, scene, stage: int) -> dict[str, float]:
        with np.errstate(invalid="ignore", divide="ignore"):  # NaN strains once walls have crossed
            return self._values(scene, stage)

    def _values(self, scene, stage: int) -> dict[str, float]:
        b = scene.bodies
        size = self.size(scene)
        strain = log_strains(size, self.size0)
        stress = wall_stresses(b.force[self.walls], size)
        inv = invariants(stress, strain, self.kind)
        lw = love_weber_stress(scene, float(np.prod(size)))
        return dict(
            stage=stage,
            strain_x=strain[0], strain_y=strain[1], strain_z=strain[2], strain_axial=strain[1],
            strain_lateral=inv["strain_lateral"], strain_vol=inv["strain_vol"],
            stress_xx=stress[0], stress_yy=stress[1], stress_zz=stress[2], q=inv["q"], p=inv["p"],
            porosity=porosity(b.radius[b.is_sphere], size, self.kind),
            coordination=coordination(scene),
            unbalanced=unbalanced_force(scene),
            lw_xx=lw[0, 0], lw_yy=lw[1, 1], lw_zz=lw[2, 2], lw_xy=lw[0, 1], lw_xz=lw[0, 2], lw_yz=lw[1, 2],
        )
