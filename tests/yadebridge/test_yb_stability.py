"""The YADE runner's monitors are refdem's: the same escape rule (unit test, no YADE) and, on the real
yade, the same unstable verdicts with a diagnostic naming the step, the body or contact, the quantity."""
from __future__ import annotations

import math

import numpy as np
import pytest

from demval.case import Case
from demval.resolve import resolve
from demval.results import read_results
from refdem.monitors import EscapeDomain
from yadebridge.runner import measures
from yb_helpers import needs_yade


def on_yade(test):
    """Marks of a test that runs the real yade (skipped without it)."""
    for mark in needs_yade:
        test = mark(test)
    return test

NORMAL_CRITICAL = 2.0 * math.sqrt(4.0 * math.pi / 3.0)  # one box contact, in P-wave steps


def _job_bodies(pos, radius, half, ori):
    out = []
    for p, r, h, q in zip(pos, radius, half, ori):
        b = {"center": list(p), "orientation": list(q)}
        b.update({"shape": "sphere", "radius": float(r)} if r > 0 else {"shape": "box", "half_size": list(h)})
        out.append(b)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_escape_rule_is_the_same_in_both_engines(seed):
    """Random walls (some tilted) and spheres, moved at random: both rules agree on contained-ness
    and on every escape verdict."""
    rng = np.random.default_rng(seed)
    n_box, n_sph = int(rng.integers(1, 5)), int(rng.integers(1, 6))
    n = n_box + n_sph
    radius = np.concatenate((np.zeros(n_box), rng.uniform(0.005, 0.02, n_sph)))
    half = np.concatenate((rng.uniform(0.01, 0.2, (n_box, 3)), np.zeros((n_sph, 3))))
    ori = rng.normal(size=(n, 4)) * (rng.random((n, 1)) < 0.5) + np.array([1.0, 0, 0, 0])
    ori /= np.linalg.norm(ori, axis=1, keepdims=True)
    pos = rng.uniform(-0.1, 0.1, (n, 3))
    ref = EscapeDomain(pos, radius, half, ori, radius > 0)
    yade = measures.EscapeDomain(_job_bodies(pos, radius, half, ori))
    assert ref.contained == yade.contained
    for _ in range(20):
        moved = pos + rng.normal(0.0, 0.1, pos.shape)
        msg = yade.check(7, moved, ori)
        if not ref.contained:
            assert msg is None
            continue
        lo, hi = ref.bounds(moved, half, ori)
        outside = (moved < lo) | (moved > hi)
        out_sphere = (outside.any(axis=1) & (radius > 0)).any()
        assert (msg is not None) == bool(out_sphere)
        if msg is not None:
            assert msg.startswith("step 7: sphere ") and "left the walls" in msg


def _material(young=1e9, ratio=0.25):
    return {"m": dict(young=young, stiffness_ratio=ratio, friction_deg=30.0, density=2500.0)}


def _case(bodies, numerics, run, monitors=None, young=1e9):
    d = dict(name="yb-stability", kind="dynamics", materials=_material(young), bodies=bodies,
             numerics=numerics, run=run)
    if monitors:
        d["monitors"] = monitors
    return Case.from_dict(d, "yb-stability")


def _run_both(tmp_path, case):
    from refdem.run import run_resolved
    from yadebridge import run_resolved as run_yade

    resolved = resolve(case)
    ref = read_results(run_resolved(resolved, tmp_path / "ref.h5", progress=False))
    yade = read_results(run_yade(resolved, tmp_path / "yade.h5", progress=False))
    return ref, yade


def _box(center, half):
    return dict(shape="box", center=list(center), half_size=list(half), material="m", fixed=True)


def _closed_box(x=0.051, t=0.001, far=0.1):
    """Six thin walls closing the origin in (x walls at +-x; the others no wider than they reach)."""
    return [_box((x, 0, 0), (t, far, far)), _box((-x, 0, 0), (t, far, far)),
            _box((0, far + t, 0), (x + t, t, far)), _box((0, -far - t, 0), (x + t, t, far)),
            _box((0, 0, far + t), (x + t, far, t)), _box((0, 0, -far - t), (x + t, far, t))]


def _open_corner():
    """A floor (top face y = 0) and one side wall (inner face x = -0.1); a sphere (R = 1 cm) 5 mm
    above the floor moving at (4, -1, 0) m/s: it bounces off the floor (friction slows it) and flies
    out of the corner to x = 0.174 m in 0.06 s, past the old rule's limit x = 0.12 m (the two boxes'
    bounding box, which held its centre, grown by a diameter)."""
    bodies = [dict(shape="sphere", center=[0.0, 0.015, 0.0], radius=0.01, velocity=[4.0, -1.0, 0.0], material="m"),
              _box((0.0, -0.005, 0.0), (0.1, 0.005, 0.1)), _box((-0.105, 0.1, 0.0), (0.005, 0.1, 0.1))]
    return _case(bodies, dict(dt=2e-5, gravity=[0.0, -9.81, 0.0]), dict(steps=3000, record_every=100), young=1e7)


