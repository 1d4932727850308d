"""Real YADE: a sphere sliding on a fixed box and one falling freely, with gravity and damping.

Every ``O.energy`` key is recomputed step by step from the recorded states with the formulas of
the runner's docstring; a wrong sign, velocity (before/after the update) or a missing term fails.
"""

import numpy as np
import pytest

from yb_helpers import box, make_job, material, needs_yade, run_job, sliding_job

pytestmark = needs_yade

R, RHO, E, NU, G, DT, LAM = 0.01, 2500.0, 1e8, 0.3, 9.81, 1e-6, 0.2
TAN_PHI = np.tan(np.radians(30.0))
KN, KS = E * R, NU * E * R                 # box-sphere: both radii are R (yade-formulas §1.3, §2.1)
M_S = RHO * 4.0 / 3.0 * np.pi * R ** 3
I_S = 0.4 * M_S * R ** 2
M_BOX = 8 * 1.0 * 1.0 * 0.01 * RHO
MASS = np.array([M_BOX, M_S, M_S])
GRAV = np.array([0.0, 0.0, -G])


@pytest.fixture(scope="module")
def slide(tmp_path_factory):
    run = run_job(sliding_job(None, steps=3000), tmp_path_factory.mktemp("slide"))
    assert run.status == "ok", run.message
    return run


def test_kinematics(slide):
    r = slide.records
    t, v, w = r["time"], r["vel"][:, 1], r["angvel"][:, 1]
    np.testing.assert_array_equal(r["pos"][:, 0], [[0, 0, -0.01]] * len(t))   # fixed box
    assert (r["n_contacts"][1:] == 1).all()
    # Cundall damping scales decelerations by (1 + λ) and accelerations by (1 - λ) (facts §4)
    a_x = np.polyfit(t[10:], v[10:, 0], 1)[0]
    assert a_x == pytest.approx(-(1 + LAM) * TAN_PHI * G, rel=1e-3)
    alpha_y = np.polyfit(t[10:], w[10:, 1], 1)[0]
    assert alpha_y == pytest.approx((1 - LAM) * TAN_PHI * G * R / I_S * M_S, rel=1e-3)
    np.testing.assert_array_equal(w[:, 2], 0.0)      # CundallStrack: no twisting moment
    # free fall: gravity is damped too (dampGravity=True): v_z = -(1 - λ) g t
    np.testing.assert_allclose(r["vel"][:, 2, 2], -(1 - LAM) * G * t, rtol=1e-12, atol=0)


def test_coulomb_limit(slide):
    f = slide.records["force"][1:, 1]                # force on the sphere = Fn + Fs
    fn, fs = f[:, 2], np.hypot(f[:, 0], f[:, 1])
    np.testing.assert_allclose(fs, TAN_PHI * fn, rtol=1e-12)


def _split(r):
    """Per-record contact forces on the sphere: Fn (R,) along +z, Fs (R, 3) in the plane."""
    f = r["force"][:, 1]
    fs = f.copy()
    fs[:, 2] = 0.0
    return f[:, 2], fs


def test_kinetic_keys(slide):
    r = slide.records
    v, w = r["vel"], r["angvel"]
    kin_trans = 0.5 * (MASS[None, :] * (v ** 2).sum(-1)).sum(-1)
    kin_rot = 0.5 * I_S * (w[:, 1:] ** 2).sum((-2, -1))
    # O.energy is filled before Newton's update: record k holds the energies of record k-1
    np.testing.assert_allclose(r["yade_energy_kinTrans"][1:], kin_trans[:-1], rtol=1e-13)
    np.testing.assert_allclose(r["yade_energy_kinRot"][1:], kin_rot[:-1], rtol=1e-13)
    np.testing.assert_allclose(r["kinetic_energy"], kin_trans + kin_rot, rtol=1e-13)


def test_grav_work(slide):
    r = slide.records
    dgw = -DT * (MASS[None, :] * (r["vel"][:-1] @ GRAV)).sum(-1)
    np.testing.assert_allclose(r["yade_energy_gravWork"][1:], np.cumsum(dgw),
                               rtol=1e-11, atol=1e-12 * np.abs(dgw).sum())


