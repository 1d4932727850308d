"""The periodic protocols on both engines from the shipped 200-sphere periodic packing
(tests/data/periodic_packing_200.h5, tests/data/make_periodic_packing_200.py): short windows of the
triaxial and of the simple shear, record by record (refdem.periodic.lab against
yadebridge/runner/periodic.py, both turned into records by demval.contract.periodic.stage_record).

Same start (positions, velocities, spins, the cell; no contact history: every contact is new at
step 1 on both). Needs ``yade`` (fails, not skips, when missing: tests/engines.py).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from demval.sample import cell_cloud
from refdem.periodic import lab
from demval.contract.periodic import PeriodicSimpleShear, PeriodicTriaxial
from yadebridge.periodic import run_periodic_stage

pytestmark = pytest.mark.yade

PACKING = Path(__file__).resolve().parent.parent / "data" / "periodic_packing_200.h5"
#: refdem against YADE, record by record, each family over its largest magnitude in the window
#: (measured: see tests/periodic/measure_protocols.py)
WINDOW_TOL = 1e-6
DAMPING = 0.2
STEPS, EVERY = 300, 30
FAMILIES = {
    "strain": ("strain_x", "strain_y", "strain_z", "strain_axial", "strain_lateral", "strain_vol", "shear_strain"),
    "stress": ("stress_xx", "stress_yy", "stress_zz", "q", "p", "lw_xx", "lw_yy", "lw_zz", "lw_xy", "lw_xz",
               "lw_yz", "shear_stress", "normal_stress"),
    "porosity": ("porosity",), "coordination": ("coordination",), "unbalanced": ("unbalanced",),
    "stress_ratio": ("stress_ratio",),
}


def window_errors(stage, tmp_path) -> dict:
    packing = lab.load_packing(PACKING)
    refs = lab.run_stage(packing, stage, damping=DAMPING)
    yads = lab.stage_records(run_periodic_stage(packing, stage, tmp_path, DAMPING), stage, packing)
    assert [r["step"] for r in refs] == [r["step"] for r in yads] == list(range(EVERY, STEPS + 1, EVERY))
    errors = {}
    for family, keys in FAMILIES.items():
        keys = [k for k in keys if k in refs[0]]
        if not keys:
            continue
        ref = np.array([[r[k] for k in keys] for r in refs])
        yad = np.array([[r[k] for k in keys] for r in yads])
        errors[family] = float(np.abs(ref - yad).max() / np.abs(yad).max())
    return errors


def test_triaxial_window_on_both_engines(tmp_path):
    stage = PeriodicTriaxial(confining_stress=5e4, axial_strain=0.2, strain_rate=1.0, record_every=EVERY,
                             max_steps=STEPS)
    errors = window_errors(stage, tmp_path)
    assert max(errors.values()) <= WINDOW_TOL, errors


def test_simple_shear_window_on_both_engines(tmp_path):
    stage = PeriodicSimpleShear(normal_stress=5e4, shear_rate=2.0, shear_strain=0.3, record_every=EVERY,
                                max_steps=STEPS)
    errors = window_errors(stage, tmp_path)
    assert max(errors.values()) <= WINDOW_TOL, errors


def test_preparation_window_on_both_engines(tmp_path):
    """The first 2000 steps of the shipped packing's compaction (from the same cloud), the last record:
    the cell, the stress, the loaded contacts. Later the two drift apart as any chaotic preparation
    does (validation/baseline.py): measured 1e-8 on trsf and 3e-5 on the stress at step 5000, where
    1 to 3 contacts carry the load and set the controller's mean stiffness."""
    import dataclasses
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_packing", PACKING.with_name("make_periodic_packing_200.py"))
    maker = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(maker)
    prep = dataclasses.replace(maker.PREPARATION, max_steps=2000)
    cloud = lab.cloud_packing(cell_cloud(prep), prep, maker.MATERIAL)
    _, _, (ref,) = lab.run_preparation(cloud, prep)
    (yad,) = run_periodic_stage(cloud, prep, tmp_path, cloud["damping"])
    assert ref["step"] == yad["step"] == 2000
    assert ref["n_loaded"] == yad["n_loaded"] > 0
    errors = {k: float(np.abs(np.asarray(ref[k]) - np.asarray(yad[k])).max() / np.abs(np.asarray(yad[k])).max())
              for k in ("trsf", "hsize", "stress")}
    assert max(errors.values()) <= WINDOW_TOL, errors
