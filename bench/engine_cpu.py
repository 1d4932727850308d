"""CPU µs per step of a case's refdem run, per engine of the step, in-process.

    python -m bench.engine_cpu CASE [OUT]

Resolves CASE (its packing prepared into, or reused from, OUT: default a new temporary folder), then
runs it (`refdem.run.run_resolved`) with each engine of every step timed by ``time.process_time``;
prints the steps, the whole run's CPU per step, then the stepping loop's alone (``Protocol.advance``,
what ``wall_time_s`` times: without the set-up and the loading of the compiled loops before it,
:meth:`refdem.runner.Protocol.warm_up`) and each engine's within it (the rest is the run loop:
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
from refdem import engines, run, runner
from refdem.run import run_resolved


def main(argv) -> int:
    given = case_and_folder(argv, __doc__)
    if given is None:
        return 2
    case, out = given
    resolved = resolve_case(case, out, progress=False)
    spent = collections.defaultdict(float)
    steps = [0]
    loop = {}

    def timed_step(self) -> None:
        scene, clock = self.scene, time.process_time
        for engine in self.engines:
            t = clock()
            engine(scene)
            spent[type(engine).__name__] += clock() - t
        scene.time += scene.dt
        scene.step += 1
        steps[0] += 1

    def timed_protocol(resolved_run, protocol_of=run.protocol_of):
        protocol = protocol_of(resolved_run)
        advance = protocol.advance

        def timed_advance(the_runner) -> runner.Outcome:
            spent.clear()  # the steps before the loop (the warm-up's copy) are not the loop's
            loop["first_step"] = steps[0]
            t = time.process_time()
            try:
                return advance(the_runner)
            finally:
                loop["cpu"] = time.process_time() - t

        protocol.advance = timed_advance
        return protocol

    engines.Simulation.step = timed_step
    run.protocol_of = timed_protocol
    t = time.process_time()
    run_resolved(resolved, Path(tempfile.mkdtemp()) / "ref.h5", progress=False)
    total, n = time.process_time() - t, steps[0]
    m = n - loop["first_step"]
    parts = ", ".join(f"{name} {1e6 * s / m:.1f}" for name, s in sorted(spent.items(), key=lambda x: -x[1]))
    print(f"{case.name}: {m} steps, whole run {1e6 * total / m:.1f} µs per step; the loop {1e6 * loop['cpu'] / m:.1f}: "
          f"{parts}; rest {1e6 * (loop['cpu'] - sum(spent.values())) / m:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
