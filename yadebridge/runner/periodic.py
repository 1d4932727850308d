"""The periodic laboratory protocols inside YADE (job format :data:`PERIODIC_JOB_FORMAT`).

:func:`.main.main` hands a job whose ``format`` is :data:`PERIODIC_JOB_FORMAT` to :func:`run_job`.
The job holds numbers only (nothing of it is executed)::

    format   "demval-yade-periodic/1"
    output   path of the JSON written at the end: {"records": [raw records], "steps", "done",
             "bodies": the final pos, vel, angvel, orientation (w x y z), "contacts": the final
             real contacts (:func:`final_contacts`), "trsf", "hsize"}
    packing  pos, vel, angvel (N,3), radius (N,), hsize (3,3), material {young, ks_ratio,
             density}, friction_deg, dt, damping (refdem.periodic.lab's packing, as lists)
    damping  Cundall damping of the stage
    stage    one protocol stage (demval.contract.periodic ``to_json``): kind preparation,
             triaxial or simple_shear with exactly the keys of :data:`STAGE_KEYS`
    controls PeriTriaxController settings of the stage (``controls()`` of the same dataclass, P1
             there): goal, stress_mask, max_strain_rate, max_unbalanced, abs_stress_tol,
             rel_stress_tol, glob_update, vel_grad_offdiag (3x3 or null)

The scene: ``O.periodic = True``, ``O.cell.hSize`` from the packing (trsf starts at I), one
FrictMat (poisson = ks_ratio), the spheres, ForceResetter, InsertionSortCollider, the
sphere-sphere interaction loop with FrictPhys and Cundall-Strack, PeriTriaxController, Newton.
The off-diagonal velocity gradient (simple shear) is assigned with ``O.cell.velGrad = L`` before
the first step; the controller writes the diagonal. One step at a time; the stage ends as
demval.contract.periodic says (preparation: the controller's done after its settle switch;
triaxial: axial log strain at its goal; simple shear: F_xy at its goal) or at max_steps.

Raw record (every record_every steps and at the end): step, trsf, hsize, utils.getStress(),
utils.unbalancedForce(), n_loaded (real contacts with Fn != 0), n_contacts (real contacts),
kinetic_energy (:func:`.measures.kinetic_energy` of the spheres); the laboratory records are made
from them by demval.contract.periodic.stage_record on the host, for both engines alike.
"""

import json
import math

from .formats import JobError
from .measures import kinetic_energy
from .scene import mass_inertia
from .state import body_arrays, contact_arrays

PERIODIC_JOB_FORMAT = "demval-yade-periodic/1"

#: the keys of each stage kind (tests/periodic/test_protocol.py derives them from the dataclasses
#: of demval.contract.periodic and asserts equality, so they cannot drift)
STAGE_KEYS = {
    "preparation": ("kind", "count", "radius", "stress", "radius_spread", "seed", "cloud_fraction",
                    "compaction_friction_deg", "friction_deg", "max_strain_rate", "settle_strain_rate",
                    "settle_fraction", "max_unbalanced", "rel_stress_tol", "glob_update", "max_steps"),
    "triaxial": ("kind", "confining_stress", "axial_strain", "strain_rate", "record_every", "axial_axis",
                 "lateral_max_strain_rate", "rel_stress_tol", "glob_update", "max_steps"),
    "simple_shear": ("kind", "normal_stress", "shear_rate", "shear_strain", "record_every",
                     "normal_max_strain_rate", "rel_stress_tol", "glob_update", "max_steps"),
}
CONTROL_KEYS = ("goal", "stress_mask", "max_strain_rate", "max_unbalanced", "abs_stress_tol", "rel_stress_tol",
                "glob_update", "vel_grad_offdiag")
PACKING_KEYS = ("pos", "vel", "angvel", "radius", "hsize", "material", "friction_deg", "dt", "damping")
JOB_KEYS = ("format", "output", "packing", "damping", "stage", "controls")


