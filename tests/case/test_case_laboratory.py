"""The laboratory kinds ``triaxial`` and ``biaxial``: one test per rule, messages asserted."""

from __future__ import annotations

import copy
import json
import math

import pytest

from demval.case import AxisControl, Case, CaseError, Sample, Stage, StopRule, load_case
from demval.case import kinds
from demval.case.errors import Invalid
from demval.case.kinds import Kind
from demval.case.laboratory import SAMPLE, STAGE
from demval.case.loader import CASES_DIR
from demval.case.schema import STRING, Refused

MATERIALS = {
    "sand": {"young": 5e7, "stiffness_ratio": 0.5, "friction_deg": 30.0, "density": 2600.0},
    "wall": {"young": 5e7, "stiffness_ratio": 0.5, "friction_deg": 0.0, "density": 2600.0},
}

TRIAXIAL = {
    "name": "lab",
    "kind": "triaxial",
    "materials": MATERIALS,
    "sample": {"count": 50, "radius": 0.005, "radius_spread": 0.2, "box": [0.06, 0.06, 0.06],
               "material": "sand", "wall_material": "wall"},
    "numerics": {"dt_factor": 0.5, "timestepper": "global_stiffness", "damping": 0.2},
    "stages": [
        {"name": "compaction", "prepare": True, "x": {"stress": 1e4}, "y": {"stress": 1e4},
         "z": {"stress": 1e4}, "friction_deg": 0.0, "record_every": 500,
         "stop": {"unbalanced": 0.01, "stress_tolerance": 0.01, "max_steps": 60000}},
        {"name": "loading", "x": {"stress": 1e4}, "y": {"strain_rate": 0.1},
         "z": {"stress": 1e4}, "friction_deg": 30.0, "record_every": 50,
         "stop": {"axial_strain": 0.05}},
    ],
}


def _biaxial() -> dict:
    d = copy.deepcopy(TRIAXIAL)
    d["kind"] = "biaxial"
    d["sample"]["box"] = [0.1, 0.1]
    for stage in d["stages"]:
        del stage["z"]
    return d


BIAXIAL = _biaxial()


@pytest.fixture
def tri() -> dict:
    """A valid raw triaxial case: a preparation stage, then axial loading."""
    return copy.deepcopy(TRIAXIAL)


@pytest.fixture
def bi() -> dict:
    """The same as a biaxial case (2D box, no z controls)."""
    return copy.deepcopy(BIAXIAL)


@pytest.fixture(params=["triaxial", "biaxial"])
def lab(request) -> dict:
    """Each of the two valid raw laboratory cases."""
    return copy.deepcopy(TRIAXIAL if request.param == "triaxial" else BIAXIAL)


# --- the valid cases ----------------------------------------------------------------------------

def test_triaxial_reads_into_its_dataclasses(tri):
    case = Case.from_dict(tri)
    assert case.kind == "triaxial" and case.bodies == ()
    assert case.sample == Sample(count=50, radius=0.005, radius_spread=0.2, sieve=None,
                                 box=(0.06, 0.06, 0.06), material="sand", wall_material="wall",
                                 wall_thickness=0.01, disc_mass=False)
    assert case.sections["sample"] is case.sample and case.sections["stages"] is case.stages
    first, second = case.stages
    assert isinstance(first, Stage) and first.prepare and not second.prepare
    assert second.y == AxisControl("strain_rate", 0.1) and second.x == AxisControl("stress", 1e4)
    assert second.stop == StopRule(max_steps=1_000_000, steps=None, axial_strain=0.05,
                                   unbalanced=None, stress_tolerance=None)
    # TSC defaults
    assert (second.method, second.max_vel, second.stress_damping, second.strain_damping,
            second.max_multiplier, second.final_max_multiplier) == (
        "walls", 1.0, 0.25, 0.99, 1.001, 1.00001)
    assert case.numerics.stress_update_every == 10
    assert case.run.steps is None and case.run.duration is None and case.run.record_every == 1


def test_biaxial_has_no_z_and_an_idle_control(bi):
    case = Case.from_dict(bi)
    assert case.sample.box == (0.1, 0.1)
    assert all(s.z is None for s in case.stages)
    assert case.stages[1].control == (("stress", 1e4), ("strain_rate", 0.1), ("idle", 0.0))
    assert case.stages[1].axes == (case.stages[1].x, case.stages[1].y, None)


def test_triaxial_control_lists_three_axes(tri):
    stage = Case.from_dict(tri).stages[1]
    assert stage.control == (("stress", 1e4), ("strain_rate", 0.1), ("stress", 1e4))
    assert all(type(v) is float for _, v in stage.control)


