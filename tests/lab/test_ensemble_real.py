"""The ensemble rule on real runs: a planted change of the loading friction (30 -> 36 degrees) is
flagged by the ensemble comparison of a real laboratory case, an unchanged rerun on other
packings is not (slow: 20 triaxial runs of 200 spheres to 2 % axial strain; run by .ci/run).

The rule (validation.ensemble.judge via validation.compare.ensemble_checks) does not care which
engine made an ensemble, so all four ensembles are refdem's: "ref" is the one judged, "yade" and
"yade_b" the two that measure the noise floor. Ensembles of 5 packings, the bundled size.
"""
from __future__ import annotations

import pytest

from demval.results import read_results
from validation.compare import ensemble_checks
from validation.metrics import metrics
from validation.runner import case_tasks, run_tasks

pytestmark = pytest.mark.slow
CASE = "triaxial-small"
SHORT = ("stages[1].stop.axial_strain=0.02",)
PLANTED = ("stages[1].friction_deg=36.0",)
SEEDS = (1, 2, 3, 4, 5)


def ensemble(root, overrides, offset):
    tasks = case_tasks(CASE, root, overrides=SHORT + overrides, seeds=[s + offset for s in SEEDS], engines=("ref",))
    done = run_tasks(tasks, jobs=2, progress=False)
    out = []
    for task, outcome in done.items():
        if task.engine == "ref":
            assert not outcome.error, outcome.error
            out.append(metrics(read_results(outcome.path)))
    assert len(out) == len(SEEDS)
    return out


@pytest.fixture(scope="module")
def ensembles(tmp_path_factory):
    root = tmp_path_factory.mktemp("ensembles")
    return dict(right=ensemble(root / "right", (), 0), noise=ensemble(root / "noise", (), 1000),
                noise_b=ensemble(root / "noise_b", (), 2000), planted=ensemble(root / "planted", PLANTED, 0))


def verdicts(ensembles, judged):
    checks = ensemble_checks("triaxial", {"ref": ensembles[judged], "yade": ensembles["noise"], "yade_b": ensembles["noise_b"]})
    return {c.name: c for c in checks if c.passed is not None}


def test_an_unchanged_rerun_is_not_flagged(ensembles):
    judged = verdicts(ensembles, "right")
    assert judged and all(c.passed for c in judged.values()), {k: (c.value, c.tolerance) for k, c in judged.items()}


def test_a_planted_friction_change_is_flagged(ensembles):
    judged = verdicts(ensembles, "planted")
    failed = sorted(name for name, c in judged.items() if not c.passed)
    assert failed, {k: (c.value, c.tolerance) for k, c in judged.items()}
    print("flagged:", failed)
