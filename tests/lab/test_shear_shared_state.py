"""Shared-state agreement of the shear box: from one packing, both engines shear to u/h = 1 %.

The packing is prepared once on refdem (compression stages, KinemCTD law); refdem's Kinem law and
YADE's own KinemCNLEngine then shear it. Measured on this 120-sphere box (records every 10 steps,
``python3 -m pytest tests/lab/test_shear_shared_state.py -s``): the height agrees to 1.2e-7
over the whole 1 % of u/h; the stress ratio T/N agrees to 1e-11 up to u/h = 0.25 % and to 1e-6 up
to 0.59 %, after which the round-off differences (summation order, yade-formulas §10) have grown past
it. On the 250-sphere ``shear-small`` the 1e-6 agreement of T/N ends at u/h = 0.64 % (step
1430 of 2236) and the height stays within 3.6e-8 to 1 %. The window asserted below stops at
about half the measured end, as the triaxial precedent (tests/lab/test_shared_state.py).
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

import refdem.lab.shear as shear_law
from demval.case import load_case
from demval.engines import run_engine
from demval.runs import resolve_case
from demval.results import read_results

if shutil.which("yade") is None:
    pytest.skip("yade is not installed (apt-get install -y yade)", allow_module_level=True)
pytestmark = pytest.mark.yade

SMALL = ["sample.count=120", "sample.box=[0.04, 0.03, 0.016]", "stages[2].stop.shear_strain=0.01",
         "stages[2].record_every=10"]
TOLERANCE = 1e-6
#: u/h up to which T/N is asserted to agree to TOLERANCE (about half of where it was measured to end)
WINDOW = 0.003


@pytest.fixture(scope="module")
def packing(tmp_path_factory):
    out = tmp_path_factory.mktemp("shear")
    case = load_case("shear-small", SMALL)
    resolve_case(case, out, progress=False)
    return out, case


def run_pair(out, case, tmp):
    resolved = resolve_case(case, out, progress=False)
    ref = read_results(run_engine("ref", resolved, tmp / "ref", progress=False))
    yade = read_results(run_engine("yade", resolved, tmp / "yade", progress=False))
    return ref, yade


def relative(a, b) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.abs(a - b) / np.maximum(np.abs(b), 1e-300)


def window_error(ref, yade, key):
    """Largest relative difference of ``key`` over the records with 0 < u/h <= WINDOW."""
    s = ref.series
    inside = (s["step"] > 0) & (s["shear_strain"] <= WINDOW)
    return float(np.max(relative(s[key][inside], yade.series[key][inside]))), int(inside.sum())


def test_first_percent_of_shear_agrees_between_engines(packing, tmp_path):
    out, case = packing
    ref, yade = run_pair(out, case, tmp_path)
    assert ref.status == "ok" and yade.status == "ok", (ref.attrs["message"], yade.attrs["message"])
    assert ref.attrs["kind"] == yade.attrs["kind"] == "shear"
    assert np.array_equal(ref.series["step"], yade.series["step"])
    assert ref.series["shear_strain"].iloc[-1] >= 0.01
    later = ref.series["step"] > 0
    d_height = relative(ref.series["height"][later], yade.series["height"][later])
    d_ratio = relative(ref.series["stress_ratio"][later], yade.series["stress_ratio"][later])
    end = ref.series["shear_strain"][later].to_numpy()[np.argmax(d_ratio > TOLERANCE)] if (d_ratio > TOLERANCE).any() else None
    print(f"height: max {d_height.max():.2e} over u/h <= 1 %; T/N: 1e-6 agreement ends at u/h = {end}")
    assert d_height.max() <= TOLERANCE
    err, n = window_error(ref, yade, "stress_ratio")
    assert n >= 30 and err <= TOLERANCE, err
    for key in ("normal_stress", "shear_disp", "porosity"):
        assert window_error(ref, yade, key)[0] <= TOLERANCE, key


def test_window_catches_a_wrong_first_tilt(packing, tmp_path, monkeypatch):
    """Planted in refdem: the first tilt with YADE's later rule dX/(2D) instead of dX/D (measured:
    T/N then differs by 0.28 relative in the window)."""
    out, case = packing
    law = shear_law.tilt_increment

    def planted(dx, dy, y_top, y_lateral, alpha):
        if alpha == np.pi / 2:
            return -np.arctan(dx / (2.0 * (y_top - y_lateral)))
        return law(dx, dy, y_top, y_lateral, alpha)

    monkeypatch.setattr(shear_law, "tilt_increment", planted)
    ref, yade = run_pair(out, case, tmp_path)
    err, _ = window_error(ref, yade, "stress_ratio")
    print(f"planted first tilt: T/N differs by {err:.2e} in the window")
    assert err > 100 * TOLERANCE
