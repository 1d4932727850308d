"""The tangential law against closed forms, through the whole pipeline on both engines.

Each case file (tests/analytic_cases/) is loaded by demval, resolved once and run on refdem and on
YADE (tests marked ``yade``); each answer is derived in :mod:`validation.analytic` from the case
file's own numbers (E, Ks/Kn, radii), never from what an engine was given, so a bug in the shared
case -> engine translation (demval/resolve.py) is caught on both engines. Each check is paired
with planted bugs (tests/planted.py) it must reject; ``resolve_ks_ratio_x1.1`` is planted in the
shared translation, so it reaches YADE too.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from demval.case import load_case
from demval.engines import run_engine
from demval.resolve import resolve
from demval.results import read_results
from planted import plant
from validation.analytic import (contact_stiffness, oblique_stick_errors, planar_shear_errors, reference_for,
                                 rotating_pair_errors)
from validation.tolerances import ANALYTIC

CASES = Path(__file__).parent / "analytic_cases"
ENGINES = ["ref", pytest.param("yade", marks=pytest.mark.yade)]


def run(tmp_path, engine: str, name: str, overrides=()):
    """Load tests/analytic_cases/<name>.toml (with ``--set`` overrides), resolve, run, read."""
    case = load_case(CASES / f"{name}.toml", list(overrides))
    res = read_results(run_engine(engine, resolve(case), tmp_path / engine, progress=False))
    assert res.status == "ok", res.message
    return case, res


# --- oblique impact in the stick regime ----------------------------------------------------------
STICK = ANALYTIC["oblique impact in the stick regime"].value
#: omega_t / omega_n = 1, 2, 3 (Ks/Kn = 2 r^2 / 7); at r = 3 the contact sticks only while
#: v_t <= mu v_n / kappa = 0.22 m/s (validation.analytic.oblique_stick_rebound)
RATIOS = {
    "2/7": ["materials.glass.stiffness_ratio=0.2857142857142857"],
    "8/7": ["materials.glass.stiffness_ratio=1.1428571428571428"],
    "18/7": ["materials.glass.stiffness_ratio=2.5714285714285716", "bodies[0].velocity=[0.2, 0.0, -1.0]"],
}


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("ratio", RATIOS)
def test_oblique_impact_in_the_stick_regime(tmp_path, engine, ratio):
    case, res = run(tmp_path, engine, "oblique-box-sticking", RATIOS[ratio])
    assert reference_for(case)[0] == "oblique impact in the stick regime"
    errors = oblique_stick_errors(case, res)
    assert max(errors.values()) <= STICK, errors


@pytest.mark.parametrize("engine, bug", [("ref", "ks_x1.1"), ("ref", "compiled_ks_x1.1"), ("ref", "resolve_ks_ratio_x1.1"),
                                         pytest.param("yade", "resolve_ks_ratio_x1.1", marks=pytest.mark.yade)])
@pytest.mark.parametrize("ratio", ["2/7", "8/7"])
def test_oblique_stick_catches_a_wrong_shear_stiffness(tmp_path, monkeypatch, engine, bug, ratio):
    """Measured (refdem, both bugs alike): ks x 1.1 moves v_t' by 5.8e-3 of v_t and the spin by
    6.5e-3 v_t/R at 2/7, v_t' by 6.6e-3 and the spin by 1.6e-2 v_t/R at 8/7 (tolerance 1e-3)."""
    plant(monkeypatch, bug)
    case, res = run(tmp_path, engine, "oblique-box-sticking", RATIOS[ratio])
    errors = oblique_stick_errors(case, res)
    assert max(errors["tangential"], errors["spin"]) > 5 * STICK, errors


def test_stick_reference_refuses_what_it_cannot_answer():
    """A non-integer omega_t/omega_n (the contact slips as un returns to 0) and a stick limit
    exceeded both have no closed form: reference_for gives none rather than a wrong one."""
    assert reference_for(load_case(CASES / "oblique-box-sticking.toml", ["materials.glass.stiffness_ratio=0.25"])) is None
    assert reference_for(load_case(CASES / "oblique-box-sticking.toml", ["bodies[0].velocity=[2.1, 0.0, -1.0]"])) is None
    assert reference_for(load_case("oblique-box-sliding"))[0] == "oblique impact in gross sliding"


