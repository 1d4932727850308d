"""The runner's laboratory parts without YADE: lab schema, measurements, TSC settings, stages."""

import copy
import math

import numpy as np
import pytest

from yadebridge.runner import lab_measures, lab_schema, tsc
from yadebridge.job import JobError, restart_job, validate_job
from yb_lab import lab_job, stage


def valid_lab_job(kind="triaxial"):
    stages = [stage(unbalanced=0.01, stress_tolerance=0.01),
              stage("loading", [["stress", 1e4], ["strain_rate", 0.05], ["stress", 1e4]],
                    friction_deg=30.0, axial_strain=0.15)]
    job = lab_job(kind, n=(2, 2, 2), stages=stages)
    job["output_dir"] = "/abs/out"
    return job


def edited(job, path, value):
    job = copy.deepcopy(job)
    obj = job
    for k in path[:-1]:
        obj = obj[k]
    if value is KeyError:
        del obj[path[-1]]
    else:
        obj[path[-1]] = value
    return job


def test_valid_lab_job_is_completed():
    out = validate_job(valid_lab_job())
    lab = out["lab"]
    assert lab["wall_ids"] == [0, 1, 2, 3, 4, 5] and lab["disc_mass"] is False
    st = lab["stages"][0]
    assert st["max_multiplier"] == 1.001 and st["final_max_multiplier"] == 1.00001
    assert st["friction_deg"] is None and st["stop"]["axial_strain"] is None
    assert lab["stages"][1]["friction_deg"] == 30.0
    assert out["run"]["steps"] is None and out["run"]["duration"] is None
    assert validate_job(valid_lab_job("biaxial"))["lab"]["stages"][0]["control"][2] == ["idle", 0.0]


L = ("lab",)
S0 = ("lab", "stages", 0)
BAD = [
    (L + ("kind",), "split-box", "lab.kind"),
    (L + ("colour",), 1, "lab has unknown key(s) colour"),
    (L + ("thickness",), 0.02, "lab.thickness must equal 2 x half_size of the left wall"),
    (L + ("thickness",), -0.01, "lab.thickness"),
    (L + ("stress_update_every",), 0, "lab.stress_update_every"),
    (L + ("disc_mass",), True, "lab.disc_mass is only allowed for kind 'biaxial'"),
    (L + ("walls", "top"), 2, "lab.walls must name 6 different bodies"),
    (L + ("walls", "top"), 7, "lab.walls.top must be the id of a box"),
    (L + ("walls", "top"), 99, "lab.walls.top must be a body index"),
    (L + ("walls", "front"), KeyError, "lab.walls lacks the required key(s) front"),
    (("bodies", 3, "blocked_dofs"), "xyz", "bodies[3].blocked_dofs must be 'xyzXYZ' for the top"),
    (("bodies", 1, "center"), [-0.02, 0.00625, 0.00625], "left/right: centre distance minus"),
    (("bodies", 4, "orientation"), [0.6, 0.8, 0, 0], "bodies[4].orientation must be [1, 0, 0, 0]"),
    (L + ("stages",), [], "lab.stages must be a non-empty list"),
    (S0 + ("control",), [["stress", 1e4]] * 2, "lab.stages[0].control must be a list of 3"),
    (S0 + ("control", 1), ["stress", -1.0], "lab.stages[0].control[1][1]"),
    (S0 + ("control", 1), ["stress", 0.0], "lab.stages[0].control[1][1]"),
    (S0 + ("control", 0), ["strain", 0.1], "lab.stages[0].control[0][0]"),
    (S0 + ("control", 2), ["idle", 0.0], "lab.stages[0].control[2][0] must be 'stress' or"),
    (S0 + ("control", 1), ["strain_rate", float("inf")], "lab.stages[0].control[1][1]"),
    (S0 + ("control", 1), "stress", "lab.stages[0].control[1] must be a [kind, value] pair"),
    (S0 + ("method",), "press", "lab.stages[0].method"),
    (S0 + ("max_vel",), 0.0, "lab.stages[0].max_vel"),
    (S0 + ("stress_damping",), 1.0, "lab.stages[0].stress_damping"),
    (S0 + ("strain_damping",), -0.1, "lab.stages[0].strain_damping"),
    (S0 + ("max_multiplier",), 1.0, "lab.stages[0].max_multiplier"),
    (S0 + ("max_multiplier",), 1.2, "lab.stages[0].max_multiplier"),
    (S0 + ("final_max_multiplier",), 1.01, "lab.stages[0].final_max_multiplier"),
    (S0 + ("friction_deg",), 90.0, "lab.stages[0].friction_deg"),
    (S0 + ("record_every",), 0, "lab.stages[0].record_every"),
    (S0 + ("stop", "max_steps"), KeyError, "lab.stages[0].stop lacks the required key(s) max_steps"),
    (S0 + ("stop", "max_steps"), 0, "lab.stages[0].stop.max_steps"),
    (S0 + ("stop", "steps"), 2.5, "lab.stages[0].stop.steps"),
    (S0 + ("stop", "axial_strain"), 1.0, "lab.stages[0].stop.axial_strain"),
    (S0 + ("stop", "unbalanced"), 0.0, "lab.stages[0].stop.unbalanced"),
    (S0 + ("stop", "stress_tolerance"), KeyError, "needs unbalanced and stress_tolerance together"),
    (S0 + ("stop", "until"), 3, "lab.stages[0].stop has unknown key(s) until"),
    (S0 + ("name",), 3, "lab.stages[0].name"),
    (("run", "duration"), 1.0, "run.duration must be null in a laboratory job"),
]