def test_dynamics_case_has_no_laboratory_sections(raw):
    case = Case.from_dict(raw)
    assert case.sample is None and case.stages == ()
    assert case.numerics.stress_update_every is None
    assert "stress_update_every" not in case.to_dict()["numerics"]


@pytest.mark.parametrize("name, kind, count", [("triaxial-small", "triaxial", 200),
                                               ("biaxial-small", "biaxial", 200)])
def test_bundled_laboratory_cases(name, kind, count):
    case = load_case(name)
    assert case.name == name and case.kind == kind and case.sample.count == count
    assert [s.name for s in case.stages] == ["compaction", "loading"]
    assert case.stages[0].prepare and case.stages[0].friction_deg == 0.0
    assert case.stages[1].y == AxisControl("strain_rate", 0.1)
    assert case.stages[1].stop.axial_strain == 0.05 and case.stages[1].friction_deg == 30.0
    assert case.materials["wall"].friction_deg == 0.0 and case.sample.wall_material == "wall"
    assert case.numerics.timestepper == "global_stiffness" and case.numerics.damping == 0.2
    assert Case.from_dict(case.to_dict()) == case


# --- resolved dict, hash -------------------------------------------------------------------------

def test_to_dict_round_trip_through_json(lab):
    case = Case.from_dict(lab)
    d = case.to_dict()
    assert "bodies" not in d
    assert "steps" not in d["run"] and "duration" not in d["run"]
    assert d["stages"][1]["y"] == {"strain_rate": 0.1}
    assert "friction_deg" in d["stages"][1] and "steps" not in d["stages"][1]["stop"]
    again = Case.from_dict(json.loads(json.dumps(d)))
    assert again == case and again.sha256() == case.sha256()


def test_equivalent_inputs_hash_equal(tri):
    a = Case.from_dict(tri)
    tri["stages"][0]["x"] = {"stress": 10000}         # int
    del tri["stages"][1]["stop"]["axial_strain"]
    tri["stages"][1]["stop"] = {"axial_strain": 0.05, "max_steps": 1_000_000}   # the default
    tri["sample"]["wall_material"] = "wall"
    b = Case.from_dict(tri)
    assert a == b and a.sha256() == b.sha256()


@pytest.mark.parametrize("path, value", [
    ("stages[1].stop.axial_strain", 0.06), ("stages[0].x.stress", 2e4),
    ("sample.count", 51), ("numerics.stress_update_every", 5), ("stages[1].prepare", True),
])
def test_any_change_changes_the_hash(tri, set_path, path, value):
    a = Case.from_dict(tri).sha256()
    if path == "stages[1].prepare":
        tri["stages"].append(copy.deepcopy(tri["stages"][1]) | {"name": "more"})
    assert Case.from_dict(set_path(tri, path, value)).sha256() != a


def test_wall_material_defaults_to_the_sphere_material(tri):
    del tri["sample"]["wall_material"]
    case = Case.from_dict(tri)
    assert case.sample.wall_material == "sand"
    assert case.to_dict()["sample"]["wall_material"] == "sand"


def test_radius_spread_defaults_to_zero(tri):
    del tri["sample"]["radius_spread"]
    sample = Case.from_dict(tri).sample
    assert sample.radius_spread == 0.0 and sample.radius_range == (0.005, 0.005)


def test_body_count_and_auto_body_records(tri):
    case = Case.from_dict(tri)
    assert case.body_count == 56 and case.records_bodies          # 50 spheres + 6 walls <= 100
    tri["sample"]["count"] = 95
    case = Case.from_dict(tri)
    assert case.body_count == 101 and not case.records_bodies


# --- core keys the laboratory kinds refuse or change ----------------------------------------------

def test_bodies_are_refused_naming_the_kind(lab, expect_error):
    kind = lab["kind"]
    lab["bodies"] = [{"shape": "sphere", "center": [0, 0, 0], "radius": 0.01,
                      "material": "sand"}]
    err = expect_error(lab, f'cases/x.toml: bodies is not allowed for kind "{kind}": the sample '
                            "is generated from [sample] (remove the [[bodies]] tables)")
    assert err.keys == ("bodies",)


def test_even_an_empty_bodies_list_is_refused(lab, expect_error):
    lab["bodies"] = []
    expect_error(lab, f'bodies is not allowed for kind "{lab["kind"]}"')


@pytest.mark.parametrize("key, value", [("steps", 1000), ("duration", 1.0)])
def test_run_length_is_refused(lab, expect_error, key, value):
    lab["run"] = {key: value}
    expect_error(lab, f'cases/x.toml: run.{key} is not allowed for kind "{lab["kind"]}": its '
                      "stages set the run length (use stages[i].stop)")


