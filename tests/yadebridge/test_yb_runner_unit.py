"""The runner's pure-Python parts (schema, energies, monitors, records) and job.py, no YADE."""

import copy
import json
import math

import numpy as np
import pytest

from yadebridge.runner import files, formats, measures, records
from yadebridge.job import (JOB_FORMAT, JobError, read_job, read_json, read_records, restart_job,
                            validate_job, write_job)

EXAMPLE = {
    "format": "demval-yade-job/1",
    "case_name": "impact-head-on",
    "materials": [{"name": "glass", "young": 4.8e10, "stiffness_ratio": 0.25,
                   "friction_deg": 0.0, "density": 2500.0}],
    "bodies": [
        {"shape": "sphere", "center": [0, 0, 0], "radius": 0.01, "orientation": [1, 0, 0, 0],
         "velocity": [10, 0, 0], "angular_velocity": [0, 0, 0], "material": 0, "blocked_dofs": ""},
        {"shape": "box", "center": [0, 0, -0.1], "half_size": [1, 1, 0.01],
         "orientation": [1, 0, 0, 0], "velocity": [0, 0, 0], "angular_velocity": [0, 0, 0],
         "material": 0, "blocked_dofs": "xyzXYZ"}],
    "contacts": [],
    "numerics": {"dt": 1e-9, "timestepper": "fixed", "gsts_safety": 0.8, "damping": 0.0,
                 "damp_gravity": True, "gravity": [0, 0, 0], "verlet_dist": -0.5},
    "run": {"steps": 2000, "duration": None, "record_every": 1, "record_bodies": True,
            "flush_every_s": 2.0,
            "monitors": {"check_every": 100, "max_overlap_fraction": 0.5,
                         "energy_growth_factor": 1000.0}},
    "output_dir": "/abs/path/for/outputs",
}


def edited(path, value):
    """EXAMPLE with the field at ``path`` (tuple of keys/indices) set to value (or deleted)."""
    job = copy.deepcopy(EXAMPLE)
    obj = job
    for k in path[:-1]:
        obj = obj[k]
    if value is KeyError:
        del obj[path[-1]]
    else:
        obj[path[-1]] = value
    return job


def test_example_job_is_valid():
    out = validate_job(copy.deepcopy(EXAMPLE))
    assert out["format"] == JOB_FORMAT == formats.JOB_FORMAT
    assert out["bodies"][1]["half_size"] == [1.0, 1.0, 0.01]
    assert out["numerics"]["gsts_safety"] is None          # only kept for the GSTS
    no_contacts = edited(("contacts",), KeyError)
    assert validate_job(no_contacts)["contacts"] == []


