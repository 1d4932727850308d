"""Laboratory tests on both engines from one shared packing.

The packing (spheres, walls, contacts) is prepared once on refdem; both engines run the loading
stage from that very state. Granular samples are chaotic (yade-formulas §10): the engines start
1e-13 apart (summation order, one-ulp differences of kn and of the damping sign of resting
spheres) and that difference grows ~10x every 30-60 steps of loading. Measured on these 120-sphere
samples at a strain rate of 0.1/s (records every step): q agrees to 1e-8 up to 0.175 % (triaxial)
and 0.110 % (biaxial, 500 N/m) axial strain and to 1e-6 up to 0.22 % and 0.114 %, then diverges
(the biaxial one in a single rearrangement). The windows below stop at about half of that, so that
a change of round-off (another NumPy build) does not push them over; past them a comparison must be
statistical (ensembles).
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from demval.case import load_case
from demval.engines import run_engine
from demval.runs import resolve_case
from demval.results import read_results
from planted import plant

if shutil.which("yade") is None:
    pytest.skip("yade is not installed (apt-get install -y yade)", allow_module_level=True)
pytestmark = pytest.mark.yade

SMALL = {
    "triaxial-small": ["sample.count=120", "sample.box=[0.07, 0.07, 0.07]", "stages[1].stop.axial_strain=0.001"],
    "biaxial-small": ["sample.count=120", "stages[1].stop.axial_strain=0.0005"],
    "biaxial-small discs": ["sample.count=120", "sample.disc_mass=true", "stages[1].stop.axial_strain=0.001"],
}
WINDOW = ["stages[1].record_every=10"]
TOLERANCE = 1e-6  # acceptance of the laboratory-tests issue for q and the volumetric strain


@pytest.fixture(scope="module")
def packings(tmp_path_factory):
    """Prepared packings, one per case, shared by the tests of this module."""
    out = tmp_path_factory.mktemp("lab")
    return out, {label: load_case(label.split()[0], SMALL[label] + WINDOW) for label in SMALL}


def run_pair(out, case, tmp):
    resolved = resolve_case(case, out, progress=False)
    ref = read_results(run_engine("ref", resolved, tmp / "ref", progress=False))
    yade = read_results(run_engine("yade", resolved, tmp / "yade", progress=False))
    return ref, yade


def relative(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("name", list(SMALL))
def test_loading_window_agrees_between_engines(packings, tmp_path, name):
    out, cases = packings
    ref, yade = run_pair(out, cases[name], tmp_path)
    assert ref.status == "ok" and yade.status == "ok", (ref.attrs["message"], yade.attrs["message"])
    assert np.array_equal(ref.series["step"], yade.series["step"])
    assert ref.series["strain_axial"].iloc[-1] >= cases[name].stages[1].stop.axial_strain
    for key in ("q", "strain_vol", "stress_xx", "stress_yy", "p", "porosity"):
        assert relative(ref.series[key], yade.series[key]) <= TOLERANCE, key


@pytest.mark.parametrize("name", list(SMALL))
def test_window_catches_a_wrong_damping_rule(packings, tmp_path, monkeypatch, name):
    """Planted in refdem: the damping sign from v^(n-1/2) instead of v^(n-1/2) + dt/2 a (a subtle,
    O(dt) change): q must then differ from YADE by far more than the tolerance."""
    out, cases = packings
    resolve_case(cases[name], out, progress=False)  # packing made before the bug is planted
    plant(monkeypatch, "damping_sign_v_old")
    ref, yade = run_pair(out, cases[name], tmp_path)
    assert relative(ref.series["q"], yade.series["q"]) > 100 * TOLERANCE
