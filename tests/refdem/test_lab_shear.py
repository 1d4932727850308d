"""The shear-box engine of refdem against the KinemSimpleShearBox formulas (yade-formulas §7.4).

Each test computes the expected value from the formula written out independently here and
fails on a planted bug (shown by the ``planted`` parametrisations).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from demval.shearbox import shear_box_plates
from refdem import quaternion
from refdem.lab import shear as sb
from refdem.scene import MaterialTable, Scene

L, H, W, T = 0.05, 0.02, 0.02, 0.001


def plate_scene(dt=1e-5):
    """The six plates of the shear box and one sphere resting on the bottom plate."""
    centres, halves = shear_box_plates((L, H, W), T)
    pos = np.vstack((centres, [[L / 2, 0.002, W / 2]]))
    half = np.vstack((halves, np.zeros((1, 3))))
    mats = MaterialTable(("m",), np.array([1e7]), np.array([0.38]), np.array([0.4]), np.array([2600.0]))
    blocked = np.zeros((7, 6), bool)
    blocked[:6] = True
    return Scene.from_arrays(pos=pos, radius=[0] * 6 + [0.002], half_size=half, material=[0] * 7,
                             materials=mats, dt=dt, blocked=blocked)


def test_contact_area_is_inner_length_times_width():
    centres, halves = shear_box_plates((L, H, W), T)
    assert sb.contact_area(centres, halves) == pytest.approx(L * W, rel=1e-14)
    centres[sb.RIGHT, 0] += 1e-3  # a longer box
    assert sb.contact_area(centres, halves) == pytest.approx((L + 1e-3) * W, rel=1e-14)


@pytest.mark.parametrize("angle", [0.0, 1e-3, 0.2, -0.3])
def test_eigen_angle_of_a_z_rotation(angle):
    q = quaternion.from_rotation_vector(np.array([[0.0, 0.0, angle]]))[0]
    assert sb.eigen_angle(q) == pytest.approx(abs(angle), abs=1e-15)


def test_first_tilt_uses_dx_over_d():
    """Upright plates (alpha = pi/2): d_alpha = -atan(dX / (y_top - y_lat))."""
    d = sb.tilt_increment(1e-6, 2e-7, 0.0205, 0.01, math.pi / 2)
    assert d == pytest.approx(-math.atan(1e-6 / 0.0105), rel=1e-12)


@pytest.mark.parametrize("planted", [False, True])
def test_later_tilts_keep_the_plates_straight(planted):
    """Tilted plates: cot(alpha + d_alpha) = cot(alpha) + dX / (2 D), D = y_top - y_lat, so the
    top end of a lateral plate of half-height D follows the top plate's dX (its centre moves dX/2).
    Planted: the first-tilt rule (dX / D) everywhere."""
    alpha, dx, y_top, y_lat = math.pi / 2 - 0.05, 2e-6, 0.0205, 0.01
    if planted:
        d = -math.atan(dx / (y_top - y_lat))
    else:
        d = sb.tilt_increment(dx, 0.0, y_top, y_lat, alpha)
    expected = math.atan(1.0 / (1.0 / math.tan(alpha) + dx / (2 * (y_top - y_lat)))) - alpha
    assert (abs(d - expected) <= 1e-12 * abs(expected)) != planted


@pytest.mark.parametrize("planted", [False, True])
def test_let_move_velocities_and_spin(planted):
    """letMove(dX, dY): top plate (dX, dY, 0)/dt, lateral plates half of it, spin d_alpha/dt about z.
    Planted: lateral plates at the full top-plate speed."""
    scene = plate_scene()
    b, dt = scene.bodies, scene.dt
    box = sb.SimpleShearBox(range(6))
    dx, dy = 3e-7, -1e-7
    box.let_move(b, dx, dy, dt)
    if planted:
        b.vel[sb.LEFT] = b.vel[sb.TOP]
    np.testing.assert_array_equal(b.vel[sb.TOP], [dx / dt, dy / dt, 0.0])
    ok = np.array_equal(b.vel[sb.LEFT], [dx / (2 * dt), dy / (2 * dt), 0.0])
    assert ok != planted
    d_alpha = -math.atan(dx / (b.pos[sb.TOP, 1] + dy - (b.pos[sb.LEFT, 1] + dy)))
    np.testing.assert_array_equal(b.angvel[sb.LEFT], [0.0, 0.0, d_alpha / dt])
    np.testing.assert_array_equal(b.angvel[sb.RIGHT], b.angvel[sb.LEFT])
    assert not b.angvel[sb.TOP].any() and not b.vel[sb.BOTTOM].any()


def test_tilt_follows_the_top_plate_over_many_steps():
    """Integrating letMove's spin with Newton's rotation rule: after u of shear the lateral plates
    lean by atan(u / (2 D)) up to the first step's excess (YADE's first tilt is dX/D)."""
    scene = plate_scene()
    b, dt = scene.bodies, scene.dt
    box = sb.SimpleShearBox(range(6))
    dx, n = 1e-7, 2000
    for _ in range(n):
        box.let_move(b, dx, 0.0, dt)
        b.pos += dt * b.vel
        spin = b.angvel * dt
        b.ori[:6] = quaternion.normalize(quaternion.multiply(quaternion.from_rotation_vector(spin[:6]), b.ori[:6]))
    D = b.pos[sb.TOP, 1] - b.pos[sb.LEFT, 1]
    lean = sb.eigen_angle(b.ori[sb.LEFT])
    first_excess = math.atan(dx / D) - math.atan(dx / (2 * D))
    assert lean == pytest.approx(math.atan(n * dx / (2 * D)) + first_excess, rel=1e-6)
    assert b.pos[sb.TOP, 0] - b.pos[sb.LEFT, 0] == pytest.approx(L / 2 + T / 2 + n * dx / 2, rel=1e-9)


@pytest.mark.parametrize("planted", [False, True])
def test_cnl_height_increment_damping_and_clamp(planted):
    """dH = (1 - wallDamping)(F - f0)/K, |dH| <= max_vel dt, 0 without stiffness. Planted: no
    damping factor."""
    f = (lambda F, f0, K, wd, mv, dt: (F - f0) / K if K else 0.0) if planted else sb.cnl_height_increment
    got = f(10.2, 10.0, 4e4, 0.2, 1.0, 1e-5)
    assert (got == pytest.approx(0.8 * 0.2 / 4e4, rel=1e-12)) != planted
    assert sb.cnl_height_increment(10.0, 10.2, 4e4, 0.2, 1.0, 1e-5) == pytest.approx(-0.8 * 0.2 / 4e4, rel=1e-12)
    assert sb.cnl_height_increment(1e3, 10.0, 4e4, 0.2, 1.0, 1e-5) == 1.0 * 1e-5  # clamped
    assert sb.cnl_height_increment(-1e3, 10.0, 4e4, 0.2, 0.5, 1e-5) == -0.5 * 1e-5
    assert sb.cnl_height_increment(1e3, 10.0, 0.0, 0.2, 1.0, 1e-5) == 0.0


def _contact_on_top(scene, fn, kn):
    from refdem.interactions import ContactTable

    table = scene.contacts.setdefault("box_sphere", ContactTable("box_sphere"))
    table.set_pairs(np.array([[sb.BOTTOM, 6], [sb.TOP, 6]]))  # tables are sorted by (id1, id2)
    table.real[:] = True
    table.history["normal_force"][:] = [[0.0, 0.0, 0.0], [0.0, fn, 0.0]]
    table.history["kn"][:] = kn


def test_top_stiffness_counts_loaded_contacts_of_the_top_plate_only():
    scene = plate_scene()
    _contact_on_top(scene, -2.0, 5e4)
    assert sb.top_stiffness(scene, sb.TOP) == 5e4
    _contact_on_top(scene, 0.0, 5e4)
    assert sb.top_stiffness(scene, sb.TOP) == 0.0


def test_cnl_engine_holds_f0_and_shears():
    """First CNL step: f0 = F_top,y; then dH from the force excess, dX = shear_speed dt."""
    scene = plate_scene()
    b, dt = scene.bodies, scene.dt
    _contact_on_top(scene, -3.0, 2e4)
    box = sb.SimpleShearBox(range(6))
    box.configure("cnl", shear_speed=0.01, max_vel=1.0, wall_damping=0.2)
    b.force[sb.TOP] = (0.0, 3.0, 0.0)
    box(scene)
    assert box.f0 == 3.0 and box.delta_h == 0.0
    assert b.vel[sb.TOP, 0] == pytest.approx(0.01) and b.vel[sb.TOP, 1] == 0.0
    b.force[sb.TOP] = (0.0, 3.1, 0.0)  # more load than f0: the plate moves up
    box(scene)
    assert box.delta_h == pytest.approx(0.8 * 0.1 / 2e4, rel=1e-12)
    assert b.vel[sb.TOP, 1] == pytest.approx(box.delta_h / dt, rel=1e-14)
    assert box.gamma == pytest.approx(2 * 0.01 * dt)


def test_ctd_moves_down_until_the_goal_then_stops_once():
    scene = plate_scene()
    b, dt = scene.bodies, scene.dt
    box = sb.SimpleShearBox(range(6))
    box.configure("compression", normal_stress=1e4, speed=0.1)
    area = L * W
    b.force[sb.TOP] = (0.0, 0.99e4 * area, 0.0)
    box(scene)
    assert b.vel[sb.TOP, 1] == pytest.approx(-0.1) and b.vel[sb.LEFT, 1] == pytest.approx(-0.05)
    b.force[sb.TOP] = (0.0, 1.01e4 * area, 0.0)
    box(scene)
    assert not b.vel[:3].any() and box.reached
    b.vel[sb.TOP] = (0.0, -1.0, 0.0)  # nothing is done again while the goal holds
    box(scene)
    assert b.vel[sb.TOP, 1] == -1.0
