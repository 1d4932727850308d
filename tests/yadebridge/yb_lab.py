"""Small laboratory jobs (a few dozen spheres in six walls) for the YADE runner tests."""

import copy

import numpy as np

from demval.contract.fields import WALL_NAMES
from yb_helpers import box, make_job, material, sphere

R = 0.005                 # mean sphere radius [m]
THICKNESS = 0.01          # wall thickness [m]


def stage(name="compaction", control=(("stress", 1e4),) * 3, method="walls", max_vel=0.1,
          stress_damping=0.25, strain_damping=0.99, record_every=100, friction_deg=None,
          max_multiplier=None, final_max_multiplier=None, **stop):
    """A stage dict of the lab contract; ``stop`` keys go into its stop rule (max_steps default
    20000)."""
    st = {"name": name, "control": [list(c) for c in control], "method": method,
          "max_vel": max_vel, "stress_damping": stress_damping,
          "strain_damping": strain_damping, "record_every": record_every,
          "stop": dict({"max_steps": 20000}, **stop)}
    for key, value in (("friction_deg", friction_deg), ("max_multiplier", max_multiplier),
                       ("final_max_multiplier", final_max_multiplier)):
        if value is not None:
            st[key] = value
    return st


def lattice_sample(n=(4, 4, 4), spacing=2.5 * R, spread=0.15, seed=0, two_d=False):
    """Spheres on a jittered cubic lattice, radii uniform in R (1 ± spread), no overlaps.

    Returns (centres (S, 3), radii (S,), inner box size (3,)), the box starting at the origin.
    Biaxial (``two_d``): one layer at z = 0, n[2] ignored.
    """
    rng = np.random.default_rng(seed)
    nz = 1 if two_d else n[2]
    idx = np.stack(np.meshgrid(np.arange(n[0]), np.arange(n[1]), np.arange(nz),
                               indexing="ij"), -1).reshape(-1, 3)
    radii = R * (1.0 + spread * rng.uniform(-1, 1, len(idx)))
    slack = 0.5 * spacing - radii                       # room around each sphere
    jitter = rng.uniform(-0.3, 0.3, (len(idx), 3)) * slack[:, None]
    centres = (idx + 0.5) * spacing + jitter
    size = np.array([n[0], n[1], nz], float) * spacing
    if two_d:
        centres[:, 2] = 0.0
        size[2] = 1.0
    return centres, radii, size


def lab_job(kind="triaxial", stages=None, n=(4, 4, 4), spread=0.15, seed=0, young=5e7,
            friction_deg=0.0, wall_friction_deg=0.0, damping=0.3, dt=1e-5,
            timestepper="fixed", stress_update_every=10, record_bodies=False, check_every=100,
            disc_mass=None):
    """A complete job: 6 fixed box walls (ids 0..5 in TSC order) then the spheres.

    Triaxial: walls enclose the lattice; biaxial: one layer of spheres (blocked 'zXY') and z
    walls whose inner faces are at z = ±0.5 m (depth 1 m).
    """
    two_d = kind == "biaxial"
    centres, radii, size = lattice_sample(n, spread=spread, seed=seed, two_d=two_d)
    lo = np.zeros(3)
    if two_d:
        lo[2] = -0.5
    hi = lo + size
    mid = 0.5 * (lo + hi)
    half_t = 0.5 * THICKNESS
    bodies = []
    for axis in range(3):
        for side, face in ((-1, lo[axis]), (1, hi[axis])):
            centre = mid.copy()
            centre[axis] = face + side * half_t
            half = 1.5 * 0.5 * size + THICKNESS
            half[axis] = half_t
            bodies.append(box(centre, half, material=1))
    blocked = "zXY" if two_d else ""
    for c, r in zip(centres, radii):
        bodies.append(sphere(c, r, material=0, blocked_dofs=blocked))
    mats = [material("sand", young=young, stiffness_ratio=0.5, friction_deg=friction_deg,
                     density=2600.0),
            material("wall", young=young, stiffness_ratio=0.5, friction_deg=wall_friction_deg,
                     density=2600.0)]
    job = make_job(None, mats, bodies, dt=dt, steps=None, damping=damping,
                   record_bodies=record_bodies, timestepper=timestepper, check_every=check_every)
    if stages is None:
        stages = [stage(unbalanced=0.02, stress_tolerance=0.01)]
    if two_d:
        stages = copy.deepcopy(stages)
        for st in stages:
            st["control"][2] = ["idle", 0.0]
    job["lab"] = {"kind": kind, "walls": {name: k for k, name in enumerate(WALL_NAMES)},
                  "thickness": THICKNESS, "stress_update_every": stress_update_every,
                  "stages": copy.deepcopy(stages)}
    if disc_mass is not None:
        job["lab"]["disc_mass"] = disc_mass
    return job
