"""The resolved case: to_dict / from_dict, sha256, and the kind registry."""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass

import pytest

from demval.case import Case, CaseError, Kind, load_case
from demval.case import kinds
from demval.case.errors import Invalid
from demval.case.schema import FLOAT, Interval, Key, Table


def _json_types_only(obj) -> bool:
    if isinstance(obj, dict):
        return all(isinstance(k, str) and _json_types_only(v) for k, v in obj.items())
    if isinstance(obj, list):
        return all(_json_types_only(v) for v in obj)
    return isinstance(obj, (str, int, float, bool))


def test_to_dict_round_trip(raw):
    case = Case.from_dict(raw)
    d = case.to_dict()
    assert _json_types_only(d)
    again = Case.from_dict(json.loads(json.dumps(d)))
    assert again == case
    assert again.to_dict() == d


def test_to_dict_fills_every_default(raw):
    d = Case.from_dict(raw).to_dict()
    assert set(d) == {"name", "description", "kind", "seed", "materials", "bodies", "numerics",
                      "run", "monitors"}
    assert d["monitors"] == {"check_every": 100, "max_overlap_fraction": 0.5,
                             "energy_growth_factor": 1000.0}
    assert d["numerics"] == {"dt": 1e-8, "timestepper": "fixed", "damping": 0.0,
                             "damp_gravity": True, "gravity": [0.0, 0.0, 0.0], "skin": 0.5}
    assert d["run"] == {"steps": 100, "record_every": 1, "record_bodies": "auto",
                        "timeout_s": 3600.0, "allow_initial_overlap": False}
    sphere, box = d["bodies"][0], d["bodies"][2]
    assert "half_size" not in sphere and "radius" not in box
    assert sphere["orientation"] == [1.0, 0.0, 0.0, 0.0] and sphere["blocked_dofs"] == ""
    assert box["fixed"] is True and box["blocked_dofs"] == "xyzXYZ"


def test_input_dict_is_not_modified(raw):
    before = copy.deepcopy(raw)
    Case.from_dict(raw)
    assert raw == before


def test_sha256_is_stable(raw):
    a = Case.from_dict(raw).sha256()
    assert a == Case.from_dict(copy.deepcopy(raw)).sha256()
    assert len(a) == 64 and int(a, 16) >= 0
    assert load_case("impact-head-on").sha256() == load_case("impact-head-on").sha256()


def test_sha256_is_of_the_canonical_json(raw):
    """Anyone holding the resolved JSON (e.g. in a results file) can recompute the hash."""
    import hashlib
    case = Case.from_dict(raw)
    text = json.dumps(json.loads(json.dumps(case.to_dict())), sort_keys=True,
                      separators=(",", ":"))
    assert case.sha256() == hashlib.sha256(text.encode()).hexdigest()


def test_sha256_ignores_spelling_differences(raw):
    """Key order, ints for floats, fixed vs blocked_dofs and the source do not change it."""
    a = Case.from_dict(raw, "a.toml")
    other = {k: raw[k] for k in reversed(list(raw))}
    other["bodies"][0]["center"] = [0, 0, 0.02]
    box = other["bodies"][2]
    del box["fixed"]
    box["blocked_dofs"] = "XYZxyz"
    other["numerics"] = {"dt": 1e-8, "damping": 0}
    other["monitors"] = {"check_every": 100}
    b = Case.from_dict(other, "b.toml")
    assert a == b and a.sha256() == b.sha256()


@pytest.mark.parametrize("path, value", [
    ("numerics.damping", 0.1), ("numerics.dt", 1.0000000000000002e-8), ("seed", 1),
    ("description", "x"), ("bodies[1].velocity", [-1.0, 0.0, 1e-12]),
    ("materials.glass.friction_deg", 20.000000001), ("run.record_bodies", True),
    ("bodies[0].blocked_dofs", "z"), ("monitors.check_every", 99), ("name", "base2"),
])
def test_sha256_changes_with_any_value(raw, set_path, path, value):
    a = Case.from_dict(raw)
    b = Case.from_dict(set_path(copy.deepcopy(raw), path, value))
    assert a != b and a.sha256() != b.sha256()


