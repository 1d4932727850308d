"""The periodic loop's compiled per-step work (refdem.compiled.periodic_cell, the periodic checks of
refdem.compiled.checks) gives the NumPy reference's answers, to the bit (bytes compared: a cell
distance of -0.0 is not one of 0.0).

* the nearest image of the potential pairs, against :func:`refdem.periodic.geometry.update_images`:
  a box, a sheared cell, a cell sheared by more than half a period, positions unwrapped over
  several periods (pairs across the boundary, and far apart), contacts keeping their own rows;
  a pair at a rounding tie is left to the reference;
* the cell stress (S1), the controller's mean stiffness (C2) and the unbalanced force (NumPy's
  pairwise sums), against the NumPy sums, on 1 to 300 and 5000 contacts (4 to 1666 bodies) with
  zero and negative-zero entries;
* the collider's checks: never "nothing to do" where the reference would search or refuse the cell.

Bugs planted in the compiled copies only (tests/planted_source.py) are each caught.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("numba")

from refdem.compiled import checks, periodic_cell  # noqa: E402
from refdem.interactions import ContactTable  # noqa: E402
from refdem.periodic import PeriodicCell, PeriTriaxController  # noqa: E402
from refdem.periodic.collider import PeriodicCollider, check_cell_reach  # noqa: E402
from refdem.periodic.geometry import CELL_DIST, update_images  # noqa: E402
from refdem.periodic.stress import cell_stress, unbalanced  # noqa: E402

SIDE = 0.05
#: (name, H): a box, a small shear, shears of more than half a period (x-y, and z-x with y-z)
CELLS = {
    "box": np.diag([SIDE, 0.8 * SIDE, 1.1 * SIDE]),
    "sheared": np.array([[SIDE, 0.1 * SIDE, 0.0], [0.0, SIDE, 0.0], [0.0, 0.0, SIDE]]),
    "sheared_past_half": np.array([[SIDE, 0.7 * SIDE, 0.0], [0.0, SIDE, -0.55 * SIDE], [-0.6 * SIDE, 0.0, SIDE]]),
}


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def pair_table(rng, n_bodies: int, n_pairs: int, real_fraction: float = 0.3) -> ContactTable:
    """Random pairs i < j, some of them contacts whose cell distances (7, -3, 2) must stay."""
    keys = np.unique(np.sort(rng.integers(0, n_bodies, size=(n_pairs, 2)), axis=1), axis=0)
    keys = keys[keys[:, 0] < keys[:, 1]]
    table = ContactTable("sphere_sphere")
    table.add_field(CELL_DIST, (3,))
    table.set_pairs(keys)
    table.real[:] = rng.random(len(table)) < real_fraction
    table[CELL_DIST][table.real] = (7.0, -3.0, 2.0)
    return table


def unwrapped_positions(rng, hsize: np.ndarray, n: int) -> np.ndarray:
    """Bodies spread over reduced coordinates in [-2, 3): up to a few periods apart, as unwrapped
    positions drift; half of them near one body (short separations across the boundary)."""
    s = rng.uniform(-2.0, 3.0, size=(n, 3))
    s[: n // 2] = np.floor(s[: n // 2]) + 0.02 * rng.standard_normal((n // 2, 3))  # near the lattice points
    return s @ hsize.T


def images_both_ways(hsize: np.ndarray, pos: np.ndarray, table: ContactTable) -> tuple[bool, np.ndarray, np.ndarray]:
    cell = PeriodicCell(hsize)
    reference = update_images(cell, pos, _copy_table(table)).copy()
    fast = table[CELL_DIST].copy()
    decided = periodic_cell.nearest_images(pos, table.id1, table.id2, table.real, cell.inverse, cell.hsize,
                                           cell.sheared, fast)
    return bool(decided), reference, fast


def _copy_table(table: ContactTable) -> ContactTable:
    copy = ContactTable(table.name, table.fields)
    copy.id1, copy.id2, copy.real = table.id1.copy(), table.id2.copy(), table.real.copy()
    copy.history = {k: v.copy() for k, v in table.history.items()}
    return copy


def image_mismatches(seed: int = 3) -> list[str]:
    """The cells of CELLS whose compiled nearest images differ from the reference's (or were not decided)."""
    out = []
    for name, hsize in CELLS.items():
        rng = np.random.default_rng(seed)
        pos = unwrapped_positions(rng, hsize, 120)
        table = pair_table(rng, len(pos), 3000)
        decided, reference, fast = images_both_ways(hsize, pos, table)
        if not decided:
            out.append(f"{name}: undecided")
        elif not same_bits(reference, fast):
            out.append(name)
    return out


