"""Real YADE: monitors, invalid jobs, duration mode, GlobalStiffnessTimeStepper, partial outputs."""

import json

import numpy as np
import pytest

from yadebridge.process import run_yade_job
from yb_helpers import (box, head_on_job, make_job, material, needs_yade, run_job, sliding_job,
                        sphere)

pytestmark = needs_yade

R = 0.01


def test_overlap_monitor_stops_at_the_first_offending_step(tmp_path):
    limit = 1e-4
    run = run_job(head_on_job(None, steps=2000, max_overlap_fraction=limit), tmp_path)
    assert run.status == "unstable" and run.returncode == 0
    assert "contact 0-1" in run.message and "max_overlap_fraction" in run.message
    r = run.records
    # the contact geometry of record k is evaluated at the positions of record k-1
    un_prev = 2 * R - (r["pos"][:-1, 1, 0] - r["pos"][:-1, 0, 0])
    first = int(np.argmax(un_prev / R > limit)) + 1
    assert r["step"][-1] == first == run.summary["steps"]
    assert "step %d:" % first in run.message
    assert run.final_state["step"] == first and len(run.final_state["contacts"]) == 1


def test_energy_monitor_catches_an_unstable_time_step(tmp_path):
    """A sphere squeezed between two fixed boxes (overlap 1 µm each side), dt above critical."""
    delta = 1e-6
    bodies = [box((0, 0, -0.01), (1, 1, 0.01)), box((0, 0, 2 * R - 2 * delta + 0.01), (1, 1, 0.01)),
              sphere((0, 0, R - delta), R, velocity=(0, 0, 0.01))]
    mats = [material("m", young=1e8, stiffness_ratio=0.3, friction_deg=30.0)]
    # critical dt of the two springs: 2 sqrt(m / (2 kn)) = 1.45e-4 s
    job = make_job(None, mats, bodies, dt=3e-4, steps=1000, max_overlap_fraction=1e6,
                   check_every=1)
    run = run_job(job, tmp_path)
    assert run.status == "unstable", run.message
    assert "kinetic energy" in run.message and "E_ref" in run.message
    r = run.records
    # no contact exists before the first step; the initial overlaps count from step 1 on
    assert r["n_contacts"][0] == 0 and r["n_contacts"][1] == 2
    assert r["elastic_energy_normal"][1] == pytest.approx(2 * 0.5 * 1e8 * R * delta ** 2,
                                                          rel=1e-6)
    e_ref = r["kinetic_energy"][0] + r["elastic_energy_normal"][1]
    assert r["kinetic_energy"][-1] > 1000 * e_ref
    assert (r["kinetic_energy"][:-1] <= 1000 * e_ref).all()
    assert r["step"][-1] < 20


def test_invalid_job_fails_with_the_field_named(tmp_path):
    job = head_on_job(str(tmp_path), steps=10)
    job["materials"][0]["stiffness_ratio"] = 0.0           # would give ks = NaN in YADE
    path = tmp_path / "job.json"
    path.write_text(json.dumps(job))                       # bypass write_job's validation
    run = run_yade_job(path, tmp_path, timeout_s=60, progress=False)
    assert run.status == "failed" and run.returncode == 2
    assert "materials[0].stiffness_ratio" in run.message and str(path) in run.message
    assert run.records == {} and run.summary is None


def test_duration_mode(tmp_path):
    job = head_on_job(None, steps=None, record_every=100)
    job["run"]["duration"] = 1e-5                          # 1000 steps of 1e-8 s
    run = run_job(job, tmp_path)
    assert run.status == "ok", run.message
    np.testing.assert_array_equal(run.records["step"], np.arange(0, 1001, 100))
    assert run.summary["steps"] == 1000
    assert run.records["time"][-1] == pytest.approx(1e-5, rel=1e-12)


def test_global_stiffness_timestepper(tmp_path):
    job = sliding_job(None, steps=200, damping=0.2)
    job["numerics"]["timestepper"] = "global_stiffness"
    run = run_job(job, tmp_path)
    assert run.status == "ok", run.message
    # one sphere-box contact with n = z: K_t = (ks, ks, kn), K_r = ks R^2 (1, 1, 0); the
    # translational term m/kn is the smaller one (yade-formulas §5)
    m = 2500.0 * 4.0 / 3.0 * np.pi * R ** 3
    dt_gsts = 1.41044 * 0.8 * np.sqrt(m / (1e8 * R))
    dt = run.records["dt"]
    assert dt[0] == 1e-6                                   # the job's dt before the first step
    np.testing.assert_allclose(dt[1:], dt_gsts, rtol=1e-12)


def test_periodic_flush_leaves_readable_partial_records(tmp_path):
    job = head_on_job(None, steps=20000, record_every=10, flush_every_s=0.05)
    run = run_job(job, tmp_path)
    assert run.status == "ok"
    assert not list((tmp_path / "job").glob(".*.tmp"))    # no temporary files left behind
    assert run.records["step"][-1] == 20000


def test_orientation_convention_w_x_y_z(tmp_path):
    """A sphere spinning about +z and a fixed box tilted about +x (q = w, x, y, z both ways)."""
    half = 0.3
    q_box = [np.cos(half), np.sin(half), 0.0, 0.0]
    bodies = [sphere((0, 0, 0), R, angular_velocity=(0, 0, 100.0)),
              box((1, 1, 1), (0.1, 0.2, 0.3), orientation=q_box)]
    job = make_job(None, [material()], bodies, dt=1e-4, steps=100, record_every=50)
    run = run_job(job, tmp_path)
    assert run.status == "ok", run.message
    q = run.records["orientation"]
    angle = 100.0 * 100 * 1e-4                              # 1 rad after 100 steps
    np.testing.assert_allclose(q[-1, 0], [np.cos(angle / 2), 0, 0, np.sin(angle / 2)],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(q[:, 1], [q_box] * 3, rtol=0, atol=1e-15)
    assert run.final_state["bodies"][1]["half_size"] == [0.1, 0.2, 0.3]
    i_sphere = 0.4 * 2500.0 * 4 / 3 * np.pi * R ** 5
    assert run.records["kinetic_energy"][-1] == pytest.approx(0.5 * i_sphere * 100.0 ** 2,
                                                              rel=1e-12)


def test_two_threads_run_and_are_flagged(tmp_path):
    run = run_job(head_on_job(None, steps=20), tmp_path, threads=2)
    assert run.status == "ok", run.message
    assert run.summary["threads"] == 2 and run.summary["reproducible"] is False
