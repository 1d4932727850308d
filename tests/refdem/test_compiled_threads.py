"""Two threads give the bits of one (REFDEM_THREADS, refdem.compiled.threads).

The linear contact pass computes the pairs (at once with threads) and then gathers each body's sums
in table order (sphere_contacts._gather_sides); Newton's loops split the bodies. The scenes of
tests/refdem/test_compiled.py (contacts that start, slide and end, walls and a rotated floor, the
steps the box pass declines, the global-stiffness step whose sums the pass makes, blocked DOFs) run
with 1 and with 2 threads and every state array must be equal. The Hertz–Mindlin and
cohesion-moment passes do the same (their pairs at once, then body_sums.gather_rows): the scenes of
test_compiled_hertz.py and test_compiled_moment.py with 1 and 2 threads, every array compared
(forces, torques, shear forces, moments, the whole history, the energies).
"""
from __future__ import annotations

import numpy as np
import pytest

numba = pytest.importorskip("numba")
import test_compiled as linear  # noqa: E402
import test_compiled_hertz as hertz  # noqa: E402
import test_compiled_moment as moment  # noqa: E402

from refdem import compiled  # noqa: E402
from refdem.compiled import newton  # noqa: E402

TWO = numba.config.NUMBA_NUM_THREADS >= 2
needs_two = pytest.mark.skipif(not TWO, reason="Numba sees one core (NUMBA_NUM_THREADS = 1): no second thread")


def run_with(monkeypatch, threads: int, **kw):
    monkeypatch.setenv("REFDEM_THREADS", str(threads))
    state, used, seen = linear.run("compiled", **kw)
    return state, used, seen


@needs_two
@pytest.mark.parametrize("seed, tilted, inside, newton_kw", [
    (1, False, False, {}),                                        # walls; both passes every step
    (3, True, False, {}),                                         # rotated floor
    (4, False, True, {}),                                         # a centre inside the floor: declined steps
    (5, False, False, dict(damping=0.0, blocked_spheres=True)),   # Newton without damping, blocked DOFs
])
def test_two_threads_give_the_bits_of_one(monkeypatch, seed, tilted, inside, newton_kw):
    kw = dict(seed=seed, tilted=tilted, centre_inside=inside, **newton_kw)
    one, used_one, seen_one = run_with(monkeypatch, 1, **kw)
    two, used_two, seen_two = run_with(monkeypatch, 2, **kw)
    assert one.keys() == two.keys()
    differing = [key for key in one if not np.array_equal(one[key], two[key])]
    assert not differing, differing
    assert used_one == used_two and used_two["sphere_sphere"] == (120, 0)
    assert seen_two["ended"] > 0 and seen_two["box_contacts"] > 5 and dict(two["energy"].tolist())["friction_dissipation"] > 0


def differing_arrays(one: dict, two: dict) -> list:
    assert one.keys() == two.keys()
    return [key for key in one if not np.array_equal(one[key], two[key])]


@needs_two
@pytest.mark.parametrize("seed, tilted, inside, materials, betas", [
    (2, False, False, 2, (0.3, 0.1)),   # two materials, damped: viscous normal and shear forces
    (3, True, False, 1, (0.5, 0.5)),    # rotated floor
    (4, False, True, 2, (0.2, 0.0)),    # a centre inside the floor: declined steps
])
def test_two_threads_give_the_bits_of_one_with_hertz_mindlin(monkeypatch, seed, tilted, inside, materials, betas):
    kw = dict(seed=seed, tilted=tilted, centre_inside=inside, materials=materials,
              make_scene=lambda **k: hertz.hertz_scene(*betas, **k))
    one, used_one, _ = run_with(monkeypatch, 1, **kw)
    two, used_two, seen = run_with(monkeypatch, 2, **kw)
    assert not differing_arrays(one, two), differing_arrays(one, two)
    assert used_one == used_two and used_two["sphere_sphere"] == (120, 0) and "sphere_sphere.shear_elastic" in two
    assert seen["ended"] > 0 and seen["box_contacts"] > 5
    energy = dict(two["energy"].tolist())
    assert energy["friction_dissipation"] > 0 and energy["viscous_dissipation"] > 0


@needs_two
@pytest.mark.parametrize("name", list(moment.CASES))
def test_two_threads_give_the_bits_of_one_with_the_moment_law(monkeypatch, name):
    monkeypatch.setenv("REFDEM_THREADS", "1")
    one, used_one, _, events_one = moment.case_run("compiled", name)
    monkeypatch.setenv("REFDEM_THREADS", "2")
    two, used_two, seen, events_two = moment.case_run("compiled", name)
    assert not differing_arrays(one, two), differing_arrays(one, two)
    assert used_one == used_two and used_two["sphere_sphere"] == (120, 0)
    assert events_one == events_two
    assert {key for key, count in events_two.items() if count > 0} == set(moment.CASES[name]["events"])
    assert seen["ended"] > 0


@needs_two
def test_the_thread_count_reaches_the_passes_and_newton(monkeypatch):
    from refdem.engines import build_pipeline

    monkeypatch.setenv("REFDEM_THREADS", "2")
    scene = linear.scene_of(1, tilted=False, centre_inside=False)
    loop = build_pipeline(scene, skin=2e-4, kernels="compiled")[2]
    assert {p.threads for p in loop.passes.values()} == {2}
    assert newton._loop("velocities") is not newton._ONE_THREAD["velocities"]
    monkeypatch.setenv("REFDEM_THREADS", "1")
    assert newton._loop("velocities") is newton._ONE_THREAD["velocities"]
    scene = linear.scene_of(1, tilted=False, centre_inside=False)
    assert {p.threads for p in build_pipeline(scene, skin=2e-4, kernels="compiled")[2].passes.values()} == {1}


