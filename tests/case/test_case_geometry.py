"""Quaternions, the closest point on an oriented box, and the overlap searches."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from demval.case import closest_point_on_box, quaternion_to_matrix
from demval.case.overlap import sphere_box_overlaps, sphere_sphere_overlaps

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
quaternions = arrays(float, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vectors = arrays(float, 3, elements=st.floats(-2.0, 2.0))
half_sizes = arrays(float, 3, elements=st.floats(0.01, 1.0))
point_sets = arrays(float, (8, 3), elements=st.floats(-3.0, 3.0))


def hamilton(p, q):
    """Quaternion product p q, (w, x, y, z), written out independently of the code under test."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw])


# --- quaternions ------------------------------------------------------------------------------

def test_known_rotations():
    c = math.cos(math.pi / 4)
    about_z = quaternion_to_matrix([c, 0.0, 0.0, c])          # +90 deg about z
    np.testing.assert_allclose(about_z @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    about_y = quaternion_to_matrix([c, 0.0, c, 0.0])          # +90 deg about y: z -> x
    np.testing.assert_allclose(about_y @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_array_equal(quaternion_to_matrix([1.0, 0, 0, 0]), np.eye(3))


@settings(deadline=None)
@given(quaternions, vectors)
def test_matrix_rotates_like_q_v_qconj(q, v):
    q = q / np.linalg.norm(q)
    expected = hamilton(hamilton(q, np.r_[0.0, v]), q * [1, -1, -1, -1])[1:]
    np.testing.assert_allclose(quaternion_to_matrix(q) @ v, expected, atol=1e-12)


@settings(deadline=None)
@given(quaternions)
def test_matrix_is_a_proper_rotation(q):
    r = quaternion_to_matrix(q)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(quaternion_to_matrix(-q), r, atol=1e-12)   # q and -q


@settings(deadline=None)
@given(quaternions, quaternions)
def test_matrix_of_product_is_product_of_matrices(p, q):
    np.testing.assert_allclose(quaternion_to_matrix(hamilton(p, q)),
                               quaternion_to_matrix(p) @ quaternion_to_matrix(q), atol=1e-12)


def test_batched_matrices():
    q = np.random.default_rng(1).normal(size=(5, 2, 4))
    r = quaternion_to_matrix(q)
    assert r.shape == (5, 2, 3, 3)
    np.testing.assert_array_equal(r[3, 1], quaternion_to_matrix(q[3, 1]))
    with pytest.raises(ValueError, match="shape"):
        quaternion_to_matrix([1.0, 0.0, 0.0])


# --- closest point on an oriented box ---------------------------------------------------------

def box_samples(rotation, center, e, n=12):
    """Points of the solid box: a grid over the surface and the interior, global frame."""
    t = np.linspace(-1.0, 1.0, n)
    grid = np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3) * e
    return center + grid @ rotation.T


@settings(max_examples=60, deadline=None)
@given(quaternions, vectors, half_sizes, point_sets)
def test_closest_point_is_in_the_box_and_nearest(q, center, e, points):
    r = quaternion_to_matrix(q)
    closest, inside = closest_point_on_box(center, r, e, points)
    assert closest.shape == (8, 3) and inside.shape == (8,)
    local = (closest - center) @ r                         # in the box frame
    assert np.all(np.abs(local) <= e * (1 + 1e-12) + 1e-12)
    local_points = (points - center) @ r
    np.testing.assert_array_equal(inside, np.all(np.abs(local_points) <= e, axis=1))
    np.testing.assert_allclose(closest[inside], points[inside], atol=1e-12)
    # No sampled point of the box is nearer than the returned one.
    samples = box_samples(r, center, e)
    d_returned = np.linalg.norm(points - closest, axis=1)
    d_brute = np.linalg.norm(points[:, None, :] - samples[None, :, :], axis=2).min(axis=1)
    assert np.all(d_returned <= d_brute + 1e-12)
    # ... and the sampling is fine enough to get close to it (the grid spacing bounds the gap).
    spacing = np.linalg.norm(2 * e / 11)
    assert np.all(d_brute - d_returned <= spacing)


def test_closest_point_known_values():
    """Box turned 90 deg about z: its long x axis lies along global y."""
    c = math.cos(math.pi / 4)
    r = quaternion_to_matrix([c, 0.0, 0.0, c])
    e = [1.0, 0.1, 0.1]
    pts = [[0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [0.0, 2.0, 1.0], [0.0, 0.0, 0.0]]
    closest, inside = closest_point_on_box([0.0, 0.0, 0.0], r, e, pts)
    np.testing.assert_allclose(closest, [[0.0, 0.5, 0.0], [0.1, 0.0, 0.0], [0.0, 1.0, 0.1],
                                         [0.0, 0.0, 0.0]], atol=1e-15)
    assert inside.tolist() == [True, False, False, True]


# --- overlap searches against brute force -----------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
def test_sphere_pairs_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 300
    x = rng.uniform(0.0, 0.4, size=(n, 3))
    r = rng.uniform(0.002, 0.02, size=n)                  # polydisperse: tree radius 2 r_max
    pairs, depth = sphere_sphere_overlaps(x, r)
    i, j = np.triu_indices(n, 1)
    d = r[i] + r[j] - np.linalg.norm(x[i] - x[j], axis=1)
    hit = d > 1e-12 * (r[i] + r[j])
    np.testing.assert_array_equal(pairs, np.c_[i[hit], j[hit]])
    np.testing.assert_allclose(depth, d[hit], rtol=1e-12)
    assert len(pairs) > 10


def test_sphere_pairs_degenerate_sizes():
    assert sphere_sphere_overlaps(np.zeros((1, 3)), [1.0])[0].shape == (0, 2)
    assert sphere_sphere_overlaps(np.zeros((0, 3)), np.zeros(0))[0].shape == (0, 2)


@pytest.mark.parametrize("seed", range(3))
def test_sphere_box_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    rot = quaternion_to_matrix(q)
    center, e = rng.normal(size=3) * 0.1, rng.uniform(0.05, 0.2, size=3)
    x = center + rng.uniform(-0.4, 0.4, size=(400, 3))
    r = rng.uniform(0.01, 0.05, size=400)
    which, depth, inside = sphere_box_overlaps(x, r, center, rot, e)
    local = (x - center) @ rot
    outside_gap = np.linalg.norm(np.maximum(np.abs(local) - e, 0.0), axis=1)
    is_inside = np.all(np.abs(local) <= e, axis=1)
    face_gap = np.min(e - np.abs(local), axis=1)
    expected_depth = np.where(is_inside, r + face_gap, r - outside_gap)
    expected = np.flatnonzero(is_inside | (expected_depth > 1e-12 * r))
    np.testing.assert_array_equal(which, expected)
    np.testing.assert_allclose(depth, expected_depth[expected], rtol=1e-12)
    np.testing.assert_array_equal(inside, is_inside[expected])
    assert 0 < len(which) < 400 and inside.any()