def test_nonvisc_damp(slide):
    r = slide.records
    v_prev, w_prev = r["vel"][:-1], r["angvel"][:-1]
    f, t = r["force"][1:], r["torque"][1:]
    p = (np.abs(v_prev) * np.abs(f + MASS[None, :, None] * GRAV)).sum((1, 2)) \
        + (np.abs(w_prev) * np.abs(t)).sum((1, 2))
    np.testing.assert_allclose(r["yade_energy_nonviscDamp"][1:], np.cumsum(LAM * DT * p),
                               rtol=1e-12)


def test_elast_potential(slide):
    r = slide.records
    fn, fs = _split(r)
    e = 0.5 * fn ** 2 / KN + 0.5 * (fs ** 2).sum(-1) / KS
    np.testing.assert_allclose(r["yade_energy_elastPotential"][1:], e[1:], rtol=1e-12)
    np.testing.assert_allclose(r["elastic_energy_normal"][1:], 0.5 * fn[1:] ** 2 / KN,
                               rtol=1e-12)


def test_plast_dissip(slide):
    """Trial force from the previous shear force and the contact-point slip (facts §1.3, §3.1)."""
    r = slide.records
    fn, fs = _split(r)
    pos, v, w = r["pos"][:-1, 1], r["vel"][:-1, 1], r["angvel"][:-1, 1]   # state before step k
    un = R - pos[:, 2]                       # box top at z = 0
    arm = R - un / 2                         # contact point is (R - un/2) below the centre
    slip_vel = np.stack([v[:, 0] - arm * w[:, 1], v[:, 1] + arm * w[:, 0], 0 * un], axis=1)
    trial = fs[:-1] - KS * slip_vel * DT
    new = fs[1:]
    dissip = (((trial - new) / KS) * new).sum(-1)
    dissip = np.where(dissip > 0, dissip, 0.0)
    np.testing.assert_allclose(r["yade_energy_plastDissip"][1:], np.cumsum(dissip), rtol=1e-12)
    assert r["yade_energy_plastDissip"][-1] > 0


def test_energy_balance(slide):
    r = slide.records
    keys = ["kinTrans", "kinRot", "elastPotential", "gravWork", "plastDissip", "nonviscDamp"]
    total = sum(r["yade_energy_" + k] for k in keys)[2:]
    e0 = total[0]
    assert np.abs(total / e0 - 1).max() < 1e-5


def test_kin_rot_of_a_spinning_rotated_box(tmp_path):
    """YADE's kinRot for aspherical bodies uses R^T diag(I) R (documented in the runner), while
    kinetic_energy uses the body-frame energy with R diag(I) R^T."""
    q0 = np.array([np.cos(0.4), np.sin(0.4) * 0.6, 0.0, np.sin(0.4) * 0.8])
    bodies = [box((0, 0, 0), (0.1, 0.2, 0.3), orientation=q0, blocked_dofs="")]
    bodies[0]["angular_velocity"] = [1.0, 2.0, 3.0]
    run = run_job(make_job(None, [material()], bodies, dt=1e-4, steps=20), tmp_path)
    assert run.status == "ok", run.message
    r = run.records
    e = np.array([0.1, 0.2, 0.3])
    inertia = 8 * e.prod() * 2500.0 / 3.0 * np.array([e[1] ** 2 + e[2] ** 2,
                                                       e[0] ** 2 + e[2] ** 2,
                                                       e[0] ** 2 + e[1] ** 2])
    w, x, y, z = r["orientation"][:, 0].T
    rot = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)
    om = r["angvel"][:, 0]
    yade_form = 0.5 * np.einsum("ni,nji,j,njk,nk->n", om, rot, inertia, rot, om)
    body_frame = 0.5 * np.einsum("ni,nij,j,nkj,nk->n", om, rot, inertia, rot, om)
    np.testing.assert_allclose(r["yade_energy_kinRot"][1:], yade_form[:-1], rtol=1e-12)
    np.testing.assert_allclose(r["kinetic_energy"], body_frame, rtol=1e-12)
    assert np.abs(yade_form / body_frame - 1).max() > 1e-2
    # torque-free rotation conserves the body-frame energy (aspherical integrator)
    assert np.abs(body_frame / body_frame[0] - 1).max() < 1e-3
