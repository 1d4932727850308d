"""Real YADE: laboratory runs (TriaxialStressController, stages, stop rules, lab series).

A jittered 4x5x3 lattice of 60 spheres (R = 5 mm ± 15 %) in six fixed box walls, E = 50 MPa,
10 kPa confinement; each run takes about a second.
"""

import json
import math

import numpy as np
import pytest

from yadebridge.job import restart_job
from yadebridge.process import run_yade_job
from yb_helpers import needs_yade, run_job
from yb_lab import THICKNESS, lab_job, stage

pytestmark = needs_yade

SIGMA = 1e4                        # confining stress [Pa]
RATE = 1.0                         # axial strain rate of the loading stage [1/s]
N_LOAD = 600                       # steps of the loading stage
N_HOLD = 1500                      # steps of the hold stage
PHI_SAND, PHI_WALL = 30.0, 10.0    # friction angles after the friction change [deg]
SHAPE = (4, 5, 3)
N_REFRESH = 8                      # stress_update_every (TSC's default is 10)


def inner_size(pos):
    """(R, 3) inner box size from recorded positions (R, N, 3), walls 0..5 in TSC order."""
    return np.stack([pos[:, 1, 0] - pos[:, 0, 0], pos[:, 3, 1] - pos[:, 2, 1],
                     pos[:, 5, 2] - pos[:, 4, 2]], axis=1) - THICKNESS


def triaxial_stages():
    iso = [["stress", SIGMA]] * 3
    return [
        stage("compaction", iso, friction_deg=0.0, record_every=500, unbalanced=0.01,
              stress_tolerance=0.01, max_steps=30000, stress_damping=0.3),
        stage("hold", iso, friction_deg=PHI_SAND, record_every=100, steps=N_HOLD),
        stage("loading", [["stress", SIGMA], ["strain_rate", RATE], ["stress", SIGMA]],
              record_every=1, steps=N_LOAD, strain_damping=0.98),
    ]


@pytest.fixture(scope="module")
def triax(tmp_path_factory):
    job = lab_job(n=SHAPE, stages=triaxial_stages(), friction_deg=20.0,
                  wall_friction_deg=PHI_WALL, record_bodies=True, stress_update_every=N_REFRESH)
    run = run_job(job, tmp_path_factory.mktemp("lab"), "triax")
    assert run.status == "ok", run.message
    return job, run


def stage_rows(run, index):
    return np.flatnonzero(run.records["stage"] == index)


def test_stages_end_by_their_rules(triax):
    job, run = triax
    log = run.summary["lab"]["stages"]
    assert [e["name"] for e in log] == ["compaction", "hold", "loading"]
    assert [e["reason"] for e in log] == ["unbalanced", "steps", "steps"]
    # the balance rule is only checked on TSC refresh steps: O.iter % N == 0 during the step
    assert (log[0]["end_step"] - 1) % N_REFRESH == 0
    assert log[1]["start_step"] == log[0]["end_step"]
    assert log[1]["end_step"] - log[1]["start_step"] == N_HOLD
    assert log[2]["end_step"] - log[2]["start_step"] == N_LOAD
    assert run.summary["steps"] == log[2]["end_step"] and run.message == ""
    # records: step 0, first step of each stage, every record_every from the stage start, last
    r = run.records
    s0, s1 = log[0]["end_step"], log[1]["end_step"]
    expected0 = sorted({0, 1, s0} | set(range(500, s0, 500)))
    expected1 = sorted({s0 + 1, s1} | set(range(s0 + 100, s1, 100)))
    np.testing.assert_array_equal(r["step"][stage_rows(run, 0)], expected0)
    np.testing.assert_array_equal(r["step"][stage_rows(run, 1)], expected1)
    np.testing.assert_array_equal(r["step"][stage_rows(run, 2)], np.arange(s1 + 1, s1 + N_LOAD + 1))


