"""Tests of refdem.collider: exact pair lists, the Verlet re-search rule, and a control for it.

The oracles below are written independently of the collider (distances with ``np.linalg.norm``,
the box distance by projection on the box axes), so a wrong formula in the collider shows up as a
disagreement, not as the same error on both sides.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import Phase, given, settings, strategies as st

from refdem import collider as C
from refdem.collider import VerletCollider

# --------------------------------------------------------------------------------------------
# independent oracles and scene builders


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n,3,3) uniformly random rotation matrices (from unit quaternions)."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


def axis_rotation(axis, angle: float) -> np.ndarray:
    """(3,3) rotation by ``angle`` about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def oracle_box_distance(points, centre, rot, half):
    """Distance to the solid box by projection on each box axis: sum_k max(|(x-c).a_k| - e_k, 0)^2."""
    excess = np.zeros(len(points))
    for k in range(3):
        s = np.abs((points - centre) @ rot[:, k])
        excess += np.maximum(s - half[k], 0.0) ** 2
    return np.sqrt(excess)


def oracle_sphere_pairs(pos, radius, is_sphere, extra):
    """Set of global pairs (i<j) of spheres with |x_i - x_j| < r_i + r_j + extra."""
    ids = np.flatnonzero(is_sphere)
    p, r = pos[ids], radius[ids]
    dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    ii, jj = np.nonzero((dist < r[:, None] + r[None, :] + extra) & np.triu(np.ones_like(dist, bool), 1))
    return set(zip(ids[ii].tolist(), ids[jj].tolist()))


def oracle_box_pairs(pos, radius, is_sphere, box_ids, box_rot, box_half, extra):
    """Set of (box id, sphere id) with distance(centre, box) < r + extra."""
    ids = np.flatnonzero(is_sphere)
    out = set()
    for b, rot, half in zip(box_ids, box_rot, box_half):
        d = oracle_box_distance(pos[ids], pos[b], rot, half)
        out |= {(int(b), int(s)) for s in ids[d < radius[ids] + extra]}
    return out


def as_set(pairs: np.ndarray) -> set:
    return set(map(tuple, pairs.tolist()))


def missed_contacts(col: VerletCollider, state) -> tuple[set, set]:
    """Currently overlapping pairs (brute force, exact overlap test) that the lists lack."""
    overlapping_spheres = oracle_sphere_pairs(state["pos"], state["radius"], state["is_sphere"], 0.0)
    overlapping_boxes = oracle_box_pairs(**state, extra=0.0)
    return overlapping_spheres - as_set(col.sphere_pairs), overlapping_boxes - as_set(col.box_pairs)


def random_scene(seed: int, n_spheres: int, n_boxes: int, size_ratio: float, solid_fraction: float):
    """Spheres with log-uniform radii in [1, size_ratio] (x 1e-3 m) in a cube, and boxes placed
    around and inside it with random orientations; box ids are shuffled among the sphere ids."""
    rng = np.random.default_rng(seed)
    r_sph = 1e-3 * np.exp(rng.uniform(0.0, np.log(size_ratio), n_spheres))
    side = (np.sum(4.0 / 3.0 * np.pi * r_sph**3) / solid_fraction) ** (1.0 / 3.0)
    n = n_spheres + n_boxes
    box_ids = np.sort(rng.choice(n, size=n_boxes, replace=False)).astype(np.int64)
    is_sphere = np.ones(n, bool)
    is_sphere[box_ids] = False
    pos = np.empty((n, 3))
    radius = np.zeros(n)
    pos[is_sphere] = rng.uniform(0.0, side, size=(n_spheres, 3)) + 0.37  # away from the origin
    radius[is_sphere] = r_sph
    pos[box_ids] = 0.37 + side * rng.uniform(-0.2, 1.2, size=(n_boxes, 3))
    box_half = side * rng.uniform(0.02, 0.5, size=(n_boxes, 3))
    box_rot = random_rotations(rng, n_boxes)
    return dict(pos=pos, radius=radius, is_sphere=is_sphere, box_ids=box_ids,
                box_rot=box_rot, box_half=box_half)


scene_params = st.fixed_dictionaries(dict(
    seed=st.integers(0, 2**32 - 1),
    n_spheres=st.integers(0, 300),
    n_boxes=st.integers(0, 6),
    size_ratio=st.floats(1.0, 20.0),
    solid_fraction=st.floats(0.05, 0.7),
))


# --------------------------------------------------------------------------------------------
# pair lists at a search


