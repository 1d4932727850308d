"""refdem against closed-form solutions of elementary contact problems (bundled cases).

Every test is paired with a planted bug (``planted.plant``) that the same check must reject, so
the tolerances are shown to be tight enough to matter.
"""
from __future__ import annotations

import numpy as np
import pytest

from planted import plant
from validation import analytic
from validation.energy import centred_balance


from validation.analytic import head_on_errors, incline_errors, oblique_errors, reference_for


HEAD_ON_TOL = 1e-4  # dt = t_c/1000: duration and overlap are O(dt^2) accurate, e = 1 to O(dt^2)


def test_head_on_impact(ref_runner):
    case, res = ref_runner("impact-head-on")
    assert res.status == "ok"
    errors = head_on_errors(case, res)
    assert max(errors.values()) <= HEAD_ON_TOL, errors


def test_head_on_impact_catches_wrong_kn(ref_runner, monkeypatch):
    plant(monkeypatch, "kn_x1.1")
    case, res = ref_runner("impact-head-on")
    errors = head_on_errors(case, res)
    assert errors["duration"] > 10 * HEAD_ON_TOL and errors["peak_overlap"] > 10 * HEAD_ON_TOL


DAMPED_TOL = 2e-3  # the damping sign switches at a step boundary: O(dt/t_c) = 1e-3 per switch


def test_damped_impact_restitution(ref_runner):
    case, res = ref_runner("impact-damped")
    assert case.numerics.damping > 0
    errors = head_on_errors(case, res)
    assert max(errors.values()) <= DAMPED_TOL, errors


def test_damped_impact_catches_flipped_damping_sign(ref_runner, monkeypatch):
    plant(monkeypatch, "damping_sign_flipped")
    case, res = ref_runner("impact-damped")
    assert head_on_errors(case, res)["restitution"] > 10 * DAMPED_TOL


OBLIQUE_TOL = 1e-3  # torque arm R - un/2 vs R: un/R ~ 5e-4 at the peak


def test_oblique_impact_in_gross_sliding(ref_runner):
    case, res = ref_runner("oblique-box-sliding")
    errors = oblique_errors(case, res)
    assert max(errors.values()) <= OBLIQUE_TOL, errors


def test_oblique_impact_catches_friction_off_by_2_degrees(ref_runner, monkeypatch):
    plant(monkeypatch, "friction_plus_2deg")
    case, res = ref_runner("oblique-box-sliding")
    errors = oblique_errors(case, res)
    assert errors["tangential"] > 5 * OBLIQUE_TOL and errors["spin"] > 5 * OBLIQUE_TOL


def incline_error(case, res):
    (name, err), = incline_errors(case, res).items()
    return err, name.split("(")[1].rstrip(")")


INCLINE_TOL = 1e-3


@pytest.mark.parametrize("name, regime", [("incline-rolling", "rolling"), ("incline-sliding", "sliding")])
def test_sphere_on_incline(ref_runner, name, regime):
    case, res = ref_runner(name)
    err, got_regime = incline_error(case, res)
    assert got_regime == regime
    assert err <= INCLINE_TOL, err


def test_rolling_catches_wrong_inertia(ref_runner, monkeypatch):
    plant(monkeypatch, "inertia_half")
    case, res = ref_runner("incline-rolling")
    assert incline_error(case, res)[0] > 10 * INCLINE_TOL


# Leapfrog conserves 1/2 m v_{k-1/2}.v_{k+1/2} + 1/2 kn un_k^2 exactly for a linear spring; what
# is left is the error of contact onset and release, O((omega dt)^2): 2.2e-6 at dt = t_c/1038,
# so this check runs at dt = t_c/3460.
CONSERVATION_OVERRIDES = ["numerics.dt=3e-9", "run.steps=4300"]


def test_undamped_frictionless_energy_conserved(ref_runner):
    case, res = ref_runner("impact-head-on", CONSERVATION_OVERRIDES)
    bal = centred_balance(res, case.numerics.gravity)
    assert np.max(np.abs(bal["error"])) <= 1e-6


def test_energy_conservation_catches_wrong_kn_at_creation(ref_runner, monkeypatch):
    """Stiffness changed after the contact has loaded (planted): energy is no longer conserved."""
    import refdem.laws.cundall_strack as law

    original = law.CundallStrack.__call__

    def drifting(self, scene, table, geom):
        table.history["kn"][table.real] *= 1.0 + 1e-4
        return original(self, scene, table, geom)

    monkeypatch.setattr(law.CundallStrack, "__call__", drifting)
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")  # planted in the NumPy law, so run that path
    case, res = ref_runner("impact-head-on", CONSERVATION_OVERRIDES)
    bal = centred_balance(res, case.numerics.gravity)
    assert np.max(np.abs(bal["error"])) > 10 * 1e-6


BALANCE_TOL = 1e-4


@pytest.mark.parametrize("name", ["incline-sliding", "oblique-box-sliding"])
def test_energy_bookkeeping_closes_with_friction_and_damping(ref_runner, name):
    case, res = ref_runner(name, ["numerics.damping=0.1", "run.record_every=1"])
    assert res.series["friction_dissipation"].iloc[-1] > 0
    assert res.series["damping_dissipation"].iloc[-1] > 0
    bal = centred_balance(res, case.numerics.gravity)
    assert np.max(np.abs(bal["error"])) <= BALANCE_TOL


@pytest.mark.parametrize("term", ["friction_dissipation", "damping_dissipation"])
def test_energy_bookkeeping_catches_a_missing_term(ref_runner, term):
    """The same balance with one dissipation term left out (as a bookkeeping bug would) fails."""
    case, res = ref_runner("oblique-box-sliding", ["numerics.damping=0.1", "run.record_every=1"])
    res.series[term] = 0.0
    bal = centred_balance(res, case.numerics.gravity)
    assert np.max(np.abs(bal["error"])) > 10 * BALANCE_TOL


@pytest.mark.parametrize(
    "name, reference",
    [("impact-head-on", "head-on impact"), ("impact-damped", "head-on impact"),
     ("oblique-box-sliding", "oblique impact in gross sliding"), ("incline-rolling", "sphere on an incline"),
     ("incline-sliding", "sphere on an incline")],
)
def test_bundled_cases_are_recognised(name, reference):
    from demval.case import load_case

    assert reference_for(load_case(name))[0] == reference
