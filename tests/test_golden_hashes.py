"""scripts/golden_hashes.py: the hashes see one changed bit, and --compare names what differs."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import h5py
import numpy as np

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "golden_hashes.py"
spec = importlib.util.spec_from_file_location("golden_hashes", SCRIPT)
golden = importlib.util.module_from_spec(spec)
spec.loader.exec_module(golden)


def write(path, pos, wall_time=1.0, status="ok"):
    with h5py.File(path, "w") as f:
        f.attrs["status"] = status
        f.attrs["wall_time_s"] = wall_time
        f.create_group("series").create_dataset("time", data=np.arange(3.0))
        f.create_group("final").create_group("bodies").create_dataset("pos", data=pos)
    return path


def test_results_hashes_see_one_bit_and_ignore_the_wall_time(tmp_path):
    pos = np.array([[0.0, 0.1, 0.2]])
    base = golden.results_hashes(write(tmp_path / "a.h5", pos))
    assert set(base) == {"@status", "/series/time", "/final/bodies/pos"}  # wall_time_s is excluded
    assert golden.results_hashes(write(tmp_path / "b.h5", pos, wall_time=9.0)) == base
    flipped = pos.copy()
    flipped.view(np.uint64)[0, 1] ^= 1  # the last bit of one float
    other = golden.results_hashes(write(tmp_path / "c.h5", flipped))
    assert [k for k in base if base[k] != other[k]] == ["/final/bodies/pos"]
    # the same bytes in another dtype or shape are another dataset
    assert golden.dataset_hash(np.zeros(2, np.int64)) != golden.dataset_hash(np.zeros(2, np.float64))
    assert golden.dataset_hash(np.zeros((2, 1))) != golden.dataset_hash(np.zeros((1, 2)))


def test_differences_name_every_change_and_nothing_else(tmp_path):
    old = {"runs": {"a": {"/x": "1", "@s": "str:'ok'"}, "b": {"/y": "2"}}, "jobs": {"job/c": "h", "job/d": "k"}}
    assert golden.differences(old, old) == []
    new = {"runs": {"a": {"/x": "1", "@s": "str:'unstable'"}, "e": {"/y": "2"}}, "jobs": {"job/c": "h2", "job/d": "k"}}
    assert golden.differences(old, new) == [
        "runs a @s: str:'ok' -> str:'unstable'", "runs b: missing now", "runs e: new", "jobs job/c: job differs"]


def test_job_hash_is_canonical():
    assert golden.job_hash({"b": 1, "a": [1.5, None]}) == golden.job_hash({"a": [1.5, None], "b": 1})
    assert golden.job_hash({"a": 0.1}) != golden.job_hash({"a": 0.1 + 2**-56})


def test_compare_exits_nonzero_on_a_difference(tmp_path, monkeypatch, capsys):
    now = {"format": golden.FORMAT, "runs": {"a": {"/x": "1"}}, "jobs": {}}
    monkeypatch.setattr(golden, "golden", lambda: now)
    same, other = tmp_path / "same.json", tmp_path / "other.json"
    same.write_text(golden.json.dumps(now))
    other.write_text(golden.json.dumps({**now, "runs": {"a": {"/x": "2"}}}))
    assert golden.main(["--compare", str(same)]) == 0
    assert golden.main(["--compare", str(other)]) == 1
    assert "runs a /x: 2 -> 1" in capsys.readouterr().out
