"""A run stopped half-way on one engine and continued on the other equals the uninterrupted run.

The final state of either engine's results file (bodies and contacts with their history) is the
start of the continuation; records of the continuation k = 0..N must equal records N..2N of the
uninterrupted run to the cross-engine tolerance.
"""
from __future__ import annotations

import copy
import shutil

import numpy as np
import pytest

from demval.case import Case, load_case
from demval.engines import run_engine
from demval.resolve import RestartError, resolve, resolve_restart
from demval.results import read_results
from test_contact_law_matrix import QUANTITIES, ROWS, TOLERANCE

if shutil.which("yade") is None:
    pytest.skip("yade is not installed (apt-get install -y yade)", allow_module_level=True)
pytestmark = pytest.mark.yade


def cases():
    """(label, full case) pairs: a sliding impact on a box and a sticking, spinning sphere pair."""
    oblique = load_case("oblique-box-sliding")
    stick = Case.from_dict(copy.deepcopy(ROWS["sphere-sphere equal sticking"][0]))
    return {"box-sphere sliding": oblique, "sphere-sphere sticking": stick}


def halves(case):
    steps = case.run.steps
    half = Case.from_dict({**case.to_dict(), "run": {**case.to_dict()["run"], "steps": steps // 2}})
    return half, steps // 2


@pytest.mark.parametrize("first, second", [("ref", "yade"), ("yade", "ref")])
@pytest.mark.parametrize("label", list(cases()))
def test_restart_on_the_other_engine_continues_the_run(tmp_path, label, first, second):
    case = cases()[label]
    half_case, n = halves(case)
    full = read_results(run_engine(second, resolve(case), tmp_path / "full", progress=False))
    part = run_engine(first, resolve(half_case), tmp_path / "first", progress=False)
    assert int(read_results(part).series["n_contacts"].iloc[-1]) > 0, "the restart must carry a live contact"
    cont = read_results(run_engine(second, resolve_restart(half_case, part), tmp_path / "second", progress=False))
    assert cont.status == "ok", cont.attrs["message"]
    for q in QUANTITIES:
        a, b = cont.bodies[q][1:], full.bodies[q][n + 1 : 2 * n + 1]
        scale = np.max(np.abs(b))
        assert np.max(np.abs(a - b)) <= TOLERANCE * scale, (q, np.max(np.abs(a - b)) / scale)


def test_restart_without_contact_history_is_detectably_wrong(tmp_path):
    """Control: dropping the contacts' history at the restart breaks the agreement."""
    case = cases()["box-sphere sliding"]
    half_case, n = halves(case)
    full = read_results(run_engine("ref", resolve(case), tmp_path / "full", progress=False))
    part = run_engine("yade", resolve(half_case), tmp_path / "first", progress=False)
    resolved = resolve_restart(half_case, part)
    resolved.contacts = None
    cont = read_results(run_engine("ref", resolved, tmp_path / "second", progress=False))
    a, b = cont.bodies["force"][1:], full.bodies["force"][n + 1 : 2 * n + 1]
    assert np.max(np.abs(a - b)) > 1e3 * TOLERANCE * np.max(np.abs(b))


def test_restart_from_another_case_is_refused(tmp_path):
    part = run_engine("ref", resolve(load_case("impact-head-on", ["run.steps=10"])), tmp_path, progress=False)
    with pytest.raises(RestartError, match="not 'oblique-box-sliding'"):
        resolve_restart(load_case("oblique-box-sliding"), part)