def test_the_compiled_nearest_images_are_the_reference_bits():
    assert image_mismatches() == []
    # the scenes have what the loop must get right: images far away, negative zeros in a box,
    # contacts untouched; in the cell sheared past half a period, best images outside the
    # rounded reduced separation's own cell
    for name, hsize in CELLS.items():
        rng = np.random.default_rng(3)
        pos = unwrapped_positions(rng, hsize, 120)
        table = pair_table(rng, len(pos), 3000)
        _, reference, fast = images_both_ways(hsize, pos, table)
        potential = ~table.real
        assert np.abs(reference[potential]).max() >= 3.0
        assert np.all(fast[table.real] == (7.0, -3.0, 2.0))
        if name == "box":
            assert np.signbit(reference[potential][reference[potential] == 0.0]).any()
        if name == "sheared_past_half":
            cell = PeriodicCell(hsize)
            sep = pos[table.id2[potential]] - pos[table.id1[potential]]
            rounded = -np.round(sep @ cell.inverse.T)
            assert np.any(reference[potential] != rounded)


@pytest.mark.parametrize("name", ["box", "sheared"])
def test_a_rounding_tie_is_left_to_the_reference(name):
    """A pair exactly half a period apart (and, in a box, one with a zero reduced coordinate, whose
    sign decides -0.0 or 0.0) is not decided; the pass then runs the reference (same bits)."""
    from refdem.compiled.periodic_contacts import PeriodicContactPass

    hsize = CELLS[name]
    pos = np.array([[0.01, 0.01, 0.01], [0.01 + 0.5 * hsize[0, 0], 0.012, 0.013], [0.02, 0.01, 0.02]])
    table = ContactTable("sphere_sphere")
    table.add_field(CELL_DIST, (3,))
    table.set_pairs(np.array([[0, 1], [0, 2]]))
    decided, reference, _ = images_both_ways(hsize, pos, table)
    assert not decided
    cell = PeriodicCell(hsize)
    scene = SimpleNamespace(bodies=SimpleNamespace(pos=pos))
    PeriodicContactPass(cell).closest_points(scene, table)
    assert same_bits(table[CELL_DIST], reference)
    if name == "box":  # x1 == x2 exactly in the second pair
        pos[2, 0] = pos[0, 0]
        pos[1] = pos[0] + 0.01
        assert not images_both_ways(hsize, pos, table)[0]


