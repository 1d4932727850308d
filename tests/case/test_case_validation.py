"""One test per validation rule; each asserts the file name, the key path and the allowed range."""

from __future__ import annotations

import math

import pytest

from demval.case import Case


def test_base_case_is_valid(raw):
    case = Case.from_dict(raw)
    assert case.name == "base"
    assert [b.shape for b in case.bodies] == ["sphere", "sphere", "box"]
    assert case.numerics.dt == 1e-8 and case.numerics.dt_factor is None
    assert case.run.steps == 100 and case.run.duration is None


# --- unknown keys, at every level -------------------------------------------------------------

@pytest.mark.parametrize("path, allowed", [
    ("colour", "name, description, kind, seed, materials, bodies, numerics, run, monitors, contact"),
    ("materials.glass.youngs", "young, stiffness_ratio, friction_deg, density, poisson, rolling, cohesion"),
    ("bodies[1].mass", "shape, center, radius, half_size, orientation, velocity, "
                       "angular_velocity, material, fixed, blocked_dofs"),
    ("numerics.dampnig", "dt, dt_factor, timestepper, damping, damp_gravity, gravity, skin"),
    ("run.stpes", "duration, steps, record_every, record_bodies, timeout_s, "
                  "allow_initial_overlap"),
    ("monitors.every", "check_every, max_overlap_fraction, energy_growth_factor"),
])
def test_unknown_key(raw, expect_error, set_path, path, allowed):
    expect_error(set_path(raw, path, 1.0), f"cases/x.toml: unknown key {path} (allowed: {allowed})")


def test_material_rolling_block_keys_are_checked(raw, expect_error):
    raw["materials"]["glass"]["rolling"] = {"alpha_kr": 2.0, "eta_rol": 0.1}
    expect_error(raw, "unknown key materials.glass.rolling.eta_rol (allowed: alpha_kr, alpha_ktw, eta_roll,")
    raw["materials"]["glass"]["rolling"] = {"alpha_kr": -2.0}
    expect_error(raw, "materials.glass.rolling.alpha_kr = -2.0 is out of range")


# --- wrong types ------------------------------------------------------------------------------

@pytest.mark.parametrize("path, value, expected", [
    ("numerics.damping", "high", "numerics.damping = \"high\" has the wrong type: expected a "
                                 "number (allowed 0 <= damping < 1)"),
    ("numerics.damping", True, "numerics.damping = true has the wrong type: expected a number"),
    ("materials.glass.young", False, "materials.glass.young = false has the wrong type"),
    ("run.steps", 1000.0, "run.steps = 1000.0 has the wrong type: expected an integer"),
    ("seed", 1.5, "seed = 1.5 has the wrong type: expected an integer"),
    ("bodies[0].center", [0.0, 0.0], "bodies[0].center = [0.0, 0.0] has the wrong type: "
                                     "expected a list of 3 numbers"),
    ("bodies[0].center", "origin", "bodies[0].center = \"origin\" has the wrong type"),
    ("bodies[0].velocity", [1.0, True, 0.0], "bodies[0].velocity = [1.0, true, 0.0] has the "
                                             "wrong type"),
    ("bodies[0].orientation", [1.0, 0.0, 0.0], "expected a list of 4 numbers"),
    ("name", 3, "name = 3 has the wrong type: expected a string"),
    ("numerics.damp_gravity", 1, "numerics.damp_gravity = 1 has the wrong type: expected true "
                                 "or false"),
    ("run.record_bodies", 1, "run.record_bodies = 1 has the wrong type"),
    ("bodies[2].fixed", "yes", "bodies[2].fixed = \"yes\" has the wrong type"),
    ("numerics", 3, "numerics = 3 has the wrong type: expected a table [numerics]"),
    ("materials", 3, "materials = 3 has the wrong type: expected a table [materials.NAME]"),
    ("materials.glass", 3, "materials.glass = 3 has the wrong type: expected a table"),
    ("bodies", {"shape": "sphere"}, "has the wrong type: expected an array of tables "
                                    "[[bodies]]"),
])
def test_wrong_type(raw, expect_error, set_path, path, value, expected):
    expect_error(set_path(raw, path, value), expected)


def test_integers_are_accepted_as_floats(raw):
    raw["bodies"][0]["center"] = [0, 0, 1]
    raw["materials"]["glass"]["young"] = 48_000_000_000
    case = Case.from_dict(raw)
    assert case.bodies[0].center == (0.0, 0.0, 1.0)
    assert all(type(c) is float for c in case.bodies[0].center)
    assert type(case.materials["glass"].young) is float


