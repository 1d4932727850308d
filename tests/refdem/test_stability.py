"""Stability monitors of refdem: an unstable run stops with status "unstable" and a diagnostic
naming the step, the body or contact and the quantity, within a few steps of the blow-up.

The critical time step of a contact is analytic: leapfrog is stable for omega dt < 2, with
kn = E R and ks = (Ks/Kn) kn for a box-sphere contact (yade-formulas §2.1), m = 4/3 pi R^3 rho; in
units of the P-wave step R / sqrt(E / rho) one contact's normal limit is 2 sqrt(4 pi / 3) = 4.094.
Contacts are one-sided: a pumped oscillation grows until a contact opens, and then the stiffness
that pumps it is gone (see test_pumped_oscillation_saturates_when_a_contact_opens).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from demval.case import load_case
from demval.resolve import resolve
from demval.results import read_results
from refdem.run import run_resolved
from scene_cases import box, case_dict, material, run_case, sphere

NORMAL_CRITICAL = 2.0 * math.sqrt(4.0 * math.pi / 3.0)  # dt_crit / P-wave step, one box contact


def squeezed(factor, ratio=0.25, steps=800, mode="normal", overlap=0.02):
    """A sphere (R = 1 cm) pressed between two walls (z) by ``overlap`` x R on each side, no gravity,
    perturbed by a 1e-4 m/s velocity (normal mode) or a 1e-2 rad/s spin (rotation mode).

    While both contacts hold, the normal mode has omega^2 = 2 kn / m and the rotation mode (sticking)
    omega^2 = 2 ks R^2 / I = 5 ks / m: the linear limit is dt omega < 2, i.e. a factor
    NORMAL_CRITICAL / sqrt(max(2, 5 Ks/Kn)) of the P-wave step.
    """
    R, d = 0.01, overlap * 0.01
    m = {"m": material(young=1e7, ratio=ratio, friction=30.0)}
    v, w = ((0, 0, 1e-4), (0, 0, 0)) if mode == "normal" else ((0, 0, 0), (0, 1e-2, 0))
    bodies = [sphere((0, 0, 0), R, velocity=v, angular_velocity=list(w)),
              box((0, 0, -(R - d) - 0.005), (0.05, 0.05, 0.005)), box((0, 0, (R - d) + 0.005), (0.05, 0.05, 0.005))]
    return case_dict(bodies, materials=m, numerics=dict(dt_factor=factor),
                     run=dict(steps=steps, record_every=10, allow_initial_overlap=True))


def linear_critical(ratio):
    return NORMAL_CRITICAL / math.sqrt(max(2.0, 5.0 * ratio))


def growth(res) -> float:
    """Largest kinetic energy over the initial one."""
    ke = res.series["kinetic_energy"].to_numpy()
    return float(ke.max() / ke[0])


@pytest.mark.parametrize("ratio, mode", [(0.25, "normal"), (0.5, "rotation")])
def test_linear_critical_time_step(tmp_path, ratio, mode):
    """3 % below the analytic limit the perturbation stays bounded; 3 % above it grows by more than
    1e4 in energy (ratio 0.5: the rotation mode limits, 11 % below the normal one).

    Below the limit leapfrog conserves 1/2 m v_{n-1/2} v_{n+1/2} + 1/2 k x^2, so the mid-step
    kinetic energy swings up to 1 / (1 - (omega dt / 2)^2) times its initial value (16.9 at 0.97).
    """
    crit = linear_critical(ratio)
    _, below = run_case(tmp_path, squeezed(round(0.97 * crit, 5), ratio, mode=mode), "below")
    _, above = run_case(tmp_path, squeezed(round(1.03 * crit, 5), ratio, mode=mode), "above")
    assert below.status == "ok" and growth(below) < 1.05 / (1 - 0.97**2)
    assert growth(above) > 1e4


def test_rotation_mode_control(tmp_path):
    """Control: the normal-mode limit alone would call 0.95 x sqrt(2) x (rotation limit) stable."""
    crit = linear_critical(0.5)
    assert 1.05 * crit < linear_critical(0.0)
    _, res = run_case(tmp_path, squeezed(round(1.05 * crit, 5), 0.5, mode="rotation"), "rot")
    assert growth(res) > 1e4


def test_pumped_oscillation_saturates_when_a_contact_opens(tmp_path):
    """Above the two-contact limit but below the one-contact limit (NORMAL_CRITICAL) the growth stops
    when one contact opens: over these 800 steps the energy stays of the order of the initial
    elastic energy and the monitors rightly let the run finish (longer runs at 0.95 x blow up:
    docs/stability.md); above the one-contact limit it blows up at once and is stopped."""
    _, mid = run_case(tmp_path, squeezed(round(0.9 * NORMAL_CRITICAL, 5)), "mid")
    _, high = run_case(tmp_path, squeezed(round(1.1 * NORMAL_CRITICAL, 5)), "high")
    assert mid.status == "ok" and growth(mid) > 1e4
    e_el0 = mid.series["elastic_energy_normal"].iloc[1]
    assert mid.series["kinetic_energy"].max() < 3 * e_el0
    assert high.status == "unstable"
    assert "overlaps by" in high.attrs["message"] or "kinetic energy" in high.attrs["message"]


def incline(tmp_path, factor, steps=600):
    case = load_case("incline-rolling", [f"numerics.dt_factor={factor}", f"run.steps={steps}", "run.record_every=50"])
    return case, read_results(run_resolved(resolve(case), tmp_path / f"incline-{factor}.h5", progress=False))


def test_instability_is_detected_before_the_first_full_check(tmp_path):
    """Far past critical the sphere is shot through a wall in a few steps; the per-step sentinel
    (overlap, escape) stops the run long before the first full check (check_every = 100), naming
    the step, the contact or body and the quantity. Four side walls close the scene (the escape
    rule applies to closed scenes only)."""
    d = squeezed(2 * NORMAL_CRITICAL)
    d["bodies"] += [box((x, y, 0.0), h) for x, y, h in ((0.051, 0, (0.001, 0.05, 0.05)), (-0.051, 0, (0.001, 0.05, 0.05)),
                                                        (0, 0.051, (0.05, 0.001, 0.05)), (0, -0.051, (0.05, 0.001, 0.05)))]
    _, res = run_case(tmp_path, d)
    msg = res.attrs["message"]
    assert res.status == "unstable"
    assert msg.startswith("step ")
    assert ("overlaps by" in msg and "of the smaller radius" in msg) or "sphere 0 left the walls" in msg
    step = int(msg.split()[1].rstrip(":"))
    assert step == res.attrs["steps"] and step < 20
    # never a garbage curve: every recorded value is finite
    assert np.isfinite(res.series.to_numpy(float)).all()


def test_nan_is_caught_the_step_it_appears(tmp_path, monkeypatch):
    """A planted NaN force at step 37 ends the run at step 37 naming the body and the quantity."""
    import refdem.engines as engines

    original = engines.ForceResetter.__call__

    def poisoned(self, scene):
        original(self, scene)
        if scene.step == 36:  # forces of step 37
            scene.bodies.force[0, 2] = np.nan

    monkeypatch.setattr(engines.ForceResetter, "__call__", poisoned)
    _, res = incline(tmp_path, 0.1, steps=300)
    assert res.status == "unstable"
    assert res.attrs["message"].startswith("step 37: body 0 has a non-finite ")


def test_a_non_finite_torque_on_a_wall_is_caught_at_the_next_record(tmp_path, monkeypatch):
    """A NaN torque planted on the fixed slope (body 1) at step 140: a blocked body's torque moves
    nothing, so the per-step sentinel (positions, velocities) cannot see it; the full check at the
    record of step 150 names it. With compiled kernels that check first asks the compiled pre-check
    (refdem.monitors.StabilityMonitor._all_clear), which must look at the forces and torques too."""
    import refdem.engines as engines

    original = engines.ForceResetter.__call__

    def poisoned(self, scene):
        original(self, scene)
        if scene.step >= 139:
            scene.bodies.torque[1, 0] = np.nan

    monkeypatch.setattr(engines.ForceResetter, "__call__", poisoned)
    _, res = incline(tmp_path, 0.1, steps=300)
    assert res.status == "unstable"
    assert res.attrs["message"].startswith("step 150: body 1 has a non-finite torque"), res.attrs["message"]


def test_kinetic_energy_runaway(tmp_path, monkeypatch):
    """A planted force doing work on a free sphere: stopped when E_kin > 10 x the reference."""
    import refdem.engines as engines

    original = engines.ForceResetter.__call__

    def pushing(self, scene):
        original(self, scene)
        scene.bodies.force[0] += (1.0, 0.0, 0.0)

    monkeypatch.setattr(engines.ForceResetter, "__call__", pushing)
    d = case_dict([sphere((0, 0, 0), 0.01, velocity=(0.01, 0, 0))], numerics=dict(dt=1e-4),
                  run=dict(steps=2000, record_every=100), monitors=dict(energy_growth_factor=10.0, check_every=5))
    _, res = run_case(tmp_path, d)
    assert res.status == "unstable"
    assert "kinetic energy" in res.attrs["message"] and "10 x the reference" in res.attrs["message"]
    assert res.attrs["steps"] < 2000


def closed_box_walls(x=0.051, t=0.001, far=0.1):
    """Six thin fixed walls closing the origin in: x walls at +-x, y and z walls at +-(far + t)
    no wider than the x walls' reach (the walls' bounding box is +-(x + t) along x)."""
    return [box((x, 0.0, 0.0), (t, far, far)), box((-x, 0.0, 0.0), (t, far, far)),
            box((0.0, far + t, 0.0), (x + t, t, far)), box((0.0, -far - t, 0.0), (x + t, t, far)),
            box((0.0, 0.0, far + t), (x + t, far, t)), box((0.0, 0.0, -far - t), (x + t, far, t))]


def walled_tunnel(v=1000.0, check_every=100):
    """A sphere in a closed box of thin walls moving 0.02 m per step: it jumps over the wall at
    x = 0.051 without ever touching it (centres 0.04, 0.06 are clear of [0.045, 0.057])."""
    m = {"m": material(young=1e9)}
    bodies = [sphere((0.0, 0.0, 0.0), 0.005, velocity=(v, 0.0, 0.0)), *closed_box_walls()]
    return case_dict(bodies, materials=m, numerics=dict(dt=2e-5), run=dict(steps=50, record_every=10),
                     monitors=dict(check_every=check_every))


def test_sphere_leaving_the_walls(tmp_path):
    """Closed scene (walls on all six sides): escaping the walls' box by more than a diameter (x > 0.062) is caught at
    the first step past it (step 4, x = 0.08) by the sentinel."""
    _, res = run_case(tmp_path, walled_tunnel())
    msg = res.attrs["message"]
    assert res.status == "unstable"
    assert msg.startswith("step 4: sphere 0 left the walls") and "walls' bounding box" in msg
    assert res.series["n_contacts"].max() == 0  # it never touched the wall


_ESCAPE = ("import sys; from pathlib import Path; sys.path.insert(0, {tests!r}); import test_stability as t;"
           "_, res = t.run_case(Path({work!r}), t.walled_tunnel()); print(res.attrs['message'])")


def test_escape_check_catches_a_bug_planted_in_the_compiled_sentinel(tmp_path):
    """The sentinel's compiled pre-check (refdem.compiled.checks) planted to call every centre inside:
    the escape is then found only at the next full check (a record, step 10), not at step 4."""
    from pathlib import Path

    from planted_source import planted_copy, run_python

    copy = planted_copy("compiled_sentinel_escape_unchecked", tmp_path / "copy")
    (tmp_path / "work").mkdir()
    out = run_python(copy, _ESCAPE.format(tests=str(Path(__file__).resolve().parent), work=str(tmp_path / "work")),
                     env={"REFDEM_KERNELS": "compiled"})
    assert out.returncode == 0, out.stderr[-3000:]
    message = out.stdout.strip().splitlines()[-1]
    assert "sphere 0 left the walls" in message and not message.startswith("step 4:"), message


def test_open_scene_allows_free_flight(tmp_path):
    """Open scene (one box, the sphere starts outside it): free flight is physics, however far."""
    d = case_dict([sphere((0.0, 0.0, 0.05), 0.005, velocity=(100.0, 0.0, 0.0)), box((0, 0, 0), (0.02, 0.02, 0.01))],
                  numerics=dict(dt=1e-4), run=dict(steps=300, record_every=100))
    _, res = run_case(tmp_path, d)
    assert res.status == "ok"  # 3 m flown, 50 x the scene's size
