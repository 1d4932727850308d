"""Comparisons of refdem with YADE, each giving :class:`Check` rows with their tolerance.

* :func:`exact` — elementary cases: record by record, per body quantity, max |a − b| / max |b|;
* :func:`window` — laboratory tests from a shared packing: per quantity, over the records both
  engines took at the same step with 0 < strain <= the window, max |a − b| / max |b|; also how far
  along the curve the agreement holds (:func:`agreement_until`);
* :func:`ensemble_checks` — per metric, mean ± 95 % interval per engine, the difference of means
  against the YADE-vs-YADE noise floor (:mod:`validation.ensemble`);
* :func:`analytic` — the error against a closed form (:mod:`validation.analytic`);
* :func:`single_metrics` — the metrics of one packing per engine, shown but not judged (past the
  window the engines diverge by chaos: only ensembles can judge them).

Tolerances: :mod:`validation.tolerances`. A comparison that compares nothing fails.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from validation import analytic_hertz, tolerances as tol
from validation.analytic import reference_for
from validation.ensemble import ALPHA, judge, summarize
from validation.metrics import metric_table

QUANTITIES = ("pos", "vel", "angvel", "force", "torque")
#: the curves compared in the shared-state window, by kind: (strain series, quantities)
WINDOW_SERIES = {"triaxial": ("strain_axial", ("q", "strain_vol")),
                 "biaxial": ("strain_axial", ("q", "strain_vol")),
                 "shear": ("shear_strain", ("stress_ratio", "height"))}


@dataclass
class Check:
    """One judged (or shown) comparison.

    ``value`` is the measured relative difference or error, ``tolerance`` its limit; ``passed`` is
    None for rows shown but not judged. ``values`` holds per-engine numbers for metric rows.
    """

    kind: str  # status | exact | window | ensemble | analytic | metric
    name: str
    value: float | None
    tolerance: float | None
    passed: bool | None
    detail: str = ""
    values: dict = field(default_factory=dict)

    @property
    def margin(self) -> float | None:
        """value / tolerance (> 1 fails)."""
        if self.value is None or not self.tolerance or not np.isfinite(self.value):
            return None
        return self.value / self.tolerance


def relative(a, b) -> float:
    """max |a − b| / max |b| of equal-shape arrays (max |a| when b is all zero)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    diff = float(np.max(np.abs(a - b))) if a.size else 0.0
    return diff / scale if scale > 0 else diff


def status(results: dict) -> list[Check]:
    return [Check("status", f"{e} status", None, None, r.status == "ok", r.attrs.get("message", "") or "ok")
            for e, r in results.items()]


def exact(ref, yade, tolerance: tol.Tolerance = tol.EXACT) -> list[Check]:
    """Record-by-record comparison of every body quantity (both files must hold bodies)."""
    if not ref.bodies or not yade.bodies or ref.bodies["pos"].shape != yade.bodies["pos"].shape:
        return [Check("exact", "bodies", None, tolerance.value, False, "nothing compared: bodies not recorded alike")]
    return [Check("exact", q, d, tolerance.value, bool(d <= tolerance.value))
            for q in QUANTITIES for d in [relative(ref.bodies[q], yade.bodies[q])]]


def shared_records(ref, yade, strain_key: str, upto: float | None):
    """Steps recorded by both with 0 < strain <= upto (None: every shared step > 0)."""
    a, b = ref.series.set_index("step"), yade.series.set_index("step")
    steps = a.index.intersection(b.index)
    steps = [k for k in steps if k > 0 and (upto is None or a.at[k, strain_key] <= upto)]
    return a.loc[steps], b.loc[steps]


def agreement_until(ref, yade, strain_key: str, key: str, tolerance: float) -> float:
    """The strain up to which |a − b| / max_so_far |b| <= tolerance on shared steps (NaN: none)."""
    a, b = shared_records(ref, yade, strain_key, None)
    if not len(a):
        return float("nan")
    x, y = a[key].to_numpy(float), b[key].to_numpy(float)
    scale = np.maximum.accumulate(np.abs(y))
    bad = np.flatnonzero(np.abs(x - y) > tolerance * np.where(scale > 0, scale, 1.0))
    strain = a[strain_key].to_numpy(float)
    if not len(bad):
        return float(strain[-1])
    return float(strain[bad[0] - 1]) if bad[0] > 0 else 0.0


