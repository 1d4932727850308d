"""Nothing lost: caches serve only what this very case, engine and source made, whole; a run that
does not complete never replaces a complete result; one writer per output folder; files get the
umask's mode. Each check is a function returning what it observed, run as is and with the fault
it guards against planted (tests/planted.py, ``FAULTS``), where it must see the fault."""
from __future__ import annotations

import hashlib
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from demval.case import load_case
from demval.results import attempt_path, read_results
from planted import plant_fault

CASE = Path(__file__).resolve().parents[2] / "cases" / "impact-head-on.toml"


def digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# --- the sweep: stale results -------------------------------------------------------------------------
def sweep_reuse_after_edit(tmp_path) -> dict:
    """Run two grid points of a case file, halve its ``young``, run the same sweep again: which
    runs were reused, and were they made with the new physics?"""
    from demval.sweep import execute, plan

    case_file = tmp_path / "impact-head-on.toml"
    case_file.write_text(CASE.read_text())
    runs = plan(str(case_file), {"dt_factor": [0.05, 0.1]}, ("run.steps=20",))
    first = [execute(run, tmp_path / "out", "ref") for run in runs]
    young = load_case(str(case_file)).materials["glass"].young
    case_file.write_text(case_file.read_text().replace("young =", f"young = {young / 2!r}  # was", 1))
    assert load_case(str(case_file)).materials["glass"].young == young / 2
    second = [execute(run, tmp_path / "out", "ref") for run in runs]
    new_sha = [load_case(str(case_file), list(run.overrides)).sha256() for run in runs]
    return dict(first=[r["reused"] for r in first], second=[r["reused"] for r in second],
                current=[read_results(r["path"]).attrs["case_sha256"] == sha for r, sha in zip(second, new_sha)])


def test_a_sweep_reruns_the_points_of_an_edited_case(tmp_path):
    seen = sweep_reuse_after_edit(tmp_path)
    assert seen == dict(first=[False, False], second=[False, False], current=[True, True])


def test_planted_stale_reuse_is_caught(tmp_path, monkeypatch):
    plant_fault(monkeypatch, "reuse_by_status")
    seen = sweep_reuse_after_edit(tmp_path)
    assert seen["second"] == [True, True] and seen["current"] == [False, False]


def test_a_sweep_reruns_after_the_engines_source_changed(tmp_path, monkeypatch):
    import demval.cache
    from demval.sweep import execute, plan

    run = plan("impact-head-on", {"dt_factor": [0.05, 0.1]}, ("run.steps=20",))[0]
    assert not execute(run, tmp_path, "ref")["reused"]
    assert execute(run, tmp_path, "ref")["reused"]
    monkeypatch.setattr(demval.cache, "code_fingerprint", lambda: "an edited refdem")
    assert not execute(run, tmp_path, "ref")["reused"]


# --- the report's cache ---------------------------------------------------------------------------------
def report_cache_after(tmp_path, damage) -> tuple[bool, str]:
    """A cached report run, its file damaged by ``damage(path)``, asked for again: (cached?, status)."""
    from validation.runner import Task, execute

    task = Task("impact-head-on", ("run.steps=20",), 0, "ref", str(tmp_path / "impact-head-on"))
    first = execute(task)
    assert first.error is None and not first.cached
    damage(first.path)
    again = execute(task)
    assert again.error is None, again.error
    try:
        status = read_results(again.path).status
    except Exception as exc:  # the builder would crash here
        status = type(exc).__name__
    return again.cached, status


def mark_failed(path):
    with h5py.File(path, "r+") as f:
        f.attrs["status"] = "failed"


def truncate(path):
    data = Path(path).read_bytes()
    Path(path).write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize("damage", [mark_failed, truncate])
def test_the_report_cache_serves_only_complete_readable_results(tmp_path, damage):
    assert report_cache_after(tmp_path, damage) == (False, "ok")


@pytest.mark.parametrize("damage", [mark_failed, truncate])
def test_planted_cache_of_broken_files_is_caught(tmp_path, monkeypatch, damage):
    plant_fault(monkeypatch, "cache_by_key_file")
    cached, status = report_cache_after(tmp_path, damage)
    assert cached and status in ("failed", "ResultsError")


def test_a_packing_is_reused_only_when_whole_and_made_by_this_source(tmp_path, monkeypatch):
    """prepare_packing: reused when its key (packing key + source) matches and it reads ok; made
    again when the source changed or the file is broken."""
    import refdem.run
    import demval.cache
    from demval.runs import prepare_packing

    case = load_case("triaxial-small")
    made = []

    def fake_prepare(resolved, path, progress=True):  # the preparation itself is not under test
        from demval.results import write_results

        made.append(path)
        st = resolved.state
        final = dict(bodies=dict(pos=st.pos, radius=st.radius, half_size=st.half_size, vel=st.vel,
                                 angvel=st.angvel, orientation=st.ori, material=st.material,
                                 blocked=st.blocked), time=0.0, step=0, dt=1e-6)
        attrs = dict(engine="refdem", engine_version="x", case_name=case.name, case_sha256=case.sha256(), seed=0,
                     dt=1e-6, steps=0, wall_time_s=0.0, status="ok", message="")
        series = dict(time=[0.0], step=[0], dt=[1e-6], kinetic_energy=[0.0], n_contacts=[0])
        return write_results(path, attrs, series, None, final)

    monkeypatch.setattr(refdem.run, "run_resolved", fake_prepare)
    path = prepare_packing(case, tmp_path, progress=False)
    assert prepare_packing(case, tmp_path, progress=False) == path and len(made) == 1
    truncate(path)
    assert prepare_packing(case, tmp_path, progress=False) == path and len(made) == 2
    monkeypatch.setattr(demval.cache, "code_fingerprint", lambda: "an edited refdem")
    prepare_packing(case, tmp_path, progress=False)
    assert len(made) == 3 and read_results(path).status == "ok"


