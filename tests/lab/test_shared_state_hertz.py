"""The Hertz–Mindlin triaxial test (``triaxial-hertz``) on both engines from one shared packing.

As tests/lab/test_shared_state.py for the linear law: the packing (spheres, walls and the contacts
with their Hertz–Mindlin history kno, kso and elastic shear force) is prepared on refdem, and both
engines run the loading stage from it; inside the window the engines must agree to 1e-6
(validation.tolerances.WINDOW), and a planted error in Mindlin's kso must break that.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from demval.case import load_case
from planted import plant
from test_shared_state import relative, run_pair
from validation.tolerances import WINDOW, WINDOW_STRAIN

if shutil.which("yade") is None:
    pytest.skip("yade is not installed (apt-get install -y yade)", allow_module_level=True)
pytestmark = pytest.mark.yade

OVERRIDES = ["sample.count=120", "sample.box=[0.07, 0.07, 0.07]",
             f"stages[1].stop.axial_strain={WINDOW_STRAIN['triaxial']}", "stages[1].record_every=10"]
SERIES = ("q", "strain_vol", "stress_xx", "stress_yy", "p", "porosity")


@pytest.fixture(scope="module")
def packing(tmp_path_factory):
    return tmp_path_factory.mktemp("lab-hertz"), load_case("triaxial-hertz", OVERRIDES)


def test_hertz_window_agrees_between_engines(packing, tmp_path):
    out, case = packing
    ref, yade = run_pair(out, case, tmp_path)
    assert ref.status == "ok" and yade.status == "ok", (ref.attrs["message"], yade.attrs["message"])
    assert np.array_equal(ref.series["step"], yade.series["step"])
    assert ref.series["strain_axial"].iloc[-1] >= case.stages[1].stop.axial_strain
    assert ref.series["n_contacts"].min() > 100  # a loaded packing, not a gas
    diffs = {key: relative(ref.series[key], yade.series[key]) for key in SERIES}
    assert max(diffs.values()) <= WINDOW.value, diffs


def test_hertz_window_catches_a_wrong_kso(packing, tmp_path, monkeypatch):
    out, case = packing
    from demval.runs import resolve_case

    resolve_case(case, out, progress=False)  # the packing is made before the bug is planted
    plant(monkeypatch, "hertz_kso_one_minus_nu")
    ref, yade = run_pair(out, case, tmp_path)
    assert relative(ref.series["q"], yade.series["q"]) > 100 * WINDOW.value
