"""The engines of one time step, and the pipeline assembled from what a scene contains.

One step, in YADE's order (yade-formulas §0):

    ForceResetter -> Collider -> InteractionLoop (geometry -> physics -> law, per shape pair)
    -> [time stepper] -> [boundary engines] -> NewtonIntegrator

:func:`build_pipeline` includes only what the scene needs: no box functor without boxes, no
time stepper with a fixed step, no damping or gravity pass in Newton when they are zero, and the
collider searches again only when something moved more than half the skin.
"""
from __future__ import annotations

import numpy as np

from demval.contract.materials import ContactChoice
from refdem.collider import VerletCollider
from refdem.compiled import module as compiled_module  # refdem.compiled.<name>, imported once
from refdem.geometry import BoxSphereGeometry, SphereSphereGeometry
from refdem.integrator import NewtonIntegrator
from refdem.interactions import BASE_FIELDS, ContactTable
from refdem.laws import CONTACT_MODELS, CundallStrack
from refdem.laws.cohesion_moment import CohesionMoment
from refdem.physics import FrictionalPhysics
from refdem.physics_cohesive import MOMENT_FIELDS, CohesiveFrictionalPhysics
from refdem.scene import BoxRotations
from refdem.timestep import GlobalStiffnessTimeStepper


class ForceResetter:
    def __call__(self, scene) -> None:
        scene.bodies.force.fill(0.0)
        scene.bodies.torque.fill(0.0)


_NO_ROTATIONS = np.empty((0, 3, 3))


class Collider:
    """Keeps each contact table's potential pairs up to date with a Verlet skin."""

    def __init__(self, scene, skin: float, compiled: bool = False):
        self.verlet = VerletCollider(skin=skin)
        self.has_boxes = not scene.bodies.is_sphere.all()
        self.box_rotations = BoxRotations()
        #: first ask :func:`refdem.compiled.checks.verlet_still_complete` (the same decisions)
        self.compiled = bool(compiled)
        self._searched = None  # (is_sphere array, box orientations) of the last search

    def __call__(self, scene) -> None:
        b = scene.bodies
        if self.compiled and self._still_complete(b):
            return
        box_ids = b.box_ids
        rebuilt = self.verlet.update(
            b.pos, b.radius, b.is_sphere, box_ids, self.box_rotations(b), b.half_size[box_ids]
        )
        if rebuilt:
            self._searched = (b.is_sphere, b.ori.take(box_ids, axis=0))
            scene.contacts["sphere_sphere"].set_pairs(self.verlet.sphere_pairs)
            if self.has_boxes:
                scene.contacts["box_sphere"].set_pairs(self.verlet.box_pairs)


    def _still_complete(self, b) -> bool:
        """True when the lists of the last search are provably complete: the same bodies (``is_sphere``
        is fixed when the bodies are made, :class:`refdem.scene.Bodies`) and nothing moved, grew or
        turned enough; the collider's own check decides every other step."""
        ref = self.verlet._ref
        if ref is None or self._searched is None or self._searched[0] is not b.is_sphere or len(b.pos) != len(ref["pos"]):
            return False
        checks = compiled_module("checks")
        arguments = (b.pos, b.radius, ref["pos"], ref["radius"], self.verlet._threshold, b.box_ids, b.ori,
                     self._searched[1], b.half_size, ref["box_half"], ref["box_centre"])
        found = checks.verlet_still_complete(*arguments, _NO_ROTATIONS, ref["box_rot"])
        if found == checks.NEEDS_ROTATIONS:  # a box turned: its bound needs the rotation matrices
            found = checks.verlet_still_complete(*arguments, self.box_rotations(b), ref["box_rot"])
        return found == checks.STILL_COMPLETE


class InteractionLoop:
    """For each shape pair: geometry of its active pairs, physics of new contacts, then the law.

    ``passes`` do all three for one table in one compiled loop (:mod:`refdem.compiled`); a pass
    that declines a step (it returns False) leaves that step to the functors."""

    def __init__(self, geometries, physics, law, passes=()):
        self.geometries = list(geometries)
        self.physics = physics
        self.law = law
        self.passes = {fused.table: fused for fused in passes}

    def __call__(self, scene) -> None:
        for functor in self.geometries:
            table = scene.contacts[functor.table]
            fused = self.passes.get(functor.table)
            if fused is not None and fused(scene, table):
                continue
            geom = functor(scene.bodies, table, scene.dt)
            if geom is None:
                continue
            self.physics(scene, table, geom)
            self.law(scene, table, geom)


