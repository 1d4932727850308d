"""Calibration, the report: trends, paired ratios, mean curves, plots and the Markdown pages."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from demval.results import read_results
from demval.studies.calibration_plan import LOADING_PARAMETERS, Family
from validation.metrics import loading_records

if TYPE_CHECKING:  # pragma: no cover
    from demval.studies.calibration_run import Ensembles, Point


def trend(x, y) -> dict:
    """Straight-line fit y = a + b x of the family means: slope b, intercept a, r^2, and the sign
    of every step (+1 rising, -1 falling) between consecutive points."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(y)
    if ok.sum() < 2:
        return dict(slope=float("nan"), intercept=float("nan"), r2=float("nan"), steps=[])
    b, a = np.polyfit(x[ok], y[ok], 1)
    resid = y[ok] - (a + b * x[ok])
    ss = float(((y[ok] - y[ok].mean()) ** 2).sum())
    return dict(slope=float(b), intercept=float(a), r2=float(1 - (resid @ resid) / ss) if ss > 0 else 1.0,
                steps=[int(np.sign(d)) for d in np.diff(y[ok])])


def paired_ratios(points: Sequence[Point], metric: str) -> dict:
    """Per-seed ratios of ``metric`` at each point to the first point's, over the same seeds.

    A family's points share their seeds, and with loading-only parameters their packings too, so
    the ratio of one seed's values cancels that packing's own level (packings of different seeds
    differ by more than a small effect). Returns ``ratio_means``, ``ratio_sds`` (ddof = 1),
    ``ratio_min``, ``ratio_max`` (one per point) and ``rises`` (per point, on how many seeds the
    value is above the first point's), NaN seeds left out.
    """
    v0 = np.asarray(points[0].values[metric], float)
    out = dict(ratio_means=[], ratio_sds=[], ratio_min=[], ratio_max=[], rises=[])
    for pt in points:
        r = np.asarray(pt.values[metric], float) / v0
        r = r[np.isfinite(r)]
        out["ratio_means"].append(float(r.mean()) if len(r) else float("nan"))
        out["ratio_sds"].append(float(r.std(ddof=1)) if len(r) > 1 else float("nan"))
        out["ratio_min"].append(float(r.min()) if len(r) else float("nan"))
        out["ratio_max"].append(float(r.max()) if len(r) else float("nan"))
        out["rises"].append(int((r > 1.0).sum()))
    return out


def mean_curves(paths: Sequence, n: int = 60) -> dict:
    """Ensemble-mean q(ε1) and εv(ε1) of the loading records of several results files, on a common
    grid of ``n`` strains over the range all of them reach: ``e1`` (n,), ``q``, ``ev`` (n,) means,
    ``q_std``, ``ev_std`` (n,)."""

    series = [loading_records(read_results(p).series) for p in paths]
    top = min(float(s["strain_axial"].iloc[-1]) for s in series)
    grid = np.linspace(0.0, top, n)
    q = np.array([np.interp(grid, s["strain_axial"] - s["strain_axial"].iloc[0], s["q"]) for s in series])
    ev = np.array([np.interp(grid, s["strain_axial"] - s["strain_axial"].iloc[0], s["strain_vol"] - s["strain_vol"].iloc[0])
                   for s in series])
    sd = (lambda a: a.std(0, ddof=1)) if len(series) > 1 else (lambda a: np.zeros(a.shape[1]))
    return dict(e1=grid, q=q.mean(0), ev=ev.mean(0), q_std=sd(q), ev_std=sd(ev))


_MARK = {"ref": ("o", "C0"), "yade": ("s", "C3")}


