"""The two-thread bench (bench/threads.py): the minimum over alternated rounds, the ratios, the page."""
from __future__ import annotations

import json

import pytest

import bench.threads as threads


def fake_runs(monkeypatch, walls):
    """Replace the engine runs by rows whose wall time comes from ``walls[(engine row, round)]``."""
    calls = []

    def row(kind, n, steps, threads_):
        name = {("refdem", 1): "refdem", ("refdem", 2): "refdem-2t", ("yade", 1): "yade", ("yade", 2): "yade-j2"}[
            (kind, threads_)]
        calls.append(name)
        wall = walls[(name, sum(c == name for c in calls))]
        return dict(engine=kind, steps=steps, wall_s=wall, cpu_s=wall * threads_)

    monkeypatch.setattr(threads, "prepare", lambda n, cache, progress=True: None)
    monkeypatch.setattr(threads, "run_refdem", lambda n, steps, cache, work, timeout, threads=1: row("refdem", n, steps, threads))
    monkeypatch.setattr(threads, "run_yade", lambda n, steps, cache, work, timeout, threads=1: row("yade", n, steps, threads))
    return calls


def test_minimum_over_rounds_and_ratios(tmp_path, monkeypatch):
    walls = {("refdem", 1): 1.0, ("refdem", 2): 0.8, ("refdem-2t", 1): 0.5, ("refdem-2t", 2): 0.7,
             ("yade", 1): 4.0, ("yade", 2): 3.0, ("yade-j2", 1): 2.0, ("yade-j2", 2): 2.5}
    calls = fake_runs(monkeypatch, walls)
    result = threads.run_threads([100], steps=10, out_dir=tmp_path, rounds=2, progress=False)
    assert calls == ["refdem", "refdem-2t", "yade", "yade-j2"] * 2  # alternated, round by round
    (row,) = result["table"]
    assert (row["refdem"], row["refdem-2t"], row["yade"], row["yade-j2"]) == pytest.approx((80.0, 50.0, 300.0, 200.0))
    assert row["refdem_2t_speedup"] == pytest.approx(1.6) and row["yade_j2_speedup"] == pytest.approx(1.5)
    assert row["yade_j2_over_refdem_2t"] == pytest.approx(4.0)
    page = (tmp_path / "bench" / "threads.md").read_text()
    assert "| 100 | 80.00 | 50.00 | 300.00 | 200.00 | 1.60 | 1.50 | **4.00** |" in page
    assert json.loads((tmp_path / "bench" / "threads.json").read_text())["table"] == result["table"]


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit):
        threads.main(["--sizes", "0"])
    with pytest.raises(SystemExit):
        threads.main(["--rounds", "0"])