@pytest.mark.parametrize("path, value", [
    ("numerics.damping", math.nan), ("numerics.dt", math.inf), ("numerics.gravity", [0, 0, -math.inf]),
    ("bodies[0].center", [math.nan, 0, 0]), ("materials.glass.density", math.nan),
])
def test_nan_and_inf_refused(raw, expect_error, set_path, path, value):
    expect_error(set_path(raw, path, value), f"cases/x.toml: {path} = ", "is not finite")


# --- ranges: every bound, with the value just outside refused and the bound itself as allowed ---

RANGES = [
    # path, refused values, accepted values, allowed text
    ("materials.glass.young", [0.0, -1.0, 1.1e13], [1e-3, 1e13], "0 < young <= 1e13"),
    ("materials.glass.stiffness_ratio", [0.0, 100.5], [1e-9, 100.0],
     "0 < stiffness_ratio <= 100"),
    ("materials.glass.friction_deg", [-1e-9, 90.0], [0.0, 89.999], "0 <= friction_deg < 90"),
    ("materials.glass.density", [0.0, -2500.0, 1.1e12, 1e308], [1e-6, 1e12], "0 < density <= 1e12"),
    ("bodies[0].radius", [0.0, -0.01], [0.001], "radius > 0"),
    ("numerics.dt", [0.0, -1e-9, 1e-320, 1e308], [1e-12, 1e-15, 1e3], "1e-15 <= dt <= 1000.0"),
    ("numerics.damping", [-0.1, 1.0, 1.5], [0.0, 0.999], "0 <= damping < 1"),
    ("numerics.skin", [0.0, 10.5], [10.0], "0 < skin <= 10"),
    ("run.steps", [0, -5, 10**9 + 1], [1, 10**9], "1 <= steps <= 1e9"),
    ("run.record_every", [0], [1], "record_every >= 1"),
    ("run.timeout_s", [0.0], [1e-3], "timeout_s > 0"),
    ("monitors.check_every", [0], [1], "check_every >= 1"),
    ("monitors.max_overlap_fraction", [0.0, 1.01], [1.0], "0 < max_overlap_fraction <= 1"),
    ("monitors.energy_growth_factor", [1.0, 0.5], [1.0001], "energy_growth_factor > 1"),
    ("seed", [-1], [0, 2**62], "seed >= 0"),
]


@pytest.mark.parametrize("path, refused, accepted, allowed", RANGES,
                         ids=[r[0] for r in RANGES])
def test_range(raw, expect_error, set_path, path, refused, accepted, allowed):
    import copy
    for value in refused:
        d = set_path(copy.deepcopy(raw), path, value)
        expect_error(d, f"cases/x.toml: {path} = {value!r} is out of range (allowed {allowed})")
    for value in accepted:
        Case.from_dict(set_path(copy.deepcopy(raw), path, value))


def test_dt_factor_range(raw, expect_error, del_path, set_path):
    del_path(raw, "numerics.dt")
    for value in (0.0, 10.01):
        set_path(raw, "numerics.dt_factor", value)
        expect_error(raw, f"numerics.dt_factor = {value!r} is out of range "
                          "(allowed 0 < dt_factor <= 10)")
    set_path(raw, "numerics.dt_factor", 10.0)
    assert Case.from_dict(raw).numerics.dt_factor == 10.0


def test_duration_range(raw, expect_error, del_path, set_path):
    del_path(raw, "run.steps")
    set_path(raw, "run.duration", -1e-5)
    expect_error(raw, "run.duration = -1e-05 is out of range (allowed duration > 0)")


def test_half_size_each_component(raw, expect_error):
    raw["bodies"][2]["half_size"] = [0.1, 0.0, 0.01]
    expect_error(raw, "bodies[2].half_size = [0.1, 0.0, 0.01] is out of range "
                      "(allowed each component: half_size > 0)")


@pytest.mark.parametrize("path, value, allowed", [
    ("numerics.timestepper", "adaptive", '"fixed", "global_stiffness"'),
    ("run.record_bodies", "yes", '"auto", true, false'),
    ("bodies[0].shape", "cube", '"sphere", "box"'),
])
def test_choice(raw, expect_error, set_path, path, value, allowed):
    expect_error(set_path(raw, path, value), f'{path} = "{value}" is not allowed '
                                             f"(allowed: {allowed})")


