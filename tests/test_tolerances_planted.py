"""Every analytic tolerance of the report (validation.tolerances.ANALYTIC) passes refdem's run of a
case that poses its problem and fails the same run with a planted bug (tests/planted.py): none is
too loose to catch anything, none too tight for the right answer."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import validation.tolerances as tolerances
from demval.case import load_case
from demval.engines import run_engine
from demval.resolve import resolve
from demval.results import read_results
from planted import plant
from validation import analytic_hertz
from validation.analytic import reference_for
from validation.tolerances import ANALYTIC

CASES = Path(__file__).parent / "analytic_cases"
#: analytic problem -> (case, overrides, planted bug it must catch)
PROBLEMS = {
    "head-on impact": ("impact-head-on", [], "kn_x1.1"),
    "oblique impact in gross sliding": ("oblique-box-sliding", [], "friction_plus_2deg"),
    "oblique impact in the stick regime": (CASES / "oblique-box-sticking.toml", [], "ks_x1.1"),
    "sphere on an incline": ("incline-rolling", [], "inertia_half"),
    "sphere on an incline with rolling resistance": ("incline-rolling-resistance", ["run.duration=0.03"], "roll_cap_half"),
    "hertz head-on impact": ("hertz-head-on", ["contact.restitution=0.5"], "hertz_damping_half_power"),
    "hertz wall impact": ("hertz-wall-restitution", [], "hertz_reduced_mass_fixed"),
    "hertz oblique impact": ("hertz-oblique", [], "hertz_friction_plus_2deg"),
}


def worst_error(tmp_path, name, overrides, expected_problem):
    case = load_case(name, overrides)
    problem, errors = reference_for(case) if case.contact.model == "linear" else analytic_hertz.reference_for(case)
    assert problem == expected_problem
    res = read_results(run_engine("ref", resolve(case), tmp_path, progress=False))
    return max(errors(case, res).values())


def test_every_tolerance_has_a_problem():
    assert set(PROBLEMS) == set(ANALYTIC)


def test_no_tolerance_is_defined_twice():
    """A dict literal with a repeated key silently keeps the last value."""
    tree = ast.parse(Path(tolerances.__file__).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            keys = [k.value for k in node.keys if isinstance(k, ast.Constant)]
            assert len(keys) == len(set(keys)), keys


@pytest.mark.parametrize("problem", PROBLEMS)
def test_tolerance_passes_the_right_law_and_fails_a_planted_bug(tmp_path, monkeypatch, problem):
    name, overrides, bug = PROBLEMS[problem]
    limit = ANALYTIC[problem].value
    assert worst_error(tmp_path / "right", name, overrides, problem) <= limit
    plant(monkeypatch, bug)
    assert worst_error(tmp_path / "planted", name, overrides, problem) > 5 * limit
