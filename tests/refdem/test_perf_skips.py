"""Work the step skips without changing a bit: rotation matrices of boxes that are not rotated,
the servo's sum over a contact table that holds no wall."""
from __future__ import annotations

import numpy as np

from refdem.engines import Simulation, build_pipeline
from refdem.geometry import box_sphere
from refdem.lab.triaxial import TriaxialStressController
from tests.refdem.test_perf_kernels import small_scene


def run(steps=20, seed=4):
    """The kernel test scene with its tilted floor turned back to the identity orientation."""
    scene = small_scene(seed)
    scene.bodies.ori[-2] = [1.0, 0.0, 0.0, 0.0]
    sim = Simulation(scene, build_pipeline(scene, skin=2e-4, timestepper="global_stiffness", safety=0.5))
    sim.run(steps)
    b = scene.bodies
    state = dict(pos=b.pos, vel=b.vel, angvel=b.angvel, ori=b.ori, force=b.force, dt=np.array(scene.dt))
    for name, table in scene.contacts.items():
        state[name + ".real"] = table.real
        state.update({f"{name}.{k}": v for k, v in table.history.items()})
    return state, scene


def test_unrotated_boxes_take_the_identity_path(monkeypatch):
    fast, _ = run()
    with monkeypatch.context() as m:
        m.setattr(box_sphere, "_unrotated", lambda ori, boxes: False)
        plain, _ = run()
    assert fast.keys() == plain.keys()
    for key in fast:
        assert fast[key].tobytes() == plain[key].tobytes(), key
    # the run had box contacts, one with the sphere centre inside the box at the start
    assert fast["box_sphere.real"].sum() > 5
    assert box_sphere._unrotated(np.array([[1.0, 0, 0, 0]]), np.array([0]))
    assert not box_sphere._unrotated(np.array([[1.0, 0, 0, 0], [1.0, 0, 1e-300, 0]]), np.array([0, 1]))


def test_servo_stiffness_skips_only_tables_without_walls():
    """The walls' stiffness from the box table alone equals the sum over every table; a wall that
    is a sphere is looked for in the sphere table too."""
    _, scene = run(steps=5)
    walls = np.flatnonzero(~scene.bodies.is_sphere)
    sphere = int(scene.contacts["sphere_sphere"].id1[scene.contacts["sphere_sphere"].real][0])
    for ids in (walls, np.array([sphere])):
        tsc = TriaxialStressController.__new__(TriaxialStressController)
        tsc.walls, tsc._wall_index = np.resize(ids, 6), None
        tsc.update_stiffness(scene)
        expected = np.zeros(6)
        index = np.full(len(scene.bodies), -1)
        index[tsc.walls] = np.arange(6)
        for table in scene.contacts.values():
            idx = table.real_ids()
            fn = table.history["normal_force"][idx]
            idx = idx[np.einsum("ij,ij->i", fn, fn) != 0.0]
            for side in (table.id1[idx], table.id2[idx]):
                w = index[side]
                expected += np.bincount(w[w >= 0], weights=table.history["kn"][idx][w >= 0], minlength=6)
        assert np.array_equal(tsc.stiffness, expected)
        assert tsc.stiffness.any()
