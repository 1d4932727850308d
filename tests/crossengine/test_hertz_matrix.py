"""refdem's Hertz–Mindlin law against YADE's MindlinPhys / Law2_ScGeom_MindlinPhys_Mindlin, record by
record, on small scenes: spheres and boxes, unequal materials, friction (sticking and sliding),
damping from restitution coefficients and from damping ratios, the global-stiffness time step.

Every row must agree to 1e-9 relative in pos, vel, angvel, force, torque and the energy series,
and names a formula that, changed in refdem (``planted.plant``), breaks that agreement by far.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from planted import plant
from test_contact_law_matrix import TOLERANCE, at_gap, box, run_both, sphere, touched, worst_relative_difference

pytestmark = pytest.mark.yade
if shutil.which("yade") is None:
    pytestmark = [pytest.mark.yade, pytest.mark.skip(reason="yade is not installed (apt-get install -y yade)")]

ALUMINIUM = dict(young=7.0e10, poisson=0.3, friction_deg=20.0, density=2700.0)
STEEL = dict(young=2.0e11, poisson=0.2, friction_deg=12.0, density=7800.0)
R = 0.01
#: the energy series compared besides the body arrays (the Hertz ones: 2/5 kno un^2.5, 1/2 |Fe|^2/ks)
ENERGY_SERIES = ("kinetic_energy", "elastic_energy_normal", "elastic_energy_shear", "friction_dissipation",
                 "viscous_dissipation")


def hertz_case(name, materials, bodies, *, dt, steps, contact=None, gsts=None, gravity=(0, 0, 0), overlap=False):
    step = dict(dt=dt) if gsts is None else dict(dt_factor=gsts, timestepper="global_stiffness")
    return dict(name=name, kind="dynamics", materials=materials, bodies=bodies,
                contact={"model": "hertz_mindlin", **(contact or {})},
                numerics=dict(**step, gravity=list(gravity)),
                run=dict(steps=steps, record_every=1, allow_initial_overlap=overlap))


ROWS = {
    # unequal materials and radii, oblique with spin: kno, kso of (H1)-(H5), sticking then sliding
    "sphere-sphere unequal, friction": (
        hertz_case("hm-ss", {"a": ALUMINIUM, "b": STEEL}, [
            sphere((0, 0, 0), R, velocity=(0.3, 0.1, 0.0), spin=(0, 0, 20)),
            sphere(at_gap(R, 0.015, (1, 0.08, 0.04), 1e-6), 0.015, material="b", velocity=(-0.2, -0.05, 0.02), spin=(5, 0, 0)),
        ], dt=2e-8, steps=3000),
        "hertz_kso_one_minus_nu",
    ),
    # a sphere sliding and spinning on a fixed box: R* = R/2, contact-point torques
    "sphere-box sliding": (
        hertz_case("hm-bs", {"a": ALUMINIUM, "b": STEEL}, [
            sphere((0, 0, R - 1e-6), R, velocity=(0.8, 0.2, -0.3), spin=(0, 0, 15)),
            box((0, 0, -0.01), (0.1, 0.1, 0.01), material="b"),
        ], dt=2e-8, steps=4000, overlap=True),
        "hertz_wall_radius_r",
    ),
    # viscous damping from restitution coefficients e_n, e_s (Thornton 2013 B6-B7), two free spheres
    "sphere-sphere damped, restitution": (
        hertz_case("hm-en", {"a": ALUMINIUM}, [
            sphere((0, 0, 0), R, velocity=(0.4, 0.0, 0.05), spin=(0, 10, 0)),
            sphere(at_gap(R, R, (1, 0.0, 0.075), 1e-6), R, velocity=(-0.2, 0.03, 0.0)),
        ], dt=2e-8, steps=4500, contact=dict(restitution=0.4, restitution_shear=0.7)),
        "hertz_damping_half_power",
    ),
    # damping ratios beta_n, beta_s against a light fixed box: the sphere's mass, not the reduced one
    "sphere-box damped, beta": (
        hertz_case("hm-beta", {"a": ALUMINIUM}, [
            sphere((0, 0, R + 1e-6), R, velocity=(0.3, 0.0, -0.25), spin=(0, -20, 0)),
            box((0, 0, -0.002), (0.03, 0.03, 0.002)),
        ], dt=2e-8, steps=6000, contact=dict(beta_n=0.3, beta_s=0.1)),
        "hertz_reduced_mass_fixed",
    ),
    # the global-stiffness step from the tangent kn, ks, on a sphere resting on a box under gravity
    "sphere-box resting, global-stiffness time step": (
        hertz_case("hm-gsts", {"a": ALUMINIUM}, [
            sphere((0, 0, R - 2e-7), R, velocity=(0.05, 0.0, 0.0)),
            box((0, 0, -0.01), (0.1, 0.1, 0.01)),
        ], dt=None, steps=600, gsts=0.3, gravity=(0, 0, -9.81), overlap=True, contact=dict(beta_n=0.5)),
        "gsts_sqrt2",
    ),
}


def differences(ref, yade) -> dict[str, float]:
    diff = worst_relative_difference(ref, yade)
    diff["dt"] = float(np.max(np.abs(ref.series["dt"] - yade.series["dt"]) / yade.series["dt"]))
    for name in ENERGY_SERIES:
        a, b = np.asarray(ref.series[name]), np.asarray(yade.series[name])
        scale = float(np.max(np.abs(b)))
        diff[name] = float(np.max(np.abs(a - b))) / scale if scale > 0 else float(np.max(np.abs(a)))
    return diff


@pytest.mark.parametrize("row", list(ROWS))
def test_engines_agree(tmp_path, row):
    spec, _ = ROWS[row]
    ref, yade = run_both(tmp_path, spec)
    assert touched(ref), "the row must exercise a contact"
    diff = differences(ref, yade)
    assert max(diff.values()) <= TOLERANCE, diff


@pytest.mark.parametrize("row", list(ROWS))
def test_planted_bug_breaks_agreement(tmp_path, monkeypatch, row):
    spec, bug = ROWS[row]
    plant(monkeypatch, bug)
    ref, yade = run_both(tmp_path, spec)
    diff = differences(ref, yade)
    assert max(diff.values()) > 1e3 * TOLERANCE, (bug, diff)
