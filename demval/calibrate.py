"""Calibration of the contact parameters against triaxial tests (the seed paper's Section 5).

Five contact parameters, five macroscopic values (all from :mod:`validation.metrics`):

==================  ============================================  ==============================
parameter           case keys it overrides                        calibrated against
==================  ============================================  ==============================
``stiffness_ratio`` ``materials.SAND.stiffness_ratio`` (Ks/Kn)     Poisson's ratio ``poisson``
``young``           ``materials.SAND.young`` and the walls' young  Young's modulus ``E_initial``
``friction_deg``    the loading stages' ``friction_deg`` (mu)      dilatancy angle ``psi``
``alpha_kr``        ``materials.SAND.rolling.alpha_kr`` (beta_r)   residual angle ``phi_residual``
``eta_roll``        ``materials.SAND.rolling.eta_roll`` (eta_r)    peak angle ``phi_peak``
==================  ============================================  ==============================

SAND is the sample's material. The order is the seed's: Ks/Kn first (Poisson's ratio depends on
the ratio, not on the scale, of the stiffnesses: its Fig. 7 left), then Kn from E (E grows
linearly with Kn, Fig. 7 right, so that step is closed-form after one run: young <- young E_t/E),
then mu (peak and dilatancy, Fig. 8), then alpha_kr (peak and residual, Fig. 9), then eta_roll
(peak, Fig. 10). Each step is a 1-D root search (``scipy.optimize.brentq``) of the ensemble mean
of its metric over a fixed list of seeds, stopped as soon as the mean is within half the target's
tolerance; a parameter whose metric moves by less than the tolerance over its bounds is kept and
reported not identifiable (:func:`metric_range`).

Two loading protocols share each packing (the packing depends on the materials and the seed, not on
the loading, :func:`demval.lab.packing_key`; the rolling parameters are loading-only overrides, so
every alpha_kr and eta_roll of a seed loads that seed's packing made with the case's own rolling
values, a paired design: :attr:`demval.sweep.SweepRun.loading_only`):

* ``elastic`` — the loading stage to ``ELASTIC_STRAIN`` at ``ELASTIC_RATE``, recorded every
  ``ELASTIC_RECORD_EVERY`` steps: ``E_initial`` and ``poisson`` over the first 30 % of the rise of q;
* ``rupture`` — the case's own loading stage (a few % of axial strain): peak, residual, dilatancy.

Every simulation is a :class:`demval.sweep.SweepRun` named by the hash of its overrides and run
through :func:`demval.sweep.run_sweep` (Dask); a finished run has its results file and is never
redone, so an interrupted study or fit continues where it stopped when rerun with the same
arguments (the searches are deterministic, so they ask for the same points again).
"""
from __future__ import annotations

import json
import math
import time
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from demval.case import load_case
from demval.engines import ENGINES
from demval.results import read_results
from demval.sweep import LOADING_ONLY, SweepRun, dask_client, grid_value, run_sweep, split_values
from validation.metrics import loading_records, metrics

#: the calibrated contact parameters, in the seed's order
PARAMETERS = ("stiffness_ratio", "young", "friction_deg", "alpha_kr", "eta_roll")
#: the parameters that leave the packing alone: the friction is a loading-stage key, the rolling
#: ones are loading-only overrides (:attr:`demval.sweep.SweepRun.loading_only`)
LOADING_PARAMETERS = ("friction_deg", "alpha_kr", "eta_roll")
#: macroscopic targets -> (metric of validation.metrics, protocol that measures it)
TARGETS = {"poisson": ("poisson", "elastic"), "E": ("E_initial", "elastic"),
           "psi": ("psi", "rupture"), "phi_residual": ("phi_residual", "rupture"),
           "phi_peak": ("phi_peak", "rupture")}
#: metrics kept from each protocol
PROTOCOL_METRICS = {"elastic": ("E_initial", "poisson"),
                    "rupture": ("peak_q", "residual_q", "phi_peak", "phi_residual", "psi", "strain_at_peak",
                                "final_strain_vol", "E_initial", "poisson")}
#: the elastic protocol: a short, slow loading recorded densely
ELASTIC_STRAIN = 0.004
ELASTIC_RATE = 0.1
ELASTIC_RECORD_EVERY = 20