def test_run_table_is_optional_and_keeps_its_other_keys(tri):
    tri["run"] = {"record_bodies": True, "timeout_s": 60.0}
    case = Case.from_dict(tri)
    assert case.run.record_bodies is True and case.run.timeout_s == 60.0


def test_run_length_is_still_required_for_dynamics(raw, expect_error):
    del raw["run"]["steps"]
    expect_error(raw, "exactly one of run.duration / run.steps is required (both missing)")


def test_stress_update_every_range(tri, expect_error):
    tri["numerics"]["stress_update_every"] = 0
    expect_error(tri, "numerics.stress_update_every = 0 is out of range (allowed "
                      "stress_update_every >= 1)")
    tri["numerics"]["stress_update_every"] = 1
    assert Case.from_dict(tri).numerics.stress_update_every == 1


def test_stress_update_every_is_unknown_for_dynamics(raw, expect_error):
    raw["numerics"]["stress_update_every"] = 10
    expect_error(raw, "unknown key numerics.stress_update_every (allowed: dt, dt_factor, "
                      "timestepper, damping, damp_gravity, gravity, skin)")


@pytest.mark.parametrize("table, message", [
    ("sample", "missing required table [sample]"),
    ("stages", "missing required table [[stages]]"),
    ("numerics", "missing required table [numerics]"),
])
def test_missing_laboratory_tables(lab, expect_error, table, message):
    del lab[table]
    expect_error(lab, f"cases/x.toml: {message}")


def test_laboratory_sections_are_unknown_for_dynamics(raw, expect_error):
    raw["sample"] = copy.deepcopy(TRIAXIAL["sample"])
    expect_error(raw, "unknown key sample (allowed: name, description, kind, seed, materials, "
                      "bodies, numerics, run, monitors, contact)")


def test_top_level_keys_of_a_laboratory_case(tri, expect_error):
    tri["colour"] = 1
    expect_error(tri, "unknown key colour (allowed: name, description, kind, seed, materials, "
                      "bodies, numerics, run, monitors, contact, sample, stages)")


# --- [sample] -------------------------------------------------------------------------------------

def test_sample_unknown_key(tri, expect_error):
    tri["sample"]["radius_std"] = 0.1
    expect_error(tri, "unknown key sample.radius_std (allowed: count, file, radius, radius_spread, "
                      "sieve, box, material, wall_material, wall_thickness, disc_mass, boundary)")


SAMPLE_RANGES = [
    ("sample.count", [1, 0, 1_000_001], [2, 1_000_000], "2 <= count <= 1e6"),
    ("sample.radius", [0.0, -0.005], [1e-4], "radius > 0"),
    ("sample.radius_spread", [-0.01, 1.0], [0.0, 0.99], "0 <= radius_spread < 1"),
    ("sample.wall_thickness", [0.0, -0.01], [1e-4], "wall_thickness > 0"),
]


@pytest.mark.parametrize("path, refused, accepted, allowed", SAMPLE_RANGES,
                         ids=[r[0] for r in SAMPLE_RANGES])
def test_sample_range(tri, expect_error, set_path, path, refused, accepted, allowed):
    for value in refused:
        expect_error(set_path(copy.deepcopy(tri), path, value),
                     f"cases/x.toml: {path} = {value!r} is out of range (allowed {allowed})")
    for value in accepted:
        Case.from_dict(set_path(copy.deepcopy(tri), path, value))


def test_count_must_be_an_integer(tri, expect_error):
    tri["sample"]["count"] = 200.0
    expect_error(tri, "sample.count = 200.0 has the wrong type: expected an integer")


def test_radius_and_sieve_both_given(tri, expect_error):
    tri["sample"]["sieve"] = [[0.005, 1.0]]
    expect_error(tri, "cases/x.toml: exactly one of sample.radius / sample.sieve / sample.file is "
                      "required (radius and sieve given)")


def test_radius_and_sieve_both_missing(tri, expect_error):
    del tri["sample"]["radius"]
    expect_error(tri, "exactly one of sample.radius / sample.sieve / sample.file is required (none given)")


def _sieve(tri: dict, rows) -> dict:
    del tri["sample"]["radius"], tri["sample"]["radius_spread"]
    tri["sample"]["sieve"] = rows
    return tri


def test_sieve_is_read(tri):
    sample = Case.from_dict(_sieve(tri, [[0.004, 0.3], [0.006, 0.7]])).sample
    assert sample.sieve == ((0.004, 0.3), (0.006, 0.7)) and sample.radius is None
    assert sample.radius_spread is None and sample.radius_range == (0.004, 0.006)
    assert Case.from_dict(Case.from_dict(_sieve(copy.deepcopy(TRIAXIAL), [[0.005, 1]])).to_dict())


