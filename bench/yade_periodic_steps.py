"""Time a fixed number of steps of a periodic job inside YADE:
``yade -j1 -x -n yade_periodic_steps.py job.json steps out.json [warmup]``.

The scene and the engines are those of yadebridge/runner/periodic.py (``build_scene``, the same
function the runner uses); YADE's engines alone run in the timed ``O.run(steps, True)`` (no
per-step Python). ``warmup`` steps (default 20) run first, untimed. Writes the wall and CPU
seconds and the real contacts. A fixed program: every value comes from the JSON job.
"""
import importlib
import importlib.util
import json
import os
import sys
import time


def _runner_periodic():
    here = os.path.dirname(os.path.abspath(sys.argv[0]))
    directory = os.path.join(os.path.dirname(here), "yadebridge", "runner")
    spec = importlib.util.spec_from_file_location("demval_runner_entry", os.path.join(directory, "__main__.py"))
    entry = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(entry)
    return importlib.import_module(entry.load_runner(directory).__name__ + ".periodic")


def main(argv):
    job_path, steps, out_path = argv[1], int(argv[2]), argv[3]
    warmup = int(argv[4]) if len(argv) > 4 else 20
    periodic = _runner_periodic()
    with open(job_path, encoding="utf-8") as fh:
        job = periodic.validate_periodic_job(json.load(fh), job_path)
    import yade.wrapper as yw
    from yade import utils
    from yade.minieigenHP import Matrix3, Vector3
    O = yw.Omega()
    periodic.build_scene(yw, utils, Vector3, Matrix3, job)
    O.run(warmup, True)
    contacts0 = sum(1 for i in O.interactions if i.isReal)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    O.run(steps, True)
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    with open(out_path, "w", encoding="utf-8") as fh:
        json.dump({"engine": "yade", "steps": steps, "warmup": warmup, "wall_s": wall, "cpu_s": cpu,
                   "bodies": len(O.bodies), "contacts_start": contacts0,
                   "contacts_end": sum(1 for i in O.interactions if i.isReal)}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
