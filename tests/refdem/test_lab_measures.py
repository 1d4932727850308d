"""Lab measurements on configurations small enough to compute by hand (compression positive)."""
from __future__ import annotations

import numpy as np
import pytest

import refdem.lab.measures as measures
from refdem.lab.measures import LAB_SERIES, invariants, log_strains
from refdem.lab.sample import lab_simulation, lattice_sample
from refdem.lab.triaxial import WALL_AXIS, WALL_SIGN
from refdem.scene import MaterialTable

MATS = MaterialTable(names=("sand",), young=np.array([5e7]), stiffness_ratio=np.array([0.5]),
                     friction_angle=np.radians([30.0]), density=np.array([2600.0]))
WALLS = {"left": 0, "right": 1, "bottom": 2, "top": 3, "back": 4, "front": 5}
R = 0.005
E = 5e7


def lab(kind="triaxial"):
    z = ["idle", 0] if kind == "biaxial" else ["stress", 1.0]
    return {"kind": kind, "walls": WALLS, "thickness": 0.01,
            "stages": [{"name": "s", "control": [["stress", 1.0], ["stress", 1.0], z], "max_vel": 1e-12,
                        "record_every": 1, "stop": {"steps": 1}}]}


def box_run(centres, radii, half_inner, kind="triaxial", gravity=(0.0, 0.0, 0.0)):
    """Spheres at given centres inside walls whose inner faces are at +-half_inner; one step run
    (walls practically still), so contact forces exist."""
    n = len(centres)
    state, _ = lattice_sample((n, 1, 1), radius=R, spread=0.0, kind=kind)
    state.pos[6:] = centres
    state.radius[6:] = radii
    for w in range(6):
        a = WALL_AXIS[w]
        state.pos[w, a] = -WALL_SIGN[w] * (half_inner[a] + 0.005)
    state.half_size[:6] = np.where(np.eye(3)[WALL_AXIS] > 0, 0.005, 1.0)
    run = lab_simulation(state, MATS, lab(kind), dt=1e-9, gravity=gravity)
    run.start_stage(0)
    run.sim.step()
    return run


def squeezed(un=2e-5):
    """One sphere pressed by the left and right walls (overlap un each), far from the others."""
    return box_run(np.zeros((1, 3)), [R], np.array([R - un, 3 * R, 4 * R]))


def test_wall_stress_and_love_weber_of_a_squeezed_sphere():
    un = 2e-5
    run = squeezed(un)
    m = run.record_values(run.sim.scene)
    f = E * R * un  # kn = E R (box contact), force on each wall
    w, h, d = 2 * (R - un), 6 * R, 8 * R
    assert m["stress_xx"] == pytest.approx(f / (h * d), rel=1e-12)  # compression positive
    assert m["stress_yy"] == 0.0 and m["stress_zz"] == 0.0
    # branch = centre - contact point, |l| = R - un/2 (contact point halfway into the overlap)
    assert m["lw_xx"] == pytest.approx(2 * f * (R - un / 2) / (w * h * d), rel=1e-9)
    assert m["lw_yy"] == m["lw_zz"] == m["lw_xy"] == m["lw_xz"] == m["lw_yz"] == 0.0
    assert m["q"] == pytest.approx(-m["stress_xx"] / 2, rel=1e-15)
    assert m["p"] == pytest.approx(m["stress_xx"] / 3, rel=1e-15)
    assert m["porosity"] == pytest.approx(1 - 4 / 3 * np.pi * R**3 / (w * h * d), rel=1e-12)
    assert m["coordination"] == 0.0  # wall contacts do not count
    assert m["unbalanced"] == pytest.approx(0.0, abs=1e-12)  # symmetric
    assert set(m) == set(LAB_SERIES)


def test_love_weber_catches_wall_branch_to_the_wall_centre(monkeypatch):
    """YADE getStress's branch (x1 - x2 = wall centre - sphere centre) is wrong with walls."""
    def wrong(scene, volume):
        b = scene.bodies
        total = np.zeros((3, 3))
        for table in scene.contacts.values():
            idx = table.real_ids()
            f = table.history["normal_force"][idx] + table.history["shear_force"][idx]
            total += np.einsum("ci,cj->ij", f, b.pos[table.id2[idx]] - b.pos[table.id1[idx]])
        return 0.5 * (total + total.T) / volume

    monkeypatch.setattr(measures, "love_weber_stress", wrong)
    with pytest.raises(AssertionError):
        test_wall_stress_and_love_weber_of_a_squeezed_sphere()


def test_love_weber_of_a_sphere_pair_and_coordination():
    un = 1e-5
    gap = 2 * R - un
    centres = np.array([[-gap / 2, 0, 0], [gap / 2, 0, 0]])
    run = box_run(centres, [R, R], np.array([3 * R, 3 * R, 3 * R]))
    m = run.record_values(run.sim.scene)
    kn = E * R  # harm(E R, E R) for equal radii
    f = kn * un
    assert m["lw_xx"] == pytest.approx(f * gap / (6 * R) ** 3, rel=1e-9)
    assert abs(m["lw_yy"]) < 1e-12 and abs(m["lw_xy"]) < 1e-12
    assert m["coordination"] == 2 * 1 / 2
    # free pair: each body carries f, the contact carries f -> unbalanced 1
    assert m["unbalanced"] == pytest.approx(1.0, rel=1e-12)


def test_unbalanced_force_counts_gravity():
    run = box_run(np.zeros((1, 3)), [R], np.array([3 * R] * 3), gravity=(0.0, -9.81, 0.0))
    # no contact: YADE gives NaN (0/0)
    assert np.isnan(run.record_values(run.sim.scene)["unbalanced"])
    un = 2e-5
    run = squeezed(un)
    scene = run.sim.scene
    scene.gravity = np.array([0.0, -9.81, 0.0])
    mass = 4 / 3 * np.pi * R**3 * 2600.0
    f = E * R * un
    assert run.record_values(scene)["unbalanced"] == pytest.approx(mass * 9.81 / f, rel=1e-9)


def test_biaxial_porosity_and_invariants():
    run = box_run(np.zeros((1, 3)), [R], np.array([3 * R, 4 * R, 0.5]), kind="biaxial")
    m = run.record_values(run.sim.scene)
    assert m["porosity"] == pytest.approx(1 - np.pi * R**2 / (6 * R * 8 * R), rel=1e-12)
    inv = invariants(np.array([1.0, 3.0, 7.0]), np.array([0.1, 0.2, 0.4]), "biaxial")
    assert inv == dict(q=2.0, p=2.0, strain_lateral=0.1, strain_vol=pytest.approx(0.3))
    inv = invariants(np.array([1.0, 3.0, 7.0]), np.array([0.1, 0.2, 0.4]), "triaxial")
    assert inv == dict(q=-1.0, p=pytest.approx(11 / 3), strain_lateral=pytest.approx(0.25), strain_vol=pytest.approx(0.7))


def test_strains_are_shortening_positive():
    assert log_strains(np.array([0.9, 1.0, 1.1]), np.ones(3)) == pytest.approx(-np.log([0.9, 1.0, 1.1]))
    assert log_strains(np.array([0.9, 1.0, 1.1]), np.ones(3))[0] > 0
