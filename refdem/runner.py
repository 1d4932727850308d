"""One run loop for every refdem run: recorder, monitor, progress, deadline, attributes, writer.

A :class:`Runner` owns what every run does the same way (as MDAnalysis's ``AnalysisBase.run`` or
OpenMM's reporters on a simulation): it builds the simulation, the recorder and the stability
monitor, shows progress, keeps the wall-clock deadline, and writes the results file with its root
attributes (:func:`demval.contract.results_format.root_attrs`). What differs between a dynamics
run, an RK4 run and the laboratory tests is a :class:`Protocol` and its three hooks:

* ``simulation(resolved)`` — the scene and its engines (the servo walls, the shear plates, RK4);
* ``prepare(runner)`` — after the recorder and the monitor exist (e.g. a per-step sentinel);
* ``advance(runner)`` — the steps, to the end or to the protocol's stop -> :class:`Outcome`
  (status, message, the protocol's own attributes).
"""
from __future__ import annotations

import copy
import time as _time
from dataclasses import dataclass, field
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
from refdem.monitors import Instability, StabilityMonitor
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


@dataclass
class Outcome:
    """How a run ended: ``status`` (ok | unstable | timeout), its ``message`` and the protocol's
    root attributes."""

    status: str = "ok"
    message: str = ""
    attrs: dict = field(default_factory=dict)


class Protocol:
    """The hooks of a run (module docstring); the default is a dynamics run of ``resolved.steps``
    steps or ``resolved.duration`` seconds, recorded every ``run.record_every`` steps."""

    engine = "refdem"
    monitor_class = StabilityMonitor
    record_values = None  # extra series of a record: (scene) -> {name: value}

    def simulation(self, resolved: ResolvedRun) -> Simulation:
        return make_simulation(resolved)

    def prepare(self, runner: "Runner") -> None:
        pass

    def warm_up(self, runner: "Runner") -> None:
        """Before the loop's clock starts: two steps and a sentinel on a copy of the simulation and
        the monitor, then discarded. Numba loads each compiled loop from its on-disk cache at its
        first call (≈ 0.25 s for one sphere on a box, docs/performance.md round 8): start-up, as
        YADE's plugins load before its loop, not stepping. The run's own scene, engines and monitor
        are untouched; whatever the copy meets (an instability, an error) the run meets and reports
        itself, so it is not raised here. Nothing to load on the NumPy path."""
        from refdem.compiled import use_compiled

        if not use_compiled():
            return
        sim, monitor = copy.deepcopy((runner.sim, runner.monitor))
        try:
            for _ in range(2):
                sim.step()
            monitor.sentinel(sim.scene)
        except Exception:  # noqa: BLE001 - the copy only loads code; the run reports its own errors
            pass

    def advance(self, runner: "Runner") -> Outcome:
        """Step to the end; a full check at every record, a cheap one every ``check_every`` steps,
        the sentinel otherwise; an instability or the deadline ends the run early."""
        sim, scene, recorder, monitor = runner.sim, runner.scene, runner.recorder, runner.monitor
        resolved, case = runner.resolved, runner.resolved.case
        every = case.run.record_every
        total = resolved.steps
        end_time = None if total is not None else resolved.duration * (1 - 1e-12)

        def finished() -> bool:
            if total is not None:
                return scene.step >= total
            return scene.time >= end_time

        monitor.check(scene, *recorder(scene))
        try:
            while not finished():
                sim.step()
                runner.bar.update(1)
                last = finished()
                if scene.step % every == 0 or last:
                    monitor.check(scene, *recorder(scene))
                elif scene.step % monitor.check_every == 0 or scene.step == 1:
                    monitor.check(scene, kinetic_energy(scene.bodies), sum(elastic_energies(scene)[:2]))
                else:
                    monitor.sentinel(scene)
                if _time.perf_counter() > runner.deadline:
                    recorder(scene)
                    return Outcome("timeout", f"wall-clock limit {case.run.timeout_s:g} s reached at step {scene.step}")
        except Instability as exc:
            recorder(scene)
            return Outcome("unstable", str(exc))
        return Outcome()


class Runner:
    """Runs ``protocol`` on ``resolved`` and writes the results file (module docstring).

    After :meth:`run`: ``sim``, ``scene``, ``recorder``, ``monitor``, ``bar`` (the progress bar),
    ``start`` / ``deadline`` (``time.perf_counter`` values) and ``outcome``.
    """

    def __init__(self, resolved: ResolvedRun, protocol: Protocol | None = None, *, progress: bool = True):
        self.resolved = resolved
        self.protocol = protocol or Protocol()
        self.progress = progress

    def run(self, out_path) -> Path:
        resolved, protocol = self.resolved, self.protocol
        case = resolved.case
        self.sim = protocol.simulation(resolved)
        self.scene = scene = self.sim.scene
        self.recorder = Recorder(records_bodies(case.run.record_bodies, len(scene.bodies)), extra=protocol.record_values)
        mon = case.monitors
        self.monitor = protocol.monitor_class(mon.check_every, mon.max_overlap_fraction, mon.energy_growth_factor)
        protocol.prepare(self)
        protocol.warm_up(self)
        self.start = _time.perf_counter()
        self.deadline = self.start + case.run.timeout_s
        self.bar = tqdm(total=resolved.steps, disable=not self.progress, desc=f"refdem {case.name}", unit="step",
                        leave=False, mininterval=0.5)
        try:
            self.outcome = protocol.advance(self)
        finally:
            self.bar.close()
        out = self.outcome
        attrs = results_attrs(case, scene, _time.perf_counter() - self.start, out.status, out.message, **out.attrs)
        attrs["engine"] = protocol.engine
        return write_results(out_path, attrs, self.recorder.series(), self.recorder.bodies(scene.bodies.radius),
                             final_state(scene))
