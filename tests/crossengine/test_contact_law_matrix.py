"""refdem against YADE, record by record, on a matrix of small contact problems.

Each row is run on both engines from the same resolved case; positions, velocities, angular
velocities, forces and torques must agree to 1e-9 relative (max |ref - yade| / max |yade| over all
records and bodies). Each row also names a formula that, changed in refdem (``planted.plant``),
makes the same comparison fail — so no row passes by being insensitive.
"""
from __future__ import annotations

import copy
import shutil

import numpy as np
import pytest

from demval.case import Case
from demval.engines import run_engine
from demval.resolve import resolve
from demval.results import read_results
from planted import plant

pytestmark = pytest.mark.yade
if shutil.which("yade") is None:
    pytestmark = [pytest.mark.yade, pytest.mark.skip(reason="yade is not installed (apt-get install -y yade)")]

TOLERANCE = 1e-9  # a re-implementation of the same formulas reaches 1e-11...1e-16 (yade-formulas §10)
QUANTITIES = ("pos", "vel", "angvel", "force", "torque")

GLASS = dict(young=4.8e10, stiffness_ratio=0.25, friction_deg=30.0, density=2500.0)
STEEL = dict(young=7.0e10, stiffness_ratio=0.3, friction_deg=12.0, density=7800.0)
SOFT = dict(young=1e7, stiffness_ratio=0.4, friction_deg=25.0, density=2000.0)


def sphere(center, radius, material="a", velocity=(0, 0, 0), spin=(0, 0, 0), **extra):
    return dict(shape="sphere", center=list(center), radius=radius, material=material,
                velocity=list(velocity), angular_velocity=list(spin), **extra)


def box(center, half, material="a", orientation=(1, 0, 0, 0), velocity=(0, 0, 0)):
    return dict(shape="box", center=list(center), half_size=list(half), material=material,
                orientation=list(orientation), fixed=True, velocity=list(velocity))


def tilt(deg):
    t = np.radians(deg) / 2
    return (float(np.cos(t)), 0.0, float(np.sin(t)), 0.0)


def case(name, materials, bodies, *, dt, steps, damping=0.0, gravity=(0, 0, 0), overlap=False, gsts=None):
    step = dict(dt=dt) if gsts is None else dict(dt_factor=gsts, timestepper="global_stiffness")
    return dict(name=name, kind="dynamics", materials=materials, bodies=bodies,
                numerics=dict(**step, damping=damping, gravity=list(gravity)),
                run=dict(steps=steps, record_every=1, allow_initial_overlap=overlap))


def at_gap(radius1, radius2, direction, gap):
    """Centre of a sphere of ``radius2`` at ``gap`` from one of ``radius1`` at the origin."""
    d = np.asarray(direction, float)
    return (d / np.linalg.norm(d) * (radius1 + radius2 + gap)).tolist()


def on_slope(deg, half_thickness, radius, overlap):
    """Centre of a sphere resting with ``overlap`` on a box tilted by ``deg`` about y."""
    t = np.radians(deg)
    return ((half_thickness + radius - overlap) * np.array([np.sin(t), 0.0, np.cos(t)])).tolist()


def off_edge(deg_z, edge_point_local, distance):
    """Centre at ``distance`` from the edge through ``edge_point_local`` of a box turned ``deg_z`` about z,
    on the bisector of the two faces meeting there."""
    c, s = np.cos(np.radians(deg_z)), np.sin(np.radians(deg_z))
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    out = rot @ (np.asarray(edge_point_local) + distance * np.array([1.0, 0.0, 1.0]) / np.sqrt(2))
    return out.tolist()