@pytest.mark.parametrize("value", ["auto", True, False])
def test_record_bodies_values(raw, value):
    raw["run"]["record_bodies"] = value
    case = Case.from_dict(raw)
    assert case.run.record_bodies == value
    assert case.records_bodies is (True if value == "auto" else value)  # 3 bodies <= 100


# --- required keys and tables -----------------------------------------------------------------

@pytest.mark.parametrize("path, expected", [
    ("name", "missing required key name (allowed name matching ^[a-z0-9]"),
    ("kind", 'missing required key kind (allowed: "dynamics", "triaxial", "biaxial", "shear")'),
    ("materials", "missing required table [materials.NAME]"),
    ("bodies", "missing required table [[bodies]]"),
    ("numerics", "missing required table [numerics]"),
    ("run", "missing required table [run]"),
    ("materials.glass.young", "missing required key materials.glass.young "
                              "(allowed 0 < young <= 1e13)"),
    ("bodies[0].shape", "missing required key bodies[0].shape"),
    ("bodies[1].center", "missing required key bodies[1].center"),
    ("bodies[1].material", "missing required key bodies[1].material"),
    ("bodies[0].radius", 'missing required key bodies[0].radius (required for shape "sphere"; '
                         "allowed radius > 0)"),
    ("bodies[2].half_size", "missing required key bodies[2].half_size (required for shape "
                            '"box"; allowed each component: half_size > 0)'),
])
def test_missing_required(raw, expect_error, del_path, path, expected):
    expect_error(del_path(raw, path), "cases/x.toml: " + expected)


def test_optional_tables_and_keys_take_defaults(raw):
    case = Case.from_dict(raw)   # no [monitors], no description, seed, damping ...
    assert case.monitors.check_every == 100
    assert case.monitors.max_overlap_fraction == 0.5
    assert case.monitors.energy_growth_factor == 1000.0
    assert case.description == "" and case.seed == 0
    assert case.numerics.timestepper == "fixed" and case.numerics.damping == 0.0
    assert case.numerics.damp_gravity is True and case.numerics.gravity == (0.0, 0.0, 0.0)
    assert case.numerics.skin == 0.5
    assert case.run.record_every == 1 and case.run.timeout_s == 3600.0
    assert case.run.allow_initial_overlap is False and case.run.record_bodies == "auto"
    b = case.bodies[0]
    assert b.orientation == (1.0, 0.0, 0.0, 0.0) and b.velocity == (0.0, 0.0, 0.0)
    assert b.angular_velocity == (0.0, 0.0, 0.0) and b.fixed is False and b.blocked == ""


@pytest.mark.parametrize("section", ["materials", "bodies"])
def test_empty_materials_or_bodies(raw, expect_error, section):
    raw[section] = {} if section == "materials" else []
    expect_error(raw, f"cases/x.toml: {section} is empty (at least 1")


# --- exactly one of ---------------------------------------------------------------------------

def test_dt_and_dt_factor_both(raw, expect_error):
    raw["numerics"]["dt_factor"] = 0.5
    expect_error(raw, "exactly one of numerics.dt / numerics.dt_factor is required (both given)")


def test_dt_and_dt_factor_neither(raw, expect_error):
    del raw["numerics"]["dt"]
    expect_error(raw, "exactly one of numerics.dt / numerics.dt_factor is required "
                      "(both missing)")


def test_duration_and_steps_both(raw, expect_error):
    raw["run"]["duration"] = 1e-5
    expect_error(raw, "exactly one of run.duration / run.steps is required (both given)")


def test_duration_and_steps_neither(raw, expect_error):
    del raw["run"]["steps"]
    expect_error(raw, "exactly one of run.duration / run.steps is required (both missing)")


def test_global_stiffness_requires_dt_factor(raw, expect_error):
    raw["numerics"]["timestepper"] = "global_stiffness"
    expect_error(raw, 'numerics.timestepper = "global_stiffness" requires numerics.dt_factor')
    del raw["numerics"]["dt"]
    raw["numerics"]["dt_factor"] = 0.8
    assert Case.from_dict(raw).numerics.timestepper == "global_stiffness"


# --- bodies -----------------------------------------------------------------------------------

def test_unknown_material_reference(raw, expect_error):
    raw["bodies"][1]["material"] = "steel"
    expect_error(raw, 'cases/x.toml: bodies[1].material = "steel" names no material '
                      "(allowed: glass)")


