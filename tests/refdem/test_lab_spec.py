"""The lab dict: one clear message per rule (source, field, allowed range), and scene checks."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from refdem.lab import LabSpecError, parse_lab
from refdem.lab.sample import lab_simulation, lattice_sample
from refdem.scene import MaterialTable

WALLS = {"left": 0, "right": 1, "bottom": 2, "top": 3, "back": 4, "front": 5}


def lab_dict(kind="triaxial"):
    z = ["idle", 0] if kind == "biaxial" else ["stress", 1e4]
    return {
        "kind": kind, "walls": dict(WALLS), "thickness": 0.01, "stress_update_every": 10,
        "stages": [
            {"name": "compaction", "control": [["stress", 1e4], ["stress", 1e4], z], "method": "walls",
             "max_vel": 1.0, "stress_damping": 0.25, "strain_damping": 0.99, "friction_deg": 0.0,
             "record_every": 100, "stop": {"max_steps": 2000, "unbalanced": 0.01, "stress_tolerance": 0.01}},
            {"name": "loading", "control": [["stress", 1e4], ["strain_rate", 0.05], z], "method": "walls",
             "friction_deg": 30.0, "record_every": 50, "stop": {"max_steps": 1000, "axial_strain": 0.15}},
        ],
    }


def test_contract_example_parses_with_tsc_defaults():
    spec = parse_lab(lab_dict())
    assert spec.walls == (0, 1, 2, 3, 4, 5) and spec.kind == "triaxial" and spec.stress_update_every == 10
    s0, s1 = spec.stages
    assert s0.stop.unbalanced == 0.01 and s0.stop.stress_tolerance == 0.01 and s0.stop.max_steps == 2000
    assert s1.control[1] == ("strain_rate", 0.05) and s1.stop.axial_strain == 0.15
    # TSC defaults where the stage says nothing
    assert (s1.max_vel, s1.stress_damping, s1.strain_damping) == (1.0, 0.25, 0.99)
    assert (s1.max_multiplier, s1.final_max_multiplier) == (1.001, 1.00001)
    assert list(s1.stress_axes) == [True, False, True]
    assert parse_lab(lab_dict("biaxial")).stages[0].control[2] == ("idle", 0.0)


def mutate(path, value, kind="triaxial"):
    d = lab_dict(kind)
    target = d
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return d


@pytest.mark.parametrize("path, value, fragment", [
    (("kind",), "shear", "lab.kind: must be one of triaxial, biaxial, got 'shear'"),
    (("walls", "top"), KeyError, "lab.walls.top: is required"),
    (("walls", "top"), 2, "lab.walls: the six walls must be six different bodies"),
    (("walls", "lid"), 7, "lab.walls: unknown key(s) 'lid'"),
    (("thickness",), -0.01, "lab.thickness: must be > 0, got -0.01"),
    (("stress_update_every",), 0, "lab.stress_update_every: must be an integer >= 1, got 0"),
    (("stages",), [], "lab.stages: must be a non-empty list"),
    (("stages", 0, "control"), [["stress", 1e4]] * 2, "lab.stages[0].control: must list 3 entries"),
    (("stages", 0, "control", 1), ["pressure", 1e4], "lab.stages[0].control[1] (axis y): must be [kind, value] with kind one of"),
    (("stages", 0, "control", 0), ["stress", -5.0], "lab.stages[0].control[0] (axis x): a stress goal must be > 0 Pa"),
    (("stages", 0, "control", 2), ["idle", 0], "lab.stages[0].control[2] (axis z): only the z axis of a biaxial test is idle"),
    (("stages", 0, "method"), "vibration", "lab.stages[0].method: must be one of walls, growth, got 'vibration'"),
    (("stages", 1, "method"), "growth", "lab.stages[1].method: growth (internal compaction) needs a stress goal"),
    (("stages", 0, "stress_damping"), 1.0, "lab.stages[0].stress_damping: must be >= 0 and < 1, got 1.0"),
    (("stages", 0, "max_vel"), 0.0, "lab.stages[0].max_vel: must be > 0, got 0.0"),
    (("stages", 0, "final_max_multiplier"), 1.01, "lab.stages[0].final_max_multiplier: must be <= max_multiplier"),
    (("stages", 0, "friction_deg"), 90.0, "lab.stages[0].friction_deg: must be >= 0 and < 90, got 90.0"),
    (("stages", 0, "record_every"), KeyError, "lab.stages[0].record_every: is required"),
    (("stages", 0, "stop", "stress_tolerance"), KeyError, "lab.stages[0].stop: 'unbalanced' and 'stress_tolerance' must be given together"),
    (("stages", 1, "stop", "axial_strain"), 1.5, "lab.stages[1].stop.axial_strain: must be > 0 and < 1, got 1.5"),
    (("stages", 1, "stop", "steps"), 2.5, "lab.stages[1].stop.steps: must be an integer >= 1, got 2.5"),
    (("stages", 1, "stop", "max_step"), 10, "lab.stages[1].stop: unknown key(s) 'max_step'"),
    (("stages", 1, "name"), "compaction", "lab.stages: stage names must be unique"),
])
def test_bad_lab_dict_names_the_field(path, value, fragment):
    with pytest.raises(LabSpecError) as err:
        parse_lab(mutate(path, value), "cases/tri.toml")
    assert str(err.value).startswith("cases/tri.toml: ")
    assert fragment in str(err.value)


def test_biaxial_z_must_be_idle():
    d = lab_dict("biaxial")
    d["stages"][0]["control"][2] = ["stress", 1e4]
    with pytest.raises(LabSpecError, match=r"control\[2\] \(axis z\): a biaxial test has idle z walls"):
        parse_lab(d)


MATS = MaterialTable(names=("sand",), young=np.array([5e7]), stiffness_ratio=np.array([0.5]),
                     friction_angle=np.array([0.5]), density=np.array([2600.0]))


def test_scene_checks_walls_thickness_and_biaxial_dofs():
    state, _ = lattice_sample((2, 2, 2))
    lab_simulation(state, MATS, lab_dict(), dt=1e-5)  # accepted as built

    thick = copy.deepcopy(state)
    thick.half_size[3, 1] = 0.006
    with pytest.raises(LabSpecError, match=r"lab.thickness: 0.01 m differs from the top wall's 2 x half_size\[y\] = 0.012 m \(body 3\)"):
        lab_simulation(thick, MATS, lab_dict(), dt=1e-5)

    loose = copy.deepcopy(state)
    loose.blocked[0] = False
    with pytest.raises(LabSpecError, match=r"lab.walls.left: body 0 must be fixed"):
        lab_simulation(loose, MATS, lab_dict(), dt=1e-5)

    d = lab_dict()
    d["walls"]["front"] = 6  # a sphere
    with pytest.raises(LabSpecError, match=r"lab.walls.front: body 6 is a sphere"):
        lab_simulation(state, MATS, d, dt=1e-5)
    d["walls"]["front"] = 99
    with pytest.raises(LabSpecError, match=r"lab.walls.front: body 99 does not exist"):
        lab_simulation(state, MATS, d, dt=1e-5)

    flat, _ = lattice_sample((2, 2, 1), kind="biaxial")
    lab_simulation(flat, MATS, lab_dict("biaxial"), dt=1e-5)
    flat.blocked[7, 2] = False
    with pytest.raises(LabSpecError, match=r"biaxial spheres must have the DOFs 'zXY' blocked; bodies \[7\]"):
        lab_simulation(flat, MATS, lab_dict("biaxial"), dt=1e-5)


def test_check_scene_rejects_crossed_walls():
    state, _ = lattice_sample((2, 2, 2))
    state.pos[[0, 1]] = state.pos[[1, 0]]
    with pytest.raises(LabSpecError, match=r"lab.walls: inner box size .* must be > 0 on every axis"):
        lab_simulation(state, MATS, lab_dict(), dt=1e-5)
