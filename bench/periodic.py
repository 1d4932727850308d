"""refdem beside ``yade -j1`` in the periodic cell, in one run:

    .venv/bin/python -m bench.periodic [--copies 2 2 5] [--steps 200] [--kernels numpy compiled] [--profile]

The scene: the shipped 200-sphere periodic packing (tests/data/periodic_packing_200.h5) tiled
``copies`` times along the cell's axes (2 x 2 x 5 = 4000 spheres; a tiling of a periodic packing
is a periodic packing, so this is a dense random packing at 50 kPa without a new preparation), in
the periodic triaxial of refdem.periodic.protocol (strain rate 1/s, 50 kPa). ``warmup`` steps,
then ``steps`` timed steps on each engine: refdem.periodic in this process, once per ``kernels``
choice (``numpy``: the reference functors; ``compiled``: refdem.compiled.periodic_contacts, on
``REFDEM_THREADS`` threads), YADE with bench/yade_periodic_steps.py (the runner's own scene). Prints
wall and CPU ms/step of each and the ratios yade / refdem (> 1: refdem faster; the CPU time of
refdem sums its threads); ``--profile`` adds refdem's
cProfile top entries (of the last kernel choice).
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from refdem import compiled
from refdem.periodic import lab
from demval.contract.periodic import PeriodicTriaxial
from refdem.periodic.run import PeriodicRun
from yadebridge.periodic import periodic_job
from yadebridge.process import find_yade

ROOT = Path(__file__).resolve().parent.parent
PACKING = ROOT / "tests" / "data" / "periodic_packing_200.h5"
YADE_SCRIPT = ROOT / "bench" / "yade_periodic_steps.py"
DAMPING = 0.2


def tiled(packing: dict, copies) -> dict:
    """``packing`` repeated copies[i] times along each cell vector (positions + H c, c integer)."""
    h = np.asarray(packing["hsize"], float)
    shifts = np.array([[i, j, k] for i in range(copies[0]) for j in range(copies[1]) for k in range(copies[2])], float)
    offsets = shifts @ h.T
    n = len(packing["radius"])
    out = dict(packing)
    out["pos"] = (np.asarray(packing["pos"])[None, :, :] + offsets[:, None, :]).reshape(-1, 3)
    for key in ("vel", "angvel"):
        out[key] = np.tile(np.asarray(packing[key]), (len(shifts), 1))
    out["radius"] = np.tile(np.asarray(packing["radius"]), len(shifts))
    out["hsize"] = h * np.asarray(copies, float)[None, :]
    assert len(out["radius"]) == n * len(shifts)
    return out


def stage() -> PeriodicTriaxial:
    return PeriodicTriaxial(confining_stress=5e4, axial_strain=0.2, strain_rate=1.0, record_every=10**9)


def time_refdem(packing, steps, warmup, profile=False, kernels="numpy"):
    scene = lab.packing_scene(packing, damping=DAMPING)
    run = PeriodicRun(scene, skin=0.1 * float(np.min(packing["radius"])), controller=lab.controller_of(stage().controls()),
                      kernels=kernels)
    run.run(warmup)
    contacts = len(scene.contacts["sphere_sphere"].real_ids())
    profiler = cProfile.Profile() if profile else None
    t, t_cpu = time.perf_counter(), time.process_time()
    if profiler:
        profiler.enable()
    run.run(steps)
    if profiler:
        profiler.disable()
    wall, cpu = time.perf_counter() - t, time.process_time() - t_cpu
    text = ""
    if profiler:
        s = io.StringIO()
        pstats.Stats(profiler, stream=s).sort_stats("cumulative").print_stats(25)
        text = s.getvalue()
    return dict(wall_s=wall, cpu_s=cpu, contacts_start=contacts), text


def time_yade(packing, steps, warmup, work: Path):
    job_path, out_path = work / "job.json", work / "out.json"
    job_path.write_text(json.dumps(periodic_job(packing, stage(), work / "unused.json", DAMPING)))
    subprocess.run([find_yade(), "-j1", "-x", "-n", str(YADE_SCRIPT), str(job_path), str(steps), str(out_path),
                    str(warmup)], check=True, capture_output=True, text=True, stdin=subprocess.DEVNULL, cwd=work)
    return json.loads(out_path.read_text())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, nargs=3, default=[2, 2, 5])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--kernels", nargs="+", choices=("numpy", "compiled"), default=["numpy", "compiled"])
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args(argv)
    packing = tiled(lab.load_packing(PACKING), args.copies)
    with tempfile.TemporaryDirectory() as tmp:
        yade = time_yade(packing, args.steps, args.warmup, Path(tmp))
    ms_y, cpu_y = (1e3 * yade[key] / args.steps for key in ("wall_s", "cpu_s"))
    print(f"{len(packing['radius'])} spheres, {yade['contacts_start']} contacts (yade) after {args.warmup} steps; "
          f"{args.steps} timed steps; REFDEM_THREADS={compiled.threads()}")
    print(f"yade -j1: {ms_y:.2f} ms/step wall, {cpu_y:.2f} CPU")
    profile = ""
    for kernels in args.kernels:
        ref, profile = time_refdem(packing, args.steps, args.warmup, args.profile, kernels)
        ms_r, cpu_r = (1e3 * ref[key] / args.steps for key in ("wall_s", "cpu_s"))
        print(f"refdem.periodic ({kernels}): {ms_r:.2f} ms/step wall, {cpu_r:.2f} CPU, {ref['contacts_start']} contacts; "
              f"ratio yade/refdem {ms_y / ms_r:.2f} wall, {cpu_y / cpu_r:.2f} CPU (CPU sums the threads)")
    if profile:
        print(profile)


if __name__ == "__main__":
    main()
