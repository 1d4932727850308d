"""The bundled periodic cases through the case path (demval.runs.resolve_case -> demval.engines):
the loading of each shipped window packing (reports/baselines/packings/*-periodic-window.h5, with
``final/cell/hsize``) on refdem and on ``yade -j1``, record by record within 1e-6, and the results
files read back as the other laboratory files (validation.metrics, validation.baseline)."""
from __future__ import annotations

import numpy as np
import pytest

from demval.case import load_case
from demval.engines import run_engine
from demval.results import read_results
from demval.runs import resolve_case
from validation import baseline, metrics

pytestmark = pytest.mark.yade

WINDOW_TOL = 1e-6
ENTRIES = {e.label: e for e in baseline.SUBSETS["ci"] if "periodic" in e.label}
#: the series compared record by record (relative to each series' largest magnitude)
SERIES = {"triaxial-periodic-window": ("strain_x", "strain_y", "strain_z", "stress_xx", "stress_yy", "stress_zz", "q",
                                       "p", "porosity", "coordination", "kinetic_energy"),
          "shear-periodic-window": ("shear_strain", "shear_stress", "normal_stress", "stress_ratio", "height",
                                    "shear_disp", "porosity", "coordination", "kinetic_energy")}


def run_window(label, tmp_path):
    entry = ENTRIES[label]
    case = load_case(entry.case, list(entry.overrides))
    resolved = resolve_case(case, tmp_path, packing=entry.packing_file())
    return {e: read_results(run_engine(e, resolved, tmp_path, progress=False)) for e in ("ref", "yade")}


@pytest.mark.parametrize("label", sorted(SERIES))
def test_periodic_window_on_both_engines(label, tmp_path):
    res = run_window(label, tmp_path)
    ref, yade = res["ref"], res["yade"]
    assert ref.status == yade.status == "ok"
    assert len(ref.series) == len(yade.series) >= 10
    np.testing.assert_array_equal(ref.series["step"], yade.series["step"])
    errors = {k: float(np.max(np.abs(ref.series[k] - yade.series[k])) / np.max(np.abs(yade.series[k])))
              for k in SERIES[label]}
    assert max(errors.values()) <= WINDOW_TOL, errors
    cell = np.abs(ref.final["cell"]["hsize"] - yade.final["cell"]["hsize"]).max() / np.abs(yade.final["cell"]["hsize"]).max()
    assert cell <= WINDOW_TOL
    # the final contacts: the same pairs through the same images, the same forces
    ref_c, yade_c = (sorted_contacts(r.final["contacts"]) for r in (ref, yade))
    for key in ("id1", "id2", "cell_dist"):
        np.testing.assert_array_equal(ref_c[key], yade_c[key])
    for key in ("normal_force", "shear_force", "un", "contact_point"):
        scale = np.abs(yade_c[key]).max()
        assert np.abs(ref_c[key] - yade_c[key]).max() <= WINDOW_TOL * scale, key
    # the results read as a laboratory file of its kind: the baseline's window metrics exist
    assert metrics.kind_of(ref) == ("shear" if label.startswith("shear") else "triaxial")
    assert set(baseline.run_metrics(ref)) == set(baseline.run_metrics(yade))


def sorted_contacts(contacts) -> dict:
    """The final contacts ordered by (id1, id2); a window ends with contacts (asserted)."""
    assert len(contacts.get("id1", ())) > 0
    order = np.lexsort((contacts["id2"], contacts["id1"]))
    return {k: np.asarray(v)[order] for k, v in contacts.items()}


def window_errors(label, ref, yade) -> dict[str, float]:
    return {k: float(np.max(np.abs(ref.series[k] - yade.series[k])) / np.max(np.abs(yade.series[k])))
            for k in SERIES[label]}


@pytest.fixture(scope="module")
def yade_triaxial_window(tmp_path_factory):
    out = tmp_path_factory.mktemp("yade-window")
    entry = ENTRIES["triaxial-periodic-window"]
    resolved = resolve_case(load_case(entry.case, list(entry.overrides)), out, packing=entry.packing_file())
    return resolved, read_results(run_engine("yade", resolved, out, progress=False))


@pytest.mark.parametrize("bug", ["periodic_no_shift_velocity", "periodic_no_homo_deform"])
def test_periodic_window_catches_planted_bug(bug, yade_triaxial_window, tmp_path, monkeypatch):
    """The window's 1e-6 fails when refdem's cell drops the shift velocity or the homogeneous
    deformation (tests/planted.py), measured through the case path against the unplanted YADE."""
    from planted import plant

    resolved, yade = yade_triaxial_window
    plant(monkeypatch, bug)
    ref = read_results(run_engine("ref", resolved, tmp_path, progress=False))
    errors = window_errors("triaxial-periodic-window", ref, yade)
    assert max(errors.values()) > 1e3 * WINDOW_TOL, errors
