"""Faults from outside: the YADE child killed, demval interrupted (SIGINT) or terminated (SIGTERM)
during a refdem run, a YADE run, a report and a sweep. Every complete result that existed before is
intact and readable, nothing half-written carries a final name, the caches serve no broken file,
and a rerun completes. Tiny cases; demval runs as a child process (``python -m demval.cli``)."""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from demval.results import COMPLETE_STATUSES, read_results

HAVE_YADE = shutil.which("yade") is not None
needs_yade = pytest.mark.skipif(not HAVE_YADE, reason="the 'yade' executable is not on PATH")
DEMVAL = [sys.executable, "-m", "demval.cli"]
#: a run far longer than any test waits (stopped from outside well before its end)
LONG = ["--set", "run.steps=5000000"]


def digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def demval(*argv, check=True) -> subprocess.CompletedProcess:
    done = subprocess.run([*DEMVAL, *argv], capture_output=True, text=True, timeout=300)
    if check:
        assert done.returncode == 0, done.stderr
    return done


def _as_in_the_foreground() -> None:
    """In the child before exec: SIGINT back to its default. A test run started in the background
    of a shell without job control (a CI script's ``&``, ``nohup``) inherits SIGINT ignored, and
    Python then installs no KeyboardInterrupt for it: Ctrl-C would never reach demval."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(*argv) -> subprocess.Popen:
    return subprocess.Popen([*DEMVAL, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_as_in_the_foreground)


def wait_for(condition, proc, timeout=60.0, what="the condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        assert proc.poll() is None, f"demval ended early: {proc.communicate()}"
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"timed out waiting for {what}")


def children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (yade runs in a session of its own, still our child)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def no_half_written(folder: Path) -> None:
    """Every results file with a final name reads whole; temporary ones are hidden ``.part``s."""
    for path in folder.rglob("*.h5"):
        read_results(path)


#: how long an interrupted demval may take to unwind and exit: a hang detector, not a speed test
#: (on a 2-core machine at load 8, 60 s was once too short for a run interrupted in its first step)
EXIT_TIMEOUT_S = 180


def interrupted(proc, sig) -> str:
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=EXIT_TIMEOUT_S)
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err and "interrupted" in err
    return err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stopping_a_refdem_run_keeps_the_previous_result(tmp_path, sig):
    demval("run", "impact-head-on", "--out", str(tmp_path), "--quiet", "--set", "run.steps=30")
    path = tmp_path / "impact-head-on" / "ref.h5"
    before = digest(path)
    proc = start("run", "impact-head-on", "--out", str(tmp_path), "--quiet", *LONG)
    lock = tmp_path / "impact-head-on" / ".ref.h5.lock"
    wait_for(lambda: lock.exists() and f"pid {proc.pid}" in lock.read_text(), proc, what="the run to start")
    time.sleep(1.0)  # inside the stepping loop
    interrupted(proc, sig)
    assert digest(path) == before and read_results(path).status == "ok"
    no_half_written(tmp_path)
    assert not [p for p in (tmp_path / "impact-head-on").iterdir() if p.name.endswith(".part")]
    demval("run", "impact-head-on", "--out", str(tmp_path), "--quiet", "--set", "run.steps=40")
    assert read_results(path).attrs["steps"] == 40


def _start_long_yade(tmp_path) -> tuple[subprocess.Popen, int]:
    t0 = time.time()
    proc = start("run", "impact-head-on", "--engine", "yade", "--out", str(tmp_path), "--quiet", *LONG)
    log = tmp_path / "impact-head-on" / "yade" / "yade.log"  # the previous run's log, until this one starts

    def stepping():
        return (children(proc.pid) and log.exists() and log.stat().st_mtime >= t0
                and "DEMVAL-PROGRESS" in log.read_text(errors="replace"))

    wait_for(stepping, proc, timeout=120, what="yade to report progress")
    yade = children(proc.pid)
    assert len(yade) == 1
    return proc, yade[0]


@needs_yade
@pytest.mark.yade
def test_killing_the_yade_child_keeps_the_previous_result(tmp_path):
    demval("run", "impact-head-on", "--engine", "yade", "--out", str(tmp_path), "--quiet", "--set", "run.steps=30")
    path = tmp_path / "impact-head-on" / "yade.h5"
    before = digest(path)
    proc, yade = _start_long_yade(tmp_path)
    os.kill(yade, signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "Traceback" not in err
    assert re.search(r"yade: failed \d+ steps .* -> .*yade\.failed\.h5", out), out
    assert digest(path) == before and read_results(path).status == "ok"
    failed = read_results(tmp_path / "impact-head-on" / "yade.failed.h5")
    assert failed.status == "failed" and "exited with code -9" in failed.attrs["message"]
    demval("run", "impact-head-on", "--engine", "yade", "--out", str(tmp_path), "--quiet", "--set", "run.steps=40")
    assert read_results(path).attrs["steps"] == 40


@needs_yade
@pytest.mark.yade
def test_terminating_demval_during_a_yade_run_stops_yade_and_keeps_the_result(tmp_path):
    demval("run", "impact-head-on", "--engine", "yade", "--out", str(tmp_path), "--quiet", "--set", "run.steps=30")
    path = tmp_path / "impact-head-on" / "yade.h5"
    before = digest(path)
    proc, yade = _start_long_yade(tmp_path)
    interrupted(proc, signal.SIGTERM)
    deadline = time.monotonic() + 10
    while alive(yade) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(yade)
    assert digest(path) == before
    no_half_written(tmp_path)


def test_interrupting_a_report_keeps_its_cache(tmp_path):
    """A report interrupted while it prepares packings: its cached run is intact and still served."""
    from demval.engines import result_path
    from validation.report import default_plan, plan_tasks
    from demval.cache import cache_key, reusable
    from validation.runner import execute

    by_case = plan_tasks(default_plan(), tmp_path / "runs", ("ref",))
    task = next(t for ts in by_case.values() for t in ts if t.case == "impact-head-on" and t.engine == "ref")
    assert execute(task).error is None
    path = result_path(task.out_dir, "impact-head-on", "ref")
    before = digest(path)
    proc = start("report", "--out", str(tmp_path), "--engine", "ref", "--jobs", "1", "--quiet")
    wait_for(lambda: any(p.stat().st_size for p in tmp_path.glob("runs/*/seed-*/*/.packing-*.lock")), proc,
             what="a preparation to start")
    time.sleep(1.0)
    interrupted(proc, signal.SIGINT)
    assert digest(path) == before and reusable(path, cache_key(task.load(), "ref"))
    no_half_written(tmp_path)


def test_terminating_a_sweep_keeps_finished_points_and_a_rerun_completes(tmp_path):
    grid = ["sweep", "impact-head-on", "--grid", "dt_factor=0.02,0.04,0.06,0.08", "--set", "run.steps=8000",
            "--workers", "1", "--out", str(tmp_path), "--quiet"]
    proc = start(*grid)
    wait_for(lambda: any(tmp_path.glob("runs/*/impact-head-on/ref.h5")), proc, timeout=120, what="a first point")
    finished = {p: digest(p) for p in tmp_path.glob("runs/*/impact-head-on/ref.h5")}
    interrupted(proc, signal.SIGTERM)
    for p, d in finished.items():
        assert digest(p) == d and read_results(p).status in COMPLETE_STATUSES
    no_half_written(tmp_path)
    again = demval(*grid)
    m = re.search(r"(\d+) runs \((\d+) reused, 0 errors\)", again.stdout)
    assert m and int(m.group(1)) == 4 and int(m.group(2)) >= len(finished), again.stdout
    for p, d in finished.items():
        assert digest(p) == d
