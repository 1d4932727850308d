"""refdem's Hertz–Mindlin law against closed forms (validation/analytic_hertz.py), bundled cases.

Every limit (validation.tolerances.HERTZ_ANALYTIC) is paired with a planted bug
(tests/planted.py, ``HERTZ_BUGS``) that the same check rejects by far.
"""
from __future__ import annotations

import numpy as np
import pytest

from planted import plant
from validation import analytic_hertz as ah
from validation.energy import centred_balance
from validation.tolerances import HERTZ_ANALYTIC as LIMIT


def _undamped_ok(errors):
    for key in ("peak_overlap", "duration", "peak_force"):
        assert errors[key] <= LIMIT[key], errors
    assert errors["restitution"] <= LIMIT["restitution_undamped"], errors


def test_head_on_closed_forms(ref_runner):
    case, res = ref_runner("hertz-head-on")
    assert ah.reference_for(case)[0] == "hertz head-on impact"
    _undamped_ok(ah.head_on_errors(case, res))


def test_duration_constant_is_the_beta_function():
    # 2 int_0^1 (1 - x^(5/2))^(-1/2) dx, by quadrature (the singular end handled by x = 1 - s^2)
    s = np.linspace(0.0, 1.0, 200001)
    x = 1.0 - s**2
    f = np.where(s > 0, 2.0 * s / np.sqrt(np.maximum(1.0 - x**2.5, 1e-300)), 2.0 / np.sqrt(2.5))
    assert abs(2.0 * np.trapezoid(f, s) - ah.HERTZ_DURATION) < 1e-8
    assert abs(ah.HERTZ_DURATION - 2.94328) < 1e-5


@pytest.mark.parametrize("e", [0.9, 0.5, 0.2])
def test_restitution_sphere_sphere(ref_runner, e):
    case, res = ref_runner("hertz-head-on", [f"contact.restitution={e}"])
    errors = ah.head_on_errors(case, res)
    assert set(errors) == {"restitution"} and errors["restitution"] <= LIMIT["restitution_damped"], errors


def test_restitution_against_a_fixed_plate(ref_runner):
    case, res = ref_runner("hertz-wall-restitution")
    assert ah.reference_for(case)[0] == "hertz wall impact"
    errors = ah.wall_errors(case, res)
    assert errors["restitution"] <= LIMIT["restitution_damped"], errors


def test_wall_closed_forms_with_half_radius(ref_runner):
    case, res = ref_runner("hertz-wall-restitution", ["contact.restitution=1.0"])
    _undamped_ok(ah.wall_errors(case, res))


def test_oblique_gross_sliding_and_elastic_normal(ref_runner):
    case, res = ref_runner("hertz-oblique")
    errors = ah.oblique_errors(case, res)
    assert {"tangential_45deg", "tangential_60deg", "tangential_80deg"} <= set(errors)
    for key, value in errors.items():
        assert value <= LIMIT[key.split("_")[0]], (key, errors)
    rows = ah.oblique_rebounds(case, res)
    assert [r["sliding"] for r in rows] == [False, False, True, True, True]
    # below the sliding threshold the contact sticks for part of the impact: less tangential speed lost
    # than gross sliding would take away, and a spin below its 5/2 mu (1 + e) limit
    assert rows[0]["tangential"] > 1.0 - 0.2 / np.tan(np.radians(10.0))
    assert rows[0]["spin"] < 0.5


BALANCE_UNDAMPED = 1e-5  # time-centred kinetic energy + 2/5 kno un^2.5: measured 6.8e-7 at dt = t_c/1830
BALANCE_DAMPED = 2e-3  # the viscous work is booked with the mid-step velocity (YADE's formula): measured 4.1e-4


def test_energy_balance_with_viscous_dissipation(ref_runner):
    case, res = ref_runner("hertz-head-on")
    assert np.max(np.abs(centred_balance(res, case.numerics.gravity)["error"])) <= BALANCE_UNDAMPED
    case, res = ref_runner("hertz-head-on", ["contact.restitution=0.5"])
    assert np.max(np.abs(centred_balance(res, case.numerics.gravity)["error"])) <= BALANCE_DAMPED
    viscous = np.asarray(res.series["viscous_dissipation"])
    assert viscous[-1] > 0.7 * np.asarray(res.series["kinetic_energy"])[0]  # 1 - e^2 = 0.75 of it