@settings(max_examples=60, deadline=None)
@given(params=scene_params, skin_fraction=st.floats(0.0, 1.0))
def test_search_methods_agree_exactly_and_match_the_oracle(params, skin_fraction):
    """kdtree == kdtree_single == brute exactly; lists == oracle up to rounding at the cutoff."""
    scene = random_scene(**params)
    skin = skin_fraction * 1e-3
    results = {}
    for method in ("kdtree", "kdtree_single", "brute"):
        col = VerletCollider(skin, method=method)
        assert col.update(**scene)
        results[method] = (col.sphere_pairs, col.box_pairs)
    for method in ("kdtree_single", "brute"):
        assert np.array_equal(results["kdtree"][0], results[method][0])
        assert np.array_equal(results["kdtree"][1], results[method][1])

    sphere_pairs, box_pairs = results["kdtree"]
    for pairs in (sphere_pairs, box_pairs):
        assert pairs.dtype == np.int64 and pairs.ndim == 2 and pairs.shape[1] == 2
        order = np.lexsort((pairs[:, 1], pairs[:, 0]))
        assert np.array_equal(order, np.arange(len(pairs))), "rows not sorted"
        assert len(np.unique(pairs, axis=0)) == len(pairs), "duplicate rows"
    assert (sphere_pairs[:, 0] < sphere_pairs[:, 1]).all()
    assert scene["is_sphere"][sphere_pairs].all()
    assert np.isin(box_pairs[:, 0], scene["box_ids"]).all() and scene["is_sphere"][box_pairs[:, 1]].all()

    # exactly the pairs within reach, allowing only for rounding right at the cutoff
    tiny = 1e-12
    got = as_set(sphere_pairs)
    assert oracle_sphere_pairs(scene["pos"], scene["radius"], scene["is_sphere"], skin - tiny) <= got
    assert got <= oracle_sphere_pairs(scene["pos"], scene["radius"], scene["is_sphere"], skin + tiny)
    got = as_set(box_pairs)
    assert oracle_box_pairs(**scene, extra=skin - tiny) <= got
    assert got <= oracle_box_pairs(**scene, extra=skin + tiny)
    # and so, in particular, every overlapping pair
    col = VerletCollider(skin)
    col.update(**scene)
    assert missed_contacts(col, scene) == (set(), set())


def test_pairs_exactly_at_the_cutoff_are_treated_alike_by_all_methods():
    """Pairs at exactly (in floating point) r_i + r_j + skin are not listed (strict <), pairs a few
    ulps inside are, by every method; pairs are on separate lines so only the partners interact."""
    skin = 3e-4
    radii = [(1e-3, 2e-2), (1e-3, 1e-3), (7e-3, 1e-3), (2e-2, 2e-2), (1.3e-3, 2.9e-3), (1e-3, 1e-3)]
    pos, radius, expected = [], [], set()
    for k, (ra, rb) in enumerate(radii):
        reach = ra + rb + skin  # same order of operations as the criterion
        inside = k % 2 == 1
        dx = reach * (1.0 - 4e-16) if inside else reach
        assert (dx < reach) == inside
        pos += [[0.0, 1.0 * k, 0.0], [dx, 1.0 * k, 0.0]]
        radius += [ra, rb]
        if inside:
            expected.add((2 * k, 2 * k + 1))
    args = dict(pos=np.array(pos), radius=np.array(radius), is_sphere=np.ones(len(radius), bool),
                box_ids=[], box_rot=np.zeros((0, 3, 3)), box_half=np.zeros((0, 3)))
    for method in ("kdtree", "kdtree_single", "brute"):
        col = VerletCollider(skin, method=method)
        col.update(**args)
        assert as_set(col.sphere_pairs) == expected, method


def test_box_distance_against_hand_values_and_oracle():
    rot = axis_rotation([0, 0, 1], np.pi / 4)  # box rotated 45 deg about z
    half = np.array([1.0, 2.0, 3.0])
    centre = np.array([1.0, -2.0, 0.5])
    local = np.array([
        [0.0, 0.0, 0.0],  # centre: inside
        [0.99, -1.99, 2.99],  # inside, near a corner
        [1.5, 0.0, 0.0],  # 0.5 beyond the +x face
        [0.0, 0.0, -4.0],  # 1 beyond the -z face
        [2.0, 3.0, 4.0],  # beyond a corner by (1, 1, 1)
    ])
    points = centre + local @ rot.T
    got = C.box_point_distance(points, centre, rot, half)
    np.testing.assert_allclose(got, [0, 0, 0.5, 1.0, np.sqrt(3)], rtol=1e-13, atol=1e-15)
    rng = np.random.default_rng(5)
    pts = rng.uniform(-6, 6, size=(2000, 3))
    for rot in random_rotations(rng, 5):
        np.testing.assert_allclose(C.box_point_distance(pts, centre, rot, half),
                                   oracle_box_distance(pts, centre, rot, half), rtol=1e-12, atol=1e-14)


