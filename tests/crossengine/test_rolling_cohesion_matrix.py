"""refdem against YADE with the cohesion-moment law (CohFrictMat, Law2_ScGeom6D_CohFrictPhys_CohesionMoment).

Same contract as ``test_contact_law_matrix``: positions, velocities, spins, forces and torques record
by record to 1e-9 relative, plus the rolling energy series; each row names a planted refdem bug that
breaks the agreement by more than 1e3 x the tolerance. Rows: both moment forms with rolling and twist
caps active, rolling on a tilted box, cohesive pairs breaking in tension and in shear, and the
global-stiffness step with rotational stiffness.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from planted import plant
from test_contact_law_matrix import (SOFT, STEEL, TOLERANCE, R, at_gap, box, case, on_slope, run_both, sphere,
                                     tilt, worst_relative_difference)

pytestmark = pytest.mark.yade
if shutil.which("yade") is None:
    pytestmark = [pytest.mark.yade, pytest.mark.skip(reason="yade is not installed (apt-get install -y yade)")]


def rolling(mat, **kw):
    return dict(mat, rolling=kw)


def cohesive(mat, **kw):
    return dict(mat, cohesion=dict(dict(normal=2e5, shear=1e5), **kw))


def spinning_pair(name, form):
    return case(name, {"a": rolling(SOFT, alpha_kr=1.5, alpha_ktw=0.8, eta_roll=0.05, eta_twist=0.02, form=form)}, [
        sphere((0, 0, 0), R, spin=(0, 0, 40), velocity=(0.01, 0, 0)),
        sphere(at_gap(R, R, (1, 0.1, 0), -2e-4), R, spin=(30, 30, 0), velocity=(-0.01, 0.05, 0)),
    ], dt=2e-6, steps=800, overlap=True)


ROWS = {
    "rolling total form, caps and twist": (spinning_pair("roll-total", "total"), "kr_x1.1"),
    "rolling incremental form, caps and twist": (spinning_pair("roll-inc", "incremental"), "twist_cap_from_roll"),
    "twist only (elastic), unequal materials": (
        case("twist", {"a": rolling(SOFT, alpha_kr=0.5, alpha_ktw=3.0), "b": rolling(STEEL, alpha_kr=1.0, alpha_ktw=1.0)}, [
            sphere((0, 0, 0), R, spin=(200, 0, 0)),
            sphere(at_gap(R, 0.006, (1, 0, 0), -1e-5), 0.006, material="b", spin=(-50, 5, 0)),
        ], dt=5e-8, steps=800, overlap=True),
        "twist_ignored",
    ),
    "rolling on a tilted box, incremental": (
        case("roll-box", {"a": rolling(SOFT, alpha_kr=1.0, eta_roll=0.1, form="incremental")}, [
            sphere(on_slope(12, 0.01, R, 8.0e-7), R, spin=(0, 5, 0)),
            box((0, 0, 0), (0.3, 0.2, 0.01), orientation=tilt(12)),
        ], dt=5e-6, steps=1500, damping=0.1, gravity=(0, 0, -9.81), overlap=True),
        "roll_cap_half",
    ),
    "cohesive pair pulled apart": (
        case("coh-pull", {"a": cohesive(SOFT)}, [
            # relative speed 1.2 m/s: the spring would stretch 1.7e-4 m, the bond breaks at 9.6e-5 m
            sphere((0, 0, 0), R, velocity=(-0.6, 0, 0)),
            sphere(at_gap(R, 0.006, (1, 0.05, 0), -1e-5), 0.006, velocity=(0.6, 0.01, 0), spin=(0, 0, 20)),
        ], dt=1e-6, steps=600, overlap=True),
        "adhesion_r_not_squared",
    ),
    "cohesive pair sheared, rolling, non-fragile": (
        case("coh-shear", {"a": rolling(cohesive(SOFT, fragile=False, shear=2e4), alpha_kr=1.0, eta_roll=0.05)}, [
            sphere((0, 0, 0), R, fixed=True),
            sphere(at_gap(R, R, (1, 0, 0), -2e-5), R, velocity=(0, 0.3, 0.05), spin=(0, 0, 10)),
        ], dt=1e-6, steps=1500, overlap=True),
        "shear_strength_no_friction",
    ),
    "rolling, global-stiffness time step": (
        case("roll-gsts", {"a": rolling(SOFT, alpha_kr=20.0, alpha_ktw=20.0, eta_roll=0.2, form="incremental")}, [
            sphere((0, 0, R - 8.2e-7), R, velocity=(0.3, 0.1, 0.0), spin=(0, 0, 10)),
            box((0, 0, -0.01), (0.2, 0.2, 0.01)),
        ], dt=None, steps=400, damping=0.1, gravity=(0, 0, -9.81), overlap=True, gsts=0.3),
        "gsts_no_moment_stiffness",
    ),
}


def differences(ref, yade) -> dict[str, float]:
    diff = worst_relative_difference(ref, yade)
    diff["dt"] = float(np.max(np.abs(ref.series["dt"] - yade.series["dt"]) / yade.series["dt"]))
    for name in ("elastic_energy_normal", "elastic_energy_rolling", "friction_dissipation", "rolling_dissipation"):
        b = ref.series[name].to_numpy(), yade.series[name].to_numpy()
        if np.isfinite(b[1]).all():
            diff[name] = float(np.max(np.abs(b[0] - b[1]))) / max(float(np.max(np.abs(b[1]))), 1e-300)
    return diff


@pytest.mark.parametrize("row", list(ROWS))
def test_engines_agree_with_moments_and_cohesion(tmp_path, row):
    spec, _ = ROWS[row]
    ref, yade = run_both(tmp_path, spec)
    assert int(np.max(ref.series["n_contacts"])) > 0
    diff = differences(ref, yade)
    assert max(diff.values()) <= TOLERANCE, diff


# the seven planted rows: 17 s on 2 busy cores (measured), so in the default suite
@pytest.mark.parametrize("row", list(ROWS))
def test_planted_bug_breaks_moment_agreement(tmp_path, monkeypatch, row):
    spec, bug = ROWS[row]
    plant(monkeypatch, bug)
    ref, yade = run_both(tmp_path, spec)
    diff = differences(ref, yade)
    assert max(diff.values()) > 1e3 * TOLERANCE, (bug, diff)
