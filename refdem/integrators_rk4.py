"""A classical fourth-order Runge-Kutta step, to compare with leapfrog on the elementary cases.

The seed paper lists both integrators; refdem (like YADE) runs leapfrog (:mod:`refdem.integrator`),
which is second order, symplectic and needs one force evaluation per step. RK4 is fourth order on
smooth forces and needs four. For the state y = (x, v) with a(x, v) = f(x, v)/m + g:

    k1 = (v,                a(x, v))
    k2 = (v + dt/2 a1,      a(x + dt/2 v,            v + dt/2 a1))
    k3 = (v + dt/2 a2,      a(x + dt/2 (v + dt/2 a1), v + dt/2 a2))
    k4 = (v + dt a3,        a(x + dt (v + dt/2 a2),   v + dt a3))
    x += dt/6 (v1 + 2 v2 + 2 v3 + v4);   v += dt/6 (a1 + 2 a2 + 2 a3 + a4)

with Cundall damping applied inside a(x, v) (:func:`refdem.integrator.cundall_damping`, the same
formula as leapfrog's). The forces come from refdem's own engines (collider, geometry, physics,
law) evaluated at each trial state, so the two integrators differ in nothing else.

Scope: translational motion of frictionless scenes with a fixed time step. A frictional contact
carries its shear force as history updated by increments (yade-formulas §1.5), which is not a
function of the trial state; such scenes are refused. Velocities are on-step values v^n here
(leapfrog stores v^{n-1/2}).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from refdem.engines import Simulation
from refdem.integrator import NewtonIntegrator, cundall_damping
from refdem.runner import Outcome, Protocol, Runner, make_simulation
from refdem.timestep import GlobalStiffnessTimeStepper


class RK4Step:
    """One RK4 step of a scene, from the force engines of a refdem pipeline.

    ``force_engines``: the engines up to (not including) the integrator, i.e. force reset,
    collider and interaction loop. ``evaluations`` counts force evaluations (4 per step).
    """

    def __init__(self, scene, force_engines):
        if np.any(scene.materials.friction_angle[np.unique(scene.bodies.material)] != 0.0):
            raise ValueError("the RK4 integrator is for frictionless scenes only (the tangential spring is "
                             "history, not a function of the state): set every friction_deg = 0")
        if any(isinstance(e, GlobalStiffnessTimeStepper) for e in force_engines):
            raise ValueError("the RK4 integrator needs a fixed time step (timestepper = \"fixed\")")
        self.force_engines = list(force_engines)
        b = scene.bodies
        self.free = ~b.blocked[:, :3]
        self.gravity = np.asarray(scene.gravity, float)
        self.damping = float(scene.damping)
        self.damp_gravity = bool(scene.damp_gravity)
        self.evaluations = 0

    def acceleration(self, scene, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """a(x, v) (N,3): forces of the engines at positions x, damped with velocities v."""
        b = scene.bodies
        b.pos[:] = x
        b.vel[:] = v
        for engine in self.force_engines:
            engine(scene)
        self.evaluations += 1
        g = np.where(self.free, self.gravity, 0.0)
        a = np.where(self.free, b.force / b.mass[:, None], 0.0)
        if self.damp_gravity:
            a = a + g
        if self.damping > 0.0:
            # the damping sign uses v + dt/2 a, as leapfrog's; at an on-step velocity it is v itself
            a = cundall_damping(a, v - 0.5 * scene.dt * a, scene.dt, self.damping)
        if not self.damp_gravity:
            a = a + g
        return a

    def __call__(self, scene) -> None:
        b, dt = scene.bodies, scene.dt
        x0, v0 = b.pos.copy(), b.vel.copy()
        a1 = self.acceleration(scene, x0, v0)
        v1 = v0
        v2 = v0 + 0.5 * dt * a1
        a2 = self.acceleration(scene, x0 + 0.5 * dt * v1, v2)
        v3 = v0 + 0.5 * dt * a2
        a3 = self.acceleration(scene, x0 + 0.5 * dt * v2, v3)
        v4 = v0 + dt * a3
        a4 = self.acceleration(scene, x0 + dt * v3, v4)
        b.pos[:] = x0 + dt / 6.0 * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
        b.vel[:] = v0 + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        # leave the forces of the new state in the scene (what the recorder and monitors read)
        self.acceleration(scene, b.pos.copy(), b.vel.copy())
        self.evaluations -= 1  # that last one is bookkeeping, the next step's k1 repeats it


class RK4Protocol(Protocol):
    """A dynamics run whose step is :class:`RK4Step` (a :class:`refdem.runner.Runner` protocol):
    the loop, records and checks of a leapfrog run; engine ``refdem-rk4``, and the attribute
    ``force_evaluations`` (4 per step)."""

    engine = "refdem-rk4"

    def simulation(self, resolved) -> Simulation:
        sim = make_simulation(resolved)
        force_engines = [e for e in sim.engines if not isinstance(e, NewtonIntegrator)]
        self.step = RK4Step(sim.scene, force_engines)
        return Simulation(sim.scene, [self.step])

    def advance(self, runner) -> Outcome:
        out = super().advance(runner)
        out.attrs["force_evaluations"] = self.step.evaluations
        return out


def run_rk4(resolved, out_path, *, progress: bool = False) -> Path:
    """Run a resolved dynamics case with RK4 and write a results file (engine ``refdem-rk4``).

    The attribute ``force_evaluations`` holds the cost in force evaluations (4 per step).
    """
    if resolved.steps is None:
        raise ValueError(f"{resolved.case.name}: the RK4 integrator needs a fixed number of steps "
                         "(timestepper = \"fixed\")")
    return Runner(resolved, RK4Protocol(), progress=progress).run(out_path)