def test_rotation_angle_is_accurate_for_small_and_large_angles():
    rng = np.random.default_rng(1)
    base = random_rotations(rng, 4)
    for angle in (0.0, 1e-12, 1e-7, 0.3, 2.0, np.pi):
        rot = np.stack([axis_rotation(rng.normal(size=3), angle) @ b for b in base])
        got = C.rotation_angle(rot, base)
        np.testing.assert_allclose(got, angle, rtol=1e-6, atol=1e-15)


def test_a_sphere_centre_inside_a_box_is_a_candidate():
    pos = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, -0.2], [5.0, 5.0, 5.0]])
    col = VerletCollider(1e-3)
    col.update(pos, [0.0, 1e-3, 1e-3], [False, True, True], [0], axis_rotation([1, 1, 0], 0.4)[None],
               [[1.0, 1.0, 1.0]])
    assert col.box_pairs.tolist() == [[0, 1]]
    assert col.sphere_pairs.shape == (0, 2)


def test_empty_and_tiny_scenes():
    col = VerletCollider(0.1)
    assert col.update(np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool), [], np.zeros((0, 3, 3)), np.zeros((0, 3)))
    assert col.sphere_pairs.shape == (0, 2) and col.box_pairs.shape == (0, 2)
    assert col.sphere_pairs.dtype == np.int64 and col.box_pairs.dtype == np.int64
    for method in C.SPHERE_PAIR_SEARCHES:
        col = VerletCollider(0.1, method=method)
        col.update([[0.0, 0, 0]], [1.0], [True], [], np.zeros((0, 3, 3)), np.zeros((0, 3)))
        assert col.sphere_pairs.shape == (0, 2)


def test_a_registered_search_is_used_by_name():
    calls = []

    def cell_grid_standin(pos, radius, skin):
        calls.append(len(pos))
        return C.search_sphere_pairs_brute(pos, radius, skin)

    C.register_sphere_pair_search("test_standin", cell_grid_standin)
    try:
        scene = random_scene(3, 50, 2, 5.0, 0.5)
        a, b = VerletCollider(1e-4, method="test_standin"), VerletCollider(1e-4)
        a.update(**scene)
        b.update(**scene)
        assert calls == [50] and np.array_equal(a.sphere_pairs, b.sphere_pairs)
    finally:
        del C.SPHERE_PAIR_SEARCHES["test_standin"]
    with pytest.raises(TypeError, match="callable"):
        C.register_sphere_pair_search("x", 3)


# --------------------------------------------------------------------------------------------
# the re-search rule


def _two_spheres_and_a_box():
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    return dict(pos=pos, radius=np.array([0.0, 0.1, 0.1]), is_sphere=np.array([False, True, True]),
                box_ids=np.array([0]), box_rot=np.eye(3)[None].copy(), box_half=np.array([[0.5, 0.5, 0.5]]))


