"""Sweeps, the execution: each run's packing and results file, on a Dask cluster, resumable.

:func:`run_sweep` prepares each distinct packing once (:func:`prepare`), runs every (run, engine)
whose results file is not reusable (:func:`execute`) and writes the summary
(:mod:`demval.studies.sweep_report`); :mod:`demval.sweep` describes the method.
"""
from __future__ import annotations

import json
import os
import uuid
from pathlib import Path
from typing import Sequence

from demval import cache, lock
from demval.case import load_case
from demval.engines import ENGINES, result_path, run_engine
from demval.lab import is_lab, refit_moment_contacts, resolve_loading
from demval.resolve import resolve
from demval.results import ResultsError, read_results
from demval.runs import prepare_packing
from demval.studies.sweep_plan import SweepError, SweepRun
from demval.studies.sweep_report import write_summary

def result_file(run: SweepRun, out: Path, engine: str) -> Path:
    case = load_case(run.case, list(run.overrides))
    return result_path(run.directory(out), case.name, engine)


#: the endings a rerun keeps: ``ok``, and ``unstable`` (the time step's own verdict, which a rerun
#: reproduces). ``timeout`` depends on the machine's load and ``failed`` is mostly a run cut short
#: from outside (a YADE process killed by a signal, a runner fault since fixed), so both run again;
#: a deterministic failure then fails again, once per rerun, with its message in the summary.
FINAL_STATUSES = ("ok", "unstable")


def finished_status(path: Path) -> str | None:
    """The status of the results file at ``path``; None when there is none or it cannot be read."""
    try:
        return read_results(path).status
    except (FileNotFoundError, ResultsError):
        return None


def is_done(run: SweepRun, out: Path, engine: str) -> bool:
    """A results file exists (files are renamed into place only when complete) and its status is
    one of :data:`FINAL_STATUSES`."""
    return finished_status(result_file(run, out, engine)) in FINAL_STATUSES


def prepare(run: SweepRun, out: Path) -> str | None:
    """Prepare (or reuse) the packing of a laboratory run; returns its path (None: not a lab case)."""

    case = load_case(run.case, list(run.packing_overrides()))
    if not is_lab(case):
        return None
    return str(prepare_packing(case, Path(out) / "packings", progress=False))


def resolved_run(run: SweepRun, packing: str | None = None):
    """The :class:`demval.resolve.ResolvedRun` of ``run``: the loading stages from ``packing`` for a
    laboratory case, with the restart contacts refitted to the run's rolling physics when it has
    loading-only overrides (the packing was made with the base values); else the whole case."""

    case = load_case(run.case, list(run.overrides))
    if not packing:
        if run.loading_only:
            raise SweepError(f"{run.case}: a run with loading-only overrides needs its packing")
        return resolve(case)
    resolved = resolve_loading(case, packing)
    if run.loading_only:
        refit_moment_contacts(resolved)
    return resolved


def execute(run: SweepRun, out: Path, engine: str, packing: str | None = None) -> dict:
    """Run one engine on one grid point; the summary row. Skipped when its results file is
    reusable (:func:`demval.cache.reusable`: made from this very case content, engine and
    engines' source, readable, its status one of :data:`FINAL_STATUSES`), else run again (a run
    that does not complete never replaces a complete file). A concurrent sweep making the same
    file is waited for, and what it finished is reused."""

    out = Path(out)
    directory = run.directory(out)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "point.json").write_text(json.dumps({"case": run.case, "point": run.point, "overrides": list(run.overrides),
                                                      "loading_only": list(run.loading_only)}, indent=1))
    case = load_case(run.case, list(run.overrides))
    path = result_file(run, out, engine)
    key = cache.cache_key(case, engine)
    with lock.output_lock(path, wait=True):
        reused = cache.reusable(path, key, FINAL_STATUSES)
        if not reused:
            path = run_engine(engine, resolved_run(run, packing), directory, progress=False)
            cache.remember(path, key)
    res = read_results(path)
    return dict(key=run.key(), engine=engine, **{f"axis:{k}": v for k, v in run.point.items()},
                status=res.status, message=str(res.attrs.get("message", "")), steps=int(res.attrs["steps"]),
                wall_time_s=float(res.attrs["wall_time_s"]), reused=reused, path=str(path))


# ------------------------------------------------------------------------------------------------
# the sweep
#: seconds to wait for a --scheduler to answer
SCHEDULER_TIMEOUT_S = 10.0


def dask_client(scheduler: str | None, workers: int | None):
    """A Dask client of the scheduler at ``scheduler``, or of a local cluster of ``workers``
    processes; -> (client, the cluster this call made, or None)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"--scheduler {scheduler}: no Dask scheduler answered within {SCHEDULER_TIMEOUT_S:g} s "
                             f"({type(exc).__name__}: {exc})") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
    return Client(cluster), cluster


def run_sweep(runs: Sequence[SweepRun], out, engines: Sequence[str] = ("ref",), *, scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, client=None) -> list[dict]:
    """Run every (run, engine) not done yet on Dask; write and return the summary rows.

    ``client``: an existing ``dask.distributed.Client`` (else one is made from ``scheduler`` /
    ``workers``). Packings are prepared first, once each.
    """
    from dask.distributed import as_completed
    from tqdm import tqdm


    bad = [e for e in engines if e not in ENGINES]
    if bad:
        raise SweepError(f"unknown engine {bad[0]!r} (allowed: {', '.join(ENGINES)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    own = None
    if client is None:
        client, own = dask_client(scheduler, workers)
    try:
        packings: dict[str, object] = {}
        groups = {run.key(): run.packing_group() for run in runs}
        for run in runs:
            if groups[run.key()] not in packings:
                packings[groups[run.key()]] = client.submit(prepare, run, out, pure=False)
        token = uuid.uuid4().hex[:8]  # a task key per call: Dask would hand back a previous call's result
        tasks = {f"run-{run.key()}-{engine}-{token}": (run, engine) for run in runs for engine in engines}
        futures = [client.submit(execute, run, out, engine, packings[groups[run.key()]], key=key)
                   for key, (run, engine) in tasks.items()]
        rows = []
        with tqdm(total=len(futures), disable=not progress, desc="sweep", unit="run") as bar:
            for fut in as_completed(futures):
                try:
                    rows.append(fut.result())
                except Exception as exc:  # recorded, not fatal: no results file, so the next sweep retries
                    run, engine = tasks[fut.key]
                    rows.append(dict(key=run.key(), engine=engine, **{f"axis:{k}": v for k, v in run.point.items()},
                                     status="error", message=f"{type(exc).__name__}: {exc}", steps=0,
                                     wall_time_s=float("nan"), reused=False, path=""))
                bar.update(1)
                bar.set_postfix_str(f"{rows[-1]['engine']} {rows[-1]['status']}")
    finally:
        if own is not None:
            client.close()
            own.close()
    order = {(r.key(), e): i for i, (r, e) in enumerate((r, e) for r in runs for e in engines)}
    rows.sort(key=lambda row: order[(row["key"], row["engine"])])
    write_summary(rows, out)
    return rows
