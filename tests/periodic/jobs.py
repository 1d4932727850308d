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

from refdem.periodic import PeriodicCell, PeriodicRun, PeriTriaxController, periodic_scene, record
from refdem.scene import MaterialTable

SCRIPT = Path(__file__).resolve().parent.parent / "data" / "yade_periodic.py"
YADE_TIMEOUT_S = 600


def simple_cubic(n: int, spacing: float = 1.0) -> np.ndarray:
    """(n^3,3) sites of a simple cubic lattice."""
    g = np.arange(n, dtype=float) * spacing
    return np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T


def face_centred_cubic(n: int) -> np.ndarray:
    """(4 n^3,3) sites of an FCC lattice of cubic cell 1 (exact binary coordinates)."""
    basis = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]])
    return (simple_cubic(n)[:, None, :] + basis[None]).reshape(-1, 3)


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


def build_refdem(job) -> PeriodicRun:
    cell = PeriodicCell(np.array(job["cell"]["hsize"], dtype=float))
    spheres = job["spheres"]
    scene = periodic_scene(spheres["pos"], spheres["radius"], materials(job), cell, job["dt"], damping=job["damping"],
                           vel=spheres.get("vel"), angvel=spheres.get("angvel"))
    return PeriodicRun(scene, skin=0.1 * min(job["spheres"]["radius"]), controller=controller_of(job))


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
