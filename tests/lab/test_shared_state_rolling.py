"""The shared-state window of ``test_shared_state`` with rolling resistance on the grains.

The 120-sphere triaxial sample of ``test_shared_state`` with a rolling block on the sand
(alpha_kr = 2, eta_roll = 0.1), in each moment form: the packing (with its contact
moments and reference orientations) is prepared once on refdem and both engines run the loading
stage from it. Measured at a strain rate of 0.1/s, records every 10 steps (scratch script, same
sample): q agrees to 1e-8 up to 0.24 % axial strain and to 1e-6 up to 0.29 % (incremental form),
0.21 % and 0.24 % (total form), then diverges as the plain sample does (yade-formulas §10). The
window, 0.1 % axial strain, is the plain triaxial one (about half of that).

Slow: each form prepares its own packing (~20 s of CPU for the compaction with moments;
several minutes of wall time on a busy machine). Planted bugs (incremental form, measured on
the window): the global-stiffness step without kr, ktw moves q by 0.84; the rolling cap at the
effective radius by 4e-3.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from demval.case import Case, load_case
from demval.engines import run_engine
from demval.runs import resolve_case
from demval.results import read_results
from planted import plant

if shutil.which("yade") is None:
    pytest.skip("yade is not installed (apt-get install -y yade)", allow_module_level=True)
pytestmark = [pytest.mark.yade, pytest.mark.slow]

SMALL = ["sample.count=120", "sample.box=[0.07, 0.07, 0.07]", "stages[1].stop.axial_strain=0.001",
         "stages[1].record_every=10"]
ROLLING = dict(alpha_kr=2.0, eta_roll=0.1)
FORMS = ("incremental", "total")
TOLERANCE = 1e-6  # acceptance of the laboratory-tests issue for q and the volumetric strain


def rolling_case(form: str) -> Case:
    """The small triaxial sample with the rolling block on the sand."""
    d = load_case("triaxial-small", SMALL).to_dict()
    d["name"] = f"triaxial-small-rolling-{form}"
    d["materials"]["sand"]["rolling"] = dict(ROLLING, form=form)
    return Case.from_dict(d)


@pytest.fixture(scope="module")
def packings(tmp_path_factory):
    """Output folder (the prepared packings are cached there) and the case per form."""
    return tmp_path_factory.mktemp("lab-rolling"), {form: rolling_case(form) for form in FORMS}


def run_pair(out, case, tmp):
    resolved = resolve_case(case, out, progress=False)
    ref = read_results(run_engine("ref", resolved, tmp / "ref", progress=False))
    yade = read_results(run_engine("yade", resolved, tmp / "yade", progress=False))
    return ref, yade


def relative(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("form", FORMS)
def test_loading_window_agrees_with_rolling(packings, tmp_path, form):
    out, cases = packings
    ref, yade = run_pair(out, cases[form], tmp_path)
    assert ref.status == "ok" and yade.status == "ok", (ref.attrs["message"], yade.attrs["message"])
    assert np.array_equal(ref.series["step"], yade.series["step"])
    assert ref.series["strain_axial"].iloc[-1] >= cases[form].stages[1].stop.axial_strain
    rolling = yade.series["elastic_energy_rolling"].to_numpy()
    assert rolling[-1] > 1e-3 * yade.series["elastic_energy_normal"].iloc[-1], "the moments must carry load"
    for key in ("q", "strain_vol", "stress_xx", "stress_yy", "p", "porosity", "elastic_energy_rolling"):
        assert relative(ref.series[key], yade.series[key]) <= TOLERANCE, key


@pytest.mark.parametrize("bug", ["gsts_no_moment_stiffness", "roll_cap_half"])
def test_window_catches_a_wrong_moment_formula(packings, tmp_path, monkeypatch, bug):
    """Planted in refdem (after the packing is made): the global-stiffness step without the
    rotational stiffnesses (every step), or the rolling cap at the effective radius (the
    contacts made during loading; the packing's carry their caps): q must then differ from YADE
    by far more than the tolerance."""
    out, cases = packings
    resolve_case(cases["incremental"], out, progress=False)  # packing made before the bug is planted
    plant(monkeypatch, bug)
    ref, yade = run_pair(out, cases["incremental"], tmp_path)
    common, i, j = np.intersect1d(ref.series["step"], yade.series["step"], return_indices=True)
    assert len(common) > 10, "the runs must share records"  # a wrong step can end the run early
    assert relative(ref.series["q"].to_numpy()[i], yade.series["q"].to_numpy()[j]) > 100 * TOLERANCE
