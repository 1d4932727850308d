"""refdem against YADE record by record on a random periodic packing (tests/data/periodic_packing_64.json,
made by tests/data/make_periodic_packing.py): a window under a diagonal then an off-diagonal
(simple shear) velocity gradient, and a window driven by the PeriTriaxController.

Same start on both engines (positions, velocities, spins, the cell; no contact history: every
contact is new at the first step on both). Needs ``yade`` (fails, not skips, when missing).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jobs import run_refdem, run_yade

pytestmark = pytest.mark.yade

PACKING = Path(__file__).resolve().parent.parent / "data" / "periodic_packing_64.json"

#: refdem against YADE, record by record: positions over the mean radius, forces over the largest
#: contact force of the record, stress over its largest component, cell rates over the largest
#: rate, the unbalanced force over YADE's (measured: 1e-10 or better on all of them,
#: tests/periodic/measure.py)
WINDOW_TOL = 1e-6


def packing_job(phases, damping=0.2, controller=None, homo_deform=2) -> dict:
    state = json.loads(PACKING.read_text())
    job = dict(spheres=state["spheres"], material=state["material"], cell=dict(state["cell"], homo_deform=homo_deform),
               dt=state["dt"], damping=damping, phases=phases)
    if controller is not None:
        job["controller"] = controller
    return job


def record_errors(ref: dict, yad: dict, radius: float) -> dict:
    """Relative differences of one record (see WINDOW_TOL); contact sets must be identical."""
    rc, yc = ref["contacts"], yad["contacts"]
    assert ref["step"] == yad["step"]
    assert np.array_equal(rc["id1"], yc["id1"]) and np.array_equal(rc["id2"], yc["id2"]), ref["step"]
    assert np.array_equal(rc["cell_dist"], yc["cell_dist"]), ref["step"]
    force = np.abs(yc["normal_force"]).max()
    rates = max(np.abs(yad["vel_grad"]).max(), 1e-300)
    return dict(
        pos=np.abs(ref["pos"] - yad["pos"]).max() / radius,
        body_force=np.abs(ref["force"] - yad["force"]).max() / force,
        normal_force=np.abs(rc["normal_force"] - yc["normal_force"]).max() / force,
        shear_force=np.abs(rc["shear_force"] - yc["shear_force"]).max() / force,
        stress=np.abs(ref["stress"] - yad["stress"]).max() / np.abs(yad["stress"]).max(),
        hsize=np.abs(ref["hsize"] - yad["hsize"]).max() / np.abs(yad["hsize"]).max(),
        vel_grad=np.abs(ref["vel_grad"] - yad["vel_grad"]).max() / rates,
        unbalanced=abs(ref["unbalanced"] - yad["unbalanced"]) / yad["unbalanced"],
    )


def window_errors(job, tmp_path) -> dict:
    refs, yads = run_refdem(job), run_yade(job, tmp_path)
    assert len(refs) == len(yads) > 0
    radius = float(np.mean(job["spheres"]["radius"]))
    worst = {}
    for ref, yad in zip(refs, yads):
        for k, v in record_errors(ref, yad, radius).items():
            worst[k] = max(worst.get(k, 0.0), float(v))
    return worst


def test_window_diagonal_then_shear_velocity_gradient(tmp_path):
    shear = np.zeros((3, 3))
    shear[0, 1] = 0.3
    job = packing_job([dict(steps=200, vel_grad=np.diag([-0.2, 0.1, 0.1]).tolist(), record_every=20),
                       dict(steps=200, vel_grad=shear.tolist(), record_every=20)])
    errors = window_errors(job, tmp_path)
    assert max(errors.values()) <= WINDOW_TOL, errors


def test_window_peri_triax_controller(tmp_path):
    """x stress-controlled towards -80 kPa, y and z strain-controlled towards -0.2 % (log strain)."""
    controller = dict(goal=[-8e4, -2e-3, -2e-3], stress_mask=1, max_strain_rate=[0.5, 0.5, 0.5],
                      max_unbalanced=1e-2, abs_stress_tol=5e2, rel_stress_tol=1e-2, glob_update=5)
    job = packing_job([dict(steps=300, vel_grad=None, record_every=10)], controller=controller)
    errors = window_errors(job, tmp_path)
    assert max(errors.values()) <= WINDOW_TOL, errors


@pytest.mark.parametrize("homo_deform", [0, 1])
def test_window_other_homogeneous_deformation_modes(tmp_path, homo_deform):
    """YADE's Cell.homoDeform = 1 (no convective term) and 0 (bodies do not follow the cell)."""
    shear = np.zeros((3, 3))
    shear[0, 1] = 0.3
    shear[2, 2] = -0.1
    job = packing_job([dict(steps=100, vel_grad=shear.tolist(), record_every=20)], homo_deform=homo_deform)
    errors = window_errors(job, tmp_path)
    assert max(errors.values()) <= WINDOW_TOL, errors
