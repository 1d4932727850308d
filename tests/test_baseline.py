"""Regression baselines: a rerun reproduces its baseline, a planted bug drifts, bad states are told."""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from demval.case import load_case
from planted import plant
from planted_source import planted_copy, run_python
from validation import baseline as B
from validation import environment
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
    rows = {"x": {"engines": {"ref": {"metrics": {"a": {}}}, "yade": {"metrics": {"a": {}}}}}}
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


# --- issue 13: baselines that hold on any machine --------------------------------------------------

WINDOWS = tuple(e for e in B.SUBSETS["ci"] if e.shipped)
needs_yade = pytest.mark.skipif(shutil.which("yade") is None, reason="needs yade")


def _window_drifts(drifts):
    return [d for d in drifts if d.fatal and d.engine != "prepare"]


def _worst_ratio(rows, directory) -> float:
    """max |now - baseline| / tolerance over every window metric of ``rows``."""
    worst = 0.0
    for label, row in rows.items():
        base = json.loads((Path(directory) / f"{label}.json").read_text())
        for engine, now in row["engines"].items():
            for m, b in base["engines"][engine]["metrics"].items():
                if np.isfinite(b["value"]):
                    worst = max(worst, abs(now["metrics"][m]["value"] - b["value"]) / (base["tolerance"] * b["scale"]))
    return worst


def test_shipped_packings_are_small_and_are_the_baselines_inputs():
    total = 0
    for e in WINDOWS:
        path = e.packing_file()
        total += path.stat().st_size
        base = json.loads((B.BASELINE_DIR / f"{e.label}.json").read_text())
        assert base["inputs"]["packing"]["sha256"] == B.sha256_of(path), f"{path} is not the file {e.label} was made from"
        assert base["inputs"]["packing"]["made_on"]["numpy"], "the machine the packing was made on is recorded"
        assert {"numpy", "scipy", "numba", "h5py", "yade", "cpu", "cpu_flags", "numpy_simd"} <= set(base["inputs"]["environment"])
        assert base["engine_agreement"] and max(base["engine_agreement"].values()) <= tol.WINDOW.value
        assert len(base["preparation"]["values"]["porosity"]) == tol.PREPARATION_SEEDS
    assert total < 600_000, f"the shipped packings take {total} bytes"  # five windows of ~0.1 MB


def _flip_last_bits(src: Path, dst: Path) -> None:
    """A copy of the baselines whose packings have every sphere coordinate moved by one ulp."""
    shutil.copytree(src, dst)
    for e in WINDOWS:
        with h5py.File(e.packing_file(dst), "r+") as f:
            pos = f["final/bodies/pos"][()]
            spheres = f["final/bodies/radius"][()] > 0
            bits = pos.view(np.int64)
            bits[spheres] ^= 1
            f["final/bodies/pos"][...] = bits.view(np.float64)


def test_a_roundoff_perturbation_of_the_packings_stays_inside_the_tolerance(tmp_path):
    """One ulp on every position of the shipped packings (what another CPU's kernels do to a state)
    moves every window metric by far less than the baseline tolerance."""
    _flip_last_bits(B.BASELINE_DIR, tmp_path / "b")
    drifts, rows = B.check(directory=tmp_path / "b", entries=WINDOWS, engines=("ref",), jobs=2, progress=False,
                           preparation_seeds=0)
    assert _window_drifts(drifts) == []
    assert _worst_ratio(rows, tmp_path / "b") < 0.1


