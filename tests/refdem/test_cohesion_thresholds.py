"""Cohesive contacts on refdem: the pair breaks exactly at its adhesion (yade-formulas §2.2, §3.2).

Two spheres touch (a contact is created, cohesive), then one step imposes a stretch or a tangential
displacement that loads the contact to (1 -+ 1e-7) of its strength: below it holds, above it breaks.
Normal: a_n = c_n min(R1, R2)^2. Shear under a compression N: a_s + N tan(phi), a_s = c_s min(R)^2.
The threshold is thus resolved to 1e-7 relative (acceptance 1e-6); each check fails on a planted bug.
"""
from __future__ import annotations

import numpy as np
import pytest

from demval.case import Case
from demval.resolve import resolve
from planted import plant
from refdem.run import make_simulation

R1, R2, E, PHI = 0.01, 0.006, 1e7, 25.0
C_N, C_S = 2e5, 1e5
DT = 1e-6
MARGIN = 1e-7


def pair_case(overlap: float) -> dict:
    mat = dict(young=E, stiffness_ratio=0.3, friction_deg=PHI, density=2000.0,
               cohesion=dict(normal=C_N, shear=C_S))
    return dict(name="cohesive-pair", kind="dynamics", materials={"m": mat},
                bodies=[dict(shape="sphere", center=[0, 0, 0], radius=R1, material="m", fixed=True),
                        dict(shape="sphere", center=[R1 + R2 - overlap, 0, 0], radius=R2, material="m", fixed=True)],
                numerics=dict(dt=DT), run=dict(steps=2, allow_initial_overlap=True))


def load_once(overlap: float, velocity, normal: bool) -> dict:
    """Create the contact (step 1, bodies at rest), then give body 1 ``velocity`` (fixed bodies keep
    it) and return the contact: after step 2 for a tangential load (its geometry takes the shear
    increment from that velocity), after step 3 for a normal one (the stretch made by the Newton
    of step 2, the velocity reset to 0 before)."""
    sim = make_simulation(resolve(Case.from_dict(pair_case(overlap))))
    sim.step()
    table = sim.scene.contacts["sphere_sphere"]
    assert table.real.all() and table["cohesive"][0] == 1.0
    sim.scene.bodies.vel[1] = velocity
    sim.step()
    if normal:
        sim.scene.bodies.vel[1] = 0.0
        sim.step()
    return dict(real=bool(table.real[0]), **{k: table.history[k][0].copy() for k in table.fields})


def normal_strength() -> float:
    return C_N * min(R1, R2) ** 2


def normal_check(factor: float) -> dict:
    kn = 2 * E * R1 * E * R2 / (E * R1 + E * R2)
    stretch = factor * normal_strength() / kn
    return load_once(0.0, (stretch / DT, 0.0, 0.0), normal=True)


def test_normal_adhesion_holds_below_and_breaks_above():
    below = normal_check(1 - MARGIN)
    assert below["real"] and below["cohesive"] == 1.0
    assert abs(-below["normal_force"][0] / normal_strength() - (1 - MARGIN)) <= 1e-9
    assert not normal_check(1 + MARGIN)["real"]


def test_normal_threshold_catches_wrong_adhesion_radius(monkeypatch):
    plant(monkeypatch, "adhesion_r_not_squared")  # a_n 100x larger: the pull no longer breaks it
    assert normal_check(1 + 1e-3)["real"]


def shear_check(factor: float, overlap: float = 2e-5) -> tuple[dict, float]:
    """Compression kn overlap, then a tangential displacement to ``factor`` x (a_s + N tan(phi))."""
    kn = 2 * E * R1 * E * R2 / (E * R1 + E * R2)
    ks = 2 * (E * R1 * 0.3) * (E * R2 * 0.3) / (E * R1 * 0.3 + E * R2 * 0.3)
    strength = C_S * min(R1, R2) ** 2 + kn * overlap * np.tan(np.radians(PHI))
    alpha = (R1 + R2) / (R1 + R2 - overlap)  # anti-ratcheting factor of the shear increment (§1.5)
    slip = factor * strength / (ks * alpha)
    return load_once(overlap, (0.0, slip / DT, 0.0), normal=False), strength


def test_shear_strength_is_adhesion_plus_friction():
    held, strength = shear_check(1 - MARGIN)
    assert held["cohesive"] == 1.0
    assert abs(np.linalg.norm(held["shear_force"]) / strength - (1 - MARGIN)) <= 1e-9
    broken, _ = shear_check(1 + MARGIN)
    assert broken["real"] and broken["cohesive"] == 0.0 and broken["normal_adhesion"] == 0.0
    friction_only = np.linalg.norm(broken["normal_force"]) * np.tan(np.radians(PHI))
    assert abs(np.linalg.norm(broken["shear_force"]) / friction_only - 1) <= 1e-9  # fragile: friction alone


@pytest.mark.parametrize("bug", ["shear_strength_no_friction", "cohesion_never_breaks"])
def test_shear_threshold_catches_planted_bugs(monkeypatch, bug):
    plant(monkeypatch, bug)
    held, strength = shear_check(1 - MARGIN)
    broken, _ = shear_check(1 + MARGIN)
    ok = (held["cohesive"] == 1.0 and abs(np.linalg.norm(held["shear_force"]) / strength - (1 - MARGIN)) <= 1e-9
          and broken["cohesive"] == 0.0)
    assert not ok
