"""Calibration, the execution: the ensembles of simulations, the study, the 1-D searches of a fit.

Every simulation is a :class:`demval.sweep.SweepRun` run through :func:`demval.sweep.run_sweep`
(Dask); :class:`Ensembles` asks for the runs of a parameter point over the seeds and reads their
metrics; :func:`run_study` and :func:`run_fit` are the two procedures of :mod:`demval.calibrate`.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from demval.case import load_case
from demval.results import read_results
from demval.studies.calibration_plan import (PROTOCOL_METRICS, STEPS, TARGETS, CalibrationError, Family, FitSpec,
                                             Target, base_parameters, family_requests, parameter_overrides,
                                             protocol_overrides, study_families)
from demval.studies.calibration_report import paired_ratios, plot_family, trend, write_study_md
from demval.studies.sweep_plan import LOADING_ONLY, SweepRun
from demval.studies.sweep_run import dask_client, run_sweep
from validation.metrics import metrics


@dataclass
class Point:
    """The ensemble of one parameter set, protocol and engine.

    ``values[metric]`` holds the per-seed values (n_seeds,), ``mean``/``std`` (ddof=1)/``half_width``
    (95 % Student t) their statistics; ``new_runs`` the simulations this evaluation ran (the others
    were found finished on disk) and ``wall_time_s`` the engines' wall time of those.
    """

    params: dict
    protocol: str
    engine: str
    seeds: list
    values: dict
    paths: list = field(default_factory=list)
    new_runs: int = 0
    wall_time_s: float = 0.0

    @property
    def mean(self) -> dict[str, float]:
        return {k: float(np.nanmean(v)) if np.any(np.isfinite(v)) else float("nan") for k, v in self.values.items()}

    @property
    def std(self) -> dict[str, float]:
        return {k: float(np.nanstd(v, ddof=1)) if np.sum(np.isfinite(v)) > 1 else float("nan")
                for k, v in self.values.items()}

    @property
    def half_width(self) -> dict[str, float]:
        from scipy import stats

        out = {}
        for k, v in self.values.items():
            v = np.asarray(v, float)[np.isfinite(v)]
            out[k] = float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")
        return out

    def row(self) -> dict:
        """A flat table row: parameters, then mean / std / 95 % half-width of every metric."""
        out = dict(engine=self.engine, protocol=self.protocol, n=len(self.seeds), **self.params)
        mean, std, hw = self.mean, self.std, self.half_width
        for k in self.values:
            out[f"{k}_mean"], out[f"{k}_std"], out[f"{k}_hw95"] = mean[k], std[k], hw[k]
        return out


def sweep_runner(out: Path, *, workers: int | None = None, scheduler: str | None = None):
    """The default runner: :func:`demval.sweep.run_sweep` on one Dask client kept for all batches.

    Returns ``run(runs, engines) -> rows`` (the sweep's summary rows) with a ``close()`` attribute.
    """
    state = {}

    def run(runs, engines):
        if "client" not in state:
            state["client"], state["cluster"] = dask_client(scheduler, workers)
        return run_sweep(runs, out, engines, client=state["client"], progress=False)

    def close():
        if "client" in state:
            state.pop("client").close()
            cluster = state.pop("cluster")
            if cluster is not None:
                cluster.close()

    run.close = close
    return run


def read_metrics(path) -> dict[str, float]:
    """The curve metrics (validation.metrics) of a results file; raises on a failed run."""

    res = read_results(path)
    if res.status != "ok":
        raise CalibrationError(f"{path}: run ended {res.status}: {res.attrs.get('message', '')}")
    return metrics(res)


class Ensembles:
    """Ensemble means of a laboratory case under parameter sets, one simulation per seed.

    Parameters
    ----------
    case : str or Path
        The base case (bundled name or file).
    out : Path
        Runs and packings go to ``out/runs/<key>/`` and ``out/packings/`` (:mod:`demval.sweep`);
        every evaluation is appended to ``out/evaluations.jsonl``.
    seeds : sequence of int
        The ensemble; the same seeds for every parameter set (common random numbers: a change of
        a parameter is not confounded with a change of packings).
    base : sequence of str
        ``--set`` overrides applied before the parameters.
    runner : callable, optional
        ``runner(runs, engines) -> rows`` (default :func:`sweep_runner`): each row has ``key``,
        ``engine``, ``status``, ``message``, ``path``, ``reused`` and ``wall_time_s``.
    reader : callable, optional
        ``reader(path) -> {metric: value}`` (default :func:`read_metrics`).
    strict : bool
        A failed run raises :class:`CalibrationError` (the fit); else its metrics are NaN, the
        mean is over the others, and the failure is listed in ``failures`` (the study).
    """

    def __init__(self, case, out, *, seeds: Sequence[int] = (1, 2, 3), base: Sequence[str] = (),
                 runner: Callable | None = None, reader: Callable | None = None, strict: bool = True):
        # one spelling of a case file per run key (the key hashes the case as given)
        self.case_name = str(Path(case).resolve()) if str(case).endswith(".toml") else str(case)
        self.strict = strict
        self.failures: list[str] = []
        self.out = Path(out)
        self.seeds = [int(s) for s in seeds]
        self.base = tuple(base)
        self.case = load_case(self.case_name, list(self.base))
        self.runner = runner or sweep_runner(self.out)
        self.reader = reader or read_metrics
        self.simulations = 0        # runs executed by this object (not found on disk)
        self.reused = 0
        self.wall_time_s = 0.0
        self.out.mkdir(parents=True, exist_ok=True)
        self.journal = self.out / "evaluations.jsonl"

    def runs(self, params: Mapping[str, float], protocol: str) -> list[SweepRun]:
        """One :class:`SweepRun` per seed (the overrides are validated against the case here).

        The rolling parameters (``alpha_kr``, ``eta_roll``) apply to the loading only
        (:data:`LOADING_PARAMETERS`): every parameter set that differs only in them loads the same
        packing of a seed (prepared with the base case's rolling values), a paired design.
        """
        mine = parameter_overrides(self.case, params)
        over = (*self.base, *mine, *protocol_overrides(self.case, protocol))
        load_case(self.case_name, list(over))  # a bad value fails now, naming the key
        loading = tuple(o for o in mine if LOADING_ONLY.match(o))
        return [SweepRun(self.case_name, {**params, "protocol": protocol, "seed": seed}, (*over, f"seed={seed}"), loading)
                for seed in self.seeds]

    def evaluate_many(self, requests: Sequence[tuple[Mapping[str, float], str]],
                      engines: Sequence[str] = ("ref",)) -> list[Point]:
        """Every (params, protocol) on every engine in one batch (all runs at once on the cluster);
        the points in the order (request, engine)."""
        batches = [(dict(p), proto, self.runs(p, proto)) for p, proto in requests]
        flat = list({r.key(): r for _, _, runs in batches for r in runs}.values())  # a point asked twice runs once
        rows = {(row["key"], row["engine"]): row for row in self.runner(flat, list(engines))} if flat else {}
        counted: set = set()
        points = []
        for params, proto, runs in batches:
            for engine in engines:
                mine = [rows[(r.key(), engine)] for r in runs]
                bad = [row for row in mine if row["status"] != "ok"]
                if bad and self.strict:
                    raise CalibrationError(f"{self.case_name} {params} ({proto}, {engine}): {bad[0]['message']}")
                self.failures += [f"{engine} {params} ({proto}) seed {r.point['seed']}: {row['status']}: "
                                  f"{str(row['message']).splitlines()[0] if row['message'] else ''}"
                                  for r, row in zip(runs, mine) if row["status"] != "ok"]
                new = [row for row in mine if not row["reused"] and (row["key"], engine) not in counted]
                counted.update((row["key"], engine) for row in mine)
                self.simulations += len(new)
                self.reused += len(mine) - len(new)
                wall = float(sum(row["wall_time_s"] for row in new))
                self.wall_time_s += wall
                per = [self.reader(row["path"]) if row["status"] == "ok" else {} for row in mine]
                names = PROTOCOL_METRICS[proto]
                values = {m: np.array([p.get(m, np.nan) for p in per], float) for m in names}
                pt = Point(params, proto, engine, list(self.seeds), values, [row["path"] for row in mine], len(new), wall)
                self._log(pt)
                points.append(pt)
        return points

    def evaluate(self, params: Mapping[str, float], protocol: str, engine: str = "ref") -> Point:
        return self.evaluate_many([(params, protocol)], (engine,))[0]

    def _log(self, pt: Point) -> None:
        with open(self.journal, "a") as f:
            f.write(json.dumps({**pt.row(), "new_runs": pt.new_runs, "wall_time_s": pt.wall_time_s,
                                "time": time.time()}) + "\n")

    def close(self) -> None:
        close = getattr(self.runner, "close", None)
        if close:
            close()


def run_study(case, out, *, families: Sequence[Family] | None = None, seeds: Sequence[int] = (1, 2, 3),
              engines: Sequence[str] = ("ref",), base: Sequence[str] = (), report: Path | None = None,
              ensembles: Ensembles | None = None) -> dict:
    """Every family's points on every engine in one batch; tables, trends and plots.

    Writes ``<report>/calibration/`` (default ``out``): ``study.csv`` (one row per point and engine:
    parameters, mean/std/95 % half-width per metric), ``study_trends.csv`` (per family, engine and
    metric: slope, r^2, step signs), ``study.md`` and one PNG per family. Returns
    ``dict(rows=..., trends=..., files=...)``.
    """
    import pandas as pd

    ens = ensembles or Ensembles(case, out, seeds=seeds, base=base, strict=False)
    fams = list(families or study_families())
    basep = base_parameters(ens.case)
    requests = [r for fam in fams for r in family_requests(fam, basep)]
    try:
        points = ens.evaluate_many(requests, engines)
    finally:
        if ensembles is None:
            ens.close()
    by = {}
    it = iter(points)
    for fam in fams:
        for _ in fam.values:
            for engine in engines:
                by.setdefault((fam.parameter, engine), []).append(next(it))
    rows, trends = [], []
    for fam in fams:
        for engine in engines:
            pts = by[(fam.parameter, engine)]
            for pt in pts:
                rows.append(dict(family=fam.parameter, figure=fam.figure, varied=pt.params[fam.parameter], **pt.row()))
            for m in fam.metrics:
                t = trend(fam.values, [pt.mean[m] for pt in pts])
                trends.append(dict(family=fam.parameter, engine=engine, metric=m, values=list(fam.values),
                                   means=[pt.mean[m] for pt in pts], spreads=[pt.std[m] for pt in pts], **t,
                                   n_seeds=len(pts[0].seeds), **paired_ratios(pts, m)))
    dest = Path(report or out) / "calibration"
    dest.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(dest / "study.csv", index=False)
    pd.DataFrame(trends).to_csv(dest / "study_trends.csv", index=False)
    files = [dest / "study.csv", dest / "study_trends.csv"]
    for fam in fams:
        files.append(plot_family(fam, {e: by[(fam.parameter, e)] for e in engines}, dest / f"study_{fam.parameter}.png"))
    files.append(write_study_md(dest / "study.md", fams, trends, ens, engines))
    return dict(rows=rows, trends=trends, files=files, simulations=ens.simulations, reused=ens.reused)


def measure_targets(ens: Ensembles, params: Mapping[str, float], engine: str = "ref") -> dict[str, float]:
    """The ensemble means of every target name of :data:`TARGETS` under ``params``."""
    pts = {p.protocol: p for p in ens.evaluate_many([(params, "elastic"), (params, "rupture")], (engine,))}
    return {name: pts[proto].mean[metric] for name, (metric, proto) in TARGETS.items()}


class _Converged(Exception):
    def __init__(self, x):
        self.x = x


def _round(x: float, digits: int = 4) -> float:
    """``digits`` significant digits: the searches ask for tidy values, and a rerun for the same."""
    return float(f"{x:.{digits - 1}e}")


def search_1d(f: Callable[[float], float], x0: float, bounds: tuple, *, rising: bool, log: bool,
              tolerance: float, max_evaluations: int) -> dict:
    """Root of ``f(x) = mean(x) - target`` with Brent's method (``scipy.optimize.brentq``).

    Starts at ``x0``; stops as soon as |f| <= tolerance / 2. The bracket is [x0, the bound on the
    side the trend (``rising``) points to]; when f keeps its sign at that bound the target is out
    of reach and the bound is returned (``reached = False``), unless f moves by less than
    ``tolerance`` between x0 and the bound: then the bound is no better than x0 by any measure
    the target can resolve, and x0 is kept (``flat = True``). At most ``max_evaluations`` calls
    of ``f`` (the best one is returned). Returns ``dict(x, f, evaluations=[(x, f), ...], reached,
    flat)``.
    """
    from scipy.optimize import brentq

    fwd = (math.log if log else float)
    back = (math.exp if log else float)
    seen: dict[float, float] = {}

    def g(u: float) -> float:
        x = _round(back(u))
        if x not in seen:
            if len(seen) >= max_evaluations:
                raise _Converged(None)
            seen[x] = float(f(x))
        if abs(seen[x]) <= 0.5 * tolerance:
            raise _Converged(x)
        return seen[x]

    def best() -> float:
        return min(seen, key=lambda x: abs(seen[x]) if math.isfinite(seen[x]) else math.inf)

    def result(x, reached, flat=False):
        return dict(x=x, f=seen[x], evaluations=list(seen.items()), reached=reached, flat=flat)

    try:
        u0 = fwd(x0)
        f0 = g(u0)
        # rising and too high, or falling and too low: the root lies below x0
        below = (f0 > 0) == rising
        end = fwd(bounds[0] if below else bounds[1])
        fe = g(end)
        if not (math.isfinite(f0) and math.isfinite(fe)) or np.sign(f0) == np.sign(fe):
            if math.isfinite(f0) and math.isfinite(fe) and abs(fe - f0) < tolerance:
                return result(_round(back(u0)), False, flat=True)
            return result(best(), False)
        lo, hi = sorted((u0, end))
        brentq(g, lo, hi, xtol=1e-4 * abs(hi - lo), maxiter=max_evaluations)
    except _Converged as done:
        if done.x is not None:
            return result(done.x, True)
    except RuntimeError:  # brentq's maxiter
        pass
    x = best()
    return result(x, abs(seen[x]) <= tolerance)


def run_fit(spec: FitSpec, ens: Ensembles, *, engine: str = "ref", check_yade: bool = False,
            max_passes: int = 2) -> dict:
    """The seed's order on ensemble means (module docstring): every step's search, then the
    achieved values of all targets at the final parameters (and on YADE with ``check_yade``).

    The steps are not independent (the elastic runs feel mu and the rolling parameters a little,
    the peak feels every parameter), so when a target is missed at the end of a pass the order is
    run again from the values found, up to ``max_passes`` passes; a pass that starts within every
    tolerance costs no new simulation (its first evaluations are the previous check's).
    """
    params = {k: v for k, v in spec.start.items() if math.isfinite(v)}
    steps, t0 = [], time.time()
    sims0 = ens.simulations
    ranges: dict[str, dict] = {}   # parameter -> its metric over the bounds (checked in pass 1)
    for npass in range(1, max_passes + 1):
        steps += _fit_pass(spec, ens, params, engine, npass, ranges)
        achieved = _achieved(spec, ens, params, engine)
        if all(v["within"] for v in achieved.values()):
            break
    achieved = {engine: achieved}
    if check_yade and engine != "yade":
        achieved["yade"] = _achieved(spec, ens, params, "yade")
    recovered = {}
    for name, true in spec.truth.items():
        if name in params:
            rel = abs(params[name] - true) / abs(true)
            allowed = spec.recovery.get(name)
            held = name in ranges and not ranges[name]["identifiable"]
            recovered[name] = dict(truth=true, fitted=params[name], rel_error=rel, allowed=allowed,
                                   identifiable=not held,
                                   within=None if allowed is None or held else bool(rel <= allowed))
    return dict(case=ens.case.name, seeds=ens.seeds, parameters=params, passes=npass, steps=steps, achieved=achieved,
                recovered=recovered, ranges=ranges, simulations=ens.simulations - sims0, reused=ens.reused,
                engine_wall_time_s=ens.wall_time_s, elapsed_s=time.time() - t0, source=spec.source)


def _achieved(spec: FitSpec, ens: Ensembles, params: Mapping[str, float], engine: str) -> dict:
    """Every target's ensemble mean under ``params`` on ``engine``, and whether it is within."""
    pts = {p.protocol: p for p in ens.evaluate_many([(params, "elastic"), (params, "rupture")], (engine,))}
    out = {}
    for name, tgt in spec.targets.items():
        metric, proto = TARGETS[name]
        pt = pts[proto]
        out[name] = dict(target=tgt.value, tolerance=tgt.tolerance, mean=pt.mean[metric],
                         std=pt.std[metric], within=tgt.within(pt.mean[metric]))
    return out


def metric_range(ens: Ensembles, params: Mapping[str, float], parameter: str, target: Target,
                 bounds: tuple, engine: str = "ref") -> dict:
    """The ensemble mean of ``target``'s metric at both bounds of ``parameter`` (the others at
    ``params``): is the parameter identifiable from that target on this ensemble?

    It is when the mean moves by at least the target's tolerance over the bounds; else no value
    inside them can be told apart from another at this sample size, and a search would only chase
    the scatter (to a bound). Returns ``dict(bounds, at_lo, at_hi, std_lo, std_hi, change,
    tolerance, identifiable)`` (the bounds rounded as the searches round them, so the search
    finds those runs finished).
    """
    metric, protocol = TARGETS[target.name]
    lo, hi = _round(bounds[0]), _round(bounds[1])
    a, b = ens.evaluate_many([({**params, parameter: lo}, protocol), ({**params, parameter: hi}, protocol)], (engine,))
    change = b.mean[metric] - a.mean[metric]
    return dict(bounds=[lo, hi], at_lo=a.mean[metric], at_hi=b.mean[metric], std_lo=a.std[metric],
                std_hi=b.std[metric], change=change, tolerance=target.tolerance,
                identifiable=bool(math.isfinite(change) and abs(change) >= target.tolerance))


def _fit_pass(spec: FitSpec, ens: Ensembles, params: dict, engine: str, npass: int,
              ranges: dict | None = None) -> list[dict]:
    """One pass of the seed's order; updates ``params`` in place; the steps' records.

    Before its first search a parameter's metric is measured at both bounds
    (:func:`metric_range`, recorded in ``ranges`` with the pass); a parameter it does not tell
    apart keeps its value and its step says "not identifiable at this sample size". That verdict
    is measured again in a later pass (the other parameters have moved since: a larger rolling cap,
    say, gives alpha_kr more to act on); an identifiable one is not re-measured.
    """
    steps = []
    ranges = {} if ranges is None else ranges

    def mean_of(target: str, p: Mapping[str, float], eng: str = engine) -> float:
        metric, protocol = TARGETS[target]
        return ens.evaluate(p, protocol, eng).mean[metric]

    for step in STEPS:
        if step.target not in spec.targets:
            continue
        tgt = spec.targets[step.target]
        n0 = ens.simulations
        last = ranges.get(step.parameter)
        if step.parameter != "young" and (last is None or (not last["identifiable"] and last["passno"] < npass)):
            ranges[step.parameter] = {**metric_range(ens, params, step.parameter, tgt, spec.bounds[step.parameter],
                                                     engine), "passno": npass}
        span = ranges.get(step.parameter)
        if span is not None and not span["identifiable"]:
            miss = mean_of(step.target, params) - tgt.value
            steps.append(dict(passno=npass, parameter=step.parameter, target=step.target, value=params[step.parameter],
                              miss=miss, reached=abs(miss) <= tgt.tolerance, simulations=ens.simulations - n0,
                              evaluations=[dict(x=x, miss=m - tgt.value) for x, m in zip(span["bounds"], (span["at_lo"], span["at_hi"]))],
                              identifiable=False,
                              note=(f"not identifiable at this sample size: {step.target} moves by {span['change']:+.3g} "
                                    f"over {step.parameter} = {span['bounds'][0]:g}..{span['bounds'][1]:g} "
                                    f"({span['at_lo']:.4g} ± {span['std_lo']:.2g} to {span['at_hi']:.4g} ± {span['std_hi']:.2g}), "
                                    f"less than the tolerance {tgt.tolerance:.3g}; kept at {params[step.parameter]:.4g}")))
            continue
        if step.parameter == "young":
            # E ∝ Kn (seed Fig. 7 right): young <- young E_t / E, repeated while outside tol / 2
            evals = []
            for _ in range(spec.max_evaluations):
                e = mean_of("E", params)
                evals.append((params["young"], e - tgt.value))
                if abs(e - tgt.value) <= 0.5 * tgt.tolerance or not (e > 0):
                    break
                lo, hi = spec.bounds["young"]
                params["young"] = _round(min(hi, max(lo, params["young"] * tgt.value / e)))
            best = min(evals, key=lambda r: abs(r[1]))
            params["young"] = best[0]
            found = dict(x=best[0], f=best[1], evaluations=evals, reached=abs(best[1]) <= tgt.tolerance)
        else:
            def f(x, name=step.parameter, target=step.target):
                return mean_of(target, {**params, name: x}) - tgt.value

            found = search_1d(f, params[step.parameter], spec.bounds[step.parameter], rising=step.rising,
                              log=step.log, tolerance=tgt.tolerance, max_evaluations=spec.max_evaluations)
            params[step.parameter] = found["x"]
        note = ""
        if found.get("flat"):
            (xs, fs), (xb, fb) = found["evaluations"][:2]
            note = (f"target out of reach towards the bound, and {step.target} moves by only {fb - fs:+.3g} from "
                    f"{step.parameter} = {xs:.4g} to the bound {xb:.4g} (less than the tolerance {tgt.tolerance:.3g}): "
                    f"kept at {xs:.4g}")
        steps.append(dict(passno=npass, parameter=step.parameter, target=step.target, value=found["x"],
                          miss=found["f"], reached=found["reached"], simulations=ens.simulations - n0,
                          evaluations=[dict(x=x, miss=m) for x, m in found["evaluations"]], identifiable=True, note=note))
    return steps
