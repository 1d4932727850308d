"""The servo engine (YADE TriaxialStressController, yade-formulas §7.1) on small hand-made scenes.

Each check is paired with a planted bug (a wrong formula monkeypatched into
``refdem.lab.triaxial``) that the same check rejects.
"""
from __future__ import annotations

import numpy as np
import pytest

import refdem.lab.triaxial as tsc_mod
from refdem.lab.sample import lab_simulation, lattice_sample
from refdem.lab.triaxial import WALL_AXIS, WALL_SIGN, box_size, grow_particles, growth_multiplier
from refdem.scene import MaterialTable

MATS = MaterialTable(names=("sand", "wall"), young=np.array([5e7, 5e7]), stiffness_ratio=np.array([0.5, 0.5]),
                     friction_angle=np.radians([30.0, 0.0]), density=np.array([2600.0, 2600.0]))
WALLS = {"left": 0, "right": 1, "bottom": 2, "top": 3, "back": 4, "front": 5}


def lab(control, *, method="walls", max_vel=1.0, stop=None, kind="triaxial", **stage):
    return {"kind": kind, "walls": WALLS, "thickness": 0.01, "stress_update_every": 10,
            "stages": [dict(name="s", control=control, method=method, max_vel=max_vel, record_every=10,
                            stop=stop or {"steps": 10}, **stage)]}


def free_walls_run(control, *, max_vel=1.0, dt=1e-9, counts=(2, 3, 4)):
    """Walls far from a small non-cubic sample (no contact during the test)."""
    state, _ = lattice_sample(counts, wall_material=1)
    run = lab_simulation(state, MATS, lab(control, max_vel=max_vel), dt=dt)
    run.start_stage(0)
    return run


# -- steady speed of the stress servo -------------------------------------------------------------


def steady_speed_errors(steps=200, max_vel=0.5):
    """|v_w| / (3.75 max_vel_a) - 1 for every wall after ``steps`` steps far from the goal, and
    whether each wall moves inwards."""
    run = free_walls_run([["stress", 1e4]] * 3, max_vel=max_vel)
    run.sim.run(steps)
    b = run.sim.scene.bodies
    size = box_size(b.pos[:6], 0.01)
    expected_axis = 3.75 * 3.0 * size / size.sum() * max_vel  # yade-formulas §7.1: 3.75 x max_vel_i
    v = b.vel[np.arange(6), WALL_AXIS]
    inwards = np.sign(v) == WALL_SIGN
    return np.abs(np.abs(v) / expected_axis[WALL_AXIS] - 1.0), inwards


STEADY_TOL = 1e-9  # 0.8^200 ~ 4e-20; the per-axis caps keep the strain rate isotropic (ratios constant)


def test_servo_steady_speed_is_3_75_max_vel_per_axis():
    err, inwards = steady_speed_errors()
    assert inwards.all()
    assert err.max() < STEADY_TOL, err


@pytest.mark.parametrize("bug", ["memory_0.79", "cap_not_per_axis"])
def test_servo_steady_speed_catches_planted_bugs(monkeypatch, bug):
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")  # the bug is planted in the reference servo (refdem.compiled.servo has its own test)
    if bug == "memory_0.79":
        monkeypatch.setattr(tsc_mod, "SERVO_MEMORY", 0.79)
    else:
        monkeypatch.setattr(tsc_mod, "axis_max_velocities", lambda size, max_vel: np.full(3, max_vel))
    err, _ = steady_speed_errors()
    assert err.max() > 1e3 * STEADY_TOL


# -- strain-rate ramp --------------------------------------------------------------------------------


def strain_ramp_errors(rate=0.5, steps=1000):
    """Top/bottom wall speed against -0.5 rate h (1 - 0.99^n), x and z stress-controlled."""
    run = free_walls_run([["stress", 1e4], ["strain_rate", rate], ["stress", 1e4]], dt=1e-8)
    b = run.sim.scene.bodies
    ratios = []
    for n in range(1, steps + 1):
        h = b.pos[3, 1] - b.pos[2, 1] - 0.01  # the height the engine sees in step n
        run.sim.step()
        target = 0.5 * rate * h  # top moves down, bottom up (compression positive rate)
        ratios.append((-b.vel[3, 1] / target, b.vel[2, 1] / target))
    ratios = np.array(ratios)
    ramp = 1.0 - 0.99 ** np.arange(1, steps + 1)
    return np.abs(ratios - ramp[:, None]).max(), ratios


RAMP_TOL = 1e-5  # the target drifts with h: rate x time = 5e-6 relative over the test


