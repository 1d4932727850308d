"""Property tests of random small scenes (hypothesis).

Energy. Undamped, frictionless, no gravity, no walls: leapfrog conserves the discrete energy
1/2 m v_{n-1/2}.v_{n+1/2} + 1/2 kn un^2 of a linear spring exactly (validation.energy), so the
centred balance can only drift when a contact opens or closes inside a step: the spring is switched
on (off) at an overlap between 0 and |v_rel| dt instead of exactly 0, which changes the energy by at
most 1/2 kn (|v_rel| dt)^2. With |v_rel| <= 2 v_max (v_max the largest recorded speed), each switch
moves the energy by at most 2 kn_max (v_max dt)^2, and the bound checked is

    max_t |E(t) - E(0)| <= (switches + 2) x 2 kn_max (v_max dt)^2,

switches = sum of |changes of the contact count| between records (every step recorded).

Momentum. Without walls and gravity (friction on, damping off) every contact force acts on its two
bodies with opposite signs, so the total momentum sum m v is conserved to rounding.
"""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scene_cases import case_dict, material, run_case, sphere
from validation.energy import centred_balance

R0 = 0.01


@st.composite
def scenes(draw, max_spheres=5):
    """2..max_spheres non-overlapping spheres (R0/2..R0) in a 5 R0 cube, converging at ~2 m/s."""
    n = draw(st.integers(2, max_spheres))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    radii = rng.uniform(0.5 * R0, R0, n)
    pos = []
    for r in radii:
        for _ in range(200):
            x = rng.uniform(-2.5 * R0, 2.5 * R0, 3)
            if all(np.linalg.norm(x - p) > r + q + 1e-4 for p, q in pos):
                pos.append((x, r))
                break
    vel = [-2.0 * x / np.linalg.norm(x) + rng.normal(0.0, 0.4, 3) for x, _ in pos]  # towards the centre
    return [(x, r, v) for (x, r), v in zip(pos, vel)]


def run_scene(tmp_path, scene, friction, steps=2000):
    bodies = [sphere(x.tolist(), float(r), velocity=v.tolist()) for x, r, v in scene]
    d = case_dict(bodies, materials={"m": material(young=1e8, ratio=0.3, friction=friction)},
                  numerics=dict(dt_factor=0.2), run=dict(steps=steps, record_every=1, record_bodies=True))
    return run_case(tmp_path, d, f"scene-{len(scene)}")


def energy_bound(case, res) -> float:
    fin = res.final["bodies"]
    E = case.materials["m"].young
    kn_max = E * float(np.max(fin["radius"]))  # harmonic mean of E R_i <= E R_max
    switches = float(np.abs(np.diff(res.series["n_contacts"].to_numpy())).sum())
    v_max = float(np.linalg.norm(res.bodies["vel"], axis=2).max())
    return (switches + 2) * 2 * kn_max * (v_max * float(res.attrs["dt"])) ** 2


SETTINGS = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(scene=scenes())
def test_undamped_frictionless_energy_never_grows_beyond_the_switching_bound(tmp_path, scene):
    case, res = run_scene(tmp_path, scene, friction=0.0)
    assert res.status == "ok", res.attrs["message"]
    bal = centred_balance(res, (0.0, 0.0, 0.0))
    drift = np.abs(bal["budget"] - bal["supplied"]).max()
    assert drift <= energy_bound(case, res)


@SETTINGS
@given(scene=scenes(), friction=st.floats(0.0, 40.0))
def test_momentum_conserved_without_walls_and_gravity(tmp_path, scene, friction):
    case, res = run_scene(tmp_path, scene, friction=friction)
    assert res.status == "ok"
    mass = res.final["bodies"]["mass"]
    p = np.einsum("b,rbi->ri", mass, res.bodies["vel"])
    scale = float(np.einsum("b,rb->r", mass, np.linalg.norm(res.bodies["vel"], axis=2)).max())
    assert np.abs(p - p[0]).max() <= 1e-13 * scale


def test_energy_bound_catches_explicit_euler(tmp_path, monkeypatch):
    """Planted: positions advanced with the old velocity (explicit Euler, not leapfrog) pump energy
    into every contact by O(omega dt) E; the bound must reject it on a plain head-on impact."""
    import refdem.integrator as integrator

    original = integrator.NewtonIntegrator.__call__

    def euler(self, scene):
        v_old = scene.bodies.vel.copy()
        original(self, scene)
        scene.bodies.pos += scene.dt * (v_old - scene.bodies.vel)

    monkeypatch.setattr(integrator.NewtonIntegrator, "__call__", euler)
    scene = [(np.array([-1.01 * R0, 0, 0]), R0, np.array([0.5, 0, 0])), (np.array([1.01 * R0, 0, 0]), R0, np.array([-0.5, 0, 0]))]
    case, res = run_scene(tmp_path, scene, friction=0.0, steps=600)
    assert res.series["n_contacts"].max() == 1
    bal = centred_balance(res, (0.0, 0.0, 0.0))
    assert np.abs(bal["budget"] - bal["supplied"]).max() > 2 * energy_bound(case, res)  # measured 4.6 x
