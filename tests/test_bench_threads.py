"""The two-thread bench (bench/threads.py): the minimum over alternated rounds, the ratios, the page."""
from __future__ import annotations

import json

import pytest

import bench.threads as threads


def fake_runs(monkeypatch, walls):
    """Replace the engine runs by rows whose wall time comes from ``walls[(engine row, round)]``; each
    call is recorded with the law it was given."""
    calls = []

    def row(kind, n, steps, threads_, law):
        name = {("refdem", 1): "refdem", ("refdem", 2): "refdem-2t", ("yade", 1): "yade", ("yade", 2): "yade-j2"}[
            (kind, threads_)]
        calls.append((name, law))
        wall = walls[(name, sum(c == name for c, _ in calls))]
        return dict(engine=kind, steps=steps, wall_s=wall, cpu_s=wall * threads_, contacts_start=300, contacts_end=310)

    monkeypatch.setattr(threads, "prepare", lambda n, cache, progress=True, law="linear": calls.append(("prepare", law)))
    monkeypatch.setattr(threads, "run_refdem", lambda n, steps, cache, work, timeout, law="linear", threads=1:
                        row("refdem", n, steps, threads, law))
    monkeypatch.setattr(threads, "run_yade", lambda n, steps, cache, work, timeout, law="linear", threads=1:
                        row("yade", n, steps, threads, law))
    return calls


WALLS = {("refdem", 1): 1.0, ("refdem", 2): 0.8, ("refdem-2t", 1): 0.5, ("refdem-2t", 2): 0.7,
         ("yade", 1): 4.0, ("yade", 2): 3.0, ("yade-j2", 1): 2.0, ("yade-j2", 2): 2.5}


def test_minimum_over_rounds_and_ratios(tmp_path, monkeypatch):
    calls = fake_runs(monkeypatch, WALLS)
    result = threads.run_threads([100], steps=10, out_dir=tmp_path, rounds=2, progress=False)
    engines = [name for name, _ in calls]
    assert engines == ["prepare"] + ["refdem", "refdem-2t", "yade", "yade-j2"] * 2  # alternated, round by round
    assert {law for _, law in calls} == {"linear"}
    (row,) = result["table"]
    assert (row["refdem"], row["refdem-2t"], row["yade"], row["yade-j2"]) == pytest.approx((80.0, 50.0, 300.0, 200.0))
    assert row["refdem_2t_speedup"] == pytest.approx(1.6) and row["yade_j2_speedup"] == pytest.approx(1.5)
    assert row["yade_j2_over_refdem_2t"] == pytest.approx(4.0) and row["contacts"] == 305
    page = (tmp_path / "bench" / "threads.md").read_text()
    assert "| 100 | 305 | 80.00 | 50.00 | 300.00 | 200.00 | 1.60 | 1.50 | **4.00** |" in page
    assert json.loads((tmp_path / "bench" / "threads.json").read_text())["table"] == result["table"]


@pytest.mark.parametrize("law, case", [("hertz_mindlin", "triaxial-hertz"), ("moment", "triaxial-rolling")])
def test_the_law_reaches_every_run_and_names_the_files(tmp_path, monkeypatch, law, case):
    calls = fake_runs(monkeypatch, WALLS)
    assert threads.main(["--sizes", "100", "--steps", "10", "--law", law, "--out", str(tmp_path)]) == 0
    assert len(calls) == 9 and {given for _, given in calls} == {law}
    assert f"--law {law}`, case {case} scaled" in (tmp_path / "bench" / f"threads-{law}.md").read_text()
    assert json.loads((tmp_path / "bench" / f"threads-{law}.json").read_text())["law"] == law
    assert not (tmp_path / "bench" / "threads.json").exists()


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit):
        threads.main(["--sizes", "0"])
    with pytest.raises(SystemExit):
        threads.main(["--rounds", "0"])
    with pytest.raises(SystemExit):
        threads.main(["--law", "hertz"])
