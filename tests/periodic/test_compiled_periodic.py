"""The compiled periodic contact pass (refdem.compiled.periodic_contacts) gives the bits of the NumPy path.

Whole runs of the shipped 64-sphere periodic packing (tests/data/periodic_packing_64.json) with
both kernel choices, every state array compared with ``np.array_equal``: bodies, the cell, every
history field of the contact table (the cell distances included), the energy. The scenes hit what
the periodic pass adds to the walled one: contacts across the boundary (non-zero cell distances, so
the shift H c and the shift velocity L H_prev c enter), a diagonal then an off-diagonal velocity
gradient (simple shear: H gets off-diagonal terms, the nearest image searches its 27 neighbours),
the three homoDeform modes of Newton, PeriTriaxController's in-place rates, contacts that start,
slide and end (the ended ones lose their cell distance), with and without damping, and two threads.
Newton's compiled periodic loop (refdem.compiled.newton.advance_in_cell) runs in the same runs.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

from refdem.periodic import PeriodicCell, PeriodicRun, PeriTriaxController, periodic_scene  # noqa: E402
from refdem.periodic.geometry import CELL_DIST  # noqa: E402
from refdem.scene import MaterialTable  # noqa: E402

PACKING = Path(__file__).resolve().parent.parent / "data" / "periodic_packing_64.json"
TWO = __import__("numba").config.NUMBA_NUM_THREADS >= 2
#: steps of the diagonal and of the off-diagonal velocity gradient
DIAGONAL_STEPS, SHEAR_STEPS = 30, 30
#: the strain of each phase: enough to end contacts (the packing is at 50 kPa, overlaps ~1e-4 R)
STRAIN = 3e-4


def packing_run(kernels: str, homo_deform: int = 2, controller: bool = False, damping: float = 0.2) -> PeriodicRun:
    """The 64-sphere packing with random velocities and spins added (contacts slide), on ``kernels``."""
    state = json.loads(PACKING.read_text())
    m, spheres = state["material"], state["spheres"]
    materials = MaterialTable(names=("m",), young=np.array([m["young"]]), stiffness_ratio=np.array([m["ks_ratio"]]),
                              friction_angle=np.array([m["friction_rad"]]), density=np.array([m["density"]]))
    rng = np.random.default_rng(7)
    n = len(spheres["radius"])
    cell = PeriodicCell(np.array(state["cell"]["hsize"]), homo_deform=homo_deform)
    scene = periodic_scene(spheres["pos"], spheres["radius"], materials, cell, state["dt"], damping=damping,
                           vel=np.asarray(spheres["vel"]) + 0.05 * rng.standard_normal((n, 3)),
                           angvel=np.asarray(spheres["angvel"]) + 20.0 * rng.standard_normal((n, 3)))
    ctrl = None
    if controller:  # x stress-controlled towards a larger pressure, y and z strain-controlled
        ctrl = PeriTriaxController(goal=[-8e4, -2e-3, 1e-3], stress_mask=1, max_strain_rate=[0.5, 0.5, 0.5],
                                   glob_update=3)
    return PeriodicRun(scene, skin=0.1 * min(spheres["radius"]), controller=ctrl, kernels=kernels)


def state_of(run: PeriodicRun) -> dict:
    b, cell = run.scene.bodies, run.scene.cell
    table = run.scene.contacts["sphere_sphere"]
    arrays = dict(pos=b.pos, vel=b.vel, angvel=b.angvel, ori=b.ori, force=b.force, torque=b.torque,
                  hsize=cell.hsize, trsf=cell.trsf, vel_grad=cell.vel_grad, prev_vel_grad=cell.prev_vel_grad,
                  id1=table.id1, id2=table.id2, real=table.real,
                  energy=np.array(sorted(run.scene.energy.items()), dtype=object),
                  **{f"history.{k}": v for k, v in table.history.items()})
    return {k: np.array(v, copy=True) for k, v in arrays.items()}


def run_scene(kernels: str, homo_deform: int = 2, controller: bool = False, damping: float = 0.2) -> tuple[dict, dict]:
    """-> (state after the run, what the run saw: contacts across the boundary, ended, started)."""
    run = packing_run(kernels, homo_deform, controller, damping)
    scene, cell = run.scene, run.scene.cell
    table = scene.contacts["sphere_sphere"]
    rate = STRAIN / (DIAGONAL_STEPS * scene.dt)
    shear = np.zeros((3, 3))
    shear[0, 1], shear[2, 0] = 2.0 * rate, -rate  # simple shear in x-y, and z-x
    seen = dict(across=0, ended=0, started=0, sheared_cell=False)
    for gradient, steps in ((np.diag([rate, -0.5 * rate, 0.2 * rate]), DIAGONAL_STEPS), (shear, SHEAR_STEPS)):
        if not controller:
            cell.set_vel_grad(gradient)
        for _ in range(steps):
            before = dict(zip(zip(table.id1.tolist(), table.id2.tolist()), table.real.tolist()))
            run.run(1)
            after = dict(zip(zip(table.id1.tolist(), table.id2.tolist()), table.real.tolist()))
            seen["ended"] += sum(1 for k, v in before.items() if v and not after.get(k, False))
            seen["started"] += sum(1 for k, v in after.items() if v and not before.get(k, False))
            seen["across"] = max(seen["across"], int(np.count_nonzero(np.abs(table[CELL_DIST][table.real]).sum(axis=1))))
        seen["sheared_cell"] = seen["sheared_cell"] or cell.sheared
    seen["passes"] = [type(p).__name__ for loop in run.simulation.engines for p in getattr(loop, "passes", {}).values()]
    return state_of(run), seen


def differing(a: dict, b: dict) -> list[str]:
    assert a.keys() == b.keys()
    return [k for k in a if not np.array_equal(a[k], b[k])]


@pytest.mark.parametrize("homo_deform, controller, damping", [
    (2, False, 0.2), (1, False, 0.2), (0, False, 0.2), (2, True, 0.2), (2, False, 0.0)])
def test_the_compiled_periodic_pass_gives_the_bits_of_numpy(homo_deform, controller, damping):
    reference, seen_ref = run_scene("numpy", homo_deform, controller, damping)
    fast, seen = run_scene("compiled", homo_deform, controller, damping)
    assert seen_ref["passes"] == [] and seen["passes"] == ["PeriodicContactPass"]
    assert not differing(reference, fast), differing(reference, fast)
    # the run went through the shift terms, the sheared cell, contacts that start, slide and end
    assert seen["across"] > 10 and seen["ended"] > 5 and seen["started"] > 5, seen
    assert controller or seen["sheared_cell"]
    assert dict(fast["energy"].tolist())["friction_dissipation"] > 0.0


@pytest.mark.skipif(not TWO, reason="Numba sees one core (NUMBA_NUM_THREADS = 1): no second thread")
def test_two_threads_give_the_bits_of_one(monkeypatch):
    monkeypatch.setenv("REFDEM_THREADS", "1")
    one, _ = run_scene("compiled")
    monkeypatch.setenv("REFDEM_THREADS", "2")
    two, _ = run_scene("compiled")
    assert packing_run("compiled").simulation.engines[3].passes["sphere_sphere"].threads == 2
    assert not differing(one, two), differing(one, two)


def test_the_kernel_choice_follows_refdem_kernels(monkeypatch):
    def passes():
        return list(packing_run("auto").simulation.engines[3].passes)

    monkeypatch.setenv("REFDEM_KERNELS", "numpy")
    assert passes() == []
    monkeypatch.setenv("REFDEM_KERNELS", "compiled")
    assert passes() == ["sphere_sphere"]
    assert list(packing_run("numpy").simulation.engines[3].passes) == []


_COMPARE = """
import sys
sys.path.append({tests!r})
import test_compiled_periodic as t
reference, _ = t.run_scene("numpy", {homo})
fast, seen = t.run_scene("compiled", {homo})
print(seen["passes"], sorted(t.differing(reference, fast)))
"""


@pytest.mark.parametrize("bug, homo, expected", [
    ("compiled_periodic_no_shift_velocity", 2, ("'pos'", "'history.shear_force'")),
    ("compiled_periodic_shift_sign", 2, ("'pos'", "'history.normal_force'")),
    ("compiled_periodic_cell_dist_kept", 2, ("'history.cell_dist'",)),
    ("compiled_periodic_no_convective", 2, ("'pos'", "'vel'")),
    ("compiled_periodic_damping_total_velocity", 2, ("'pos'", "'vel'")),
])
def test_a_bug_planted_in_the_compiled_periodic_pass_is_caught(tmp_path, bug, homo, expected):
    """A bug planted in the compiled copy only (tests/planted_source.py) breaks the bits against NumPy."""
    from planted_source import planted_copy, run_python

    copy = planted_copy(bug, tmp_path / "copy")
    out = run_python(copy, _COMPARE.format(tests=str(Path(__file__).resolve().parent), homo=homo))
    assert out.returncode == 0, out.stderr[-3000:]
    last = out.stdout.strip().splitlines()[-1]
    assert last.startswith("['PeriodicContactPass'] ["), last
    for name in expected:
        assert name in last, last
