"""The periodic cell's pieces on their own (refdem.periodic): the cell's integration and images, the
collider against a brute-force search, the order of the cell update against Newton, the
PeriTriaxController's strain control, and the errors of bad input."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from jobs import LATTICE_MATERIAL, materials
from refdem.engines import build_pipeline
from refdem.periodic import PeriodicCell, PeriodicRun, PeriTriaxController, periodic_scene
from refdem.periodic.collider import PeriodicCollider, periodic_pairs

MATS = materials(dict(material=LATTICE_MATERIAL))


def sheared_cell():
    h = np.diag([1.0, 1.2, 0.9])
    h[0, 1] = 0.35  # the second base vector leans along x (simple shear of 0.35/1.2)
    return PeriodicCell(h)


def test_cell_integration_is_yade_product():
    """(P1)-(P3): n steps of a constant L give F = (I + dt L)^n and H = F H0, S = L H_prev."""
    L = np.array([[0.1, 0.3, 0.0], [0.0, -0.2, 0.0], [0.05, 0.0, 0.1]])
    h0 = np.diag([1.0, 2.0, 3.0])
    cell = PeriodicCell(h0)
    cell.vel_grad = L
    dt = 1e-3
    for _ in range(50):
        cell.integrate(dt)
    step = np.eye(3) + dt * L
    power = np.linalg.matrix_power(step, 50)
    assert np.allclose(cell.trsf, power, rtol=1e-13, atol=1e-15)
    assert np.allclose(cell.hsize, power @ h0, rtol=1e-13, atol=1e-15)
    assert np.allclose(cell.prev_hsize, np.linalg.matrix_power(step, 49) @ h0, rtol=1e-13, atol=1e-15)
    c = np.array([[1.0, -1.0, 0.0]])
    assert np.allclose(cell.shift_velocity(c), (L @ cell.prev_hsize @ c[0])[None], rtol=1e-13)
    assert cell.volume == pytest.approx(np.linalg.det(power) * 6.0, rel=1e-13)


def test_nearest_image_in_a_sheared_cell():
    cell = sheared_cell()
    rng = np.random.default_rng(1)
    d = rng.uniform(-3.0, 3.0, (200, 3))
    got = cell.nearest_image(d)
    offsets = np.array(list(itertools.product(range(-5, 6), repeat=3)), float)
    images = d[:, None, :] + (offsets @ cell.hsize.T)[None]
    best = np.linalg.norm(images, axis=2).min(axis=1)
    assert np.allclose(np.linalg.norm(d + cell.shift(got), axis=1), best, rtol=1e-14)


def test_collider_finds_every_pair_of_a_sheared_cell():
    """The tree search in scaled reduced coordinates against all images of all pairs."""
    cell = sheared_cell()
    rng = np.random.default_rng(2)
    pos = rng.uniform(-1.0, 2.0, (120, 3))  # unwrapped, as positions are kept
    radius = rng.uniform(0.05, 0.1, 120)
    skin = 0.02
    got = {tuple(p) for p in periodic_pairs(cell, pos, radius, skin)}
    offsets = np.array(list(itertools.product(range(-4, 5), repeat=3)), float) @ cell.hsize.T
    expected = set()
    for i, j in itertools.combinations(range(120), 2):
        dist = np.linalg.norm(pos[j] - pos[i] + offsets, axis=1).min()
        if dist <= radius[i] + radius[j] + skin:
            expected.add((i, j))
    assert got == expected and len(expected) > 20


def test_cell_moves_one_step_after_the_bodies():
    """YADE's order (core/Scene.cpp, pkg/dem/NewtonIntegrator.cpp): a velocity gradient assigned before
    a step is applied by that step's Newton (the bodies move, v = L x), and the cell integrates it
    at the start of the next step."""
    cell = PeriodicCell(np.diag([4.0, 4.0, 4.0]))
    pos = np.array([[1.0, 1.0, 1.0], [3.0, 2.0, 1.5]])
    scene = periodic_scene(pos, [0.4, 0.4], MATS, cell, 1e-3)
    run = PeriodicRun(scene)
    L = np.zeros((3, 3))
    L[0, 1] = 2.0
    cell.set_vel_grad(L)
    run.run(1)
    assert np.array_equal(cell.trsf, np.eye(3))
    assert np.allclose(scene.bodies.vel, pos @ L.T, rtol=1e-15)
    assert np.allclose(scene.bodies.angvel, [[0.0, 0.0, -1.0]] * 2, rtol=1e-15)  # the cell's spin
    run.run(1)
    assert np.allclose(cell.trsf, np.eye(3) + 1e-3 * L, rtol=1e-15)


def test_two_spheres_touch_across_the_boundary():
    """Body 2 near the upper x face, body 1 near the lower one: the contact is with the image of 2
    shifted by one cell towards -x, cell_dist = (-1, 0, 0), with the overlap of the images."""
    cell = PeriodicCell(np.diag([2.0, 2.0, 2.0]))
    scene = periodic_scene([[0.05, 1.0, 1.0], [1.5, 1.0, 1.0]], [0.3, 0.3], MATS, cell, 1e-5)
    run = PeriodicRun(scene)
    run.run(1)
    table = scene.contacts["sphere_sphere"]
    (idx,) = table.real_ids()
    assert np.array_equal(table["cell_dist"][idx], [-1.0, 0.0, 0.0])
    assert table["un"][idx] == pytest.approx(0.6 - 0.55, rel=1e-12)
    assert table["normal"][idx] == pytest.approx([-1.0, 0.0, 0.0])


def test_controller_reaches_a_strain_goal():
    """(C4): strain-controlled axes reach ln F_ii = goal (1e-6) with max_strain_rate respected."""
    cell = PeriodicCell(np.diag([4.0, 4.0, 4.0]))
    scene = periodic_scene([[1.0, 1.0, 1.0]], [0.4], MATS, cell, 1e-3)
    goal = [-0.01, 0.004, 0.0]
    ctrl = PeriTriaxController(goal=goal, stress_mask=0, max_strain_rate=[0.5, 0.5, 0.5])
    run = PeriodicRun(scene, controller=ctrl)
    rates = []
    for _ in range(200):
        run.run(1)
        rates.append(np.diag(cell.vel_grad).copy())
    assert np.abs(rates).max() <= 0.5
    assert np.allclose(np.log(np.diag(cell.trsf)), goal, atol=1e-6)
    assert not ctrl.done  # no contact: the unbalanced force is NaN, never below max_unbalanced


@pytest.mark.parametrize("make, message", [
    (lambda: PeriodicCell(np.diag([1.0, -1.0, 1.0])), "positive determinant"),
    (lambda: PeriodicCell(np.eye(3), homo_deform=3), "homo_deform"),
    (lambda: PeriodicCell(np.eye(3)).set_vel_grad(np.eye(2)), "vel_grad"),
    (lambda: PeriTriaxController(stress_mask=8), "stress_mask"),
    (lambda: PeriTriaxController(max_strain_rate=[1.0, 0.0, 1.0]), "max_strain_rate"),
    (lambda: periodic_scene([[0.0, 0.0, 0.0]], [0.0], MATS, PeriodicCell(np.eye(3)), 1e-3), "radius"),
    (lambda: periodic_pairs(PeriodicCell(np.eye(3)), np.zeros((2, 3)) + [[0.0], [0.5]], np.array([0.3, 0.3]), 0.0),
     "too small"),
])
def test_bad_input_is_named(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_walled_pipeline_refuses_a_periodic_scene():
    scene = periodic_scene([[1.0, 1.0, 1.0]], [0.4], MATS, PeriodicCell(np.diag([4.0] * 3)), 1e-3)
    with pytest.raises(ValueError, match="PeriodicRun"):
        build_pipeline(scene, skin=0.0)


def test_verlet_skin_changes_nothing_but_the_searches():
    """The packing under shear with a skin (few searches) and with none (a search every step):
    the same contacts, forces and positions to the bit, the collider's rule (collider.py) at work."""
    import json
    from pathlib import Path

    from jobs import build_refdem

    state = json.loads((Path(__file__).resolve().parent.parent / "data" / "periodic_packing_64.json").read_text())
    shear = np.zeros((3, 3))
    shear[0, 1], shear[1, 1] = 0.5, -0.2
    job = dict(spheres=state["spheres"], material=state["material"], cell=state["cell"], dt=state["dt"],
               damping=0.2, phases=[])
    runs = []
    for skin in (0.1 * min(state["spheres"]["radius"]), 0.0):
        run = build_refdem(job, skin=skin)
        run.scene.cell.set_vel_grad(shear)
        runs.append((run, run.run(300, record_every=50)))
    (with_skin, records_skin), (without, records_plain) = runs
    searches = [run.simulation.engine(PeriodicCollider).n_searches for run in (with_skin, without)]
    assert searches[0] < 100 and searches[1] == 300, searches
    for a, b in zip(records_skin, records_plain):
        assert np.array_equal(a["pos"], b["pos"]) and np.array_equal(a["force"], b["force"])
        assert np.array_equal(a["contacts"]["id1"], b["contacts"]["id1"])
        assert np.array_equal(a["contacts"]["shear_force"], b["contacts"]["shear_force"])
