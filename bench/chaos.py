"""How fast a tiny perturbation grows in a granular sample, on YADE alone (docs/yade-formulas.md §10).

From the shipped 120-sphere triaxial packing of the ``ci`` subset (the ``triaxial-window`` entry of
:data:`validation.baseline.SUBSETS`), the loading stage of ``triaxial-small`` (strain rate 0.1 1/s,
10 kPa confinement, friction 30 deg) runs twice on ``yade -j1``: as it is, and with the x velocity
of the first sphere changed by ``--delta`` m/s. Both runs are otherwise the same job, so the only
difference is the perturbation. Printed: the largest |q' - q| / max|q| up to each of a few axial
strains, and the first strain where it exceeds 1e-8, 1e-6, 1e-3 and 1e-2.

    .venv/bin/python bench/chaos.py [--strain 0.01] [--delta 1e-12] [--out DIR]
"""
from __future__ import annotations

import argparse
import copy
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
THRESHOLDS = (1e-8, 1e-6, 1e-3, 1e-2)


def loading_job(strain: float, workdir: Path) -> dict:
    """The YADE job of the triaxial window's loading stage, run to ``strain``, recorded every 10 steps."""
    from demval.case import load_case
    from demval.lab import resolve_loading
    from validation.baseline import SUBSETS
    from yadebridge.bridge import job_from_resolved

    entry = next(e for e in SUBSETS["ci"] if e.label == "triaxial-window")
    overrides = [o for o in entry.overrides if not o.startswith("stages[1].stop.axial_strain")]
    case = load_case(entry.case, [*overrides, f"stages[1].stop.axial_strain={strain}"])
    return job_from_resolved(resolve_loading(case, entry.packing_file()), workdir)


def run(job: dict, workdir: Path) -> dict:
    from yadebridge.job import write_job
    from yadebridge.process import run_yade_job

    workdir.mkdir(parents=True, exist_ok=True)
    job = dict(job, output_dir=str(workdir.resolve()))
    done = run_yade_job(write_job(job, workdir / "job.json"), workdir, timeout_s=1800, progress=False)
    if done.status != "ok":
        raise RuntimeError(f"{workdir}: yade run {done.status}: {done.message}")
    return done.records


def divergence(base: dict, other: dict) -> tuple[np.ndarray, np.ndarray]:
    """Axial strain of each record and max |q' - q| / max |q| up to it."""
    n = min(len(base["q"]), len(other["q"]))
    strain, q, q2 = base["strain_axial"][:n], base["q"][:n], other["q"][:n]
    return strain, np.maximum.accumulate(np.abs(q2 - q)) / np.max(np.abs(q))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--strain", type=float, default=0.01, help="axial strain to load to")
    parser.add_argument("--delta", type=float, default=1e-12, help="velocity change of one sphere [m/s]")
    parser.add_argument("--out", type=Path, default=None, help="work directory (default: a temporary one)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        job = loading_job(args.strain, out)
        perturbed = copy.deepcopy(job)
        first = next(k for k, b in enumerate(job["bodies"]) if b["shape"] == "sphere")
        perturbed["bodies"][first]["velocity"][0] += args.delta
        strain, rel = divergence(run(job, out / "as-is"), run(perturbed, out / "perturbed"))
    print(f"YADE -j1, 120 spheres, one sphere's velocity changed by {args.delta:g} m/s")
    print("| axial strain up to | max |q' - q| / max |q| |\n|---|---|")
    for s in (0.0005, 0.001, 0.002, 0.004, 0.006, 0.008, 0.01, 0.015, 0.02, 0.03, 0.05):
        if s <= strain[-1] + 1e-12:
            print(f"| {100 * s:.2f} % | {rel[strain <= s + 1e-12][-1]:.1e} |")
    for t in THRESHOLDS:
        above = np.flatnonzero(rel > t)
        where = f"{100 * strain[above[0]]:.3f} %" if len(above) else "never"
        print(f"first above {t:g}: {where}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