def test_sha256_changes_with_body_order(raw):
    a = Case.from_dict(raw)
    raw["bodies"][0], raw["bodies"][1] = raw["bodies"][1], raw["bodies"][0]
    assert Case.from_dict(raw).sha256() != a.sha256()


def test_bodies_are_hashable(raw):
    case = Case.from_dict(raw)
    assert len({case.bodies[0], case.bodies[1], case.bodies[2], case.bodies[0]}) == 3
    assert all(type(x) is float for b in case.bodies for x in b.center + b.orientation)


def test_cases_are_frozen(raw):
    case = Case.from_dict(raw)
    with pytest.raises(AttributeError):
        case.name = "y"
    with pytest.raises(AttributeError):
        case.bodies[0].radius = 1.0


def test_source_is_kept_but_not_compared(raw, tmp_path):
    a = Case.from_dict(raw, tmp_path / "a.toml")
    b = Case.from_dict(raw)
    assert a.source == tmp_path / "a.toml" and b.source is None and a == b


# --- kind registry ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Loading:
    rate: float
    goal: float


LOADING = Table("loading", title="[loading]", entries=(
    Key("rate", FLOAT, check=Interval(0, lo_open=True), unit="1/s"),
    Key("goal", FLOAT, default=-1e4, unit="Pa"),
), build=lambda v, path: Loading(**v))


def _no_more_than_two_bodies(case):
    if len(case.bodies) > 2:
        raise Invalid(f"a test case has at most 2 bodies, got {len(case.bodies)}", "bodies")


@pytest.fixture
def test_kind(monkeypatch):
    kind = Kind("testkind", doc="For the tests.", sections=(LOADING,),
                checks=(_no_more_than_two_bodies,))
    monkeypatch.setitem(kinds._KINDS, kind.name, kind)
    return kind


def test_registered_kind_sections_and_checks(raw, test_kind, expect_error):
    raw["kind"] = "testkind"
    raw["loading"] = {"rate": 0.01}
    expect_error(raw, "cases/x.toml: a test case has at most 2 bodies, got 3")
    del raw["bodies"][2]
    case = Case.from_dict(raw)
    assert case.sections == {"loading": Loading(rate=0.01, goal=-1e4)}
    assert case.to_dict()["loading"] == {"rate": 0.01, "goal": -1e4}
    assert Case.from_dict(case.to_dict()) == case
    raw["loading"]["rate"] = 0.0
    expect_error(raw, "loading.rate = 0.0 is out of range (allowed rate > 0)")
    del raw["loading"]
    expect_error(raw, "missing required table [loading]")


def test_kind_sections_are_unknown_keys_for_other_kinds(raw, test_kind, expect_error):
    raw["loading"] = {"rate": 0.01}
    expect_error(raw, "unknown key loading (allowed: name, description, kind, seed, materials, "
                      "bodies, numerics, run, monitors, contact)")


def test_unknown_kind_lists_registered_kinds(raw, test_kind, expect_error):
    raw["kind"] = "nope"
    expect_error(raw, 'kind = "nope" is not a known kind (allowed: "dynamics", "triaxial", "biaxial", "shear", "testkind")')


def test_register_kind_refuses_clashes():
    with pytest.raises(ValueError, match="already registered"):
        kinds.register_kind(Kind("dynamics", doc="another"))
    with pytest.raises(ValueError, match="reuse core keys"):
        kinds.register_kind(Kind("clash", doc="x", sections=(Table("run", entries=()),)))
    assert "clash" not in kinds.kind_names()


def test_case_error_is_a_value_error(raw):
    raw["seed"] = -1
    with pytest.raises(ValueError) as info:
        Case.from_dict(raw, "cases/x.toml")
    assert isinstance(info.value, CaseError)
    assert info.value.source == "cases/x.toml" and info.value.keys == ("seed",)
    assert info.value.detail == "seed = -1 is out of range (allowed seed >= 0)"
