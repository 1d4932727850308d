"""Loading files, bundled cases, and ``--set`` overrides."""

from __future__ import annotations

import json
import tomllib

import pytest

from demval.case import (Case, CaseError, find_case, list_bundled_cases, load_case)
from demval.case.docs import BEGIN, END, render_reference
from demval.case.loader import CASES_DIR

TEXT = '''
name = "x"
kind = "dynamics"

[materials.glass]
young = 4.8e10
stiffness_ratio = 0.25
friction_deg = 20.0
density = 2500.0

[[bodies]]
shape = "sphere"
center = [0.0, 0.0, 0.02]
radius = 0.01
material = "glass"

[[bodies]]
shape = "box"
center = [0.0, 0.0, -0.01]
half_size = [0.1, 0.1, 0.01]
material = "glass"
fixed = true

[numerics]
dt_factor = 0.5

[run]
duration = 1e-4
'''


@pytest.fixture
def case_file(tmp_path, monkeypatch):
    """``cases/x.toml`` in a temporary working directory, so messages name it relatively."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cases").mkdir()
    path = tmp_path / "cases" / "x.toml"
    path.write_text(TEXT)
    return "cases/x.toml"


def load_error(name, overrides=()) -> str:
    with pytest.raises(CaseError) as info:
        load_case(name, overrides)
    return str(info.value)


# --- files ------------------------------------------------------------------------------------

def test_load_file(case_file):
    case = load_case(case_file)
    assert case.name == "x" and case.numerics.dt_factor == 0.5 and case.run.duration == 1e-4
    assert case.source is not None and case.source.name == "x.toml"


def test_file_errors_name_the_file(case_file, tmp_path):
    (tmp_path / "cases" / "x.toml").write_text(TEXT.replace("young =", "youngs ="))
    assert load_error(case_file) == ("cases/x.toml: unknown key materials.glass.youngs "
                                     "(allowed: young, stiffness_ratio, friction_deg, density, poisson, rolling, cohesion)")


def test_invalid_toml(case_file, tmp_path):
    (tmp_path / "cases" / "x.toml").write_text(TEXT.replace("radius = 0.01", "radius = "))
    assert load_error(case_file).startswith("cases/x.toml: not valid TOML: ")


def test_missing_file(case_file):
    assert load_error("cases/nope.toml") == "cases/nope.toml: no such case file"


def test_unknown_bundled_case_lists_the_bundled_ones():
    message = load_error("no-such-case")
    assert message.startswith("no-such-case: no bundled case 'no-such-case' (bundled: ")
    assert "impact-head-on" in message


def test_description_with_quotes_newlines_and_code(case_file, tmp_path):
    description = '''"""
Quotes " and ' and \\"escaped\\", a tab\\t, unicode é ∂, and code:
    def f(x): return {"a": [1, 2]}  # comment = 3
    [[bodies]]
    radius = -1