class CalibrationError(ValueError):
    """Bad calibration input, or a simulation that failed (the message names the file / run)."""


# ------------------------------------------------------------------------------------------------
# parameters -> case overrides
def _num(x: float) -> str:
    return repr(float(x))


def _sample_materials(case) -> tuple[str, str | None]:
    sample = getattr(case, "sample", None) or case.sections["sample"]
    return sample.material, getattr(sample, "wall_material", None)


def _loading_stages(case) -> list[int]:
    stages = getattr(case, "stages", None) or case.sections["stages"]
    return [i for i, s in enumerate(stages) if not s.prepare]


def parameter_overrides(case, params: Mapping[str, float]) -> list[str]:
    """The ``--set`` strings of a parameter set on a laboratory case (module table).

    ``young`` is set on the walls' material too (when the walls have their own), so that the
    sample's modulus scales with Kn (E ∝ Kn). Raises :class:`CalibrationError` for an unknown name.
    """
    unknown = [n for n in params if n not in PARAMETERS]
    if unknown:
        raise CalibrationError(f"unknown parameter {unknown[0]!r} (allowed: {', '.join(PARAMETERS)})")
    sand, wall = _sample_materials(case)
    out = []
    for name in sorted(params, key=PARAMETERS.index):  # one order: one run key per parameter set
        value = params[name]
        if name == "young":
            out.append(f"materials.{sand}.young={_num(value)}")
            if wall and wall != sand:
                out.append(f"materials.{wall}.young={_num(value)}")
        elif name == "stiffness_ratio":
            out.append(f"materials.{sand}.stiffness_ratio={_num(value)}")
        elif name == "friction_deg":
            out.extend(f"stages[{i}].friction_deg={_num(value)}" for i in _loading_stages(case))
        elif name in ("alpha_kr", "eta_roll"):
            out.append(f"materials.{sand}.rolling.{name}={_num(value)}")
    return out


def protocol_overrides(case, protocol: str) -> list[str]:
    """``elastic``: the last loading stage shortened and slowed (module docstring); ``rupture``: none."""
    if protocol == "rupture":
        return []
    if protocol != "elastic":
        raise CalibrationError(f"unknown protocol {protocol!r} (allowed: elastic, rupture)")
    i = _loading_stages(case)[-1]
    stage = (getattr(case, "stages", None) or case.sections["stages"])[i]
    out = [f"stages[{i}].stop.axial_strain={_num(ELASTIC_STRAIN)}", f"stages[{i}].record_every={ELASTIC_RECORD_EVERY}"]
    for k, ax in enumerate(stage.axes):
        if ax is not None and ax.kind == "strain_rate":
            out.append(f"stages[{i}].{'xyz'[k]}.strain_rate={_num(math.copysign(ELASTIC_RATE, ax.value or 1.0))}")
    return out


def base_parameters(case) -> dict[str, float]:
    """The case's own values of the :data:`PARAMETERS` (NaN where the case has no rolling block)."""
    sand, _ = _sample_materials(case)
    m = case.materials[sand]
    stages = getattr(case, "stages", None) or case.sections["stages"]
    phi = [stages[i].friction_deg for i in _loading_stages(case) if stages[i].friction_deg is not None]
    roll = m.rolling
    return dict(stiffness_ratio=m.stiffness_ratio, young=m.young, friction_deg=phi[-1] if phi else m.friction_deg,
                alpha_kr=roll.alpha_kr if roll else float("nan"),
                eta_roll=roll.eta_roll if roll and roll.eta_roll is not None else float("nan"))


# ------------------------------------------------------------------------------------------------
# ensembles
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


# ------------------------------------------------------------------------------------------------
# sensitivity studies (the seed's Fig. 7-10)
@dataclass(frozen=True)
class Family:
    """One sensitivity family: ``parameter`` takes ``values`` (the others stay at the base), each
    point measured with ``protocol``; ``metrics`` are the ones plotted, the first the seed's."""

    parameter: str
    values: tuple
    protocol: str
    metrics: tuple
    figure: str


