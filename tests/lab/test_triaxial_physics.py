"""What a triaxial test of sand must show (seed paper Fig. 6), on refdem with the bundled cases
scaled down: the walls hold the confining stress, the Love-Weber stress of the contacts equals the
wall stress, the dense sample dilates and peaks higher, the loose one contracts.
"""
from __future__ import annotations

import numpy as np
import pytest

from demval.case import load_case
from demval.engines import run_engine
from demval.runs import resolve_case
from demval.results import read_results

SCALED = ["sample.count=200", "sample.box=[0.09, 0.09, 0.09]", "stages[1].stop.axial_strain=0.08",
          "stages[1].record_every=100"]


@pytest.fixture(scope="module")
def dense_and_loose(tmp_path_factory):
    out = tmp_path_factory.mktemp("triax")
    runs = {}
    for name in ("triaxial-dense", "triaxial-loose"):
        case = load_case(name, SCALED)
        runs[name] = read_results(run_engine("ref", resolve_case(case, out, progress=False), out, progress=False))
        assert runs[name].status == "ok", runs[name].attrs["message"]
    return runs


def test_walls_hold_the_confining_stress(dense_and_loose):
    for res in dense_and_loose.values():
        s = res.series.iloc[5:]  # after the first records (the strain-rate wall is ramping up)
        for key in ("stress_xx", "stress_zz"):
            assert np.max(np.abs(s[key] / 1e4 - 1)) < 0.03, key  # servo: +-3 % of sigma_3 = 10 kPa


def test_love_weber_stress_equals_the_wall_stress(dense_and_loose):
    for res in dense_and_loose.values():
        s = res.series.iloc[5:]
        for axis in ("xx", "yy", "zz"):
            rel = np.abs(s[f"lw_{axis}"] / s[f"stress_{axis}"] - 1)
            assert np.median(rel) < 0.02, (axis, np.median(rel))  # quasi-static: inertia ~ I = 2.5e-3


def test_dense_dilates_and_peaks_higher_loose_contracts(dense_and_loose):
    dense, loose = dense_and_loose["triaxial-dense"].series, dense_and_loose["triaxial-loose"].series
    assert dense["porosity"].iloc[0] < loose["porosity"].iloc[0] - 0.02
    assert dense["strain_vol"].iloc[-1] < -0.005  # compression positive: negative = dilation
    assert loose["strain_vol"].iloc[-1] > 0.003
    assert dense["q"].max() > 1.05 * loose["q"].max()