def window(ref, yade, kind: str, upto: float | None = None, tolerance: tol.Tolerance = tol.WINDOW) -> list[Check]:
    """The shared-state window of a laboratory test (quantities of :data:`WINDOW_SERIES`)."""
    strain_key, keys = WINDOW_SERIES[kind]
    upto = tol.WINDOW_STRAIN[kind] if upto is None else upto
    a, b = shared_records(ref, yade, strain_key, upto)
    if len(a) < 2:
        return [Check("window", k, None, tolerance.value, False,
                      f"nothing compared: {len(a)} shared records in 0 < {strain_key} <= {upto:g}") for k in keys]
    out = []
    for k in keys:
        d = relative(a[k], b[k])
        until = agreement_until(ref, yade, strain_key, k, tolerance.value)
        out.append(Check("window", k, d, tolerance.value, bool(d <= tolerance.value),
                         f"{len(a)} records, {strain_key} <= {upto:g}; agreement to {tolerance.value:g} "
                         f"holds to {strain_key} = {until:.4g}"))
    return out


def analytic(case, results: dict) -> list[Check]:
    """Error against the closed form of the case (none when it poses none)."""

    # the linear closed forms do not apply to another contact law: each law has its own module
    ref = reference_for(case) if case.contact.model == "linear" else analytic_hertz.reference_for(case)
    if ref is None:
        return []
    name, errors = ref
    limit = tol.ANALYTIC.get(name)
    out = []
    for e, res in results.items():
        try:
            errs = errors(case, res)
        except (ValueError, KeyError) as exc:
            out.append(Check("analytic", f"{name} ({e})", None, limit and limit.value, False, f"not measurable: {exc}"))
            continue
        worst = max(errs, key=errs.get)
        v = float(errs[worst])
        out.append(Check("analytic", f"{name} ({e})", v, limit and limit.value, bool(limit and v <= limit.value),
                         f"worst: {worst}; " + ", ".join(f"{k} {x:.2e}" for k, x in errs.items()),
                         values={e: errs}))
    return out


def single_metrics(kind: str, per_engine: dict[str, dict]) -> list[Check]:
    """Metrics of one packing per engine: shown with their difference, not judged."""
    out = []
    for m in metric_table(kind):
        vals = {e: per_engine[e][m.name] for e in per_engine}
        diff = abs(vals["ref"] - vals["yade"]) if {"ref", "yade"} <= set(vals) else None
        out.append(Check("metric", m.name, diff, None, None, "one packing per engine: not judged (chaos past the window)",
                         values=vals))
    return out


def ensemble_checks(kind: str, per_engine: dict[str, list[dict]]) -> list[Check]:
    """Per metric: refdem vs YADE means against the YADE-vs-YADE noise floor.

    ``per_engine``: {"ref": [metrics per seed], "yade": [...], "yade_b": [...]}. A metric undefined
    (NaN) for some members is judged on the others; with fewer than
    :data:`validation.tolerances.ENSEMBLE_MIN_MEMBERS` on a side it is shown, not judged.
    """
    out = []
    for m in metric_table(kind):
        vals = {e: np.array([r[m.name] for r in runs], float) for e, runs in per_engine.items()}
        vals = {e: v[np.isfinite(v)] for e, v in vals.items()}
        n = min(len(v) for v in vals.values())
        if n < tol.ENSEMBLE_MIN_MEMBERS:
            why = ("undefined for most packings" if n < 2 else
                   f"{n} packings per ensemble, fewer than {tol.ENSEMBLE_MIN_MEMBERS}: a limit that cannot fail")
            out.append(Check("ensemble", m.name, None, None, None, f"{why}: not judged",
                             values={e: (float(np.mean(v)) if len(v) else float("nan"),
                                         summarize(v).half_width if len(v) >= 2 else float("nan"), len(v))
                                     for e, v in vals.items()}))
            continue
        s = {e: summarize(v) for e, v in vals.items()}
        j = judge(s["ref"], s["yade"], s["yade_b"])
        out.append(Check("ensemble", m.name, j["difference"], j["noise_floor"], j["passed"],
                         f"|mean ref - mean yade| <= t se (Welch, alpha {ALPHA:g}, YADE scatter pooled from two "
                         f"ensembles); YADE vs YADE: {j['yade_difference']:.4g} (limit {j['yade_limit']:.4g})",
                         values={e: (v.mean, v.half_width, v.n) for e, v in s.items()}))
    return out
