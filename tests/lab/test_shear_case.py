"""Case files of kind "shear": the schema reads the bundled cases, bad input names file, field, range."""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from demval.case import Case, CaseError, load_case
from demval.contract.protocol import PREPARATION_ONLY_KEYS
from demval.lab import initial_state, lab_dict
from refdem.lab.shear import parse_shear_lab, LabSpecError
from yadebridge.runner.formats import JobError
from yadebridge.runner.lab_schema import _validate_shear_lab
from yadebridge.runner.schema import _Checker

SOURCE = Path("cases/s.toml")
RAW = tomllib.loads((Path(__file__).parents[2] / "cases" / "shear-small.toml").read_text())


def _error(d, *fragments):
    with pytest.raises(CaseError) as info:
        Case.from_dict(d, SOURCE)
    msg = str(info.value)
    assert msg.startswith(str(SOURCE) + ": "), msg
    for f in fragments:
        assert f in msg, (f, msg)
    return msg


def _job_bodies(st):
    """The bodies of a YADE job (as yadebridge writes them) for the runner's schema."""
    return [dict(shape="box" if k < 6 else "sphere", half_size=st.half_size[k].tolist(),
                 blocked_dofs="xyzXYZ" if k < 6 else "", orientation=[1, 0, 0, 0],
                 center=st.pos[k].tolist()) for k in range(len(st.pos))]


@pytest.fixture
def raw():
    return copy.deepcopy(RAW)


def test_bundled_cases_read():
    for name in ("shear-small", "shear-box"):
        case = load_case(name)
        assert case.kind == "shear" and case.stages[-1].control == "cnl"
        assert case.sample.plate_material == "plate" and case.sample.wall_material == "wall"


def test_initial_state_is_the_simple_shear_geometry():
    case = load_case("shear-small")
    st = initial_state(case)
    L, H, W = case.sample.box
    t = case.sample.wall_thickness
    assert st.pos[3].tolist() == pytest.approx([L / 2, H + t / 2, W / 2])
    assert st.half_size[0].tolist() == pytest.approx([t / 2, 5 * (H / 2 + t), W / 2])
    spheres = st.pos[6:]
    r = st.radius[6:]
    assert (spheres - r[:, None] >= 0).all() and (spheres + r[:, None] <= [L, H, W]).all()
    assert st.material[2] == st.material[3] != st.material[0]
    lab = lab_dict(case, case.stages)
    assert parse_shear_lab(lab).stages[2].control == "cnl"
    # YADE's runner never runs a preparation stage, and refuses its refdem-only keys
    with pytest.raises(JobError, match=r"lab.stages\[0\] has unknown key\(s\) dt_factor"):
        _validate_shear_lab(_Checker("job"), lab, _job_bodies(st))
    _validate_shear_lab(_Checker("job"), without_preparation_keys(lab), _job_bodies(st))


def without_preparation_keys(lab: dict) -> dict:
    """A copy of a lab dict without the refdem-only keys of its preparation stages."""
    out = copy.deepcopy(lab)
    for stage in out["stages"]:
        for key in PREPARATION_ONLY_KEYS:
            stage.pop(key, None)
    return out


@pytest.mark.parametrize("path, value, fragments", [
    (("stages", 2, "control"), "split", ["stages[2].control", "compression", "cnl", "cnd"]),
    (("stages", 2, "shear_speed"), -1.0, ["stages[2].shear_speed", "> 0"]),
    (("stages", 2, "wall_damping"), 1.0, ["stages[2].wall_damping", "< 1"]),
    (("stages", 2, "normal_stress"), 5e4, ["stages[2].normal_stress", "not used", "cnl"]),
    (("stages", 1, "speed"), None, ["stages[1].speed", "missing", "compression"]),
    (("stages", 2, "stop", "shear_strain"), 1.5, ["stages[2].stop.shear_strain", "1"]),
    (("stages", 1, "stop", "stress_tolerance"), None, ["stages[1].stop.unbalanced", "requires"]),
    (("sample", "plate_material"), "steel", ["sample.plate_material", "steel", "sand"]),
    (("sample", "box"), [0.05, 0.035], ["sample.box", "3"]),
    (("sample", "wall_thickness"), 0.0, ["sample.wall_thickness", "> 0"]),
])
def test_bad_input_names_file_field_range(raw, path, value, fragments):
    node = raw
    for key in path[:-1]:
        node = node[key]
    if value is None:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    _error(raw, *fragments)


def test_shear_stop_rules_belong_to_their_control(raw):
    raw["stages"][2]["stop"]["unbalanced"] = 0.1
    raw["stages"][2]["stop"]["stress_tolerance"] = 0.1
    _error(raw, "stages[2].stop.unbalanced", "not a stop rule", "cnl")


def test_shear_needs_a_compression_first(raw):
    raw["stages"] = raw["stages"][2:]
    _error(raw, "stages[0].control", "compression")


def test_run_steps_is_refused(raw):
    raw["run"] = {"steps": 10}
    _error(raw, "run.steps", 'kind "shear"')


def test_lab_dict_errors_name_the_field():
    lab = lab_dict(load_case("shear-small"), load_case("shear-small").stages)
    bad = copy.deepcopy(lab)
    bad["stages"][2]["max_vel"] = 0.0
    with pytest.raises(LabSpecError, match=r"lab.stages\[2\].max_vel.*> 0"):
        parse_shear_lab(bad, "job.json")
    bad = without_preparation_keys(lab)
    bad["stages"][0]["control"] = "cns"
    with pytest.raises(JobError, match=r"job.json: lab.stages\[0\].control must be one of"):
        _validate_shear_lab(_Checker("job.json"), bad, _job_bodies(initial_state(load_case("shear-small"))))
