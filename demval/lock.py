"""One writer per run file: an advisory lock (``flock``) on ``.<name>.lock`` beside it.

A run writes its results file (``OUT/<case>/ref.h5``, ``yade.h5``, with YADE's job and log in
``OUT/<case>/yade/``) or a laboratory packing; two processes writing one of them at once would share
(and truncate) one log and run the same work twice. :func:`output_lock` takes the file for the
duration of the run (the two engines of one case may run at once, each on its own file):

* ``wait=False`` (``demval run``): a file in use is an :class:`OutputBusy` error naming the
  holder (pid, command line, start time, as it wrote them into the lock file);
* ``wait=True`` (report, sweep, packings): wait for the holder to finish, then look again at what
  it left (a finished result is then reused, not redone).

The lock belongs to the open file: it ends with the process however that ends (a crash, a
signal), so a stale lock file never blocks anyone. It is re-entrant within a process (a command
that holds the file, then runs the engine that takes it again).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import time
from pathlib import Path

_held: dict[Path, int] = {}  # file -> depth, in this process


class OutputBusy(RuntimeError):
    """Another process holds the run file (the message names it)."""


def lock_path(target) -> Path:
    """The lock file of a run file: ``OUT/<case>/ref.h5`` -> ``OUT/<case>/.ref.h5.lock``."""
    target = Path(target)
    return target.with_name(f".{target.name}.lock")


def holder(target) -> str:
    """What the current holder of ``target`` wrote into its lock file ("" when unknown)."""
    try:
        return lock_path(target).read_text().strip()
    except OSError:
        return ""


@contextlib.contextmanager
def output_lock(target, *, wait: bool = False):
    """Hold the run file ``target`` (its folder created if needed) for the ``with`` block; see the
    module docstring."""
    target = Path(target).resolve()
    if target in _held:
        _held[target] += 1
        try:
            yield target
        finally:
            _held[target] -= 1
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock_path(target), os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            who = holder(target) or "another process"
            raise OutputBusy(f"{target} is in use by {who}; wait for it to end or choose another --out") from None
        os.ftruncate(fd, 0)
        stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime())
        os.write(fd, f"pid {os.getpid()} ({' '.join(sys.argv)}) since {stamp}\n".encode())
        _held[target] = 1
        try:
            yield target
        finally:
            del _held[target]
    finally:
        os.close(fd)  # releases the lock