BAD = [
    (("format",), "demval-yade-job/2", "format"),
    (("materials",), [], "materials"),
    (("materials", 0, "young"), -1.0, "materials[0].young"),
    (("materials", 0, "stiffness_ratio"), 0.0, "materials[0].stiffness_ratio"),
    (("materials", 0, "friction_deg"), 90.0, "materials[0].friction_deg"),
    (("materials", 0, "density"), "2500", "materials[0].density"),
    (("materials", 0, "colour"), "red", "unknown key(s) colour"),
    (("bodies", 0, "shape"), "cylinder", "bodies[0].shape"),
    (("bodies", 0, "radius"), 0.0, "bodies[0].radius"),
    (("bodies", 0, "center"), [0, 0], "bodies[0].center"),
    (("bodies", 0, "center"), [0, float("nan"), 0], "bodies[0].center[1]"),
    (("bodies", 0, "velocity"), [True, 0, 0], "bodies[0].velocity[0]"),
    (("bodies", 0, "orientation"), [1, 0.1, 0, 0], "bodies[0].orientation"),
    (("bodies", 0, "material"), 1, "bodies[0].material"),
    (("bodies", 0, "blocked_dofs"), "xxz", "bodies[0].blocked_dofs"),
    (("bodies", 0, "blocked_dofs"), "xq", "bodies[0].blocked_dofs"),
    (("bodies", 1, "half_size"), [1, -1, 0.01], "bodies[1].half_size[1]"),
    (("bodies", 1, "radius"), 0.01, "unknown key(s) radius"),
    (("bodies", 1, "half_size"), KeyError, "bodies[1] lacks the required key(s) half_size"),
    (("contacts",), [{"id1": 0, "id2": 0, "normal": [1, 0, 0], "shear_force": [0, 0, 0],
                      "kn": 1.0, "ks": 1.0, "tan_phi": 0.1}], "contacts[0].id2"),
    (("contacts",), [{"id1": 0, "id2": 5, "normal": [1, 0, 0], "shear_force": [0, 0, 0],
                      "kn": 1.0, "ks": 1.0, "tan_phi": 0.1}], "contacts[0].id2"),
    (("contacts",), [{"id1": 0, "id2": 1, "normal": [2, 0, 0], "shear_force": [0, 0, 0],
                      "kn": 1.0, "ks": 1.0, "tan_phi": 0.1}], "contacts[0].normal"),
    (("numerics", "dt"), 0.0, "numerics.dt"),
    (("numerics", "dT"), 1e-9, "unknown key(s) dT"),
    (("numerics", "timestepper"), "adaptive", "numerics.timestepper"),
    (("numerics", "damping"), 1.0, "numerics.damping"),
    (("numerics", "damp_gravity"), 1, "numerics.damp_gravity"),
    (("run", "duration"), 1e-3, "exactly one of steps / duration"),
    (("run", "steps"), None, "exactly one of steps / duration"),
    (("run", "steps"), 2.5, "run.steps"),
    (("run", "record_every"), 0, "run.record_every"),
    (("run", "monitors", "energy_growth_factor"), 1.0, "run.monitors.energy_growth_factor"),
    (("run", "monitors", "check_every"), KeyError, "run.monitors lacks"),
    (("output_dir",), "relative/dir", "output_dir"),
]


@pytest.mark.parametrize("path,value,field", BAD, ids=[b[2] for b in BAD])
def test_bad_jobs_name_file_and_field(path, value, field):
    with pytest.raises(JobError) as err:
        validate_job(edited(path, value), source="/x/job.json")
    msg = str(err.value)
    assert msg.startswith("job file /x/job.json: ") and field in msg


def test_gsts_needs_its_safety_factor():
    job = edited(("numerics", "timestepper"), "global_stiffness")
    assert validate_job(job)["numerics"]["gsts_safety"] == 0.8
    job["numerics"]["gsts_safety"] = None
    with pytest.raises(JobError, match="numerics.gsts_safety"):
        validate_job(job)


def test_write_job_is_atomic_and_rejects_nan(tmp_path):
    path = write_job(copy.deepcopy(EXAMPLE), tmp_path / "job.json")
    assert json.loads(path.read_text()) == EXAMPLE
    assert read_job(path)["case_name"] == "impact-head-on"
    with pytest.raises(ValueError):
        write_job(edited(("numerics", "dt"), float("nan")), tmp_path / "nan.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job.json"]


def test_json_writer_refuses_nan(tmp_path):
    with pytest.raises(ValueError):
        files.write_json_atomic(str(tmp_path / "x.json"), {"a": math.nan})
    assert list(tmp_path.iterdir()) == []


def random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rotation_matrices(q):
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def test_quat_rotate_matches_rotation_matrix():
    rng = np.random.default_rng(1)
    q, v = random_quaternions(rng, 50), rng.normal(size=(50, 3))
    np.testing.assert_allclose(measures.quat_rotate(q, v), np.einsum("nij,nj->ni",
                                                                rotation_matrices(q), v),
                               rtol=1e-13, atol=1e-13)