#: the seed's families for the bundled calibration case (``--param NAME=v1,v2`` replaces values)
FAMILIES = {
    "stiffness_ratio": Family("stiffness_ratio", (0.2, 0.5, 1.0), "elastic", ("poisson", "E_initial"), "Fig. 7 left"),
    "young": Family("young", (2.5e7, 5e7, 1e8), "elastic", ("E_initial", "poisson"), "Fig. 7 right"),
    "friction_deg": Family("friction_deg", (15.0, 25.0, 35.0), "rupture", ("phi_peak", "psi", "phi_residual"), "Fig. 8"),
    "alpha_kr": Family("alpha_kr", (0.1, 0.3, 1.0, 3.0), "rupture", ("phi_peak", "phi_residual", "psi", "peak_q"), "Fig. 9"),
    "eta_roll": Family("eta_roll", (0.03, 0.1, 0.3), "rupture", ("phi_peak", "phi_residual", "psi", "peak_q"), "Fig. 10"),
}


def parse_params(specs: Sequence[str]) -> dict[str, tuple]:
    """``["young=2.5e7,5e7"]`` -> ``{"young": (2.5e7, 5e7)}``; raises :class:`CalibrationError`."""
    out = {}
    for spec in specs or ():
        name, sep, values = spec.partition("=")
        name = name.strip()
        if name not in FAMILIES or not sep:
            raise CalibrationError(f"--param {spec!r}: expected NAME=v1,v2,... with NAME one of {', '.join(FAMILIES)}")
        try:
            vals = tuple(float(grid_value(v)) for v in split_values(values))
        except (TypeError, ValueError):
            raise CalibrationError(f"--param {spec!r}: the values must be numbers") from None
        if not vals or any(not (v > 0) for v in vals):
            raise CalibrationError(f"--param {spec!r}: give at least one value, every value > 0")
        out[name] = vals
    return out


def study_families(params: Mapping[str, tuple] | None = None) -> list[Family]:
    """The families to run: all of :data:`FAMILIES`, or only those named, with the values given."""
    if not params:
        return list(FAMILIES.values())
    return [Family(**{**asdict(FAMILIES[n]), "values": tuple(v)}) for n, v in params.items()]


def family_requests(fam: Family, base: Mapping[str, float]) -> list[tuple[dict, str]]:
    """(params, protocol) of each point: the base parameters with ``fam.parameter`` varied."""
    keep = {k: v for k, v in base.items() if math.isfinite(v)}
    return [({**keep, fam.parameter: float(v)}, fam.protocol) for v in fam.values]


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


# ------------------------------------------------------------------------------------------------
# inverse calibration
@dataclass(frozen=True)
class Target:
    """A macroscopic target: ``value`` ± ``tolerance`` (absolute, in the metric's unit)."""

    name: str
    value: float
    tolerance: float

    def within(self, x: float) -> bool:
        return bool(math.isfinite(x) and abs(x - self.value) <= self.tolerance)


@dataclass(frozen=True)
class Step:
    """One step of the seed's order: ``parameter`` set so that the ensemble mean of ``target``
    matches, searched in ``bounds`` (on a log scale when ``log``); ``rising``: the expected sign of
    the trend (the seed's Fig. 7-10), used to pick the side of the start to bracket."""

    parameter: str
    target: str
    rising: bool
    log: bool


#: the seed's order (Section 5); the young step is the closed-form E ∝ Kn update
STEPS = (Step("stiffness_ratio", "poisson", rising=False, log=True),
         Step("young", "E", rising=True, log=True),
         Step("friction_deg", "psi", rising=True, log=False),
         Step("alpha_kr", "phi_residual", rising=True, log=True),
         Step("eta_roll", "phi_peak", rising=True, log=True))
DEFAULT_BOUNDS = dict(stiffness_ratio=(0.05, 1.5), young=(1e5, 1e12), friction_deg=(5.0, 60.0),
                      alpha_kr=(0.02, 5.0), eta_roll=(0.01, 1.0))
UNITS = dict(E="Pa", poisson="-", psi="deg", phi_residual="deg", phi_peak="deg")


@dataclass
class FitSpec:
    """A targets file, read (:func:`read_targets`)."""

    case: str
    confining_stress: float
    seeds: list
    targets: dict            # name -> Target
    start: dict              # parameter -> value
    bounds: dict             # parameter -> (lo, hi)
    truth: dict              # parameter -> value (optional: the set that produced the targets)
    recovery: dict           # parameter -> allowed relative error of the recovered value
    max_evaluations: int
    source: str


