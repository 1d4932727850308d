"""Fuzzing: mutated bundled cases and corrupted results files get a completed run or one clear
error, never a traceback.

* Case mutations (a number scaled, a key dropped, wrong types, extreme and non-finite numbers,
  ``--set`` with random key paths and values) go through the loader; what loads is resolved and run for a few steps
  on refdem. Allowed outcomes: a results file of docs/results.md, or a ``CaseError`` /
  ``RestartError`` / ``SampleError`` (each one line naming the source).
* Corrupted results files (truncated, bytes flipped, a dataset or attribute dropped, a dataset
  reshaped) go through ``read_results`` and, when they read, ``resolve_restart``: the file, or
  ``ResultsError`` / ``RestartError`` (naming the path).
"""
from __future__ import annotations

import copy
import shutil
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from demval.case import CaseError, Case, list_bundled_cases, load_case
from demval.case.loader import find_case
from demval.lab import SampleError
from demval.resolve import RestartError, resolve, resolve_restart
from demval.results import STATUSES, ResultsError, read_results

CASES = {name: tomllib.loads(find_case(name).read_text()) for name in list_bundled_cases()}
ELEMENTARY = sorted(n for n, raw in CASES.items() if raw.get("kind", "dynamics") == "dynamics")
CLEAR = (CaseError, RestartError, SampleError)
FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
                derandomize=True)  # the same examples every run: the suite stays deterministic

NASTY_NUMBERS = [0, -1, 1e308, -1e308, 1e-320, float("nan"), float("inf"), float("-inf"), 2**63, -2**70, 1e-300, 1e300]
SCALES = [0.5, 2.0, 0.9, 1.1, 10.0, 1e3, -1.0, 1e-3]
NASTY_VALUES = [*NASTY_NUMBERS, "x", "", True, [], [1, 2], [1e308, 0, 0], {"a": 1}, [[0, 0, 0]]]


def leaf_paths(value, prefix=()):
    """Every path (tuple of keys / indices) into a raw case dict, tables and lists included."""
    out = [prefix] if prefix else []
    if isinstance(value, dict):
        for k, v in value.items():
            out += leaf_paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += leaf_paths(v, (*prefix, i))
    return out


def dotted(path) -> str:
    text = ""
    for p in path:
        text += f"[{p}]" if isinstance(p, int) else (f".{p}" if text else str(p))
    return text


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(v), repr(v))
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ",".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ",".join(f"{k}={toml_value(x)}" for k, x in v.items()) + "}"
    return str(v)


@st.composite
def mutated_case(draw):
    name = draw(st.sampled_from(sorted(CASES)))
    raw = copy.deepcopy(CASES[name])
    paths = leaf_paths(raw)
    path = draw(st.sampled_from(paths))
    op = draw(st.sampled_from(["scale", "drop", "replace", "set", "scale"]))
    parent = raw
    for p in path[:-1]:
        parent = parent[p]
    if op == "scale":  # a plausible edit of a number: most of these load and run
        factor = draw(st.sampled_from(SCALES))
        old = parent[path[-1]]
        scale = lambda v: v * factor if isinstance(v, float) else v  # noqa: E731
        parent[path[-1]] = [scale(v) for v in old] if isinstance(old, list) else scale(old)
        return name, raw, []
    if op == "drop":
        del parent[path[-1]]
        return name, raw, []
    value = draw(st.sampled_from(NASTY_VALUES))
    if op == "replace":
        parent[path[-1]] = value
        return name, raw, []
    # a --set with a real or an invented key path
    key = dotted(path) if draw(st.booleans()) else dotted(path[:-1] + (draw(st.sampled_from(["nonsense", "x", "steps", "dt"])),))
    return name, None, [f"{key}={toml_value(value)}"]


def outcome_of_case(name, raw, overrides, tmp_path) -> str:
    """'refused' (one clear error), 'ran' (a results file) or raise what escaped."""
    from refdem.run import run_resolved

    try:
        case = Case.from_dict(raw, f"{name} (mutated)") if raw is not None else load_case(name, overrides)
        if case.kind != "dynamics":
            return "loaded"
        resolved = resolve(case)
    except CLEAR as exc:
        assert len(str(exc).splitlines()) == 1 and str(exc).split(":")[0], exc
        return "refused"
    resolved.steps, resolved.duration = 5, None  # a few steps: the point is the outcome, not the physics
    res = read_results(run_resolved(resolved, tmp_path / "fuzz.h5", progress=False))
    assert res.status in STATUSES and res.attrs["steps"] <= 5
    return "ran"


@FUZZ
@given(mutated_case())
def test_a_mutated_case_is_a_run_or_one_clear_error(tmp_path, mutation):
    name, raw, overrides = mutation
    with np.errstate(all="ignore"):
        assert outcome_of_case(name, raw, overrides, tmp_path) in ("refused", "ran", "loaded")


# --- results files ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def good_file(tmp_path_factory) -> Path:
    from refdem.run import run_resolved

    out = tmp_path_factory.mktemp("fuzz-results")
    return run_resolved(resolve(load_case("impact-head-on", ["run.steps=15"])), out / "ref.h5", progress=False)


def _datasets(path) -> list[str]:
    names = []
    with h5py.File(path, "r") as f:
        f.visititems(lambda n, obj: names.append(n) if isinstance(obj, h5py.Dataset) else None)
        names += [f"@{a}" for a in f.attrs]
    return sorted(names)


@st.composite
def corruption(draw, names):
    op = draw(st.sampled_from(["truncate", "flip", "drop", "reshape"]))
    if op == "truncate":
        return op, draw(st.floats(0.0, 0.999))
    if op == "flip":
        return op, draw(st.lists(st.tuples(st.floats(0.0, 0.999), st.integers(1, 255)), min_size=1, max_size=8))
    return op, draw(st.sampled_from(names))


def corrupt(src: Path, dst: Path, how) -> None:
    shutil.copy(src, dst)
    op, arg = how
    if op == "truncate":
        data = dst.read_bytes()
        dst.write_bytes(data[: int(len(data) * arg)])
    elif op == "flip":
        data = bytearray(dst.read_bytes())
        for where, mask in arg:
            data[int(len(data) * where)] ^= mask
        dst.write_bytes(bytes(data))
    else:
        with h5py.File(dst, "r+") as f:
            if arg.startswith("@"):
                del f.attrs[arg[1:]]
            elif op == "drop":
                del f[arg]
            else:
                value = f[arg][()]
                del f[arg]
                f[arg] = np.resize(np.asarray(value), (2, 2))


def test_results_file_corruptions_are_read_or_refused(good_file, tmp_path):
    names = _datasets(good_file)

    @FUZZ
    @given(corruption(names))
    def check(how):
        bad = tmp_path / "bad.h5"
        corrupt(good_file, bad, how)
        try:
            res = read_results(bad)
        except ResultsError as exc:
            assert str(bad) in str(exc) and len(str(exc).splitlines()) == 1
            return
        try:
            resolve_restart(load_case("impact-head-on"), bad)
        except (ResultsError, RestartError) as exc:
            assert str(bad) in str(exc)
        assert res.status in STATUSES

    check()
