"""A/B of refdem's loading step on one packing file of the bench, two or more source trees in one run.

    python scripts/law_step_ab.py TREE_A,TREE_B LAW N PACKING [STEPS [ROUNDS]]

LAW and N name the bench case (:func:`bench.cases.bench_case` of this tree: ``linear``,
``hertz_mindlin`` or ``moment``), PACKING its packing file (``bench.threads`` / ``demval bench``
leave it in their cache). Each tree runs in a process of its own (its packages first on the path,
compiled kernels, ``REFDEM_THREADS`` as in this environment, default 1): the loading stage started
from PACKING, 20 steps, then ``time.process_time()`` and the wall time around STEPS steps
(default 100), as :mod:`bench.refdem_steps` times them; ROUNDS rounds (default 3) alternating the
trees; the minimum per tree is printed in ms per step. Run from a folder that is not a source tree.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.cases import LAW_CASES, PREP_MAX_STEPS, PREP_UNBALANCED  # noqa: E402

CHILD = r'''
import json, sys, time
from demval.case import load_case
from demval.lab import resolve_loading
from refdem.lab.protocol import LabRun, lab_engine, parse_lab
from refdem.run import make_simulation
name, overrides, packing, steps = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3], int(sys.argv[4])
resolved = resolve_loading(load_case(name, overrides), packing)
spec = parse_lab(resolved.extra["lab"])
sim = make_simulation(resolved, boundary_engines=[lab_engine(spec)])
LabRun(sim, spec).start_stage(0)
sim.run(20)
wall, cpu = time.perf_counter(), time.process_time()
sim.run(steps)
print(1e3 * (time.process_time() - cpu) / steps, 1e3 * (time.perf_counter() - wall) / steps)
'''


def case_overrides(law: str, n: int) -> tuple[str, list]:
    """The bundled case and the overrides of :func:`bench.cases.bench_case` (this tree's)."""
    name, count, box = LAW_CASES[law]
    side = box * (n / count) ** (1.0 / 3.0)
    return name, [f"sample.count={n}", f"sample.box=[{side},{side},{side}]",
                  f"stages.0.stop.unbalanced={PREP_UNBALANCED}", f"stages.0.stop.max_steps={PREP_MAX_STEPS}"]


def main(argv) -> int:
    if len(argv) < 5:
        print(__doc__, file=sys.stderr)
        return 2
    trees, law, n, packing = argv[1].split(","), argv[2], int(argv[3]), argv[4]
    steps = int(argv[5]) if len(argv) > 5 else 100
    rounds = int(argv[6]) if len(argv) > 6 else 3
    name, overrides = case_overrides(law, n)
    best = {}
    for _ in range(rounds):
        for tree in trees:
            env = {"PYTHONPATH": tree, "PATH": "/usr/bin:/bin", "REFDEM_KERNELS": "compiled",
                   "REFDEM_THREADS": os.environ.get("REFDEM_THREADS", "1")}
            out = subprocess.run([sys.executable, "-c", CHILD, name, json.dumps(overrides), packing, str(steps)],
                                 cwd=tree, env=env, capture_output=True, text=True, check=True)
            cpu, wall = map(float, out.stdout.split()[-2:])
            old = best.get(tree, (float("inf"), float("inf")))
            best[tree] = (min(old[0], cpu), min(old[1], wall))
    for tree, (cpu, wall) in best.items():
        print(f"{law} N = {n} {tree}: CPU {cpu:.3f} ms per step, wall {wall:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
