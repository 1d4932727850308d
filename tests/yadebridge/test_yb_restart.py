"""Real YADE: N steps in one run == N/2 steps, dump, restart from final_state.json, N/2 steps."""

import numpy as np
import pytest

from yadebridge.job import restart_job
from yb_helpers import box, make_job, material, needs_yade, run_job, sphere

pytestmark = needs_yade

N, R = 1000, 0.01


def restart_case():
    """A spinning sphere sliding on a box + an oblique frictional sphere-sphere impact, both in
    contact (rotating normal, slipping at times) across the cut at N/2, and a free tumbling box."""
    bodies = [box((0, 0, -0.01), (1.0, 1.0, 0.01)),
              sphere((0, 0, R - 1e-6), R, velocity=(0.5, 0.1, -0.01), angular_velocity=(3, -5, 7)),
              sphere((0.3, 0, 0.3), R, velocity=(0.2, 0, 0), angular_velocity=(0, 0, 40)),
              sphere((0.3 + np.sqrt((2 * R - 2e-6) ** 2 - (0.5 * R) ** 2), 0.5 * R, 0.3), R,
                     velocity=(-0.2, 0.05, 0)),
              box((-0.5, -0.5, 0.5), (0.01, 0.02, 0.03), blocked_dofs="",
                  orientation=(np.cos(0.4), 0.6 * np.sin(0.4), 0, 0.8 * np.sin(0.4)))]
    bodies[-1]["angular_velocity"] = [10.0, -20.0, 30.0]   # free spinning box: aspherical rule
    mats = [material("m", young=1e8, stiffness_ratio=0.3, friction_deg=20.0)]
    return make_job(None, mats, bodies, dt=1e-7, steps=N, damping=0.1, gravity=(0, 0, -9.81))


def rel_err(a, b):
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("restart")
    job = restart_case()
    full = run_job(job, tmp, "full")
    half = run_job(dict(job, run=dict(job["run"], steps=N // 2)), tmp, "half")
    assert full.status == "ok" and half.status == "ok", (full.message, half.message)
    second = run_job(restart_job(job, half.final_state, steps=N // 2), tmp, "second")
    no_contacts = restart_job(job, half.final_state, steps=N // 2)
    no_contacts["contacts"] = []
    control = run_job(no_contacts, tmp, "control")
    assert second.status == "ok" and control.status == "ok"
    return full, half, second, control


def test_cut_has_live_contacts(runs):
    full, half, second, control = runs
    contacts = half.final_state["contacts"]
    assert len(contacts) == 2
    assert all(np.linalg.norm(c["shear_force"]) > 0 for c in contacts)
    box_contact = [c for c in contacts if 0 in (c["id1"], c["id2"])][0]
    assert box_contact["id1"] == 0                      # the box is always id1 (facts §1.3)


@pytest.mark.parametrize("key", ["pos", "vel", "angvel", "orientation", "force", "torque"])
def test_restart_matches_uninterrupted(runs, key):
    full, half, second, control = runs
    a = full.records[key][N // 2 + 1:]
    b = second.records[key][1:]                         # restart step 0 has no forces yet
    assert a.shape == b.shape == (N // 2, 5, 4 if key == "orientation" else 3)
    assert rel_err(b, a) <= 1e-12
    np.testing.assert_array_equal(half.records[key][:N // 2 + 1], full.records[key][:N // 2 + 1])


def test_restart_series(runs):
    full, half, second, control = runs
    np.testing.assert_array_equal(second.records["step"] + N // 2, full.records["step"][N // 2:])
    t_cut = half.final_state["time"]
    np.testing.assert_allclose(second.records["time"] + t_cut, full.records["time"][N // 2:],
                               rtol=1e-12)
    for key in ("kinetic_energy", "elastic_energy_normal", "elastic_energy_shear", "n_contacts"):
        assert rel_err(second.records[key][1:], full.records[key][N // 2 + 1:]) <= 1e-12, key


def test_control_without_contacts_differs(runs):
    """Dropping the stored contacts (shear force, old normal) is visible: the test discriminates."""
    full, half, second, control = runs
    assert rel_err(control.records["force"][1:], full.records["force"][N // 2 + 1:]) > 1e-3


def test_restart_needs_the_angular_momentum_of_free_boxes(runs, tmp_path):
    """Rebuilding L from ω alone is off by O(ω dt) for a tumbling box: the test discriminates."""
    full, half, second, control = runs
    job = restart_job(restart_case(), half.final_state, steps=N // 2)
    del job["bodies"][4]["angular_momentum"]
    approx = run_job(job, tmp_path, "no_angmom")
    err = rel_err(approx.records["angvel"][1:, 4], full.records["angvel"][N // 2 + 1:, 4])
    assert 1e-9 < err < 1e-2
