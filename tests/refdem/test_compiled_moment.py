"""The compiled cohesion-moment passes (refdem.compiled.moment_contacts) give the NumPy reference's bits.

Whole runs with both kernel choices on the jittered heap of tests/refdem/test_compiled.py with
rolling and cohesion blocks: total and incremental forms, twist, rolling and twisting caps reached,
cohesion set on new contacts or at the first step, cohesive contacts that break (in tension and in
shear), non-fragile ones that yield, ``disables_friction``, two materials, a rotated floor, and the
steps the box pass leaves to the reference (a sphere centre inside the floor). Every history field,
the body state and the energies must be equal, and each run must have exercised what it claims.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")
import test_compiled as linear  # noqa: E402

from refdem.compiled import moment_contacts  # noqa: E402
from refdem.engines import build_pipeline  # noqa: E402
from refdem.laws.cohesion_moment import CohesionMoment  # noqa: E402
from refdem.physics_cohesive import CohesiveMaterials  # noqa: E402


def caps(eta):
    """Both materials' cap strengths: ``None`` (no cap, as demval.contract has it) or a number."""
    return (None, None) if eta is None else eta * np.ones(2)


def moment_materials(form: str, set_on: str, *, cohesion: float, fragile=(True, True), disables=(False, False),
                     eta_roll=0.02, eta_twist=0.01) -> CohesiveMaterials:
    """Rolling blocks on both materials (alpha_kr = 1, alpha_ktw = 0.5 and 1: unequal pair means),
    caps low enough to be reached by the heap's spin; cohesion ``cohesion`` Pa (0: none)."""
    two = np.ones(2)
    return CohesiveMaterials(
        alpha_kr=two, alpha_ktw=np.array([0.5, 1.0]), eta_roll=caps(eta_roll), eta_twist=caps(eta_twist),
        rolling=np.ones(2, bool), cohesive=np.full(2, cohesion > 0.0), normal_cohesion=cohesion * two,
        shear_cohesion=np.array([0.5, 1.0]) * cohesion, fragile=np.array(fragile), disables_friction=np.array(disables),
        form=form, set_on=set_on)


def moment_scene(seed: int, moments: CohesiveMaterials, tilted=False, inside=False, speed=1.0):
    """The heap of :func:`test_compiled.scene_of` with two materials at random (boxes: the first)
    and these moment materials; ``speed`` scales its velocities (faster: more contacts end)."""
    scene = linear.scene_of(seed, tilted=tilted, centre_inside=inside, materials=2)
    r = np.random.default_rng(seed + 100)
    b = scene.bodies
    spheres = np.flatnonzero(b.is_sphere)
    b.material[spheres] = r.integers(0, 2, len(spheres))
    b.material[~b.is_sphere] = 0
    b.vel[spheres] *= speed
    scene.materials = dataclasses.replace(scene.materials, moments=moments)
    return scene


def at_cap(history, real, moment: str, cap: str) -> int:
    """Real contacts whose moment equals its cap (to 1e-12 relative): the cap was applied."""
    size = np.linalg.norm(history[moment], axis=1)
    limit = history[cap] * np.linalg.norm(history["normal_force"], axis=1)
    return int((real & (limit > 0) & (np.abs(size - limit) <= 1e-12 * limit)).sum())


class Events:
    """What happened to the sphere–sphere contacts over a run (counted after every step): contacts at
    their rolling / twisting cap, with a twist, cohesive; cohesive contacts that lost their cohesion
    and stayed (broken in shear) or ended (broken in tension, or yielded when not fragile)."""

    def __init__(self):
        self.counts = dict(rolling_cap=0, twisting_cap=0, twisted=0, cohesive=0, broken_in_shear=0, cohesive_ended=0)
        self._last = None

    def __call__(self, scene) -> None:
        table = scene.contacts["sphere_sphere"]
        h, real, c = table.history, table.real.copy(), self.counts
        cohesive = real & (h["cohesive"] == 1.0)
        c["rolling_cap"] += at_cap(h, real, "moment_bending", "max_roll")
        c["twisting_cap"] += at_cap(h, real, "moment_twist", "max_twist")
        c["twisted"] += int((real & np.any(h["moment_twist"] != 0.0, axis=1)).sum())
        c["cohesive"] += int(cohesive.sum())
        if self._last is not None and self._last[0] is table.id1:  # the same pairs as one step before
            was = self._last[1]
            c["broken_in_shear"] += int((was & real & ~cohesive).sum())
            c["cohesive_ended"] += int((was & ~real).sum())
        self._last = (table.id1, cohesive)


def run(kernels: str, moments: CohesiveMaterials, steps: int = 120, **scene_kw):
    """(state, steps done/declined per compiled pass, what the run saw, Events counts) on :func:`moment_scene`."""
    events = Events()
    state, used, seen = linear.run(kernels, steps, make_scene=lambda **kw: moment_scene(moments=moments, **kw),
                                   observe=events, **scene_kw)
    return state, used, seen, events.counts


