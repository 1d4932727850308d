"""The compiled passes (refdem.compiled) give the same bits as the NumPy reference functors.

Whole runs with both kernel choices on scenes that exercise every branch of the compiled loop:
sphere–sphere and box–sphere contacts that start, slide and end, spinning bodies, damping,
gravity, the global-stiffness time step (whose stiffness sums the loop computes), and rotated
boxes, the steps the box pass must leave to the reference (a sphere centre inside a box); and
Newton's compiled update (velocities, positions, orientations) with and without damping, gravity
damped or not, blocked DOFs.
"""
from __future__ import annotations

import numpy as np
import pytest

from refdem import compiled
from refdem.engines import InteractionLoop, Simulation, build_pipeline
from refdem.integrator import NewtonIntegrator
from refdem.scene import MaterialTable, Scene

pytest.importorskip("numba")
from refdem.compiled import sphere_contacts  # noqa: E402


def scene_of(seed: int, *, tilted: bool, centre_inside: bool, materials: int = 1, damping: float = 0.2,
             damp_gravity: bool = True, blocked_spheres: bool = False) -> Scene:
    """125 jittered, overlapping, spinning spheres above a floor box and beside a wall box."""
    from refdem import quaternion

    r = np.random.default_rng(seed)
    grid = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    n = len(grid)
    radius = 1e-3 * r.uniform(0.99, 1.03, n)
    pos = 2e-3 * grid + r.uniform(-2e-5, 2e-5, (n, 3)) + [0.0, 0.0, 1.4e-3]
    if centre_inside:
        pos[0] = [2.2e-2, 2.2e-2, 0.3e-3]  # centre inside the floor, away from the heap
    floor_q = quaternion.from_rotation_vector(np.array([0.02, 0.01, 0.0])) if tilted else np.array([1.0, 0, 0, 0])
    mats = MaterialTable(tuple("ab"[:materials]), np.array([5e7, 2e7][:materials]), np.array([0.4, 0.25][:materials]),
                         np.radians([25.0, 35.0][:materials]), np.array([2600.0, 2000.0][:materials]))
    material = np.zeros(n + 2, int)
    if materials > 1:
        material[: n : 2] = 1
        material[-1] = 1
    blocked = np.vstack((np.zeros((n, 6), bool), np.ones((2, 6), bool)))
    if blocked_spheres:  # a few spheres held in z and about x, y (as in the 2D biaxial test)
        blocked[: n : 7, 2:5] = True
    return Scene.from_arrays(
        pos=np.vstack((pos, [[6e-3, 6e-3, -2.05e-3], [-1.97e-3, 6e-3, 6e-3]])),
        radius=np.concatenate((radius, [0.0, 0.0])), material=material, materials=mats,
        dt=2e-7, half_size=np.vstack((np.zeros((n, 3)), [[2e-2, 2e-2, 2.5e-3], [1e-3, 2e-2, 2e-2]])),
        vel=np.vstack((r.standard_normal((n, 3)) * 0.05, np.zeros((2, 3)))),
        angvel=np.vstack((r.standard_normal((n, 3)) * 20.0, np.zeros((2, 3)))),
        ori=np.vstack((np.tile([1.0, 0, 0, 0], (n, 1)), floor_q, [1.0, 0, 0, 0])),
        blocked=blocked, gravity=(0.0, 0.0, -9.81), damping=damping, damp_gravity=damp_gravity,
    )


class CountingPass:
    """A compiled pass that counts the steps it did (it may decline one, returning False)."""

    def __init__(self, fused):
        self.fused, self.table, self.done, self.declined = fused, fused.table, 0, 0

    def __call__(self, scene, table) -> bool:
        done = self.fused(scene, table)
        self.done += bool(done) and len(table) > 0
        self.declined += not done
        return done


def run(kernels: str, steps: int = 120, make_scene=None, observe=None, **scene_kw):
    """State after ``steps`` steps, the steps each compiled pass did, the contacts that ended
    (on ``make_scene(**scene_kw)``, :func:`scene_of` by default; ``observe(scene)`` after each step)."""
    scene = (make_scene or scene_of)(**scene_kw)
    sim = Simulation(scene, build_pipeline(scene, skin=2e-4, timestepper="global_stiffness", safety=0.5,
                                           kernels=kernels))
    loop = sim.engine(InteractionLoop)
    loop.passes = {name: CountingPass(fused) for name, fused in loop.passes.items()}
    seen = dict(ended=0, sphere_contacts=0, box_contacts=0)
    for _ in range(steps):
        table = scene.contacts["sphere_sphere"]
        before = table.real.copy()
        sim.step()
        if observe is not None:
            observe(scene)
        if len(before) == len(table.real):
            seen["ended"] += int((before & ~table.real).sum())
        seen["sphere_contacts"] = max(seen["sphere_contacts"], int(table.real.sum()))
        seen["box_contacts"] = max(seen["box_contacts"], int(scene.contacts["box_sphere"].real.sum()))
    b = scene.bodies
    state = dict(pos=b.pos, vel=b.vel, angvel=b.angvel, ori=b.ori, force=b.force, torque=b.torque,
                 dt=np.array(scene.dt), energy=np.array(sorted(scene.energy.items()), dtype=object))
    for name, table in scene.contacts.items():
        state[name + ".real"] = table.real
        state[name + ".id1"] = table.id1
        state.update({f"{name}.{k}": v for k, v in table.history.items()})
    seen["newton_compiled"] = sim.engine(NewtonIntegrator).compiled
    return state, {name: (p.done, p.declined) for name, p in loop.passes.items()}, seen


