"""One writer per output folder: an advisory lock (``flock``) on ``<folder>/.demval.lock``.

Every run writes its results file, YADE's job and log and a laboratory packing into the folder
``OUT/<case>/``; two processes writing there at once would share (and truncate) one log and run
the same work twice. :func:`output_lock` takes the folder for the duration of a run:

* ``wait=False`` (``demval run``): a folder in use is an :class:`OutputBusy` error naming the
  holder (pid, command line, start time, as it wrote them into the lock file);
* ``wait=True`` (report, sweep, packings): wait for the holder to finish, then look again at what
  it left (a finished result is then reused, not redone).

The lock belongs to the open file: it ends with the process however that ends (a crash, a
signal), so a stale lock file never blocks anyone. It is re-entrant within a process (a run that
prepares its packing in the folder it already holds).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import time
from pathlib import Path

LOCK_NAME = ".demval.lock"

_held: dict[Path, int] = {}  # folder -> depth, in this process


class OutputBusy(RuntimeError):
    """Another process holds the output folder (the message names it)."""


def holder(directory) -> str:
    """What the current holder of ``directory`` wrote into the lock file ("" when unknown)."""
    try:
        return (Path(directory) / LOCK_NAME).read_text().strip()
    except OSError:
        return ""


@contextlib.contextmanager
def output_lock(directory, *, wait: bool = False):
    """Hold ``directory`` (created if needed) for the ``with`` block; see the module docstring."""
    folder = Path(directory).resolve()
    if folder in _held:
        _held[folder] += 1
        try:
            yield folder
        finally:
            _held[folder] -= 1
        return
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            who = holder(folder) or "another process"
            raise OutputBusy(f"{folder} is in use by {who}; wait for it to end or choose another --out") from None
        os.ftruncate(fd, 0)
        stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime())
        os.write(fd, f"pid {os.getpid()} ({' '.join(sys.argv)}) since {stamp}\n".encode())
        _held[folder] = 1
        try:
            yield folder
        finally:
            del _held[folder]
    finally:
        os.close(fd)  # releases the lock
