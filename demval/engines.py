"""The two engines behind one small contract: a resolved case in, a results file out.

``run_engine(name, resolved, out_dir)`` writes ``out_dir/<case name>/<file>`` where the file is
``ref.h5`` for refdem and ``yade.h5`` for YADE, and returns its path. Either engine's failure is an
outcome recorded in its file (``status``), not an exception — except for a missing ``yade``
executable, which is the user's to fix (:class:`yadebridge.YadeNotFound`).
"""
from __future__ import annotations

from pathlib import Path

RESULT_FILES = {"ref": "ref.h5", "yade": "yade.h5"}
ENGINES = tuple(RESULT_FILES)


def result_path(out_dir, case_name: str, engine: str) -> Path:
    return Path(out_dir) / case_name / RESULT_FILES[engine]


def run_engine(engine: str, resolved, out_dir, *, progress: bool = True, threads: int = 1) -> Path:
    """Run one engine; returns the results file written (a run that did not complete beside a
    complete file: :func:`demval.results.attempt_path`). Holds the results file's lock
    (:func:`demval.lock.output_lock`; :class:`demval.lock.OutputBusy` when another process has it)."""
    from demval.lock import output_lock

    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r} (allowed: {', '.join(ENGINES)}, both)")
    path = result_path(out_dir, resolved.case.name, engine)
    with output_lock(path):
        if engine == "ref":
            from refdem.run import run_resolved

            return run_resolved(resolved, path, progress=progress)
        from yadebridge import run_resolved as run_yade

        return run_yade(resolved, path, progress=progress, threads=threads)


def resolve_case(case, out_dir, *, restart=None, packing=None, progress=True):
    """The resolved run of a case: from a restart file, from its packing (laboratory tests, the
    packing is prepared once on refdem and shared by both engines, or given as ``packing``, a
    packing file), or from its body list."""
    from demval.lab import has_preparation, is_lab, prepare_packing, resolve_loading, resolve_sample
    from demval.resolve import resolve, resolve_restart

    if restart:
        return resolve_restart(case, restart)
    if is_lab(case):
        if packing is None and not has_preparation(case):
            return resolve_sample(case)
        packing = packing or prepare_packing(case, out_dir, progress=progress)
        return resolve_loading(case, packing)
    return resolve(case)