def build_pipeline(scene, *, skin: float, timestepper: str = "fixed", safety: float = 0.8, boundary_engines=(),
                   kernels: str = "auto"):
    """The list of engines one step runs, for this scene.

    ``kernels``: ``numpy`` (the reference functors), ``compiled`` (the compiled sphere–sphere
    pass, bit-identical) or ``auto`` (compiled when Numba imports; :func:`refdem.compiled.use_compiled`).
    A periodic scene (``scene.cell`` set) has its own pipeline, :class:`refdem.periodic.PeriodicRun`."""
    if scene.cell is not None:
        raise ValueError("a periodic scene (scene.cell set) runs with refdem.periodic.PeriodicRun, not build_pipeline")
    has_boxes = not scene.bodies.is_sphere.all()
    scene.contacts.setdefault("sphere_sphere", ContactTable("sphere_sphere"))
    geometries = [SphereSphereGeometry()]
    if has_boxes:
        scene.contacts.setdefault("box_sphere", ContactTable("box_sphere"))
        geometries.append(BoxSphereGeometry())
    from refdem.compiled import use_compiled

    engines = [ForceResetter(), Collider(scene, skin, compiled=use_compiled(kernels)),
               contact_loop(scene, geometries, kernels=kernels, stiffness_sums=timestepper == "global_stiffness")]
    if timestepper == "global_stiffness":
        engines.append(GlobalStiffnessTimeStepper(safety=safety, default_dt=scene.dt, compiled=use_compiled(kernels)))
    elif timestepper != "fixed":
        raise ValueError(f"unknown time stepper {timestepper!r} (allowed: fixed, global_stiffness)")
    engines.extend(boundary_engines)
    engines.append(NewtonIntegrator(scene, compiled=use_compiled(kernels)))
    return engines


def contact_settings(choice):
    """The law settings of a contact model (:data:`refdem.laws.CONTACT_MODELS`) from the contract's
    :class:`~demval.contract.materials.ContactChoice` (settings given directly pass through); None: linear."""
    if choice is None or not isinstance(choice, ContactChoice):
        return choice
    return CONTACT_MODELS[choice.model].from_given(choice.given)


def contact_loop(scene, geometries, kernels: str = "numpy", stiffness_sums: bool = False) -> InteractionLoop:
    """Cundall–Strack for plain frictional scenes; the cohesion-moment law (and its history fields)
    only when some material has a rolling or cohesion block (YADE CohFrictMat, yade-formulas §3.2).

    With compiled kernels (``kernels``, see :func:`build_pipeline`) a plain frictional scene's
    tables go through the compiled passes of :mod:`refdem.compiled.sphere_contacts`, which also
    sum the time stepper's stiffnesses when ``stiffness_sums``, and a moment-law scene's through
    those of :mod:`refdem.compiled.moment_contacts`. A case of another contact model
    (``scene.materials.contact``, see :data:`refdem.laws.CONTACT_MODELS`) runs that model's
    physics and law (its compiled passes with compiled kernels)."""
    model = contact_settings(getattr(scene.materials, "contact", None))
    if model is not None:
        for functor in geometries:
            for name, shape in model.fields.items():
                scene.contacts[functor.table].add_field(name, shape)
        from refdem.compiled import use_compiled

        passes = [p for p in model.compiled_passes() if p.table in scene.contacts] if use_compiled(kernels) else []
        return InteractionLoop(geometries, model.physics(), model.law(scene), passes=passes)
    moments = getattr(scene.materials, "moments", None)
    if moments is None:
        from refdem import compiled
        from refdem.compiled import use_compiled

        passes = []
        if use_compiled(kernels):
            from refdem.compiled.sphere_contacts import BoxContactPass, SphereContactPass

            passes = [cls(stiffness_sums, compiled.threads()) for cls in (SphereContactPass, BoxContactPass)
                      if cls.table in scene.contacts and scene.contacts[cls.table].fields == BASE_FIELDS]
        return InteractionLoop(geometries, FrictionalPhysics(), CundallStrack(), passes=passes)

    for functor in geometries:
        for name, shape in MOMENT_FIELDS.items():
            scene.contacts[functor.table].add_field(name, shape)
    physics = CohesiveFrictionalPhysics(moments)
    from refdem.compiled import use_compiled

    passes = []
    if use_compiled(kernels):  # the same law in compiled loops (refdem.compiled.moment_contacts)
        from refdem.compiled.moment_contacts import moment_passes

        passes = moment_passes(scene, physics, moments.incremental, stiffness_sums)
    return InteractionLoop(geometries, physics, CohesionMoment(scene, physics, moments.incremental), passes=passes)


class Simulation:
    """A scene and its engines: ``sim.run(steps)``; ``sim.scene`` holds every array."""

    def __init__(self, scene, engines):
        self.scene = scene
        self.engines = list(engines)

    def step(self) -> None:
        scene = self.scene
        for engine in self.engines:
            engine(scene)
        scene.time += scene.dt
        scene.step += 1

    def run(self, steps: int) -> None:
        for _ in range(int(steps)):
            self.step()

    def engine(self, kind: type):
        """The first engine of the given class (to inspect its state)."""
        return next(e for e in self.engines if isinstance(e, kind))


def contact_arrays(scene) -> dict[str, np.ndarray]:
    """All real contacts of all tables, concatenated (for recorders and the final state)."""
    parts = []
    for name, table in scene.contacts.items():
        idx = table.real_ids()
        h = table.history
        parts.append(
            dict(
                id1=table.id1[idx],
                id2=table.id2[idx],
                kind=np.full(len(idx), name),
                **{k: h[k][idx] for k in table.fields},
            )
        )
    if not parts:
        return {}
    keys = parts[0].keys()
    return {k: np.concatenate([p[k] for p in parts if k in p]) for k in keys}
