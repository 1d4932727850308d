"""Regression baselines: a rerun reproduces its baseline, a planted bug drifts, bad states are told."""
from __future__ import annotations

import json

import pytest

from demval.case import load_case
from planted import plant
from validation import baseline as B
from validation import tolerances as tol

ENTRY = (B.Entry("impact-damped", "impact-damped"),)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    d = tmp_path_factory.mktemp("baselines")
    B.update_baselines(directory=d, entries=ENTRY, engines=("ref",), jobs=1, progress=False)
    return d


def test_a_rerun_reproduces_its_baseline(written):
    base = json.loads((written / "impact-damped.json").read_text())
    assert base["format"] == B.FORMAT and base["tolerance"] == tol.BASELINE.value
    assert {"body0.vel_x", "body1.vel_x", "kinetic_energy_end", "max_contacts"} <= set(base["engines"]["ref"]["metrics"])
    drifts, rows = B.check(directory=written, entries=ENTRY, engines=("ref",), jobs=1, progress=False)
    assert drifts == [] and rows["impact-damped"]["engines"]["ref"]["status"] == "ok"


def test_a_planted_bug_drifts(written, monkeypatch):
    plant(monkeypatch, "damping_sign_flipped")
    drifts, _ = B.check(directory=written, entries=ENTRY, engines=("ref",), jobs=1, progress=False)
    names = {d.metric for d in drifts}
    assert "body0.vel_x" in names and "kinetic_energy_end" in names
    table = B.drift_table(drifts)
    assert "impact-damped" in table and "body0.vel_x" in table
    d = next(d for d in drifts if d.metric == "body0.vel_x")
    assert abs(d.now - d.baseline) > 100 * d.tolerance


def test_missing_baseline_and_changed_case_are_reported(tmp_path, written):
    rows = {"impact-damped": {"case_sha256": "0" * 64, "engines": {}}}
    (tmp_path / "impact-damped.json").write_text((written / "impact-damped.json").read_text())
    (changed,) = B.compare_to_baselines(rows, tmp_path)
    assert changed.metric == "case" and not changed.fatal  # told; the metrics decide
    assert "no baseline" in B.compare_to_baselines(rows, tmp_path / "none")[0].note


def test_check_command_exits_1_on_drift(monkeypatch, capsys):
    rows = {"x": {"engines": {"ref": {"metrics": {"a": {}}}}}}
    monkeypatch.setattr(B, "check", lambda *a, **k: ([B.Drift("x", "ref", "a", 1.0, 2.0, 1e-6)], rows))
    assert B.check_command("fast", progress=False) == 1
    assert "x" in capsys.readouterr().err
    monkeypatch.setattr(B, "check", lambda *a, **k: ([], rows))
    assert B.check_command("fast", progress=False) == 0


def test_the_committed_baselines_cover_the_fast_subset_of_the_current_cases():
    for e in B.subset("fast"):
        path = B.BASELINE_DIR / f"{e.label}.json"
        assert path.exists(), f"{path} missing: run demval baseline update"
        base = json.loads(path.read_text())
        load_case(e.case, list(e.overrides))  # the entry's overrides are still valid
        assert set(base["engines"]) == {"ref", "yade"} and base["overrides"] == list(e.overrides)