def test_linear_spring_energy_breaks_the_balance(ref_runner, monkeypatch):
    plant(monkeypatch, "hertz_energy_linear_spring")
    case, res = ref_runner("hertz-head-on")
    assert np.max(np.abs(centred_balance(res, case.numerics.gravity)["error"])) > 100 * BALANCE_UNDAMPED


def test_mindlin_stiffness_of_unequal_materials():
    """kso and kno of a new contact against (A1), (A4): an aluminium sphere on a steel one."""
    from demval.case import Case
    from demval.resolve import resolve
    from refdem.run import make_simulation

    case = Case.from_dict(dict(
        name="two-materials", kind="dynamics", contact={"model": "hertz_mindlin"},
        materials={"al": dict(young=7e10, poisson=0.3, friction_deg=10.0, density=2700.0),
                   "steel": dict(young=2e11, poisson=0.2, friction_deg=20.0, density=7800.0)},
        bodies=[dict(shape="sphere", center=[0, 0, 0], radius=0.01, material="al"),
                dict(shape="sphere", center=[0.0249, 0, 0], radius=0.015, material="steel")],
        numerics=dict(dt=1e-9), run=dict(steps=1, allow_initial_overlap=True)))
    sim = make_simulation(resolve(case))
    sim.step()
    h = sim.scene.contacts["sphere_sphere"].history
    assert abs(h["kso"][0] / ah.mindlin_kso(7e10, 0.3, 2e11, 0.2, 0.01, 0.015) - 1) < 1e-14
    assert abs(h["kno"][0] / ah.hertz_kno(7e10, 0.3, 2e11, 0.2, 0.01, 0.015) - 1) < 1e-14
    assert abs(h["ks"][0] / (h["kso"][0] * np.sqrt(1e-4)) - 1) < 1e-12  # tangent ks at un = 0.1 mm


# --- planted bugs ------------------------------------------------------------------------------------
def test_kso_with_one_minus_nu_is_caught(monkeypatch):
    plant(monkeypatch, "hertz_kso_one_minus_nu")
    with pytest.raises(AssertionError):
        test_mindlin_stiffness_of_unequal_materials()


def test_damping_growing_as_square_root_is_caught(ref_runner, monkeypatch):
    plant(monkeypatch, "hertz_damping_half_power")
    for e in (0.9, 0.2):
        case, res = ref_runner("hertz-head-on", [f"contact.restitution={e}"])
        assert ah.head_on_errors(case, res)["restitution"] > 10 * LIMIT["restitution_damped"], e


def test_reduced_mass_against_a_fixed_body_is_caught(ref_runner, monkeypatch):
    plant(monkeypatch, "hertz_reduced_mass_fixed")
    case, res = ref_runner("hertz-wall-restitution")
    assert ah.wall_errors(case, res)["restitution"] > 10 * LIMIT["restitution_damped"]


def test_full_radius_on_a_wall_is_caught(ref_runner, monkeypatch):
    plant(monkeypatch, "hertz_wall_radius_r")
    case, res = ref_runner("hertz-wall-restitution", ["contact.restitution=1.0"])
    errors = ah.wall_errors(case, res)
    assert errors["peak_overlap"] > 1e4 * LIMIT["peak_overlap"] and errors["duration"] > 1e4 * LIMIT["duration"]


def test_report_judges_hertz_cases_by_their_own_closed_forms(ref_runner):
    """validation.compare.analytic picks validation.analytic_hertz for a Hertz–Mindlin case (the linear
    closed forms would judge a Hertz impact wrong) and its tolerance (validation.tolerances.ANALYTIC)."""
    from validation import compare

    case, res = ref_runner("hertz-wall-restitution")
    (check,) = compare.analytic(case, {"ref": res})
    assert check.name == "hertz wall impact (ref)" and check.passed, check