@pytest.mark.parametrize("rows", [[], [0.004, 0.3], [[0.004]], [[0.004, 0.3, 1.0]],
                                  [[0.004, "a"]], "fine"])
def test_sieve_wrong_type(tri, expect_error, rows):
    expect_error(_sieve(tri, rows), "sample.sieve = ", "has the wrong type: expected a non-empty "
                                    "list of [radius, volume fraction] rows of 2 numbers")


def test_sieve_not_finite(tri, expect_error):
    expect_error(_sieve(tri, [[0.004, math.nan]]), "sample.sieve = [[0.004, nan]] is not finite")


@pytest.mark.parametrize("row", [[0.0, 1.0], [-0.004, 1.0], [0.004, 0.0], [0.004, -1.0]])
def test_sieve_row_range(tri, expect_error, row):
    expect_error(_sieve(tri, [[0.006, 0.5], row]),
                 f"cases/x.toml: sample.sieve[1] = {row!r} is out of range (allowed [radius, "
                 "volume fraction] with radius > 0 and volume fraction > 0)".replace("'", ""))


def test_sieve_fractions_sum_to_one(tri, expect_error):
    expect_error(_sieve(copy.deepcopy(tri), [[0.004, 0.3], [0.006, 0.6]]),
                 "cases/x.toml: sample.sieve volume fractions sum to 0.9 (allowed: they sum to 1 "
                 "within 1e-9)")
    expect_error(_sieve(copy.deepcopy(tri), [[0.004, 0.5], [0.006, 0.5 + 2e-9]]),
                 "sample.sieve volume fractions sum to 1.000000002")
    Case.from_dict(_sieve(copy.deepcopy(tri), [[0.004, 0.5], [0.006, 0.5 + 5e-10]]))
    Case.from_dict(_sieve(copy.deepcopy(tri), [[0.004, 0.1]] * 10))     # 0.1 x 10 != 1.0 exactly


def test_radius_spread_with_a_sieve(tri, expect_error):
    d = _sieve(copy.deepcopy(tri), [[0.005, 1.0]])
    d["sample"]["radius_spread"] = 0.2
    expect_error(d, "cases/x.toml: sample.radius_spread = 0.2 is not used with sample.sieve (the "
                    "sieve gives the radii; remove it or set it to 0)")
    d["sample"]["radius_spread"] = 0.0
    assert Case.from_dict(d).sample.radius_spread is None


@pytest.mark.parametrize("box", [[0.06], [0.06, 0.06, 0.06, 0.06], 0.06, "big"])
def test_box_wrong_type(tri, expect_error, box):
    tri["sample"]["box"] = box
    expect_error(tri, "sample.box = ", "has the wrong type: expected a list of 3 or 2 numbers")


def test_box_not_finite(tri, expect_error):
    tri["sample"]["box"] = [0.06, math.inf, 0.06]
    expect_error(tri, "sample.box = [0.06, inf, 0.06] is not finite")


def test_triaxial_box_has_three_sides(tri, expect_error):
    tri["sample"]["box"] = [0.06, 0.06]
    expect_error(tri, 'cases/x.toml: sample.box = [0.06, 0.06] has the wrong length for kind '
                      '"triaxial": expected 3 numbers [w, h, d]')


def test_biaxial_box_has_two_sides(bi, expect_error):
    bi["sample"]["box"] = [0.1, 0.1, 0.1]
    expect_error(bi, 'cases/x.toml: sample.box = [0.1, 0.1, 0.1] has the wrong length for kind '
                     '"biaxial": expected 2 numbers [w, h] (the depth is 1 m)')


@pytest.mark.parametrize("side", [0.012, 0.0, -0.06])
def test_box_must_exceed_the_largest_diameter(tri, expect_error, side):
    tri["sample"]["box"] = [0.06, side, 0.06]      # largest diameter 2 * 0.005 * 1.2 = 0.012
    expect_error(tri, f"cases/x.toml: sample.box = [0.06, {side!r}, 0.06] is too small: every "
                      "side must exceed the largest sphere diameter 0.012 m")
    tri["sample"]["box"] = [0.06, 0.0121, 0.06]
    Case.from_dict(tri)


def test_box_check_uses_the_largest_sieve_class(tri, expect_error):
    d = _sieve(tri, [[0.004, 0.5], [0.01, 0.5]])
    d["sample"]["box"] = [0.06, 0.02, 0.06]
    expect_error(d, "every side must exceed the largest sphere diameter 0.02 m")


@pytest.mark.parametrize("key", ["material", "wall_material"])
def test_sample_materials_must_exist(tri, expect_error, key):
    tri["sample"][key] = "clay"
    err = expect_error(tri, f'cases/x.toml: sample.{key} = "clay" names no material (allowed: '
                            "sand, wall)")
    assert err.keys == (f"sample.{key}",)


