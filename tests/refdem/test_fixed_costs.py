"""The caches that cut refdem's fixed per-step cost give what computing afresh gives.

``BoxRotations`` (the boxes' rotation matrices for the collider and the box geometries) and the
compiled passes' ``FrictionTable`` are recomputed only when their inputs changed; a box that turns
during a run (rotation DOFs blocked, with an imposed angular velocity) must be seen turning.
"""
from __future__ import annotations

import numpy as np
import pytest

from refdem import quaternion
from refdem.engines import Simulation, build_pipeline
from refdem.scene import BoxRotations, MaterialTable, Scene


def turning_box_scene() -> Scene:
    """Nine spheres resting on a floor box that turns about x at 20 rad/s (its DOFs blocked)."""
    grid = np.stack(np.meshgrid(np.arange(3), np.arange(3), indexing="ij"), axis=-1).reshape(-1, 2)
    n = len(grid)
    pos = np.column_stack((2.2e-3 * (grid - 1.0), np.full(n, 1e-3 - 2e-9)))  # about the static overlap m g / kn
    mats = MaterialTable(("a",), np.array([5e7]), np.array([0.4]), np.radians([25.0]), np.array([2600.0]))
    blocked = np.vstack((np.zeros((n, 6), bool), np.ones((1, 6), bool)))
    angvel = np.zeros((n + 1, 3))
    angvel[-1] = (20.0, 0.0, 0.0)
    return Scene.from_arrays(
        pos=np.vstack((pos, [[0.0, 0.0, -1e-3]])), radius=np.concatenate((np.full(n, 1e-3), [0.0])),
        material=np.zeros(n + 1, int), materials=mats, dt=2e-7,
        half_size=np.vstack((np.zeros((n, 3)), [[1e-2, 1e-2, 1e-3]])), vel=np.zeros((n + 1, 3)), angvel=angvel,
        ori=np.tile([1.0, 0, 0, 0], (n + 1, 1)), blocked=blocked, gravity=(0.0, 0.0, -9.81), damping=0.1)


def run(kernels: str, steps: int = 300):
    scene = turning_box_scene()
    sim = Simulation(scene, build_pipeline(scene, skin=2e-4, kernels=kernels))
    sim.run(steps)
    b = scene.bodies
    return {"pos": b.pos.copy(), "vel": b.vel.copy(), "angvel": b.angvel.copy(), "ori": b.ori.copy(),
            "normal": scene.contacts["box_sphere"].history["normal"].copy()}


def test_box_rotations_follow_a_turning_box():
    scene = turning_box_scene()
    rotations = BoxRotations()
    first = rotations(scene.bodies)
    assert rotations(scene.bodies) is first  # unchanged orientations: the same matrices
    scene.bodies.ori[-1] = quaternion.from_rotation_vector(np.array([0.01, 0.0, 0.0]))
    turned = rotations(scene.bodies)
    assert np.array_equal(turned, quaternion.to_matrix(scene.bodies.ori[scene.bodies.box_ids]))
    assert not np.array_equal(turned, first)


@pytest.mark.parametrize("kernels", ["numpy", "compiled"])
def test_a_turning_box_gives_what_rotations_computed_every_step_give(kernels, monkeypatch):
    """Cached rotations = rotations computed afresh every step, bit for bit; and a cache that never
    sees the box turn (the bug this guards against) gives other results."""
    if kernels == "compiled":
        pytest.importorskip("numba")
    cached = run(kernels)
    monkeypatch.setattr(BoxRotations, "__call__", lambda self, bodies: bodies.rotation_matrices(bodies.box_ids))
    fresh = run(kernels)
    assert all(np.array_equal(cached[k], fresh[k]) for k in cached)

    def stale(self, bodies):  # the planted bug: computed once, never again
        if self._rot is None:
            self._rot = bodies.rotation_matrices(bodies.box_ids)
        return self._rot

    monkeypatch.setattr(BoxRotations, "__call__", stale)
    wrong = run(kernels)
    assert not np.array_equal(wrong["pos"], fresh["pos"])
    assert not np.array_equal(wrong["normal"], fresh["normal"])


def test_friction_table_follows_a_changed_angle():
    pytest.importorskip("numba")
    import dataclasses

    from refdem.compiled.sphere_contacts import FrictionTable

    mats = MaterialTable(("a", "b"), np.array([5e7, 5e7]), np.array([0.4, 0.4]), np.radians([20.0, 30.0]),
                         np.array([2600.0, 2600.0]))
    table = FrictionTable()
    first = table(mats)
    assert np.array_equal(first, np.tan(np.radians([[20.0, 20.0], [20.0, 30.0]])))
    assert table(mats) is first
    changed = dataclasses.replace(mats, friction_angle=np.radians([0.0, 30.0]))  # a stage without friction
    assert np.array_equal(table(changed), np.tan(np.radians([[0.0, 0.0], [0.0, 30.0]])))


def test_the_compiled_verlet_check_decides_only_where_the_reference_finds_the_lists_complete():
    """refdem.compiled.checks.verlet_still_complete against VerletCollider._search_reason on the
    turning-box scene, its bodies and its box moved and turned by random amounts around the search
    threshold: whenever the compiled check says "still complete" the reference says so too, and it
    does say so for small turns and moves (so the check is not simply always undecided)."""
    pytest.importorskip("numba")
    from refdem.engines import Collider

    scene = turning_box_scene()
    collider = Simulation(scene, build_pipeline(scene, skin=2e-4, kernels="compiled")).engine(Collider)
    assert collider.compiled
    collider(scene)  # the first search
    b, verlet = scene.bodies, collider.verlet
    ref = {k: v.copy() for k, v in verlet._ref.items()}
    rng = np.random.default_rng(7)
    decided = undecided = 0
    for trial in range(400):
        b.pos[:] = ref["pos"] + rng.normal(0.0, 1.0, b.pos.shape) * verlet._threshold * rng.uniform(0.0, 0.5)
        angle = rng.uniform(0.0, 2.0) * verlet._threshold / np.linalg.norm(ref["box_half"][0])
        b.ori[-1] = quaternion.from_rotation_vector(np.array([angle, 0.0, 0.0])) if trial % 4 else b.ori[-1]
        fast = collider._still_complete(b)
        reference = verlet._search_reason(b.pos, b.radius, b.is_sphere, b.box_ids, collider.box_rotations(b),
                                          b.half_size[b.box_ids]) is None
        assert reference or not fast, trial
        decided += fast
        undecided += not fast
    assert decided > 50 and undecided > 50


def test_the_verlet_decision_test_catches_a_bug_planted_in_the_compiled_check(tmp_path):
    """The test above, run against a copy whose compiled check counts half a turned box's angle: it
    then calls lists complete that the reference would search again."""
    pytest.importorskip("numba")
    from pathlib import Path

    from planted_source import planted_copy, run_python

    copy = planted_copy("compiled_verlet_half_turn", tmp_path / "copy")
    code = ("import sys; sys.path.insert(0, {tests!r}); import test_fixed_costs as t\n"
            "try:\n    t.test_the_compiled_verlet_check_decides_only_where_the_reference_finds_the_lists_complete()\n"
            "except AssertionError:\n    print('caught')\nelse:\n    print('missed')")
    out = run_python(copy, code.format(tests=str(Path(__file__).resolve().parent)))
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "caught", out.stdout
