"""The periodic laboratory protocols on refdem (demval.contract.periodic): prepare a packing in the
cell, run a triaxial or a simple shear from it.

A *packing* is a dict (stored by :func:`save_packing` as the project stores packings, an HDF5 file
with a ``final`` group): ``pos, vel, angvel, radius`` (N,...), ``hsize`` (3,3), ``material``
(young, ks_ratio, density), ``friction_deg`` (the friction set after the compaction), ``dt``,
``damping``, ``made_by``. A stage runs from it with a fresh cell (F = I) and no contact history,
on refdem here and on YADE from the same values (yadebridge/runner/periodic.py).

Raw records (what :func:`demval.contract.periodic.stage_record` turns into the laboratory
records): step, trsf, hsize, the cell stress (S1), the unbalanced force, the loaded contacts.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np

from demval.contract.periodic import CellPreparation, cell_packing, results_series, settle_now, stage_from_json, stage_record
from demval.results import write_results
from refdem.recorders import kinetic_energy
from refdem.runner import final_state, results_attrs

from refdem.periodic.cell import PeriodicCell
from refdem.periodic.controller import PeriTriaxController
from demval.contract.periodic import CellPreparation, settle_now, stage_record
from refdem.periodic.run import PeriodicRun, periodic_scene
from refdem.periodic.stress import cell_stress, solid_volume, unbalanced_force
from refdem.scene import MaterialTable

#: dt = DT_FACTOR min_i R_i / sqrt(E / rho): the step of every periodic packing (as the 64-sphere
#: packing of tests/data/make_periodic_packing.py)
DT_FACTOR = 0.3
#: Cundall damping of the compaction
PREPARATION_DAMPING = 0.4


def material_table(material: dict, friction_deg: float) -> MaterialTable:
    """One FrictMat: young [Pa], ks_ratio (YADE's poisson), density, friction [deg]."""
    return MaterialTable(names=("m",), young=np.array([float(material["young"])]),
                         stiffness_ratio=np.array([float(material["ks_ratio"])]),
                         friction_angle=np.array([math.radians(friction_deg)]),
                         density=np.array([float(material["density"])]))


def controller_of(controls: dict) -> PeriTriaxController:
    return PeriTriaxController(goal=controls["goal"], stress_mask=controls["stress_mask"],
                               max_strain_rate=controls["max_strain_rate"], max_unbalanced=controls["max_unbalanced"],
                               abs_stress_tol=controls["abs_stress_tol"], rel_stress_tol=controls["rel_stress_tol"],
                               glob_update=controls["glob_update"])


def raw_record(scene) -> dict:
    table = scene.contacts["sphere_sphere"]
    idx = table.real_ids()
    loaded = int(np.count_nonzero(np.any(table.history["normal_force"][idx] != 0.0, axis=1)))
    return dict(step=scene.step, trsf=scene.cell.trsf.copy(), hsize=scene.cell.hsize.copy(),
                stress=cell_stress(scene), unbalanced=unbalanced_force(scene), n_loaded=loaded,
                n_contacts=len(idx), kinetic_energy=kinetic_energy(scene.bodies))


def _run(scene, stage, controls, record_every, skin):
    """Run ``stage`` on ``scene`` until it is finished or its max_steps; -> raw records."""
    run = PeriodicRun(scene, skin=skin, controller=controller_of(controls))
    if controls["vel_grad_offdiag"] is not None:
        scene.cell.set_vel_grad(controls["vel_grad_offdiag"])
    records = []
    settled = False
    for k in range(1, stage.max_steps + 1):
        run.simulation.step()
        if isinstance(stage, CellPreparation):
            if not settled and settle_now(stage, np.diag(run.controller.stress_tensor)):
                run.controller.max_strain_rate[:] = stage.settle_strain_rate
                settled = True
            end = run.controller.done
        else:
            end = stage.finished(scene.cell.trsf)
        if end or k == stage.max_steps or (record_every and k % record_every == 0):
            records.append(raw_record(scene))
        if end:
            break
    return run, records


def cloud_packing(cloud: dict, prep: CellPreparation, material: dict) -> dict:
    """The start of ``prep`` from ``cloud`` (radius, pos, side: demval.sample.cell_cloud, which draws
    them with the project's generator; refdem knows no case layer): at rest in the cubic cell of
    that side, the compaction friction and damping. A packing dict (module docstring)."""
    radius, pos = np.asarray(cloud["radius"], float), np.asarray(cloud["pos"], float)
    zeros = np.zeros_like(pos)
    return dict(pos=pos, vel=zeros, angvel=zeros.copy(), radius=radius, hsize=np.diag([float(cloud["side"])] * 3),
                material=dict(material), friction_deg=prep.compaction_friction_deg, dt=packing_dt(radius, material),
                damping=PREPARATION_DAMPING)


def run_preparation(cloud: dict, prep: CellPreparation, *, skin_fraction: float = 0.1):
    """Compact ``cloud`` (:func:`cloud_packing`) as ``prep`` says; -> (scene, controller, raw records)."""
    scene = packing_scene(cloud)
    run, records = _run(scene, prep, prep.controls(), 0, skin_fraction * float(np.min(cloud["radius"])))
    return scene, run.controller, records


def prepare(prep: CellPreparation, material: dict, cloud: dict, *, skin_fraction: float = 0.1) -> tuple[dict, list[dict]]:
    """The packing of ``prep`` from ``cloud`` (demval.sample.cell_cloud) (module docstring) and the
    raw records of its compaction (its last record)."""
    cloud = cloud_packing(cloud, prep, material)
    scene, controller, records = run_preparation(cloud, prep, skin_fraction=skin_fraction)
    if not controller.done:
        raise RuntimeError(f"periodic preparation: the compaction did not finish in max_steps = {prep.max_steps} steps")
    b, radius = scene.bodies, cloud["radius"]
    last = stage_record(records[-1], prep, solid_volume(scene), len(radius))
    packing = dict(pos=b.pos.copy(), vel=b.vel.copy(), angvel=b.angvel.copy(), radius=radius.copy(),
                   hsize=scene.cell.hsize.copy(), material=dict(material), friction_deg=prep.friction_deg,
                   dt=cloud["dt"], damping=PREPARATION_DAMPING, preparation=prep.to_json(),
                   made_by=f"refdem.periodic.lab.prepare: {scene.step} steps, porosity {last['porosity']:.4f}, "
                           f"p {last['p']:.1f} Pa, coordination {last['coordination']:.3f}")
    return packing, records


def packing_dt(radius, material: dict) -> float:
    return DT_FACTOR * float(np.min(np.asarray(radius) / math.sqrt(material["young"] / material["density"])))


def packing_scene(packing: dict, *, damping: float | None = None):
    """The packing's scene with a fresh cell (F = I), the friction of the packing."""
    cell = PeriodicCell(np.asarray(packing["hsize"], float))
    return periodic_scene(packing["pos"], packing["radius"], material_table(packing["material"], packing["friction_deg"]),
                          cell, packing["dt"], damping=packing["damping"] if damping is None else damping,
                          vel=packing["vel"], angvel=packing["angvel"])


def run_stage(packing: dict, stage, *, damping: float | None = None, skin_fraction: float = 0.1) -> list[dict]:
    """Run a PeriodicTriaxial or PeriodicSimpleShear from ``packing``; -> its laboratory records."""
    scene = packing_scene(packing, damping=damping)
    _, raws = _run(scene, stage, stage.controls(), stage.record_every, skin_fraction * float(np.min(packing["radius"])))
    return stage_records(raws, stage, packing)


def stage_records(raws: list[dict], stage, packing: dict) -> list[dict]:
    """The laboratory records (protocol.stage_record) of raw records of either engine."""
    radius = np.asarray(packing["radius"], float)
    volume = float(np.sum(4.0 / 3.0 * np.pi * radius**3))
    return [stage_record(r, stage, volume, len(radius)) for r in raws]


PACKING_ARRAYS = ("pos", "vel", "angvel", "radius", "hsize")


def save_packing(packing: dict, path) -> None:
    """HDF5 as the shipped packings: ``final/bodies/{pos,vel,angvel,radius}``, ``final/cell/hsize``,
    ``final/dt``; the rest as JSON attributes."""
    import h5py

    with h5py.File(path, "w") as f:
        for key in ("pos", "vel", "angvel", "radius"):
            f.create_dataset(f"final/bodies/{key}", data=np.asarray(packing[key], float))
        f.create_dataset("final/cell/hsize", data=np.asarray(packing["hsize"], float))
        f.create_dataset("final/dt", data=float(packing["dt"]))
        for key in ("material", "preparation"):
            f.attrs[key] = json.dumps(packing[key])
        f.attrs["friction_deg"] = float(packing["friction_deg"])
        f.attrs["damping"] = float(packing["damping"])
        f.attrs["made_by"] = packing["made_by"]


def load_packing(path) -> dict:
    import h5py

    with h5py.File(path, "r") as f:
        out = {key: f[f"final/bodies/{key}"][()] for key in ("pos", "vel", "angvel", "radius")}
        out.update(hsize=f["final/cell/hsize"][()], dt=float(f["final/dt"][()]),
                   material=json.loads(f.attrs["material"]), preparation=json.loads(f.attrs["preparation"]),
                   friction_deg=float(f.attrs["friction_deg"]), damping=float(f.attrs["damping"]),
                   made_by=str(f.attrs["made_by"]))
    return out


def packing_json(packing: dict) -> dict:
    """The packing as JSON-ready lists (the YADE job's ``packing``)."""
    return {k: (np.asarray(v).tolist() if k in PACKING_ARRAYS else v) for k, v in packing.items()}


# --- a resolved periodic run (demval.lab.resolved_cell) into a results file ----------------------------
def run_resolved(resolved, out_path, *, progress: bool = True):
    """Run the one periodic stage of ``resolved`` (``extra["periodic"]``) and write its results file:
    the series of :func:`demval.contract.periodic.results_series`, the final bodies and
    ``final/cell/{hsize,trsf}``. A preparation that does not reach its goal in max_steps ends
    ``failed`` (no packing to load); a loading at max_steps ends ``ok`` with a note."""
    p = resolved.extra["periodic"]
    stage = stage_from_json(p["stage"], f"{resolved.case.name}: periodic stage")
    packing = cell_packing(resolved)
    scene = packing_scene(packing)
    start = time.perf_counter()
    run, raws = _run(scene, stage, p["controls"], getattr(stage, "record_every", 0), resolved.skin)
    if isinstance(stage, CellPreparation):
        ended = run.controller.done
        status, message = ("ok", "") if ended else ("failed", f"the periodic compaction did not reach its goal in "
                                                                  f"max_steps = {stage.max_steps} steps")
    else:
        ended = stage.finished(scene.cell.trsf)
        status, message = "ok", "" if ended else f"ended at max_steps = {stage.max_steps} (note)"
    series = results_series(raws, stage, packing["radius"], resolved.dt)
    final = final_state(scene)
    final["cell"] = dict(hsize=scene.cell.hsize.copy(), trsf=scene.cell.trsf.copy())
    attrs = results_attrs(resolved.case, scene, time.perf_counter() - start, status, message,
                          kind=resolved.case.kind, boundary="periodic", periodic_stage=stage.kind)
    return write_results(out_path, attrs, series, None, final)
