"""Launching YADE on a job file: process group, progress bar, timeout, collection of results.

One run is::

    yade -j<threads> -x -n <yadebridge/runner/__main__.py> <job.json>

started in its own process group (``start_new_session``) with the job's directory as working
directory. stdout and stderr are merged and streamed line by line into ``workdir/yade.log``; the
runner's ``DEMVAL-PROGRESS <step> <total>`` lines drive a tqdm bar. On timeout the whole process
group is terminated (SIGTERM, then SIGKILL after a grace period) and whatever ``records.npz`` the
runner had flushed is returned. Any processes left in the group after yade exits are killed too.

``threads > 1`` lets YADE's interaction loop run on several OpenMP threads: faster for large
packings, but the force summation order changes from run to run, so results are *not*
reproducible (yade-formulas §0). Comparisons use ``threads=1``.

Parallel runs are safe: each yade process picks the first free port for its remote-access
servers (``bind`` is atomic) and the runner shuts them down at startup (see
:mod:`yadebridge.runner.main`).
"""

from __future__ import annotations

import functools
import os
import shutil
import signal
import subprocess
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .job import (FINAL_STATE_FILE, PROGRESS_TAG, RECORDS_FILE, SUMMARY_FILE, read_json,
                  read_records)

__all__ = ["YadeNotFound", "YadeRun", "find_yade", "yade_version", "run_yade_job",
           "RUNNER_SCRIPT", "INSTALL_HINT"]

#: the fixed program executed inside yade (the entry point of the package yadebridge/runner/)
RUNNER_SCRIPT = Path(__file__).with_name("runner") / "__main__.py"
INSTALL_HINT = "install it with: apt-get install -y yade"
#: lines of the log quoted in the message of a failed run
LOG_TAIL_LINES = 30
#: seconds between SIGTERM and SIGKILL when a run is stopped
KILL_GRACE_S = 3.0


class YadeNotFound(RuntimeError):
    """The ``yade`` executable is not on PATH (the message gives the install command)."""


@dataclass
class YadeRun:
    """Outcome of one yade run.

    status : "ok" | "unstable" (a runner monitor fired; records up to that step) |
             "failed" (non-zero exit or no summary; message = log tail) | "timeout"
    records : the arrays of records.npz (possibly partial, possibly empty)
    final_state, summary : the runner's JSON outputs, or None if not written
    """

    status: str
    message: str
    returncode: int | None
    wall_time_s: float
    records: dict[str, np.ndarray] = field(default_factory=dict)
    final_state: dict | None = None
    summary: dict | None = None
    log_path: Path | None = None


def find_yade() -> str:
    """Absolute path of ``yade`` on PATH; raises :class:`YadeNotFound` otherwise."""
    path = shutil.which("yade")
    if path is None:
        raise YadeNotFound("the 'yade' executable was not found on PATH; " + INSTALL_HINT)
    return path


def _resolve(yade: str) -> str:
    if os.sep in yade:
        if not os.access(yade, os.X_OK):
            raise YadeNotFound("%s is not an executable file; %s" % (yade, INSTALL_HINT))
        return yade
    if yade == "yade":
        return find_yade()
    path = shutil.which(yade)
    if path is None:
        raise YadeNotFound("%r was not found on PATH; %s" % (yade, INSTALL_HINT))
    return path


#: seconds ``yade --version`` may take
VERSION_TIMEOUT_S = 30.0


@functools.lru_cache(maxsize=None)
def _version_of(path: str) -> str:
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=VERSION_TIMEOUT_S,
                             stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return "unknown ('%s --version' did not answer within %g s)" % (path, VERSION_TIMEOUT_S)
    except OSError as exc:
        return "unknown ('%s --version' failed: %s)" % (path, exc)
    text = (out.stdout + out.stderr).strip()
    for line in text.splitlines():
        if line.lower().startswith("yade version:"):
            return line.split(":", 1)[1].strip()
    return "unknown ('%s --version' exited %s and printed %r)" % (path, out.returncode, text[-200:])


def yade_version(yade: str = "yade") -> str:
    """YADE's version string from ``yade --version`` (e.g. "2023.02a"), cached per executable;
    "unknown (why)" when that command fails, hangs or prints no version: a run's results are
    never lost over their label."""
    return _version_of(_resolve(yade))


def _kill_group(pgid: int, proc: subprocess.Popen | None, grace_s: float) -> None:
    """SIGTERM the process group, wait up to ``grace_s`` for ``proc``, then SIGKILL the group."""
    try:
        os.killpg(pgid, signal.SIGTERM)
    except ProcessLookupError:
        return
    if proc is not None:
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        pass


