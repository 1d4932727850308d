"""process.py with fake ``yade`` executables on PATH (no real YADE needed)."""

import os
import stat
import sys
import time

import pytest

from yadebridge.job import write_job
from yadebridge.process import KILL_GRACE_S, YadeNotFound, find_yade, run_yade_job, yade_version
from yb_helpers import head_on_job


def install_fake(monkeypatch, tmp_path, body, shebang="#!/bin/bash"):
    bindir = tmp_path / "bin"
    bindir.mkdir(exist_ok=True)
    exe = bindir / "yade"
    exe.write_text(shebang + "\n" + body)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", "%s%s%s" % (bindir, os.pathsep, os.environ["PATH"]))
    return exe


def job_file(tmp_path):
    return write_job(head_on_job(str(tmp_path), steps=10), tmp_path / "job.json")


def pid_alive(pid):
    try:
        with open("/proc/%d/status" % pid) as fh:
            state = [l for l in fh if l.startswith("State:")][0]
    except FileNotFoundError:
        return False
    return " Z " not in state and "zombie" not in state


def test_crash_gives_failed_with_the_log_tail(monkeypatch, tmp_path):
    install_fake(monkeypatch, tmp_path, """
echo "Welcome to Fake Yade"
for i in $(seq 1 50); do echo "noise line $i"; done
echo 'Traceback (most recent call last):' >&2
echo '  File "runner/main.py", line 1, in <module>' >&2
echo 'ZeroDivisionError: planted failure' >&2
exit 3
""")
    run = run_yade_job(job_file(tmp_path), tmp_path, timeout_s=30, progress=False)
    assert run.status == "failed" and run.returncode == 3
    assert "ZeroDivisionError: planted failure" in run.message
    assert "Traceback (most recent call last):" in run.message
    assert "noise line 50" in run.message and "noise line 10\n" not in run.message  # ~30 lines
    assert "planted failure" in run.log_path.read_text()
    assert run.records == {} and run.summary is None


def test_hang_is_killed_with_its_process_group(monkeypatch, tmp_path):
    pidfile = tmp_path / "child.pid"
    install_fake(monkeypatch, tmp_path, """
trap '' TERM                      # ignore SIGTERM: the runner must escalate to SIGKILL
sleep 300 &
echo $! > %s
echo "DEMVAL-PROGRESS 3 10"
sleep 300
""" % pidfile)
    t0 = time.monotonic()
    run = run_yade_job(job_file(tmp_path), tmp_path, timeout_s=1.0, progress=False)
    elapsed = time.monotonic() - t0
    assert run.status == "timeout"
    assert 1.0 <= elapsed < 1.0 + KILL_GRACE_S + 3.0
    assert "timeout of 1 s" in run.message and "step 3 of 10" in run.message
    child = int(pidfile.read_text())
    deadline = time.monotonic() + 5
    while pid_alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not pid_alive(child)


def test_timeout_returns_partial_records(monkeypatch, tmp_path):
    install_fake(monkeypatch, tmp_path, """
import json, sys, time
import numpy as np
out = json.load(open(sys.argv[-1]))["output_dir"]
with open(out + "/records.npz", "wb") as fh:
    np.savez(fh, step=np.arange(0, 50, 10), time=np.arange(5) * 1e-7)
print("DEMVAL-PROGRESS 40 100", flush=True)
time.sleep(300)
""", shebang="#!" + sys.executable)
    run = run_yade_job(job_file(tmp_path), tmp_path, timeout_s=2.0, progress=True)
    assert run.status == "timeout"
    assert list(run.records["step"]) == [0, 10, 20, 30, 40]
    assert "5 records recovered" in run.message


def test_exit_zero_without_summary_is_failed(monkeypatch, tmp_path):
    install_fake(monkeypatch, tmp_path, "echo 'did nothing'\nexit 0\n")
    run = run_yade_job(job_file(tmp_path), tmp_path, timeout_s=30, progress=False)
    assert run.status == "failed" and run.returncode == 0
    assert "summary.json" in run.message and "did nothing" in run.message


def test_stale_outputs_are_removed(monkeypatch, tmp_path):
    (tmp_path / "summary.json").write_text('{"status": "ok", "message": "old"}')
    (tmp_path / "records.npz").write_bytes(b"old")
    install_fake(monkeypatch, tmp_path, "exit 0\n")
    run = run_yade_job(job_file(tmp_path), tmp_path, timeout_s=30, progress=False)
    assert run.status == "failed" and run.summary is None and run.records == {}


def test_fake_receives_the_documented_command_line(monkeypatch, tmp_path):
    argfile = tmp_path / "args.txt"
    install_fake(monkeypatch, tmp_path, 'printf "%%s\\n" "$@" > %s\n' % argfile)
    path = job_file(tmp_path)
    run_yade_job(path, tmp_path, timeout_s=30, threads=3, progress=False)
    args = argfile.read_text().splitlines()
    assert args[:3] == ["-j3", "-x", "-n"]
    assert args[3].endswith("yadebridge/runner/__main__.py") and os.path.isfile(args[3])
    assert args[4] == str(path.resolve())


def test_yade_missing(monkeypatch, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    with pytest.raises(YadeNotFound, match="apt-get install -y yade"):
        find_yade()
    with pytest.raises(YadeNotFound, match="apt-get install -y yade"):
        run_yade_job(tmp_path / "job.json", tmp_path, timeout_s=5)
    with pytest.raises(YadeNotFound, match="apt-get install -y yade"):
        yade_version()


def test_yade_version_parses_and_caches(monkeypatch, tmp_path):
    counter = tmp_path / "calls"
    exe = install_fake(monkeypatch, tmp_path,
                       'echo x >> %s\necho "Yade version: 2099.01x "\n' % counter)
    assert yade_version() == "2099.01x"
    assert yade_version(str(exe)) == "2099.01x"
    assert counter.read_text().count("x") == 1


def test_bad_threads(tmp_path):
    with pytest.raises(ValueError, match="threads"):
        run_yade_job(tmp_path / "job.json", tmp_path, timeout_s=5, threads=0)
