"""The sphere-pair searches of :mod:`refdem.collider` side by side on the bench packings.

Per method and N: seconds of one search (best of ``repeats``, CPU time), the number of pairs (all
methods must return the same list; :func:`time_searches` raises if one does not), and the cost per
step with the Verlet skin, ``check + search x searches/steps``, where ``check`` is one
:meth:`~refdem.collider.VerletCollider.update` that finds no reason to search and
``searches/steps`` is the re-search rate measured in the refdem throughput run.
"""
from __future__ import annotations

import time

import numpy as np

from refdem.collider import SPHERE_PAIR_SEARCHES, VerletCollider

#: methods compared by the bench (brute force only where it is affordable)
METHODS = ("kdtree", "grid", "sweep")
#: a method slower than this [s] on one search is not tried at larger N
MAX_SEARCH_S = 5.0


def _best(fn, repeats: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t0)
        if best > MAX_SEARCH_S:
            break
    return best, out


def _sorted(pairs: np.ndarray) -> np.ndarray:
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def time_searches(pos: np.ndarray, radius: np.ndarray, skin: float, methods=METHODS, repeats: int = 3,
                  skip=()) -> list[dict]:
    """One row per method: ``{method, search_s, pairs}`` (``search_s`` NaN for methods in ``skip``)."""
    rows, reference = [], None
    for method in methods:
        if method in skip:
            rows.append(dict(method=method, search_s=float("nan"), pairs=-1))
            continue
        seconds, pairs = _best(lambda: SPHERE_PAIR_SEARCHES[method](pos, radius, skin), repeats)
        pairs = _sorted(np.asarray(pairs))
        if reference is None:
            reference = pairs
        elif not np.array_equal(pairs, reference):
            raise AssertionError(f"collider {method!r} found {len(pairs)} pairs, {methods[0]!r} {len(reference)}")
        rows.append(dict(method=method, search_s=float(seconds), pairs=int(len(pairs))))
    return rows


def time_check(pos, radius, is_sphere, box_ids, box_rot, box_half, skin: float, repeats: int = 50) -> float:
    """CPU seconds of one collider update that does not search."""
    col = VerletCollider(skin=skin)
    col.update(pos, radius, is_sphere, box_ids, box_rot, box_half)
    t0 = time.process_time()
    for _ in range(repeats):
        col.update(pos, radius, is_sphere, box_ids, box_rot, box_half)
    return (time.process_time() - t0) / repeats


def collider_rows(scene, skin: float, searches_per_step: float, skip=()) -> list[dict]:
    """Rows ``{method, search_s, pairs, check_s, per_step_s}`` for the spheres of ``scene``."""
    b = scene.bodies
    s = b.is_sphere
    rows = time_searches(b.pos[s], b.radius[s], skin, skip=skip)
    box_ids = b.box_ids
    check = time_check(b.pos, b.radius, s, box_ids, b.rotation_matrices(box_ids), b.half_size[box_ids], skin)
    for row in rows:
        row["check_s"] = check
        row["per_step_s"] = check + row["search_s"] * searches_per_step
    return rows