@pytest.mark.parametrize("name", ["gl ass", "1glass", "glass!", ""])
def test_bad_material_name(raw, expect_error, name):
    raw["materials"][name] = raw["materials"]["glass"]
    expect_error(raw, f'materials name "{name}" is not allowed', "^[A-Za-z_][A-Za-z0-9_-]*$")


def test_good_material_names(raw):
    for name in ("_x", "Glass-2", "steel_1"):
        raw["materials"][name] = raw["materials"]["glass"]
    assert set(Case.from_dict(raw).materials) == {"glass", "_x", "Glass-2", "steel_1"}


def test_sphere_with_half_size(raw, expect_error):
    raw["bodies"][0]["half_size"] = [0.1, 0.1, 0.1]
    expect_error(raw, 'bodies[0].half_size = [0.1, 0.1, 0.1] is not allowed for shape "sphere" '
                      "(a sphere has radius)")


def test_box_with_radius(raw, expect_error):
    raw["bodies"][2]["radius"] = 0.01
    expect_error(raw, 'bodies[2].radius = 0.01 is not allowed for shape "box" (a box has '
                      "half_size)")


@pytest.mark.parametrize("blocked", ["", "xyz", "xyzXY", "Z"])
def test_box_without_blocked_rotation(raw, expect_error, blocked):
    box = raw["bodies"][2]
    box["fixed"] = False
    box["blocked_dofs"] = blocked
    expect_error(raw, "cases/x.toml: bodies[2] is a box with rotation not blocked",
                 "a box must have X, Y and Z blocked")


def test_box_with_blocked_rotation_only(raw):
    box = raw["bodies"][2]
    box["fixed"] = False
    box["blocked_dofs"] = "ZYX"
    body = Case.from_dict(raw).bodies[2]
    assert body.blocked == "XYZ" and body.fixed is False


def test_fixed_conflicts_with_blocked_dofs(raw, expect_error):
    raw["bodies"][2]["blocked_dofs"] = "xyz"
    expect_error(raw, 'bodies[2].fixed = true conflicts with bodies[2].blocked_dofs = "xyz"')


def test_fixed_is_all_dofs_blocked(raw):
    a = Case.from_dict(raw)
    raw["bodies"][2]["blocked_dofs"] = "xyzXYZ"
    b = Case.from_dict(raw)
    del raw["bodies"][2]["fixed"]
    raw["bodies"][2]["blocked_dofs"] = "ZYXzyx"
    c = Case.from_dict(raw)
    assert a == b == c
    assert c.bodies[2].fixed is True and c.bodies[2].blocked == "xyzXYZ"


@pytest.mark.parametrize("blocked", ["xx", "xq", "xyzXYZx", " x"])
def test_bad_blocked_dofs(raw, expect_error, blocked):
    raw["bodies"][0]["blocked_dofs"] = blocked
    expect_error(raw, f'bodies[0].blocked_dofs = "{blocked}" is not allowed (allowed '
                      'characters from "xyzXYZ", each at most once)')


def test_bad_quaternion(raw, expect_error):
    raw["bodies"][0]["orientation"] = [1.0, 0.0, 0.0, 0.1]
    expect_error(raw, "bodies[0].orientation = [1.0, 0.0, 0.0, 0.1] is not a unit quaternion "
                      "(allowed (w, x, y, z) with |norm - 1| < 1e-6); its norm is 1.00498756")
    raw["bodies"][0]["orientation"] = [0, 0, 0, 0]
    expect_error(raw, "is not a unit quaternion")


def test_nearly_unit_quaternion_is_normalised(raw, expect_error):
    s = 1 + 9e-7
    raw["bodies"][0]["orientation"] = [0.6 * s, 0.0, 0.8 * s, 0.0]
    q = Case.from_dict(raw).bodies[0].orientation
    assert q == pytest.approx((0.6, 0.0, 0.8, 0.0), abs=1e-15)
    assert abs(sum(c * c for c in q) - 1.0) < 1e-15
    s = 1 + 1.1e-6
    raw["bodies"][0]["orientation"] = [0.6 * s, 0.0, 0.8 * s, 0.0]
    expect_error(raw, "bodies[0].orientation", "is not a unit quaternion")


# --- initial overlap --------------------------------------------------------------------------

def test_overlapping_spheres(raw, expect_error):
    raw["bodies"][1]["center"] = [0.0188, 0.0, 0.02]
    err = expect_error(raw, "cases/x.toml: bodies[0] and bodies[1] overlap by 0.0012 m",
                       "1 overlapping sphere pair(s) in all",
                       "set run.allow_initial_overlap = true")
    assert {"bodies[0]", "bodies[1]"} <= set(err.keys)