def test_tsc_attributes_read_back_from_yade(triax):
    """What each stage ran with, read from the TSC object: tension-positive goals, masks."""
    job, run = triax
    t0, t1, t2 = (e["tsc"] for e in run.summary["lab"]["stages"])
    fixed = {"wall_left_id": 0, "wall_right_id": 1, "wall_bottom_id": 2, "wall_top_id": 3,
             "wall_back_id": 4, "wall_front_id": 5, "thickness": THICKNESS,
             "computeStressStrainInterval": N_REFRESH, "stiffnessUpdateInterval": N_REFRESH,
             "radiusControlInterval": N_REFRESH}
    for t in (t0, t1, t2):
        assert {k: t[k] for k in fixed} == fixed
        assert all(t["wall_%s_activated" % w] for w in ("left", "right", "bottom", "top",
                                                        "back", "front"))
        assert t["internalCompaction"] is False and t["max_vel"] == 0.1
    assert (t0["goal1"], t0["goal2"], t0["goal3"], t0["stressMask"]) == (-SIGMA,) * 3 + (7,)
    assert t0["stressDamping"] == 0.3 and t1["stressDamping"] == 0.25
    assert (t2["goal1"], t2["goal2"], t2["goal3"], t2["stressMask"]) == (-SIGMA, -RATE, -SIGMA, 5)
    assert t2["strainDamping"] == 0.98 and t1["strainDamping"] == 0.99


def test_isotropic_compaction_reaches_and_holds_the_goal(triax):
    job, run = triax
    r = run.records
    end0 = stage_rows(run, 0)[-1]
    for key in ("stress_xx", "stress_yy", "stress_zz"):
        assert abs(r[key][end0] - SIGMA) <= 0.01 * SIGMA, key
        hold = r[key][stage_rows(run, 1)]
        assert np.all(np.abs(hold - SIGMA) <= 0.03 * SIGMA), (key, hold)
    assert r["unbalanced"][end0] <= 0.01
    assert r["p"][end0] == pytest.approx(SIGMA, rel=0.01)
    # the walls really moved: the sample is compacted
    assert r["strain_vol"][end0] > 0.3 and 0.3 < r["porosity"][end0] < 0.6


def test_servo_wall_velocity_follows_tsc_law(tmp_path):
    """Far from the goal (no wall contact yet): P = 0.75 max_vel_i dt n + 0.8 P, vel = P/dt with
    max_vel_i = 3 L_i/(w+h+d) max_vel (L of the previous record = TSC's sizes during the step):
    the wall speed tends to 3.75 max_vel_i."""
    max_vel, n, damping = 0.1, 40, 0.3
    job = lab_job(n=SHAPE, stages=[stage(max_vel=max_vel, record_every=1, steps=n,
                                         stress_damping=damping)], record_bodies=True)
    run = run_job(job, tmp_path)
    assert run.status == "ok", run.message
    r = run.records
    assert np.all(r["n_contacts"] == 0)                  # free flight of the walls
    size = inner_size(r["pos"])
    inward = np.array([1, -1, 1, -1, 1, -1], float)
    axis = [0, 0, 1, 1, 2, 2]
    p = np.zeros(6)
    for k in range(1, n + 1):
        vmax = 3 * size[k - 1] / size[k - 1].sum() * max_vel
        p = (1 - damping) * vmax[axis] * inward * job["numerics"]["dt"] + 0.8 * p
        vel = r["vel"][k, np.arange(6), axis]
        np.testing.assert_allclose(vel, p / job["numerics"]["dt"], rtol=1e-12, atol=0)
    # (1 - stressDamping) / (1 - 0.8) times max_vel_i after many steps (3.75 by default)
    steady = r["vel"][n, np.arange(6), axis] / (3 * size[n - 1] / size[n - 1].sum() * max_vel)[axis]
    np.testing.assert_allclose(steady * inward, (1 - damping) / 0.2 * (1 - 0.8 ** n), rtol=1e-9)


def test_strain_rate_stage_moves_the_top_and_bottom_walls(triax):
    """vel += (-n 0.5 goal h - vel)(1 - strainDamping), goal = -rate (TSC tension +)."""
    job, run = triax
    r = run.records
    rows = stage_rows(run, 2)
    h = inner_size(r["pos"])[:, 1]
    d = job["lab"]["stages"][2]["strain_damping"]
    for wall, normal in ((2, 1.0), (3, -1.0)):
        prev = rows - 1
        expected = r["vel"][prev, wall, 1] + (-normal * 0.5 * (-RATE) * h[prev]
                                              - r["vel"][prev, wall, 1]) * (1 - d)
        np.testing.assert_allclose(r["vel"][rows, wall, 1], expected, rtol=1e-12, atol=1e-15)
    # after the 0.99^n ramp the sample shortens at the rate (within the ramp's lag)
    tail = rows[-100:]
    rate = np.diff(r["strain_y"][tail]) / r["dt"][tail[1:]]
    assert rate.mean() == pytest.approx(RATE * (1 - d ** N_LOAD), rel=0.02)
    # lateral walls keep their stress goal while the sample is loaded
    for key in ("stress_xx", "stress_zz"):
        assert np.all(np.abs(r[key][rows] - SIGMA) <= 0.1 * SIGMA), key
    assert r["q"][rows[-1]] > 0.1 * SIGMA