def test_the_baselines_hold_with_the_widest_simd_switched_off():
    """The stand-in for another CPU: `demval check` with NumPy's widest kernels disabled."""
    off = environment.widest_simd_off()
    if not off:
        pytest.skip(f"NumPy runs no x86-64-v3/v4 SIMD level here ({environment.numpy_simd()})")
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": off}
    out = subprocess.run([sys.executable, "-m", "demval.cli", "check", "--subset", "fast", "--quiet"],
                         env=env, capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "within" in out.stdout


def test_planted_ks_in_the_numpy_path_drifts_every_window(monkeypatch):
    plant(monkeypatch, "ks_x1.1")
    drifts, _ = B.check(entries=WINDOWS, engines=("ref",), jobs=1, progress=False, preparation_seeds=0)
    assert {d.label for d in _window_drifts(drifts)} == {e.label for e in WINDOWS}


_CHECK_WINDOWS = """
import json
from validation import baseline as B
drifts, rows = B.check(entries=[e for e in B.SUBSETS["ci"] if e.shipped], engines=({engine!r},), jobs=2, progress=False,
                       preparation_seeds=0)
print(json.dumps(sorted({{d.label for d in drifts if d.fatal and d.engine != "prepare"}})))
"""


@pytest.mark.parametrize("bug, engine, windows", [
    ("compiled_ks_x1.1", "ref", WINDOWS),  # the periodic windows run the compiled pass too
    pytest.param("yade_friction_plus_1deg", "yade", WINDOWS, marks=[needs_yade, pytest.mark.yade])])
def test_a_bug_planted_in_the_source_drifts_every_window(tmp_path, bug, engine, windows):
    copy = planted_copy(bug, tmp_path / "copy")
    out = run_python(copy, _CHECK_WINDOWS.format(engine=engine))
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == sorted(e.label for e in windows)


def test_the_drift_table_says_which_inputs_differ(tmp_path):
    shutil.copytree(B.BASELINE_DIR, tmp_path / "b")
    path = tmp_path / "b" / "impact-damped.json"
    base = json.loads(path.read_text())
    base["inputs"]["environment"]["numpy"] = "0.0.1"
    path.write_text(json.dumps(base))
    rows = {"impact-damped": {"case_sha256": base["case_sha256"], "packing": None, "engines": {}}}
    diff = B.input_differences(rows, tmp_path / "b")
    assert ("numpy", "0.0.1", environment.describe()["numpy"]) in diff["impact-damped"]
    assert not any(key == "case_sha256" for key, *_ in diff["impact-damped"])
    text = B.inputs_table([B.Drift("impact-damped", "ref", "x", 1.0, 2.0, 1e-6)], diff)
    assert "numpy: 0.0.1 ->" in text
    same = B.inputs_table([B.Drift("impact-damped", "ref", "x", 1.0, 2.0, 1e-6)], {"impact-damped": []})
    assert "a change of what the engines compute" in same


def test_the_preparation_is_judged_against_its_ensemble():
    values = [0.47, 0.46, 0.465, 0.458, 0.462, 0.467, 0.471, 0.464]
    mean, half = B.preparation_interval(values, 2)
    assert half < B.preparation_interval(values, 1)[1]  # two fresh packings: a narrower interval for their mean
    base = {"preparation": {"values": {"porosity": values}}}
    ok = {"preparation": {"porosity": [mean + 0.8 * half, mean + 1.0 * half]}}
    bad = {"preparation": {"porosity": [mean + 1.0 * half, mean + 1.2 * half]}}
    assert B._preparation_drifts("x", ok, base) == []
    (d,) = B._preparation_drifts("x", bad, base)
    assert d.engine == "prepare" and d.metric == "porosity" and "prediction interval" in d.note


def test_a_planted_preparation_bug_is_outside_the_ensemble(monkeypatch):
    """Compaction with friction (a generation bug: the frictionless preparation of the case is lost)
    leaves a looser packing than any the ensemble allows."""
    import demval.lab

    original = demval.lab.resolved_lab

    def rough(case, state, contacts, stages):
        return original(case, state, contacts, [s if not s.prepare else _with_friction(s) for s in stages])

    def _with_friction(stage):
        return dataclasses.replace(stage, friction_deg=30.0)

    monkeypatch.setattr(demval.lab, "resolved_lab", rough)
    entry = next(e for e in WINDOWS if e.label == "triaxial-window")
    drifts, _ = B.check(entries=(entry,), engines=("ref",), jobs=1, progress=False)
    assert {d.metric for d in drifts if d.engine == "prepare"} >= {"porosity", "coordination"}


def test_without_yade_the_check_says_the_yade_baselines_were_not_compared(monkeypatch, capsys):
    rows = {"impact-damped": {"engines": {"ref": {"metrics": {"a": {}}}}}}
    monkeypatch.setattr(B, "check", lambda *a, **k: ([], rows))
    monkeypatch.delenv("DEMVAL_NO_YADE", raising=False)
    assert B.check_command("fast", progress=False) == 1  # not a silent pass
    err = capsys.readouterr().err
    assert "yade is not installed: the YADE baselines were NOT compared (15 YADE metrics of 1 cases" in err
    monkeypatch.setenv("DEMVAL_NO_YADE", "1")
    assert B.check_command("fast", progress=False) == 0  # on purpose: said, not failed
    assert capsys.readouterr().err.startswith("NOT COMPARED: yade is not installed")
    rows["impact-damped"]["engines"]["yade"] = {"metrics": {"a": {}}}
    assert B.check_command("fast", progress=False) == 0
    assert "NOT compared" not in capsys.readouterr().err