@pytest.mark.parametrize("path,value,message", BAD, ids=[b[2][:40] for b in BAD])
def test_bad_lab_fields_are_named(path, value, message):
    with pytest.raises(JobError) as err:
        validate_job(edited(valid_lab_job(), path, value), source="/x/job.json")
    msg = str(err.value)
    assert msg.startswith("job file /x/job.json: ") and message in msg, msg


def test_bad_growth_and_biaxial_rules():
    job = edited(valid_lab_job(), ("lab", "stages", 1, "method"), "growth")
    with pytest.raises(JobError, match=r"lab.stages\[1\].method 'growth' needs every active"):
        validate_job(job)
    biax = valid_lab_job("biaxial")
    with pytest.raises(JobError, match=r"lab.stages\[0\].control\[2\] must be \['idle', 0\]"):
        validate_job(edited(biax, ("lab", "stages", 0, "control", 2), ["stress", 1e4]))
    with pytest.raises(JobError, match=r"lab.stages\[0\].control\[2\]\[1\]"):
        validate_job(edited(biax, ("lab", "stages", 0, "control", 2), ["idle", 1.0]))
    with pytest.raises(JobError, match=r"bodies\[6\].blocked_dofs must block z, X and Y"):
        validate_job(edited(biax, ("bodies", 6, "blocked_dofs"), "z"))
    assert validate_job(edited(biax, ("lab", "disc_mass"), True))["lab"]["disc_mass"] is True
    no_spheres = valid_lab_job()
    no_spheres["bodies"] = no_spheres["bodies"][:6]
    with pytest.raises(JobError, match="at least one sphere"):
        validate_job(no_spheres)


# ---------------------------------------------------------------------------------------------
# measurements
# ---------------------------------------------------------------------------------------------
def box_positions(lo, hi, t):
    """Wall centres (6, 3) of a box with inner faces lo..hi and thickness t."""
    mid = 0.5 * (np.asarray(lo) + np.asarray(hi))
    out = np.tile(mid, (6, 1))
    for a in range(3):
        out[2 * a, a] = lo[a] - t / 2
        out[2 * a + 1, a] = hi[a] + t / 2
    return out


