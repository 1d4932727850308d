"""The lattice scenes of test_lattice.py on YADE (tests/data/yade_periodic.py): YADE against the
closed forms of validation/lattice.py, and record by record against refdem.

Needs ``yade``: the run fails, not skips, when it is missing (tests/engines.py), unless opted out
with DEMVAL_NO_YADE=1.
"""
from __future__ import annotations

import numpy as np
import pytest

from jobs import lattice_job, run_refdem, run_yade
from test_lattice import LATTICE_TOL, SCENES, lattice_errors

pytestmark = pytest.mark.yade

#: refdem against YADE on the same lattice scene: the same arithmetic in another order (measured
#: 8.7e-10 on the stress and 6.3e-9 on the contact forces of the sheared FCC, 2e-15 uniaxial:
#: tests/periodic/measure.py)
ENGINE_TOL = 1e-6


@pytest.mark.parametrize("name", list(SCENES))
def test_yade_lattice_matches_closed_form_and_refdem(tmp_path, name):
    records = {}

    def yade(job):
        records["yade"] = run_yade(job, tmp_path)
        return records["yade"]

    errors = lattice_errors(name, run=yade)
    assert max(errors.values()) <= LATTICE_TOL, errors
    (ref,) = run_refdem(lattice_job(*SCENES[name]))
    (yad,) = records["yade"]
    assert np.array_equal(ref["contacts"]["id1"], yad["contacts"]["id1"])
    assert np.array_equal(ref["contacts"]["id2"], yad["contacts"]["id2"])
    assert np.array_equal(ref["contacts"]["cell_dist"], yad["contacts"]["cell_dist"])
    for key in ("hsize", "trsf"):
        assert np.array_equal(ref[key], yad[key]), key
    scale = np.abs(yad["stress"]).max()
    assert np.abs(ref["stress"] - yad["stress"]).max() <= ENGINE_TOL * scale
    force_scale = np.abs(yad["contacts"]["normal_force"]).max()
    for key in ("normal_force", "shear_force"):
        assert np.abs(ref["contacts"][key] - yad["contacts"][key]).max() <= ENGINE_TOL * force_scale, key
    displacement = np.abs(yad["pos"] - np.array(lattice_job(*SCENES[name])["spheres"]["pos"])).max()
    assert np.abs(ref["pos"] - yad["pos"]).max() <= ENGINE_TOL * displacement
