"""Hard inputs: each runs correctly (checked against a closed form or a conservation law) or fails
with a clear message (naming the file or step, the field or contact, and the limit)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from demval.case import CaseError, load_case
from demval.resolve import resolve
from demval.results import read_results
from refdem.run import run_resolved
from scene_cases import box, case_dict, material, run_case, sphere
from validation.analytic import head_on_errors, incline_errors
from validation.energy import centred_balance


def bundled(tmp_path, name, overrides, label="run"):
    case = load_case(name, overrides)
    return case, read_results(run_resolved(resolve(case), tmp_path / f"{label}.h5", progress=False))


# --- stiffness ratio Ks/Kn from 1e-3 to 10 --------------------------------------------------------
@pytest.mark.parametrize("ratio", [1e-3, 10.0])
def test_stiffness_ratio_extremes_conserve_energy(tmp_path, ratio):
    """A sphere rolling down the incline (undamped, sticking): kinetic + elastic + friction
    dissipation = gravity work to 1e-5 of the energy scale, at either extreme."""
    case, res = bundled(tmp_path, "incline-rolling", [f"materials.rubberlike.stiffness_ratio={ratio}",
                                                      "run.record_every=1", "run.duration=0.02"])
    assert res.status == "ok", res.attrs["message"]
    bal = centred_balance(res, case.numerics.gravity)
    assert np.max(np.abs(bal["error"])) < 1e-5


def test_stiff_tangential_spring_rolls_at_five_sevenths_g_sin(tmp_path):
    """Ks/Kn = 10: the rolling mode is the stiffest (3.5 x 10 kn / m) yet dt_factor 0.1 resolves it:
    the acceleration is 5/7 g sin(theta) to 1e-3."""
    case, res = bundled(tmp_path, "incline-rolling", ["materials.rubberlike.stiffness_ratio=10.0", "run.duration=0.05"])
    (name, err), = incline_errors(case, res).items()
    assert "rolling" in name and err < 1e-3


def test_stiffness_ratio_out_of_range_is_refused():
    with pytest.raises(CaseError, match=r"stiffness_ratio = 1000.0 is out of range \(allowed 0 < stiffness_ratio <= 100\)"):
        load_case("incline-rolling", ["materials.rubberlike.stiffness_ratio=1000.0"])


# --- radius ratio 1:20 -----------------------------------------------------------------------------
def test_radius_ratio_1_to_20_head_on(tmp_path):
    """A sphere of R/20 hits one of R head-on: duration, peak overlap and restitution as the closed
    form (kn = harmonic mean of E R_i, m* of the pair) to 2e-4; the P-wave step follows the small one."""
    R, r = 0.01, 0.0005
    m = {"m": material(young=1e9)}
    bodies = [sphere((0.0, 0, 0), r, velocity=(1.0, 0, 0)), sphere((r + R + 1e-6, 0, 0), R)]
    d = case_dict(bodies, materials=m, numerics=dict(dt_factor=0.02), run=dict(duration=3e-5, record_every=1))
    case, res = run_case(tmp_path, d)
    assert res.status == "ok"
    errors = head_on_errors(case, res)
    assert max(errors.values()) < 2e-4, errors


# --- large initial overlaps ------------------------------------------------------------------------
def overlapping(fraction, allow=True):
    R = 0.01
    bodies = [sphere((0, 0, 0), R), sphere((2 * R * (1 - fraction / 2), 0, 0), R)]
    return case_dict(bodies, materials={"m": material(young=1e8)}, numerics=dict(dt_factor=0.05),
                     run=dict(steps=3000, record_every=10, allow_initial_overlap=allow))


def test_large_initial_overlap_releases_its_elastic_energy(tmp_path):
    """Overlap 0.3 R: the spheres fly apart with all of 1/2 kn un^2 as kinetic energy (to 1e-3)."""
    case, res = run_case(tmp_path, overlapping(0.3))
    assert res.status == "ok"
    kn, un = 1e8 * 0.01, 0.3 * 0.01
    assert res.series["n_contacts"].iloc[-1] == 0
    assert abs(res.series["kinetic_energy"].iloc[-1] / (0.5 * kn * un**2) - 1) < 1e-3


def test_initial_overlap_beyond_the_monitor_limit_stops_at_step_1(tmp_path):
    _, res = run_case(tmp_path, overlapping(0.6))
    assert res.status == "unstable"
    assert res.attrs["message"] == "step 1: contact 0-1 overlaps by 0.6 of the smaller radius (limit 0.5)"


def test_initial_overlap_not_allowed_is_a_case_error():
    from demval.case import Case

    with pytest.raises(CaseError, match=r"overlap.*allow_initial_overlap"):
        Case.from_dict(overlapping(0.3, allow=False), "scene.toml")


# --- a body far outside the box ----------------------------------------------------------------------
def test_body_far_outside_the_box(tmp_path):
    """A free sphere 1 km away changes nothing for the impact near the origin (bit for bit) and flies
    straight (x = x0 + v t exactly); the collider copes with the 1e5 x larger domain."""
    near = [sphere((0.0, 0.0, 0.010001), 0.01, velocity=(0.0, 0.0, -1.0)), box((0, 0, -0.01), (0.1, 0.1, 0.01))]
    far = sphere((1000.0, 0.0, 0.0), 0.01, velocity=(1.0, 0.0, 0.0))
    kw = dict(materials={"m": material(young=1e9)}, numerics=dict(dt=1e-6), run=dict(steps=600, record_every=600))
    _, alone = run_case(tmp_path, case_dict(near, **kw), "alone")
    _, both = run_case(tmp_path, case_dict(near + [far], **kw), "both")
    assert alone.status == both.status == "ok"
    np.testing.assert_array_equal(both.final["bodies"]["pos"][:2], alone.final["bodies"]["pos"])
    np.testing.assert_array_equal(both.final["bodies"]["vel"][:2], alone.final["bodies"]["vel"])
    assert both.final["bodies"]["pos"][2, 0] == pytest.approx(1000.0 + 600 * 1e-6, abs=1e-10)  # 600 roundings of 1000 + 1e-6


# --- zero and huge gravity -----------------------------------------------------------------------------
def resting(g, young, damping=0.3, steps=4000):
    R = 0.01
    bodies = [sphere((0, 0, R), R), box((0, 0, -0.01), (0.1, 0.1, 0.01))]
    return case_dict(bodies, materials={"m": material(young=young)},
                     numerics=dict(dt_factor=0.1, damping=damping, gravity=[0.0, 0.0, -g]),
                     run=dict(steps=steps, record_every=100))


def test_zero_gravity_keeps_a_touching_sphere_at_rest(tmp_path):
    _, res = run_case(tmp_path, resting(0.0, 1e7, steps=500))
    assert res.status == "ok"
    assert np.all(res.final["bodies"]["vel"] == 0.0) and res.final["bodies"]["pos"][0, 2] == 0.01


def test_huge_gravity_on_a_stiff_sphere_settles_at_m_g_over_kn(tmp_path):
    """g = 1e4 m/s^2 (1000 g), E = 1e11: the damped sphere settles at un = m g / kn to 1e-4."""
    g, E, R = 1e4, 1e11, 0.01
    _, res = run_case(tmp_path, resting(g, E))
    assert res.status == "ok"
    m = 4 / 3 * math.pi * R**3 * 2500.0
    un = R - res.final["bodies"]["pos"][0, 2]
    assert abs(un / (m * g / (E * R)) - 1) < 1e-4


def test_huge_gravity_on_a_soft_sphere_is_stopped_with_the_overlap(tmp_path):
    """g = 1e5 m/s^2 on E = 1e7: m g / kn = 1.05 R, the floor cannot hold it: unstable, naming the
    sphere-box contact and the overlap fraction."""
    _, res = run_case(tmp_path, resting(1e5, 1e7))
    assert res.status == "unstable"
    msg = res.attrs["message"]
    assert "contact 1-0 overlaps by" in msg or "contact 0-1 overlaps by" in msg
    assert "of the smaller radius (limit 0.5)" in msg


# --- zero friction ---------------------------------------------------------------------------------------
def test_zero_friction_slides_at_g_sin(tmp_path):
    case, res = bundled(tmp_path, "incline-rolling", ["materials.rubberlike.friction_deg=0.0", "run.duration=0.05"])
    (name, err), = incline_errors(case, res).items()
    assert "sliding" in name and err < 1e-3
    assert np.abs(res.final["bodies"]["angvel"][0]).max() < 1e-12  # no friction, no spin (rounding only)
