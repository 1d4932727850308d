"""CPU µs per step of a case's refdem run, per engine of the step, in-process.

    python -m bench.engine_cpu CASE [OUT]

Resolves CASE (its packing prepared into, or reused from, OUT: default a new temporary folder), then
runs it (`refdem.run.run_resolved`) with each engine of every step timed by ``time.process_time``;
prints the steps, the whole run's CPU per step and each engine's (the rest is the run loop:
records, monitors, stop rules). The timing adds ≈ 0.5 µs per engine and step. Comparing two trees:
run it with each tree first on ``PYTHONPATH``, from a folder that is not a source tree.
"""
from __future__ import annotations

import collections
import sys
import tempfile
import time
from pathlib import Path

from demval.runs import resolve_case
from bench.lab_cpu import case_and_folder
from refdem import engines
from refdem.run import run_resolved


def main(argv) -> int:
    given = case_and_folder(argv, __doc__)
    if given is None:
        return 2
    case, out = given
    resolved = resolve_case(case, out, progress=False)
    spent = collections.defaultdict(float)
    steps = [0]

    def timed_step(self) -> None:
        scene, clock = self.scene, time.process_time
        for engine in self.engines:
            t = clock()
            engine(scene)
            spent[type(engine).__name__] += clock() - t
        scene.time += scene.dt
        scene.step += 1
        steps[0] += 1

    engines.Simulation.step = timed_step
    t = time.process_time()
    run_resolved(resolved, Path(tempfile.mkdtemp()) / "ref.h5", progress=False)
    total, n = time.process_time() - t, steps[0]
    parts = ", ".join(f"{name} {1e6 * s / n:.1f}" for name, s in sorted(spent.items(), key=lambda x: -x[1]))
    print(f"{case.name}: {n} steps, {1e6 * total / n:.1f} µs per step; {parts}; "
          f"rest {1e6 * (total - sum(spent.values())) / n:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