def validate_periodic_job(job, source):
    """Check the keys (exactly those above) and the kinds; raise JobError naming the field."""
    def exact(d, name, keys, optional=()):
        if not isinstance(d, dict):
            raise JobError("job file %s: %s must be an object" % (source, name))
        unknown = sorted(set(d) - set(keys) - set(optional))
        missing = sorted(set(keys) - set(d))
        if unknown or missing:
            raise JobError("job file %s: %s: unknown keys %s, missing keys %s" % (source, name, unknown, missing))
    exact(job, "the job", JOB_KEYS)
    exact(job["packing"], "packing", PACKING_KEYS, ("preparation", "made_by"))
    stage = job["stage"]
    kind = stage.get("kind") if isinstance(stage, dict) else None
    if kind not in STAGE_KEYS:
        raise JobError("job file %s: stage.kind = %r; allowed: %s" % (source, kind, ", ".join(STAGE_KEYS)))
    exact(stage, "stage", STAGE_KEYS[kind])
    exact(job["controls"], "controls", CONTROL_KEYS)
    n = len(job["packing"]["radius"])
    for key in ("pos", "vel", "angvel"):
        if len(job["packing"][key]) != n:
            raise JobError("job file %s: packing.%s has %d rows, radius %d" % (source, key, len(job["packing"][key]), n))
    return job


def _vector3(Vector3, v):
    return Vector3(*[float(x) for x in v])


def _matrix3(Matrix3, rows):
    return Matrix3(*[float(x) for row in rows for x in row])


def _rows(m):
    return [[float(m[i, j]) for j in range(3)] for i in range(3)]


def raw_record(O, utils):
    loaded = real = 0
    for i in O.interactions:
        if i.isReal:
            real += 1
            if i.phys.normalForce.norm() != 0.0:
                loaded += 1
    unbalanced = utils.unbalancedForce()
    b = body_arrays(O, with_forces=False)
    mass, inertia = mass_inertia(O)
    return {"step": int(O.iter), "trsf": _rows(O.cell.trsf), "hsize": _rows(O.cell.hSize),
            "stress": _rows(utils.getStress()), "n_loaded": loaded, "n_contacts": real,
            "kinetic_energy": float(sum(kinetic_energy(mass, inertia, b["vel"], b["angvel"], b["orientation"]))),
            "unbalanced": None if math.isnan(unbalanced) else float(unbalanced)}


def final_bodies(O):
    """The spheres' final state (lists): pos, vel, angvel, orientation (w x y z)."""
    b = body_arrays(O, with_forces=False)
    return {k: b[k].tolist() for k in ("pos", "vel", "angvel", "orientation")}


def final_contacts(O):
    """The real contacts at the end (lists, one entry per contact): id1, id2, cell_dist (the
    integer cell distance of body 2's image, Interaction.cellDist), normal, normal_force,
    shear_force, contact_point (C,3), un (penetrationDepth), kn, ks, tan_phi (C,)."""
    c = contact_arrays(O)
    cell_dist = [tuple(i.cellDist) for i in O.interactions if i.isReal]
    out = {key: c[src].tolist() for key, src in (("id1", "id1"), ("id2", "id2"), ("normal", "normal"),
                                                 ("normal_force", "fn"), ("shear_force", "fs"),
                                                 ("contact_point", "point"), ("un", "un"), ("kn", "kn"),
                                                 ("ks", "ks"), ("tan_phi", "tan_phi"))}
    out["cell_dist"] = [[int(v) for v in d] for d in cell_dist]
    return out


def build_scene(yw, utils, Vector3, Matrix3, job):
    """The periodic scene of the module docstring; returns the controller."""
    O = yw.Omega()
    p, c = job["packing"], job["controls"]
    O.reset()
    O.periodic = True
    O.cell.hSize = _matrix3(Matrix3, p["hsize"])
    stage = job["stage"]
    m = dict(p["material"], friction_deg=float(stage["compaction_friction_deg"] if stage["kind"] == "preparation"
                                               else p["friction_deg"]))
    mat = O.materials.append(yw.FrictMat(young=float(m["young"]), poisson=float(m["ks_ratio"]),
                                         frictionAngle=math.radians(m["friction_deg"]), density=float(m["density"])))
    for k, r in enumerate(p["radius"]):
        body = utils.sphere(_vector3(Vector3, p["pos"][k]), float(r), material=mat)
        body.state.vel = _vector3(Vector3, p["vel"][k])
        body.state.angVel = _vector3(Vector3, p["angvel"][k])
        O.bodies.append(body)
    controller = yw.PeriTriaxController(goal=_vector3(Vector3, c["goal"]), stressMask=int(c["stress_mask"]),
                                        maxStrainRate=_vector3(Vector3, c["max_strain_rate"]),
                                        maxUnbalanced=float(c["max_unbalanced"]), absStressTol=float(c["abs_stress_tol"]),
                                        relStressTol=float(c["rel_stress_tol"]), globUpdate=int(c["glob_update"]))
    O.engines = [yw.ForceResetter(), yw.InsertionSortCollider([yw.Bo1_Sphere_Aabb()]),
                 yw.InteractionLoop([yw.Ig2_Sphere_Sphere_ScGeom()], [yw.Ip2_FrictMat_FrictMat_FrictPhys()],
                                    [yw.Law2_ScGeom_FrictPhys_CundallStrack()]),
                 controller, yw.NewtonIntegrator(damping=float(job["damping"]))]
    O.dt = float(p["dt"])
    if c["vel_grad_offdiag"] is not None:
        O.cell.velGrad = _matrix3(Matrix3, c["vel_grad_offdiag"])
    return controller


