"""Leapfrog against RK4 (refdem.integrators_rk4) on elementary cases: orders of convergence and
error at equal cost (force evaluations)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from demval.case import Case, load_case
from demval.resolve import resolve
from demval.results import read_results
from refdem.integrators_rk4 import run_rk4
from refdem.run import run_resolved
from scene_cases import box, case_dict, material, sphere
from validation.analytic import head_on_errors

R, OVERLAP, V0 = 0.01, 0.02, 1e-3


def oscillator(dt, steps):
    """A sphere pressed between two walls (both contacts stay closed): z'' = -(2 kn/m) z exactly."""
    d = OVERLAP * R
    bodies = [sphere((0, 0, 0), R, velocity=(0, 0, V0)),
              box((0, 0, -(R - d) - 0.005), (0.05, 0.05, 0.005)), box((0, 0, (R - d) + 0.005), (0.05, 0.05, 0.005))]
    return case_dict(bodies, materials={"m": material(young=1e7)}, numerics=dict(dt=dt),
                     run=dict(steps=steps, record_every=steps, allow_initial_overlap=True))


def omega():
    m = 4 / 3 * math.pi * R**3 * 2500.0
    return math.sqrt(2 * 1e7 * R / m)


def final_error(tmp_path, runner, dt, t_end):
    steps = int(round(t_end / dt))
    case = Case.from_dict(oscillator(dt, steps), "oscillator")
    res = read_results(runner(resolve(case), tmp_path / f"osc-{runner.__name__}-{steps}.h5", progress=False))
    z = res.final["bodies"]["pos"][0, 2]
    return abs(z - V0 / omega() * math.sin(omega() * steps * dt)) / (V0 / omega())


@pytest.mark.parametrize("runner, order", [(run_resolved, 2), (run_rk4, 4)])
def test_order_of_convergence_on_a_closed_contact(tmp_path, runner, order):
    """Halving dt divides the position error after 3 periods by 2^order (within 15 %)."""
    w = omega()
    t_end = 3 * 2 * math.pi / w
    e1 = final_error(tmp_path, runner, 0.1 / w, t_end)
    e2 = final_error(tmp_path, runner, 0.05 / w, t_end)
    assert e1 / e2 == pytest.approx(2**order, rel=0.15)


def test_rk4_refuses_friction():
    case = load_case("oblique-box-sliding")
    with pytest.raises(ValueError, match="frictionless scenes only"):
        run_rk4(resolve(case), "/nonexistent/x.h5")


def test_head_on_impact_rk4_agrees_with_the_closed_form(tmp_path):
    """The non-smooth contact onset limits RK4 too, but at dt = t_c/1000 it meets the same 1e-4."""
    case = load_case("impact-head-on")
    res = read_results(run_rk4(resolve(case), tmp_path / "rk4.h5"))
    assert res.attrs["force_evaluations"] == 4 * 1300
    assert max(head_on_errors(case, res).values()) < 1e-4
