"""Peak deviator stress of a small triaxial test against rolling stiffness and rolling strength.

The trends of the seed paper's Fig. 9-10 (peak q grows with alpha_kr and with eta_roll), on both
engines, over a few seeds of the 200-sphere ``triaxial-small`` case with a rolling block on the
sand (incremental form). Each seed's packing is prepared once on refdem, with the first
variant's rolling block, and every variant of that seed is loaded from that very packing on both
engines (a paired design: packings of different seeds differ in peak q by far more than the
variants do). The packing's contacts get the variant's rotational stiffnesses and caps
(:func:`demval.lab.refit_moment_contacts`, what YADE's Ip2 computes when the job creates them)::

    PYTHONPATH=. python3 scripts/rolling_triaxial_trend.py --seeds 1 2 3 --strain 0.02 --out /tmp/trend

The peak comes at 0.9-1.3 % axial strain, so 2 % suffices; that costs ~3 min of CPU per seed
(three variants, both engines: ~1 min refdem and ~20 s YADE per variant, plus the packings).
Measured (seeds 1-5, strain 0.02), peak q mean +- sd over seeds [kPa], refdem / YADE:
alpha_kr 0.5, eta 0.1: 41.55 +- 5.04 / 41.54 +- 4.98; alpha_kr 2.0: 43.38 +- 5.11 / 43.05 +- 5.04;
eta 0.4: 68.72 +- 8.27 / 68.78 +- 8.28. Per seed, alpha_kr 0.5 -> 2 raises it 2-6 % and eta
0.1 -> 0.4 by 58-76 %, on every seed and both engines.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from demval.case import Case, load_case
from demval.engines import run_engine
from demval.lab import refit_moment_contacts, resolve_loading
from demval.runs import prepare_packing
from demval.results import read_results

VARIANTS = {  # label -> rolling block on the sand
    "alpha_kr=0.5, eta_roll=0.1": dict(alpha_kr=0.5, eta_roll=0.1),
    "alpha_kr=2.0, eta_roll=0.1": dict(alpha_kr=2.0, eta_roll=0.1),
    "alpha_kr=0.5, eta_roll=0.4": dict(alpha_kr=0.5, eta_roll=0.4),
}


def variant_case(seed: int, rolling: dict, strain: float) -> Case:
    d = load_case("triaxial-small").to_dict()
    d["name"] = f"triaxial-rolling-s{seed}-a{rolling['alpha_kr']}-e{rolling['eta_roll']}"
    d["seed"] = seed
    d["materials"]["sand"]["rolling"] = dict(rolling, form="incremental")
    d["stages"][-1]["stop"]["axial_strain"] = strain
    return Case.from_dict(d)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--strain", type=float, default=0.02)
    p.add_argument("--engines", nargs="+", default=["ref", "yade"])
    p.add_argument("--out", type=Path, default=Path("/tmp/rolling-trend"))
    p.add_argument("--variants", type=int, nargs="+", default=list(range(len(VARIANTS))),
                   help="indices of the variants to run (default: all)")
    args = p.parse_args()
    rows = []
    labels = list(VARIANTS)
    for seed in args.seeds:
        packing = prepare_packing(variant_case(seed, VARIANTS[labels[0]], args.strain), args.out, progress=False)
        for label in (labels[k] for k in args.variants):
            case = variant_case(seed, VARIANTS[label], args.strain)
            resolved = resolve_loading(case, packing)
            refit_moment_contacts(resolved)
            for engine in args.engines:
                res = read_results(run_engine(engine, resolved, args.out, progress=False))
                q = res.series["q"].to_numpy()
                rows.append(dict(seed=seed, variant=label, engine=engine, status=res.status, peak_q=float(np.nanmax(q))))
                print(json.dumps(rows[-1]), flush=True)
    (args.out / "trend.json").write_text(json.dumps(rows, indent=1))
    print_table(rows, args.engines)


def print_table(rows: list[dict], engines) -> None:
    """Peak q per variant and engine (mean, sample standard deviation, per seed), and the paired
    ratios to the first variant per seed (the packings differ far more between seeds than the
    variants of one seed do)."""
    base = next(iter(VARIANTS))
    for engine in engines:
        for label in VARIANTS:
            v = np.array([r["peak_q"] for r in rows if r["engine"] == engine and r["variant"] == label])
            sd = np.std(v, ddof=1) if len(v) > 1 else np.nan
            print(f"{engine:5s} {label:28s} peak q mean {np.mean(v):9.1f} Pa  sd {sd:8.1f}  "
                  f"(n={len(v)}: {', '.join(f'{x:.0f}' for x in v)})")
        for label in list(VARIANTS)[1:]:
            ratios = []
            for seed in sorted({r["seed"] for r in rows}):
                q = {r["variant"]: r["peak_q"] for r in rows if r["engine"] == engine and r["seed"] == seed}
                if base in q and label in q:
                    ratios.append(q[label] / q[base])
            print(f"{engine:5s} {label:28s} / {base}: per-seed ratio {', '.join(f'{x:.3f}' for x in ratios)}")


if __name__ == "__main__":
    main()
