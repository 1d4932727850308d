"""Laboratory runs on a small sample: compaction by walls, holding, strain-rate loading, stop rules,
friction changes, growth, a biaxial test and the results file of ``run_resolved``.

The sample: 60 spheres (R = 5 mm +-10 %) on a jittered 4 x 5 x 3 lattice in six frictionless
walls (a non-cubic box, so that a wrong face area shows), E = 5e7 Pa, dt = 2e-5 s, damping 0.2.
One isotropic compaction to 10 kPa is shared by the module; the other runs continue from copies of
its final state. Every check has a planted bug that the same check rejects.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

import refdem.lab.measures as measures
import refdem.lab.protocol as protocol
import refdem.lab.triaxial as tsc_mod
from demval.resolve import ResolvedRun
from demval.results import read_results
from refdem.lab import LAB_SERIES, LabRun, LabSpecError, parse_lab
from refdem.lab.sample import lab_simulation, lattice_sample, run_in_memory
from refdem.lab.triaxial import box_size
from refdem.recorders import SERIES
from refdem.run import run_resolved
from refdem.scene import MaterialTable

MATS = MaterialTable(names=("sand", "wall"), young=np.array([5e7, 5e7]), stiffness_ratio=np.array([0.5, 0.5]),
                     friction_angle=np.radians([30.0, 0.0]), density=np.array([2600.0, 2600.0]))
WALLS = {"left": 0, "right": 1, "bottom": 2, "top": 3, "back": 4, "front": 5}
GOAL = 1e4
ISO = [["stress", GOAL]] * 3
DT = 2e-5


def lab(stages, kind="triaxial"):
    return {"kind": kind, "walls": WALLS, "thickness": 0.01, "stress_update_every": 10, "stages": stages}


COMPACTION = {"name": "compaction", "control": ISO, "max_vel": 0.3, "friction_deg": 0.0, "record_every": 100,
              "stop": {"max_steps": 5000, "unbalanced": 0.01, "stress_tolerance": 0.01}}
HOLD = {"name": "hold", "control": ISO, "max_vel": 0.3, "record_every": 100, "stop": {"steps": 2000}}


def compact(stages=(COMPACTION, HOLD)):
    state, _ = lattice_sample((4, 5, 3), spacing=2.2, wall_material=1)
    run = lab_simulation(state, MATS, lab(list(stages)), dt=DT, damping=0.2)
    outcome, series = run_in_memory(run)
    return run, outcome, series


@pytest.fixture(scope="module")
def compacted():
    return compact()


def continue_run(compacted, stages) -> LabRun:
    """A new lab run (new stages, strains from now) on a copy of the compacted scene."""
    run = compacted[0]
    return LabRun(copy.deepcopy(run.sim), parse_lab(lab(stages)))


def wall_stress_by_hand(scene):
    """Compression-positive wall stresses from the wall forces and positions (this test's own formula)."""
    b = scene.bodies
    w, h, d = box_size(b.pos[:6], 0.01)
    f = b.force[:6]
    return np.array([(f[1, 0] - f[0, 0]) / (2 * h * d), (f[3, 1] - f[2, 1]) / (2 * w * d), (f[5, 2] - f[4, 2]) / (2 * w * h)])


# -- isotropic compaction by walls ---------------------------------------------------------------------

TARGET_TOL = 0.01  # the stop rule's own tolerance
HOLD_TOL = 0.005  # measured 0.19 % worst over the 2000 hold steps


def compaction_errors(run, outcome, series):
    """Worst relative stress errors at the end of compaction and during the hold; how it ended."""
    stage = series["stage"]
    end = np.flatnonzero(stage == 0)[-1]
    at_end = max(abs(series[f"stress_{a}"][end] / GOAL - 1) for a in ("xx", "yy", "zz"))
    hold = stage == 1
    holding = max(np.abs(series[f"stress_{a}"][hold] / GOAL - 1).max() for a in ("xx", "yy", "zz"))
    by_hand = np.abs(wall_stress_by_hand(run.sim.scene) / GOAL - 1).max()
    return dict(at_end=at_end, holding=holding, by_hand=by_hand, reason=outcome.stages[0].reason,
                unbalanced=series["unbalanced"][end])


def test_isotropic_compaction_reaches_the_goal_and_the_walls_hold_it(compacted):
    run, outcome, series = compacted
    err = compaction_errors(*compacted)
    assert outcome.status == "ok" and err["reason"] == "unbalanced", outcome.message
    assert err["at_end"] <= TARGET_TOL and err["unbalanced"] <= 0.01
    assert err["holding"] <= HOLD_TOL and err["by_hand"] <= HOLD_TOL
    assert series["porosity"][-1] < series["porosity"][0]  # compacted
    assert (series["strain_vol"][-1] > 0.1) and series["coordination"][-1] > 3.0


def test_compaction_catches_wrong_face_area_of_the_x_walls(monkeypatch):
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")  # the bug is planted in the reference servo (refdem.compiled.servo has its own test)
    original = tsc_mod.TriaxialStressController.target_forces

    def wrong(self, size):  # the x walls aim at goal x (w d) instead of goal x (h d)
        out = original(self, size)
        out[:2] *= size[0] / size[1]
        return out

    monkeypatch.setattr(tsc_mod.TriaxialStressController, "target_forces", wrong)
    err = compaction_errors(*compact())
    assert err["reason"] == "max_steps" or err["holding"] > 5 * HOLD_TOL


# -- Love–Weber stress against the wall stresses ------------------------------------------------------

LW_TOL = 2e-3  # measured 3e-4..5e-4 (unbalanced 1e-3, overlaps un/R ~ 5e-3: the wall branch is R - un/2)


def love_weber_errors(run):
    m = run.record_values(run.sim.scene)
    return np.array([abs(m[f"lw_{a}"] / m[f"stress_{a}"] - 1) for a in ("xx", "yy", "zz")])


def test_love_weber_stress_equals_the_wall_stresses_when_quasi_static(compacted):
    run, _, series = compacted
    assert series["unbalanced"][-1] < 5e-3
    assert love_weber_errors(run).max() <= LW_TOL


def test_love_weber_check_catches_missing_wall_contacts(compacted, monkeypatch):
    original = measures.love_weber_stress

    def without_walls(scene, volume):
        saved = scene.contacts.pop("box_sphere")
        try:
            return original(scene, volume)
        finally:
            scene.contacts["box_sphere"] = saved

    monkeypatch.setattr(measures, "love_weber_stress", without_walls)
    assert love_weber_errors(compacted[0]).max() > 10 * LW_TOL


# -- strain-rate loading -------------------------------------------------------------------------------

RATE = 0.2
RATE_TOL = 1e-3  # the wall lags the shrinking target by ~ rate dt / 0.01 = 4e-4


def strain_rate_errors(compacted, reference_servo: bool = False):
    """``reference_servo``: the servo's NumPy functions (where a bug is planted), not refdem.compiled.servo."""
    run = continue_run(compacted, [{"name": "loading", "control": [["stress", GOAL], ["strain_rate", RATE], ["stress", GOAL]],
                                    "max_vel": 0.3, "friction_deg": 30.0, "record_every": 10, "stop": {"steps": 1500}}])
    if reference_servo:
        run.tsc.compiled = False
    outcome, s = run_in_memory(run)
    after_ramp = s["step"] >= run.log[0].start_step + 1000  # 0.99^1000 = 4e-5
    rate = np.diff(s["strain_y"]) / np.diff(s["time"])
    lateral = max(np.abs(s[f"stress_{a}"][after_ramp] / GOAL - 1).max() for a in ("xx", "zz"))
    return np.abs(rate[after_ramp[1:]] / RATE - 1).max(), lateral, s


def test_strain_rate_stage_moves_the_walls_at_the_rate(compacted):
    rate_err, lateral, s = strain_rate_errors(compacted)
    assert rate_err <= RATE_TOL
    assert lateral <= 0.03  # lateral walls keep their stress while the sample is sheared
    assert s["q"][-1] > 0.05 * GOAL and s["strain_axial"][-1] > 0


def test_strain_rate_check_catches_a_missing_half(compacted, monkeypatch):
    monkeypatch.setattr(tsc_mod, "strain_rate_velocity", lambda v, s, g, L, d: v + (-s * g * L - v) * (1 - d))
    rate_err, _, _ = strain_rate_errors(compacted, reference_servo=True)  # (refdem.compiled.servo has its own test)
    assert rate_err > 100 * RATE_TOL


# -- stop rules --------------------------------------------------------------------------------------------


def test_stop_rule_steps_and_records_of_each_stage(compacted):
    run = continue_run(compacted, [dict(HOLD, name="a", record_every=10, stop={"steps": 37}),
                                   dict(HOLD, name="b", record_every=10, stop={"steps": 3})])
    outcome, s = run_in_memory(run)
    start = run.log[0].start_step
    assert [(log.end_step - log.start_step, log.reason) for log in outcome.stages] == [(37, "steps"), (3, "steps")]
    # the initial state; per stage its first and last step and every record_every steps from its start
    expected = {start: 0}
    for i, log in enumerate(outcome.stages):
        for k in range(log.start_step + 1, log.end_step + 1):
            if k in (log.start_step + 1, log.end_step) or (k - log.start_step) % 10 == 0:
                expected[k] = i
    assert s["step"].tolist() == sorted(expected)
    assert s["stage"].tolist() == [expected[k] for k in sorted(expected)]
    assert start % 10 != 0  # so that counting from the run start would give other steps


def test_stop_rule_axial_strain_ends_at_the_first_step_beyond(compacted):
    run = continue_run(compacted, [{"name": "loading", "control": [["stress", GOAL], ["strain_rate", 2.0], ["stress", GOAL]],
                                    "max_vel": 0.3, "record_every": 1, "stop": {"axial_strain": 0.002, "max_steps": 5000}}])
    outcome, s = run_in_memory(run)
    assert outcome.stages[0].reason == "axial_strain"
    assert s["strain_y"][-1] >= 0.002 > s["strain_y"][-2]


def equilibrium_end(compacted):
    run = continue_run(compacted, [dict(COMPACTION, name="again", record_every=1,
                                        stop={"unbalanced": 0.05, "stress_tolerance": 0.01, "max_steps": 100})])
    outcome, s = run_in_memory(run)
    return run.log[0].start_step, outcome.stages[0], s


def test_stop_rule_equilibrium_is_checked_only_after_refresh_steps(compacted):
    start, stage, s = equilibrium_end(compacted)
    # it holds from the start (the sample is in equilibrium), but only the first step that ran with
    # iter = step - 1 a multiple of 10 (a servo refresh) may end the stage
    first_refresh = next(k for k in range(start + 1, start + 11) if (k - 1) % 10 == 0)
    assert stage.reason == "unbalanced" and stage.end_step == first_refresh
    assert s["unbalanced"][-1] <= 0.05


def test_stop_rule_equilibrium_catches_misaligned_refresh(compacted, monkeypatch):
    monkeypatch.setattr(protocol, "is_refresh_step", lambda step, every: step % every == 0)
    _, stage, _ = equilibrium_end(compacted)
    assert (stage.end_step - 1) % 10 != 0


def test_stop_rule_max_steps_ends_the_stage_ok_with_a_note(compacted):
    run = continue_run(compacted, [dict(HOLD, name="never", stop={"unbalanced": 1e-12, "stress_tolerance": 1e-12, "max_steps": 5}),
                                   dict(HOLD, name="after", stop={"steps": 2})])
    outcome, _ = run_in_memory(run)
    assert outcome.status == "ok"
    assert [(log.name, log.reason, log.end_step - log.start_step) for log in outcome.stages] == [
        ("never", "max_steps", 5), ("after", "steps", 2)]
    assert "stage 'never' ended at max_steps = 5 before its stop rule held" in outcome.message


# -- friction change at a stage start ----------------------------------------------------------------


def friction_errors(compacted):
    """Contact friction right after a stage start that sets 30 degrees on the sample material."""
    run = continue_run(compacted, [dict(HOLD, name="sheared", friction_deg=30.0, stop={"steps": 200})])
    scene = run.sim.scene
    ss, bs = scene.contacts["sphere_sphere"], scene.contacts["box_sphere"]
    before = ss.history["tan_phi"][ss.real_ids()].copy()
    run.start_stage(0)
    live = ss.real_ids()
    errors = dict(
        before=float(np.abs(before).max()),  # frictionless compaction
        spheres=float(np.abs(ss.history["tan_phi"][live] - math.tan(math.radians(30))).max()),
        walls=float(np.abs(bs.history["tan_phi"][bs.real_ids()]).max()),  # min(30, 0 of the walls)
        materials=float(np.abs(scene.materials.friction_angle - np.radians([30.0, 0.0])).max()),
    )
    run.sim.run(200)  # sliding now resisted: the sphere contacts carry shear forces, the walls none
    fs = ss.history["shear_force"][ss.real_ids()]
    errors["shear"] = float(np.linalg.norm(fs, axis=1).max())
    errors["wall_shear"] = float(np.abs(bs.history["shear_force"][bs.real_ids()]).max())
    return errors


def test_friction_change_at_stage_start_sets_materials_and_live_contacts(compacted):
    e = friction_errors(compacted)
    assert e["before"] == 0.0 and e["spheres"] < 1e-15 and e["walls"] == 0.0 and e["materials"] == 0.0
    assert e["shear"] > 1e-6 and e["wall_shear"] == 0.0  # frictionless contacts carry exactly 0


SET_CONTACT_FRICTION = protocol.set_contact_friction


def friction_on_materials_only(scene, angle):
    """Planted: the materials change, the live contacts keep their old friction."""
    angles = scene.materials.friction_angle.copy()
    angles[np.unique(scene.bodies.material[scene.bodies.dynamic])] = angle
    scene.materials = dataclasses.replace(scene.materials, friction_angle=angles)


def friction_on_walls_too(scene, angle):
    """Planted: every material (the walls' too) and every contact get the angle."""
    SET_CONTACT_FRICTION(scene, angle)
    scene.materials.friction_angle[:] = angle
    for table in scene.contacts.values():
        table.history["tan_phi"][table.real_ids()] = math.tan(angle)


@pytest.mark.parametrize("wrong", [friction_on_materials_only, friction_on_walls_too])
def test_friction_change_check_catches_planted_bugs(compacted, monkeypatch, wrong):
    monkeypatch.setattr(protocol, "set_contact_friction", wrong)
    e = friction_errors(compacted)
    assert e["spheres"] > 0.1 or e["walls"] > 0.1 or e["materials"] > 0.1


def test_set_contact_friction_reaches_walls_sharing_the_material(compacted):
    run = continue_run(compacted, [HOLD])
    scene = run.sim.scene
    scene.bodies.material[:6] = 0  # walls now share the sample's material object
    protocol.set_contact_friction(scene, math.radians(20.0))
    bs = scene.contacts["box_sphere"]
    assert np.allclose(bs.history["tan_phi"][bs.real_ids()], math.tan(math.radians(20.0)), rtol=1e-15)


# -- growth (internal compaction) ---------------------------------------------------------------------


def growth_result(compacted, goal=2e4):
    run = continue_run(compacted, [{"name": "grow", "control": [["stress", goal]] * 3, "method": "growth",
                                    "max_multiplier": 1.0002, "record_every": 100, "stop": {"steps": 2000}}])
    b = run.sim.scene.bodies
    walls0, radius0 = b.pos[:6].copy(), b.radius.copy()
    outcome, s = run_in_memory(run)
    growth = b.radius[6:] / radius0[6:]
    return dict(p=abs(s["p"][-1] / goal - 1), mean=abs(-run.tsc.mean_stress / goal - 1),
                walls_moved=float(np.abs(b.pos[:6] - walls0).max()), growth=growth,
                final_cap=run.tsc.max_multiplier == 1.00001, status=outcome.status)


GROWTH_TOL = 5e-3  # measured 2e-4 after 2000 steps


def test_growth_compaction_raises_the_mean_stress_to_the_goal(compacted):
    g = growth_result(compacted)
    assert g["status"] == "ok" and g["walls_moved"] == 0.0 and g["final_cap"]
    assert g["p"] <= GROWTH_TOL and g["mean"] <= GROWTH_TOL
    assert np.ptp(g["growth"]) < 1e-12 * g["growth"][0] and g["growth"][0] > 1.0  # one multiplier for all


def test_growth_check_catches_a_flipped_multiplier(compacted, monkeypatch):
    monkeypatch.setattr(tsc_mod, "growth_multiplier", lambda s, m, cap: 1.0 - (s - m) / s * (cap - 1.0) if m else 2.0 - cap)
    g = growth_result(compacted)
    assert g["p"] > 10 * GROWTH_TOL


# -- biaxial ------------------------------------------------------------------------------------------------

GOAL_2D = 100.0  # N/m on a 1 m deep single layer: ~1e4 Pa on the spheres' own depth 2R


def biaxial_run():
    state, _ = lattice_sample((7, 6, 1), spacing=2.2, spread=0.2, jitter=0.2, wall_material=1, kind="biaxial")
    iso2 = [["stress", GOAL_2D], ["stress", GOAL_2D], ["idle", 0]]
    run = lab_simulation(state, MATS, lab([
        dict(COMPACTION, control=iso2),
        {"name": "loading", "control": [["stress", GOAL_2D], ["strain_rate", 0.2], ["idle", 0]], "max_vel": 0.3,
         "friction_deg": 30.0, "record_every": 100, "stop": {"steps": 1000}}], kind="biaxial"), dt=DT, damping=0.2)
    z_walls = run.sim.scene.bodies.pos[4:6].copy()
    outcome, s = run_in_memory(run)
    return run, outcome, s, z_walls


def test_biaxial_compaction_with_idle_z_walls():
    run, outcome, s, z_walls = biaxial_run()
    b = run.sim.scene.bodies
    assert outcome.stages[0].reason == "unbalanced", outcome.message
    assert np.array_equal(b.pos[4:6], z_walls) and not b.vel[4:6].any()
    assert not b.pos[6:, 2].any() and not b.vel[6:, 2].any()
    end = np.flatnonzero(s["stage"] == 0)[-1]
    assert abs(s["stress_xx"][end] / GOAL_2D - 1) <= 0.01 and abs(s["stress_yy"][end] / GOAL_2D - 1) <= 0.01
    # per unit length: the inner depth is 1 m, sigma_xx = (F_right - F_left) / (2 h)
    w, h, d = box_size(b.pos[:6], 0.01)
    assert d == pytest.approx(1.0, rel=1e-12)
    assert s["stress_xx"][-1] == pytest.approx((b.force[1, 0] - b.force[0, 0]) / (2 * h), rel=1e-12)
    assert s["stress_zz"][-1] == pytest.approx((b.force[5, 2] - b.force[4, 2]) / (2 * w), abs=1e-12)
    assert s["p"][-1] == pytest.approx((s["stress_xx"][-1] + s["stress_yy"][-1]) / 2, rel=1e-15)
    assert s["strain_vol"][-1] == pytest.approx(s["strain_x"][-1] + s["strain_y"][-1], rel=1e-15)
    assert s["q"][-1] > 0 and 0 < s["porosity"][-1] < s["porosity"][0]


def test_biaxial_check_catches_active_z_walls(monkeypatch):
    original = tsc_mod.TriaxialStressController.configure

    def z_active(self, control, **kw):
        original(self, [c if c[0] != "idle" else ("stress", GOAL_2D) for c in control], **kw)

    monkeypatch.setattr(tsc_mod.TriaxialStressController, "configure", z_active)
    with pytest.raises(AssertionError):
        test_biaxial_compaction_with_idle_z_walls()


# -- through run_resolved: the results file -------------------------------------------------------------


def fake_case(timeout_s=600.0):
    return SimpleNamespace(
        name="lab-small", seed=0, source=None, sha256=lambda: "0" * 64,
        numerics=SimpleNamespace(gravity=(0.0, 0.0, 0.0), damping=0.2, damp_gravity=True),
        run=SimpleNamespace(record_bodies=False, timeout_s=timeout_s, record_every=1),
        monitors=SimpleNamespace(check_every=100, max_overlap_fraction=0.5, energy_growth_factor=1000.0),
    )


def resolved_lab(stages, timeout_s=600.0, dt=DT, steps=None):
    state, _ = lattice_sample((3, 3, 3), spacing=2.2, wall_material=1)
    return ResolvedRun(case=fake_case(timeout_s), materials=MATS, state=state, dt=dt, steps=steps, duration=None,
                       timestepper="fixed", safety=0.8, skin=0.0025, extra={"lab": lab(stages)})


def test_run_resolved_writes_the_lab_series_and_stage_log(tmp_path):
    stages = [dict(COMPACTION, record_every=50, stop={"steps": 120}), dict(HOLD, name="hold", record_every=20, stop={"steps": 30})]
    path = run_resolved(resolved_lab(stages), tmp_path / "lab.h5", progress=False)
    res = read_results(path)
    assert res.status == "ok" and res.attrs["steps"] == 150
    assert set(LAB_SERIES) <= set(res.series.columns) and set(SERIES) <= set(res.series.columns)
    # per stage: first step, every record_every steps from the stage start, last step
    assert res.series["step"].tolist() == [0, 1, 50, 100, 120, 121, 140, 150]
    assert res.series["stage"].tolist() == [0, 0, 0, 0, 0, 1, 1, 1]
    log = json.loads(res.attrs["lab_stages"])
    assert [(x["name"], x["start_step"], x["end_step"], x["steps"], x["reason"]) for x in log] == [
        ("compaction", 0, 120, 120, "steps"), ("hold", 120, 150, 30, "steps")]
    assert res.attrs["message"] == "compaction: steps at step 120 (120 steps); hold: steps at step 150 (30 steps)"
    assert res.series["stress_xx"].iloc[-1] > 0 and res.final["bodies"]["pos"].shape == (33, 3)


def test_run_resolved_lab_timeout_and_bad_lab(tmp_path):
    stages = [dict(COMPACTION, stop={"steps": 10_000})]
    res = read_results(run_resolved(resolved_lab(stages, timeout_s=1e-9), tmp_path / "t.h5", progress=False))
    assert res.status == "timeout" and res.attrs["steps"] == 1 and "wall-clock limit" in res.attrs["message"]
    bad = resolved_lab(stages)
    bad.extra["lab"]["stages"][0]["method"] = "vibration"
    with pytest.raises(LabSpecError, match=r"case lab-small: lab.stages\[0\].method: must be one of walls, growth"):
        run_resolved(bad, tmp_path / "bad.h5", progress=False)


def test_run_resolved_lab_run_cap_and_instability(tmp_path):
    stages = [dict(COMPACTION, stop={"steps": 120}), dict(HOLD, stop={"steps": 100})]
    res = read_results(run_resolved(resolved_lab(stages, steps=50), tmp_path / "cap.h5", progress=False))
    assert res.status == "ok" and res.attrs["steps"] == 50
    assert res.attrs["message"].endswith("the run.steps cap ended the run in stage 'compaction'")
    assert json.loads(res.attrs["lab_stages"])[0]["reason"] == "run.steps"
    # 25x the stable step: the monitors end the run with a diagnostic, the records so far are kept
    res = read_results(run_resolved(resolved_lab(stages, dt=25 * DT), tmp_path / "boom.h5", progress=False))
    assert res.status == "unstable" and len(res.series) >= 2
    # the per-step check usually sees the overlap first, the wall check otherwise
    msg = res.attrs["message"]
    assert "the walls crossed: inner box size (w, h, d)" in msg or "overlaps by" in msg, msg
