"""The ensemble rule on real runs: a planted stiffness change (E x 1.5, i.e. kn and ks x 1.5) is
flagged by the ensemble comparison of a real laboratory case, an unchanged rerun on other
packings is not (slow: 20 triaxial runs of 200 spheres to 2 % axial strain; run by .ci/run).

The rule (validation.ensemble.judge via validation.compare.ensemble_checks) does not care which
engine made an ensemble, so all four ensembles are refdem's: "ref" is the one judged, "yade" and
"yade_b" the two that measure the noise floor. Ensembles of 5 packings, the bundled size.

Measured (same seeds): E x 1.5 moves E_initial by 2.25e6 Pa against a limit of 1.39e6; the
unchanged rerun stays inside every limit (worst: psi 0.88 deg against 2.06). NOT flagged by
these ensembles, though real: loading friction 30 -> 36 deg (peak q +12 %, limit 20 %; paired on
the same packings p = 0.009), 30 -> 45 deg (peak q +23 %, limit 31 %), Ks/Kn x 1.5 (poisson
-0.032, limit 0.045). Five packings of 200 spheres resolve gross errors only.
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
PLANTED = ("materials.sand.young=7.5e7",)  # E x 1.5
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


def test_a_planted_stiffness_change_is_flagged(ensembles):
    judged = verdicts(ensembles, "planted")
    failed = sorted(name for name, c in judged.items() if not c.passed)
    assert "E_initial" in failed, {k: (c.value, c.tolerance) for k, c in judged.items()}