def contact_scene(rng, n_contacts: int, hsize: np.ndarray):
    """A stand-in scene with ``n_contacts`` real contacts of random forces, normals and stiffnesses,
    zeros and negative zeros among them (what cell_stress and the controller's update read)."""
    n = max(4, n_contacts // 3)
    table = pair_table(rng, n, 3 * n_contacts + 10, real_fraction=0.0)
    real = np.flatnonzero(rng.random(len(table)) < 0.7)[:n_contacts]
    table.real[real] = True
    h = table.history
    for key in ("normal_force", "shear_force", "normal"):
        values = rng.standard_normal((len(table), 3))
        values[rng.random(values.shape) < 0.1] = 0.0
        values[rng.random(values.shape) < 0.05] = -0.0
        h[key][:] = values
    h["normal"] /= np.maximum(np.linalg.norm(h["normal"], axis=1), 1e-12)[:, None]
    h["kn"][:], h["ks"][:] = rng.uniform(1e4, 1e6, len(table)), rng.uniform(1e3, 1e5, len(table))
    h[CELL_DIST][:] = rng.integers(-2, 3, size=(len(table), 3))
    pos = unwrapped_positions(rng, hsize, n)
    pos[rng.integers(0, n, 2)] = 0.0
    force = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-3, 3, (n, 1))
    force[rng.random(force.shape) < 0.1] = 0.0
    blocked = np.zeros((n, 6), bool)
    blocked[rng.random(n) < 0.1] = True  # some bodies fully blocked (not dynamic), some DOFs of others
    blocked[rng.random((n, 6)) < 0.2] = True
    bodies = SimpleNamespace(pos=pos, force=force, mass=rng.uniform(1e-4, 1e-2, n), blocked=blocked,
                             dynamic=~blocked.all(axis=1))
    gravity = (0.0, 0.0, 0.0) if n_contacts % 3 else (0.0, -9.81, 0.0)
    return SimpleNamespace(bodies=bodies, contacts={"sphere_sphere": table}, cell=PeriodicCell(hsize), gravity=gravity)


def sum_mismatches(seed: int = 5) -> list[str]:
    """(size, what) of the cell stress or stiffness sums whose compiled bits differ from NumPy's."""
    out = []
    rng = np.random.default_rng(seed)
    for size in (*range(1, 301, 7), 5000):
        hsize = CELLS["sheared_past_half" if size % 2 else "box"]
        scene = contact_scene(rng, size, hsize)
        scene.cell.trsf = np.diag([1.01, 0.99, 1.0])
        if not same_bits(cell_stress(scene), cell_stress(scene, compiled=True)):
            out.append(f"{size}: stress")
        numpy, fast = PeriTriaxController(), PeriTriaxController()
        fast.compiled = True
        numpy.update(scene)
        fast.update(scene)
        if not same_bits(numpy.stiff, fast.stiff):
            out.append(f"{size}: stiffness")
        if not same_bits(numpy.stress_tensor, fast.stress_tensor):
            out.append(f"{size}: controller stress")
        if not same_bits(np.float64(unbalanced(scene)), np.float64(unbalanced(scene, compiled=True))):
            out.append(f"{size}: unbalanced")
    return out


def test_the_compiled_cell_sums_are_the_reference_bits():
    assert sum_mismatches() == []


def test_the_pairwise_sum_is_numpys():
    """refdem.compiled.periodic_cell.pairwise_sum against np.sum: every length to 1500 (the blocks of
    8 and 128 and their rests), NumPy's buffer size 8192 and beyond, values over six decades."""
    rng = np.random.default_rng(2)
    for n in (*range(0, 1501), 8191, 8192, 8193, 50_000, 200_001):
        a = rng.random(n) * 10.0 ** rng.integers(-3, 3, n)
        assert same_bits(np.float64(np.sum(a)), np.float64(0.0 + periodic_cell.pairwise_sum(a, 0, n))), n


def test_the_cell_lengths_are_numpys_norm():
    """PeriodicCell.size (Python floats, cached per hsize) against np.linalg.norm(H, axis=0)."""
    rng = np.random.default_rng(4)
    for _ in range(3000):
        hsize = np.diag(rng.uniform(0.01, 1.0, 3)) + rng.standard_normal((3, 3)) * 10.0 ** rng.integers(-12, 0)
        hsize[rng.random((3, 3)) < 0.3] = 0.0
        hsize[np.diag_indices(3)] = np.abs(hsize[np.diag_indices(3)]) + 1e-3
        if np.linalg.det(hsize) > 0.0:
            assert same_bits(PeriodicCell(hsize).size, np.linalg.norm(hsize, axis=0))


