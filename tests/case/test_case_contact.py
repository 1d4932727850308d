"""The ``[contact]`` table: the choice of contact law, its material keys and its damping keys."""

from __future__ import annotations

import pytest

from demval.case import Case, list_bundled_cases, load_case

import copy
from pathlib import Path

SOURCE = Path("cases/x.toml")


def _hertz(raw: dict, **contact) -> dict:
    raw = copy.deepcopy(raw)
    raw["contact"] = {"model": "hertz_mindlin", **contact}
    m = raw["materials"]["glass"]
    del m["stiffness_ratio"]
    m["poisson"] = 0.22
    return raw


def test_linear_is_the_default_and_leaves_the_case_dict_unchanged(raw):
    case = Case.from_dict(raw, SOURCE)
    assert case.contact.model == "linear" and case.contact.is_default
    assert "contact" not in case.to_dict()  # so the hash of every linear case is what it was
    explicit = Case.from_dict({**raw, "contact": {"model": "linear"}}, SOURCE)
    assert explicit == case and explicit.sha256() == case.sha256()


def test_hertz_case_round_trips(raw):
    case = Case.from_dict(_hertz(raw, restitution=0.5, restitution_shear=0.7), SOURCE)
    assert case.contact.model == "hertz_mindlin" and case.contact.restitution_shear == 0.7
    assert case.materials["glass"].poisson == 0.22 and case.materials["glass"].stiffness_ratio is None
    d = case.to_dict()
    assert d["contact"] == {"model": "hertz_mindlin", "restitution": 0.5, "restitution_shear": 0.7}
    assert Case.from_dict(d, SOURCE) == case


@pytest.mark.parametrize("contact, fragment", [
    ({"restitution": 0.5, "beta_s": 0.1},
     "contact.restitution and contact.beta_s mix the two damping families (allowed: restitution / "
     "restitution_shear, or beta_n / beta_s)"),
    ({"restitution_shear": 0.5, "beta_n": 0.1}, "contact.restitution_shear and contact.beta_n mix"),
    ({"restitution": 1.5}, "contact.restitution = 1.5 is out of range (allowed 0.05 <= restitution <= 1)"),
    ({"beta_n": -0.1}, "contact.beta_n = -0.1 is out of range (allowed 0 <= beta_n <= 10)"),
    ({"model": "hertz"}, 'contact.model = "hertz" is not allowed (allowed: "linear", "hertz_mindlin")'),
    ({"en": 0.5}, "unknown key contact.en (allowed: model, restitution, restitution_shear, beta_n, beta_s)"),
])
def test_bad_contact_keys_name_the_key(raw, contact, fragment, expect_error):
    expect_error(_hertz(raw, **contact), fragment)


def test_a_key_of_the_other_law_is_an_error(raw, expect_error):
    hertz = _hertz(raw)
    hertz["materials"]["glass"]["stiffness_ratio"] = 0.25
    expect_error(hertz, 'materials.glass.stiffness_ratio is not allowed with contact.model = "hertz_mindlin" '
                         "(it needs poisson: allowed -1 < poisson <= 0.5)")
    raw["materials"]["glass"]["poisson"] = 0.3
    expect_error(raw, 'materials.glass.poisson is not allowed with contact.model = "linear" (it needs '
                       "stiffness_ratio: allowed 0 < stiffness_ratio <= 100)")


def test_each_law_requires_its_material_key(raw, expect_error):
    hertz = _hertz(raw)
    del hertz["materials"]["glass"]["poisson"]
    expect_error(hertz, 'missing required key materials.glass.poisson (required by contact.model = '
                         '"hertz_mindlin"; allowed -1 < poisson <= 0.5)')
    del raw["materials"]["glass"]["stiffness_ratio"]
    expect_error(raw, "missing required key materials.glass.stiffness_ratio (required by contact.model = "
                       '"linear"')


def test_linear_law_refuses_viscous_damping_keys(raw, expect_error):
    raw["contact"] = {"beta_n": 0.1}
    expect_error(raw, 'contact.beta_n is not allowed with contact.model = "linear"')


def test_hertz_refuses_moment_blocks(raw, expect_error):
    hertz = _hertz(raw)
    hertz["materials"]["glass"]["rolling"] = {"alpha_kr": 1.0}
    expect_error(hertz, 'materials.glass.rolling is not allowed with contact.model = "hertz_mindlin"')


def test_override_switches_the_law():
    case = load_case("impact-head-on")
    assert case.contact.model == "linear"
    assert all(load_case(name).contact.model in ("linear", "hertz_mindlin") for name in list_bundled_cases())