def test_box_size_strains_and_wall_stresses_signs():
    pos = box_positions([0, 0, 0], [2.0, 3.0, 4.0], 0.1)
    np.testing.assert_allclose(lab_measures.lab_box_size(pos, range(6), 0.1), [2, 3, 4], rtol=1e-15)
    np.testing.assert_allclose(lab_measures.lab_strains([1.0, 2.0, 4.0], [2.0, 2.0, 2.0]),
                               [math.log(2), 0.0, -math.log(2)])
    # a compressed sample pushes every wall outwards: f on the left wall is along -x, ...
    f = np.zeros((6, 3))
    f[0, 0], f[1, 0] = -12.0, 12.0          # x walls, area h d = 12 -> 1 Pa
    f[2, 1], f[3, 1] = -16.0, 8.0           # y walls, area w d = 8 -> (16 + 8)/2/8 = 1.5 Pa
    f[4, 2], f[5, 2] = 0.0, -6.0            # z: the front wall pulled inwards, area 6 -> -0.5 Pa
    f[0, 1] = 100.0                         # tangential forces do not count
    np.testing.assert_allclose(lab_measures.wall_stresses(f, [2.0, 3.0, 4.0]), [1.0, 1.5, -0.5])


def test_love_weber_of_a_sphere_squeezed_between_two_walls():
    """One sphere between the x walls, each contact pushing with force F: σxx = 2 F r / V."""
    F, r, V = 3.0, 0.5, 7.0
    pos = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0]])
    is_sphere = np.array([False, False, True])
    # box first (YADE's order) and, for the second wall, the sphere first
    id1, id2 = np.array([0, 2]), np.array([2, 1])
    force2 = np.array([[F, 0, 0], [F, 0, 0]])          # on body 2: sphere, then right wall
    point = np.array([[-r, 0, 0], [r, 0, 0]])
    lw = lab_measures.love_weber_stress(pos, is_sphere, id1, id2, force2, point, V)
    np.testing.assert_allclose(lw, np.diag([2 * F * r / V, 0, 0]), atol=1e-15)
    # a sphere pair pushing apart along (1, 1, 0): compression, symmetric off-diagonal terms
    pos = np.array([[0.0, 0, 0], [1.0, 1.0, 0]])
    lw = lab_measures.love_weber_stress(pos, np.array([True, True]), [0], [1], np.array([[2.0, 2.0, 0]]),
                              np.zeros((1, 3)), 1.0)
    np.testing.assert_allclose(lw, [[2, 2, 0], [2, 2, 0], [0, 0, 0]])
    assert np.all(lab_measures.love_weber_stress(pos, np.array([True, True]), [], [], np.zeros((0, 3)),
                                       np.zeros((0, 3)), 1.0) == 0)


def test_unbalanced_force_coordination_porosity_invariants():
    force = np.array([[0, 0, 1.0], [3.0, 4.0, 1.0], [9.0, 9.0, 9.0]])
    mass = np.array([1.0, 1.0, 5.0])
    dynamic = np.array([True, True, False])
    contact = np.array([[0, 0, 2.0], [0, 0, 4.0]])
    # gravity (0, 0, -1): |f + m g| = 0 and 5.0 -> mean 2.5; mean contact force 3
    assert lab_measures.unbalanced_force(force, mass, [0, 0, -1.0], dynamic, contact) == pytest.approx(2.5 / 3)
    assert math.isnan(lab_measures.unbalanced_force(force, mass, [0, 0, 0], dynamic, np.zeros((0, 3))))
    is_sphere = np.array([False, True, True, True])
    fn = np.array([[1.0, 0, 0], [0, 0, 0], [0, 2.0, 0], [1.0, 0, 0]])
    # live sphere-sphere: (1, 2) and (2, 3); (1, 3) has Fn = 0; (0, 1) is a wall contact
    c = lab_measures.coordination_number([1, 1, 2, 0], [2, 3, 3, 1], fn, is_sphere)
    assert c == pytest.approx(2 * 2 / 3)
    radii = np.array([0.5, 0.5])
    assert lab_measures.lab_porosity("triaxial", radii, [2.0, 2.0, 2.0]) == pytest.approx(
        1 - 2 * 4 / 3 * np.pi * 0.125 / 8)
    assert lab_measures.lab_porosity("biaxial", radii, [2.0, 2.0, 1.0]) == pytest.approx(
        1 - 2 * np.pi * 0.25 / 4)
    assert lab_measures.invariants("triaxial", [1.0, 4.0, 3.0]) == (2.0, pytest.approx(8 / 3))
    assert lab_measures.invariants("biaxial", [1.0, 4.0, 0.0]) == (3.0, 2.5)


