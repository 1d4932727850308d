"""The compiled closest points of rotated boxes give the reference's bits.

:func:`refdem.compiled.sphere_contacts._rotated_closest_points` is
:func:`refdem.geometry.box_sphere.closest_box_points` (R clamp(R^T x, -e, e) per pair, NumPy's
einsum and clip) term by term. Which order NumPy's einsum sums its three products in depends on
its loops (and their SIMD form), so the box passes use the compiled copy only when
:func:`~refdem.compiled.sphere_contacts.rotated_closest_points_exact` found the same bits on this
machine. Here: where that check holds (the box passes then take the compiled copy), the two agree
bit for bit on many
more random scenes than the check's own, of every size, with centres inside, outside and on the
faces, exact zeros and boxes turned about one axis. Where it does not hold (another NumPy, another
CPU's einsum loops), the passes call the reference itself, which test_compiled.py's rotated-floor
scenes compare like any other step; the bit test is then skipped, saying why.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")
from refdem.compiled import sphere_contacts as sc  # noqa: E402
from refdem.geometry.box_sphere import closest_box_points  # noqa: E402
from refdem.scene import BoxRotations  # noqa: E402

_COMPARE = """
import numpy as np
from refdem.compiled import sphere_contacts as sc
rng = np.random.default_rng(11)
same = True
for n_pairs in (1, 2, 3, 6, 40):
    bodies, id1, id2 = sc._random_rotated_pairs(rng, 3, n_pairs)
    reference = sc.closest_box_points(bodies, id1, id2, sc.BoxRotations())[4]
    same = same and sc.compiled_closest_points(bodies, id1, id2, sc.BoxRotations(), sc.BoxSlots())[0].tobytes() == reference.tobytes()
print(sc.rotated_closest_points_exact(), same)
"""


def compare(rng, n_boxes: int, n_pairs: int) -> tuple[bool, bool]:
    bodies, id1, id2 = sc._random_rotated_pairs(rng, n_boxes, n_pairs)
    _, _, _, _, reference, inside = closest_box_points(bodies, id1, id2, BoxRotations())
    on_box, some_inside = sc.compiled_closest_points(bodies, id1, id2, BoxRotations(), sc.BoxSlots())
    return on_box.tobytes() == reference.tobytes(), some_inside == bool(inside.any())


def test_the_compiled_closest_points_are_the_reference_bits_on_random_rotated_boxes():
    if not sc.rotated_closest_points_exact():
        pytest.skip("NumPy's einsum sums in another order on this machine: the box passes keep the reference call")
    rng = np.random.default_rng(2026)
    for trial in range(600):
        n_pairs = int(rng.choice([1, 2, 3, 5, 8, 13, 100, 1000]))
        same, same_inside = compare(rng, int(rng.integers(1, 8)), n_pairs)
        assert same and same_inside, (trial, n_pairs)


def test_a_scene_with_a_centre_inside_is_declined_and_one_without_is_not():
    rng = np.random.default_rng(3)
    bodies, id1, id2 = sc._random_rotated_pairs(rng, 2, 200)
    on_box, inside = sc.compiled_closest_points(bodies, id1, id2, BoxRotations(), sc.BoxSlots())
    reference = closest_box_points(bodies, id1, id2, BoxRotations())[5]
    assert inside and reference.any()
    keep = np.flatnonzero(~reference)
    assert not sc.compiled_closest_points(bodies, id1[keep], id2[keep], BoxRotations(), sc.BoxSlots())[1]


@pytest.mark.parametrize("bug", ["compiled_closest_points_transposed", "compiled_closest_points_order"])
def test_a_bug_planted_in_the_compiled_closest_points_is_caught(tmp_path, bug):
    """A wrong formula (R x instead of R^T x) and a right one summed in another order than NumPy's:
    both make the compiled copy differ from the reference, and the machine check refuses the copy,
    so the passes keep the reference call (the first test above fails)."""
    from planted_source import planted_copy, run_python

    copy = planted_copy(bug, tmp_path / "copy")
    out = run_python(copy, _COMPARE)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "False False"


def test_the_planted_comparison_passes_on_the_unplanted_code(capsys):
    exec(compile(_COMPARE, "compare", "exec"), {})
    out = capsys.readouterr().out.strip()
    if sc.rotated_closest_points_exact():
        assert out == "True True"
    else:  # the check refused the copy on this machine; the few scenes here may or may not show why
        assert out.split()[0] == "False"