def test_kinetic_energy_of_rotated_aspherical_bodies():
    rng = np.random.default_rng(2)
    n = 20
    q = random_quaternions(rng, n)
    mass, inertia = rng.uniform(1, 2, n), rng.uniform(0.1, 1.0, (n, 3))
    vel, w = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    rot = rotation_matrices(q)
    i_global = np.einsum("nij,nj,nkj->nik", rot, inertia, rot)      # R diag(I) R^T
    e_rot = 0.5 * np.einsum("ni,nij,nj->", w, i_global, w)
    e_tr = 0.5 * np.sum(mass * (vel ** 2).sum(1))
    got = measures.kinetic_energy(mass, inertia, vel, w, q)
    assert got[0] == pytest.approx(e_tr, rel=1e-14)
    assert got[1] == pytest.approx(e_rot, rel=1e-13)
    # the opposite convention (R^T I R, as in YADE's kinRot for aspherical bodies) differs
    i_wrong = np.einsum("nji,nj,njk->nik", rot, inertia, rot)
    assert abs(0.5 * np.einsum("ni,nij,nj->", w, i_wrong, w) - e_rot) > 1e-3 * e_rot


def test_elastic_energies():
    kn, ks = np.array([2.0, 4.0]), np.array([1.0, 0.0])
    fn = np.array([[0, 0, 2.0], [0, 4.0, 0]])
    fs = np.array([[1.0, 0, 0], [3.0, 0, 0]])
    assert measures.elastic_energies(kn, ks, fn, fs) == (0.5 * 4 / 2 + 0.5 * 16 / 4, 0.5 * 1.0)
    assert measures.elastic_energies(np.zeros(0), np.zeros(0), np.zeros((0, 3)),
                               np.zeros((0, 3))) == (0.0, 0.0)


def _bodies(n=3):
    z = np.zeros((n, 3))
    return {"pos": z.copy(), "vel": z.copy(), "force": z.copy(), "torque": z.copy(),
            "angvel": z.copy()}


def _contacts(un=(), r1=(), r2=(), ids=()):
    return {"un": np.array(un, float), "r1": np.array(r1, float), "r2": np.array(r2, float),
            "id1": [i for i, _ in ids], "id2": [j for _, j in ids]}


def make_monitor(n=3, blocked=""):
    lin = np.array([[a in blocked for a in "xyz"]] * n)
    rot = np.array([[a in blocked for a in "XYZ"]] * n)
    m = records.Monitor({"check_every": 10, "max_overlap_fraction": 0.5,
                    "energy_growth_factor": 100.0}, lin, rot)
    m.start(1.0, 0.0)
    return m


def test_monitor_nonfinite_names_step_body_quantity():
    b = _bodies()
    b["vel"][2, 1] = np.nan
    msg = make_monitor().check(40, 1e-3, b, _contacts(), 1.0, 0.0)
    assert msg.startswith("step 40: body 2 has a non-finite vel")
    b = _bodies()
    b["force"][1, 0] = np.inf
    assert "body 1 has a non-finite force" in make_monitor().check(5, 1e-3, b, _contacts(),
                                                                    1.0, 0.0)


def test_monitor_overlap_uses_the_smaller_radius():
    c = _contacts(un=[0.1, 0.3], r1=[1.0, 1.0], r2=[1.0, 0.5], ids=[(0, 1), (4, 7)])
    msg = make_monitor().check(3, 1e-3, _bodies(), c, 1.0, 0.0)
    assert "contact 4-7" in msg and "0.6" in msg
    c = _contacts(un=[0.1, 0.24], r1=[1.0, 1.0], r2=[1.0, 0.5], ids=[(0, 1), (4, 7)])
    assert make_monitor().check(3, 1e-3, _bodies(), c, 1.0, 0.0) is None


def test_monitor_energy_reference():
    m = make_monitor()
    assert m.check(1, 1e-3, _bodies(), _contacts(), 100.0, 0.0) is None      # 100 x E_ref
    assert "kinetic energy" in m.check(2, 1e-3, _bodies(), _contacts(), 100.1, 0.0)
    assert m.check(3, 1e-3, _bodies(), _contacts(), 150.0, -1.0) is None     # |gravWork| counts
    assert m.check(4, 1e-3, _bodies(), _contacts(), np.nan, 0.0) is not None
    # first step: elastic energy of initially overlapping bodies joins E_ref
    m = make_monitor()
    assert m.check(1, 1e-3, _bodies(), _contacts(), 150.0, 0.0, e_el=1.0) is None