def plot_family(fam: Family, per_engine: Mapping[str, list[Point]], path: Path) -> Path:
    """Metric(s) against the parameter (mean ± std, per engine); rupture families add the
    ensemble-mean q–ε1 and εv–ε1 curves of each value (the seed's figure layout)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = fam.protocol == "rupture"
    ncol = len(fam.metrics) + (2 if curves else 0)
    fig, axes = plt.subplots(1, ncol, figsize=(3.6 * ncol, 3.2), squeeze=False)
    axes = axes[0]
    for engine, pts in per_engine.items():
        mk, col = _MARK.get(engine, ("^", "k"))
        for ax, m in zip(axes, fam.metrics):
            ax.errorbar(fam.values, [p.mean[m] for p in pts], yerr=[p.std[m] for p in pts], marker=mk, color=col,
                        capsize=3, label=engine, ls="-" if engine == "ref" else "--")
            ax.set_xlabel(fam.parameter)
            ax.set_ylabel(m)
            if fam.parameter in ("young", "alpha_kr", "eta_roll"):
                ax.set_xscale("log")
                ax.minorticks_off()  # the family's own values as the ticks (log minor labels overlap)
            ax.set_xticks(fam.values, [f"{v:g}" for v in fam.values])
        if curves and all(str(path).endswith(".h5") for p in pts for path in p.paths):
            for k, p in enumerate(pts):
                c = mean_curves(p.paths)
                style = dict(color=plt.cm.viridis(k / max(1, len(pts) - 1)), ls="-" if engine == "ref" else "--")
                axes[-2].plot(c["e1"], c["q"], label=f"{engine} {fam.parameter}={fam.values[k]:g}", **style)
                axes[-1].plot(c["e1"], c["ev"], **style)
    if curves:
        axes[-2].set_xlabel("ε1"), axes[-2].set_ylabel("q [Pa]"), axes[-2].legend(fontsize=6)
        axes[-1].set_xlabel("ε1"), axes[-1].set_ylabel("εv (contraction +)")
    if len(per_engine) > 1:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"{fam.parameter} ({fam.figure} of the seed paper): ensemble mean ± std")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fmt(x) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.4g}"


def write_study_md(path: Path, fams, trends, ens: Ensembles, engines) -> Path:
    lines = [f"# Calibration study: {ens.case.name}", "",
             f"Seeds {ens.seeds}; engines {', '.join(engines)}; every value is the ensemble mean ± std "
             f"(ddof = 1) over the seeds. Simulations run now: {ens.simulations}, found finished: {ens.reused}.", ""]
    if ens.failures:
        lines += ["Failed runs (left out of the means):", ""] + [f"* {f}" for f in ens.failures] + [""]
    for fam in fams:
        lines += [f"## {fam.parameter} ({fam.figure}, {fam.protocol} protocol)", "",
                  f"![{fam.parameter}](study_{fam.parameter}.png)", "",
                  "| engine | metric | " + " | ".join(f"{fam.parameter}={v:g}" for v in fam.values) + " | slope | r² |",
                  "|---|---|" + "---|" * len(fam.values) + "---|---|"]
        for t in trends:
            if t["family"] != fam.parameter:
                continue
            cells = " | ".join(f"{_fmt(m)} ± {_fmt(s)}" for m, s in zip(t["means"], t["spreads"]))
            lines.append(f"| {t['engine']} | {t['metric']} | {cells} | {_fmt(t['slope'])} | {_fmt(t['r2'])} |")
        v0 = fam.values[0]
        lines += ["", f"Paired per-seed ratios to {fam.parameter}={v0:g} (same seeds"
                  + (", same packings" if fam.parameter in LOADING_PARAMETERS else "")
                  + "): mean ± sd (min–max), and on how many seeds the value is higher:", "",
                  "| engine | metric | " + " | ".join(f"{fam.parameter}={v:g}" for v in fam.values[1:]) + " |",
                  "|---|---|" + "---|" * (len(fam.values) - 1)]
        for t in trends:
            if t["family"] != fam.parameter:
                continue
            cells = " | ".join(f"{_fmt(m)} ± {_fmt(s)} ({_fmt(lo)}–{_fmt(hi)}), {k}/{t['n_seeds']} up"
                               for m, s, lo, hi, k in list(zip(t["ratio_means"], t["ratio_sds"], t["ratio_min"],
                                                               t["ratio_max"], t["rises"]))[1:])
            lines.append(f"| {t['engine']} | {t['metric']} | {cells} |")
        lines.append("")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_fit_report(result: dict, dest: Path) -> tuple[Path, Path]:
    """``fit.json`` and ``fit.md`` in ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "fit.json").write_text(json.dumps(result, indent=1))
    lines = [f"# Calibration fit: {result['case']}", "", f"Targets: `{result['source']}`; seeds {result['seeds']}.",
             f"Simulations run: {result['simulations']} (found finished: {result['reused']}); engine wall time "
             f"{result['engine_wall_time_s']:.0f} s; elapsed {result['elapsed_s']:.0f} s.", "",
             "| pass | parameter | target | value | miss | reached | simulations | evaluations (x: miss) |",
             "|---|---|---|---|---|---|---|---|"]
    for s in result["steps"]:
        ev = "; ".join(f"{e['x']:.4g}: {e['miss']:+.3g}" for e in s["evaluations"])
        lines.append(f"| {s['passno']} | {s['parameter']} | {s['target']} | {s['value']:.4g} | {s['miss']:+.3g} | "
                     f"{'yes' if s['reached'] else 'no'} | {s['simulations']} | {ev} |")
    notes = [s for s in result["steps"] if s.get("note")]
    lines += [""] + [f"* pass {s['passno']}, {s['parameter']}: {s['note']}" for s in notes] if notes else []
    if result.get("ranges"):
        lines += ["", "## Each parameter's target over its bounds (before its first search; a flat one again in a later pass)", "",
                  "| parameter | pass | bounds | mean at lo ± std | mean at hi ± std | change | tolerance | identifiable |",
                  "|---|---|---|---|---|---|---|---|"]
        lines += [f"| {n} | {r['passno']} | {r['bounds'][0]:g}..{r['bounds'][1]:g} | {r['at_lo']:.4g} ± {r['std_lo']:.2g} | "
                  f"{r['at_hi']:.4g} ± {r['std_hi']:.2g} | {r['change']:+.3g} | {r['tolerance']:.3g} | "
                  f"{'yes' if r['identifiable'] else 'no: not identifiable at this sample size'} |"
                  for n, r in result["ranges"].items()]
    for eng, vals in result["achieved"].items():
        lines += ["", f"## Achieved on {eng}", "", "| target | value | tolerance | mean ± std | within |", "|---|---|---|---|---|"]
        lines += [f"| {n} | {v['target']:.4g} | {v['tolerance']:.3g} | {v['mean']:.4g} ± {v['std']:.2g} | "
                  f"{'yes' if v['within'] else 'NO'} |" for n, v in vals.items()]
    if result["recovered"]:
        lines += ["", "## Recovery of the parameters that produced the targets", "",
                  "| parameter | truth | fitted | relative error | allowed | within |", "|---|---|---|---|---|---|"]
        lines += [f"| {n} | {v['truth']:.4g} | {v['fitted']:.4g} | {v['rel_error']:.3f} | "
                  f"{'–' if v['allowed'] is None else v['allowed']} | "
                  f"{'not identifiable (kept at the start)' if not v.get('identifiable', True) else '–' if v['within'] is None else ('yes' if v['within'] else 'NO')} |"
                  for n, v in result["recovered"].items()]
    (dest / "fit.md").write_text("\n".join(lines) + "\n")
    return dest / "fit.json", dest / "fit.md"