def finished(O, Vector3, controller, stage, state):
    """The stage's end rule (demval.contract.periodic: ``settle_now`` and ``finished``)."""
    kind = stage["kind"]
    if kind == "preparation":
        if not state["settled"]:
            s = controller.stressTensor
            if -(s[0, 0] + s[1, 1] + s[2, 2]) / 3.0 >= float(stage["settle_fraction"]) * float(stage["stress"]):
                controller.maxStrainRate = _vector3(Vector3, [stage["settle_strain_rate"]] * 3)
                state["settled"] = True
        return state["done"]
    if kind == "triaxial":
        a = int(stage["axial_axis"])
        return -math.log(O.cell.trsf[a, a]) >= float(stage["axial_strain"]) - 1e-6
    return float(O.cell.trsf[0, 1]) >= float(stage["shear_strain"]) * (1.0 - 1e-9)


class _StageRun:
    """The per-step hook (PyRunner after Newton, constant command ``demval_periodic_step()``):
    the stage's end rule and the records, read at the end of the step (step = O.iter + 1)."""

    def __init__(self, O, utils, Vector3, controller, stage):
        self.O, self.utils, self.Vector3, self.controller, self.stage = O, utils, Vector3, controller, stage
        self.every, self.max_steps = int(stage.get("record_every", 0)), int(stage["max_steps"])
        self.state = {"settled": False, "done": False}
        self.records, self.end, self.error = [], False, None

    def step(self):
        try:
            k = int(self.O.iter) + 1
            self.end = finished(self.O, self.Vector3, self.controller, self.stage, self.state)
            if self.end or k >= self.max_steps or (self.every and k % self.every == 0):
                record = raw_record(self.O, self.utils)
                record["step"] = k
                self.records.append(record)
            if self.end or k >= self.max_steps:
                self.O.pause()
        except BaseException as exc:   # reported by run_job after the loop
            self.error = exc
            self.O.pause()


def run_job(job, source):
    """Build, run and write the output of one periodic job (module docstring). Returns 0."""
    import sys
    import time

    import yade.wrapper as yw
    from yade import utils
    from yade.minieigenHP import Matrix3, Vector3
    validate_periodic_job(job, source)
    O = yw.Omega()
    stage = job["stage"]
    controller = build_scene(yw, utils, Vector3, Matrix3, job)
    run = _StageRun(O, utils, Vector3, controller, stage)
    namespace = sys.modules["__main__"].__dict__   # where the PyRunner and doneHook commands execute
    namespace["demval_periodic_step"] = run.step
    namespace["demval_periodic_done"] = lambda: run.state.__setitem__("done", True)
    if stage["kind"] == "preparation":   # the controller calls its doneHook when the goal is reached and balanced
        controller.doneHook = "demval_periodic_done()"
    O.engines = O.engines + [yw.PyRunner(command="demval_periodic_step()", iterPeriod=1)]
    O.run(int(stage["max_steps"]) + 1, True)
    # O.run returns when the loop flag drops; wait for the paused iteration to finish (main.Run.wait_stopped)
    deadline = time.monotonic() + 60.0
    while run.records and int(O.iter) < run.records[-1]["step"] and time.monotonic() < deadline:
        time.sleep(0.001)
    if run.error is not None:
        raise run.error
    with open(job["output"], "w") as fh:
        json.dump({"records": run.records, "steps": int(O.iter), "done": bool(run.end), "bodies": final_bodies(O),
                   "contacts": final_contacts(O), "trsf": _rows(O.cell.trsf), "hsize": _rows(O.cell.hSize)}, fh)
    return 0