R = 0.01
ROWS = {
    # two equal spheres, oblique and spinning, sticking most of the contact
    "sphere-sphere equal sticking": (
        case("ss-stick", {"a": GLASS}, [
            sphere((0, 0, 0), R, velocity=(0.3, 0.05, 0.0), spin=(0, 0, 20)),
            sphere(at_gap(R, R, (1, 0.05, 0.025), 2e-7), R, velocity=(-0.3, 0, 0.02), spin=(5, 0, 0)),
        ], dt=1e-8, steps=1200),
        "no_shear_rotation",
    ),
    # unequal radii and materials, grazing and sliding: harmonic means, min friction
    "sphere-sphere unequal sliding": (
        case("ss-slide", {"a": GLASS, "b": STEEL}, [
            sphere((0, 0, 0), R, velocity=(0.5, 2.0, 0.0), spin=(0, 0, -30)),
            sphere(at_gap(R, 0.006, (1, 0.1, 0), 2e-7), 0.006, material="b", velocity=(-0.5, -1.0, 0.3)),
        ], dt=1e-8, steps=1000),
        "kn_arithmetic",
    ),
    # the ratcheting correction matters where spin meets a deep, long contact
    "sphere-sphere spin and overlap": (
        case("ss-ratchet", {"a": SOFT}, [
            sphere((0, 0, 0), R, spin=(0, 0, 40), velocity=(0.01, 0, 0)),
            sphere(at_gap(R, R, (1, 0.1, 0), -2e-4), R, spin=(0, 30, 0), velocity=(-0.01, 0.05, 0)),
        ], dt=2e-6, steps=800, overlap=True),
        "no_ratcheting_correction",
    ),
    # one sphere fixed, the other dropped on it off-centre under damped gravity
    "sphere-sphere damped gravity": (
        case("ss-damped", {"a": SOFT}, [
            sphere((0, 0, 0), R, fixed=True),
            sphere(at_gap(R, R, (0.2, 0.05, 1), 1e-5), R, velocity=(0, 0, -0.2)),
        ], dt=5e-6, steps=1500, damping=0.2, gravity=(0, 0, -9.81)),
        "damping_sign_v_old",
    ),
    # a sphere sliding and spinning up on a box under gravity: torque arms
    "box-sphere sliding gravity": (
        case("bs-slide", {"a": SOFT}, [
            sphere((0, 0, R + 0.0002), R, velocity=(1.0, 0.2, -0.1)),
            box((0, 0, -0.01), (0.2, 0.2, 0.01)),
        ], dt=5e-6, steps=1500, gravity=(0, 0, -9.81)),
        "arm_r",
    ),
    # rolling on a tilted box, damped: the shear force is carried by the rotating contact plane
    "box-sphere tilted sticking damped": (
        case("bs-stick", {"a": SOFT}, [
            sphere(on_slope(12, 0.01, R, 8.0e-7), R, spin=(0, 5, 0)),
            box((0, 0, 0), (0.3, 0.2, 0.01), orientation=tilt(12)),
        ], dt=5e-6, steps=1500, damping=0.1, gravity=(0, 0, -9.81), overlap=True),
        "ks_x1.1",
    ),
    # unequal materials, a sphere hitting the edge of a rotated box with spin
    "box-sphere edge unequal materials": (
        case("bs-edge", {"a": GLASS, "b": STEEL}, [
            sphere(off_edge(2.0, (0.1, 0.0, 0.01), R + 1e-7), R, material="b", velocity=(-0.3, 0.1, -0.3), spin=(3, -10, 2)),
            box((0, 0, 0), (0.1, 0.1, 0.01), orientation=(float(np.cos(np.radians(1))), 0.0, 0.0, float(np.sin(np.radians(1))))),
        ], dt=1e-8, steps=1500),
        "kn_x1.1",
    ),
    # a plate driven at imposed velocity (all DOFs blocked, YADE keeps its velocity) pushes a sphere
    "box-sphere driven plate": (
        case("bs-driven", {"a": SOFT}, [
            sphere((0, 0, R + 1e-6), R, velocity=(0.0, 0.0, -0.05)),
            box((0, 0, -0.01), (0.2, 0.2, 0.01), velocity=(0.02, 0.0, 0.1)),
        ], dt=5e-6, steps=800),
        "kn_x1.1",
    ),
    # the global-stiffness time stepper (dt from the contact stiffness, <= 5 % growth per step), on a
    # sphere that stays in contact: bouncing at this large step (8 steps per impact) would amplify
    # round-off ~15x per bounce and compare chaos, not formulas; it stops before the slip-to-roll
    # transition, where stick-slip chatter at this step amplifies round-off to 5e-9
    "box-sphere sliding, global-stiffness time step": (
        case("bs-gsts", {"a": SOFT}, [
            sphere((0, 0, R - 8.2e-7), R, velocity=(1.0, 0.2, 0.0), spin=(0, 0, 10)),
            box((0, 0, -0.01), (0.2, 0.2, 0.01)),
        ], dt=None, steps=400, damping=0.1, gravity=(0, 0, -9.81), overlap=True, gsts=0.3),
        "gsts_sqrt2",
    ),
}


def run_both(tmp_path, spec):
    c = Case.from_dict(copy.deepcopy(spec))
    resolved = resolve(c)
    ref = read_results(run_engine("ref", resolved, tmp_path / "ref", progress=False))
    yade = read_results(run_engine("yade", resolved, tmp_path / "yade", progress=False))
    return ref, yade


def worst_relative_difference(ref, yade) -> dict[str, float]:
    assert ref.status == "ok" and yade.status == "ok", (ref.attrs["message"], yade.attrs["message"])
    assert ref.bodies["pos"].shape == yade.bodies["pos"].shape
    out = {}
    for q in QUANTITIES:
        a, b = ref.bodies[q], yade.bodies[q]
        scale = np.max(np.abs(b))
        out[q] = float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a)))
    return out


def touched(ref) -> bool:
    return int(np.max(ref.series["n_contacts"])) > 0


@pytest.mark.parametrize("row", list(ROWS))
def test_engines_agree(tmp_path, row):
    spec, _ = ROWS[row]
    ref, yade = run_both(tmp_path, spec)
    assert touched(ref), "the row must exercise a contact"
    diff = worst_relative_difference(ref, yade)
    diff["dt"] = float(np.max(np.abs(ref.series["dt"] - yade.series["dt"]) / yade.series["dt"]))
    for name in ("kinetic_energy", "elastic_energy_normal", "friction_dissipation"):
        scale = max(float(np.max(np.abs(yade.series[name]))), 1e-300)
        diff[name] = float(np.max(np.abs(ref.series[name] - yade.series[name]))) / scale
    assert max(diff.values()) <= TOLERANCE, diff


@pytest.mark.parametrize("row", list(ROWS))
def test_planted_bug_breaks_agreement(tmp_path, monkeypatch, row):
    spec, bug = ROWS[row]
    plant(monkeypatch, bug)
    ref, yade = run_both(tmp_path, spec)
    diff = worst_relative_difference(ref, yade)
    diff["dt"] = float(np.max(np.abs(ref.series["dt"] - yade.series["dt"]) / yade.series["dt"]))
    assert max(diff.values()) > 1e3 * TOLERANCE, (bug, diff)