def test_search_happens_only_when_a_bound_exceeds_half_the_skin():
    skin = 0.01
    s = _two_spheres_and_a_box()
    col = VerletCollider(skin)
    assert col.update(**s) and col.last_reason == "first call"
    assert not col.update(**s) and col.n_searches == 1

    s["pos"][1] += [0.49 * skin, 0, 0]  # in place: the collider must have copied its reference
    assert not col.update(**s)
    s["pos"][1] += [0.02 * skin, 0, 0]
    assert col.update(**s) and col.last_reason == "sphere moved"

    s["radius"][2] += 0.3 * skin
    s["pos"][2] += [0.0, 0.19 * skin, 0]
    assert not col.update(**s)  # 0.3 + 0.19 < 0.5
    s["radius"][2] += 0.02 * skin
    assert col.update(**s) and col.last_reason == "sphere moved"
    s["radius"][2] -= 0.9 * skin  # shrinking never forces a search
    assert not col.update(**s)

    # box: angle * |e| with |e| = sqrt(0.75)
    e = np.linalg.norm(s["box_half"][0])
    s["box_rot"][0] = axis_rotation([0, 1, 1], 0.49 * skin / e)
    assert not col.update(**s)
    s["box_rot"][0] = axis_rotation([0, 1, 1], 0.51 * skin / e)
    assert col.update(**s) and col.last_reason == "box moved"
    s["pos"][0] += [0.3 * skin, 0, 0]
    s["box_half"][0] += [0.0, 0.19 * skin, 0]
    assert not col.update(**s)
    s["box_half"][0] += [0.0, 0.02 * skin, 0]
    assert col.update(**s) and col.last_reason == "box moved"

    n = col.n_searches
    s2 = {k: v.copy() for k, v in s.items()}
    s2["is_sphere"][0] = True
    s2["radius"][0] = 0.1
    s2["box_ids"] = np.zeros(0, np.int64)
    s2["box_rot"], s2["box_half"] = np.zeros((0, 3, 3)), np.zeros((0, 3))
    assert col.update(**s2) and col.last_reason == "set of spheres changed"
    grown = {k: v.copy() for k, v in s2.items()}
    grown["pos"] = np.vstack([s2["pos"], [[9.0, 9.0, 9.0]]])
    grown["radius"] = np.append(s2["radius"], 0.1)
    grown["is_sphere"] = np.append(s2["is_sphere"], True)
    assert col.update(**grown) and col.last_reason == "number of bodies changed"
    assert col.n_searches == n + 2


#: per-step share of the skin/20 budget for each kind of motion, per scenario: spheres (growth,
#: drift, compaction) and boxes (translation, rotation, extent growth); each group sums to <= 1,
#: in absolute value, so every body's bound grows by at most skin/20 per step. The dominant term
#: differs per mode so that each term of the re-search rule is the one that matters in some run
#: ("walls": the sample expands, compaction < 0, while the walls close in).
MOTION_MODES = {
    "growth": dict(growth=0.7, drift=0.15, compaction=0.15, translate=0.1, rotate=0.1, extend=0.0),
    "drift": dict(growth=0.1, drift=0.8, compaction=0.1, translate=0.1, rotate=0.1, extend=0.0),
    "walls": dict(growth=0.05, drift=0.05, compaction=-0.9, translate=0.9, rotate=0.0, extend=0.1),
    "rotation": dict(growth=0.05, drift=0.05, compaction=0.0, translate=0.1, rotate=0.9, extend=0.0),
}


def compaction_run(seed: int, n_spheres: int, steps: int, skin: float, mode: str,
                   trigger_fraction: float = 0.5):
    """Spheres in a cube of six slab walls (ids 0..5) with two paddles inside (small boxes, ids 6
    and 7), all moving in small steps for ``steps`` steps.

    Spheres grow (random rates), drift with random constant velocities and are squeezed towards
    (or, compaction < 0, pushed away from) the centre; walls move inwards, paddles drift; all boxes rotate about random axes and grow
    (the paddles' corners sweep through the spheres, so the rotation term matters); magnitudes
    from ``MOTION_MODES[mode]`` (fractions of skin/20). After every ``update`` the lists are
    checked against the brute-force overlaps. Returns (collider, misses: list of
    (step, missed sphere pairs, missed box pairs), number of contacts that appeared on a step
    without a search).
    """
    w = MOTION_MODES[mode]
    unit = skin / 20.0
    rng = np.random.default_rng(seed)
    r = 1e-3 * np.exp(rng.uniform(0.0, np.log(4.0), n_spheres))
    side = (np.sum(4.0 / 3.0 * np.pi * r**3) / 0.45) ** (1.0 / 3.0)
    centre = np.full(3, side / 2)
    inward = -np.vstack([-np.eye(3), np.eye(3)])[[0, 3, 1, 4, 2, 5]]  # left right bottom top back front
    thick, length = 0.05 * side, 0.7 * side
    half = np.full((6, 3), length)
    half[np.arange(6), np.repeat(np.arange(3), 2)] = thick
    paddle_half = np.mean(r) * np.array([[3.0, 1.5, 0.5], [2.5, 2.0, 0.7]])
    paddle_pos = centre + rng.uniform(-0.25, 0.25, (2, 3)) * side
    nb = 8
    state = dict(
        pos=np.vstack([centre - (0.5 * side + thick) * inward, paddle_pos,
                       rng.uniform(0, side, size=(n_spheres, 3))]),
        radius=np.concatenate([np.zeros(nb), r]),
        is_sphere=np.concatenate([np.zeros(nb, bool), np.ones(n_spheres, bool)]),
        box_ids=np.arange(nb), box_rot=random_rotations(rng, nb), box_half=np.vstack([half, paddle_half]))
    state["box_rot"][:6] = np.eye(3)
    sph = state["is_sphere"]
    velocity = rng.normal(size=(n_spheres, 3))
    velocity *= rng.uniform(0.8, 1.0, (n_spheres, 1)) / np.linalg.norm(velocity, axis=1, keepdims=True)
    growth_rate = rng.uniform(0.8, 1.0, n_spheres)
    box_axis = rng.normal(size=(nb, 3))
    box_rate = rng.uniform(0.8, 1.0, nb)
    box_direction = np.vstack([inward, random_rotations(rng, 2)[:, 0]])
    paddle_spin = rng.normal(size=(2, 3))

    col = VerletCollider(skin, _trigger_fraction=trigger_fraction)
    misses, fresh, known = [], 0, set()
    for step in range(steps):
        if step:
            rel = state["pos"][sph] - centre
            shrink = w["compaction"] * unit / np.max(np.linalg.norm(rel, axis=1))
            state["pos"][sph] = centre + rel * (1.0 - shrink) + w["drift"] * unit * velocity
            state["radius"][sph] += w["growth"] * unit * growth_rate
            state["pos"][:nb] += w["translate"] * unit * box_rate[:, None] * box_direction
            e_norm = np.linalg.norm(state["box_half"], axis=1)
            dtheta = w["rotate"] * unit * box_rate / e_norm
            # paddles turn about an axis normal to their diagonal: the corners move at theta |e|
            diagonal = np.einsum("bij,bj->bi", state["box_rot"][6:], state["box_half"][6:])
            box_axis[6:] = np.cross(diagonal, paddle_spin)
            state["box_rot"] = np.stack([axis_rotation(a, t) @ R for a, t, R in
                                         zip(box_axis, dtheta, state["box_rot"])])
            state["box_half"] = state["box_half"] + w["extend"] * unit / np.sqrt(3.0)
        searched = col.update(**state)
        ms, mb = missed_contacts(col, state)
        if ms or mb:
            misses.append((step, ms, mb))
        now = oracle_sphere_pairs(state["pos"], state["radius"], sph, 0.0) | oracle_box_pairs(**state, extra=0.0)
        if not searched:
            fresh += len(now - known)
        known = now
    return col, misses, fresh


