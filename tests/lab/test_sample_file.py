"""A laboratory sample read from a file (``sample.file``): YADE's ``x y z r`` text export or a demval
packing; good files load the very state they hold, bad files get one clear error naming the file."""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from demval.case import Case, CaseError, load_case
from demval.case.loader import CASES_DIR
from demval.runs import resolve_case
from demval.lab import (FILE_OVERLAP_TOL, SampleError, read_sphere_text, sample_file_sha256, sample_state,
                        write_sphere_text)
from demval.results import read_results
from validation import baseline as B

TEXT = CASES_DIR / "packings" / "triaxial-120.txt"
PACKING = next(e for e in B.SUBSETS["ci"] if e.label == "triaxial-window").packing_file()


def _case_dict(**sample) -> dict:
    d = tomllib.loads((CASES_DIR / "triaxial-from-text.toml").read_text())
    d["sample"].update(sample)
    d["sample"] = {k: v for k, v in d["sample"].items() if v is not None}
    return d


def _case(tmp_path, text=None, **sample) -> Case:
    """The bundled case with ``sample`` changes, as if read from ``tmp_path/case.toml``."""
    if text is not None:
        (tmp_path / "spheres.txt").write_text(text)
        sample.setdefault("file", "spheres.txt")
    return Case.from_dict(_case_dict(**sample), source=tmp_path / "case.toml")


def _spheres():
    return read_sphere_text(TEXT, "test")


def _as_text(pos, radii) -> str:
    return "#format x_y_z_r\n" + "".join(f"{x!r} {y!r} {z!r} {r!r}\n" for (x, y, z), r in zip(pos.tolist(), radii.tolist()))


# --- good files -----------------------------------------------------------------------------------
def test_the_bundled_text_case_loads_the_file_s_spheres_in_its_walls():
    case = load_case("triaxial-from-text")
    state, contacts = sample_state(case)
    pos, radii = _spheres()
    assert contacts is None and len(state.pos) == 126
    assert np.array_equal(state.pos[6:], pos) and np.array_equal(state.radius[6:], radii)
    inner = np.array([state.pos[1, 0] - state.half_size[1, 0], state.pos[3, 1] - state.half_size[3, 1],
                      state.pos[5, 2] - state.half_size[5, 2]])
    assert np.allclose(inner, case.sample.box, rtol=0, atol=1e-15)  # walls at [0, box]
    assert np.all(state.material[:6] == 1) and np.all(state.material[6:] == 0)  # wall, sand


def test_text_round_trip_is_bit_exact_and_yade_s_header_is_read(tmp_path):
    pos, radii = _spheres()
    back = read_sphere_text(write_sphere_text(tmp_path / "x.txt", pos, radii), "t")
    assert np.array_equal(back[0], pos) and np.array_equal(back[1], radii)
    assert (tmp_path / "x.txt").read_text().startswith("#format x_y_z_r\n")


def test_a_packing_file_starts_the_loading_from_its_state_and_contacts(tmp_path):
    case = _case(tmp_path, file=str(PACKING), box=None)
    state, contacts = sample_state(case)
    final = read_results(PACKING).final
    assert np.array_equal(state.pos, final["bodies"]["pos"])
    assert np.array_equal(contacts["shear_force"], final["contacts"]["shear_force"])
    assert np.array_equal(contacts["id1"], final["contacts"]["id1"])


def test_the_file_s_bytes_key_the_packing_and_the_cache(tmp_path):
    pos, radii = _spheres()
    case = _case(tmp_path, _as_text(pos, radii))
    before = sample_file_sha256(case)
    (tmp_path / "spheres.txt").write_text(_as_text(pos * (1 + 1e-12), radii))
    assert sample_file_sha256(case) != before
    from demval.lab import packing_key
    from demval.cache import cache_key

    assert "sample_file_sha256" in cache_key(case, "ref")
    assert packing_key(case) != packing_key(load_case("triaxial-from-text"))


def test_a_case_without_preparation_runs_from_the_file(tmp_path):
    d = _case_dict(file=str(TEXT))
    d["stages"] = [s for s in d["stages"] if not s.get("prepare")]
    d["stages"][0]["stop"] = {"steps": 20}
    case = Case.from_dict(d, source=tmp_path / "case.toml")
    resolved = resolve_case(case, tmp_path / "out", progress=False)
    assert np.array_equal(resolved.state.pos[6:], _spheres()[0]) and resolved.contacts is None


