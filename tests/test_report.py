"""The report's comparisons and verdicts on synthetic results."""
from __future__ import annotations

import numpy as np
import pandas as pd

from demval.results import Results
from validation.report import LAB_WINDOW, _verdict, lab_difference


def lab_results(steps, q, strain):
    return Results(attrs={}, series=pd.DataFrame({"step": steps, "q": q, "strain_axial": strain}))


def test_lab_difference_aligns_on_steps_and_stays_in_the_window():
    a = lab_results([0, 50, 100, 150, 5000], [0, 1.0, 2.0, 3.0, 9.0], [0, 2e-4, 4e-4, 6e-4, 0.1])
    b = lab_results([0, 50, 100, 160, 5100], [0, 1.0, 2.0 * (1 + 1e-7), 3.5, 7.0], [0, 2e-4, 4e-4, 6e-4, 0.1])
    d = lab_difference(a, b)
    assert np.isclose(d, 2e-7 / 2.0, rtol=1e-6)  # step 150/160 not shared, step 5000 outside the window
    assert LAB_WINDOW < 0.1


def test_nothing_compared_is_not_a_pass():
    row = dict(engines={"ref": {"status": "ok"}, "yade": {"status": "ok"}}, difference=None, analytic={}, metrics={"ref": {}})
    assert not _verdict(row)
    row["difference"] = 1e-8
    assert _verdict(row)
    row["difference"] = 1e-5
    assert not _verdict(row)