def test_monitor_work_of_driven_bodies():
    m = make_monitor(blocked="xyz")
    b = _bodies()
    b["vel"][0] = [0.0, 0.0, -1.0]
    b["force"][0] = [0.0, 0.0, 10.0]
    # 10 N x 1 m/s x 1e-3 s x 10 steps = 0.1 J per check
    for k in range(1, 11):
        assert m.check(10 * k, 1e-3, b, _contacts(), 1.0, 0.0) is None
    assert m.w_blocked == pytest.approx(1.0)
    free = make_monitor(blocked="")
    free.check(10, 1e-3, b, _contacts(), 1.0, 0.0)
    assert free.w_blocked == 0.0


def test_recorder_zero_fills_late_energy_keys():
    rec = records.Recorder(record_bodies=True)
    body = {k: np.zeros((2, 4 if k == "orientation" else 3)) for k in formats.BODY_KEYS}
    series = {k: 0 for k in formats.SERIES_KEYS}
    rec.add(dict(series, step=0), {}, body)
    rec.add(dict(series, step=1), {"gravWork": -1.0}, body)
    rec.add(dict(series, step=2), {"gravWork": -2.0, "plastDissip": 0.5}, body)
    a = rec.arrays()
    np.testing.assert_array_equal(a["yade_energy_gravWork"], [0.0, -1.0, -2.0])
    np.testing.assert_array_equal(a["yade_energy_plastDissip"], [0.0, 0.0, 0.5])
    assert a["pos"].shape == (3, 2, 3) and a["orientation"].shape == (3, 2, 4)
    assert a["step"].dtype == np.int64


def test_npz_roundtrip_and_unreadable_records(tmp_path):
    files.save_npz_atomic(str(tmp_path / "records.npz"), {"step": np.arange(3)})
    np.testing.assert_array_equal(read_records(tmp_path)["step"], [0, 1, 2])
    (tmp_path / "records.npz").write_bytes(b"not a zip")
    assert read_records(tmp_path) == {}
    assert read_records(tmp_path / "absent.npz") == {}
    assert read_json(tmp_path / "absent.json") is None


def test_restart_job_takes_the_final_state():
    final = {"dt": 2e-9, "bodies": [
        {"pos": [1, 2, 3], "vel": [4, 5, 6], "angvel": [7, 8, 9], "orientation": [0, 1, 0, 0]},
        {"pos": [0, 0, -0.1], "vel": [0, 0, 0], "angvel": [0, 0, 0],
         "orientation": [1, 0, 0, 0]}],
        "contacts": [{"id1": 1, "id2": 0, "normal": [0, 0, -1], "shear_force": [1, 0, 0],
                      "normal_force": [0, 0, 3], "kn": 5.0, "ks": 1.0, "tan_phi": 0.2,
                      "penetration_depth": 1e-6, "contact_point": [0, 0, 0]}]}
    job = restart_job(EXAMPLE, final, steps=10)
    validate_job(job)
    assert job["bodies"][0]["center"] == [1, 2, 3]
    assert job["bodies"][0]["orientation"] == [0, 1, 0, 0]
    assert job["contacts"] == [{"id1": 1, "id2": 0, "normal": [0, 0, -1],
                                "shear_force": [1, 0, 0], "kn": 5.0, "ks": 1.0, "tan_phi": 0.2}]
    assert job["numerics"]["dt"] == 2e-9 and job["run"]["steps"] == 10
    assert EXAMPLE["bodies"][0]["center"] == [0, 0, 0]                        # not mutated
    with pytest.raises(ValueError):
        restart_job(EXAMPLE, final)
