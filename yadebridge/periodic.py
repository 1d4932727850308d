"""Run one periodic protocol stage in ``yade -j1`` (yadebridge/runner/periodic.py) from the host.

:func:`run_periodic_stage` writes the job (numbers only), runs the fixed runner and returns its
raw records; refdem.periodic.lab.stage_records makes the laboratory records of either engine.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

from yadebridge.process import RUNNER_SCRIPT, find_yade
from yadebridge.runner.periodic import PERIODIC_JOB_FORMAT

YADE_TIMEOUT_S = 1800


def periodic_job(packing: dict, stage, output, damping: float) -> dict:
    """The job of yadebridge/runner/periodic.py for ``stage`` (a demval.contract.periodic stage)."""
    lists = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in packing.items()}
    return dict(format=PERIODIC_JOB_FORMAT, output=str(output), packing=lists, damping=float(damping),
                stage=stage.to_json(), controls=stage.controls())


def run_periodic_stage(packing: dict, stage, workdir, damping: float, timeout_s: float = YADE_TIMEOUT_S) -> list[dict]:
    """-> the raw records (step, trsf, hsize, stress, unbalanced, n_loaded) YADE wrote."""
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    job_path, out_path = workdir / "periodic_job.json", workdir / "periodic_out.json"
    out_path.unlink(missing_ok=True)
    job_path.write_text(json.dumps(periodic_job(packing, stage, out_path, damping)))
    proc = subprocess.run([find_yade(), "-j1", "-x", "-n", str(RUNNER_SCRIPT), str(job_path)], cwd=workdir,
                          capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL)
    if proc.returncode != 0 or not out_path.exists():
        raise RuntimeError(f"yade failed ({proc.returncode}) on {job_path}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    raws = json.loads(out_path.read_text())["records"]
    for r in raws:
        r["unbalanced"] = np.nan if r["unbalanced"] is None else r["unbalanced"]
    return raws
