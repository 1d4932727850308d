"""``[sample] boundary = "periodic"``: what a periodic case reads into, and one hostile input per
refusal (the message names the file, the key and what is allowed)."""

from __future__ import annotations

import pytest

from demval.case import Case, load_case
from demval.contract.periodic import CellPreparation, PeriodicSimpleShear, PeriodicTriaxial
from demval.lab import is_periodic, periodic_loading, periodic_preparation

import numpy as np

from conftest import SOURCE

TRIAXIAL = load_case("triaxial-periodic").to_dict()
SHEAR = load_case("shear-periodic").to_dict()


def test_bundled_periodic_cases_map_onto_the_protocol_stages():
    case = load_case("triaxial-periodic")
    assert is_periodic(case) and not is_periodic(load_case("triaxial-small"))
    prep = periodic_preparation(case)
    assert isinstance(prep, CellPreparation)
    assert (prep.count, prep.stress, prep.compaction_friction_deg, prep.friction_deg) == (200, 5e4, 0.0, 30.0)
    assert (prep.max_unbalanced, prep.rel_stress_tol, prep.seed, prep.glob_update) == (0.01, 0.01, 1, 1)
    load = periodic_loading(case, np.diag([0.04] * 3))
    assert isinstance(load, PeriodicTriaxial)
    assert (load.confining_stress, load.strain_rate, load.axial_strain, load.axial_axis) == (5e4, 0.5, 0.06, 1)
    assert load.glob_update == 1
    shear = load_case("shear-periodic")
    h = np.array([[0.03, 0.0, 0.0], [0.0, 0.025, 0.0], [0.0, 0.0, 0.031]])
    stage = periodic_loading(shear, h)
    assert isinstance(stage, PeriodicSimpleShear)
    assert stage.shear_rate == pytest.approx(0.02 / 0.025, rel=1e-15) and stage.normal_stress == 5e4
    assert stage.shear_strain == 0.1


def test_walled_cases_keep_their_dict_and_hash():
    """boundary = "walls" is stored as None: a walled case's dict (and sha256) has no boundary key."""
    d = load_case("triaxial-small").to_dict()
    assert "boundary" not in d["sample"]
    again = Case.from_dict({**d, "sample": {**d["sample"], "boundary": "walls"}}, SOURCE)
    assert again.sha256() == load_case("triaxial-small").sha256()


@pytest.mark.parametrize("path, value, fragments", [
    ("sample.boundary", "cell", ("sample.boundary", "walls", "periodic")),
    ("sample.box", [0.05, 0.05, 0.05], ("sample.box is not used with sample.boundary = \"periodic\"", "cube")),
    ("sample.wall_material", "sand", ("sample.wall_material is not used", "no walls")),
    ("sample.wall_thickness", 0.02, ("sample.wall_thickness is not used", "no walls")),
    ("sample.file", "packing.h5", ("sample.file is not used",)),
    ("stages[0].method", "growth", ("stages[0].method is not used", "internal compaction")),
    ("stages[0].max_vel", 2.0, ("stages[0].max_vel is not used", "TriaxialStressController")),
    ("stages[1].stress_damping", 0.5, ("stages[1].stress_damping is not used",)),
    ("stages[0].y", {"stress": 4e4}, ("stages[0]: the periodic preparation is isotropic",)),
    ("stages[0].stop.steps", 100, ("stages[0].stop.steps is not used", "unbalanced rule")),
    ("stages[1].x", {"strain_rate": 0.1}, ("stages[1]: the periodic loading drives y",)),
    ("stages[1].z", {"stress": 4e4}, ("the two stresses equal",)),
    ("stages[1].y", {"strain_rate": -0.1}, ("strain rate > 0",)),
    ("stages[1].stop.unbalanced", 0.01, ("stages[1].stop.unbalanced",)),
    ("numerics.timestepper", "global_stiffness", ("numerics.timestepper is not used", "fixed")),
    ("numerics.stress_update_every", 5, ("numerics.stress_update_every is not used", "globUpdate")),
])
def test_periodic_triaxial_refusals(expect_error, set_path, path, value, fragments):
    import copy
    d = set_path(copy.deepcopy(TRIAXIAL), path, value)
    if path == "sample.file":
        del d["sample"]["radius"], d["sample"]["radius_spread"]
    expect_error(d, *fragments)


