"""A/B of refdem's per-step cost on the small bench scenes, two source trees in one run.

    python scripts/small_scene_ab.py TREE_A,TREE_B [SCENES] [SIZES]

(e.g. ``git worktree add /tmp/a main`` for the tree before a change). For each scene of
:mod:`bench.small_scenes` (default: all) and size (default 1,100), each tree runs in a process of
its own (its packages first on the path): the scene's case, 50 steps, then ``time.process_time()``
around 2000 steps; three rounds alternating the trees, the minimum per tree is printed in µs per
step. Alternating and taking the minimum is what makes two trees comparable on a shared machine.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile

CHILD = r'''
import sys, time
from pathlib import Path
from bench.small_scenes import resolved_case, write_case
from refdem.run import make_simulation
scene, n, work = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3])
sim = make_simulation(resolved_case(write_case(scene, n, work)))
sim.run(50)
t = time.process_time()
sim.run(2000)
print(1e6 * (time.process_time() - t) / 2000)
'''


def main(argv) -> int:
    trees = argv[1].split(",")
    scenes = argv[2].split(",") if len(argv) > 2 else ["free", "walls", "rotated", "moment", "blocked"]
    sizes = [int(x) for x in argv[3].split(",")] if len(argv) > 3 else [1, 100]
    with tempfile.TemporaryDirectory() as work:
        for scene in scenes:
            for n in sizes:
                best = {}
                for _ in range(3):
                    for tree in trees:
                        out = subprocess.run([sys.executable, "-c", CHILD, scene, str(n), work], cwd=tree,
                                             env={"PYTHONPATH": tree, "PATH": "/usr/bin:/bin"},
                                             capture_output=True, text=True, check=True)
                        best[tree] = min(best.get(tree, float("inf")), float(out.stdout.split()[-1]))
                print(scene, n, " ".join(f"{tree}={best[tree]:.0f}" for tree in trees), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
