"""Peak deviator stress of a small triaxial test against rolling stiffness and rolling strength.

The trends of the seed paper's Fig. 9-10 (peak q grows with alpha_kr and with eta_roll), on both
engines, over a few seeds of the 200-sphere ``triaxial-small`` case with a rolling block on the
sand (incremental form). Each seed's packing is prepared once on refdem (with that rolling block)
and both engines load it::

    PYTHONPATH=. python3 scripts/rolling_triaxial_trend.py --seeds 1 2 3 --strain 0.03 --out /tmp/trend
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from demval.case import Case, load_case
from demval.engines import resolve_case, run_engine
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
    p.add_argument("--strain", type=float, default=0.03)
    p.add_argument("--engines", nargs="+", default=["ref", "yade"])
    p.add_argument("--out", type=Path, default=Path("/tmp/rolling-trend"))
    args = p.parse_args()
    rows = []
    for seed in args.seeds:
        for label, rolling in VARIANTS.items():
            case = variant_case(seed, rolling, args.strain)
            resolved = resolve_case(case, args.out, progress=False)
            for engine in args.engines:
                res = read_results(run_engine(engine, resolved, args.out, progress=False))
                q = res.series["q"].to_numpy()
                rows.append(dict(seed=seed, variant=label, engine=engine, status=res.status, peak_q=float(np.nanmax(q))))
                print(json.dumps(rows[-1]), flush=True)
    (args.out / "trend.json").write_text(json.dumps(rows, indent=1))
    for engine in args.engines:
        for label in VARIANTS:
            v = [r["peak_q"] for r in rows if r["engine"] == engine and r["variant"] == label]
            print(f"{engine:5s} {label:28s} peak q mean {np.mean(v):9.1f} Pa  (n={len(v)}: {', '.join(f'{x:.0f}' for x in v)})")


if __name__ == "__main__":
    main()