def test_periodic_triaxial_stage_count_and_kind(expect_error):
    import copy
    d = copy.deepcopy(TRIAXIAL)
    d["stages"].append({**d["stages"][1], "name": "more"})
    expect_error(d, 'sample.boundary = "periodic" takes two stages')
    d = copy.deepcopy(TRIAXIAL)
    d["kind"] = "biaxial"
    d["stages"] = [{k: v for k, v in s.items() if k != "z"} for s in d["stages"]]
    expect_error(d, 'is for kind "triaxial"')


@pytest.mark.parametrize("path, value, fragments", [
    ("sample.box", [0.05, 0.035, 0.02], ("sample.box is not used with sample.boundary = \"periodic\"",)),
    ("sample.plate_material", "sand", ("sample.plate_material is not used", "no plates")),
    ("sample.wall_thickness", 0.002, ("sample.wall_thickness is not used",)),
    ("stages[1].control", "cnd", ("stages[1].control is not used", "cnl")),
    ("stages[1].max_vel", 2.0, ("stages[1].max_vel is not used", "normal servo")),
    ("stages[1].wall_damping", 0.5, ("stages[1].wall_damping is not used",)),
    ("stages[1].stop.shear_strain", 0.7, ("stages[1].stop.shear_strain = 0.7 is out of range", "not flipped")),
    ("numerics.timestepper", "global_stiffness", ("numerics.timestepper is not used",)),
])
def test_periodic_shear_refusals(expect_error, set_path, path, value, fragments):
    import copy
    expect_error(set_path(copy.deepcopy(SHEAR), path, value), *fragments)


def test_periodic_shear_missing_box_is_only_a_walled_error(expect_error):
    import copy
    d = copy.deepcopy(SHEAR)
    d["sample"]["boundary"] = "walls"
    expect_error(d, "missing required key sample.box")


def test_periodic_loading_refuses_a_packing_that_is_not_its_own(tmp_path):
    """resolve_cell_loading: a walled packing has no final/cell/hsize; another case's packing, or
    one of another count, is refused naming the file and what differs."""
    from demval.lab import resolve_cell_loading
    from demval.resolve import RestartError
    from validation.baseline import BASELINE_DIR

    packings = BASELINE_DIR / "packings"
    case = load_case("triaxial-periodic", ["sample.count=100"])
    with pytest.raises(RestartError, match="no final/cell/hsize"):
        resolve_cell_loading(case, packings / "triaxial-window.h5")
    with pytest.raises(RestartError, match="results of case 'shear-periodic'"):
        resolve_cell_loading(case, packings / "shear-periodic-window.h5")
    with pytest.raises(RestartError, match="the periodic case has 120 spheres"):
        resolve_cell_loading(load_case("triaxial-periodic", ["sample.count=120"]), packings / "triaxial-periodic-window.h5")
    resolved = resolve_cell_loading(case, packings / "triaxial-periodic-window.h5")
    assert resolved.extra["periodic"]["stage"]["kind"] == "triaxial" and len(resolved.state) == 100


def test_unfinished_periodic_preparation_is_a_clear_failure(tmp_path):
    """A compaction that does not reach its goal in max_steps writes a ``failed`` packing, and
    preparing the packing raises SampleError with the reason (no packing to load)."""
    from demval.lab import SampleError
    from demval.runs import prepare_packing

    case = load_case("triaxial-periodic", ["sample.count=50", "stages[0].stop.max_steps=30"])
    with pytest.raises(SampleError, match="did not reach its goal in max_steps = 30"):
        prepare_packing(case, tmp_path, progress=False)
