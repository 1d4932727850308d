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


def test_judge_is_relative_to_the_yade_noise():
    from validation.ensemble import Summary

    a, b, c = Summary(10.0, 0.5, 5), Summary(11.0, 0.5, 5), Summary(10.8, 0.5, 5)
    r = judge(a, b, c)
    assert r["noise_floor"] == pytest.approx(0.2 + 1.0) and r["passed"]
    assert not judge(Summary(12.5, 0.5, 5), b, c)["passed"]
