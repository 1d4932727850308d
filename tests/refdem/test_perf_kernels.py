"""The fast array kernels of the step (refdem.kernels) give the same bits as plain NumPy indexing.

Two levels: each kernel against the expression it replaces, and whole runs (sphere–sphere and
box–sphere contacts, sliding, damping, gravity, the global-stiffness time step, spinning bodies)
with every kernel swapped for its plain expression: every array of the state must be identical.
"""
from __future__ import annotations

import numpy as np
import pytest

from refdem import integrator, kernels, quaternion, timestep, vec
from refdem.engines import Simulation, build_pipeline
from refdem.geometry import box_sphere, scgeom, sphere_sphere
from refdem.laws import cundall_strack
from refdem.scene import MaterialTable, Scene

rng = np.random.default_rng(7)


@pytest.mark.parametrize("rows", [1, 2, 3, 7, 64, 1001])
def test_kernels_equal_plain_expressions(rows):
    a = rng.standard_normal((rows + 5, 3)) * 10.0 ** rng.uniform(-8, 8, (rows + 5, 1))
    idx = np.sort(rng.choice(rows + 5, rows, replace=False))
    v, w = rng.standard_normal((rows, 3)), rng.standard_normal((rows, 3))
    s = rng.standard_normal(rows)
    assert np.array_equal(kernels.take_rows(a, idx), a[idx])
    mask = rng.random(rows + 5) < 0.5
    assert np.array_equal(kernels.mask_rows(a, mask), a[mask])
    plain, fast = a.copy(), a.copy()
    plain[idx] = v
    kernels.put_rows(fast, idx, v)
    assert np.array_equal(fast, plain)
    kernels.put_rows(fast, idx, 0.0, kernels.flat_index3(idx))
    plain[idx] = 0.0
    assert np.array_equal(fast, plain)
    assert np.array_equal(kernels.scale_rows(s, v), s[:, None] * v)
    assert np.array_equal(kernels.dot3(v, w), np.einsum("ij,ij->i", v, w))
    # the one cross product (refdem.vec.cross, kernels.cross3 its name in the laws): the components
    # as written out, bit for bit, for rows and for a (3,) vector broadcast against rows
    a0, a1, a2 = v.T
    b0, b1, b2 = w.T
    assert np.array_equal(vec.cross(v, w), np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1))
    assert np.array_equal(vec.cross(v[0], w), np.cross(v[0], w)) and kernels.cross3 is vec.cross
    out_fast, out_plain = np.zeros((9, 3)), np.zeros((9, 3))
    ids = rng.integers(0, 9, rows)
    kernels.accumulate(out_fast, ids, v)
    kernels.accumulate(out_fast, ids[::-1], w[::-1], kernels.flat_index3(ids[::-1]))
    for k in range(3):
        out_plain[:, k] += np.bincount(ids, weights=v[:, k], minlength=9)
        out_plain[:, k] += np.bincount(ids[::-1], weights=w[::-1, k], minlength=9)
    assert np.array_equal(out_fast, out_plain)
    assert np.array_equal(kernels.flat_index(idx, 4), (4 * idx[:, None] + np.arange(4)).ravel())


def test_put_rows_falls_back_for_other_layouts():
    a = np.zeros((6, 4))
    kernels.put_rows(a, np.array([1, 4]), np.ones((2, 4)))
    assert a.sum() == 8.0 and a[1].all() and a[4].all()
    f = np.asfortranarray(np.zeros((5, 3)))
    kernels.put_rows(f, np.array([0, 2]), np.arange(6.0).reshape(2, 3))
    assert f[2].tolist() == [3.0, 4.0, 5.0]


def plain_orientations(ori, angvel, dt):
    """The orientation update as it was written before (refdem.quaternion, plain indexing)."""
    spinning = np.flatnonzero(np.einsum("ij,ij->i", angvel, angvel) != 0.0)
    if len(spinning):
        dq = quaternion.from_rotation_vector(angvel[spinning] * dt)
        ori[spinning] = quaternion.normalize(quaternion.multiply(dq, ori[spinning]))


@pytest.mark.parametrize("fraction", [0.0, 0.4, 1.0])
def test_advance_orientations_equals_the_quaternion_module(fraction):
    n = 50
    ori = quaternion.normalize(rng.standard_normal((n, 4)))
    w = rng.standard_normal((n, 3)) * 30.0
    w[rng.random(n) >= fraction] = 0.0
    a, b = ori.copy(), ori.copy()
    for _ in range(5):
        integrator.advance_orientations(a, w, 1e-3)
        plain_orientations(b, w, 1e-3)
    assert np.array_equal(a, b)
    assert fraction == 0.0 or not np.array_equal(a, ori)


def plain_accumulate(out, ids, values, flat=None):
    """out[ids] += values the way it was written before: one bincount per component."""
    for k in range(out.shape[1]):
        out[:, k] += np.bincount(ids, weights=values[:, k], minlength=len(out))


def gathered_contacts(scene, table):
    """The time stepper reading everything from the history (no record left by the law)."""
    return timestep.GlobalStiffnessTimeStepper._gathered(scene, table)