def test_touching_spheres_are_allowed(raw, expect_error):
    raw["bodies"][1]["center"] = [0.02, 0.0, 0.02]          # |d| = r1 + r2 exactly
    Case.from_dict(raw)
    raw["bodies"][1]["center"] = [0.02 * (1 - 1e-11), 0.0, 0.02]   # beyond the 1e-12 tolerance
    expect_error(raw, "bodies[0] and bodies[1] overlap by 2e-13 m")


def test_first_overlapping_pair_is_reported_and_all_are_counted(raw, expect_error):
    raw["bodies"] = [
        {"shape": "sphere", "center": [x, 0.0, 0.5], "radius": 0.01, "material": "glass"}
        for x in (0.0, 0.1, 0.115, 0.3, 0.31, 0.325)
    ]
    expect_error(raw, "bodies[1] and bodies[2] overlap by 0.005 m",
                 "3 overlapping sphere pair(s) in all")


def test_sphere_inside_box(raw, expect_error):
    raw["bodies"][0]["center"] = [0.0, 0.0, -0.004]         # 4 mm below the top face
    expect_error(raw, "cases/x.toml: bodies[0] (sphere) penetrates bodies[2] (box) by 0.014 m",
                 "its centre is inside the box")


def test_sphere_penetrating_box_from_outside(raw, expect_error):
    raw["bodies"][0]["center"] = [0.0, 0.0, 0.009]
    expect_error(raw, "bodies[0] (sphere) penetrates bodies[2] (box) by 0.001 m")
    raw["bodies"][0]["center"] = [0.105, 0.0, 0.005]        # off the top +x edge:
    expect_error(raw, "bodies[0] (sphere) penetrates bodies[2] (box) by 0.00293 m")  # R - 5e-3 sqrt2


def test_sphere_touching_box_is_allowed(raw):
    raw["bodies"][0]["center"] = [0.0, 0.0, 0.01]           # resting on the top face
    raw["bodies"][1]["center"] = [0.11, 0.0, 0.0]           # touching the +x face
    Case.from_dict(raw)


def test_rotated_box_overlap(raw, expect_error):
    """A long thin box turned 30 deg about z: only the correctly rotated box is hit."""
    c, s = math.cos(math.radians(15)), math.sin(math.radians(15))
    raw["bodies"][2].update(center=[0.0, 0.0, 0.0], half_size=[0.1, 0.005, 0.005],
                            orientation=[c, 0.0, 0.0, s])
    along = (math.cos(math.radians(30)), math.sin(math.radians(30)))
    raw["bodies"][0]["center"] = [0.08 * along[0], 0.08 * along[1], 0.014]  # 1 mm into the top
    raw["bodies"][1]["center"] = [0.08 * along[0], -0.08 * along[1], 0.014]  # clear of it
    expect_error(raw, "bodies[0] (sphere) penetrates bodies[2] (box) by 0.001 m",
                 "1 sphere(s) penetrate this box")


def test_allow_initial_overlap(raw):
    raw["bodies"][1]["center"] = [0.0188, 0.0, 0.02]
    raw["bodies"][0]["center"] = [0.0, 0.0, 0.0]
    raw["run"]["allow_initial_overlap"] = True
    case = Case.from_dict(raw)
    assert case.run.allow_initial_overlap is True


# --- name, kind, description ------------------------------------------------------------------

@pytest.mark.parametrize("name", ["Impact", "-x", "a b", "a/b", "", "x" * 65, "é"])
def test_bad_name(raw, expect_error, name):
    raw["name"] = name
    expect_error(raw, f'cases/x.toml: name = "{name}" is not allowed (allowed name matching '
                      "^[a-z0-9][a-z0-9._-]{0,63}$")


@pytest.mark.parametrize("name", ["a", "0", "impact-head-on", "x.y_z-1", "x" * 64])
def test_good_name(raw, name):
    raw["name"] = name
    assert Case.from_dict(raw).name == name


def test_unknown_kind(raw, expect_error):
    raw["kind"] = "triax"
    expect_error(raw, 'cases/x.toml: kind = "triax" is not a known kind (allowed: "dynamics", "triaxial", "biaxial", "shear")')


def test_not_a_table(expect_error):
    expect_error([1, 2], "a case must be a table of keys")