@pytest.mark.parametrize("mode", sorted(MOTION_MODES))
@settings(max_examples=4, deadline=None, phases=(Phase.explicit, Phase.reuse, Phase.generate))  # no slow shrinking
@given(seed=st.integers(0, 2**32 - 1), n_spheres=st.integers(30, 200))
def test_the_skin_rule_never_misses_a_contact(mode, seed, n_spheres):
    """Slow motion (bounds grow by skin/20 per step): no contact is ever missed, contacts do
    appear between searches (so the skin matters), and searches are rare."""
    steps, skin = 300, 2e-4
    col, misses, fresh = compaction_run(seed, n_spheres, steps, skin, mode)
    assert misses == []
    assert fresh > 0, "no contact appeared between searches: the test would not test the skin"
    assert col.n_searches <= steps / 5


@pytest.mark.parametrize("mode", ["drift", "growth", "walls"])
@pytest.mark.parametrize("seed", [0, 1])
def test_control_a_rule_with_the_full_skin_misses_contacts(mode, seed):
    """CONTROL for test_the_skin_rule_never_misses_a_contact: the same runs with the planted bug
    "search again when a bound exceeds skin" (instead of skin/2) must be caught by the checker."""
    _, misses, _ = compaction_run(seed, 150, 300, 2e-4, mode, trigger_fraction=1.0)
    assert misses, "the planted bug went unnoticed: the skin-rule test cannot fail"
    kind = 1 if mode in ("growth", "drift") else 2  # sphere pairs / box pairs missed
    assert any(m[kind] for m in misses)


def _corner_sweep_misses(skin: float, sphere_speed: float, trigger_fraction: float = 0.5) -> int:
    """Steps on which a sphere touches a turning plate but is not listed.

    A thin plate (half sizes 0.2, 0.1, 0.001 m) turns about z so that its corner region moves at
    theta |e| = skin/20 per step; the sphere starts 1.5 skin beyond reach, just off the +y edge at
    the corner, and moves towards the plate at ``sphere_speed`` (per step) in -y.
    """
    r = 1e-2
    half = np.array([0.2, 0.1, 0.001])
    dphi = skin / 20 / np.linalg.norm(half)
    sphere = np.array([half[0], half[1] + r + 1.5 * skin, 0.0])
    col = VerletCollider(skin, _trigger_fraction=trigger_fraction)
    missed = 0
    for k in range(60):
        rot = axis_rotation([0.0, 0.0, 1.0], k * dphi)
        pos = np.array([[0.0, 0.0, 0.0], sphere - [0.0, k * sphere_speed, 0.0]])
        col.update(pos, [0.0, r], [False, True], [0], rot[None], half[None])
        touching = oracle_box_distance(pos[1:], np.zeros(3), rot, half)[0] < r
        missed += int(touching and col.box_pairs.shape[0] == 0)
    return missed