def _case_confinement(case) -> list[float]:
    stages = getattr(case, "stages", None) or case.sections["stages"]
    return [abs(ax.value) for s in stages for ax in s.axes if ax is not None and ax.kind == "stress"]


def read_targets(path) -> FitSpec:
    """Read and check a targets TOML file (format in docs/calibration.md).

    Raises :class:`CalibrationError` naming the file and the field for anything out of place.
    """
    path = Path(path)
    where = str(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"{where}: no such targets file") from None
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{where}: not valid TOML: {exc}") from None
    allowed = {"case", "confining_stress", "seeds", "targets", "start", "bounds", "truth", "recovery", "max_evaluations"}
    extra = sorted(set(doc) - allowed)
    if extra:
        raise CalibrationError(f"{where}: unknown key {extra[0]!r} (allowed: {', '.join(sorted(allowed))})")
    if "case" not in doc:
        raise CalibrationError(f"{where}: 'case' is missing (a bundled case name or a .toml path relative to this file)")
    case = str(doc["case"])
    if case.endswith(".toml") and not Path(case).is_absolute():
        case = str((path.parent / case).resolve())
    loaded = load_case(case)
    sigma = doc.get("confining_stress")
    if not isinstance(sigma, (int, float)) or not sigma > 0:
        raise CalibrationError(f"{where}: confining_stress = {sigma!r}: a stress > 0 [Pa] is required")
    conf = _case_confinement(loaded)
    if not conf or any(abs(c - sigma) > 1e-9 * sigma for c in conf):
        raise CalibrationError(f"{where}: confining_stress = {sigma:g} Pa but the case {loaded.name} confines at "
                               f"{sorted(set(conf))} Pa (allowed: the case's confinement; make a case at {sigma:g} Pa)")
    seeds = doc.get("seeds", [1, 2, 3])
    if not isinstance(seeds, list) or len(seeds) < 2 or not all(isinstance(x, int) and x >= 0 for x in seeds):
        raise CalibrationError(f"{where}: seeds = {seeds!r}: a list of at least two integers >= 0")
    raw = doc.get("targets", {})
    if not isinstance(raw, dict) or not raw:
        raise CalibrationError(f"{where}: [targets] is missing (allowed names: {', '.join(TARGETS)})")
    targets = {}
    for name, t in raw.items():
        f = f"{where}: targets.{name}"
        if name not in TARGETS:
            raise CalibrationError(f"{f}: unknown target (allowed: {', '.join(TARGETS)})")
        if not isinstance(t, dict) or not isinstance(t.get("value"), (int, float)):
            raise CalibrationError(f"{f}: expected {{ value = ..., tolerance = ... }} or rel_tolerance")
        if sum(k in t for k in ("tolerance", "rel_tolerance")) != 1:
            raise CalibrationError(f"{f}: give exactly one of tolerance (absolute) and rel_tolerance")
        tol = float(t["tolerance"]) if "tolerance" in t else float(t["rel_tolerance"]) * abs(float(t["value"]))
        if not tol > 0:
            raise CalibrationError(f"{f}: the tolerance must be > 0")
        targets[name] = Target(name, float(t["value"]), tol)
    base = base_parameters(loaded)
    start = {**base, **{k: float(v) for k, v in doc.get("start", {}).items()}}
    for name, v in start.items():
        if name not in PARAMETERS:
            raise CalibrationError(f"{where}: start.{name}: unknown parameter (allowed: {', '.join(PARAMETERS)})")
    for name in ("alpha_kr", "eta_roll"):
        if not math.isfinite(start[name]) and any(s.parameter == name and s.target in targets for s in STEPS):
            raise CalibrationError(f"{where}: start.{name} is needed (the case {loaded.name} has no rolling block)")
    bounds = dict(DEFAULT_BOUNDS)
    for name, b in doc.get("bounds", {}).items():
        if name not in PARAMETERS or not (isinstance(b, list) and len(b) == 2 and 0 < b[0] < b[1]):
            raise CalibrationError(f"{where}: bounds.{name} = {b!r}: expected [lo, hi] with 0 < lo < hi for one of "
                                   f"{', '.join(PARAMETERS)}")
        bounds[name] = (float(b[0]), float(b[1]))
    for name, v in start.items():
        if math.isfinite(v) and not bounds[name][0] <= v <= bounds[name][1]:
            raise CalibrationError(f"{where}: start.{name} = {v:g} is outside bounds {list(bounds[name])}")
    truth = {k: float(v) for k, v in doc.get("truth", {}).items()}
    recovery = {k: float(v) for k, v in doc.get("recovery", {}).items()}
    n = doc.get("max_evaluations", 6)
    if not isinstance(n, int) or n < 2:
        raise CalibrationError(f"{where}: max_evaluations = {n!r}: an integer >= 2 (per step)")
    return FitSpec(case, float(sigma), list(seeds), targets, start, bounds, truth, recovery, n, where)


