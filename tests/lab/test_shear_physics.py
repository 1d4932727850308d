"""Physics of the shear box on refdem (slow): constant normal load held, T/N peak, dilation.

``shear-small`` (250 spheres compacted frictionless to 50 kPa, a dense sample) sheared under
constant normal load to u/h = 20 %. Bounds: the CNL servo holds F_top,y at the f0 of its first
step, so the normal stress stays within 1 % of its first sheared value (measured: 0.13 %, the
whole run, 47 s on refdem);
the peak T/N of a dense frictional assembly lies above the residual of frictionless-wall boxes and
around the contact friction tan(phi) = 0.45: between 0.5 tan(phi) and 2 tan(phi); a dense sample
dilates: the height at the end exceeds the height at the start of the shear.
"""
from __future__ import annotations

import numpy as np
import pytest

from demval.case import load_case
from demval.engines import run_engine
from demval.runs import resolve_case
from demval.results import read_results

pytestmark = pytest.mark.slow
TAN_PHI = 0.45


@pytest.fixture(scope="module")
def sheared(tmp_path_factory):
    out = tmp_path_factory.mktemp("shear-physics")
    case = load_case("shear-small", ["stages[2].stop.shear_strain=0.2"])
    res = read_results(run_engine("ref", resolve_case(case, out, progress=False), out / "ref", progress=False))
    assert res.status == "ok", res.attrs["message"]
    return res.series[res.series["step"] > 0]


def test_constant_normal_load_is_held(sheared):
    sigma = sheared["normal_stress"].to_numpy()
    assert np.max(np.abs(sigma - sigma[0])) <= 0.01 * sigma[0]


def test_stress_ratio_rises_to_a_friction_like_peak(sheared):
    ratio = sheared["stress_ratio"].to_numpy()
    peak = int(np.argmax(ratio))
    assert 0.5 * TAN_PHI <= ratio[peak] <= 2.0 * TAN_PHI, ratio[peak]
    assert ratio[0] < 0.1 * ratio[peak]  # it rises from (nearly) zero


def test_dense_sample_dilates(sheared):
    h = sheared["height"].to_numpy()
    assert h[-1] > h[0]
