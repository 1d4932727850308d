"""Planted bugs: each analytic test is shown to fail when one formula of refdem is wrong."""
from __future__ import annotations

import numpy as np

import refdem.integrator
import refdem.physics
import refdem.scene


def plant(monkeypatch, bug: str) -> None:
    if bug == "kn_x1.1":
        original = refdem.physics.frictional_contact_physics

        def wrong(*args):
            kn, ks, tp = original(*args)
            return 1.1 * kn, ks, tp

        monkeypatch.setattr(refdem.physics, "frictional_contact_physics", wrong)
    elif bug == "friction_plus_2deg":
        original = refdem.physics.frictional_contact_physics

        def wrong(*args):
            kn, ks, tp = original(*args)
            return kn, ks, np.tan(np.arctan(tp) + np.radians(2.0))

        monkeypatch.setattr(refdem.physics, "frictional_contact_physics", wrong)
    elif bug == "damping_sign_flipped":
        monkeypatch.setattr(
            refdem.integrator,
            "cundall_damping",
            lambda a, v, dt, lam: a * (1.0 + lam * np.sign(a * (v + 0.5 * dt * a))),
        )
    elif bug == "inertia_half":
        original = refdem.scene.sphere_mass_inertia

        def wrong(radius, density):
            m, inertia = original(radius, density)
            return m, inertia * 1.25  # 1/2 m R^2 instead of 2/5 m R^2

        monkeypatch.setattr(refdem.scene, "sphere_mass_inertia", wrong)
    else:
        raise ValueError(bug)