def test_control_turning_plate_corner(monkeypatch):
    """CONTROL for the rotation term of the box bound (deterministic). A sphere approaching a
    turning plate is listed in time by the correct rule; the planted full-skin rule misses it; a
    static sphere is missed by a rule whose box bound ignores rotation."""
    skin = 1e-3
    assert _corner_sweep_misses(skin, skin / 20) == 0
    assert _corner_sweep_misses(skin, 0.0) == 0
    assert _corner_sweep_misses(skin, skin / 20, trigger_fraction=1.0) > 0
    monkeypatch.setattr(C, "rotation_angle", lambda rot, ref: np.zeros(len(rot)))
    assert _corner_sweep_misses(skin, 0.0) > 0


# --------------------------------------------------------------------------------------------
# bad input


def _args():
    return dict(pos=np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], radius=np.array([0.1, 0.1]),
                is_sphere=np.array([True, True]), box_ids=np.zeros(0, np.int64),
                box_rot=np.zeros((0, 3, 3)), box_half=np.zeros((0, 3)))


@pytest.mark.parametrize("skin", [-1.0, np.nan, np.inf])
def test_bad_skin(skin):
    with pytest.raises(ValueError, match="skin"):
        VerletCollider(skin)


def test_bad_method():
    with pytest.raises(ValueError, match="unknown method 'octree'.*brute"):
        VerletCollider(0.1, method="octree")


@pytest.mark.parametrize("field, value, message", [
    ("pos", np.zeros((2, 2)), "pos must have shape"),
    ("radius", np.zeros(3), "radius must have shape"),
    ("is_sphere", np.array([1, 1]), "is_sphere must be a bool"),
    ("pos", np.array([[0, 0, 0], [np.nan, 0, 0]]), r"pos is not finite for bodies \[1\]"),
    ("radius", np.array([0.1, 0.0]), r"radius must be finite and > 0.*\[1\]"),
    ("radius", np.array([-0.1, 0.1]), r"radius must be finite and > 0.*\[0\]"),
])
def test_bad_arrays(field, value, message):
    args = _args()
    args[field] = value
    with pytest.raises(ValueError, match=message):
        VerletCollider(0.1).update(**args)


def test_nan_appearing_between_searches_is_reported():
    args = _args()
    col = VerletCollider(0.1)
    col.update(**args)
    args["pos"][1, 2] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        col.update(**args)


@pytest.mark.parametrize("change, message", [
    (dict(box_ids=np.array([5])), r"box_ids must lie in \[0, 2\]"),
    (dict(box_ids=np.array([1])), "flagged is_sphere"),
    (dict(box_ids=np.array([0, 0])), "box_rot must have shape"),
    (dict(box_rot=2 * np.eye(3)[None]), "rotation matrices"),
    (dict(box_rot=-np.eye(3)[None]), "rotation matrices"),
    (dict(box_half=-np.ones((1, 3))), "box_half must be finite and >= 0"),
    (dict(box_half=np.ones((2, 3))), "box_half must have shape"),
    (dict(box_ids=np.array([0.0])), "box_ids must be a 1-d integer array"),
])
def test_bad_boxes(change, message):
    args = dict(pos=np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]), radius=np.array([0, 0.1, 0.1]),
                is_sphere=np.array([False, True, True]), box_ids=np.array([0]),
                box_rot=np.eye(3)[None], box_half=np.ones((1, 3)))
    args.update(change)
    with pytest.raises(ValueError, match=message):
        VerletCollider(0.1).update(**args)


def test_duplicate_box_ids():
    args = dict(pos=np.zeros((3, 3)), radius=np.array([0, 0, 0.1]), is_sphere=np.array([False, False, True]),
                box_ids=np.array([0, 0]), box_rot=np.tile(np.eye(3), (2, 1, 1)), box_half=np.ones((2, 3)))
    with pytest.raises(ValueError, match="duplicates"):
        VerletCollider(0.1).update(**args)
