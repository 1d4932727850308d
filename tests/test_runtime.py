"""The report's run-time table compares like with like: the seeds both engines ran, neither cached
nor failed; YADE-only noise seeds and the preparation are kept apart (validation/runtime.py)."""
from __future__ import annotations

import json

import pytest

from report_fixture import small_report
from validation.runner import Outcome, Task
from validation.runtime import case_run_times, table_rows


def _task(case, seed, engine):
    return Task(case=case, overrides=(), seed=seed, engine=engine, root=f"/tmp/runs/{case}")


def test_the_ratio_counts_only_seeds_run_on_both_engines():
    done = {_task("tri", 0, "prepare"): Outcome(cpu_s=5.0), _task("tri", 0, "ref"): Outcome(cpu_s=6.0),
            _task("tri", 0, "yade"): Outcome(cpu_s=3.0),
            _task("tri", 1, "prepare"): Outcome(cpu_s=4.0), _task("tri", 1, "ref"): Outcome(cpu_s=2.0),
            _task("tri", 1, "yade"): Outcome(cpu_s=1.0),
            # the noise floor: YADE alone on its own packings
            _task("tri", 1000, "prepare"): Outcome(cpu_s=4.5), _task("tri", 1000, "yade"): Outcome(cpu_s=7.0),
            # a cached refdem run is no measurement: its seed leaves the comparison
            _task("tri", 2, "ref"): Outcome(cpu_s=0.01, cached=True), _task("tri", 2, "yade"): Outcome(cpu_s=2.5),
            _task("one", 0, "ref"): Outcome(cpu_s=1.0), _task("one", 0, "yade"): Outcome(cpu_s=2.0),
            _task("bad", 0, "ref"): Outcome(cpu_s=1.0), _task("bad", 0, "yade"): Outcome(cpu_s=0.5, error="boom")}
    tri, one, bad, total = case_run_times(done)
    assert (tri.case, tri.seeds, tri.prepare_cpu_s, tri.ref_cpu_s, tri.yade_cpu_s) == ("tri", 2, 9.0, 8.0, 4.0)
    assert tri.other_cpu_s == pytest.approx(4.5 + 7.0 + 0.01 + 2.5)
    assert tri.ratio == 2.0 and tri.ratio_with_preparation == pytest.approx(17.0 / 4.0)
    assert one.ratio == 0.5 and one.ratio_with_preparation == 0.5
    assert bad.seeds == 0 and bad.ratio is None and bad.other_cpu_s == 1.5
    assert (total.case, total.seeds, total.ref_cpu_s, total.yade_cpu_s) == ("all", 3, 9.0, 6.0)
    rows = table_rows([t.to_dict() for t in (tri, bad)])
    assert rows[0] == ("tri", "2", "9.0", "8.0", "4.0", "2.00", "4.25", "14.0")
    assert rows[1][5:7] == ("–", "–")


def test_the_report_opens_with_the_run_time_table_of_its_own_runs():
    out = small_report()
    data = json.loads((out / "report.json").read_text())
    md, page = (out / "report.md").read_text(), (out / "index.html").read_text()
    assert md.index("## Run time") < md.index("## Cases") and "<h2 id='run-time'>Run time</h2>" in page
    by_case = {t["case"]: t for t in data["budget"]["case_cpu"]}
    for t in data["budget"]["case_cpu"][:-1]:  # each row recomputed from the report's list of runs
        runs = [r for r in data["runs"] if r["task"].rsplit(" seed ", 1)[0] == t["case"]]
        seeds = {r["seed"] for r in runs if r["engine"] == "ref" and not r["cached"] and not r["error"]}
        seeds &= {r["seed"] for r in runs if r["engine"] == "yade" and not r["cached"] and not r["error"]}
        assert t["seeds"] == len(seeds)
        for engine in ("ref", "yade"):
            cpu = sum(r["cpu_s"] for r in runs if r["engine"] == engine and r["seed"] in seeds)
            assert t[f"{engine}_cpu_s"] == pytest.approx(cpu)
        assert "| " + " | ".join(table_rows([t])[0]) + " |" in md
    assert set(by_case) >= {"impact-damped", "triaxial-tiny", "all"}