def collider_wrong_answers(seed: int = 11, trials: int = 400) -> tuple[int, int, int]:
    """(compiled "complete" where the reference searches, compiled "reach clear" where the reference
    refuses the cell, compiled "complete" answers): random moves and deformations around the threshold."""
    rng = np.random.default_rng(seed)
    skin, radius = 2e-4, np.full(60, 2e-3)
    reach = 2.0 * float(radius.max()) + skin
    wrong = wrong_reach = complete = 0
    for t in range(trials):
        hsize = CELLS[("box", "sheared", "sheared_past_half")[t % 3]].copy()
        collider = PeriodicCollider(PeriodicCell(hsize), skin, compiled=True)
        pos_ref = unwrapped_positions(rng, hsize, len(radius))
        collider._pos_ref, collider._inverse_ref = pos_ref, collider.cell.inverse.copy()
        strain = rng.choice([0.0, 1.0]) * rng.uniform(0.0, 0.06) * skin / reach * rng.standard_normal((3, 3))
        collider.cell.hsize = hsize + strain @ hsize
        move = rng.uniform(0.0, 0.8) * skin * rng.standard_normal((len(radius), 3)) / np.sqrt(3.0)
        pos = (pos_ref @ (collider.cell.hsize @ collider._inverse_ref).T) + move
        if collider.still_complete(pos, reach):
            complete += 1
            wrong += collider.needs_search(pos, radius)
        # a cell squeezed around the reach limit
        small = np.diag(rng.uniform(3.9, 4.1, 3) * reach) @ (np.eye(3) + 0.2 * rng.standard_normal((3, 3)) * (t % 2))
        if np.linalg.det(small) > 0.0 and checks.cell_reach_clear(np.linalg.inv(small), reach):
            try:
                check_cell_reach(PeriodicCell(small), reach)
            except ValueError:
                wrong_reach += 1
    return wrong, wrong_reach, complete


def test_the_compiled_collider_checks_never_skip_a_search():
    wrong, wrong_reach, complete = collider_wrong_answers()
    assert wrong == 0 and wrong_reach == 0
    assert complete > 100  # the check does answer "nothing to do" (the steps it saves)


_PLANTED = """
import sys
sys.path.append({tests!r})
import test_compiled_cell as t
print("RESULT", dict(images=t.image_mismatches(), sums=t.sum_mismatches(), collider=t.collider_wrong_answers()[:2]))
"""


@pytest.mark.parametrize("bug, key, expected", [
    ("compiled_nearest_image_zero_sign", "images", ["box"]),
    ("compiled_nearest_image_two_offsets", "images", ["sheared", "sheared_past_half"]),
    ("compiled_stress_branch_sign", "sums", "stress"),
    ("compiled_stiffness_ks_as_kn", "sums", "stiffness"),
    ("compiled_pairwise_sum_sequential_block", "sums", "unbalanced"),
    ("compiled_cell_check_without_deformation", "collider", None),
])
def test_a_bug_planted_in_the_compiled_cell_work_is_caught(tmp_path, bug, key, expected):
    """Each bug breaks its own comparison: the named cells' images, the named sums, or the
    collider's check says "nothing to do" where the reference searches."""
    import ast

    from planted_source import planted_copy, run_python

    copy = planted_copy(bug, tmp_path / "copy")
    out = run_python(copy, _PLANTED.format(tests=str(Path(__file__).resolve().parent)))
    assert out.returncode == 0, out.stderr[-3000:]
    last = out.stdout.strip().splitlines()[-1]
    assert last.startswith("RESULT "), last
    result = ast.literal_eval(last[len("RESULT "):])
    if key == "images":
        assert result["images"] == expected, result
    elif key == "sums":
        assert result["sums"] and all(m.endswith(expected) for m in result["sums"]), result
    else:
        assert result["collider"][0] > 0, result