#: name -> moment materials, scene, and the events (:class:`Events`) the run must have seen
CASES = {
    # total form, cohesion on the contacts of the first step, fragile: breaks in shear and in tension;
    # a rotated floor
    "total-initial-rotated": dict(moments=dict(form="total", set_on="initial", cohesion=2e4), seed=11, tilted=True,
                                  events=("rolling_cap", "twisting_cap", "twisted", "cohesive", "broken_in_shear",
                                          "cohesive_ended")),
    # incremental form, cohesion on new contacts, a centre inside the floor (declined steps)
    "incremental-new-inside": dict(moments=dict(form="incremental", set_on="new_contacts", cohesion=2e4),
                                   seed=12, inside=True, events=("rolling_cap", "twisting_cap", "twisted", "cohesive")),
    # non-fragile cohesion (normal plasticity ends it, shear never breaks it), friction disabled while cohesive
    "incremental-plastic": dict(moments=dict(form="incremental", set_on="initial", cohesion=5e3,
                                             fragile=(False, False), disables=(True, True)), seed=13, speed=3.0,
                                events=("rolling_cap", "twisting_cap", "twisted", "cohesive", "cohesive_ended")),
    # total form, rolling resistance without cohesion, no cap on twist (None: the contacts' max_twist is -1)
    "total-no-cohesion": dict(moments=dict(form="total", set_on="new_contacts", cohesion=0.0, eta_twist=None),
                              seed=14, speed=2.0, events=("rolling_cap", "twisted")),
}


def case_run(kernels: str, name: str):
    spec = dict(CASES[name])
    spec.pop("events")
    return run(kernels, moment_materials(**spec.pop("moments")), **spec)


@pytest.mark.parametrize("name", list(CASES))
def test_compiled_moment_runs_are_bit_identical_to_the_numpy_path(name):
    fast, used, seen, events = case_run("compiled", name)
    plain, used_plain, _, events_plain = case_run("numpy", name)
    assert not used_plain
    assert fast.keys() == plain.keys()
    differing = [key for key in fast if not np.array_equal(fast[key], plain[key])]
    assert not differing, differing
    assert events == events_plain
    # the run exercised what it claims
    assert used["sphere_sphere"] == (120, 0)
    done, declined = used["box_sphere"]
    assert (0 < declined < 120 and done == 120 - declined) if CASES[name].get("inside") else (done, declined) == (120, 0)
    assert seen["sphere_contacts"] > 50 and seen["box_contacts"] > 5 and seen["ended"] > 0
    assert {key for key, count in events.items() if count > 0} == set(CASES[name]["events"]), events
    energy = dict(fast["energy"].tolist())
    assert energy["friction_dissipation"] > 0.0
    assert (energy["rolling_dissipation"] > 0.0) == (CASES[name]["moments"]["form"] == "incremental")


def test_moment_scenes_get_the_compiled_moment_passes():
    moments = moment_materials("total", "initial", cohesion=1e4)
    scene = moment_scene(1, moments)
    loop = build_pipeline(scene, skin=2e-4, kernels="compiled")[2]
    assert {type(p) for p in loop.passes.values()} == {moment_contacts.MomentSpherePass, moment_contacts.MomentBoxPass}
    assert isinstance(loop.law, CohesionMoment)
    assert all(p.physics is loop.physics for p in loop.passes.values())  # one first step of the run
    assert not build_pipeline(moment_scene(1, moments), skin=2e-4, kernels="numpy")[2].passes


_COMPARE = """
import sys
sys.path.append({tests!r})
import numpy as np
import test_compiled_moment as t
fast, used, _, _ = t.case_run("compiled", {name!r})
plain, _, _, _ = t.case_run("numpy", {name!r})
print(used["sphere_sphere"], sorted(k for k in fast if not np.array_equal(fast[k], plain[k])))
"""


@pytest.mark.parametrize("bug, name, differing", [
    ("compiled_incremental_twist_sign", "incremental-plastic", ("'sphere_sphere.moment_twist'", "'angvel'")),
    ("compiled_cohesion_kept_on_breaking", "total-initial-rotated", ("'sphere_sphere.shear_adhesion'",)),
    ("compiled_reference_not_conjugated", "total-no-cohesion", ("'sphere_sphere.moment_bending'", "'angvel'")),
])
def test_a_bug_planted_in_the_compiled_moment_pass_only_breaks_the_bits(tmp_path, bug, name, differing):
    """The bit-identity test above catches a bug planted in the compiled copy only."""
    from pathlib import Path

    from planted_source import planted_copy, run_python

    copy = planted_copy(bug, tmp_path / "copy")
    out = run_python(copy, _COMPARE.format(tests=str(Path(__file__).resolve().parent), name=name))
    assert out.returncode == 0, out.stderr[-3000:]
    last = out.stdout.strip().splitlines()[-1]
    assert last.startswith("(120, 0) ["), last  # the compiled pass ran every step ...
    assert all(key in last for key in differing), last  # ... and the results differ where the bug is