def test_lab_series_row():
    pos = np.vstack([box_positions([0, 0, 0], [1.0, 2.0, 1.0], 0.1), [[0.5, 1.0, 0.5]]])
    force = np.zeros((7, 3))
    force[2, 1], force[3, 1] = -2.0, 2.0           # 2 N on each y wall, area 1 -> 2 Pa
    contacts = {"id1": np.array([2, 3]), "id2": np.array([6, 6]),
                "fn": np.array([[0, 2.0, 0], [0, -2.0, 0]]), "fs": np.zeros((2, 3)),
                "point": np.array([[0.5, 0.0, 0.5], [0.5, 2.0, 0.5]])}
    is_sphere = np.arange(7) == 6
    row = lab_measures.lab_series("triaxial", 1, list(range(6)), 0.1, np.array([1.0, 2.5, 1.0]), pos,
                        force, np.array([0.9]), is_sphere, np.ones(7), is_sphere,
                        np.zeros(3), contacts)
    assert set(row) == set(lab_schema.LAB_SERIES_KEYS)
    assert row["stage"] == 1 and row["stress_yy"] == 2.0 and row["stress_xx"] == 0.0
    assert row["strain_y"] == pytest.approx(-math.log(2.0 / 2.5))
    assert row["strain_axial"] == row["strain_y"] and row["strain_x"] == 0.0
    assert row["strain_lateral"] == 0.0 and row["strain_vol"] == row["strain_y"]
    assert row["q"] == 2.0 and row["p"] == pytest.approx(2 / 3)
    assert row["lw_yy"] == pytest.approx(2 * 2.0 * 1.0 / 2.0)       # 2 F r / V, r = 1, V = 2
    assert row["coordination"] == 0.0 and row["unbalanced"] == 0.0


# ---------------------------------------------------------------------------------------------
# TSC settings and stages
# ---------------------------------------------------------------------------------------------
def test_tsc_attributes_convert_to_tension_positive():
    lab = validate_job(valid_lab_job())["lab"]
    fixed = tsc.tsc_fixed_attributes(lab)
    assert fixed["wall_top_id"] == 3 and fixed["thickness"] == 0.01
    assert fixed["computeStressStrainInterval"] == fixed["stiffnessUpdateInterval"] == 10
    assert all(fixed["wall_%s_activated" % w] for w in lab_schema.LAB_WALLS)
    a = tsc.tsc_stage_attributes(lab["stages"][1])
    assert (a["goal1"], a["goal2"], a["goal3"], a["stressMask"]) == (-1e4, -0.05, -1e4, 5)
    assert a["internalCompaction"] is False and a["max_vel"] == 0.1
    growth = dict(lab["stages"][0], method="growth")
    assert tsc.tsc_stage_attributes(growth)["internalCompaction"] is True
    biax = validate_job(valid_lab_job("biaxial"))["lab"]
    fixed = tsc.tsc_fixed_attributes(biax)
    assert not fixed["wall_back_activated"] and not fixed["wall_front_activated"]
    assert fixed["wall_left_activated"] and fixed["wall_top_activated"]
    a = tsc.tsc_stage_attributes(biax["stages"][0])
    assert a["stressMask"] == 3 and a["goal3"] == 0.0


