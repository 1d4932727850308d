"""Every bundled elementary (dynamics) case on both engines: the files agree record by record."""
from __future__ import annotations

import shutil

import pytest

from demval.case import list_bundled_cases, load_case
from demval.engines import run_engine
from demval.resolve import resolve
from demval.results import read_results
from test_contact_law_matrix import TOLERANCE, worst_relative_difference

if shutil.which("yade") is None:
    pytest.skip("yade is not installed (apt-get install -y yade)", allow_module_level=True)

DYNAMICS = [name for name in list_bundled_cases() if load_case(name).kind == "dynamics"]


@pytest.mark.yade
@pytest.mark.parametrize("name", DYNAMICS)
def test_bundled_case_agrees(tmp_path, name):
    resolved = resolve(load_case(name))
    ref = read_results(run_engine("ref", resolved, tmp_path, progress=False))
    yade = read_results(run_engine("yade", resolved, tmp_path, progress=False))
    assert ref.attrs["case_sha256"] == yade.attrs["case_sha256"]
    assert (ref.series["step"].to_numpy() == yade.series["step"].to_numpy()).all()
    diff = worst_relative_difference(ref, yade)
    assert max(diff.values()) <= TOLERANCE, diff
