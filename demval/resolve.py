"""From a case to an explicit run: the initial state as arrays, the time step and the step count.

Both engines start from the same resolved run (``yadebridge`` serialises it into its job file,
refdem builds its scene from it), so neither engine interprets the case file on its own.
"""
from __future__ import annotations

import math
import numpy as np

from demval.case import CaseError
from demval.case.sections import MAX_STEPS
from demval.contract.bodies import BodyState, blocked_mask, pwave_time_step, sphere_mass_inertia
from demval.contract.fields import RESTART_CONTACT_FIELDS
from demval.contract.materials import MaterialTable, cohesive_materials, contact_choice
from demval.contract.run import ResolvedRun
from demval.results import read_results

__all__ = ["ResolvedRun", "material_table", "initial_state", "time_step", "resolve", "RestartError",
           "RESTART_CONTACT_FIELDS", "restart_state", "check_restart_state", "resolve_restart"]


def material_table(case) -> MaterialTable:
    """The case's materials as arrays (a key the law does not use is NaN), with its contact model
    when that is not the linear law (the case's damping keys as given, in the schema's order)."""
    names = tuple(case.materials)
    mats = [case.materials[n] for n in names]
    return MaterialTable(
        names=names,
        young=np.array([m.young for m in mats], float),
        stiffness_ratio=np.array([m.stiffness_ratio for m in mats], float),
        friction_angle=np.radians([m.friction_deg for m in mats]),
        density=np.array([m.density for m in mats], float),
        moments=cohesive_materials(mats),  # None unless some material has rolling / cohesion
        poisson=np.array([m.poisson for m in mats], float),
        contact=contact_choice(case.contact),
    )


def initial_state(case, materials: MaterialTable) -> BodyState:
    """Body arrays in case order from the case's body list."""
    index = {name: i for i, name in enumerate(materials.names)}
    bodies = case.bodies
    sphere = [b.shape == "sphere" for b in bodies]
    return BodyState(
        pos=np.array([b.center for b in bodies], float),
        radius=np.array([b.radius if s else 0.0 for b, s in zip(bodies, sphere)], float),
        half_size=np.array([b.half_size if not s else (0.0, 0.0, 0.0) for b, s in zip(bodies, sphere)], float),
        ori=np.array([b.orientation for b in bodies], float),
        vel=np.array([b.velocity for b in bodies], float),
        angvel=np.array([b.angular_velocity for b in bodies], float),
        material=np.array([index[b.material] for b in bodies], np.int64),
        blocked=np.array([blocked_mask(b.blocked) for b in bodies], bool),
    )


def time_step(state: BodyState, materials: MaterialTable, numerics) -> tuple[float, float, float]:
    """(dt, safety, skin) of a run from ``state``: the case's dt, or ``dt_factor`` x the P-wave step
    of the spheres (their masses from the material densities); the global-stiffness stepper's
    safety; the collider's skin, ``numerics.skin`` x the smallest sphere radius."""
    s = state.radius > 0.0
    radius = state.radius[s]
    skin = numerics.skin * float(radius.min())
    if numerics.dt is not None:
        return float(numerics.dt), 0.8, skin
    # fixed: dt = factor x P-wave step; global stiffness: YADE's default first step, safety x P-wave
    mat = state.material[s]
    mass, _ = sphere_mass_inertia(radius, materials.density[mat])
    return float(numerics.dt_factor) * pwave_time_step(radius, mass, materials.young[mat]), float(numerics.dt_factor), skin


def check_run_length(case, dt: float) -> None:
    """``run.duration`` must last one step of ``dt`` at least and at most MAX_STEPS of them
    (:class:`demval.case.CaseError` naming the key otherwise)."""
    duration = case.run.duration
    if duration is None:
        return
    source = str(getattr(case, "source", None) or case.name)
    if not duration >= dt:
        raise CaseError(source, f"run.duration = {duration:g} s is shorter than one time step dt = {dt:g} s "
                                "(raise run.duration, or give run.steps)", ("run.duration",))
    if duration / dt > MAX_STEPS:
        raise CaseError(source, f"run.duration = {duration:g} s is {duration / dt:.3g} steps of dt = {dt:g} s; "
                                f"at most {MAX_STEPS:.0e} steps (shorten run.duration or raise the time step)",
                        ("run.duration",))


