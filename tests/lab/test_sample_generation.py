"""The random cloud and the walls of laboratory samples."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import cKDTree

from demval.lab import SampleError, draw_radii, random_cloud, wall_boxes


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(2, 300), spread=st.floats(0.0, 0.9), planar=st.booleans())
def test_cloud_is_inside_the_box_and_never_overlaps(seed, n, spread, planar):
    rng = np.random.default_rng(seed)
    n = min(n, 60) if planar else n  # solid fraction <= 0.25 in 2D, <= 0.1 in 3D: insertion always succeeds
    radii = draw_radii({"count": n, "radius": 0.002, "radius_spread": spread}, rng)
    box = np.array([0.06, 0.05, 0.0 if planar else 0.04])
    pos = random_cloud(radii, box, rng, planar=planar)
    lo = pos - radii[:, None]
    hi = pos + radii[:, None]
    assert np.all(lo[:, :2] >= 0) and np.all(hi[:, :2] <= box[:2])
    if planar:
        assert np.all(pos[:, 2] == 0)
    else:
        assert np.all(lo[:, 2] >= 0) and np.all(hi[:, 2] <= box[2])
    pairs = cKDTree(pos).query_pairs(2 * radii.max(), output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
        assert np.all(d >= radii[pairs[:, 0]] + radii[pairs[:, 1]])


def test_radii_spread_and_determinism():
    s = {"count": 5000, "radius": 0.005, "radius_spread": 0.3}
    r1 = draw_radii(s, np.random.default_rng(7))
    r2 = draw_radii(s, np.random.default_rng(7))
    assert np.array_equal(r1, r2)
    assert r1.min() >= 0.0035 and r1.max() <= 0.0065
    assert abs(r1.mean() / 0.005 - 1) < 0.01


def test_sieve_fractions_are_by_volume():
    s = {"count": 20000, "sieve": [[0.004, 0.3], [0.008, 0.7]]}
    r = draw_radii(s, np.random.default_rng(0))
    v = r**3
    small = v[r == 0.004].sum() / v.sum()
    assert abs(small - 0.3) < 0.01
    assert len(r) == 20000


def test_too_dense_a_cloud_is_a_clear_error():
    radii = np.full(400, 0.005)
    with pytest.raises(SampleError, match="enlarge sample.box"):
        random_cloud(radii, np.array([0.05, 0.05, 0.05]), np.random.default_rng(0), max_tries=200)


def test_walls_enclose_the_sample_box():
    centres, halves = wall_boxes([0.1, 0.2, 0.3], 0.01, planar=False)
    inner = np.array([centres[0, 0] + halves[0, 0], centres[1, 0] - halves[1, 0],
                      centres[2, 1] + halves[2, 1], centres[3, 1] - halves[3, 1],
                      centres[4, 2] + halves[4, 2], centres[5, 2] - halves[5, 2]])
    assert np.allclose(inner, [0, 0.1, 0, 0.2, 0, 0.3])
    assert np.allclose(halves[:, 0].min(), 0.005) and halves[2, 0] == pytest.approx(0.075)
    c2, h2 = wall_boxes([0.1, 0.2, 1.0], 0.01, planar=True)
    assert np.allclose([c2[4, 2] + h2[4, 2], c2[5, 2] - h2[5, 2]], [-0.5, 0.5])