# --- bad files: one clear error each --------------------------------------------------------------------
@pytest.mark.parametrize("text, words", [
    ("", "has no x y z r rows"),
    ("# only a comment\n", "has no x y z r rows"),
    ("0.01 0.01 0.01\n", "line 1: 3 columns, expected 4"),
    ("0.01 0.01 0.01 0.005 7\n", "5 columns"),
    ("0.01 0.01 zero 0.005\n", "is not four numbers"),
    ("0.01 0.01 0.01 -0.005\n", "r > 0"),
    ("0.01 0.01 nan 0.005\n", "finite"),
])
def test_malformed_text_files_are_refused_naming_the_line(tmp_path, text, words):
    with pytest.raises(SampleError, match=words) as err:
        sample_state(_case(tmp_path, text))
    assert "spheres.txt" in str(err.value) and "sample.file" in str(err.value)


def test_overlapping_spheres_are_refused(tmp_path):
    pos, radii = _spheres()
    pos = pos.copy()
    pos[1] = pos[0] + np.array([radii[0] + radii[1], 0, 0]) * (1 - 2 * FILE_OVERLAP_TOL)  # overlap 0.1 r
    with pytest.raises(SampleError, match="overlap by more than"):
        sample_state(_case(tmp_path, _as_text(pos, radii)))


def test_the_tolerance_admits_the_overlaps_of_a_compacted_packing():
    """The bundled file is a packing compacted to 10 kPa: its overlaps pass the check."""
    sample_state(load_case("triaxial-from-text"))


def test_a_sphere_outside_the_walls_is_refused(tmp_path):
    pos, radii = _spheres()
    pos = pos.copy()
    pos[3, 0] = -radii[3]  # centre on the left wall's face: half of it outside
    with pytest.raises(SampleError, match=r"stand out of the walls"):
        sample_state(_case(tmp_path, _as_text(pos, radii)))


def test_count_must_match_the_file(tmp_path):
    pos, radii = _spheres()
    with pytest.raises(SampleError, match="holds 119 spheres; sample.count = 120"):
        sample_state(_case(tmp_path, _as_text(pos[:-1], radii[:-1])))


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(SampleError, match="nosuch.txt: no such file"):
        sample_state(_case(tmp_path, file="nosuch.txt"))


def test_garbage_and_foreign_hdf5_files_are_refused(tmp_path):
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all")
    with pytest.raises(SampleError, match="not a readable demval packing"):
        sample_state(_case(tmp_path, file="junk.h5", box=None))
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(SampleError, match="not a readable demval packing"):
        sample_state(_case(tmp_path, file="other.h5", box=None))


def test_a_3d_packing_is_refused_by_a_biaxial_case(tmp_path):
    d = tomllib.loads((CASES_DIR / "biaxial-small.toml").read_text())
    d["sample"] = {k: v for k, v in d["sample"].items() if k not in ("radius", "radius_spread", "sieve", "box")}
    d["sample"].update(file=str(PACKING), count=120)
    with pytest.raises(SampleError, match="a 3D packing, the case is of kind 'biaxial'"):
        sample_state(Case.from_dict(d, source=tmp_path / "c.toml"))


def test_a_biaxial_text_sample_lies_in_its_plane(tmp_path):
    d = tomllib.loads((CASES_DIR / "biaxial-small.toml").read_text())
    d["sample"] = {k: v for k, v in d["sample"].items() if k not in ("radius", "radius_spread", "sieve")}
    d["sample"].update(file="discs.txt", count=2, box=[0.05, 0.05])
    (tmp_path / "discs.txt").write_text("0.01 0.01 0 0.005\n0.03 0.03 0.002 0.005\n")
    with pytest.raises(SampleError, match="sphere 1 has z = 0.002"):
        sample_state(Case.from_dict(d, source=tmp_path / "c.toml"))


@pytest.mark.parametrize("sample, words", [
    ({"file": "x.txt", "radius": 0.005}, r"sample.file is required \(radius and file given\)"),
    ({"file": "x.txt", "radius_spread": 0.1}, "sample.radius_spread is not used with sample.file"),
    ({"file": "x.h5"}, "sample.box is not used with the packing file"),
    ({"file": "x.txt", "box": None}, "missing required key sample.box"),
    ({"file": None}, r"sample.file is required \(none given\)"),
])
def test_the_schema_says_which_keys_go_with_a_file(sample, words):
    d = copy.deepcopy(_case_dict(**sample))
    with pytest.raises(CaseError, match=words):
        Case.from_dict(d, source=Path("case.toml"))