@needs_two
@pytest.mark.parametrize("make_scene", [
    lambda: hertz.hertz_scene(0.2, 0.1, seed=1, tilted=False, centre_inside=False),
    lambda: moment.moment_scene(1, moment.moment_materials("total", "initial", cohesion=1e4)),
], ids=["hertz_mindlin", "moment"])
def test_the_thread_count_reaches_the_hertz_and_moment_passes(monkeypatch, make_scene):
    from refdem.engines import build_pipeline

    for count in (2, 1):
        monkeypatch.setenv("REFDEM_THREADS", str(count))
        passes = build_pipeline(make_scene(), skin=2e-4, kernels="compiled")[2].passes.values()
        assert len(passes) == 2 and {p.threads for p in passes} == {count}


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5", "999"])
def test_a_bad_thread_count_names_the_variable_and_the_range(monkeypatch, value):
    monkeypatch.setenv("REFDEM_THREADS", value)
    with pytest.raises(ValueError, match=f"REFDEM_THREADS='{value}': allowed"):
        compiled.threads()


def test_one_thread_is_the_default(monkeypatch):
    monkeypatch.delenv("REFDEM_THREADS", raising=False)
    assert compiled.threads() == 1


_COMPARE = """
import os, sys
sys.path.append({tests!r})
import numpy as np
import test_compiled as t
kw = dict(seed=1, tilted=False, centre_inside=False)
reference, _, _ = t.run("numpy", **kw)
os.environ["REFDEM_THREADS"] = "2"
two, used, _ = t.run("compiled", **kw)
print(used["sphere_sphere"], sorted(k for k in reference if not np.array_equal(reference[k], two[k])))
"""


@needs_two
def test_a_gather_out_of_table_order_breaks_the_bits(tmp_path):
    """A bug planted in the gather (each body's contacts summed in reverse order: the same forces up
    to rounding; one and two threads then agree with each other) is caught against the NumPy path."""
    from pathlib import Path

    from planted_source import planted_copy, run_python

    copy = planted_copy("compiled_gather_reversed", tmp_path / "copy")
    out = run_python(copy, _COMPARE.format(tests=str(Path(__file__).resolve().parent)))
    assert out.returncode == 0, out.stderr[-3000:]
    last = out.stdout.strip().splitlines()[-1]
    assert last.startswith("(120, 0) ["), last
    assert "'pos'" in last and "'vel'" in last, last


_COMPARE_LAWS = """
import os, sys
sys.path.append({tests!r})
import numpy as np
import test_compiled as t
import test_compiled_hertz as hertz
import test_compiled_moment as moment

def differing(a, b):
    return sorted(k for k in a if not np.array_equal(a[k], b[k]))

kw = dict(seed=2, tilted=False, centre_inside=False, materials=2, make_scene=lambda **k: hertz.hertz_scene(0.3, 0.1, **k))
reference, _, _ = t.run("numpy", **kw)
os.environ["REFDEM_THREADS"] = "1"
one, used, _ = t.run("compiled", **kw)
os.environ["REFDEM_THREADS"] = "2"
two, _, _ = t.run("compiled", **kw)
print("hertz", used["sphere_sphere"], differing(reference, one), differing(one, two))
reference, _, _, _ = moment.case_run("numpy", "incremental-plastic")
os.environ["REFDEM_THREADS"] = "1"
one, used, _, _ = moment.case_run("compiled", "incremental-plastic")
os.environ["REFDEM_THREADS"] = "2"
two, _, _, _ = moment.case_run("compiled", "incremental-plastic")
print("moment", used["sphere_sphere"], differing(reference, one), differing(one, two))
"""


@needs_two
def test_a_gather_order_that_depends_on_the_thread_breaks_only_the_two_thread_bits(tmp_path):
    """A bug planted in the Hertz and moment passes' gather (the second thread's bodies sum their
    contacts in reverse table order: one thread still gives the NumPy reference's bits) is caught by
    the comparison of 2 threads with 1, in both laws."""
    from pathlib import Path

    from planted_source import planted_copy, run_python

    copy = planted_copy("compiled_gather_order_per_thread", tmp_path / "copy")
    # workqueue splits every parallel loop evenly; under TBB the second thread may sleep through
    # loops this small (it is not thread-safe: only for this process, which runs no Python threads)
    out = run_python(copy, _COMPARE_LAWS.format(tests=str(Path(__file__).resolve().parent)),
                     env={"NUMBA_THREADING_LAYER": "workqueue"})
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.strip().splitlines()[-2:]
    for law, line in zip(("hertz", "moment"), lines):
        assert line.startswith(f"{law} (120, 0) [] ["), line  # every step compiled; one thread: the reference's bits
        assert "'pos'" in line and "'vel'" in line and "'angvel'" in line, line  # two threads differ


@needs_two
def test_two_threads_that_really_split_give_the_bits_of_one_in_every_law():
    """The Hertz–Mindlin and moment comparisons of 1 and 2 threads under Numba's workqueue layer,
    which splits every parallel loop evenly (under TBB a loaded machine may run these small loops
    on one thread, and the in-process tests above would then compare one thread with itself)."""
    from pathlib import Path

    from planted_source import run_python

    root = Path(__file__).resolve().parents[2]
    tests = str(Path(__file__).resolve().parent)
    out = run_python(root, _COMPARE_LAWS.format(tests=tests), env={"NUMBA_THREADING_LAYER": "workqueue"})
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.strip().splitlines()[-2:]
    assert lines == ["hertz (120, 0) [] []", "moment (120, 0) [] []"], lines
    out = run_python(root, _COMPARE.format(tests=tests), env={"NUMBA_THREADING_LAYER": "workqueue"})  # the linear pass
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "(120, 0) []", out.stdout[-500:]