def test_disc_mass_is_biaxial_only(tri, bi, expect_error):
    tri["sample"]["disc_mass"] = True
    expect_error(tri, 'cases/x.toml: sample.disc_mass = true is for kind "biaxial" only (kind '
                      '"triaxial" has sphere masses)')
    tri["sample"]["disc_mass"] = False
    Case.from_dict(tri)
    bi["sample"]["disc_mass"] = True
    assert Case.from_dict(bi).sample.disc_mass is True


# --- [[stages]] -----------------------------------------------------------------------------------

def test_stage_unknown_key(tri, expect_error):
    tri["stages"][1]["rate"] = 0.1
    expect_error(tri, "unknown key stages[1].rate (allowed: name, prepare, x, y, z, method, "
                      "max_vel, stress_damping, strain_damping, max_multiplier, "
                      "final_max_multiplier, friction_deg, record_every, stop, dt_factor, moment_law)")


def test_stages_may_not_be_empty(tri, expect_error):
    tri["stages"] = []
    expect_error(tri, "cases/x.toml: stages is empty (at least 1 [[stages]] table is required)")


@pytest.mark.parametrize("name", ["Loading", "-load", "", "a" * 33, "two words", "load.1"])
def test_stage_name_pattern(tri, expect_error, name):
    tri["stages"][1]["name"] = name
    expect_error(tri, f"stages[1].name = {json.dumps(name)} is not allowed (allowed name "
                      r"matching ^[a-z0-9][a-z0-9_-]{0,31}$")


def test_stage_names_accepted(tri):
    tri["stages"][1]["name"] = "a" * 32
    tri["stages"][0]["name"] = "0_pre-load"
    Case.from_dict(tri)


def test_stage_names_are_unique(tri, expect_error):
    tri["stages"][1]["name"] = "compaction"
    err = expect_error(tri, 'cases/x.toml: stages[1].name = "compaction" repeats stages[0].name '
                            "(stage names must be unique)")
    assert err.keys == ("stages[1].name", "stages[0].name")


def test_axis_both_given(tri, expect_error):
    tri["stages"][1]["y"] = {"stress": 1e4, "strain_rate": 0.1}
    expect_error(tri, "cases/x.toml: exactly one of stages[1].y.stress / stages[1].y.strain_rate "
                      "is required (both given)")


def test_axis_neither_given(tri, expect_error):
    tri["stages"][1]["x"] = {}
    expect_error(tri, "exactly one of stages[1].x.stress / stages[1].x.strain_rate is required "
                      "(both missing)")


def test_axis_unknown_key(tri, expect_error):
    tri["stages"][1]["y"] = {"rate": 0.1}
    expect_error(tri, "unknown key stages[1].y.rate (allowed: stress, strain_rate)")


def test_axis_must_be_a_table(tri, expect_error):
    tri["stages"][1]["x"] = 1e4
    expect_error(tri, "stages[1].x = 10000.0 has the wrong type: expected a table [stages.x]")


@pytest.mark.parametrize("value", [0.0, -1e4])
def test_stress_goal_is_positive(tri, expect_error, value):
    tri["stages"][0]["z"] = {"stress": value}
    expect_error(tri, f"cases/x.toml: stages[0].z.stress = {value!r} is out of range (allowed "
                      "stress > 0)")


@pytest.mark.parametrize("rate", [-0.05, 0.0, 10.0])
def test_strain_rate_any_finite_sign(tri, rate):
    tri["stages"][1]["y"] = {"strain_rate": rate}
    assert Case.from_dict(tri).stages[1].y == AxisControl("strain_rate", rate)


def test_strain_rate_not_finite(tri, expect_error):
    tri["stages"][1]["y"] = {"strain_rate": math.nan}
    expect_error(tri, "stages[1].y.strain_rate = nan is not finite (allowed finite numbers)")


@pytest.mark.parametrize("axis", ["x", "y"])
def test_x_and_y_are_required(lab, expect_error, axis):
    del lab["stages"][1][axis]
    err = expect_error(lab, f"cases/x.toml: missing required key stages[1].{axis} (allowed "
                            "{ stress = Pa } with stress > 0, or { strain_rate = 1/s })")
    assert err.keys == (f"stages[1].{axis}",)


def test_triaxial_requires_z(tri, expect_error):
    del tri["stages"][1]["z"]
    expect_error(tri, 'cases/x.toml: missing required key stages[1].z (kind "triaxial" controls '
                      "x, y and z: allowed { stress = Pa } with stress > 0, or "
                      "{ strain_rate = 1/s })")


