"""Real YADE: head-on impact of two frictionless spheres (records, energies, outputs)."""

import numpy as np
import pytest

from yb_helpers import head_on_job, needs_yade, run_job

pytestmark = needs_yade

R, RHO, E, DT, V = 0.01, 2500.0, 4.8e10, 1e-8, 1.0
MASS = RHO * 4.0 / 3.0 * np.pi * R ** 3
KN = E * R                                   # harmonic mean of E R and E R (yade-formulas §2.1)
M_STAR = MASS / 2.0


@pytest.fixture(scope="module")
def impact(tmp_path_factory):
    run = run_job(head_on_job(None, steps=2000), tmp_path_factory.mktemp("impact"))
    assert run.status == "ok", run.message
    return run


def test_record_layout(impact):
    r = impact.records
    n = 2001
    np.testing.assert_array_equal(r["step"], np.arange(n))
    np.testing.assert_allclose(r["time"], np.arange(n) * DT, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(r["dt"], np.full(n, DT))
    for k in ("pos", "vel", "angvel", "force", "torque"):
        assert r[k].shape == (n, 2, 3), k
    assert r["orientation"].shape == (n, 2, 4)
    np.testing.assert_array_equal(r["orientation"][:, :, 0], 1.0)
    np.testing.assert_array_equal(r["force"][0], 0.0)            # step 0: no force yet
    np.testing.assert_array_equal(r["pos"][0], [[0, 0, 0], [2 * R + 1e-7, 0, 0]])
    np.testing.assert_array_equal(r["vel"][0], [[V, 0, 0], [-V, 0, 0]])


def test_contact_duration_and_overlap(impact):
    r = impact.records
    in_contact = r["n_contacts"] > 0
    assert set(np.unique(r["n_contacts"])) == {0, 1}
    duration = in_contact.sum() * DT
    expected = np.pi * np.sqrt(M_STAR / KN)                  # half period of the linear spring
    assert abs(duration - expected) <= 2 * DT, (duration, expected)
    gap = r["pos"][:, 1, 0] - r["pos"][:, 0, 0]
    max_overlap = (2 * R - gap).max()
    assert max_overlap == pytest.approx(2 * V * np.sqrt(M_STAR / KN), rel=1e-4)


def test_normal_force_is_kn_times_overlap_of_previous_positions(impact):
    r = impact.records
    un_prev = 2 * R - (r["pos"][:-1, 1, 0] - r["pos"][:-1, 0, 0])     # x^(k-1)
    f_expected = np.where(un_prev > 0, KN * un_prev, 0.0)           # force on body 1 (+x)
    f1 = r["force"][1:, 1, 0]
    np.testing.assert_allclose(f1, f_expected, rtol=1e-12, atol=1e-12 * f_expected.max())
    np.testing.assert_array_equal(r["force"][:, 0, :], -r["force"][:, 1, :])


def test_energies(impact):
    r = impact.records
    e0 = MASS * V ** 2
    assert r["kinetic_energy"][0] == pytest.approx(e0, rel=1e-14)
    total = r["kinetic_energy"] + r["elastic_energy_normal"] + r["elastic_energy_shear"]
    # leapfrog: v is half a step behind x, the discrete energy wobbles by O(dt/T) ~ 1e-3
    assert np.abs(total / e0 - 1).max() < 2e-3
    assert r["kinetic_energy"][-1] == pytest.approx(e0, rel=1e-5)     # elastic rebound
    np.testing.assert_allclose(r["vel"][-1, :, 0], [-V, V], rtol=1e-5)
    np.testing.assert_array_equal(r["elastic_energy_shear"], 0.0)
    assert r["elastic_energy_normal"].max() == pytest.approx(e0, rel=2e-3)


def test_yade_energy_keys(impact):
    r = impact.records
    ke = r["kinetic_energy"]
    # kinTrans is summed from the velocities before Newton's update: one record behind
    np.testing.assert_allclose(r["yade_energy_kinTrans"][1:], ke[:-1], rtol=1e-13)
    np.testing.assert_array_equal(r["yade_energy_kinRot"], 0.0)
    np.testing.assert_allclose(r["yade_energy_elastPotential"],
                               r["elastic_energy_normal"] + r["elastic_energy_shear"],
                               rtol=1e-13, atol=1e-300)
    np.testing.assert_array_equal(r["yade_energy_gravWork"], 0.0)
    assert "yade_energy_plastDissip" not in r            # no friction: never slipped
    assert "yade_energy_nonviscDamp" not in r            # damping 0: never added


def test_outputs(impact):
    s, f, r = impact.summary, impact.final_state, impact.records
    assert s["status"] == "ok" and s["steps"] == 2000 and s["n_records"] == 2001
    assert s["yade_version"] == "2023.02a" and s["threads"] == 1
    assert s["time"] == pytest.approx(2000 * DT, rel=1e-12)
    assert f["step"] == 2000 and f["dt"] == DT and f["contacts"] == []
    for k, b in enumerate(f["bodies"]):
        assert b["id"] == k and b["shape"] == "sphere" and b["radius"] == R
        np.testing.assert_array_equal(b["pos"], r["pos"][-1, k])
        np.testing.assert_array_equal(b["vel"], r["vel"][-1, k])
    log = impact.log_path.read_text()
    assert "DEMVAL-PROGRESS 0 2000" in log and "DEMVAL-PROGRESS 2000 2000" in log
    assert impact.returncode == 0