def targets_toml(case: str, confining_stress: float, seeds, means: Mapping[str, float],
                 tolerances: Mapping[str, tuple[str, float]], *, start: Mapping[str, float] | None = None,
                 truth: Mapping[str, float] | None = None, recovery: Mapping[str, float] | None = None) -> str:
    """The text of a targets file: ``means`` (target -> value) with ``tolerances`` (target ->
    ("tolerance" | "rel_tolerance", amount)); ``truth`` / ``recovery`` for a recovery test."""
    lines = [f"case = {json.dumps(str(case))}", f"confining_stress = {float(confining_stress)!r}",
             f"seeds = {list(int(s) for s in seeds)}", "", "[targets]"]
    for name, value in means.items():
        kind, amount = tolerances[name]
        lines.append(f"{name} = {{ value = {float(value)!r}, {kind} = {float(amount)!r} }}  # {UNITS[name]}")
    for title, table in (("start", start), ("truth", truth), ("recovery", recovery)):
        if table:
            lines += ["", f"[{title}]"] + [f"{k} = {float(v)!r}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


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


# ------------------------------------------------------------------------------------------------
# the commands
def _engine_list(choice: str) -> tuple[str, ...]:
    return ENGINES if choice == "both" else (choice,)


def study_command(args) -> int:
    """``demval calibrate study CASE --param NAME=v1,v2 ... --seeds N --engine E --out DIR``."""
    try:
        families = study_families(parse_params(args.param))
    except CalibrationError as exc:
        print(f"demval: {exc}", flush=True)
        return 2
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    ens = Ensembles(args.case, args.out, seeds=seeds, base=args.set or [], strict=False,
                    runner=sweep_runner(Path(args.out), workers=args.workers, scheduler=args.scheduler))
    try:
        result = run_study(args.case, args.out, families=families, engines=_engine_list(args.engine),
                           report=args.report, ensembles=ens)
    finally:
        ens.close()
    for t in result["trends"]:
        print(f"{t['family']:16s} {t['engine']:5s} {t['metric']:14s} "
              + "  ".join(f"{m:.4g}±{s:.2g}" for m, s in zip(t["means"], t["spreads"])) + f"   slope {t['slope']:.4g}")
    print(f"{result['simulations']} simulations run, {result['reused']} found finished: "
          f"{', '.join(str(f) for f in result['files'][-1:])}")
    return 0


def fit_command(args) -> int:
    """``demval calibrate fit TARGETS.toml [--engine ref] [--check-yade] --out DIR``; exit 1 when a
    target is missed on an engine."""
    try:
        spec = read_targets(args.targets)
    except CalibrationError as exc:
        print(f"demval: {exc}", flush=True)
        return 2
    ens = Ensembles(spec.case, args.out, seeds=spec.seeds,
                    runner=sweep_runner(Path(args.out), workers=args.workers, scheduler=args.scheduler))
    try:
        result = run_fit(spec, ens, engine=args.engine, check_yade=args.check_yade)
    finally:
        ens.close()
    _, md = write_fit_report(result, Path(args.report or args.out) / "calibration")
    print(", ".join(f"{k} = {v:.4g}" for k, v in result["parameters"].items()))
    for eng, vals in result["achieved"].items():
        print(f"{eng}: " + "; ".join(f"{n} {v['mean']:.4g} (target {v['target']:.4g} ± {v['tolerance']:.3g}) "
                                     f"{'ok' if v['within'] else 'MISSED'}" for n, v in vals.items()))
    print(f"{result['simulations']} simulations, {result['elapsed_s']:.0f} s: {md}")
    return 0 if all(v["within"] for vals in result["achieved"].values() for v in vals.values()) else 1
