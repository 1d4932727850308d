"""The wall effect, measured on refdem: wall-bounded against periodic triaxial samples of N spheres.

    .venv/bin/python -m bench.wall_effect [--sizes 100 200 400] [--seeds 1] [--out out/wall_effect]

Same material (E = 1e8 Pa, Ks/Kn = 0.5, friction 30 deg, radii 5 mm +- 20 %), same confining
stress (50 kPa), frictionless isotropic compaction, then drained triaxial loading along y at the
strain rate 0.1 1/s to 5 % axial strain, damping 0.2:

* walls: the bundled case ``triaxial-small`` through the normal API (``demval run --engine ref``
  with ``--set`` overrides: count, box scaled to keep the cloud's solid fraction, material, stresses,
  seed);
* periodic: demval.contract.periodic ``CellPreparation`` then ``PeriodicTriaxial`` (refdem.periodic.lab).

Both curves go through validation.metrics.lab_curve_metrics (E = E_initial, nu = poisson,
phi_peak, phi_residual); porosity is the sample's at the start of loading. Prints a Markdown
table (docs/periodic.md §9) and writes it with the raw rows (JSON) to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from demval.results import read_results
from demval.sample import cell_cloud
from refdem.periodic import lab
from demval.contract.periodic import CellPreparation, PeriodicTriaxial
from demval.lab import CELL_GLOB_UPDATE  # the bundled periodic cases' refresh: every step
from validation.metrics import lab_curve_metrics, loading_records

MATERIAL = dict(young=1e8, ks_ratio=0.5, density=2600.0)
FRICTION_DEG, STRESS, STRAIN_RATE, AXIAL_STRAIN, DAMPING = 30.0, 5e4, 0.1, 0.05, 0.2
#: triaxial-small's box for 200 spheres, scaled by (N/200)^(1/3)
BOX_200 = 0.08
METRICS = ("porosity", "E_initial", "poisson", "phi_peak", "phi_residual")


def wall_row(n: int, seed: int, out: Path) -> dict:
    side = BOX_200 * (n / 200.0) ** (1.0 / 3.0)
    sets = [f"seed={seed}", f"sample.count={n}", f"sample.box=[{side},{side},{side}]",
            f"materials.sand.young={MATERIAL['young']}", f"materials.sand.stiffness_ratio={MATERIAL['ks_ratio']}",
            f"materials.wall.young={MATERIAL['young']}", f"materials.wall.stiffness_ratio={MATERIAL['ks_ratio']}",
            f"numerics.damping={DAMPING}", f"stages[1].stop.axial_strain={AXIAL_STRAIN}",
            f"stages[1].y={{strain_rate = {STRAIN_RATE}}}", f"stages[1].friction_deg={FRICTION_DEG}"]
    sets += [f"stages[{k}].{axis}.stress={STRESS}" for k in (0, 1) for axis in ("x", "z")] + [f"stages[0].y.stress={STRESS}"]
    run_dir = out / f"walls-{n}-{seed}"
    cmd = [str(Path(sys.executable).with_name("demval")), "run", "triaxial-small", "--engine", "ref", "--quiet",
           "--out", str(run_dir)] + [a for s in sets for a in ("--set", s)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    (path,) = sorted(run_dir.rglob("*.h5"))[-1:]
    s = loading_records(read_results(path).series)
    s3 = 0.5 * (s["stress_xx"] + s["stress_zz"])
    m = lab_curve_metrics(s["strain_axial"], s["q"], s["strain_vol"], s["strain_lateral"], s["stress_yy"], s3)
    return dict(boundary="walls", n=n, seed=seed, porosity=float(s["porosity"].iloc[0]), **m)


def periodic_row(n: int, seed: int) -> dict:
    prep = CellPreparation(count=n, radius=0.005, stress=STRESS, radius_spread=0.2, seed=seed, friction_deg=FRICTION_DEG)
    packing, _ = lab.prepare(prep, MATERIAL, cell_cloud(prep))
    every = max(1, int(AXIAL_STRAIN / STRAIN_RATE / packing["dt"] / 200))
    stage = PeriodicTriaxial(confining_stress=STRESS, axial_strain=AXIAL_STRAIN, strain_rate=STRAIN_RATE,
                             record_every=every, glob_update=CELL_GLOB_UPDATE)
    recs = lab.run_stage(packing, stage, damping=DAMPING)
    col = {k: np.array([r[k] for r in recs]) for k in recs[0]}
    s3 = 0.5 * (col["stress_xx"] + col["stress_zz"])
    m = lab_curve_metrics(col["strain_axial"], col["q"], col["strain_vol"], col["strain_lateral"], col["stress_yy"], s3)
    return dict(boundary="periodic", n=n, seed=seed, porosity=float(col["porosity"][0]), **m)


def table(rows) -> str:
    lines = ["| boundary | N | seed | porosity | E [MPa] | ν | φ peak [°] | φ residual [°] |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['boundary']} | {r['n']} | {r['seed']} | {r['porosity']:.4f} | {r['E_initial'] / 1e6:.1f} | "
                     f"{r['poisson']:.3f} | {r['phi_peak']:.1f} | {r['phi_residual']:.1f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 200, 400])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--boundaries", nargs="+", default=["periodic", "walls"], choices=["periodic", "walls"])
    ap.add_argument("--out", type=Path, default=Path("out/wall_effect"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in args.sizes:
        for seed in args.seeds:
            for boundary in args.boundaries:
                try:
                    row = periodic_row(n, seed) if boundary == "periodic" else wall_row(n, seed, args.out)
                except (RuntimeError, subprocess.CalledProcessError) as exc:   # reported, not hidden
                    row = dict(boundary=boundary, n=n, seed=seed, failed=str(exc).splitlines()[0],
                               **{k: float("nan") for k in METRICS})
                rows.append(row)
                print(json.dumps(row), flush=True)
    (args.out / "rows.json").write_text(json.dumps(rows, indent=1))
    text = table(rows)
    (args.out / "table.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
