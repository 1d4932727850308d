"""A case to its resolved run, laboratory packings prepared once on refdem and reused.

The step between the case schema and the engines (docs/architecture.md): :func:`resolve_case`
gives the resolved run of a case from a restart file, from its packing, or from its body list;
:func:`prepare_packing` runs a laboratory case's preparation stages once (through
:mod:`demval.engines`) and keeps the packing for every run of the same preparation.
"""
from __future__ import annotations

import functools
from pathlib import Path

from demval import cache, lock  # module references: a planted fault patches them in one place
from demval.contract.run import ResolvedRun
from demval.engines import run_to
from demval.lab import (SampleError, has_preparation, is_lab, packing_key, packing_path, resolve_loading,
                        resolve_preparation, resolve_sample)
from demval.lab import is_periodic, resolve_cell_loading, resolve_cell_preparation
from demval.resolve import resolve, resolve_restart
from demval.results import read_results


def packing_cache_key(case) -> dict:
    """What a packing file is reused for: the packing's key (:func:`demval.lab.packing_key`) and the
    engines' source (:func:`demval.cache.code_fingerprint`)."""
    return {"packing": packing_key(case), "engine": "prepare", "code": cache.code_fingerprint()}


def _holding_the_packing(prepare):
    """``prepare(case, out_dir, ...)`` holding the packing file (:func:`demval.lock.output_lock`,
    waiting): a concurrent preparation of the same packing is waited for, then reused."""
    @functools.wraps(prepare)
    def locked(case, out_dir, **kw):
        with lock.output_lock(packing_path(case, out_dir), wait=True):
            return prepare(case, out_dir, **kw)
    return locked


@_holding_the_packing
def prepare_packing(case, out_dir, *, progress: bool = True) -> Path:
    """Run the preparation stages once on refdem (or reuse the packing made with the same key,
    when it is whole and made by the same engines' source: :func:`demval.cache.reusable`)."""
    # the file name carries the key: a packing is reused only for the very same preparation
    path = packing_path(case, out_dir)
    if cache.reusable(path, packing_cache_key(case), ("ok",)):
        return path
    preparation = resolve_cell_preparation if is_periodic(case) else resolve_preparation
    path = run_to("ref", preparation(case), path, progress=progress)
    res = read_results(path)
    if res.status != "ok":
        raise SampleError(f"{case.name}: preparing the packing ended {res.status}: {res.attrs['message']}")
    cache.remember(path, packing_cache_key(case))
    return path


def resolve_case(case, out_dir, *, restart=None, packing=None, progress=True) -> ResolvedRun:
    """The resolved run of a case: from a restart file (a laboratory test continues with its
    loading stages), from its packing (laboratory tests: the packing is prepared once on refdem
    and shared by both engines, or given as ``packing``, a packing file), or from its body list."""
    loading = resolve_cell_loading if is_periodic(case) else resolve_loading
    if restart:
        return loading(case, restart) if is_lab(case) else resolve_restart(case, restart)
    if is_lab(case):
        if packing is None and not has_preparation(case):
            return resolve_sample(case)
        packing = packing or prepare_packing(case, out_dir, progress=progress)
        return loading(case, packing)
    return resolve(case)
