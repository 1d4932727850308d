"""Run a resolved case on refdem and write its results file."""
from __future__ import annotations

import dataclasses
import json
import time as _time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from demval.contract.fields import records_bodies
from demval.contract.results_format import root_attrs
from demval.contract.run import ResolvedRun
from demval.results import write_results
from refdem import __version__
from refdem.engines import Simulation, build_pipeline, contact_arrays
from refdem.interactions import ContactTable
from refdem.lab.protocol import LabRun, LabStabilityMonitor, lab_engine, parse_lab
from refdem.monitors import Instability, SentinelEngine, StabilityMonitor
from refdem.recorders import Recorder, elastic_energies, kinetic_energy
from refdem.scene import scene_from_state


def seed_contacts(scene, contacts: dict) -> None:
    """Put restart contacts (arrays keyed by field, ``kind`` naming the table) into the tables."""
    kinds = np.asarray(contacts["kind"]).astype(str)
    for name in np.unique(kinds):
        sel = kinds == name
        table = scene.contacts.setdefault(name, ContactTable(name))
        pairs = np.stack((contacts["id1"][sel], contacts["id2"][sel]), axis=1).astype(np.int64)
        order = np.lexsort((pairs[:, 1], pairs[:, 0]))
        table.set_pairs(pairs[order])
        table.real[:] = True
        for field in table.fields:
            if field in contacts:
                table.history[field][:] = np.asarray(contacts[field])[sel][order]


def make_simulation(resolved: ResolvedRun, boundary_engines=()) -> Simulation:
    """The scene and the pipeline of a resolved run (a restart's contacts included).

    ``boundary_engines`` run after the interaction loop (and the time stepper) and before Newton.
    A state carrying ``mass`` (N,) / ``inertia`` (N,3) overrides the masses computed from the
    shapes (e.g. discs of unit thickness in a biaxial test).
    """
    num = resolved.case.numerics
    scene = scene_from_state(resolved.state, resolved.materials, resolved.dt, gravity=num.gravity,
                             damping=num.damping, damp_gravity=num.damp_gravity)
    engines = build_pipeline(scene, skin=resolved.skin, timestepper=resolved.timestepper, safety=resolved.safety,
                             boundary_engines=boundary_engines)
    if resolved.contacts:
        seed_contacts(scene, resolved.contacts)
    return Simulation(scene, engines)


def final_state(scene) -> dict:
    b = scene.bodies
    return dict(
        bodies=dict(
            pos=b.pos, radius=b.radius, half_size=b.half_size, vel=b.vel, angvel=b.angvel,
            orientation=b.ori, material=b.material, blocked=b.blocked, mass=b.mass, inertia=b.inertia,
        ),
        contacts=contact_arrays(scene),
        time=np.float64(scene.time),
        step=np.int64(scene.step),
        dt=np.float64(scene.dt),
    )


def results_attrs(case, scene, wall_time_s: float, status: str, message: str, **extra) -> dict:
    """The root attributes of a refdem results file (docs/results.md)."""
    return root_attrs(case, engine="refdem", engine_version=__version__, dt=scene.dt, steps=scene.step,
                      wall_time_s=wall_time_s, status=status, message=message, **extra)


def run_resolved(resolved: ResolvedRun, out_path, *, progress: bool = True) -> Path:
    """Run to the end (or to an instability or the timeout) and write ``out_path`` atomically.

    A laboratory run (``resolved.extra["lab"]``) goes through :func:`run_lab`.
    """
    if "lab" in resolved.extra:
        return run_lab(resolved, out_path, progress=progress)
    case = resolved.case
    sim = make_simulation(resolved)
    scene = sim.scene
    recorder = Recorder(records_bodies(case.run.record_bodies, len(scene.bodies)))
    monitor = StabilityMonitor(case.monitors.check_every, case.monitors.max_overlap_fraction, case.monitors.energy_growth_factor)
    every = case.run.record_every
    status, message = "ok", ""
    start = _time.perf_counter()
    deadline = start + case.run.timeout_s
    monitor.check(scene, *recorder(scene))
    total = resolved.steps

    def finished() -> bool:
        if total is not None:
            return scene.step >= total
        return scene.time >= resolved.duration * (1 - 1e-12)

    bar = tqdm(total=total, disable=not progress, desc=f"refdem {case.name}", unit="step", leave=False, mininterval=0.5)
    try:
        while not finished():
            sim.step()
            bar.update(1)
            last = finished()
            if scene.step % every == 0 or last:
                energies = recorder(scene)
                monitor.check(scene, *energies)
            elif scene.step % monitor.check_every == 0 or scene.step == 1:
                monitor.check(scene, kinetic_energy(scene.bodies), sum(elastic_energies(scene)[:2]))
            else:
                monitor.sentinel(scene)
            if _time.perf_counter() > deadline:
                status, message = "timeout", f"wall-clock limit {case.run.timeout_s:g} s reached at step {scene.step}"
                recorder(scene)
                break
    except Instability as exc:
        status, message = "unstable", str(exc)
        recorder(scene)
    finally:
        bar.close()
    attrs = results_attrs(case, scene, _time.perf_counter() - start, status, message)
    return write_results(out_path, attrs, recorder.series(), recorder.bodies(scene.bodies.radius), final_state(scene))


def run_lab(resolved: ResolvedRun, out_path, *, progress: bool = True) -> Path:
    """Run the stages of a laboratory test (``resolved.extra["lab"]``) and write ``out_path``.

    The servo engine sits after the interaction loop (and the time stepper) and before Newton;
    records follow each stage's ``record_every`` plus the first and last step of every stage and
    carry the lab series (:data:`refdem.lab.LAB_SERIES`) after the dynamics series. The run length
    comes from the stages; ``resolved.steps`` / ``resolved.duration``, when set, cap it.
    """
    if resolved.extra["lab"].get("kind") == "shear":  # the shear box: plate engines after Newton
        from refdem.lab.shear import run_shear

        return run_shear(resolved, out_path, progress=progress)
    case = resolved.case
    source = str(getattr(case, "source", None) or f"case {case.name}")
    spec = parse_lab(resolved.extra["lab"], source)
    sim = make_simulation(resolved, boundary_engines=[lab_engine(spec)])
    scene = sim.scene
    lab = LabRun(sim, spec, source)
    recorder = Recorder(records_bodies(case.run.record_bodies, len(scene.bodies)), extra=lab.record_values)
    monitor = LabStabilityMonitor(case.monitors.check_every, case.monitors.max_overlap_fraction, case.monitors.energy_growth_factor)
    sim.engines.insert(0, SentinelEngine(monitor))  # the per-step checks between the stage loop's full ones
    start = _time.perf_counter()
    bar = tqdm(total=resolved.steps, disable=not progress, desc=f"refdem {case.name}", unit="step", leave=False, mininterval=0.5)
    try:
        outcome = lab.run(recorder, monitor, deadline=start + case.run.timeout_s, max_steps=resolved.steps,
                          max_time=resolved.duration, bar=bar)
    finally:
        bar.close()
    attrs = results_attrs(case, scene, _time.perf_counter() - start, outcome.status, outcome.message,
                          lab_stages=json.dumps([dataclasses.asdict(log) for log in outcome.stages]))
    return write_results(out_path, attrs, recorder.series(), recorder.bodies(scene.bodies.radius), final_state(scene))
