"""Energy balance of a run: what went in equals what is there plus what was dissipated.

    input(t)  = E(0) + gravity_work + boundary_work
    budget(t) = kinetic + elastic_normal + elastic_shear + friction_dissipation + damping_dissipation

``kinetic_energy`` is recorded at mid-step velocities v^{k-1/2} and the elastic energy at the
positions x^{k-1} where the forces of step k were computed; their mismatch is O(omega dt) while
contacts are loaded. With every step recorded, :func:`centred_kinetic_energy` gives the
time-centred kinetic energy 1/2 m v^{k-3/2}.v^{k-1/2} at the time of the forces, which with the
elastic energy of a linear spring is conserved exactly by leapfrog (the discrete energy
of the Stoermer-Verlet scheme): then the balance error is only that of contact onset/release.
"""
from __future__ import annotations

import numpy as np


def centred_kinetic_energy(vel: np.ndarray, angvel: np.ndarray, mass: np.ndarray, inertia: np.ndarray, free: np.ndarray) -> np.ndarray:
    """1/2 m v_{k-1}.v_k per pair of consecutive records (records x bodies x 3) -> (records-1,).

    ``free`` (bodies, 6) bool marks the DOFs whose energy counts.
    """
    trans = 0.5 * np.sum(np.where(free[None, :, :3], mass[None, :, None] * vel[:-1] * vel[1:], 0.0), axis=(1, 2))
    rot = 0.5 * np.sum(np.where(free[None, :, 3:], inertia[None] * angvel[:-1] * angvel[1:], 0.0), axis=(1, 2))
    return trans + rot


def balance(series) -> dict[str, np.ndarray]:
    """Input and budget per record from the recorded series, and the scale of the problem."""
    s = series
    stored = s["kinetic_energy"] + s["elastic_energy_normal"] + s["elastic_energy_shear"]
    budget = stored + s["friction_dissipation"] + s["damping_dissipation"]
    if "viscous_dissipation" in s:  # contact viscosity (Hertz–Mindlin damping)
        budget = budget + s["viscous_dissipation"]
    e0 = float(stored.iloc[0] if hasattr(stored, "iloc") else stored[0])
    supplied = e0 + s["gravity_work"] + s["boundary_work"]
    scale = max(e0, float(np.max(np.abs(supplied))), 1e-300)
    return dict(budget=np.asarray(budget), supplied=np.asarray(supplied), error=np.asarray(budget - supplied) / scale, scale=scale)


def centred_balance(results, gravity) -> dict[str, np.ndarray]:
    """Balance with the time-centred kinetic energy; needs bodies recorded at every step.

    Row k (k >= 1) is at the time of the forces of record k (positions of record k-1). Gravity
    work is the exact potential change m g . (x_{k-1} - x_0).
    """
    s, b, fin = results.series, results.bodies, results.final["bodies"]
    steps = np.asarray(s["step"])
    if len(steps) < 3 or np.any(np.diff(steps) != 1):
        raise ValueError("the centred balance needs bodies recorded at every step (record_every = 1)")
    free = ~np.asarray(fin["blocked"], bool)
    mass, inertia = np.asarray(fin["mass"]), np.asarray(fin["inertia"])
    kin = centred_kinetic_energy(b["vel"], b["angvel"], mass, inertia, free)
    elastic = np.asarray(s["elastic_energy_normal"] + s["elastic_energy_shear"])[1:]
    g = np.asarray(gravity, float)
    disp = b["pos"][:-1] - b["pos"][0]
    work_g = np.sum(np.where(free[None, :, :3], mass[None, :, None] * g * disp, 0.0), axis=(1, 2))
    # dissipation booked in step k straddles t_{k-1}: centre it like the kinetic energy
    booked = np.asarray(s["friction_dissipation"] + s["damping_dissipation"])
    if "viscous_dissipation" in s:  # contact viscosity (Hertz–Mindlin damping)
        booked = booked + np.asarray(s["viscous_dissipation"])
    dissipated = 0.5 * (booked[:-1] + booked[1:])
    budget = kin + elastic + dissipated
    boundary = np.asarray(s["boundary_work"])
    supplied = budget[0] + work_g - work_g[0] + 0.5 * (boundary[:-1] + boundary[1:])
    scale = max(float(np.max(np.abs(supplied))), 1e-300)
    return dict(budget=budget, supplied=supplied, error=(budget - supplied) / scale, scale=scale)
