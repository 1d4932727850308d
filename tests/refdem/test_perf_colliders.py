"""The cell-grid and sort-and-sweep searches return exactly the brute-force pair list."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from refdem import collider as C


def sorted_pairs(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, np.int64).reshape(-1, 2)
    return p[np.lexsort((p[:, 1], p[:, 0]))]


def scene(seed: int, n: int, size_ratio: float, solid_fraction: float, clustered: bool):
    """Random centres (overlaps allowed) with radii log-uniform in [1, size_ratio] mm."""
    rng = np.random.default_rng(seed)
    radius = 1e-3 * np.exp(rng.uniform(0.0, np.log(size_ratio), n))
    side = (np.sum(4.0 / 3.0 * np.pi * radius**3) / solid_fraction) ** (1.0 / 3.0) if n else 1.0
    pos = rng.uniform(0.0, side, (n, 3)) - 5.0  # negative coordinates too
    if clustered and n > 3:  # coincident centres, equal coordinates on a plane
        pos[1] = pos[0]
        pos[2:4, 2] = pos[0, 2]
    return pos, radius


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 250), size_ratio=st.floats(1.0, 20.0),
       solid_fraction=st.floats(0.02, 0.8), skin_fraction=st.floats(0.0, 1.0), clustered=st.booleans())
def test_grid_and_sweep_equal_brute_force(seed, n, size_ratio, solid_fraction, skin_fraction, clustered):
    pos, radius = scene(seed, n, size_ratio, solid_fraction, clustered)
    skin = skin_fraction * 1e-3
    expected = sorted_pairs(C.search_sphere_pairs_brute(pos, radius, skin))
    for method in ("grid", "sweep"):
        got = C.SPHERE_PAIR_SEARCHES[method](pos, radius, skin)
        assert got.dtype == np.int64
        assert (got[:, 0] < got[:, 1]).all(), method
        assert np.array_equal(sorted_pairs(got), expected), method


@pytest.mark.parametrize("method", ["grid", "sweep"])
def test_pairs_at_the_cutoff(method):
    """Strictly inside the reach: listed; exactly at it: not (as every other method)."""
    skin = 3e-4
    ra, rb = 1e-3, 2e-2
    reach = ra + rb + skin
    pos = np.array([[0.0, 0.0, 0.0], [reach, 0.0, 0.0], [0.0, 1.0, 0.0], [reach * (1 - 4e-16), 1.0, 0.0]])
    radius = np.array([ra, rb, ra, rb])
    assert sorted_pairs(C.SPHERE_PAIR_SEARCHES[method](pos, radius, skin)).tolist() == [[2, 3]]


@pytest.mark.parametrize("method", ["grid", "sweep"])
def test_the_collider_runs_with_each_method(method):
    pos, radius = scene(3, 400, 3.0, 0.5, False)
    ones = np.ones(len(pos), bool)
    lists = {}
    for m in ("kdtree", method):
        col = C.VerletCollider(2e-4, method=m)
        assert col.update(pos, radius, ones, [], np.zeros((0, 3, 3)), np.zeros((0, 3)))
        lists[m] = col.sphere_pairs
    assert len(lists["kdtree"]) > 100 and np.array_equal(lists["kdtree"], lists[method])
