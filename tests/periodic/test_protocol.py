"""The periodic laboratory protocols (demval.contract.periodic) on refdem, against closed forms on a
pre-compressed simple cubic lattice, and their agreement with the YADE runner's key lists.

The lattice: 4^3 spheres of radius R = 1/2 on a simple cubic lattice of pitch 2R (1 - e0) in a
cubic cell of 4 pitches, so every one of the 3 N contacts overlaps by 2 R e0; kn = E R, ks = 0.3 kn
(FrictMat between equal spheres, yade-formulas §2.1); no damping, at rest.

e0 a power of 2 (E0_TRIAXIAL, E0_SHEAR).

(T1) Diagonal deformation F = diag(F_i): the lattice stays affine (each sphere in equilibrium by
symmetry) and a contact along axis i carries kn delta_i, delta_i = 2R - l_i, l_i = 2R(1 - e0)F_ii;
one contact of each axis per sphere in a volume l_x l_y l_z, so (Love-Weber, S1)
    sigma_ii (compression positive) = kn (2R - l_i) l_i / (l_x l_y l_z) = kn delta_i / (l_j l_k).
At F = I all three equal s0 = kn 2R e0 / (2R (1 - e0))^2: a stage whose stress goal is s0 starts at
its goal, so a stress-controlled axis stays put (rate (goal - s) A / K / dt = 0, C3) while the axial
strain runs at the stage's strain_rate (the C4 rate is clamped at it from the first step, C5).
(T2) Simple shear F = I + gamma e_x (x) e_y at first order in gamma and e0: with homoDeform the
spheres take the spin of L, omega_z = -gamma_dot / 2 (N4), so the relative velocity at a y-contact
is gamma_dot 2R (translation) - gamma_dot R (the two spins) = gamma_dot R along x, and at an
x-contact 0 + gamma_dot R along y; the torques of the two families cancel, the lattice stays in
equilibrium, every contact carries ks R gamma tangentially, and
    sigma_xy = sigma_yx = ks R gamma 2R / (2R)^3 = ks gamma / (4R),   sigma_yy = s0 + O(gamma^2).
The planted bugs of the protocol (tests/planted.py): the shear rate on L_yx, the stress goals
with the wrong sign.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planted import plant
from refdem.periodic import lab
from demval.contract.periodic import (STAGES, CellPreparation, PeriodicSimpleShear, PeriodicTriaxial, ProtocolError,
                                      stage_from_json)
from validation import lattice as lattice_sites
from yadebridge.runner import periodic as runner_periodic

#: the lattice's pre-compression: powers of 2, so that the pitch times the site indices and the
#: overlaps 2R - pitch are exact in floating point; the triaxial's (T1) is exact at any e0, the
#: shear's (T2) is first order in it
E0_TRIAXIAL, E0_SHEAR = 2.0**-10, 2.0**-27
RADIUS, N_SIDE = 0.5, 4
MATERIAL = dict(young=1e8, ks_ratio=0.3, density=2600.0)
KN = MATERIAL["young"] * RADIUS
KS = MATERIAL["ks_ratio"] * KN
DT = 1e-5
#: relative error allowed against (T1), (T2): their neglected terms are O(e0, gamma) = 1e-8 relative
#: and rounding (measured below 1e-7, see the assertion messages); the planted bugs miss by >= 0.5
PROTOCOL_TOL = 1e-6


def lattice_packing(e0: float) -> dict:
    pitch = 2.0 * RADIUS * (1.0 - e0)
    sites = lattice_sites.simple_cubic_sites(N_SIDE) * pitch
    n = len(sites)
    return dict(pos=sites, vel=np.zeros((n, 3)), angvel=np.zeros((n, 3)), radius=np.full(n, RADIUS),
                hsize=np.eye(3) * N_SIDE * pitch, material=MATERIAL, friction_deg=30.0, dt=DT, damping=0.0)


def s0(e0: float) -> float:
    return KN * 2.0 * RADIUS * e0 / (2.0 * RADIUS * (1.0 - e0)) ** 2


def diagonal_stress(strains, e0: float) -> np.ndarray:
    """(T1) from the recorded log strains (compression positive)."""
    length = 2.0 * RADIUS * (1.0 - e0) * np.exp(-np.asarray(strains))
    return np.array([KN * (2.0 * RADIUS - length[i]) / np.prod(np.delete(length, i)) for i in range(3)])


def clamped_strain(rate: float, steps: int, first_step: int = 1) -> float:
    """Log strain (compression positive) after ``steps`` steps of an axis whose controller rate is
    clamped at -rate from step ``first_step`` (C5): the bodies follow at once, the cell from the next
    step's prologue (docs/periodic.md §0), F_ii = (1 - rate dt)^(steps - first_step).

    The simple shear assigns its L_xy with ``O.cell.velGrad = L`` before step 1: Newton of step 1
    copies that whole pending matrix over the diagonal the controller has just written in place,
    so there the controller's rate acts from step 2 (first_step = 2)."""
    return -(steps - first_step) * np.log1p(-rate * DT)


