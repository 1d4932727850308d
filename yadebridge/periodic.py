"""Run one periodic protocol stage in ``yade -j1`` (yadebridge/runner/periodic.py) from the host.

:func:`run_periodic_stage` writes the job (numbers only), runs the fixed runner and returns its
raw records; refdem.periodic.lab.stage_records makes the laboratory records of either engine.
:func:`run_resolved_cell` does it for a resolved periodic run (demval.lab.resolved_cell) and writes
the results file refdem writes for the same run (demval.contract.periodic.results_series, the final
bodies, ``final/cell/{hsize,trsf}``).
"""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np

from demval.contract.bodies import shape_mass_inertia
from demval.contract.periodic import CellPreparation, cell_packing, results_series, stage_from_json
from demval.contract.results_format import root_attrs
from demval.results import write_results
from yadebridge.process import RUNNER_SCRIPT, find_yade, yade_version
from yadebridge.runner.periodic import PERIODIC_JOB_FORMAT

YADE_TIMEOUT_S = 1800


def periodic_job(packing: dict, stage, output, damping: float) -> dict:
    """The job of yadebridge/runner/periodic.py for ``stage`` (a demval.contract.periodic stage)."""
    lists = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in packing.items()}
    return dict(format=PERIODIC_JOB_FORMAT, output=str(output), packing=lists, damping=float(damping),
                stage=stage.to_json(), controls=stage.controls())


def cell_job(resolved, output) -> dict:
    """The job of a resolved periodic run (demval.lab.resolved_cell), its output at ``output``."""
    stage = stage_from_json(resolved.extra["periodic"]["stage"], f"{resolved.case.name}: periodic stage")
    return periodic_job(cell_packing(resolved), stage, output, resolved.extra["periodic"]["damping"])


def run_periodic_stage(packing: dict, stage, workdir, damping: float, timeout_s: float = YADE_TIMEOUT_S) -> list[dict]:
    """-> the raw records (step, trsf, hsize, stress, unbalanced, n_loaded) YADE wrote."""
    return run_periodic_job(packing, stage, workdir, damping, timeout_s)["records"]


def run_periodic_job(packing: dict, stage, workdir, damping: float, timeout_s: float = YADE_TIMEOUT_S,
                     threads: int = 1) -> dict:
    """-> the runner's output (module docstring of yadebridge/runner/periodic.py)."""
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    job_path, out_path = workdir / "periodic_job.json", workdir / "periodic_out.json"
    out_path.unlink(missing_ok=True)
    job_path.write_text(json.dumps(periodic_job(packing, stage, out_path, damping)))
    proc = subprocess.run([find_yade(), f"-j{int(threads)}", "-x", "-n", str(RUNNER_SCRIPT), str(job_path)], cwd=workdir,
                          capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL)
    if proc.returncode != 0 or not out_path.exists():
        raise RuntimeError(f"yade failed ({proc.returncode}) on {job_path}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    out = json.loads(out_path.read_text())
    for r in out["records"]:
        r["unbalanced"] = np.nan if r["unbalanced"] is None else r["unbalanced"]
    return out


def final_contacts(contacts) -> dict:
    """The runner's final contacts (yadebridge/runner/periodic.py ``final_contacts``) in the layout
    of refdem's periodic ``final/contacts``: id1, id2, kind, cell_dist, the vectors (C,3) and the
    scalars (C,); {} without contacts."""
    if not contacts or not contacts["id1"]:
        return {}
    n = len(contacts["id1"])
    out = dict(id1=np.array(contacts["id1"], np.int64), id2=np.array(contacts["id2"], np.int64),
               kind=np.full(n, "sphere_sphere"), cell_dist=np.array(contacts["cell_dist"], float).reshape(n, 3))
    for key in ("normal", "normal_force", "shear_force", "contact_point"):
        out[key] = np.array(contacts[key], float).reshape(n, 3)
    for key in ("un", "kn", "ks", "tan_phi"):
        out[key] = np.array(contacts[key], float).reshape(n)
    return out


def run_resolved_cell(resolved, out_path, *, threads: int = 1) -> Path:
    """Run the periodic stage of ``resolved`` in YADE and write ``out_path`` (job, output and log in
    ``yade/`` beside it); a failure of the run is the file's status ``failed`` with YADE's output."""
    out_path = Path(out_path)
    p = resolved.extra["periodic"]
    stage = stage_from_json(p["stage"], f"{resolved.case.name}: periodic stage")
    packing = cell_packing(resolved)
    start = time.perf_counter()
    try:
        out = run_periodic_job(packing, stage, out_path.parent / "yade", p["damping"],
                               timeout_s=resolved.case.run.timeout_s or YADE_TIMEOUT_S, threads=threads)
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        attrs = root_attrs(resolved.case, engine="yade", engine_version=yade_version(), dt=resolved.dt, steps=0,
                           wall_time_s=time.perf_counter() - start, status="failed", message=str(exc)[-2000:],
                           threads=threads, kind=resolved.case.kind, boundary="periodic", periodic_stage=stage.kind)
        return write_results(out_path, attrs, results_series([], stage, packing["radius"], resolved.dt), None, {})
    if isinstance(stage, CellPreparation):
        status, message = ("ok", "") if out["done"] else ("failed", f"the periodic compaction did not reach its goal "
                                                                    f"in max_steps = {stage.max_steps} steps")
    else:
        status, message = "ok", "" if out["done"] else f"ended at max_steps = {stage.max_steps} (note)"
    st, b = resolved.state, out["bodies"]
    mass, inertia = shape_mass_inertia(st.radius, st.half_size, resolved.materials.density[st.material])
    final = dict(bodies=dict(pos=np.array(b["pos"], float), radius=st.radius.copy(), half_size=st.half_size.copy(),
                             vel=np.array(b["vel"], float), angvel=np.array(b["angvel"], float),
                             orientation=np.array(b["orientation"], float), material=st.material.copy(),
                             blocked=st.blocked.copy(), mass=mass, inertia=inertia),
                 contacts=final_contacts(out.get("contacts")), cell=dict(hsize=np.array(out["hsize"], float), trsf=np.array(out["trsf"], float)),
                 time=np.float64(out["steps"] * resolved.dt), step=np.int64(out["steps"]), dt=np.float64(resolved.dt))
    attrs = root_attrs(resolved.case, engine="yade", engine_version=yade_version(), dt=resolved.dt,
                       steps=int(out["steps"]), wall_time_s=time.perf_counter() - start, status=status,
                       message=message, threads=threads, kind=resolved.case.kind, boundary="periodic",
                       periodic_stage=stage.kind)
    return write_results(out_path, attrs, results_series(out["records"], stage, packing["radius"], resolved.dt),
                         None, final)