def test_biaxial_refuses_z(bi, expect_error):
    bi["stages"][1]["z"] = {"stress": 1e4}
    expect_error(bi, 'cases/x.toml: stages[1].z is not allowed for kind "biaxial" (its z walls '
                     "are idle at z = +-0.5 m; control x and y only)")


def test_method_choice(tri, expect_error):
    tri["stages"][0]["method"] = "radius"
    expect_error(tri, 'stages[0].method = "radius" is not allowed (allowed: "walls", "growth")')


def test_growth_needs_stresses(lab, expect_error):
    lab["stages"][1]["method"] = "growth"
    err = expect_error(lab, 'cases/x.toml: stages[1].method = "growth" requires a stress on '
                            "every axis (stages[1].y is a strain_rate; radius growth servoes the "
                            "mean stress, the walls stay fixed)")
    assert set(err.keys) == {"stages[1].method", "stages[1].y"}


def test_growth_with_stresses(lab):
    lab["stages"][0]["method"] = "growth"
    assert Case.from_dict(lab).stages[0].method == "growth"


STAGE_RANGES = [
    ("stages[0].max_vel", [0.0, -1.0], [1e-6, 100.0], "max_vel > 0"),
    ("stages[0].stress_damping", [-0.01, 1.0], [0.0, 0.99], "0 <= stress_damping < 1"),
    ("stages[0].strain_damping", [-0.01, 1.0], [0.0, 0.999], "0 <= strain_damping < 1"),
    ("stages[0].max_multiplier", [1.0, 0.9, 1.11], [1.1, 1.0001], "1 < max_multiplier <= 1.1"),
    ("stages[0].final_max_multiplier", [1.0, 1.2], [1.000001, 1.001],
     "1 < final_max_multiplier <= 1.1"),
    ("stages[0].friction_deg", [-0.1, 90.0], [0.0, 89.9], "0 <= friction_deg < 90"),
    ("stages[0].record_every", [0, -1], [1], "record_every >= 1"),
    ("stages[1].stop.max_steps", [0, 10**9 + 1], [1, 10**9], "1 <= max_steps <= 1e9"),
    ("stages[1].stop.steps", [0, 10**9 + 1], [1], "1 <= steps <= 1e9"),
    ("stages[1].stop.axial_strain", [0.0, 1.0, -0.1], [1e-6, 0.999], "0 < axial_strain < 1"),
    ("stages[0].stop.unbalanced", [0.0, -0.01], [1e-9], "unbalanced > 0"),
    ("stages[0].stop.stress_tolerance", [0.0, -0.01], [1e-9], "stress_tolerance > 0"),
]


@pytest.mark.parametrize("path, refused, accepted, allowed", STAGE_RANGES,
                         ids=[r[0] for r in STAGE_RANGES])
def test_stage_range(tri, expect_error, set_path, path, refused, accepted, allowed):
    for value in refused:
        expect_error(set_path(copy.deepcopy(tri), path, value),
                     f"cases/x.toml: {path} = {value!r} is out of range (allowed {allowed})")
    for value in accepted:
        Case.from_dict(set_path(copy.deepcopy(tri), path, value))


def test_final_multiplier_within_the_first(tri, expect_error):
    tri["stages"][0]["max_multiplier"] = 1.001
    tri["stages"][0]["final_max_multiplier"] = 1.002
    expect_error(tri, "cases/x.toml: stages[0].final_max_multiplier = 1.002 exceeds "
                      "stages[0].max_multiplier = 1.001 (allowed 1 < final_max_multiplier <= "
                      "max_multiplier)")
    tri["stages"][0]["final_max_multiplier"] = 1.001
    Case.from_dict(tri)


def test_friction_is_optional(tri):
    del tri["stages"][1]["friction_deg"]
    case = Case.from_dict(tri)
    assert case.stages[1].friction_deg is None
    assert "friction_deg" not in case.to_dict()["stages"][1]


def test_prepare_defaults_to_false(tri):
    del tri["stages"][0]["prepare"]
    assert not Case.from_dict(tri).stages[0].prepare


def test_preparation_stages_come_first(tri, expect_error):
    tri["stages"].append(copy.deepcopy(tri["stages"][0]) | {"name": "again"})
    expect_error(tri, "cases/x.toml: stages[2].prepare = true follows the non-preparation stage "
                      "stages[1] (preparation stages must come first)")


def test_a_stage_must_follow_the_preparation(tri, expect_error):
    tri["stages"][1]["prepare"] = True
    expect_error(tri, "cases/x.toml: every stage is a preparation stage (prepare = true); at "
                      "least one non-preparation stage must follow them (stages[1] is the last)")


