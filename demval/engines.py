"""The two engines behind one small contract: a resolved case in, a results file out.

``run_engine(name, resolved, out_dir)`` writes ``out_dir/<case name>/<file>`` where the file is
``ref.h5`` for refdem and ``yade.h5`` for YADE, and returns its path. Either engine's failure is an
outcome recorded in its file (``status``), not an exception — except for a missing ``yade``
executable, which is the user's to fix (:class:`yadebridge.YadeNotFound`).

This is the only module that reaches the engine drivers (``refdem.run``, ``refdem.integrators_rk4``,
``yadebridge``); it imports them when a run asks for them, so that loading the registry loads no
engine (tests/test_layering.py).
"""
from __future__ import annotations

from pathlib import Path

from demval import lock  # a module reference: tests plant a missing lock in demval.lock

RESULT_FILES = {"ref": "ref.h5", "yade": "yade.h5"}
ENGINES = tuple(RESULT_FILES)


def result_path(out_dir, case_name: str, engine: str) -> Path:
    return Path(out_dir) / case_name / RESULT_FILES[engine]


def run_to(engine: str, resolved, path, *, progress: bool = True, threads: int = 1) -> Path:
    """Run one engine into the results file ``path`` (no lock; :func:`run_engine` holds it)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r} (allowed: {', '.join(ENGINES)}, both)")
    if engine == "ref":
        from refdem.run import run_resolved

        return run_resolved(resolved, path, progress=progress)
    from yadebridge import run_resolved as run_yade

    return run_yade(resolved, path, progress=progress, threads=threads)


def run_engine(engine: str, resolved, out_dir, *, progress: bool = True, threads: int = 1) -> Path:
    """Run one engine; returns the results file written (a run that did not complete beside a
    complete file: :func:`demval.results.attempt_path`). Holds the results file's lock
    (:func:`demval.lock.output_lock`; :class:`demval.lock.OutputBusy` when another process has it)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r} (allowed: {', '.join(ENGINES)}, both)")
    path = result_path(out_dir, resolved.case.name, engine)
    with lock.output_lock(path):
        return run_to(engine, resolved, path, progress=progress, threads=threads)


def run_rk4(resolved, path, *, progress: bool = False) -> Path:
    """refdem with the RK4 integrator (:mod:`refdem.integrators_rk4`) into ``path``."""
    from refdem.integrators_rk4 import run_rk4 as run

    return run(resolved, path, progress=progress)


def yade_version() -> str:
    """The version the ``yade`` executable reports (:func:`yadebridge.process.yade_version`)."""
    from yadebridge.process import yade_version as version

    return version()
