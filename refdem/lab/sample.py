"""Small wall-box samples built in code (tests, benchmarks): a jittered lattice of spheres inside
six fixed boxes in TSC order.

The bodies are a :class:`demval.contract.bodies.BodyState`, walls first (ids 0..5 = left, right, bottom,
top, back, front), spheres after them.
"""
from __future__ import annotations

import numpy as np

from demval.contract.bodies import BodyState
from refdem.engines import Simulation, build_pipeline
from refdem.lab.protocol import LabRun, LabStabilityMonitor, lab_engine, parse_lab
from refdem.lab.triaxial import WALL_AXIS, WALL_NAMES, WALL_SIGN
from refdem.recorders import Recorder
from refdem.scene import scene_from_state


def lattice_sample(counts=(4, 4, 4), radius: float = 0.005, spread: float = 0.1, spacing: float = 2.4,
                   thickness: float = 0.01, seed: int = 0, kind: str = "triaxial", sphere_material: int = 0,
                   wall_material: int = 0, gap: float = 0.2, jitter: float = 0.1) -> tuple[BodyState, dict]:
    """Spheres on a cubic lattice (pitch ``spacing * radius``) with radii uniform in
    ``radius (1 ± spread)``, centres jittered by up to ``jitter * radius``, in a box whose inner faces are
    ``gap * radius`` from the outermost spheres.

    kind "biaxial": one layer in z = 0 (``counts[2]`` ignored), spheres with DOFs ``zXY`` blocked, the
    z walls placed so that the inner depth is exactly 1 m.

    Returns ``(state, walls)``: the body state (N = 6 + spheres) and ``{"left": 0, ...}``.
    """
    rng = np.random.default_rng(seed)
    nx, ny, nz = counts
    if kind == "biaxial":
        nz = 1
    pitch = spacing * radius
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), axis=-1).reshape(-1, 3)
    centres = (grid - (np.array([nx, ny, nz]) - 1) / 2.0) * pitch
    m = len(centres)
    radii = radius * (1.0 + spread * rng.uniform(-1.0, 1.0, m))
    centres = centres + jitter * radius * rng.uniform(-1.0, 1.0, (m, 3))
    if kind == "biaxial":
        centres[:, 2] = 0.0
    half_inner = np.max(np.abs(centres) + radii[:, None], axis=0) + gap * radius
    if kind == "biaxial":
        half_inner[2] = 0.5
    extent = 1.5 * half_inner.max() + thickness
    wall_pos = np.zeros((6, 3))
    wall_half = np.full((6, 3), extent)
    for w in range(6):
        a = WALL_AXIS[w]
        wall_pos[w, a] = -WALL_SIGN[w] * (half_inner[a] + 0.5 * thickness)
        wall_half[w, a] = 0.5 * thickness
    n = 6 + m
    blocked = np.zeros((n, 6), bool)
    blocked[:6] = True
    if kind == "biaxial":
        blocked[6:, [2, 3, 4]] = True
    state = BodyState(
        pos=np.concatenate((wall_pos, centres)),
        radius=np.concatenate((np.zeros(6), radii)),
        half_size=np.concatenate((wall_half, np.zeros((m, 3)))),
        ori=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        vel=np.zeros((n, 3)),
        angvel=np.zeros((n, 3)),
        material=np.concatenate((np.full(6, wall_material), np.full(m, sphere_material))).astype(np.int64),
        blocked=blocked,
    )
    return state, dict(zip(WALL_NAMES, range(6)))


def lab_simulation(state: BodyState, materials, lab: dict, *, dt: float, damping: float = 0.0,
                   gravity=(0.0, 0.0, 0.0), skin: float | None = None, timestepper: str = "fixed"):
    """A :class:`~refdem.lab.protocol.LabRun` on a scene built from state arrays (no case file).

    skin defaults to half the smallest sphere radius. Returns the LabRun (``run.sim`` is the
    simulation, ``run.tsc`` the servo engine).
    """

    spec = parse_lab(lab)
    scene = scene_from_state(state, materials, dt, gravity=gravity, damping=damping)
    if skin is None:
        skin = 0.5 * float(scene.bodies.radius[scene.bodies.is_sphere].min())
    engines = build_pipeline(scene, skin=skin, timestepper=timestepper, boundary_engines=[lab_engine(spec)])
    return LabRun(Simulation(scene, engines), spec)


def run_in_memory(lab_run, *, check_every: int = 100, max_overlap_fraction: float = 0.5,
                  energy_growth_factor: float = 1000.0, record_bodies: bool = False):
    """Run every stage of ``lab_run``; returns ``(outcome, series dict)`` (nothing written)."""

    recorder = Recorder(record_bodies, extra=lab_run.record_values)
    monitor = LabStabilityMonitor(check_every, max_overlap_fraction, energy_growth_factor)
    outcome = lab_run.run(recorder, monitor)
    return outcome, recorder.series()
