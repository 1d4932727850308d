"""A/B of whole `demval run CASE` processes, two source trees and YADE, alternated on a shared machine.

    python scripts/case_cpu_ab.py TREE_A,TREE_B CASE[,CASE...] [ROUNDS] [WORK]

For each tree (its packages first on ``PYTHONPATH``, run from WORK, which is not a source tree) the
packing of each laboratory case is prepared once into ``WORK/pack-<i>`` (its key holds the engines'
source fingerprint, so each tree needs its own). Then, ROUNDS times (default 2), case by case:
``demval run CASE --engine ref`` of each tree and ``demval run CASE --engine yade`` (with the last
tree's code: the bridge), each in a fresh output folder holding a copy of that tree's packing, as
the report caches it. Printed per run: the process CPU (user + system, ``resource.getrusage`` of
the child) and ``wall_time_s`` of the results file (the stepping loop); the minimum over the rounds
is what compares (CPU time is what a loaded machine disturbs least).
"""
from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def run_case(tree: str, case: str, engine: str, out: Path) -> tuple[float, float]:
    """(process CPU s, wall_time_s of the results file) of one ``demval run``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    env = {**os.environ, "PYTHONPATH": tree}
    subprocess.run([sys.executable, "-m", "demval.cli", "run", case, "--engine", engine, "--out", str(out), "--quiet"],
                   env=env, cwd=out.parent, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    import h5py

    with h5py.File(out / case / f"{engine}.h5", "r") as f:
        return cpu, float(f.attrs["wall_time_s"])


def main(argv) -> int:
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    trees = [str(Path(t).resolve()) for t in argv[1].split(",")]
    cases = argv[2].split(",")
    rounds = int(argv[3]) if len(argv) > 3 else 2
    work = Path(argv[4]) if len(argv) > 4 else Path(tempfile.mkdtemp(prefix="case-ab-"))
    work.mkdir(parents=True, exist_ok=True)
    for i, tree in enumerate(trees):
        for case in cases:
            if not (work / f"pack-{i}" / case).is_dir():
                run_case(tree, case, "ref", work / f"pack-{i}")
    best: dict = {}
    for r in range(rounds):
        for case in cases:
            runs = [(i, tree, "ref") for i, tree in enumerate(trees)] + [(len(trees) - 1, trees[-1], "yade")]
            for i, tree, engine in runs:
                out = work / f"r{r}-{i}-{engine}-{case}"
                shutil.rmtree(out, ignore_errors=True)
                (out / case).mkdir(parents=True)
                for packing in (work / f"pack-{i}" / case).glob("packing-*"):
                    shutil.copy(packing, out / case)
                cpu, wall = run_case(tree, case, engine, out)
                label = "yade" if engine == "yade" else tree
                key = (case, label)
                best[key] = tuple(min(a, b) for a, b in zip(best.get(key, (cpu, wall)), (cpu, wall)))
                print(f"round {r + 1} {case} {label}: CPU {cpu:.2f} s, wall_time_s {wall:.2f}, "
                      f"load {os.getloadavg()[0]:.1f}", flush=True)
    for (case, label), (cpu, wall) in sorted(best.items()):
        print(f"min {case} {label}: CPU {cpu:.2f} s, wall_time_s {wall:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