PLAIN = dict(
    take_rows=lambda a, idx: a[idx],
    put_rows=lambda a, idx, values, flat3=None: a.__setitem__(idx, values),
    scale_rows=lambda s, v: s[:, None] * v,
    repeat3=lambda s: s[:, None],
    dot3=lambda a, b: np.einsum("ij,ij->i", a, b),
    cross=vec.cross,
    accumulate=plain_accumulate,
    _accumulate=plain_accumulate,
    advance_orientations=plain_orientations,
)


def plain_kernels(monkeypatch):
    for module in (scgeom, sphere_sphere, box_sphere, cundall_strack, timestep, integrator):
        for name, fn in PLAIN.items():
            if hasattr(module, name):
                monkeypatch.setattr(module, name, fn)
    monkeypatch.setattr(timestep.GlobalStiffnessTimeStepper, "_contacts", staticmethod(gathered_contacts))


def small_scene(seed: int) -> Scene:
    """A jittered lattice of 125 spheres on a tilted box and against a wall box, overlapping, spinning, sliding
    (one centre inside the floor)."""
    r = np.random.default_rng(seed)
    grid = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    n = len(grid)
    radius = 1e-3 * r.uniform(0.99, 1.03, n)
    pos = 2e-3 * grid + r.uniform(-2e-5, 2e-5, (n, 3)) + [0.0, 0.0, 1.4e-3]
    pos[0] = [2.2e-2, 2.2e-2, 0.3e-3]  # centre inside the floor box, away from the heap
    floor_q = quaternion.from_rotation_vector(np.array([0.02, 0.01, 0.0]))
    materials = MaterialTable(("a",), np.array([5e7]), np.array([0.4]), np.array([np.radians(25.0)]),
                              np.array([2600.0]))
    scene = Scene.from_arrays(
        pos=np.vstack((pos, [[6e-3, 6e-3, -2.05e-3], [-1.97e-3, 6e-3, 6e-3]])),
        radius=np.concatenate((radius, [0.0, 0.0])), material=np.zeros(n + 2, int), materials=materials,
        dt=2e-7, half_size=np.vstack((np.zeros((n, 3)), [[2e-2, 2e-2, 2.5e-3], [1e-3, 2e-2, 2e-2]])),
        vel=np.vstack((r.standard_normal((n, 3)) * 0.05, np.zeros((2, 3)))),
        angvel=np.vstack((r.standard_normal((n, 3)) * 20.0, np.zeros((2, 3)))),
        ori=np.vstack((np.tile([1.0, 0, 0, 0], (n, 1)), floor_q, [1.0, 0, 0, 0])),
        blocked=np.vstack((np.zeros((n, 6), bool), np.ones((2, 6), bool))),
        gravity=(0.0, 0.0, -9.81), damping=0.2,
    )
    return scene


def run(seed: int, steps: int = 20, kernels: str = "numpy"):
    scene = small_scene(seed)
    sim = Simulation(scene, build_pipeline(scene, skin=2e-4, timestepper="global_stiffness", safety=0.5,
                                           kernels=kernels))
    sim.run(steps)
    b = scene.bodies
    state = dict(pos=b.pos, vel=b.vel, angvel=b.angvel, ori=b.ori, force=b.force, torque=b.torque,
                 dt=np.array(scene.dt), energy=np.array(sorted(scene.energy.items()), dtype=object))
    for name, table in scene.contacts.items():
        state[name + ".real"] = table.real
        state.update({f"{name}.{k}": v for k, v in table.history.items()})
    return state


@pytest.mark.parametrize("seed", [1, 2])
def test_runs_are_bit_identical_to_plain_indexing(seed, monkeypatch):
    fast = run(seed)
    with monkeypatch.context() as m:
        plain_kernels(m)
        plain = run(seed)
    assert fast.keys() == plain.keys()
    for key in fast:
        assert np.array_equal(fast[key], plain[key]), key
    # the run exercised what it claims: contacts of both kinds, sliding, spinning
    assert fast["sphere_sphere.real"].sum() > 50 and fast["box_sphere.real"].sum() > 5
    assert dict(fast["energy"].tolist())["friction_dissipation"] > 0.0


def test_time_stepper_takes_the_laws_record():
    """The law leaves its per-contact arrays for the time stepper of the same step, and the stepper
    recognises a record of another step or of replaced pairs as stale."""
    scene = small_scene(3)
    sim = Simulation(scene, build_pipeline(scene, skin=2e-4, timestepper="global_stiffness", safety=0.5,
                                           kernels="numpy"))
    used = []
    original = timestep.GlobalStiffnessTimeStepper._contacts

    def spy(scene_, table):
        found = original(scene_, table)
        used.append(found is not None and found[1] is None)
        return found

    timestep.GlobalStiffnessTimeStepper._contacts = staticmethod(spy)
    try:
        sim.run(5)
    finally:
        timestep.GlobalStiffnessTimeStepper._contacts = staticmethod(original)
    assert used and all(used)
    table = scene.contacts["sphere_sphere"]
    rec = table.stiffness_input
    assert not rec.valid_for(scene, table)  # scene.step moved on after the step that made it
    scene.step -= 1
    assert rec.valid_for(scene, table)
    table.set_pairs(np.stack((table.id1, table.id2), axis=1))  # a re-search replaces the pair arrays
    assert not rec.valid_for(scene, table)