@pytest.mark.parametrize("seed, tilted, inside, materials, newton", [
    (1, False, False, 1, {}),  # both passes every step
    (2, False, False, 2, {}),  # two materials: the harmonic means and tan(min(phi1, phi2)) per pair
    (3, True, False, 1, {}),   # rotated floor: closest points from the reference's rotations, the rest compiled
    (4, False, True, 1, {}),   # a centre inside the floor: the box pass declines, the reference does those steps
    (7, True, True, 1, {}),    # both: declined while the centre is inside the rotated floor
    (5, False, False, 1, dict(damping=0.0, blocked_spheres=True)),  # Newton: no damping, blocked DOFs
    (6, False, False, 1, dict(damp_gravity=False)),                # Newton: gravity added after damping
])
def test_compiled_runs_are_bit_identical_to_the_numpy_path(seed, tilted, inside, materials, newton):
    kw = dict(seed=seed, tilted=tilted, centre_inside=inside, materials=materials, **newton)
    fast, used, seen = run("compiled", **kw)
    plain, used_plain, seen_plain = run("numpy", **kw)
    assert not used_plain and not seen_plain["newton_compiled"]  # the reference run compiles nothing
    assert seen["newton_compiled"]
    assert fast.keys() == plain.keys()
    for key in fast:
        assert np.array_equal(fast[key], plain[key]), key
    # the run exercised what it claims
    assert used["sphere_sphere"] == (120, 0)
    done, declined = used["box_sphere"]
    if inside:
        assert 0 < declined < 120 and done == 120 - declined  # until the sphere is pushed out
    else:
        assert (done, declined) == (120, 0)
    assert seen["sphere_contacts"] > 50 and seen["box_contacts"] > 5
    assert seen["ended"] > 0  # contacts ended (the erase branch)
    energy = dict(fast["energy"].tolist())
    assert energy["friction_dissipation"] > 0.0  # sliding (the radial return)
    assert energy["gravity_work"] != 0.0 and (energy["damping_dissipation"] > 0.0) == (kw.get("damping", 0.2) > 0)


def test_kernel_choice():
    assert compiled.use_compiled("numpy") is False
    assert compiled.use_compiled("compiled") is True
    with pytest.raises(ValueError, match="kernels='fast'"):
        compiled.use_compiled("fast")


def test_environment_forces_the_reference_path(monkeypatch):
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")
    assert compiled.use_compiled("auto") is False
    scene = scene_of(1, tilted=False, centre_inside=False)
    assert not build_pipeline(scene, skin=2e-4, kernels="auto")[2].passes
    monkeypatch.setenv("REFDEM_KERNELS", "quick")
    with pytest.raises(ValueError, match="REFDEM_KERNELS='quick'"):
        compiled.use_compiled("auto")


def test_plain_frictional_scenes_get_the_linear_passes():
    """A scene without rolling or cohesion blocks gets the Cundall–Strack passes (the moment-law
    scenes get theirs: tests/refdem/test_compiled_moment.py)."""
    scene = scene_of(1, tilted=False, centre_inside=False)
    assert {type(p) for p in build_pipeline(scene, skin=2e-4, kernels="compiled")[2].passes.values()} == {
        sphere_contacts.SphereContactPass, sphere_contacts.BoxContactPass}


_COMPARE = """
import sys
sys.path.append({tests!r})
import numpy as np
import test_compiled as t
kw = dict(seed={seed}, tilted={tilted}, centre_inside=False)
fast, used, _ = t.run("compiled", **kw)
plain, _, _ = t.run("numpy", **kw)
print(used["box_sphere"], sorted(k for k in fast if not np.array_equal(fast[k], plain[k])))
"""


@pytest.mark.parametrize("bug, tilted, differing", [
    ("compiled_rotated_box_as_wall", True, ("'pos'", "'box_sphere.normal'")),  # rotated box seen as a wall
    ("compiled_orientation_sign", False, ("'ori'",)),                          # compiled orientation update
    ("compiled_one_thread_sums_dropped", False, ("'pos'",)),                  # the one-call one-thread pass
])
def test_a_bug_planted_in_a_compiled_path_only_breaks_the_bits(tmp_path, bug, tilted, differing):
    """The bit-identity test above catches a bug planted in the compiled copy only."""
    from pathlib import Path

    from planted_source import planted_copy, run_python

    copy = planted_copy(bug, tmp_path / "copy")
    out = run_python(copy, _COMPARE.format(tests=str(Path(__file__).resolve().parent), seed=3, tilted=tilted))
    assert out.returncode == 0, out.stderr[-3000:]
    last = out.stdout.strip().splitlines()[-1]
    assert last.startswith("(120, 0) ["), last  # the compiled box pass ran every step ...
    assert all(key in last for key in differing), last  # ... and the results differ where the bug is
