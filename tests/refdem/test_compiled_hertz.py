"""The compiled Hertz–Mindlin passes (refdem.compiled.hertz_contacts) give the NumPy reference's bits.

Whole runs of the jittered heap of tests/refdem/test_compiled.py with the Hertz–Mindlin law: spheres
and boxes, contacts that start, slide and end, two materials, damping from ratios (both kinds of
viscous force, the no-attraction clip) or none, the global-stiffness time step, and the steps the
box pass leaves to the reference (a rotated box, a sphere centre inside a box).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")

import test_compiled as linear  # noqa: E402

from refdem.physics_hertz import HertzMindlinSettings  # noqa: E402


LINEAR_SCENE = linear.scene_of


def hertz_scene(beta_n: float, beta_s: float, **kw):
    scene = LINEAR_SCENE(**kw)
    m = scene.materials
    k = len(m.names)
    scene.materials = dataclasses.replace(
        m, stiffness_ratio=np.full(k, np.nan), young=np.array([5e8, 2e8][:k]), poisson=np.array([0.25, 0.3][:k]),
        contact=HertzMindlinSettings(beta_n=beta_n, beta_s=beta_s))
    return scene


@pytest.mark.parametrize("seed, tilted, inside, materials, betas", [
    (1, False, False, 1, (0.0, 0.0)),   # undamped: both passes every step
    (2, False, False, 2, (0.3, 0.1)),   # two materials, damped
    (3, True, False, 1, (0.5, 0.5)),    # rotated floor: the box pass declines
    (4, False, True, 2, (0.2, 0.0)),    # a centre inside the floor: likewise, until it is pushed out
])
def test_compiled_hertz_is_bit_identical_to_the_numpy_path(monkeypatch, seed, tilted, inside, materials, betas):
    kw = dict(seed=seed, tilted=tilted, centre_inside=inside, materials=materials)
    monkeypatch.setattr(linear, "scene_of", lambda **k: hertz_scene(*betas, **k))
    fast, used, seen = linear.run("compiled", **kw)
    plain, used_plain, _ = linear.run("numpy", **kw)
    assert not used_plain and used["sphere_sphere"] == (120, 0)
    assert fast.keys() == plain.keys() and "sphere_sphere.kno" in fast
    for key in fast:
        assert np.array_equal(fast[key], plain[key]), key
    done, declined = used["box_sphere"]
    assert (0 < declined < 120) if inside else (done, declined) == (120, 0)  # a rotated box: compiled too
    assert seen["sphere_contacts"] > 50 and seen["box_contacts"] > 5 and seen["ended"] > 0
    energy = dict(fast["energy"].tolist())
    assert energy["friction_dissipation"] > 0.0
    assert (energy["viscous_dissipation"] > 0.0) == (betas != (0.0, 0.0))
