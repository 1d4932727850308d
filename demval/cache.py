"""Results files reused instead of rerun: a key file beside each (``<file>.key``) holds what it was
made from (the case's content hash, the engine, a fingerprint of the engines' source)."""
from __future__ import annotations

import functools
import hashlib
import json
import os
from pathlib import Path

from demval.results import COMPLETE_STATUSES, ResultsError, read_results, temp_beside
from demval.sample import sample_file_sha256

#: packages whose source decides what a run computes
ENGINE_PACKAGES = ("refdem", "yadebridge", "demval")


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 over the Python source of :data:`ENGINE_PACKAGES` (file names and contents)."""
    top = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pkg in ENGINE_PACKAGES:
        for path in sorted((top / pkg).rglob("*.py")):
            h.update(str(path.relative_to(top)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def cache_key(case, engine: str) -> dict:
    """What a cached results file must have been made from: the resolved case's content hash, the
    engine, the engines' source (:func:`code_fingerprint`) and a sample file's bytes."""
    key = {"case_sha256": case.sha256(), "engine": engine, "code": code_fingerprint()}
    sample_file = sample_file_sha256(case)
    if sample_file is not None:  # a sample read from a file: its bytes too
        key["sample_file_sha256"] = sample_file
    return key


def key_path(path: Path) -> Path:
    return Path(path).with_name(Path(path).name + ".key")


def reusable(path: Path, key: dict, statuses=None) -> bool:
    """May the results file at ``path`` be served instead of a run? Only when its key file equals
    ``key`` and the file itself is whole: readable (:func:`demval.results.read_results` checks the
    layout), its ``case_sha256`` that of the key (when the key has one) and its status one of
    ``statuses`` (default :data:`demval.results.COMPLETE_STATUSES`: ``ok``, ``unstable``).
    Anything else is absent."""
    try:
        if json.loads(key_path(path).read_text()) != key:
            return False
        res = read_results(path)
    except (OSError, ValueError, ResultsError):
        return False
    same_case = "case_sha256" not in key or res.attrs.get("case_sha256") == key["case_sha256"]
    return same_case and res.status in (statuses or COMPLETE_STATUSES)


def remember(path: Path, key: dict) -> None:
    """Write the key file of a results file just made (atomically: a stale key never survives)."""
    tmp = temp_beside(key_path(path), ".tmp")
    tmp.write_text(json.dumps(key))
    os.replace(tmp, key_path(path))
