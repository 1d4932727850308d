"""Ensemble agreement of laboratory tests: past the deterministic window, compare statistics.

For a case and a set of seeds each seed is its own packing; both engines run every packing, and a
second YADE ensemble (other seeds) measures the noise floor. Per metric:

    mean and the 95 % confidence half-width (Student t) of each engine's ensemble;
    the refdem - YADE difference of means is judged against the YADE - YADE difference of means
    of two independent ensembles plus their confidence half-widths (what chance alone gives).

Metrics from a results file: peak q, axial strain at the peak, residual q (mean q over the last
10 % of axial strain), volumetric strain at the end.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

METRICS = ("peak_q", "strain_at_peak", "residual_q", "final_strain_vol")


def curve_metrics(series) -> dict[str, float]:
    e = series["strain_axial"].to_numpy(float)
    q = series["q"].to_numpy(float)
    k = int(np.argmax(q))
    tail = e >= e[-1] - 0.1 * (e[-1] - e[0])
    return dict(peak_q=float(q[k]), strain_at_peak=float(e[k]), residual_q=float(q[tail].mean()),
                final_strain_vol=float(series["strain_vol"].iloc[-1]))


@dataclass
class Summary:
    mean: float
    half_width: float  # 95 % confidence half-width of the mean
    n: int


def summarize(values) -> Summary:
    v = np.asarray(values, float)
    n = len(v)
    if n < 2:
        raise ValueError("an ensemble needs at least two members")
    hw = float(stats.t.ppf(0.975, n - 1) * v.std(ddof=1) / np.sqrt(n))
    return Summary(float(v.mean()), hw, n)


def judge(ref: Summary, yade: Summary, yade_b: Summary) -> dict:
    """refdem vs YADE for one metric, against the YADE-vs-YADE noise floor.

    Passes when |mean_ref - mean_yade| <= |mean_yade - mean_yade_b| + hw_ref + hw_yade (chance
    alone can produce that much), i.e. the engines differ no more than two YADE ensembles do.
    """
    diff = abs(ref.mean - yade.mean)
    floor = abs(yade.mean - yade_b.mean) + ref.half_width + yade.half_width
    return dict(difference=diff, noise_floor=floor, passed=bool(diff <= floor))


def compare(per_engine: dict[str, list[dict]]) -> dict[str, dict]:
    """per_engine: {"ref": [metrics...], "yade": [...], "yade_b": [...]} -> per metric verdicts."""
    out = {}
    for m in METRICS:
        s = {e: summarize([r[m] for r in runs]) for e, runs in per_engine.items()}
        out[m] = dict(ref=s["ref"], yade=s["yade"], yade_b=s["yade_b"], **judge(s["ref"], s["yade"], s["yade_b"]))
    return out


def run_ensemble(case_name: str, seeds, out_dir, *, overrides=(), progress=True) -> dict:
    """Run ``case_name`` for each seed on refdem and YADE, and a second YADE ensemble on seeds+1000."""
    from demval.case import load_case
    from demval.engines import resolve_case, run_engine
    from demval.results import read_results

    per = {"ref": [], "yade": [], "yade_b": []}
    for seed in seeds:
        for label, engine, s in (("ref", "ref", seed), ("yade", "yade", seed), ("yade_b", "yade", seed + 1000)):
            case = load_case(case_name, [*overrides, f"seed={s}"])
            out = f"{out_dir}/seed-{s}"
            res = read_results(run_engine(engine, resolve_case(case, out, progress=progress), out, progress=progress))
            if res.status != "ok":
                raise RuntimeError(f"{case_name} seed {s} on {engine}: {res.status}: {res.attrs['message']}")
            per[label].append(curve_metrics(res.series))
    return dict(runs=per, comparison=compare(per))
