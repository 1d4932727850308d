"""Time a fixed number of steps of a job inside YADE: ``yade -j1 -x -n yade_steps.py job.json steps out.json``.

The scene and the engines are the ones of :mod:`yadebridge.runner` (same functions), minus
its recording ``PyRunner``: nothing but YADE's own engines runs in the timed loop, so the time is
YADE's single-thread step cost. ``warmup`` steps (argument 4, default 20) run first and are not
timed. Writes ``out.json`` with the wall and CPU seconds of the timed steps, the number of real
contacts before and after, and the peak resident memory of the process (``ru_maxrss``) before
the bodies were made and at the end.

Like the runner, a fixed program: every value comes from the JSON job.
"""
import json
import os
import resource
import sys
import time



def _runner_modules():
    """The runner's modules main, scene and tsc, loaded by path as its ``__main__.py`` loads them
    (YADE's Python has neither h5py nor this repository on its path)."""
    import importlib
    import importlib.util
    import types
    here = os.path.dirname(os.path.abspath(sys.argv[0]))
    directory = os.path.join(os.path.dirname(here), "yadebridge", "runner")
    spec = importlib.util.spec_from_file_location("demval_runner_entry", os.path.join(directory, "__main__.py"))
    entry = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(entry)
    package = entry.load_runner(directory).__name__
    return types.SimpleNamespace(**{name: importlib.import_module(package + "." + name)
                                    for name in ("main", "scene", "tsc")})


def max_rss_bytes():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def real_contacts(O):
    return sum(1 for i in O.interactions if i.isReal)


def main(argv):
    job_path, steps, out_path = argv[1], int(argv[2]), argv[3]
    warmup = int(argv[4]) if len(argv) > 4 else 20
    rs = _runner_modules()
    rs.main.close_remote_servers()
    job = rs.main.load_job(job_path)
    import yade.wrapper as yw
    from yade import utils
    from yade.minieigenHP import Quaternion, Vector3
    O = yw.Omega()
    O.reset()
    rss_before = max_rss_bytes()
    rs.scene.make_bodies(yw, utils, Vector3, Quaternion, job["bodies"], rs.scene.make_materials(yw, job["materials"]))
    O.engines = rs.scene.make_engines(yw, job)[:-1]      # without the recording PyRunner
    rs.scene.make_restart_contacts(yw, utils, Vector3, job["contacts"])
    O.dt = job["numerics"]["dt"]
    if job.get("lab") is not None:
        rs.tsc.LabDriver(yw, utils, job).apply_stage()
    O.run(warmup, True)
    contacts0 = real_contacts(O)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    O.run(steps, True)
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    out = {"engine": "yade", "steps": steps, "warmup": warmup, "wall_s": wall, "cpu_s": cpu,
           "bodies": len(O.bodies), "contacts_start": contacts0, "contacts_end": real_contacts(O),
           "max_rss_before_bytes": rss_before, "max_rss_bytes": max_rss_bytes(),
           "threads": int(os.environ.get("OMP_NUM_THREADS", "1"))}
    with open(out_path, "w", encoding="utf-8") as fh:
        json.dump(out, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