def test_no_preparation_stage_is_fine(tri):
    tri["stages"][0]["prepare"] = False
    assert not any(s.prepare for s in Case.from_dict(tri).stages)


# --- [stages.stop] --------------------------------------------------------------------------------

NO_RULE = ("cases/x.toml: stages[1].stop has no stop rule (give at least one of "
           "stages[1].stop.steps, stages[1].stop.axial_strain, stages[1].stop.unbalanced with "
           "stages[1].stop.stress_tolerance; max_steps only bounds a stage)")


def test_stop_table_missing(tri, expect_error):
    del tri["stages"][1]["stop"]
    expect_error(tri, NO_RULE)


def test_max_steps_alone_is_no_rule(tri, expect_error):
    tri["stages"][1]["stop"] = {"max_steps": 1000}
    expect_error(tri, NO_RULE)


def test_stop_unknown_key(tri, expect_error):
    tri["stages"][1]["stop"]["strain"] = 0.1
    expect_error(tri, "unknown key stages[1].stop.strain (allowed: max_steps, steps, "
                      "axial_strain, unbalanced, stress_tolerance)")


@pytest.mark.parametrize("given, missing", [("unbalanced", "stress_tolerance"),
                                            ("stress_tolerance", "unbalanced")])
def test_unbalanced_and_tolerance_come_together(tri, expect_error, given, missing):
    del tri["stages"][0]["stop"][missing]
    err = expect_error(tri, f"cases/x.toml: stages[0].stop.{given} requires "
                            f"stages[0].stop.{missing} (the rule is unbalanced force <= "
                            "unbalanced and every stressed axis within stress_tolerance of its "
                            "goal)")
    assert err.keys == (f"stages[0].stop.{given}", f"stages[0].stop.{missing}")


def test_steps_within_max_steps(tri, expect_error):
    tri["stages"][1]["stop"] = {"steps": 5001, "max_steps": 5000}
    expect_error(tri, "cases/x.toml: stages[1].stop.steps = 5001 exceeds stages[1].stop.max_steps "
                      "= 5000 (the stage would always end at max_steps)")
    tri["stages"][1]["stop"]["steps"] = 5000
    assert Case.from_dict(tri).stages[1].stop.steps == 5000


def test_several_rules_at_once(tri):
    tri["stages"][1]["stop"] = {"steps": 100, "axial_strain": 0.1, "unbalanced": 0.01,
                                "stress_tolerance": 0.02, "max_steps": 200}
    stop = Case.from_dict(tri).stages[1].stop
    assert stop == StopRule(max_steps=200, steps=100, axial_strain=0.1, unbalanced=0.01,
                            stress_tolerance=0.02)


# --- overrides ----------------------------------------------------------------------------------

@pytest.mark.parametrize("override, get, expected", [
    ("stages[1].stop.axial_strain=0.02", lambda c: c.stages[1].stop.axial_strain, 0.02),
    ("stages.1.stop.steps=10", lambda c: c.stages[1].stop.steps, 10),
    ("sample.count=150", lambda c: c.sample.count, 150),
    ("stages[0].x.stress=2e4", lambda c: c.stages[0].x, AxisControl("stress", 2e4)),
    ("stages[1].y.stress=3e3", lambda c: c.stages[1].y, AxisControl("stress", 3e3)),
    ("stages[1].y={strain_rate = -0.05}", lambda c: c.stages[1].y,
     AxisControl("strain_rate", -0.05)),
    ("stages[1].method=walls", lambda c: c.stages[1].method, "walls"),
    ("numerics.stress_update_every=1", lambda c: c.numerics.stress_update_every, 1),
    ("sample.box=[0.07, 0.06, 0.06]", lambda c: c.sample.box, (0.07, 0.06, 0.06)),
    ("run.timeout_s=60", lambda c: c.run.timeout_s, 60.0),
])
def test_override_values(override, get, expected):
    assert get(load_case("triaxial-small", [override])) == expected


def test_setting_a_stress_removes_the_strain_rate():
    case = load_case("triaxial-small", ["stages[1].y.stress=3e3"])
    assert case.to_dict()["stages"][1]["y"] == {"stress": 3e3}


def test_switching_to_a_sieve_keeps_the_spread_rule(in_repo):
    message = str(_load_error("triaxial-small", ["sample.sieve=[[0.005, 1.0]]"]))
    assert message == ("cases/triaxial-small.toml (with --set sample.sieve=[[0.005, 1.0]]): "
                       "sample.radius_spread = 0.2 is not used with sample.sieve (the sieve "
                       "gives the radii; remove it or set it to 0)")
    case = load_case("triaxial-small", ["sample.sieve=[[0.005, 1.0]]", "sample.radius_spread=0"])
    assert case.sample.radius is None and case.sample.sieve == ((0.005, 1.0),)