def test_strain_rate_wall_ramps_like_0_99_power_n():
    err, ratios = strain_ramp_errors()
    assert err < RAMP_TOL
    assert ratios[458, 0] == pytest.approx(0.99, abs=1e-4)  # ~460 steps to 99 % (yade-formulas §7.1)


@pytest.mark.parametrize("bug", ["no_ramp", "no_half"])
def test_strain_rate_ramp_catches_planted_bugs(monkeypatch, bug):
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")  # the bug is planted in the reference servo (refdem.compiled.servo has its own test)
    if bug == "no_ramp":
        monkeypatch.setattr(tsc_mod, "strain_rate_velocity", lambda v, s, g, L, d: -s * 0.5 * g * L)
    else:
        monkeypatch.setattr(tsc_mod, "strain_rate_velocity", lambda v, s, g, L, d: v + (-s * g * L - v) * (1 - d))
    err, _ = strain_ramp_errors()
    assert err > 100 * RAMP_TOL


# -- one servo step against a hand computation ---------------------------------------------------------


def squeezed_sphere_run(overlap=1e-5, goal=1e4, max_vel=1.0):
    """One sphere (R = 5 mm) touching the left and right walls with ``overlap`` each; the y, z walls
    are far (a box 4R x 6R x 8R inside)."""
    r = 0.005
    state, _ = lattice_sample((1, 1, 1), radius=r, spread=0.0, gap=0.0, wall_material=1)
    state.pos[6] = 0.0
    half_inner = np.array([r - overlap, 3 * r, 4 * r])
    for w in range(6):
        a = WALL_AXIS[w]
        state.pos[w, a] = -WALL_SIGN[w] * (half_inner[a] + 0.005)
    run = lab_simulation(state, MATS, lab([["stress", goal]] * 3, max_vel=max_vel), dt=1e-7)
    run.start_stage(0)
    return run, half_inner


def test_first_servo_step_matches_hand_computation():
    max_vel = 1e4  # a cap far above excess/stiffness: the stiffness branch of the servo
    run, half = squeezed_sphere_run(max_vel=max_vel)
    run.sim.step()
    b = run.sim.scene.bodies
    kn = 5e7 * 0.005  # harm(E R, E R) for a box contact (yade-formulas §2.1)
    f_wall = kn * 1e-5  # contact force on each x wall, pushing it outwards
    w, h, d = 2 * half
    excess = 1e4 * h * d - f_wall  # n.(F - R): the wall carries less than the goal -> moves inwards
    tr = excess / kn
    assert tr < 3 * w / (w + h + d) * max_vel * 1e-7
    assert run.tsc.stiffness[:2] == pytest.approx([kn, kn], rel=1e-15)
    assert b.vel[0, 0] == pytest.approx(0.75 * tr / 1e-7, rel=1e-12)
    assert b.vel[1, 0] == pytest.approx(-0.75 * tr / 1e-7, rel=1e-12)
    # walls without contact: the cap, 0.75 max_vel_a
    assert b.vel[2, 1] == pytest.approx(0.75 * 3 * h / (w + h + d) * max_vel, rel=1e-12)
    # the refreshed stress of the left wall (TSC convention: tension positive)
    assert run.tsc.stress[0, 0] == pytest.approx(-f_wall / (h * d), rel=1e-12)
    assert run.tsc.size0 == pytest.approx(2 * half, rel=1e-15)


def test_first_servo_step_catches_wrong_face_area(monkeypatch):
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")  # the bug is planted in the reference servo (refdem.compiled.servo has its own test)
    original = tsc_mod.TriaxialStressController.target_forces

    def wrong(self, size):  # x walls with the y-face area w d instead of h d
        out = original(self, size)
        out[:2] *= size[0] / size[1]
        return out

    monkeypatch.setattr(tsc_mod.TriaxialStressController, "target_forces", wrong)
    with pytest.raises(AssertionError):
        test_first_servo_step_matches_hand_computation()


def test_stiffness_refresh_rule_every_step_before_100_then_every_interval():
    run, _ = squeezed_sphere_run(overlap=1e-7, goal=1.0, max_vel=1e-9)  # walls nearly still
    sim, table = run.sim, run.sim.scene.contacts["box_sphere"]
    sim.step()  # the contacts become real in the first step
    seen = [run.tsc.stiffness[0]]
    for _ in range(1, 130):
        it = sim.scene.step
        idx = table.real_ids()
        table.history["kn"][idx] = 1e5 + it  # a different kn at every step
        sim.step()
        seen.append(run.tsc.stiffness[0])
    seen = np.array(seen)
    # the law does not change kn; the engine sums kn of the contacts with |Fn| != 0
    updated = np.array([it < 100 or it % 10 == 0 for it in range(130)])
    expected = np.maximum.accumulate(np.where(updated, 1e5 + np.arange(130), 0.0))
    expected[0] = 5e7 * 0.005  # step 0: kn of the new contact, E R
    assert np.array_equal(seen, expected)