"""'''
    text = TEXT.replace('kind = "dynamics"', f'kind = "dynamics"\ndescription = {description}')
    (tmp_path / "cases" / "x.toml").write_text(text, encoding="utf-8")
    case = load_case(case_file)
    expected = tomllib.loads(text)["description"]
    assert case.description == expected
    assert 'def f(x): return {"a": [1, 2]}' in case.description and "\n" in case.description
    assert Case.from_dict(json.loads(json.dumps(case.to_dict()))).description == expected


# --- bundled cases ----------------------------------------------------------------------------

MINE = ["impact-head-on", "impact-damped", "oblique-box-sliding", "incline-rolling",
        "incline-sliding"]


@pytest.mark.parametrize("name", MINE)
def test_bundled_case_loads_by_name(name):
    assert name in list_bundled_cases()
    assert find_case(name) == CASES_DIR / f"{name}.toml"
    case = load_case(name)
    assert case.name == name            # the file name and the case name agree
    assert case.kind == "dynamics"
    assert Case.from_dict(case.to_dict()) == case


def test_docs_reference_is_up_to_date():
    text = (CASES_DIR.parent / "docs" / "cases.md").read_text()
    start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
    assert text[start:end].strip() == render_reference().strip(), (
        "docs/cases.md is out of date: regenerate it with python -m demval.case.docs")


# --- overrides --------------------------------------------------------------------------------

@pytest.mark.parametrize("override, get, expected", [
    ("numerics.damping=0.3", lambda c: c.numerics.damping, 0.3),
    ("numerics.damping=0", lambda c: c.numerics.damping, 0.0),            # int -> float
    ("bodies[0].velocity=[1,0,0]", lambda c: c.bodies[0].velocity, (1.0, 0.0, 0.0)),
    ("bodies.0.radius=0.005", lambda c: c.bodies[0].radius, 0.005),
    ("bodies[1].half_size=[0.2, 0.2, 0.01]", lambda c: c.bodies[1].half_size, (0.2, 0.2, 0.01)),
    ("materials.glass.young=7e10", lambda c: c.materials["glass"].young, 7e10),
    ('name="y"', lambda c: c.name, "y"),
    ("name=y2", lambda c: c.name, "y2"),
    ('description="two words = \\"quoted\\""', lambda c: c.description, 'two words = "quoted"'),
    ("numerics.timestepper=global_stiffness", lambda c: c.numerics.timestepper,
     "global_stiffness"),
    ("run.record_bodies=false", lambda c: c.run.record_bodies, False),
    ("run.record_bodies=auto", lambda c: c.run.record_bodies, "auto"),
    ("numerics.damp_gravity=false", lambda c: c.numerics.damp_gravity, False),
    ("seed=7", lambda c: c.seed, 7),
    ("monitors.check_every=5", lambda c: c.monitors.check_every, 5),      # table not in file
    ("monitors={check_every = 7}", lambda c: c.monitors.check_every, 7),  # inline table
    ("bodies[0].orientation=[0, 0, 0, 1]", lambda c: c.bodies[0].orientation,
     (0.0, 0.0, 0.0, 1.0)),
])
def test_override_values(case_file, override, get, expected):
    value = get(load_case(case_file, [override]))
    assert value == expected and type(value) is type(expected)


def test_overrides_apply_in_order_and_do_not_touch_the_file(case_file):
    case = load_case(case_file, ["numerics.damping=0.1", "numerics.damping=0.2"])
    assert case.numerics.damping == 0.2
    assert load_case(case_file).numerics.damping == 0.0


@pytest.mark.parametrize("override, message", [
    ("numerics.dampin=0.3", "unknown key numerics.dampin (allowed: dt, dt_factor, timestepper, "
                            "damping, damp_gravity, gravity, skin)"),
    ("colour=1", "unknown key colour (allowed: name, description, kind, seed,"),
    ("materials.glass.youngs=1", "unknown key materials.glass.youngs (allowed: young,"),
    ("bodies[0].mass=1", "unknown key bodies[0].mass (allowed: shape, center,"),
    ("materials.steel.young=1e9", "materials.steel is not in the file (existing: glass); --set "
                                  "cannot create new [materials.NAME] tables"),
    ("bodies[2].radius=0.01", "bodies[2] does not exist (the file has 2 bodies); --set cannot "
                              "create new list elements"),
    ("bodies.radius=0.01", "bodies is an array: give an index, e.g. bodies[0]"),
    ("numerics.gravity.z=1", "numerics.gravity is a value, not a table"),
    ("numerics.damping", "expected key.path=value"),
    ("bodies[0]..radius=1", "'bodies[0]..radius' is not a key path"),
    ("bodies[0].velocity=[1,0", "the value '[1,0' is not a TOML value"),
    ("description=two words", "the value 'two words' is not a TOML value"),
])
def test_override_of_unknown_or_bad_path(case_file, override, message):
    assert load_error(case_file, [override]).startswith(
        f"cases/x.toml (with --set {override}): {message}")


@pytest.mark.parametrize("override, message", [
    ("numerics.damping=2", "numerics.damping = 2 is out of range (allowed 0 <= damping < 1)"),
    ("bodies[0].radius=-0.01", "bodies[0].radius = -0.01 is out of range (allowed radius > 0)"),
    ("run.steps=1.5", "run.steps = 1.5 has the wrong type: expected an integer"),
    ("numerics.gravity=[0,0,nan]", "numerics.gravity = [0, 0, nan] is not finite"),
    ("kind=triax", 'kind = "triax" is not a known kind (allowed: "dynamics", "triaxial", "biaxial", "shear")'),
    ("bodies[0].center=[0,0,0.005]", "bodies[0] (sphere) penetrates bodies[1] (box) by 0.005 m"),
])
def test_override_out_of_range_names_the_override(case_file, override, message):
    assert load_error(case_file, [override]).startswith(
        f"cases/x.toml (with --set {override}): {message}")


def test_only_the_guilty_override_is_named(case_file):
    message = load_error(case_file, ["numerics.damping=0.1", "bodies[0].radius=-1", "seed=3"])
    assert message.startswith("cases/x.toml (with --set bodies[0].radius=-1): bodies[0].radius")


def test_error_unrelated_to_an_override_names_all_of_them(case_file, tmp_path):
    (tmp_path / "cases" / "x.toml").write_text(TEXT.replace("friction_deg = 20.0",
                                                            "friction_deg = 95.0"))
    message = load_error(case_file, ["numerics.damping=0.1", "seed=3"])
    assert message.startswith("cases/x.toml (with --set numerics.damping=0.1 --set seed=3): "
                              "materials.glass.friction_deg = 95.0 is out of range")


def test_file_error_without_overrides_has_no_set_label(case_file, tmp_path):
    (tmp_path / "cases" / "x.toml").write_text(TEXT.replace("friction_deg = 20.0",
                                                            "friction_deg = 95.0"))
    assert load_error(case_file).startswith("cases/x.toml: materials.glass.friction_deg")


def test_set_dt_replaces_dt_factor(case_file):
    case = load_case(case_file, ["numerics.dt=1e-9"])
    assert case.numerics.dt == 1e-9 and case.numerics.dt_factor is None
    back = load_case(case_file, ["numerics.dt=1e-9", "numerics.dt_factor=0.3"])
    assert back.numerics.dt is None and back.numerics.dt_factor == 0.3


def test_set_steps_replaces_duration(case_file):
    case = load_case(case_file, ["run.steps=10"])
    assert case.run.steps == 10 and case.run.duration is None
    back = load_case(case_file, ["run.steps=10", "run.duration=2e-5"])
    assert back.run.steps is None and back.run.duration == 2e-5


def test_global_stiffness_override_with_dt_fails_with_both_named(case_file):
    message = load_error(case_file, ["numerics.dt=1e-9", "numerics.timestepper=global_stiffness"])
    assert message.startswith("cases/x.toml (with --set numerics.dt=1e-9 --set "
                              "numerics.timestepper=global_stiffness): numerics.timestepper")


def test_overrides_must_be_a_list():
    with pytest.raises(TypeError, match="sequence of 'key.path=value' strings"):
        load_case("impact-head-on", "numerics.damping=0.3")


def test_override_blame_matches_whole_path_segments():
    from demval.case.loader import _related
    assert _related("bodies[1]", "bodies[1].radius") and _related("bodies[1].radius", "bodies[1]")
    assert _related("numerics", "numerics.dt") and _related("seed", "seed")
    assert not _related("bodies[1]", "bodies[10].radius")
    assert not _related("numerics.dt", "numerics.dt_factor")