def triaxial_errors(steps: int = 20) -> dict:
    """The lateral goal is 2 s0, beyond reach in the window: the lateral axes run at the clamp
    ``lateral_max_strain_rate`` (compressing: the sign of the stress control), the axial one at
    ``strain_rate``; stresses from (T1) at the closed-form strains."""
    e0 = E0_TRIAXIAL
    axial_rate, lateral_rate = 1e-8 / (steps * DT), 0.5e-8 / (steps * DT)
    stage = PeriodicTriaxial(confining_stress=2.0 * s0(e0), axial_strain=0.5, strain_rate=axial_rate,
                             lateral_max_strain_rate=lateral_rate, record_every=steps, max_steps=steps)
    (rec,) = lab.run_stage(lattice_packing(e0), stage)
    strains = np.array([clamped_strain(lateral_rate, steps), clamped_strain(axial_rate, steps),
                        clamped_strain(lateral_rate, steps)])
    expected = diagonal_stress(strains, e0)
    got_strain = np.array([rec["strain_x"], rec["strain_y"], rec["strain_z"]])
    got_stress = np.array([rec["stress_xx"], rec["stress_yy"], rec["stress_zz"]])
    return dict(
        strains=float(np.abs(got_strain - strains).max() / strains.max()),
        stresses=float(np.abs(got_stress - expected).max() / expected.max()),
        q=abs(rec["q"] - (expected[1] - 0.5 * (expected[0] + expected[2]))) / (expected[1] - expected[0]),
    )


def shear_errors(steps: int = 20) -> dict:
    """The normal goal 10 s0 is beyond reach in the window (2e-8 of strain, 2.7 e0): y runs at the
    clamp ``normal_max_strain_rate``."""
    gamma, e0 = 1e-8, E0_SHEAR
    normal_rate = 2e-8 / (steps * DT)
    stage = PeriodicSimpleShear(normal_stress=10.0 * s0(e0), shear_rate=gamma / ((steps - 1) * DT), shear_strain=0.5,
                                normal_max_strain_rate=normal_rate, record_every=steps, max_steps=steps)
    (rec,) = lab.run_stage(lattice_packing(e0), stage)
    expected_tau = KS * gamma / (4.0 * RADIUS)
    strain_y = clamped_strain(normal_rate, steps, first_step=2)
    expected_normal = diagonal_stress([0.0, strain_y, 0.0], e0)[1]
    return dict(
        shear_strain=abs(rec["shear_strain"] - gamma) / gamma,
        shear_stress=abs(rec["shear_stress"] - expected_tau) / expected_tau,
        symmetric=abs(rec["lw_xy"] + expected_tau) / expected_tau,
        normal_strain=abs(rec["strain_y"] - strain_y) / strain_y,
        normal_stress=abs(rec["normal_stress"] - expected_normal) / expected_normal,
        held=max(abs(rec["strain_x"]), abs(rec["strain_z"])) / strain_y,
    )


def test_triaxial_on_the_lattice_follows_the_closed_form():
    errors = triaxial_errors()
    assert max(errors.values()) <= PROTOCOL_TOL, errors


def test_simple_shear_on_the_lattice_follows_the_closed_form():
    errors = shear_errors()
    assert max(errors.values()) <= PROTOCOL_TOL, errors


@pytest.mark.parametrize("bug, check", [("periodic_shear_rate_yx", shear_errors),
                                        ("periodic_stress_goal_sign", shear_errors),
                                        ("periodic_stress_goal_sign", triaxial_errors)])
def test_protocol_checks_catch_planted_bugs(monkeypatch, bug, check):
    plant(monkeypatch, bug)
    errors = check()
    assert max(errors.values()) > 100 * PROTOCOL_TOL, errors


def test_runner_accepts_exactly_the_protocol_keys():
    """yadebridge/runner/periodic.py lists the keys itself (no refdem inside yade): the same as the dataclasses'."""
    assert set(runner_periodic.STAGE_KEYS) == set(STAGES)
    for kind, cls in STAGES.items():
        assert runner_periodic.STAGE_KEYS[kind] == cls.keys(), kind
        example = _example(cls)
        assert tuple(example.controls()) == runner_periodic.CONTROL_KEYS, kind


def _example(cls):
    return {CellPreparation: CellPreparation(count=10, radius=0.01, stress=1e4),
            PeriodicTriaxial: PeriodicTriaxial(confining_stress=1e4, axial_strain=0.1, strain_rate=0.1, record_every=10),
            PeriodicSimpleShear: PeriodicSimpleShear(normal_stress=1e4, shear_rate=0.1, shear_strain=0.1,
                                                     record_every=10)}[cls]


@pytest.mark.parametrize("cls", list(STAGES.values()))
def test_json_round_trip(cls):
    stage = _example(cls)
    assert stage_from_json(stage.to_json()) == stage


def test_bad_protocols_name_the_field():
    with pytest.raises(ProtocolError, match="axial_strain = -0.1 is out of range"):
        PeriodicTriaxial(confining_stress=1e4, axial_strain=-0.1, strain_rate=0.1, record_every=10)
    with pytest.raises(ProtocolError, match="unknown keys \\['wall_friction'\\]"):
        stage_from_json(dict(_example(PeriodicTriaxial).to_json(), wall_friction=0.1), "case.toml")
    with pytest.raises(ProtocolError, match="kind = 'oedometer'; allowed"):
        stage_from_json({"kind": "oedometer"})
    with pytest.raises(ProtocolError, match="shear_strain"):
        dataclasses.replace(_example(PeriodicSimpleShear), shear_strain=0.9)


def test_runner_rejects_a_bad_job_naming_the_field():
    from yadebridge.periodic import periodic_job
    from yadebridge.runner.formats import JobError

    job = periodic_job(lattice_packing(E0_TRIAXIAL), _example(PeriodicTriaxial), "out.json", 0.0)
    runner_periodic.validate_periodic_job(job, "job.json")
    job["stage"]["wall_friction"] = 0.1
    with pytest.raises(JobError, match="job.json: stage: unknown keys \\['wall_friction'\\]"):
        runner_periodic.validate_periodic_job(job, "job.json")
