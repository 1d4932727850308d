"""Engine runs of the report and of the ensembles: in parallel, cached per results file.

A :class:`Task` is one run: the preparation of a laboratory packing (``engine = "prepare"``, on
refdem) or one engine's run of a case at one seed. Runs of one packing depend on its preparation;
everything else is independent, so :func:`run_tasks` keeps ``jobs`` worker processes busy
(preparations first, then refdem runs, the longest, then YADE's; YADE runs single-threaded as
``yade -j1`` in its own process). A results file is reused when its key file (``<file>.key``: the
case's SHA-256, the engine and a fingerprint of the engines' source) matches, so a second report
only reruns what changed.

Layout: ``ROOT/<case>/seed-<s>/<case>/{packing-*.h5, ref.h5, yade.h5}``
(``demval.engines.run_engine`` adds the last ``<case>``).
"""
from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing
import os
import resource
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from demval import cache, lock  # module references: a planted fault patches them in one place
from demval.case import load_case
from demval.engines import result_path, run_engine
from demval.lab import has_preparation, is_lab
from demval.runs import prepare_packing, resolve_case

PHASES = ("prepare", "ref", "yade")


@dataclass(frozen=True)
class Task:
    """One run: ``case`` (bundled name or path) with ``overrides`` at ``seed`` on ``engine``."""

    case: str
    overrides: tuple[str, ...]
    seed: int
    engine: str  # "prepare", "ref" or "yade"
    root: str  # ROOT/<case label>
    packing: str | None = None  # a laboratory run from this packing file instead of its own preparation

    @property
    def out_dir(self) -> Path:
        return Path(self.root) / f"seed-{self.seed}"

    @property
    def label(self) -> str:
        return f"{Path(self.root).name} seed {self.seed} {self.engine}"

    def load(self):
        return load_case(self.case, [*self.overrides, f"seed={self.seed}"])


@dataclass
class Outcome:
    """What a task left: the results file (None for a preparation or a failure), its wall time,
    whether it came from the cache, and the error that stopped it."""

    path: Path | None = None
    wall_s: float = 0.0
    cpu_s: float = 0.0  # CPU time of this process and its children (yade) for the task
    cached: bool = False
    error: str | None = None
    extra: dict = field(default_factory=dict)


def execute(task: Task, fresh: bool = False) -> Outcome:
    """Run one task in this process (worker entry point); failures are returned, not raised."""
    t0, c0 = time.perf_counter(), _cpu()

    def spent(**kw) -> Outcome:
        return Outcome(wall_s=time.perf_counter() - t0, cpu_s=_cpu() - c0, **kw)

    try:
        case = task.load()
        if task.engine == "prepare":
            if is_lab(case) and has_preparation(case):
                prepare_packing(case, task.out_dir, progress=False)
            return spent()
        path = result_path(task.out_dir, case.name, task.engine)
        key = cache.cache_key(case, task.engine)
        with lock.output_lock(path, wait=True):  # a concurrent report making this file: wait, then reuse it
            if not fresh and cache.reusable(path, key):
                return Outcome(path=path, cached=True)
            resolved = resolve_case(case, task.out_dir, packing=task.packing, progress=False)
            path = run_engine(task.engine, resolved, task.out_dir, progress=False)
            cache.remember(path, key)
        return spent(path=path)
    except Exception as exc:  # an engine's crash is recorded in its file; this is anything else
        return spent(error=f"{type(exc).__name__}: {exc}")


def _cpu() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def run_tasks(tasks, *, jobs: int = 2, progress: bool = True, fresh: bool = False, desc: str = "runs") -> dict[Task, Outcome]:
    """Run ``tasks`` on ``jobs`` processes (``jobs = 1``: in this process); -> outcome per task.

    A run waits for the preparation of its packing (same case, overrides and seed); when that
    fails, the run fails with its error.
    """
    tasks = list(dict.fromkeys(tasks))
    prep = {(t.case, t.overrides, t.seed, t.root): t for t in tasks if t.engine == "prepare"}
    dep = {t: prep.get((t.case, t.overrides, t.seed, t.root)) for t in tasks if t.engine != "prepare"}
    pending = sorted(tasks, key=lambda t: PHASES.index(t.engine))
    done: dict[Task, Outcome] = {}
    bar = tqdm(total=len(tasks), desc=desc, unit="run", disable=not progress, dynamic_ncols=True)

    def ready(t: Task) -> bool:
        d = dep.get(t)
        return d is None or d in done

    def finish(t: Task, outcome: Outcome) -> None:
        done[t] = outcome
        bar.update(1)
        bar.set_postfix_str(f"{t.label}{' (cached)' if outcome.cached else ''}", refresh=False)

    def blocked(t: Task) -> Outcome | None:
        d = dep.get(t)
        if d is not None and done[d].error:
            return Outcome(error=f"preparation failed: {done[d].error}")
        return None

    try:
        if jobs <= 1:
            for t in pending:
                finish(t, blocked(t) or execute(t, fresh))
            return done
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker) as pool:
            running = {}
            while pending or running:
                for t in [t for t in pending if ready(t)]:
                    if len(running) >= jobs:
                        break
                    pending.remove(t)
                    failed = blocked(t)
                    if failed:
                        finish(t, failed)
                        continue
                    running[pool.submit(execute, t, fresh)] = t
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    finish(running.pop(fut), fut.result())
        return done
    finally:
        bar.close()


def case_tasks(name: str, root, *, overrides=(), seeds=(0,), engines=("ref", "yade"), noise_seeds=(),
               packing: bool = True, packing_file=None) -> list[Task]:
    """Tasks of one case: for each seed a preparation (``packing``: laboratory cases) and a run per
    engine; for each of ``noise_seeds`` a preparation and a YADE run (the second YADE ensemble).
    ``packing_file``: the runs load this packing and nothing is prepared."""
    root = str(root)
    ov = tuple(overrides)
    shipped = None if packing_file is None else str(Path(packing_file).resolve())
    packing = packing and shipped is None
    out = []
    for s in seeds:
        out += [Task(name, ov, int(s), "prepare", root)] if packing else []
        out += [Task(name, ov, int(s), e, root, shipped) for e in engines]
    if "yade" in engines:
        for s in noise_seeds:
            out += [Task(name, ov, int(s), "prepare", root)] if packing else []
            out.append(Task(name, ov, int(s), "yade", root))
    return out
