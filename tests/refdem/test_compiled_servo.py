"""The compiled servo walls (refdem.compiled.servo) give the bits of the NumPy servo (refdem.lab.triaxial),
and a whole laboratory run on the compiled kernels those of the NumPy path.

A small lattice sample in its six walls (a biaxial test: the z walls idle) runs a stress stage and
then a stage with a strain-rate axis, once with ``compiled=False`` (the reference ``control_walls`` and
``box_size``) and once with the compiled call, on the same kernels otherwise; every state array and
the servo's memory must be equal. A bug planted in the compiled copy only (tests/planted_source.py)
breaks that equality. One-step checks on random inputs cover a wall without stiffness and the cap.

The whole-run comparison (:func:`pipeline_run`, ``REFDEM_KERNELS`` compiled against numpy, the
global-stiffness step) covers what moving walls exercise: Newton's boundary work (the compiled
products of :func:`refdem.compiled.newton.boundary_products`), the Verlet check of
:mod:`refdem.compiled.checks` (the walls' translations make the collider search again) and the
compiled global-stiffness reductions; a bug planted in each compiled copy breaks it.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("numba")

from refdem.lab.sample import lab_simulation, lattice_sample  # noqa: E402
from refdem.scene import MaterialTable  # noqa: E402

MATS = MaterialTable(names=("sand", "wall"), young=np.array([5e7, 5e7]), stiffness_ratio=np.array([0.5, 0.5]),
                     friction_angle=np.radians([30.0, 0.0]), density=np.array([2600.0, 2600.0]))
WALLS = {"left": 0, "right": 1, "bottom": 2, "top": 3, "back": 4, "front": 5}
STAGES = [
    dict(name="press", control=[["stress", 2e4], ["stress", 2e4], ["idle", 0.0]], method="walls", max_vel=2.0, record_every=10, stop={"steps": 150}),
    dict(name="shear", control=[["stress", 2e4], ["strain_rate", 2.0], ["idle", 0.0]], method="walls", max_vel=2.0,
         record_every=10, stop={"steps": 150}),
]


def servo_run(compiled: bool) -> dict:
    """State after both stages of a 3 x 4 lattice sample of discs (blocked DOFs zXY)."""
    state, _ = lattice_sample((3, 4, 1), kind="biaxial", wall_material=1, spacing=2.05, gap=0.05)
    lab = {"kind": "biaxial", "walls": WALLS, "thickness": 0.01, "stress_update_every": 10, "stages": STAGES}
    run = lab_simulation(state, MATS, lab, dt=2e-6)
    run.tsc.compiled = compiled
    for index in range(len(STAGES)):
        run.start_stage(index)
        run.sim.run(150)
    b, tsc = run.sim.scene.bodies, run.tsc
    out = dict(pos=b.pos, vel=b.vel, angvel=b.angvel, force=b.force, previous=tsc.previous_translation,
               stiffness=tsc.stiffness, stress=tsc.stress)
    out["sphere_contacts"] = np.array(run.sim.scene.contacts["sphere_sphere"].real.sum())
    out["wall_contacts"] = np.array(run.sim.scene.contacts["box_sphere"].real.sum())
    return out


def pipeline_run(kernels: str) -> dict:
    """The two stages of :func:`servo_run` with ``REFDEM_KERNELS=kernels`` and the global-stiffness step:
    the state, the energies and the number of collider searches."""
    from refdem.engines import Collider

    old = os.environ.get("REFDEM_KERNELS")
    os.environ["REFDEM_KERNELS"] = kernels
    try:
        state, _ = lattice_sample((3, 4, 1), kind="biaxial", wall_material=1, spacing=2.05, gap=0.05)
        lab = {"kind": "biaxial", "walls": WALLS, "thickness": 0.01, "stress_update_every": 10, "stages": STAGES}
        run = lab_simulation(state, MATS, lab, dt=2e-6, timestepper="global_stiffness")
        for index in range(len(STAGES)):
            run.start_stage(index)
            run.sim.run(150)
    finally:
        if old is None:
            del os.environ["REFDEM_KERNELS"]
        else:
            os.environ["REFDEM_KERNELS"] = old
    scene = run.sim.scene
    b = scene.bodies
    out = dict(pos=b.pos, vel=b.vel, angvel=b.angvel, force=b.force, dt=np.array(scene.dt),
               energy=np.array(sorted(scene.energy.items()), dtype=object),
               searches=np.array(run.sim.engine(Collider).verlet.n_searches))
    for name, table in scene.contacts.items():
        out[name + ".id1"] = table.id1
        out.update({f"{name}.{k}": v for k, v in table.history.items()})
    return out


def test_a_laboratory_run_on_the_compiled_kernels_gives_the_bits_of_the_numpy_path():
    fast, plain = pipeline_run("compiled"), pipeline_run("numpy")
    differing = [k for k in fast if not np.array_equal(fast[k], plain[k])]
    assert not differing, differing
    energy = dict(fast["energy"].tolist())
    assert energy["boundary_work"] != 0.0 and fast["searches"] > 3  # moving walls did work and were searched again


def test_the_compiled_servo_gives_the_bits_of_the_reference():
    fast, plain = servo_run(True), servo_run(False)
    assert fast["wall_contacts"] > 0 and fast["sphere_contacts"] > 0  # the walls reached the sample
    differing = [k for k in fast if not np.array_equal(fast[k], plain[k])]
    assert not differing, differing
    v = fast["vel"][:6]
    assert np.all(v[4:] == 0.0) and v[2, 1] > 0.0 > v[3, 1]  # idle z walls still, y walls closing at the rate


@pytest.mark.parametrize("seed", range(3))
def test_one_compiled_servo_step_matches_the_reference(seed):
    """Random forces, stiffness (one wall without: it moves at its cap), memories and velocities; a
    stress axis, a strain-rate axis and an idle one (stage "shear")."""
    state, _ = lattice_sample((1, 1, 1), kind="biaxial", wall_material=1)
    lab = {"kind": "biaxial", "walls": WALLS, "thickness": 0.01, "stress_update_every": 10, "stages": STAGES}
    after = []
    for compiled in (False, True):
        run = lab_simulation(state, MATS, lab, dt=1e-6)
        run.start_stage(1)
        tsc, scene, r = run.tsc, run.sim.scene, np.random.default_rng(seed)
        tsc.compiled = compiled
        scene.bodies.force[:] = r.normal(0.0, 5.0, scene.bodies.force.shape)
        tsc.stiffness = r.uniform(1e3, 1e5, 6)
        tsc.stiffness[1] = 0.0
        tsc.previous_translation = r.normal(0.0, 1e-7, (6, 3))
        scene.bodies.vel[:6] = r.normal(0.0, 1e-3, (6, 3))
        scene.step = 107  # neither a refresh step nor one of the first 100
        tsc(scene)
        after.append((scene.bodies.vel.copy(), tsc.previous_translation.copy()))
    (v_ref, p_ref), (v_fast, p_fast) = after
    assert np.array_equal(v_ref, v_fast) and np.array_equal(p_ref, p_fast)
    assert np.all(v_fast[4:6] == 0.0) and np.all(v_fast[1] != 0.0)  # idle walls still; the wall without stiffness moves


#: runs both servo paths on the NumPy kernels (what else runs is the same for both: the servo alone differs)
_COMPARE = ("import sys, numpy as np; sys.path.insert(0, {tests!r}); import test_compiled_servo as t;"
            "fast, plain = t.servo_run(True), t.servo_run(False);"
            "print(sorted(k for k in fast if not np.array_equal(fast[k], plain[k])))")


def test_a_bug_planted_in_the_compiled_servo_only_breaks_the_bits(tmp_path):
    from pathlib import Path

    from planted_source import planted_copy, run_python

    copy = planted_copy("compiled_servo_cap_unscaled", tmp_path / "copy")
    done = run_python(copy, _COMPARE.format(tests=str(Path(__file__).resolve().parent)), env={"REFDEM_KERNELS": "numpy"})
    assert done.returncode == 0, done.stderr[-3000:]
    last = done.stdout.strip().splitlines()[-1]
    assert "'vel'" in last and "'pos'" in last and "'previous'" in last, last


_COMPARE_PIPELINE = ("import sys, numpy as np; sys.path.insert(0, {tests!r}); import test_compiled_servo as t;"
                     "fast, plain = t.pipeline_run('compiled'), t.pipeline_run('numpy');"
                     "print(sorted(k for k in fast if not np.array_equal(fast[k], plain[k])))")


@pytest.mark.parametrize("bug, differing", [
    ("compiled_boundary_work_of_angular_velocity", ("'energy'",)),  # Newton's boundary products
    ("compiled_boundary_work_always_zero", ("'energy'",)),  # ... and the walls-at-rest skip
    ("compiled_verlet_check_twice_the_threshold", ("'searches'",)),  # the collider searches at other steps
    ("compiled_stiffness_step_without_z_rotation", ("'dt'", "'pos'")),       # the global-stiffness reduction
])
def test_a_bug_planted_in_a_compiled_step_engine_only_breaks_the_bits(tmp_path, bug, differing):
    from pathlib import Path

    from planted_source import planted_copy, run_python

    copy = planted_copy(bug, tmp_path / "copy")
    done = run_python(copy, _COMPARE_PIPELINE.format(tests=str(Path(__file__).resolve().parent)))
    assert done.returncode == 0, done.stderr[-3000:]
    last = done.stdout.strip().splitlines()[-1]
    assert all(key in last for key in differing), last
