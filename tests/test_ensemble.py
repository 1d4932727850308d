"""Ensemble statistics on synthetic metrics with known answers."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from validation.ensemble import compare, curve_metrics, judge, summarize


def test_curve_metrics_by_hand():
    e = np.linspace(0, 0.1, 11)
    q = np.array([0, 5, 9, 10, 9, 8, 7, 7, 7, 7, 7.0])
    s = pd.DataFrame({"strain_axial": e, "q": q, "strain_vol": -e / 2})
    m = curve_metrics(s)
    assert m["peak_q"] == 10 and m["strain_at_peak"] == pytest.approx(0.03)
    assert m["residual_q"] == pytest.approx(7.0) and m["final_strain_vol"] == pytest.approx(-0.05)


def test_confidence_half_width_matches_student_t():
    s = summarize([1.0, 2.0, 3.0, 4.0, 5.0])
    assert s.mean == 3.0 and s.half_width == pytest.approx(2.776445 * np.sqrt(2.5) / np.sqrt(5), rel=1e-6)
    with pytest.raises(ValueError):
        summarize([1.0])


def test_same_distribution_passes_and_a_shifted_one_fails():
    rng = np.random.default_rng(3)
    draw = lambda mu: [dict(peak_q=x, strain_at_peak=x, residual_q=x, final_strain_vol=x) for x in rng.normal(mu, 1.0, 8)]  # noqa: E731
    same = compare({"ref": draw(10.0), "yade": draw(10.0), "yade_b": draw(10.0)})
    assert all(v["passed"] for v in same.values())
    shifted = compare({"ref": draw(14.0), "yade": draw(10.0), "yade_b": draw(10.0)})  # 4 sigma: a real difference
    assert not any(v["passed"] for v in shifted.values())


def test_judge_is_a_welch_test_against_the_pooled_yade_scatter():
    from scipy import stats

    from validation.ensemble import ALPHA, Summary

    ref, yade, yade_b = Summary(10.0, 0.0, 5, 1.0), Summary(11.0, 0.0, 5, 1.0), Summary(10.8, 0.0, 5, 2.0)
    r = judge(ref, yade, yade_b)
    s2 = (4 * 1.0 + 4 * 4.0) / 8  # pooled YADE variance
    a, b = 1.0 / 5, s2 / 5
    dof = (a + b) ** 2 / (a**2 / 4 + b**2 / 8)
    assert r["noise_floor"] == pytest.approx(stats.t.ppf(1 - ALPHA / 2, dof) * np.sqrt(a + b))
    assert r["passed"] and r["difference"] == pytest.approx(1.0)
    assert r["yade_difference"] == pytest.approx(0.2)
    assert not judge(Summary(16.0, 0.0, 5, 1.0), yade, yade_b)["passed"]


def test_ensemble_rule_catches_a_shift_of_the_mean_and_passes_chance():
    """Synthetic ensembles of 5 (the bundled size) with a 4 % scatter between packings, about that
    of the bundled dense sample's peak q: chance passes, a 15 % shift fails, 10 % mostly."""
    rng = np.random.default_rng(7)

    def ensemble(mean):
        return summarize(rng.normal(mean, 0.04 * 16700, 5))

    same = shift10 = shift15 = 0
    for _ in range(200):
        yade, yade_b = ensemble(16700), ensemble(16700)
        same += judge(ensemble(16700), yade, yade_b)["passed"]
        shift10 += not judge(ensemble(1.10 * 16700), yade, yade_b)["passed"]
        shift15 += not judge(ensemble(1.15 * 16700), yade, yade_b)["passed"]
    assert same >= 190 and shift15 >= 190 and shift10 >= 120, (same, shift10, shift15)


def test_ensembles_of_two_are_shown_not_judged():
    """At n = 2 the Welch limit for equal scatter s is 6.6 s (it cannot fail on a plausible bug);
    at n = 5, 2.0 s: a 5 s shift fails there and is only shown at n = 2
    (validation.tolerances.ENSEMBLE_MIN_MEMBERS)."""
    from validation.compare import ensemble_checks
    from validation.ensemble import Summary
    from validation.metrics import metric_table
    from validation.tolerances import ENSEMBLE_MIN_MEMBERS

    s = lambda n: Summary(0.0, 0.0, n, 1.0)  # noqa: E731
    assert judge(s(2), s(2), s(2))["noise_floor"] == pytest.approx(6.627, rel=1e-3)
    assert judge(s(5), s(5), s(5))["noise_floor"] == pytest.approx(1.977, rel=1e-3)
    assert ENSEMBLE_MIN_MEMBERS == 3
    names = [m.name for m in metric_table("triaxial")]

    def members(mean, n):
        offsets = np.linspace(-1.0, 1.0, n) / np.std(np.linspace(-1.0, 1.0, n), ddof=1)  # sd exactly 1
        return [{k: 100.0 + mean + x for k in names} for x in offsets]

    small = ensemble_checks("triaxial", {"ref": members(5.0, 2), "yade": members(0.0, 2), "yade_b": members(0.0, 2)})
    assert all(c.passed is None and "cannot fail" in c.detail for c in small)
    five = ensemble_checks("triaxial", {"ref": members(5.0, 5), "yade": members(0.0, 5), "yade_b": members(0.0, 5)})
    assert not any(c.passed for c in five)


def test_the_shear_box_ensemble_takes_the_shear_metrics():
    """`demval ensemble` on a shear case: the box's T/N metrics (it read a triaxial column before)."""
    import pandas as pd

    from demval.results import Results
    from validation.ensemble import SHEAR_METRICS, run_metrics

    gamma = np.linspace(0.0, 0.2, 200)
    ratio = 0.5 * np.tanh(gamma / 0.02) - 0.5 * gamma  # a peak, then softening
    height = 0.05 * (1.0 + 0.1 * gamma)
    series = pd.DataFrame(dict(step=np.arange(200), time=np.arange(200) * 1e-5, stage=1, shear_strain=gamma,
                               stress_ratio=ratio, height=height, shear_disp=gamma * 0.05))
    m = run_metrics(Results(attrs={"kind": "shear"}, series=series, bodies={}, final={}, path=None))
    assert set(m) == set(SHEAR_METRICS)
    k = int(np.argmax(ratio))
    assert m["peak_ratio"] == ratio[k] and m["shear_strain_at_peak"] == gamma[k]
    assert m["dilation"] == pytest.approx((height[-1] - height[0]) / height[0], rel=1e-12)
    rng = np.random.default_rng(0)
    per = {e: [{key: v + 0.01 * rng.normal() for key, v in m.items()} for _ in range(5)] for e in ("ref", "yade", "yade_b")}
    assert set(compare(per)) == set(SHEAR_METRICS)