def test_an_open_corner_is_not_closed():
    """Neither rule calls a floor with one side wall closed (the old one did: a bounding box)."""
    case = _open_corner()
    st = resolve(case).state
    ref = EscapeDomain(st["pos"], st["radius"], st["half_size"], st["ori"], st["radius"] > 0)
    yade = measures.EscapeDomain(_job_bodies(st["pos"], st["radius"], st["half_size"], st["ori"]))
    assert not ref.contained and not yade.contained
    walls = _closed_box()
    pos = np.array([[0, 0, 0]] + [w["center"] for w in walls], float)
    radius = np.array([0.005] + [0.0] * 6)
    half = np.array([[0, 0, 0]] + [w["half_size"] for w in walls], float)
    ori = np.tile([1.0, 0, 0, 0], (7, 1))
    assert EscapeDomain(pos, radius, half, ori, radius > 0).contained
    assert measures.EscapeDomain(_job_bodies(pos, radius, half, ori)).contained
    for drop in range(1, 7):  # any one wall missing opens the scene
        keep = [k for k in range(7) if k != drop]
        args = pos[keep], radius[keep], half[keep], ori[keep]
        assert not EscapeDomain(*args, radius[keep] > 0).contained
        assert not measures.EscapeDomain(_job_bodies(*args)).contained


def test_planted_bounding_box_rule_is_caught(monkeypatch):
    """The old rule (two boxes whose bounding box holds the centres) calls the corner closed."""
    from planted import plant_fault

    plant_fault(monkeypatch, "escape_bounding_box")
    st = resolve(_open_corner()).state
    assert EscapeDomain(st["pos"], st["radius"], st["half_size"], st["ori"], st["radius"] > 0).contained
    assert measures.EscapeDomain(_job_bodies(st["pos"], st["radius"], st["half_size"], st["ori"])).contained


@on_yade
def test_a_sphere_flying_out_of_an_open_corner_runs_ok(tmp_path):
    """Physics, not a blow-up: both engines finish ok with the sphere past the old limit."""
    for res in _run_both(tmp_path, _open_corner()):
        assert res.status == "ok", res.attrs["message"]
        assert res.attrs["steps"] == 3000 and res.final["bodies"]["pos"][0][0] > 0.15


def _wall(z, half=(0.05, 0.05, 0.005)):
    return dict(shape="box", center=[0.0, 0.0, z], half_size=list(half), material="m", fixed=True)


@on_yade
def test_sphere_tunnelling_through_a_wall(tmp_path):
    """A sphere in a closed box jumping over a thin wall in one step: both engines stop at step 4
    naming sphere 0."""
    bodies = [dict(shape="sphere", center=[0.0, 0.0, 0.0], radius=0.005, velocity=[1000.0, 0.0, 0.0], material="m"),
              *_closed_box()]
    case = _case(bodies, dict(dt=2e-5), dict(steps=50, record_every=10), dict(check_every=1))
    ref, yade = _run_both(tmp_path, case)
    for res in (ref, yade):
        assert res.status == "unstable"
        assert res.attrs["message"].startswith("step 4: sphere 0 left the walls")


def _squeezed(factor, young=1e7):
    R, d = 0.01, 0.0002
    bodies = [dict(shape="sphere", center=[0.0, 0.0, 0.0], radius=R, velocity=[0.0, 0.0, 1e-4], material="m"),
              _wall(-(R - d) - 0.005), _wall((R - d) + 0.005)]
    return _case(bodies, dict(dt_factor=factor), dict(steps=800, record_every=10, allow_initial_overlap=True),
                 young=young)


@on_yade
def test_same_verdict_across_the_one_contact_limit(tmp_path):
    """Below the one-contact limit (0.9 x 4.094 P-wave steps) both engines finish; above it
    (1.1 x) both stop as unstable, naming a contact overlap (or the escape it turns into)."""
    below = _run_both(tmp_path / "below", _squeezed(round(0.9 * NORMAL_CRITICAL, 5)))
    above = _run_both(tmp_path / "above", _squeezed(round(1.1 * NORMAL_CRITICAL, 5)))
    assert [r.status for r in below] == ["ok", "ok"]
    assert [r.status for r in above] == ["unstable", "unstable"]
    for r in above:
        msg = r.attrs["message"]
        assert msg.startswith("step ") and ("overlaps by" in msg or "left the walls" in msg or "kinetic energy" in msg)
