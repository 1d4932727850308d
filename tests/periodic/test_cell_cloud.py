"""The random cloud of a periodic cell: inserted between nearest images, so any count fits.

Drawn in walls, the spheres of a small cell lose a shell of thickness r on every face: 80 equal
spheres at solid fraction 0.3 need (10.4 r)^3, of which only (8.4 r)^3 holds their centres, an
effective fraction of 0.57, past random insertion's jamming (≈ 0.38). In the cell the whole volume
holds centres, so the cloud is at 0.3 whatever the count.
"""
import numpy as np
import pytest

from demval.contract.periodic import CellPreparation
from demval.sample import SampleError, cell_cloud, random_cloud


def nearest_image_gaps(pos, radius, side):
    """(pairs,) |x_j - x_i + side k| - r_i - r_j over the nearest images k, each pair once."""
    d = pos[None, :, :] - pos[:, None, :]
    d -= side * np.round(d / side)
    i, j = np.triu_indices(len(pos), 1)
    return np.linalg.norm(d[i, j], axis=1) - radius[i] - radius[j]


@pytest.mark.parametrize("count,spread", [(2, 0.0), (20, 0.0), (80, 0.0), (80, 0.3), (300, 0.0)])
def test_equal_spheres_fit_in_a_small_cell(count, spread):
    cloud = cell_cloud(CellPreparation(count=count, radius=1e-3, stress=1e4, radius_spread=spread, seed=3))
    pos, radius, side = cloud["pos"], cloud["radius"], cloud["side"]
    assert pos.shape == (count, 3)
    assert np.all(pos >= 0.0) and np.all(pos < side)
    assert nearest_image_gaps(pos, radius, side).min() >= 0.0
    solid = np.sum(4.0 / 3.0 * np.pi * radius**3) / side**3
    assert solid == pytest.approx(0.3, rel=1e-12)


def test_the_cloud_uses_the_faces():
    # inserted periodically, centres lie within r of a face as often as anywhere else; in walls none do
    cloud = cell_cloud(CellPreparation(count=300, radius=1e-3, stress=1e4, seed=1))
    pos, r, side = cloud["pos"], cloud["radius"][:, None], cloud["side"]
    near_a_face = np.any((pos < r) | (pos > side - r), axis=1)
    assert near_a_face.sum() > 0.2 * len(pos)


def test_walled_cloud_keeps_its_spheres_inside():
    rng = np.random.default_rng(0)
    radius = np.full(50, 0.004)
    pos = random_cloud(radius, np.full(3, 0.1), rng)
    assert np.all(pos >= 0.004) and np.all(pos <= 0.1 - 0.004)


def test_a_hopeless_cell_is_a_clear_error():
    with pytest.raises(SampleError, match="radius_spread"):
        random_cloud(np.full(200, 0.01), np.full(3, 0.1), np.random.default_rng(0), max_tries=50, periodic=True)