def protocol(*stages, n=10):
    job = lab_job(n=(2, 2, 2), stages=list(stages), stress_update_every=n)
    job["output_dir"] = "/abs/out"
    return tsc.LabProtocol(validate_job(job)["lab"])


def test_stop_rules_in_order():
    p = protocol(stage(steps=5, axial_strain=0.1, unbalanced=0.01, stress_tolerance=0.1,
                       max_steps=3))
    assert p.stop_reason(2, strain_y=0.0) is None
    assert p.stop_reason(3, strain_y=0.0) == "max_steps"
    p = protocol(stage(steps=5, axial_strain=0.1, max_steps=100))
    assert p.stop_reason(4, strain_y=0.1) == "axial_strain"
    assert p.stop_reason(5, strain_y=0.1) == "steps"           # steps is tried first
    p = protocol(stage("s", [["stress", 100.0], ["strain_rate", 1.0], ["stress", 50.0]],
                       unbalanced=0.01, stress_tolerance=0.1))
    ok = (0.01, np.array([90.0, 0.0, 55.0]))                   # y is strain-controlled
    assert p.stop_reason(7, balance=ok) == "unbalanced"
    assert p.stop_reason(7, balance=(0.0101, ok[1])) is None
    assert p.stop_reason(7, balance=(math.nan, ok[1])) is None
    assert p.stop_reason(7, balance=(0.0, np.array([89.9, 0.0, 50.0]))) is None
    assert p.stop_reason(7, balance=(0.0, np.array([100.0, 0.0, 55.1]))) is None
    assert p.stop_reason(7) is None                             # not a refresh step


def test_refresh_steps_records_and_stage_switch():
    p = protocol(stage("a", record_every=4, unbalanced=0.1, stress_tolerance=0.1),
                 stage("b", record_every=3, steps=7), n=5)
    assert [i for i in range(12) if p.wants_balance(i)] == [0, 5, 10]
    assert not p.wants_axial_strain
    assert [k for k in range(1, 10) if p.is_record_step(k)] == [1, 4, 8]
    assert p.max_total_steps(0) == 20000 + 7
    nxt = p.end_stage(9, "unbalanced")
    assert nxt["name"] == "b" and p.index == 1 and p.start == 9
    assert [k for k in range(10, 17) if p.is_record_step(k)] == [10, 12, 15]
    assert not p.wants_balance(10)                              # stage b has no balance rule
    assert p.stop_reason(15) is None and p.stop_reason(16) == "steps"
    assert p.end_stage(16, "steps") is None
    assert [(e["name"], e["start_step"], e["end_step"], e["steps"]) for e in p.log] == [
        ("a", 0, 9, 9), ("b", 9, 16, 7)]
    p = protocol(stage("a", steps=3), stage("b", steps=3))
    assert p.end_stage(2, "run.steps", run_ends=True) is None and "cap" in p.log[0]["note"]


def test_restart_job_keeps_lab_radii_and_changed_friction():
    job = valid_lab_job()
    final = {"dt": 1e-5, "materials": [{"name": "sand", "friction_rad": math.radians(30.0)},
                                       {"name": "wall", "friction_rad": math.radians(0.0)}],
             "bodies": [{"pos": b["center"], "vel": [0, 0, 0], "angvel": [0, 0, 0],
                         "orientation": [1, 0, 0, 0],
                         **({"radius": 1.1 * b["radius"]} if b["shape"] == "sphere" else {})}
                        for b in job["bodies"]], "contacts": []}
    new = restart_job(job, final, steps=None)
    validate_job(new)
    assert [b["radius"] for b in new["bodies"][6:]] == [1.1 * b["radius"] for b in job["bodies"][6:]]
    assert new["materials"][0]["friction_deg"] == pytest.approx(30.0, rel=1e-15)
    assert new["materials"][1]["friction_deg"] == 0.0 and new["lab"] == job["lab"]
    with pytest.raises(ValueError):
        restart_job(job, final, duration=1.0)