# -- growth (internal compaction) ------------------------------------------------------------------


def test_growth_multiplier_rule():
    s = -1e4  # TSC convention: compression negative
    assert growth_multiplier(s, 0.0, 1.001) == 1.001  # no stress yet: the cap
    assert growth_multiplier(s, -2.5e3, 1.001) == pytest.approx(1 + 0.75 * 0.001, rel=1e-15)
    assert growth_multiplier(s, -1.2e4, 1.001) == pytest.approx(1 - 0.2 * 0.001, rel=1e-12)  # shrink past the goal
    run = free_walls_run([["stress", 1e4]] * 3)
    tsc = run.tsc
    tsc.configure([["stress", 1e4], ["stress", 2e4], ["stress", 3e4]], method="growth",
                  max_multiplier=1.001, final_max_multiplier=1.00001)
    tsc.mean_stress = -1.9e4  # below the mean goal -2e4 in magnitude: keep the first cap
    assert tsc.growth_step_multiplier() == pytest.approx(1 + 0.05 * 0.001, rel=1e-12)
    assert tsc.max_multiplier == 1.001
    tsc.mean_stress = -2.1e4  # reached: switch to the final cap for good
    assert tsc.growth_step_multiplier() == pytest.approx(1 - 0.05 * 0.00001, rel=1e-9)
    tsc.mean_stress = -1.0e4
    assert tsc.max_multiplier == 1.00001 and tsc.growth_step_multiplier() == pytest.approx(1 + 0.5 * 0.00001, rel=1e-9)


def growth_errors(grow, m=1.01):
    """Relative errors of one growth against growParticles semantics (yade-formulas §7.1)."""
    run, _ = squeezed_sphere_run(overlap=1e-6)
    run.sim.step()
    scene = run.sim.scene
    b = scene.bodies
    before = dict(radius=b.radius.copy(), mass=b.mass.copy(), inertia=b.inertia.copy(),
                  kn=scene.contacts["box_sphere"].history["kn"].copy(), ks=scene.contacts["box_sphere"].history["ks"].copy())
    grow(scene, m)
    s = 6  # the sphere; walls 0..5 are fixed and must not change
    table = scene.contacts["box_sphere"]
    real = table.real_ids()
    errs = [
        abs(b.radius[s] / before["radius"][s] / m - 1),
        abs(b.mass[s] / before["mass"][s] / m**3 - 1),
        np.max(np.abs(b.inertia[s] / before["inertia"][s] / m**5 - 1)),
        np.max(np.abs(table.history["kn"][real] / before["kn"][real] / m - 1)),
        np.max(np.abs(table.history["ks"][real] / before["ks"][real] / m - 1)),
        np.max(np.abs(b.mass[:6] - before["mass"][:6])) / before["mass"][:6].max(),
    ]
    return max(errs)


def test_grow_particles_scales_radius_mass_inertia_and_contact_stiffness():
    assert growth_errors(grow_particles) < 1e-14


def test_grow_particles_check_catches_planted_bugs():
    def mass_squared(scene, m):
        grow_particles(scene, m)
        scene.bodies.mass[6] /= m

    def walls_too(scene, m):
        grow_particles(scene, m)
        scene.bodies.mass[:6] *= m**3

    def stiffness_kept(scene, m):
        grow_particles(scene, m)
        for table in scene.contacts.values():
            table.history["kn"][table.real_ids()] /= m

    for wrong in (mass_squared, walls_too, stiffness_kept):
        assert growth_errors(wrong) > 1e-3


def test_growth_happens_every_10_steps_with_walls_still():
    run = free_walls_run([["stress", 1e4]] * 3)
    run.tsc.configure([["stress", 1e4]] * 3, method="growth", max_multiplier=1.001)
    b = run.sim.scene.bodies
    r0 = b.radius[6:].copy()
    radii = []
    for _ in range(35):
        run.sim.step()
        radii.append(b.radius[6] / r0[0])
        assert not b.vel[:6].any()
    # no contact: mean stress 0 -> the cap at iter 0, 10, 20, 30
    expected = 1.001 ** (1 + np.arange(35) // 10)  # stress_update_every = TSC radiusControlInterval
    assert np.allclose(radii, expected, rtol=1e-14, atol=0)
