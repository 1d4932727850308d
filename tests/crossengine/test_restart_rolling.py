"""Restarts across engines with the cohesion-moment law: the rolling state carries over.

As ``test_restart_crossover``: a run stopped half-way on one engine and continued on the other
equals the uninterrupted run record by record (positions, velocities, spins, forces, torques) to
the cross-engine tolerance. Here the contacts also carry the moment law's history
(``refdem.physics_cohesive.MOMENT_FIELDS``: reference orientations, bending and twist moments,
rotational stiffnesses and caps, cohesion state), both ways: refdem's final state into a YADE
job, YADE's ``final_state.json`` into refdem. The rows: both moment forms (rolling and twist caps
active), rolling on a tilted box (the box-sphere table) and a non-fragile cohesive pair with
rolling (the cohesion state).
"""
from __future__ import annotations

import copy
import shutil

import numpy as np
import pytest

from demval.case import Case
from demval.engines import run_engine
from demval.resolve import resolve, resolve_restart
from demval.results import read_results
from refdem.physics_cohesive import MOMENT_FIELDS
from test_contact_law_matrix import QUANTITIES, TOLERANCE
from test_rolling_cohesion_matrix import ROWS

if shutil.which("yade") is None:
    pytest.skip("yade is not installed (apt-get install -y yade)", allow_module_level=True)
pytestmark = pytest.mark.yade

CASES = {  # label -> (row of the moment-law matrix, restart step n; the full run has 2n steps)
    "total form": ("rolling total form, caps and twist", 80),  # the pair touches for 162 steps
    "incremental form": ("rolling incremental form, caps and twist", 80),
    "incremental, on a tilted box": ("rolling on a tilted box, incremental", 400),
    "cohesive, non-fragile": ("cohesive pair sheared, rolling, non-fragile", 400),
}


def halves(label):
    """The full case (2n steps) and its first half (stopped at step n), and n."""
    row, n = CASES[label]
    spec = copy.deepcopy(ROWS[row][0])
    spec["run"]["steps"] = 2 * n
    half = copy.deepcopy(spec)
    half["run"]["steps"] = n
    return Case.from_dict(spec), Case.from_dict(half), n


def worst(cont, full, n) -> dict[str, float]:
    """Largest difference of each body quantity, continuation records 1..n against n+1..2n of
    the full run, relative to the largest value of the full run there."""
    out = {}
    for q in QUANTITIES:
        a, b = cont.bodies[q][1:], full.bodies[q][n + 1 : 2 * n + 1]
        out[q] = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
    return out


#: every row in the default suite: 2-5 s each, 27 s for all on 2 busy cores (measured)
LABELS = list(CASES)


@pytest.mark.parametrize("first, second", [("ref", "yade"), ("yade", "ref")])
@pytest.mark.parametrize("label", LABELS)
def test_rolling_restart_on_the_other_engine_continues_the_run(tmp_path, label, first, second):
    case, half_case, n = halves(label)
    full = read_results(run_engine(second, resolve(case), tmp_path / "full", progress=False))
    part = read_results(run_engine(first, resolve(half_case), tmp_path / "first", progress=False))
    c = part.final["contacts"]
    assert len(c["id1"]) == 1, "the restart must carry the live contact"
    assert set(MOMENT_FIELDS) <= set(c), set(MOMENT_FIELDS) - set(c)
    assert np.abs(c["moment_bending"]).max() > 0.0, "the restart must carry a bending moment"
    cont = read_results(run_engine(second, resolve_restart(half_case, part.path), tmp_path / "second", progress=False))
    assert cont.status == "ok", cont.attrs["message"]
    diff = worst(cont, full, n)
    assert max(diff.values()) <= TOLERANCE, diff


def test_final_states_of_both_engines_hold_the_same_moment_history(tmp_path):
    """The moment-law fields of both engines' final states agree field by field (the layouts
    match: quaternion order, flags as 0/1, the caps' sign convention)."""
    _, half_case, _ = halves("cohesive, non-fragile")
    resolved = resolve(half_case)
    ref = read_results(run_engine("ref", resolved, tmp_path / "ref", progress=False)).final["contacts"]
    yade = read_results(run_engine("yade", resolved, tmp_path / "yade", progress=False)).final["contacts"]
    assert ref["cohesive"][0] == 1.0 and ref["shear_adhesion"][0] > 0.0, "the row must exercise the cohesion state"
    for key in MOMENT_FIELDS:
        a, b = np.asarray(ref[key], float), np.asarray(yade[key], float)
        assert a.shape == b.shape, key
        assert np.max(np.abs(a - b)) <= TOLERANCE * max(np.max(np.abs(b)), 1e-300), (key, a, b)


@pytest.mark.parametrize("drop", ["moment_bending", "ori1_0"])
def test_restart_without_the_moment_history_is_detectably_wrong(tmp_path, drop):
    """Control: a YADE restart into refdem with one moment field reset (incremental form: the
    moments; total form: the reference orientations) breaks the agreement."""
    label = "incremental form" if drop == "moment_bending" else "total form"
    case, half_case, n = halves(label)
    full = read_results(run_engine("ref", resolve(case), tmp_path / "full", progress=False))
    part = run_engine("yade", resolve(half_case), tmp_path / "first", progress=False)
    resolved = resolve_restart(half_case, part)
    if drop == "moment_bending":
        resolved.contacts["moment_bending"] = np.zeros_like(resolved.contacts["moment_bending"])
    else:  # reference orientations taken at the restart instead of at contact creation
        ids = resolved.contacts["id1"], resolved.contacts["id2"]
        resolved.contacts["ori1_0"] = resolved.state.ori[ids[0]].copy()
        resolved.contacts["ori2_0"] = resolved.state.ori[ids[1]].copy()
    cont = read_results(run_engine("ref", resolved, tmp_path / "second", progress=False))
    assert max(worst(cont, full, n).values()) > 1e3 * TOLERANCE