# --- a run that does not complete -----------------------------------------------------------------------
def rerun_that_times_out(tmp_path) -> tuple[str, str, Path]:
    """A complete ref.h5, then a rerun of the same case that times out: (old digest, digest now,
    the path the rerun wrote)."""
    from demval.engines import run_engine
    from demval.resolve import resolve

    path = run_engine("ref", resolve(load_case("impact-head-on", ["run.steps=20"])), tmp_path, progress=False)
    before = digest(path)
    slow = resolve(load_case("impact-head-on", ["run.steps=200000", "run.timeout_s=0.2"]))
    written = run_engine("ref", slow, tmp_path, progress=False)
    assert read_results(written).status == "timeout"
    return before, digest(path), written


def test_a_rerun_that_does_not_complete_lands_beside_the_complete_file(tmp_path):
    before, after, written = rerun_that_times_out(tmp_path)
    path = tmp_path / "impact-head-on" / "ref.h5"
    assert before == after and read_results(path).status == "ok"
    assert written == attempt_path(path, "timeout") == tmp_path / "impact-head-on" / "ref.timeout.h5"


def test_planted_replacement_of_a_complete_file_is_caught(tmp_path, monkeypatch):
    plant_fault(monkeypatch, "failed_replaces_complete")
    before, after, written = rerun_that_times_out(tmp_path)
    assert before != after and written.name == "ref.h5"


def test_an_incomplete_file_is_replaced_by_the_next_run(tmp_path):
    """Without a complete file to protect, a run writes the ordinary name (and a later complete run
    replaces an incomplete one)."""
    from demval.engines import run_engine
    from demval.resolve import resolve

    slow = resolve(load_case("impact-head-on", ["run.steps=200000", "run.timeout_s=0.2"]))
    assert run_engine("ref", slow, tmp_path, progress=False).name == "ref.h5"
    path = run_engine("ref", resolve(load_case("impact-head-on", ["run.steps=20"])), tmp_path, progress=False)
    assert path.name == "ref.h5" and read_results(path).status == "ok"


# --- one writer per folder ------------------------------------------------------------------------------
HOLD = """
import sys, time
from demval.lock import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def test_a_busy_output_folder_is_refused_naming_the_holder(tmp_path, capsys):
    from demval.cli import main

    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path / "impact-head-on" / "ref.h5"), "30"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main(["run", "impact-head-on", "--out", str(tmp_path), "--quiet", "--set", "run.steps=5"]) == 2
        err = capsys.readouterr().err
        assert f"is in use by pid {holder.pid}" in err and "choose another --out" in err
        assert not (tmp_path / "impact-head-on" / "ref.h5").exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(["run", "impact-head-on", "--out", str(tmp_path), "--quiet", "--set", "run.steps=5"]) == 0


def _sweep_worker(out, queue):
    from demval.sweep import execute, plan

    runs = plan("impact-head-on", {"dt_factor": [0.02, 0.04]}, ("run.steps=400",))
    queue.put([execute(run, out, "ref")["reused"] for run in runs])


def runs_of_two_identical_sweeps(tmp_path) -> int:
    """Two identical sweeps of two points at once: how many runs executed (not reused)?"""
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_sweep_worker, args=(tmp_path, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    reused = [queue.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    return sum(not r for rows in reused for r in rows)


def test_two_identical_sweeps_run_each_point_once(tmp_path):
    assert runs_of_two_identical_sweeps(tmp_path) == 2


def test_planted_missing_lock_is_caught(tmp_path, monkeypatch):
    import demval.studies.sweep_run

    plant_fault(monkeypatch, "no_lock")
    original = demval.studies.sweep_run.resolved_run

    def slower(*args):  # both processes check before either has written
        time.sleep(0.5)
        return original(*args)

    monkeypatch.setattr(demval.studies.sweep_run, "resolved_run", slower)
    assert runs_of_two_identical_sweeps(tmp_path) == 4


# --- file modes ----------------------------------------------------------------------------------------
def test_results_and_job_files_get_the_umask_mode(tmp_path):
    from demval.engines import run_engine
    from demval.resolve import resolve
    from yadebridge.bridge import job_from_resolved
    from yadebridge.job import write_job

    old = os.umask(0o022)
    try:
        resolved = resolve(load_case("impact-head-on", ["run.steps=5"]))
        path = run_engine("ref", resolved, tmp_path, progress=False)
        job = write_job(job_from_resolved(resolved, tmp_path), tmp_path / "job.json")
        os.umask(0o077)
        private = run_engine("ref", resolve(load_case("impact-head-on", ["run.steps=6"])), tmp_path / "p", progress=False)
    finally:
        os.umask(old)
    assert [p.stat().st_mode & 0o777 for p in (path, job, private)] == [0o644, 0o644, 0o600]
    assert np.all(read_results(path).series["step"].to_numpy() == np.arange(6))