# --- objectivity: the shear force turns with a turning pair --------------------------------------
#: measured 3.0e-6 on both engines: YADE's rotation of the stored force is first order and not
#: re-normalised, |Fs| grows by ~phi dphi/2 over the run
OBJECTIVITY = 1e-5


@pytest.mark.parametrize("engine", ENGINES)
def test_shear_force_turns_with_the_pair(tmp_path, engine):
    case, res = run(tmp_path, engine, "rotating-pair")
    errors = rotating_pair_errors(case, res)
    assert max(errors.values()) <= OBJECTIVITY, errors


@pytest.mark.parametrize("bug", ["shear_rotation_flipped", "no_shear_rotation", "no_ratcheting_correction",
                                 "ks_x1.1", "resolve_ks_ratio_x1.1"])
def test_objectivity_catches(tmp_path, monkeypatch, bug):
    """Measured (refdem): the flipped rotation puts 0.21 of the normal force's scale along n, no
    rotation 0.10; alpha = 1 changes the shear force by 8.6e-3, ks x 1.1 by 0.1."""
    plant(monkeypatch, bug)
    case, res = run(tmp_path, "ref", "rotating-pair")
    errors = rotating_pair_errors(case, res)
    assert max(errors.values()) > 100 * OBJECTIVITY, errors


# --- contact stiffnesses of unequal materials and radii ------------------------------------------
#: hand-derived from tests/analytic_cases/stiffness-unequal.toml (harmonic means, yade-formulas §2.1):
#:   glass-steel spheres: E R = 4.8e10 * 0.01 = 4.8e8, 7e10 * 0.006 = 4.2e8
#:     kn = 2 * 4.8e8 * 4.2e8 / 9.0e8 = 4.48e8;  ks = 2 * 1.2e8 * 1.26e8 / 2.46e8 = 1.2292682926829268e8
#:   soft box - glass sphere, the sphere's radius on both sides: E R = 5e6, 4.8e8
#:     kn = 2 * 5e6 * 4.8e8 / 4.85e8 = 9.896907216494846e6;  ks = 2 * 2e6 * 1.2e8 / 1.22e8 = 3.934426229508197e6
HAND_DERIVED = {
    ("sphere_sphere", 0, 1): (4.48e8, 1.2292682926829268e8, np.tan(np.radians(12.0))),
    ("box_sphere", 2, 0): (9.896907216494846e6, 3.934426229508197e6, np.tan(np.radians(25.0))),
}


def created_contacts(res) -> dict:
    """(kind, id1, id2) -> (kn, ks, tan_phi) of the live contacts in a results file."""
    c = res.final["contacts"]
    kinds = [k.decode() if isinstance(k, bytes) else str(k) for k in c["kind"]]
    return {(kind, int(i), int(j)): (float(kn), float(ks), float(tp))
            for kind, i, j, kn, ks, tp in zip(kinds, c["id1"], c["id2"], c["kn"], c["ks"], c["tan_phi"])}


def test_hand_derived_numbers_are_the_material_blocks_means():
    case = load_case(CASES / "stiffness-unequal.toml")
    for (_, i, j), expected in HAND_DERIVED.items():
        np.testing.assert_allclose(contact_stiffness(case, i, j), expected, rtol=1e-15)


@pytest.mark.parametrize("engine", ENGINES)
def test_created_contacts_have_the_material_blocks_stiffness(tmp_path, engine):
    _, res = run(tmp_path, engine, "stiffness-unequal")
    got = created_contacts(res)
    assert set(got) == set(HAND_DERIVED)
    for key, expected in HAND_DERIVED.items():
        np.testing.assert_allclose(got[key], expected, rtol=1e-12, err_msg=str(key))


@pytest.mark.parametrize("engine, bug", [("ref", "kn_arithmetic"), ("ref", "ks_x1.1"), ("ref", "kn_x1.1"),
                                         ("ref", "friction_plus_2deg"), ("ref", "resolve_ks_ratio_x1.1"),
                                         pytest.param("yade", "resolve_ks_ratio_x1.1", marks=pytest.mark.yade)])
