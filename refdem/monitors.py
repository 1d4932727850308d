"""Stability monitors: a blow-up is a recorded outcome with a diagnostic, never a garbage curve.

Checked every ``check_every`` steps, at step 1 and at every record by both engines with the same rules:
non-finite positions, velocities or forces; an overlap larger than ``max_overlap_fraction`` of the
smaller radius; kinetic energy above ``energy_growth_factor`` times the reference energy
(initial kinetic + elastic energy plus the magnitude of the work put in by gravity and by moving
boundaries).
"""
from __future__ import annotations

import numpy as np


class Instability(RuntimeError):
    """Raised by :class:`StabilityMonitor`; the message names the step, the body or contact and the quantity."""


class StabilityMonitor:
    def __init__(self, check_every: int, max_overlap_fraction: float, energy_growth_factor: float):
        self.check_every = int(check_every)
        self.max_overlap_fraction = float(max_overlap_fraction)
        self.energy_growth_factor = float(energy_growth_factor)
        self.initial_energy = None

    def reference_energy(self, scene, kinetic: float, elastic: float) -> float:
        # initial overlaps become contacts during step 1 (their forces are those of the initial
        # positions): the initial energy is the kinetic energy of step 0 plus the elastic one of step 1
        if scene.step == 0:
            self.initial_kinetic = kinetic
            self.initial_energy = kinetic + elastic
        elif scene.step == 1:
            self.initial_energy = max(self.initial_energy, self.initial_kinetic + elastic)
        e = scene.energy
        return self.initial_energy + abs(e.get("gravity_work", 0.0)) + abs(e.get("boundary_work", 0.0)) + 1e-300

    def check(self, scene, kinetic: float, elastic: float) -> None:
        b, step = scene.bodies, scene.step
        for name in ("pos", "vel", "angvel", "force", "torque"):
            bad = ~np.isfinite(getattr(b, name)).all(axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise Instability(f"step {step}: body {i} has a non-finite {name} {getattr(b, name)[i].tolist()}")
        for table in scene.contacts.values():
            idx = table.real_ids()
            if len(idx) == 0:
                continue
            r = np.where(b.is_sphere[table.id1[idx]], np.minimum(b.radius[table.id1[idx]], b.radius[table.id2[idx]]), b.radius[table.id2[idx]])
            frac = table["un"][idx] / r
            worst = int(np.argmax(frac))
            if frac[worst] > self.max_overlap_fraction:
                raise Instability(
                    f"step {step}: contact {int(table.id1[idx][worst])}-{int(table.id2[idx][worst])} overlaps by "
                    f"{frac[worst]:.3g} of the smaller radius (limit {self.max_overlap_fraction:g})"
                )
        ref = self.reference_energy(scene, kinetic, elastic)
        if kinetic > self.energy_growth_factor * ref:
            raise Instability(
                f"step {step}: kinetic energy {kinetic:.4g} J exceeds {self.energy_growth_factor:g} x the reference "
                f"energy {ref:.4g} J (initial + |gravity work| + |boundary work|)"
            )