def resolve(case, state: BodyState | None = None, contacts: dict | None = None) -> ResolvedRun:
    """Resolve ``case`` (optionally from an explicit restart ``state`` and ``contacts``)."""
    if case.kind != "dynamics":
        raise ValueError(f"{case.name}: a {case.kind} case is resolved by demval.runs.resolve_case (it needs its packing)")
    materials = material_table(case)
    check_restart_contacts(case, materials, contacts)
    state = initial_state(case, materials) if state is None else state
    num = case.numerics
    dt, safety, skin = time_step(state, materials, num)
    check_run_length(case, dt)
    run = case.run
    if run.steps is not None:
        steps, duration = int(run.steps), None
    elif num.timestepper == "fixed":
        steps, duration = max(1, math.ceil(run.duration / dt - 1e-9)), None
    else:
        steps, duration = None, float(run.duration)
    return ResolvedRun(
        case=case,
        materials=materials,
        state=state,
        dt=dt,
        steps=steps,
        duration=duration,
        timestepper=num.timestepper,
        safety=safety,
        skin=skin,
        contacts=contacts,
    )


class RestartError(ValueError):
    """A results file that cannot start the requested case."""


def check_restart_contacts(case, materials, contacts) -> None:
    """Restart contacts must carry the history fields of the case's contact law."""
    model = materials.contact
    if contacts and model is not None:
        missing = [f for f in model.fields if f not in contacts]
        if missing:
            raise RestartError(f"{case.name}: the restart contacts lack the {case.contact.model} fields "
                               f"{', '.join(missing)} (a results file of another contact law?)")


def restart_state(results) -> tuple[BodyState, dict | None]:
    """Body arrays and live contacts of a results file's ``final/`` group (either engine's).

    Pass them to :func:`resolve` to continue that run on any engine: positions, mid-step
    velocities, orientations and every contact's history (normal of the last update, shear force,
    frozen stiffnesses) carry over, so a restarted run continues the original step for step.
    """
    fin = results.final
    if not fin or "bodies" not in fin:
        raise RestartError(f"{results.path}: no final state to restart from (status {results.status})")
    state = BodyState.from_final(fin["bodies"])
    c = fin.get("contacts") or {}
    contacts = {k: np.asarray(c[k]) for k in RESTART_CONTACT_FIELDS if k in c} if len(c.get("id1", ())) else None
    return state, contacts


def check_restart_state(results, state: BodyState, n_materials: int) -> None:
    """Refuse a final state no run can start from: a ``failed`` run's, non-finite numbers (names
    the body and the quantity), material indices the case does not have."""
    if results.status == "failed":
        said = (str(results.attrs.get("message", "")).strip().splitlines() or ["no message"])[0][:200]
        raise RestartError(f"{results.path}: the run ended failed; its final state is not one to continue ({said})")
    for name in ("pos", "vel", "angvel", "ori", "radius", "half_size"):
        value = getattr(state, name)
        bad = ~np.isfinite(np.reshape(value, (len(state), -1))).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise RestartError(f"{results.path}: final/bodies: body {i} has a non-finite {name} {np.asarray(value)[i].tolist()}")
    if len(state.material) and not (0 <= state.material.min() and state.material.max() < n_materials):
        raise RestartError(f"{results.path}: final/bodies/material holds indices up to {int(state.material.max())}; "
                           f"the case has {n_materials} material(s) (indices 0..{n_materials - 1})")


def resolve_restart(case, results_path) -> ResolvedRun:
    """``case`` continued from the final state of the results file at ``results_path``."""
    if case.kind != "dynamics":
        raise ValueError(f"{case.name}: a {case.kind} case continues with its loading stages "
                         "(demval.runs.resolve_case, restart=...)")
    res = read_results(results_path)
    if res.attrs.get("case_name") != case.name:
        raise RestartError(f"{results_path}: results of case {res.attrs.get('case_name')!r}, not {case.name!r}")
    state, contacts = restart_state(res)
    check_restart_state(res, state, len(case.materials))
    if len(state) != len(case.bodies):
        raise RestartError(f"{results_path}: {len(state)} bodies, the case has {len(case.bodies)}")
    resolved = resolve(case, state, contacts)
    if case.numerics.timestepper == "fixed" and case.numerics.dt is None:
        resolved.dt = float(res.final["dt"])  # the same step as the run it continues
    return resolved