def test_lab_series_are_recomputable_from_the_records(triax):
    job, run = triax
    r = run.records
    size = inner_size(r["pos"])
    w, h, d = size.T
    f = r["force"]
    np.testing.assert_allclose(r["stress_xx"], (f[:, 1, 0] - f[:, 0, 0]) / (2 * h * d), rtol=1e-12)
    np.testing.assert_allclose(r["stress_yy"], (f[:, 3, 1] - f[:, 2, 1]) / (2 * w * d), rtol=1e-12)
    np.testing.assert_allclose(r["stress_zz"], (f[:, 5, 2] - f[:, 4, 2]) / (2 * w * h), rtol=1e-12)
    e = -np.log(size / size[0])
    np.testing.assert_allclose(np.stack([r["strain_x"], r["strain_y"], r["strain_z"]], 1), e,
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(r["strain_axial"], r["strain_y"])
    np.testing.assert_allclose(r["strain_lateral"], 0.5 * (r["strain_x"] + r["strain_z"]), rtol=1e-14)
    np.testing.assert_allclose(r["strain_vol"], e.sum(1), rtol=1e-12, atol=1e-15)
    sxx, syy, szz = r["stress_xx"], r["stress_yy"], r["stress_zz"]
    np.testing.assert_allclose(r["q"], syy - 0.5 * (sxx + szz), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(r["p"], (sxx + syy + szz) / 3, rtol=1e-12, atol=1e-9)
    radii = np.array([b["radius"] for b in job["bodies"][6:]])
    np.testing.assert_allclose(r["porosity"], 1 - (4 / 3 * np.pi * radii ** 3).sum() / (w * h * d),
                               rtol=1e-12)
    # YADE's own unbalancedForce() at the same records: the same formula
    live = r["n_contacts"] > 0
    np.testing.assert_allclose(r["unbalanced"][live], r["yade_unbalanced_force"][live], rtol=1e-10)
    assert np.isnan(r["unbalanced"][0])


def test_love_weber_equals_the_wall_stresses_when_quasi_static(triax):
    """Diagonal terms only: rigid walls also take couples (their contact forces act at
    different heights), which give the sample stress real off-diagonal terms (here ~7 % of p)
    that the wall normal stresses do not see."""
    job, run = triax
    r = run.records
    k = stage_rows(run, 1)[-1]                          # end of the hold stage
    assert r["unbalanced"][k] < 0.01
    for a in ("xx", "yy", "zz"):
        assert r["lw_" + a][k] == pytest.approx(r["stress_" + a][k], rel=5e-3), a
    # and at the end of the final state: the same formula from the final contacts
    fs = run.final_state
    pos = r["pos"][-1]
    lw = np.zeros((3, 3))
    for c in fs["contacts"]:
        f2 = np.add(c["normal_force"], c["shear_force"])
        if c["id1"] >= 6:
            branch = pos[c["id2"]] - pos[c["id1"]]
        else:
            branch = pos[c["id2"]] - np.array(c["contact_point"])
        lw += np.outer(f2, branch)
    lw = 0.5 * (lw + lw.T) / np.prod(inner_size(r["pos"][-1:])[0])
    got = np.array([[r["lw_xx"][-1], r["lw_xy"][-1], r["lw_xz"][-1]],
                    [r["lw_xy"][-1], r["lw_yy"][-1], r["lw_yz"][-1]],
                    [r["lw_xz"][-1], r["lw_yz"][-1], r["lw_zz"][-1]]])
    np.testing.assert_allclose(got, lw, rtol=1e-10, atol=1e-10 * np.abs(lw).max())


def test_coordination_from_the_final_contacts(triax):
    job, run = triax
    live = [c for c in run.final_state["contacts"]
            if c["id1"] >= 6 and c["id2"] >= 6 and np.any(np.array(c["normal_force"]) != 0)]
    n_spheres = len(job["bodies"]) - 6
    assert run.records["coordination"][-1] == pytest.approx(2 * len(live) / n_spheres, rel=1e-15)
    assert 3.0 < run.records["coordination"][-1] < 8.0


def test_friction_change_at_stage_start(triax):
    """setContactFriction: materials of dynamic bodies only, tan(min φ) on live contacts."""
    job, run = triax
    r = run.records
    rows0 = stage_rows(run, 0)
    assert np.all(r["elastic_energy_shear"][rows0] == 0.0)        # friction 0 in compaction
    assert np.all(r["elastic_energy_shear"][stage_rows(run, 1)[1:]] > 0.0)
    tans = {}
    for c in run.final_state["contacts"]:
        kind = "sphere" if min(c["id1"], c["id2"]) >= 6 else "wall"
        tans.setdefault(kind, set()).add(c["tan_phi"])
    assert tans["sphere"] == {math.tan(math.radians(PHI_SAND))}
    assert tans["wall"] == {math.tan(math.radians(min(PHI_SAND, PHI_WALL)))}
    mats = {m["name"]: m["friction_rad"] for m in run.final_state["materials"]}
    assert mats == {"sand": math.radians(PHI_SAND), "wall": math.radians(PHI_WALL)}


def test_axial_strain_stop_after_a_restart(triax, tmp_path):
    """Continue from the final state with one loading stage that stops at 1 % axial strain
    (strains count from the start of the continuation)."""
    job, run = triax
    new = restart_job(job, run.final_state, steps=None)
    new["lab"]["stages"] = [stage("loading", [["stress", SIGMA], ["strain_rate", RATE],
                                              ["stress", SIGMA]], record_every=1,
                                  axial_strain=0.01, max_steps=5000)]
    new["run"]["record_bodies"] = False
    cont = run_job(new, tmp_path)
    assert cont.status == "ok", cont.message
    e = cont.records["strain_axial"]
    assert cont.summary["lab"]["stages"][0]["reason"] == "axial_strain"
    assert e[-2] < 0.01 <= e[-1] and e[0] == 0.0
    assert [b["radius"] for b in new["bodies"][6:]] == [b["radius"] for b in job["bodies"][6:]]


def test_max_steps_note_and_run_steps_cap(tmp_path):
    unreachable = dict(unbalanced=1e-12, stress_tolerance=1e-12)
    job = lab_job(n=SHAPE, stages=[stage("a", max_steps=50, record_every=1000, **unreachable),
                                   stage("b", steps=1000, record_every=7)])
    job["run"]["steps"] = 80
    run = run_job(job, tmp_path)
    assert run.status == "ok", run.message
    log = run.summary["lab"]["stages"]
    assert [(e["reason"], e["start_step"], e["end_step"]) for e in log] == [
        ("max_steps", 0, 50), ("run.steps", 50, 80)]
    assert "max_steps = 50" in run.message and "'a'" in run.message
    np.testing.assert_array_equal(run.records["step"], [0, 1, 50, 51, 57, 64, 71, 78, 80])
    np.testing.assert_array_equal(run.records["stage"], [0, 0, 0, 1, 1, 1, 1, 1, 1])


def test_growth_compaction(tmp_path):
    """internalCompaction: the walls stay put, every radius grows by the same factor and the
    mean stress reaches the goal."""
    job = lab_job(n=SHAPE, stages=[stage(method="growth", max_multiplier=1.001,
                                         final_max_multiplier=1.0001, record_every=500,
                                         unbalanced=0.01, stress_tolerance=0.2)],
                  record_bodies=True)
    run = run_job(job, tmp_path)
    assert run.status == "ok", run.message
    entry = run.summary["lab"]["stages"][0]
    assert entry["reason"] == "unbalanced"
    assert entry["tsc"]["internalCompaction"] is True
    # TSC switched to finalMaxMultiplier for good once the mean stress reached the goal
    assert entry["tsc"]["maxMultiplier"] == entry["tsc"]["finalMaxMultiplier"] == 1.0001
    r = run.records
    np.testing.assert_array_equal(r["pos"][:, :6], np.broadcast_to(r["pos"][0, :6], r["pos"][:, :6].shape))
    assert np.all(r["vel"][:, :6] == 0.0)
    ratio = np.array([b["radius"] for b in run.final_state["bodies"][6:]]) / \
        np.array([b["radius"] for b in job["bodies"][6:]])
    assert ratio.min() > 1.05
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-13)
    assert r["p"][-1] == pytest.approx(SIGMA, rel=0.01)
    assert r["porosity"][-1] < r["porosity"][0] - 0.1
    # masses and inertias grew with the radii (m r^3, I r^5): kinetic energy of the last record
    radius = np.array([b["radius"] for b in run.final_state["bodies"][6:]])
    m = 2600.0 * 4 / 3 * np.pi * radius ** 3
    v, w = r["vel"][-1, 6:], r["angvel"][-1, 6:]
    e_kin = 0.5 * (m * (v ** 2).sum(1)).sum() + 0.5 * (0.4 * m * radius ** 2 * (w ** 2).sum(1)).sum()
    assert r["kinetic_energy"][-1] == pytest.approx(e_kin, rel=1e-10)
    np.testing.assert_array_equal(r["strain_vol"], 0.0)


def test_biaxial_with_idle_z_walls(tmp_path):
    sigma = 100.0                                         # [N/m]
    job = lab_job("biaxial", n=(6, 6, 1), disc_mass=True, record_bodies=True, stages=[
        stage("compaction", [["stress", sigma]] * 3, record_every=500, unbalanced=0.02,
              stress_tolerance=0.01),
        stage("loading", [["stress", sigma], ["strain_rate", RATE], ["stress", sigma]],
              record_every=50, steps=500, friction_deg=30.0)])
    run = run_job(job, tmp_path)
    assert run.status == "ok", run.message
    for entry in run.summary["lab"]["stages"]:
        t = entry["tsc"]
        assert t["wall_back_activated"] is False and t["wall_front_activated"] is False
        assert t["wall_left_activated"] and t["wall_top_activated"] and t["goal3"] == 0.0
    assert run.summary["lab"]["stages"][0]["tsc"]["stressMask"] == 3
    assert run.summary["lab"]["stages"][1]["tsc"]["stressMask"] == 1
    r = run.records
    # nothing moves along z: spheres (blocked z) and the idle z walls
    np.testing.assert_array_equal(r["pos"][:, :, 2], np.broadcast_to(r["pos"][0, :, 2], r["pos"][:, :, 2].shape))
    assert np.all(r["vel"][:, 4:6] == 0.0)
    np.testing.assert_array_equal(r["strain_z"], 0.0)
    np.testing.assert_array_equal(r["stress_zz"], 0.0)
    np.testing.assert_array_equal(r["lw_zz"], 0.0)
    end0 = stage_rows(run, 0)[-1]
    assert abs(r["stress_xx"][end0] - sigma) <= 0.01 * sigma
    assert abs(r["stress_yy"][end0] - sigma) <= 0.01 * sigma
    np.testing.assert_allclose(r["q"], r["stress_yy"] - r["stress_xx"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r["p"], 0.5 * (r["stress_yy"] + r["stress_xx"]), rtol=1e-12)
    np.testing.assert_allclose(r["strain_vol"], r["strain_x"] + r["strain_y"], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(r["strain_lateral"], r["strain_x"])
    size = inner_size(r["pos"])
    assert np.all(size[:, 2] == 1.0)                       # depth 1 m: stresses per unit length
    radii = np.array([b["radius"] for b in job["bodies"][6:]])
    np.testing.assert_allclose(r["porosity"], 1 - (np.pi * radii ** 2).sum() / (size[:, 0] * size[:, 1]),
                               rtol=1e-12)
    assert 0.1 < r["porosity"][end0] < 0.3
    # disc masses: m = rho pi r^2 (1 m), I = m r^2 / 2; translation in x, y and spin about z
    m = 2600.0 * np.pi * radii ** 2
    v, w = r["vel"][:, 6:], r["angvel"][:, 6:]
    e_kin = 0.5 * (m * (v[..., 0] ** 2 + v[..., 1] ** 2)).sum(1) + \
        0.5 * (0.5 * m * radii ** 2 * w[..., 2] ** 2).sum(1)
    np.testing.assert_allclose(r["kinetic_energy"], e_kin, rtol=1e-12, atol=1e-300)
    assert r["kinetic_energy"][end0] > 0


def test_bad_lab_dict_exits_2_naming_the_field(tmp_path):
    job = lab_job(n=SHAPE)
    job["lab"]["stages"][0]["control"][1] = ["stress", -5.0]
    job["output_dir"] = str(tmp_path)
    path = tmp_path / "job.json"
    path.write_text(json.dumps(job))                      # bypass write_job's validation
    run = run_yade_job(path, tmp_path, timeout_s=60, progress=False)
    assert run.status == "failed" and run.returncode == 2
    assert "lab.stages[0].control[1][1]" in run.message and str(path) in run.message