def test_contact_stiffness_check_catches(tmp_path, monkeypatch, engine, bug):
    """The arithmetic mean moves the sphere pair's kn by 0.45 %, the box contact's by x 24."""
    plant(monkeypatch, bug)
    _, res = run(tmp_path, engine, "stiffness-unequal")
    got = created_contacts(res)
    worst = max(np.max(np.abs(np.divide(got[key], expected) - 1)) for key, expected in HAND_DERIVED.items())
    assert worst > 1e-3


# --- time = step x dt --------------------------------------------------------------------------
#: a short run recorded every 7 steps and at its last (50th) step
TIME_OVERRIDES = ["run.steps=50", "run.record_every=7"]


def assert_time_is_step_times_dt(case, res):
    step = res.series["step"].to_numpy()
    assert step[0] == 0 and step[-1] == 50 and len(step) == 9
    np.testing.assert_allclose(res.series["time"].to_numpy(), step * case.numerics.dt, rtol=1e-12, atol=0)
    np.testing.assert_allclose(res.series["dt"].to_numpy()[1:], case.numerics.dt, rtol=1e-15)
    assert float(res.final["time"]) == pytest.approx(50 * case.numerics.dt, rel=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_time_is_step_times_dt(tmp_path, engine):
    case, res = run(tmp_path, engine, "oblique-box-sticking", TIME_OVERRIDES)
    assert_time_is_step_times_dt(case, res)


@pytest.mark.yade
def test_time_series_equal_between_engines(tmp_path):
    case = load_case(CASES / "oblique-box-sticking.toml", TIME_OVERRIDES)
    resolved = resolve(case)
    ref, yade = (read_results(run_engine(e, resolved, tmp_path, progress=False)) for e in ("ref", "yade"))
    assert (ref.series["step"].to_numpy() == yade.series["step"].to_numpy()).all()
    np.testing.assert_allclose(ref.series["time"].to_numpy(), yade.series["time"].to_numpy(), rtol=1e-14, atol=0)


def test_time_check_catches_a_one_step_shift(tmp_path, monkeypatch):
    plant(monkeypatch, "time_one_dt_ahead")
    case, res = run(tmp_path, "ref", "oblique-box-sticking", TIME_OVERRIDES)
    with pytest.raises(AssertionError):
        assert_time_is_step_times_dt(case, res)


# --- small-amplitude cyclic shear: no ratcheting --------------------------------------------------
#: measured 1e-6 of the shear amplitude on both engines after 9.6 loops (10 000 steps)
RATCHETING = 1e-4


@pytest.mark.parametrize("engine", ENGINES)
def test_cyclic_shear_does_not_ratchet(tmp_path, engine):
    case, res = run(tmp_path, engine, "cyclic-shear")
    errors = planar_shear_errors(case, res)
    assert set(errors) == {"0-1", "1-2"}
    assert max(errors.values()) <= RATCHETING, errors


def test_cyclic_shear_catches_ratcheting(tmp_path, monkeypatch):
    """Without the anti-ratcheting factor the loops leave a shear displacement that grows with
    their number (measured, worst contact: 5.2e-3 of the amplitude after 5 000 steps, 9.9e-3
    after 10 000)."""
    plant(monkeypatch, "no_ratcheting_correction")
    worst = [max(planar_shear_errors(*run(tmp_path / str(steps), "ref", "cyclic-shear", [f"run.steps={steps}"])).values())
             for steps in (5000, 10000)]
    assert worst[0] > 10 * RATCHETING and worst[1] > 1.5 * worst[0], worst


@pytest.mark.yade
def test_time_equality_between_engines_catches_a_one_step_shift(tmp_path, monkeypatch):
    plant(monkeypatch, "time_one_dt_ahead")
    case = load_case(CASES / "oblique-box-sticking.toml", TIME_OVERRIDES)
    resolved = resolve(case)
    ref, yade = (read_results(run_engine(e, resolved, tmp_path, progress=False)) for e in ("ref", "yade"))
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(ref.series["time"].to_numpy(), yade.series["time"].to_numpy(), rtol=1e-14, atol=0)
