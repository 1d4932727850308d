"""Each tolerance of validation/tolerances.py catches a planted bug of refdem (tests/planted.py).

refdem reruns a case of the small report (tests/report_fixture.py) with the bug, from the same
packing, and is compared with the report's YADE file by the report's own comparison: the clean run
passed (test_report.py), the planted one must fail. The ensemble rule is shown on synthetic
ensembles in tests/test_ensemble.py.
"""
from __future__ import annotations

import shutil

import pytest

from demval.case import load_case
from demval.engines import run_engine
from demval.runs import resolve_case
from demval.results import read_results
from planted import plant
from report_fixture import small_plan, small_report
from validation import compare
from validation import tolerances as tol

if shutil.which("yade") is None:
    pytest.skip("yade is not installed (apt-get install -y yade)", allow_module_level=True)
pytestmark = pytest.mark.yade


def rerun(label: str, bug: str, monkeypatch, tmp_path):
    """(case, refdem results with ``bug``, the report's YADE results) of the small report's ``label``."""
    out = small_report()
    p = {x.title: x for x in small_plan()}[label]
    case = load_case(p.name, list(p.overrides))
    seed_dir = out / "runs" / label / f"seed-{case.seed}"
    resolved = resolve_case(case, seed_dir, progress=False)  # the report's packing, made without the bug
    plant(monkeypatch, bug)
    ref = read_results(run_engine("ref", resolved, tmp_path, progress=False))
    yade = read_results(seed_dir / case.name / "yade.h5")
    return case, ref, yade


def failing(checks):
    return [c for c in checks if c.passed is False]


def test_exact_tolerance_catches_ks_x1_1(monkeypatch, tmp_path):
    _, ref, yade = rerun("incline-sliding", "ks_x1.1", monkeypatch, tmp_path)
    bad = failing(compare.exact(ref, yade))
    assert bad and max(c.value for c in bad) > 1e3 * tol.EXACT.value


def test_analytic_tolerance_catches_friction_plus_2_degrees(monkeypatch, tmp_path):
    case, ref, _ = rerun("oblique-box-sliding", "friction_plus_2deg", monkeypatch, tmp_path)
    (c,) = compare.analytic(case, {"ref": ref})
    assert c.passed is False and c.value > 10 * c.tolerance


def test_analytic_tolerance_of_the_incline_catches_friction_plus_2_degrees(monkeypatch, tmp_path):
    case, ref, _ = rerun("incline-sliding", "friction_plus_2deg", monkeypatch, tmp_path)
    (c,) = compare.analytic(case, {"ref": ref})
    assert c.passed is False and c.value > 10 * c.tolerance  # measured 7e-2


def test_analytic_tolerance_catches_the_damping_sign_flipped(monkeypatch, tmp_path):
    case, ref, _ = rerun("impact-damped", "damping_sign_flipped", monkeypatch, tmp_path)
    (c,) = compare.analytic(case, {"ref": ref})
    assert c.passed is False


LAB = {p.title: p for p in small_plan() if p.title.endswith("-tiny")}


@pytest.mark.parametrize("label", sorted(LAB))
def test_window_tolerance_catches_ks_x1_1(label, monkeypatch, tmp_path):
    case, ref, yade = rerun(label, "ks_x1.1", monkeypatch, tmp_path)
    bad = failing(compare.window(ref, yade, case.kind))
    assert bad and max(c.value for c in bad) > 10 * tol.WINDOW.value  # measured: 8e-5 (biaxial), >1e-4 (triaxial)
