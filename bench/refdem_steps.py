"""Time a fixed number of loading steps of a bench packing on refdem, in a process of its own.

    python3 -m bench.refdem_steps N STEPS CACHE_DIR OUT.json [WARMUP [LAW]]

(LAW: ``linear``, the default, ``hertz_mindlin`` or ``moment``: see :func:`bench.cases.bench_case`.)

The pipeline is the one ``demval run`` builds for the loading stage of the bench case (servo walls,
global-stiffness time step), without recorders or monitors: the timed loop is ``Simulation.run``
alone, as the YADE side times ``O.run`` alone (:mod:`bench.yade_steps`). Memory: the process's ``ru_maxrss``
before the scene is built and at the end, and (:func:`memory_of`) the bytes of the scene's arrays
plus the peak of a step's temporaries.
"""
from __future__ import annotations

import json
import resource
import sys
import time

from bench.cases import bench_case
from demval.lab import resolve_loading
from demval.runs import prepare_packing
from refdem.engines import Collider
from refdem.lab.protocol import LabRun, lab_engine, parse_lab
from refdem.run import make_simulation


def max_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def loading_simulation(n: int, cache_dir, law: str = "linear"):
    """The simulation of the loading stage of the bench case with ``n`` spheres (its stage started)."""

    case = bench_case(n, law)
    resolved = resolve_loading(case, prepare_packing(case, cache_dir, progress=False))
    spec = parse_lab(resolved.extra["lab"])
    sim = make_simulation(resolved, boundary_engines=[lab_engine(spec)])
    LabRun(sim, spec).start_stage(0)
    return sim


def real_contacts(scene) -> int:
    return int(sum(int(t.real.sum()) for t in scene.contacts.values()))


def memory_of(sim, steps: int = 3) -> tuple[int, int]:
    """Bytes of the scene's arrays (bodies, contact tables) and peak of the temporaries of a step
    (``tracemalloc``, which NumPy reports its buffers to; run after the timed loop)."""
    import tracemalloc

    import numpy as np

    scene = sim.scene
    arrays = [v for v in vars(scene.bodies).values() if isinstance(v, np.ndarray)]
    for table in scene.contacts.values():
        arrays += [table.id1, table.id2, table.real, *table.history.values()]
    resident = int(sum(a.nbytes for a in arrays))
    tracemalloc.start()
    sim.run(steps)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return resident, int(peak)


def measure(n: int, steps: int, cache_dir, warmup: int = 20, law: str = "linear") -> dict:
    from refdem.compiled import threads, use_compiled

    import numpy as np  # noqa: F401  (imported before the baseline, as YADE has its libraries loaded)
    import scipy.spatial  # noqa: F401

    rss_before = max_rss_bytes()
    sim = loading_simulation(n, cache_dir, law)
    sim.run(warmup)
    contacts0 = real_contacts(sim.scene)
    searches0 = sim.engine(Collider).verlet.n_searches
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    sim.run(steps)
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    resident, transient = memory_of(sim)
    return {"engine": "refdem", "steps": steps, "state_bytes": resident, "step_peak_bytes": transient, "warmup": warmup, "wall_s": wall, "cpu_s": cpu,
            "bodies": len(sim.scene.bodies),
            "kernels": "compiled" if use_compiled() else "numpy", "threads": threads(), "contacts_start": contacts0,
            "contacts_end": real_contacts(sim.scene),
            "searches": sim.engine(Collider).verlet.n_searches - searches0,
            "max_rss_before_bytes": rss_before, "max_rss_bytes": max_rss_bytes()}


def main(argv) -> int:
    n, steps, cache_dir, out = int(argv[1]), int(argv[2]), argv[3], argv[4]
    warmup = int(argv[5]) if len(argv) > 5 else 20
    law = argv[6] if len(argv) > 6 else "linear"
    with open(out, "w", encoding="utf-8") as fh:
        json.dump(measure(n, steps, cache_dir, warmup, law), fh)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