class _LogPump(threading.Thread):
    """Copy the child's output into the log file; track the last progress line and the tail."""

    def __init__(self, stream, log_fh, bar):
        super().__init__(daemon=True)
        self.stream, self.log_fh, self.bar = stream, log_fh, bar
        self.tail = deque(maxlen=LOG_TAIL_LINES)
        self.progress = None            # (step, total)

    def run(self):
        for raw in iter(self.stream.readline, b""):
            line = raw.decode("utf-8", errors="replace")
            self.log_fh.write(line)
            self.log_fh.flush()
            self.tail.append(line.rstrip("\n"))
            if line.startswith(PROGRESS_TAG):
                self._progress(line)

    def _progress(self, line):
        try:
            step, total = (int(x) for x in line.split()[1:3])
        except ValueError:
            return
        self.progress = (step, total)
        if self.bar is not None:
            if self.bar.total != total:
                self.bar.total = total
            self.bar.n = step
            self.bar.refresh()


def _output_dir(job_path: Path, workdir: Path) -> Path:
    job = read_json(job_path)
    if isinstance(job, dict) and isinstance(job.get("output_dir"), str):
        return Path(job["output_dir"])
    return workdir


def run_yade_job(job_path, workdir, timeout_s: float, threads: int = 1, progress: bool = True,
                 *, yade: str | None = None) -> YadeRun:
    """Run the fixed runner on ``job_path`` in yade and collect its outputs.

    Parameters
    ----------
    job_path : path of a job written by :func:`yadebridge.job.write_job`.
    workdir : working directory of yade; ``yade.log`` is written there.
    timeout_s : wall-clock limit for the whole run (yade start-up included).
    threads : ``yade -j`` value; > 1 is faster but not reproducible.
    progress : show a tqdm progress bar (on stderr).
    yade : executable to use instead of ``yade`` found on PATH.

    Stale ``records.npz``, ``final_state.json`` and ``summary.json`` in the job's ``output_dir``
    are removed before the start, so what is returned always belongs to this run.
    Raises :class:`YadeNotFound` if there is no yade.
    """
    if not (isinstance(threads, int) and threads >= 1):
        raise ValueError("threads must be an integer >= 1, got %r" % (threads,))
    exe = find_yade() if yade is None else _resolve(yade)
    job_path = Path(job_path).resolve()
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    out_dir = _output_dir(job_path, workdir)
    for name in (RECORDS_FILE, FINAL_STATE_FILE, SUMMARY_FILE):
        (out_dir / name).unlink(missing_ok=True)
    log_path = workdir / "yade.log"
    cmd = [exe, "-j%d" % threads, "-x", "-n", str(RUNNER_SCRIPT), str(job_path)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=None, unit="step", desc=job_path.stem, leave=False)
    t0 = time.monotonic()
    timed_out = False
    with open(log_path, "w", encoding="utf-8") as log_fh:
        log_fh.write("$ %s\n" % " ".join(cmd))
        log_fh.flush()
        proc = subprocess.Popen(cmd, cwd=workdir, env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                start_new_session=True)
        pgid = proc.pid                    # new session => process group id == pid
        pump = _LogPump(proc.stdout, log_fh, bar)
        pump.start()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            timed_out = True
            _kill_group(pgid, proc, KILL_GRACE_S)
            proc.wait()
        except BaseException:              # e.g. KeyboardInterrupt: never leave yade behind
            _kill_group(pgid, proc, KILL_GRACE_S)
            raise
        finally:
            pump.join(timeout=2.0)
            if pump.is_alive():
                # processes left in yade's group keep the pipe open; the group is ours to clean
                try:
                    os.killpg(pgid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                pump.join(timeout=10.0)
            proc.stdout.close()
            if bar is not None:
                bar.close()
    wall = time.monotonic() - t0

    records = read_records(out_dir / RECORDS_FILE)
    final_state = read_json(out_dir / FINAL_STATE_FILE)
    summary = read_json(out_dir / SUMMARY_FILE)
    tail = "\n".join(pump.tail)
    rc = proc.returncode
    if timed_out:
        where = ("last progress: step %d of %d" % pump.progress) if pump.progress else \
            "no progress reported"
        status = "timeout"
        message = ("yade exceeded the timeout of %g s and its process group was killed (%s; "
                   "%d records recovered)\n%s" % (timeout_s, where,
                                                  len(records.get("step", ())), tail))
    elif rc != 0:
        status = "failed"
        message = "yade exited with code %s; last lines of %s:\n%s" % (rc, log_path, tail)
    elif summary is None or summary.get("status") not in ("ok", "unstable"):
        status = "failed"
        message = ("yade exited with code 0 but wrote no valid %s; last lines of %s:\n%s"
                   % (SUMMARY_FILE, log_path, tail))
    else:
        status = summary["status"]
        message = summary.get("message", "")
    return YadeRun(status=status, message=message, returncode=rc, wall_time_s=wall,
                   records=records, final_state=final_state, summary=summary, log_path=log_path)