@pytest.fixture
def in_repo(monkeypatch):
    """Run from the repository root, so bundled cases are named ``cases/<name>.toml``."""
    monkeypatch.chdir(CASES_DIR.parent)


def _load_error(name, overrides) -> CaseError:
    with pytest.raises(CaseError) as info:
        load_case(name, overrides)
    return info.value


@pytest.mark.parametrize("name, override, message", [
    ("triaxial-small", "run.steps=10", 'run.steps is not allowed for kind "triaxial": its stages '
                                       "set the run length (use stages[i].stop)"),
    ("biaxial-small", "run.duration=1.0", 'run.duration is not allowed for kind "biaxial": its '
                                          "stages set the run length"),
    ("triaxial-small", "bodies[0].radius=0.01", 'bodies is not allowed for kind "triaxial": the '
                                                "sample is generated from [sample]"),
    ("biaxial-small", "stages[1].z.stress=1e4", 'stages[1].z is not allowed for kind "biaxial"'),
    ("triaxial-small", "stages[2].name=more", "stages[2] does not exist (the file has 2 stages); "
                                              "--set cannot create new list elements"),
    ("triaxial-small", "stages[1].stop.strain=0.1", "unknown key stages[1].stop.strain (allowed: "
                                                    "max_steps, steps, axial_strain,"),
    ("triaxial-small", "sample.count=1", "sample.count = 1 is out of range (allowed "
                                         "2 <= count <= 1e6)"),
    ("triaxial-small", "stages[0].x.stress=-1", "stages[0].x.stress = -1 is out of range"),
    ("biaxial-small", "sample.disc_mass=yes", 'sample.disc_mass = "yes" has the wrong type'),
])
def test_override_errors_name_the_override(in_repo, name, override, message):
    text = str(_load_error(name, [override]))
    assert text.startswith(f"cases/{name}.toml (with --set {override}): {message}"), text


# --- the schema pieces --------------------------------------------------------------------------

def test_refused_key_refuses_every_value():
    node = Refused("bodies", STRING, default=(), kind="k", why="because")
    assert not node.required and node.default == ()
    for value in ((), [], "x", None):
        with pytest.raises(Invalid, match=r'^bodies is not allowed for kind "k": because$'):
            node.read(value, "bodies")


def test_replaces_must_name_core_keys():
    with pytest.raises(ValueError, match="replaces .*'sample'.* not core keys"):
        kinds.register_kind(Kind("odd", doc="x", replaces=(SAMPLE,)))
    assert "odd" not in kinds.kind_names()


def test_axis_control_writes_itself_as_in_the_file():
    assert AxisControl("stress", 1e4).to_dict() == {"stress": 1e4}
    assert AxisControl("strain_rate", -0.1).to_dict() == {"strain_rate": -0.1}


def test_stage_table_documents_tsc_defaults():
    defaults = {e.name: e.default for e in STAGE.entries if hasattr(e, "default")}
    assert defaults["max_vel"] == 1.0 and defaults["stress_damping"] == 0.25
    assert defaults["strain_damping"] == 0.99 and defaults["max_multiplier"] == 1.001
    assert defaults["final_max_multiplier"] == 1.00001


def _rolling_two_preparations(tri: dict) -> dict:
    """``tri`` with a rolling block on the sand and a second (frictionless) preparation stage."""
    tri["materials"]["sand"]["rolling"] = {"alpha_kr": 1.0, "alpha_ktw": 1.0, "eta_roll": 0.1, "form": "incremental"}
    settle = copy.deepcopy(tri["stages"][0])
    settle["name"] = "settle"
    tri["stages"].insert(1, settle)
    return tri


def test_moment_law_off_on_every_preparation_stage(tri):
    d = _rolling_two_preparations(tri)
    for stage in d["stages"][:2]:
        stage["moment_law"] = False
    case = Case.from_dict(d)
    assert [s.moment_law for s in case.stages] == [False, False, None]


def test_moment_law_off_on_some_preparation_stages_only(tri, expect_error):
    d = _rolling_two_preparations(tri)
    d["stages"][1]["moment_law"] = False
    expect_error(d, "stages[0].moment_law must be false as stages[1].moment_law is: the preparation runs with one "
                    "moment law")


def test_moment_law_off_after_a_frictional_stage(tri, expect_error):
    d = _rolling_two_preparations(tri)
    d["stages"][1]["friction_deg"] = 20.0
    for stage in d["stages"][:2]:
        stage["moment_law"] = False
    expect_error(d, "stages[1].moment_law = false is for a frictionless preparation only; the stage compacts with "
                    "friction 20")
