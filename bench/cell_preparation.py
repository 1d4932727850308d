"""Periodic preparations against the number of spheres: do they finish, in how many steps?

    .venv/bin/python -m bench.cell_preparation [--sizes 100 200 400] [--seeds 1 2] [--glob-update 1]

refdem.periodic.lab.prepare of demval.contract.periodic.CellPreparation(count=N, radius 5 mm +- 20 %,
50 kPa, friction 30 deg after the frictionless compaction, seed, glob_update) with E = 1e8 Pa,
Ks/Kn = 0.5 (the material of bench/wall_effect.py). One line per preparation: steps, porosity,
coordination, wall time, or that the compaction did not finish in max_steps (docs/periodic.md §12).
"""
from __future__ import annotations

import argparse
import time

from bench.wall_effect import FRICTION_DEG, MATERIAL, STRESS
from demval.contract.periodic import CellPreparation
from demval.sample import cell_cloud
from refdem.periodic import lab


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 200, 400])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--glob-update", type=int, default=CellPreparation.glob_update)
    args = ap.parse_args(argv)
    print("| N | seed | glob_update | steps | porosity | coordination | time [s] |\n|---|---|---|---|---|---|---|")
    for n in args.sizes:
        for seed in args.seeds:
            prep = CellPreparation(count=n, radius=0.005, stress=STRESS, radius_spread=0.2, seed=seed,
                                   friction_deg=FRICTION_DEG, glob_update=args.glob_update)
            start = time.perf_counter()
            try:
                _, records = lab.prepare(prep, MATERIAL, cell_cloud(prep))
            except RuntimeError as exc:   # the compaction did not finish: reported, not hidden
                print(f"| {n} | {seed} | {args.glob_update} | {exc} | | | {time.perf_counter() - start:.0f} |", flush=True)
                continue
            last = lab.stage_records(records[-1:], prep, dict(radius=cell_cloud(prep)["radius"]))[0]
            print(f"| {n} | {seed} | {args.glob_update} | {last['step']} | {last['porosity']:.4f} | "
                  f"{last['coordination']:.2f} | {time.perf_counter() - start:.0f} |", flush=True)


if __name__ == "__main__":
    main()
