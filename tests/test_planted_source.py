"""Bugs planted in the compiled copy only (tests/planted_source.py), caught by the analytic checks
that run on the default, compiled path."""
from __future__ import annotations

import json
from pathlib import Path

from planted_source import planted_copy, run_python
from test_tangential_law import OBJECTIVITY

CASE = Path(__file__).parent / "analytic_cases" / "rotating-pair.toml"

_TURNING_PAIR = """
import json, os
from demval.case import load_case
from demval.engines import run_engine
from demval.resolve import resolve
from demval.results import read_results
from validation.analytic import rotating_pair_errors
assert os.environ.get("REFDEM_KERNELS", "numba") != "numpy"
case = load_case({case!r})
res = read_results(run_engine("ref", resolve(case), {out!r}, progress=False))
assert res.status == "ok", res.attrs["message"]
print(json.dumps(rotating_pair_errors(case, res)))
"""


def test_a_flipped_shear_rotation_in_the_compiled_pass_breaks_objectivity(tmp_path):
    copy = planted_copy("compiled_shear_rotation_flipped", tmp_path / "copy")
    out = run_python(copy, _TURNING_PAIR.format(case=str(CASE), out=str(tmp_path / "out")))
    assert out.returncode == 0, out.stderr[-3000:]
    errors = json.loads(out.stdout.strip().splitlines()[-1])
    assert max(errors.values()) > 100 * OBJECTIVITY, errors
