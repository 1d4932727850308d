"""Run a periodic scene in YADE from a JSON job and write what it measured as JSON.

    yade -j1 -x -n yade_periodic.py job.json out.json

Job: spheres (pos, radius, optional vel and angvel), material (young, ks_ratio, friction_rad,
density), cell (hsize 3x3 with the base vectors as columns, optional homo_deform), dt, damping, optional controller (PeriTriaxController attributes), and
phases: [{steps, vel_grad (3x3 or null: leave the cell's), record_every}]. Every value is read
from the job as a number; nothing of the job is executed. Records (after each recorded step):
positions, velocities, body forces and torques, the cell (hSize, trsf, velGrad), Shop.getStress,
unbalancedForce, and the real contacts (ids, cellDist, normal and shear forces), plus the
controller's state when there is one. The tests of tests/periodic run it (docs/periodic.md).
"""
import json
import math
import sys

from yade import Matrix3, Vector3, O, utils
from yade.wrapper import (FrictMat, ForceResetter, InsertionSortCollider, Bo1_Sphere_Aabb, InteractionLoop,
                          Ig2_Sphere_Sphere_ScGeom, Ip2_FrictMat_FrictMat_FrictPhys,
                          Law2_ScGeom_FrictPhys_CundallStrack, NewtonIntegrator, PeriTriaxController)


def matrix3(rows):
    return Matrix3(*[float(x) for row in rows for x in row])


def as_rows(m):
    return [[float(m[i, j]) for j in range(3)] for i in range(3)]


def as_list(v):
    return [float(v[0]), float(v[1]), float(v[2])]


def main(job_path, out_path):
    with open(job_path) as fh:
        job = json.load(fh)
    O.periodic = True
    O.cell.hSize = matrix3(job["cell"]["hsize"])
    O.cell.homoDeform = int(job["cell"].get("homo_deform", 2))
    m = job["material"]
    mat = O.materials.append(FrictMat(young=float(m["young"]), poisson=float(m["ks_ratio"]),
                                      frictionAngle=float(m["friction_rad"]), density=float(m["density"])))
    spheres = job["spheres"]
    for k, (p, r) in enumerate(zip(spheres["pos"], spheres["radius"])):
        body = utils.sphere(Vector3(*[float(x) for x in p]), float(r), material=mat)
        if "vel" in spheres:
            body.state.vel = Vector3(*[float(x) for x in spheres["vel"][k]])
            body.state.angVel = Vector3(*[float(x) for x in spheres["angvel"][k]])
        O.bodies.append(body)
    engines = [ForceResetter(), InsertionSortCollider([Bo1_Sphere_Aabb()]),
               InteractionLoop([Ig2_Sphere_Sphere_ScGeom()], [Ip2_FrictMat_FrictMat_FrictPhys()],
                               [Law2_ScGeom_FrictPhys_CundallStrack()])]
    controller = None
    c = job.get("controller")
    if c is not None:
        controller = PeriTriaxController(goal=Vector3(*[float(x) for x in c["goal"]]), stressMask=int(c["stress_mask"]),
                                         maxStrainRate=Vector3(*[float(x) for x in c["max_strain_rate"]]),
                                         maxUnbalanced=float(c["max_unbalanced"]), absStressTol=float(c["abs_stress_tol"]),
                                         relStressTol=float(c["rel_stress_tol"]), globUpdate=int(c["glob_update"]))
        engines.append(controller)
    engines.append(NewtonIntegrator(damping=float(job["damping"])))
    O.engines = engines
    O.dt = float(job["dt"])
    records = []
    for phase in job["phases"]:
        if phase.get("vel_grad") is not None:
            O.cell.velGrad = matrix3(phase["vel_grad"])
        every = int(phase["record_every"])
        left = int(phase["steps"])
        while left > 0:
            k = min(every, left) if every > 0 else left
            O.run(k, True)
            left -= k
            if every > 0 and k == every:
                records.append(snapshot(controller))
    with open(out_path, "w") as fh:
        json.dump({"records": records}, fh)


def snapshot(controller):
    ids = range(len(O.bodies))
    contacts = {"id1": [], "id2": [], "cell_dist": [], "normal_force": [], "shear_force": []}
    for i in O.interactions:
        if not i.isReal:
            continue
        contacts["id1"].append(i.id1)
        contacts["id2"].append(i.id2)
        contacts["cell_dist"].append([int(i.cellDist[k]) for k in range(3)])
        contacts["normal_force"].append(as_list(i.phys.normalForce))
        contacts["shear_force"].append(as_list(i.phys.shearForce))
    unbalanced = utils.unbalancedForce()
    out = {
        "step": O.iter,
        "pos": [as_list(O.bodies[k].state.pos) for k in ids],
        "vel": [as_list(O.bodies[k].state.vel) for k in ids],
        "angvel": [as_list(O.bodies[k].state.angVel) for k in ids],
        "force": [as_list(O.forces.f(k)) for k in ids],
        "torque": [as_list(O.forces.t(k)) for k in ids],
        "hsize": as_rows(O.cell.hSize), "trsf": as_rows(O.cell.trsf), "vel_grad": as_rows(O.cell.velGrad),
        "stress": as_rows(utils.getStress()),
        "unbalanced": None if math.isnan(unbalanced) else float(unbalanced),
        "contacts": contacts,
    }
    if controller is not None:
        out["controller"] = {"stress": as_list(controller.stress), "strain": as_list(controller.strain),
                             "stiff": as_list(controller.stiff), "strain_rate": as_list(controller.strainRate)}
    return out


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.stderr.write("usage: yade -j1 -x -n yade_periodic.py job.json out.json\n")
        sys.exit(2)
    main(sys.argv[1], sys.argv[2])
