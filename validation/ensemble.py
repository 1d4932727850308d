"""Ensemble agreement of laboratory tests: past the deterministic window, compare statistics.

For a case and a set of seeds each seed is its own packing; both engines run every packing, and a
second YADE ensemble (other seeds) measures the noise floor. Per metric:

    mean and the 95 % confidence half-width (Student t) of each engine's ensemble;
    the refdem - YADE difference of means is judged against the scatter between packings that
    two YADE ensembles measure (:func:`judge`: a Welch test at ALPHA).

Metrics from a results file: peak q, axial strain at the peak, residual q (mean q over the last
10 % of axial strain), volumetric strain at the end; for the shear box, validation.metrics' peak and
residual T/N, the shear strain at the peak and the dilation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from demval.results import read_results
from validation.metrics import kind_of, metrics, residual_mask
from validation.runner import case_tasks, run_tasks
from validation.tolerances import ENSEMBLE_ALPHA as ALPHA, NOISE_SEED_OFFSET

#: metrics of the triaxial and biaxial tests that ``demval ensemble`` prints (all of
#: :mod:`validation.metrics` are judged in the report)
METRICS = ("peak_q", "strain_at_peak", "residual_q", "final_strain_vol")
#: the shear box's (validation.metrics.shear_curve_metrics names)
SHEAR_METRICS = ("peak_ratio", "shear_strain_at_peak", "residual_ratio", "dilation")


def run_metrics(res) -> dict[str, float]:
    """The ensemble metrics of one results file: :func:`curve_metrics` of a triaxial or biaxial
    curve, :data:`SHEAR_METRICS` of validation.metrics for the shear box."""
    if kind_of(res) == "shear":
        m = metrics(res, "shear")
        return {k: float(m[k]) for k in SHEAR_METRICS}
    return curve_metrics(res.series)


def curve_metrics(series) -> dict[str, float]:
    """The :data:`METRICS` of a triaxial or biaxial curve (definitions in validation.metrics)."""
    e = series["strain_axial"].to_numpy(float)
    q = series["q"].to_numpy(float)
    k = int(np.argmax(q))
    tail = residual_mask(e)
    return dict(peak_q=float(q[k]), strain_at_peak=float(e[k]), residual_q=float(q[tail].mean()),
                final_strain_vol=float(series["strain_vol"].iloc[-1]))


@dataclass
class Summary:
    """Mean, 95 % confidence half-width of the mean (Student t), sample standard deviation, size."""

    mean: float
    half_width: float
    n: int
    sd: float = 0.0


def summarize(values) -> Summary:
    v = np.asarray(values, float)
    n = len(v)
    if n < 2:
        raise ValueError("an ensemble needs at least two members")
    sd = float(v.std(ddof=1))
    return Summary(float(v.mean()), float(stats.t.ppf(0.975, n - 1) * sd / np.sqrt(n)), n, sd)


def judge(ref: Summary, yade: Summary, yade_b: Summary, alpha: float = ALPHA) -> dict:
    """refdem vs YADE for one metric, against the noise floor measured by two YADE ensembles.

    The YADE scatter between packings, s_Y, is pooled from both YADE ensembles (2n - 2 degrees of
    freedom: the measured noise floor). Under "the engines agree" the difference of the means
    of refdem and YADE has the standard error se = sqrt(s_ref^2 / n_ref + s_Y^2 / n_yade); it
    passes when |mean_ref - mean_yade| <= t_(1 - alpha/2, df) se (Welch, Satterthwaite's df).
    ``yade_difference`` is the YADE-vs-YADE difference of means with its own limit
    t sqrt(s_Y^2 (1/n_yade + 1/n_yade_b)): what chance alone gives, shown beside.
    """
    dof_y = yade.n + yade_b.n - 2
    s2_y = ((yade.n - 1) * yade.sd**2 + (yade_b.n - 1) * yade_b.sd**2) / dof_y
    a, b = ref.sd**2 / ref.n, s2_y / yade.n
    se = float(np.sqrt(a + b))
    dof = (a + b) ** 2 / (a**2 / (ref.n - 1) + b**2 / dof_y) if a + b > 0 else dof_y
    crit = float(stats.t.ppf(1.0 - alpha / 2.0, dof))
    # a floor of round-off size, for metrics that do not scatter at all between packings
    limit = max(crit * se, 1e-9 * max(abs(ref.mean), abs(yade.mean)))
    diff = abs(ref.mean - yade.mean)
    yy = abs(yade.mean - yade_b.mean)
    yy_limit = float(stats.t.ppf(1.0 - alpha / 2.0, dof_y) * np.sqrt(s2_y * (1 / yade.n + 1 / yade_b.n)))
    return dict(difference=diff, noise_floor=limit, passed=bool(diff <= limit), yade_difference=yy,
                yade_limit=yy_limit)


def compare(per_engine: dict[str, list[dict]]) -> dict[str, dict]:
    """per_engine: {"ref": [metrics...], "yade": [...], "yade_b": [...]} -> per metric verdicts."""
    out = {}
    names = [m for m in (*METRICS, *SHEAR_METRICS) if all(m in r for runs in per_engine.values() for r in runs)]
    for m in names:
        s = {e: summarize([r[m] for r in runs]) for e, runs in per_engine.items()}
        out[m] = dict(ref=s["ref"], yade=s["yade"], yade_b=s["yade_b"], **judge(s["ref"], s["yade"], s["yade_b"]))
    return out


def run_ensemble(case_name: str, seeds, out_dir, *, overrides=(), progress=True, jobs: int = 2) -> dict:
    """Run ``case_name`` for each seed on refdem and YADE, and a second YADE ensemble on seeds +
    NOISE_SEED_OFFSET, ``jobs`` runs at a time (:mod:`validation.runner`)."""

    seeds = [int(s) for s in seeds]
    noise = [s + NOISE_SEED_OFFSET for s in seeds]
    tasks = case_tasks(case_name, out_dir, overrides=overrides, seeds=seeds, noise_seeds=noise)
    done = run_tasks(tasks, jobs=jobs, progress=progress)
    per = {"ref": [], "yade": [], "yade_b": []}
    for t, outcome in done.items():
        if t.engine == "prepare":
            continue
        if outcome.error:
            raise RuntimeError(f"{t.label}: {outcome.error}")
        res = read_results(outcome.path)
        if res.status != "ok":
            raise RuntimeError(f"{t.label}: {res.status}: {res.attrs['message']}")
        label = "yade_b" if t.seed in noise and t.engine == "yade" else t.engine
        per[label].append(run_metrics(res))
    return dict(runs=per, comparison=compare(per))
