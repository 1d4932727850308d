"""One periodic job, two engines: refdem (``run_refdem``) and YADE (``run_yade``, tests/data/yade_periodic.py).

A job is a plain dict (the JSON the YADE script reads): spheres, material, cell, dt, damping, an
optional PeriTriaxController and phases of steps with an optional new velocity gradient. Both
return the records of tests/data/yade_periodic.py as NumPy arrays, with the contacts sorted by
body ids so that they can be compared record by record.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

from refdem.periodic import PeriodicCell, PeriodicRun, PeriTriaxController, periodic_scene
from refdem.scene import MaterialTable
from validation import lattice as lattice_sites

SCRIPT = Path(__file__).resolve().parent.parent / "data" / "yade_periodic.py"
YADE_TIMEOUT_S = 600


#: the lattice material: kn = E R, ks = 0.3 kn (YADE FrictMat, yade-formulas §2.1)
LATTICE_MATERIAL = dict(young=1e8, ks_ratio=0.3, friction_rad=0.5, density=2600.0)
LATTICE_DT = 1e-5
#: steps of each loading phase of a lattice job, then steps at rest before the measurement
LOAD_STEPS, REST_STEPS = 10, 3


def lattice_job(lattice: str, loading: str, strain: float) -> dict:
    """A job for a touching lattice (validation.lattice) in its periodic cell.

    lattice: ``simple_cubic`` (4^3 spheres, R = 1/2, cell 4) or ``fcc`` (3^3 cubic cells, 108 spheres,
    cell 3): cells large enough for YADE's collider with its default Verlet distance.
    loading: ``uniaxial`` (F = diag(1 + strain, 1, 1) in LOAD_STEPS steps) or ``shear`` (an
    isotropic compression by 2 strain, then F_xy += strain by simple shear). The cell then stops
    (velGrad = 0: the bodies stop with it) and REST_STEPS steps later the single record is taken.
    """
    if lattice == "simple_cubic":
        sites, radius, side = lattice_sites.simple_cubic_sites(4), 0.5, 4.0
    elif lattice == "fcc":
        sites, radius, side = lattice_sites.fcc_sites(3), lattice_sites.FCC_RADIUS, 3.0
    else:
        raise ValueError(f"unknown lattice {lattice!r}")
    rate = strain / (LOAD_STEPS * LATTICE_DT)
    if loading == "uniaxial":
        gradients = [np.diag([rate, 0.0, 0.0])]
    elif loading == "shear":
        shear = np.zeros((3, 3))
        shear[0, 1] = rate
        gradients = [np.eye(3) * -2.0 * abs(rate), shear]
    else:
        raise ValueError(f"unknown loading {loading!r}")
    phases = [dict(steps=LOAD_STEPS, vel_grad=g.tolist(), record_every=0) for g in gradients]
    phases.append(dict(steps=REST_STEPS, vel_grad=np.zeros((3, 3)).tolist(), record_every=REST_STEPS))
    return dict(spheres=dict(pos=sites.tolist(), radius=[radius] * len(sites)), material=LATTICE_MATERIAL,
                cell=dict(hsize=np.diag([side] * 3).tolist()), dt=LATTICE_DT, damping=0.0, phases=phases,
                lattice=lattice)


def lattice_expected_stress(job, trsf) -> np.ndarray:
    """(3,3) closed-form stress (validation.lattice) of a :func:`lattice_job` whose cell ended at ``trsf``;
    kn = E R and ks = (Ks/Kn) kn for equal spheres (yade-formulas §2.1)."""
    radius = job["spheres"]["radius"][0]
    kn = job["material"]["young"] * radius
    ks = job["material"]["ks_ratio"] * kn
    if job["lattice"] == "simple_cubic":
        return lattice_sites.simple_cubic_uniaxial_stress(kn, radius, trsf[0, 0] - 1.0)
    return lattice_sites.cubic_stress(lattice_sites.fcc_stiffness(kn, ks, radius), lattice_sites.small_strain(trsf))


def materials(job) -> MaterialTable:
    m = job["material"]
    return MaterialTable(names=("m",), young=np.array([m["young"]]), stiffness_ratio=np.array([m["ks_ratio"]]),
                         friction_angle=np.array([m["friction_rad"]]), density=np.array([m["density"]]))


def controller_of(job):
    c = job.get("controller")
    if c is None:
        return None
    return PeriTriaxController(goal=c["goal"], stress_mask=c["stress_mask"], max_strain_rate=c["max_strain_rate"],
                               max_unbalanced=c["max_unbalanced"], abs_stress_tol=c["abs_stress_tol"],
                               rel_stress_tol=c["rel_stress_tol"], glob_update=c["glob_update"])


def build_refdem(job, skin: float | None = None) -> PeriodicRun:
    """The job's scene on refdem; the collider's skin 0.1 R_min unless given."""
    cell = PeriodicCell(np.array(job["cell"]["hsize"], dtype=float), homo_deform=job["cell"].get("homo_deform", 2))
    spheres = job["spheres"]
    scene = periodic_scene(spheres["pos"], spheres["radius"], materials(job), cell, job["dt"], damping=job["damping"],
                           vel=spheres.get("vel"), angvel=spheres.get("angvel"))
    skin = 0.1 * min(spheres["radius"]) if skin is None else skin
    return PeriodicRun(scene, skin=skin, controller=controller_of(job))


def run_refdem(job, run: PeriodicRun | None = None) -> list[dict]:
    run = build_refdem(job) if run is None else run
    records = []
    for phase in job["phases"]:
        if phase.get("vel_grad") is not None:
            run.scene.cell.set_vel_grad(phase["vel_grad"])
        records += run.run(phase["steps"], record_every=phase["record_every"])
    return [_sorted(r) for r in records]


def run_yade(job, workdir) -> list[dict]:
    """Run the job in ``yade -j1`` (fails, never skips, when yade is missing: tests/engines.py)."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    job_path, out_path = workdir / "job.json", workdir / "out.json"
    job_path.write_text(json.dumps(job))
    proc = subprocess.run(["yade", "-j1", "-x", "-n", str(SCRIPT), str(job_path), str(out_path)], cwd=workdir,
                          capture_output=True, text=True, timeout=YADE_TIMEOUT_S, stdin=subprocess.DEVNULL)
    if proc.returncode != 0 or not out_path.exists():
        raise RuntimeError(f"yade failed ({proc.returncode}) on {job_path}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    out = []
    for r in json.loads(out_path.read_text())["records"]:
        arrays = {k: np.array(v, dtype=float) for k, v in r.items() if k not in ("contacts", "controller", "step", "unbalanced")}
        arrays["step"] = r["step"]
        arrays["unbalanced"] = np.nan if r["unbalanced"] is None else r["unbalanced"]
        c = r["contacts"]
        arrays["contacts"] = {k: np.array(v, dtype=float).reshape(len(c["id1"]), -1).squeeze(-1) if k in ("id1", "id2")
                              else np.array(v, dtype=float).reshape(-1, 3) for k, v in c.items()}
        if "controller" in r:
            arrays["controller"] = {k: np.array(v) for k, v in r["controller"].items()}
        out.append(_sorted(arrays))
    return out


def _sorted(r: dict) -> dict:
    c = r["contacts"]
    order = np.lexsort((np.asarray(c["id2"]), np.asarray(c["id1"])))
    r = dict(r)
    r["contacts"] = {k: np.asarray(v)[order] for k, v in c.items()}
    return r
