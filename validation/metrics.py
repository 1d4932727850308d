"""Metrics of laboratory curves, each with its definition, from the series of a results file.

Everything is **compression positive** (docs/results.md): axial strain ε1 (``strain_axial``,
shortening), lateral strain ε3 (``strain_lateral``, negative when the sample bulges), volumetric
strain εv (``strain_vol``, positive = contraction), stresses σ1 = ``stress_yy`` (the loading axis
is y), σ3 = (``stress_xx`` + ``stress_zz``)/2 in the triaxial test and ``stress_xx`` in the 2D
biaxial test, deviator q = σ1 − σ3 (``q``). The 2D analogues use the same definitions: biaxial
stresses are per unit length (N/m) and εv = ε1 + ε3 (the series already hold this).

Triaxial and biaxial (:data:`LAB_METRICS`); "the start" is the first record of the run, "the
initial part" the records before the peak whose q − q0 is at most ``INITIAL_FRACTION`` of the
rise to the peak:

* ``E_initial`` — least-squares slope of q on ε1 over the initial part (Δσ1 = Δq at constant σ3);
* ``E50`` — secant modulus (q50 − q0)/ε1(q50) at q50 = q0 + (q_peak − q0)/2, first crossing
  interpolated linearly between records;
* ``poisson`` — ν = −dε3/dε1, least-squares slope over the initial part;
* ``peak_q``, ``strain_at_peak`` — largest q and ε1 there;
* ``residual_q`` — mean q over the last ``RESIDUAL_FRACTION`` of the ε1 range;
* ``phi_peak``, ``phi_residual`` — Mohr–Coulomb friction angle sin φ = (R − 1)/(R + 1) from the
  principal stress ratio R = σ1/σ3, at its largest value and its mean over the residual range;
* ``psi`` — dilatancy angle sin ψ = −r/(2 − r) with r = dεv/dε1 the least-squares slope over
  ε1 ∈ [ε_pt, ε_pt + ``DILATANCY_WINDOW``] after the phase transition ε_pt (largest contraction,
  where dεv/dε1 = 0). Triaxial: sin ψ = −(ε̇1 + 2ε̇3)/(ε̇1 − 2ε̇3) with ε̇v = ε̇1 + 2ε̇3; plane
  (biaxial): −(ε̇1 + ε̇3)/(ε̇1 − ε̇3) with ε̇v = ε̇1 + ε̇3; both are −r/(2 − r). Undefined (NaN)
  when fewer than ``MIN_RECORDS`` records follow the transition (a sample that contracts to the end);
* ``final_strain_vol`` — εv at the last record.

Simple shear (:data:`SHEAR_METRICS`; u/h = ``shear_strain``, T/N = ``stress_ratio``):

* ``peak_ratio``, ``shear_strain_at_peak`` — largest T/N and u/h there;
* ``residual_ratio`` — mean T/N over the last ``RESIDUAL_FRACTION`` of the u/h range;
* ``phi_peak``, ``phi_residual`` — friction angle of the box, tan φ = T/N, at the peak and residual;
* ``dilation`` — (h_end − h0)/h0 (``height``; positive when the sample dilates);
* ``dilation_rate`` — dh/du, least-squares slope of height on shear displacement over the residual
  range (the tangent of the box's dilatancy angle).

``metrics(results)`` returns the metrics of a results file's kind; every function here takes plain
arrays, so it can be tested on curves with known answers (tests/test_metrics.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the initial (quasi-elastic) part: records before the peak with q - q0 <= this x (q_peak - q0)
INITIAL_FRACTION = 0.3
#: the residual part: the last fraction of the strain range
RESIDUAL_FRACTION = 0.1
#: the strain window after the phase transition over which the dilatancy is fitted
DILATANCY_WINDOW = 0.03
#: fewest records a least-squares slope is fitted on
MIN_RECORDS = 3


@dataclass(frozen=True)
class Metric:
    """A named scalar of a curve: ``unit`` (``"stress"`` is Pa in 3D and N/m in 2D), a label."""

    name: str
    unit: str
    label: str


LAB_METRICS = (
    Metric("E_initial", "stress", "initial Young's modulus"),
    Metric("E50", "stress", "secant modulus at 50 % of the peak"),
    Metric("poisson", "-", "Poisson's ratio (initial)"),
    Metric("peak_q", "stress", "peak deviator q"),
    Metric("strain_at_peak", "-", "axial strain at the peak"),
    Metric("residual_q", "stress", "residual deviator q"),
    Metric("phi_peak", "deg", "peak friction angle"),
    Metric("phi_residual", "deg", "residual friction angle"),
    Metric("psi", "deg", "dilatancy angle"),
    Metric("final_strain_vol", "-", "volumetric strain at the end"),
)
SHEAR_METRICS = (
    Metric("peak_ratio", "-", "peak T/N"),
    Metric("shear_strain_at_peak", "-", "u/h at the peak"),
    Metric("residual_ratio", "-", "residual T/N"),
    Metric("phi_peak", "deg", "peak friction angle atan(T/N)"),
    Metric("phi_residual", "deg", "residual friction angle"),
    Metric("dilation", "-", "height change (h_end - h0)/h0"),
    Metric("dilation_rate", "-", "dh/du over the residual range"),
)


def metric_table(kind: str) -> tuple[Metric, ...]:
    """The metrics of a laboratory kind (``triaxial``, ``biaxial`` or ``shear``)."""
    if kind == "shear":
        return SHEAR_METRICS
    if kind in ("triaxial", "biaxial"):
        return LAB_METRICS
    raise ValueError(f"no curve metrics for kind {kind!r} (allowed: triaxial, biaxial, shear)")


def unit_of(metric: Metric, kind: str) -> str:
    if metric.unit == "stress":
        return "N/m" if kind == "biaxial" else "Pa"
    return metric.unit


# --- building blocks ---------------------------------------------------------------------------
def slope(x, y) -> float:
    """Least-squares slope dy/dx of (N,) arrays; NaN below MIN_RECORDS points or with x constant."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < MIN_RECORDS or np.ptp(x) == 0:
        return float("nan")
    xm = x - x.mean()
    return float(xm @ (y - y.mean()) / (xm @ xm))


def first_crossing(x, y, level: float) -> float:
    """x where y first reaches ``level`` (linear interpolation between records); NaN if never."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    k = np.flatnonzero(y >= level)
    if len(k) == 0:
        return float("nan")
    k = int(k[0])
    if k == 0:
        return float(x[0])
    f = (level - y[k - 1]) / (y[k] - y[k - 1])
    return float(x[k - 1] + f * (x[k] - x[k - 1]))


def residual_mask(x) -> np.ndarray:
    """Records in the last RESIDUAL_FRACTION of the range of x (the last record at least)."""
    x = np.asarray(x, float)
    return x >= x[-1] - RESIDUAL_FRACTION * (x[-1] - x[0])


def friction_angle_from_ratio(ratio) -> float:
    """Mohr–Coulomb φ [deg] from the principal stress ratio R = σ1/σ3: sin φ = (R − 1)/(R + 1)."""
    r = float(ratio)
    return float(np.degrees(np.arcsin(np.clip((r - 1.0) / (r + 1.0), -1.0, 1.0))))


def dilatancy_angle(rate: float) -> float:
    """ψ [deg] from r = dεv/dε1 (compression positive): sin ψ = −r/(2 − r) (module docstring)."""
    if not np.isfinite(rate):
        return float("nan")
    return float(np.degrees(np.arcsin(np.clip(-rate / (2.0 - rate), -1.0, 1.0))))


# --- the laboratory metrics ----------------------------------------------------------------------
def initial_part(e1, q) -> np.ndarray:
    """Mask of the initial part: records up to the peak with q − q0 <= INITIAL_FRACTION (q_peak − q0),
    extended to MIN_RECORDS records when the curve rises faster than it is recorded."""
    q = np.asarray(q, float)
    k = int(np.argmax(q))
    above = np.flatnonzero(q[: k + 1] - q[0] > INITIAL_FRACTION * (q[k] - q[0]))
    n = int(above[0]) if len(above) else k + 1  # records before the first one above the level
    mask = np.zeros(len(q), bool)
    mask[: max(n, min(MIN_RECORDS, k + 1))] = True
    return mask


def lab_curve_metrics(e1, q, ev, e3, s1, s3) -> dict[str, float]:
    """The metrics of :data:`LAB_METRICS` from (N,) arrays (module docstring for definitions)."""
    e1, q, ev, e3, s1, s3 = (np.asarray(a, float) for a in (e1, q, ev, e3, s1, s3))
    k = int(np.argmax(q))
    init = initial_part(e1, q)
    q50 = q[0] + 0.5 * (q[k] - q[0])
    e50 = first_crossing(e1[: k + 1], q[: k + 1], q50)
    ratio = np.divide(s1, s3, out=np.full_like(s1, np.nan), where=s3 > 0)
    tail = residual_mask(e1)
    k_pt = int(np.argmax(ev))
    after = (e1 >= e1[k_pt]) & (e1 <= e1[k_pt] + DILATANCY_WINDOW)
    return dict(
        E_initial=slope(e1[init], q[init]),
        E50=float((q50 - q[0]) / (e50 - e1[0])) if np.isfinite(e50) and e50 > e1[0] else float("nan"),
        poisson=-slope(e1[init], e3[init]),
        peak_q=float(q[k]),
        strain_at_peak=float(e1[k]),
        residual_q=float(q[tail].mean()),
        phi_peak=friction_angle_from_ratio(np.nanmax(ratio)),
        phi_residual=friction_angle_from_ratio(np.nanmean(ratio[tail])),
        psi=dilatancy_angle(slope(e1[after], ev[after])),
        final_strain_vol=float(ev[-1]),
    )


def shear_curve_metrics(gamma, ratio, height, disp) -> dict[str, float]:
    """The metrics of :data:`SHEAR_METRICS` from (N,) arrays u/h, T/N, height [m], u [m]."""
    gamma, ratio, height, disp = (np.asarray(a, float) for a in (gamma, ratio, height, disp))
    k = int(np.nanargmax(ratio))
    tail = residual_mask(gamma)
    residual = float(np.nanmean(ratio[tail]))
    return dict(
        peak_ratio=float(ratio[k]),
        shear_strain_at_peak=float(gamma[k]),
        residual_ratio=residual,
        phi_peak=float(np.degrees(np.arctan(ratio[k]))),
        phi_residual=float(np.degrees(np.arctan(residual))),
        dilation=float((height[-1] - height[0]) / height[0]),
        dilation_rate=slope(disp[tail], height[tail]),
    )


# --- from a results file ---------------------------------------------------------------------------
def kind_of(results) -> str:
    """``triaxial``, ``biaxial`` or ``shear`` from the results' ``kind`` attribute, else its series."""
    kind = results.attrs.get("kind")
    if kind in ("triaxial", "biaxial", "shear"):
        return kind
    s = results.series
    if "stress_ratio" in s:
        return "shear"
    if "q" in s:
        return "biaxial" if not np.any(s["strain_z"].to_numpy()) else "triaxial"
    raise ValueError(f"{results.path or 'results'}: not a laboratory test (no q or stress_ratio series)")


def loading_records(series):
    """The records of the run's last stage with strain past its start (the loading curve)."""
    if "stage" in series and len(series):
        series = series[series["stage"] == series["stage"].iloc[-1]]
    return series.reset_index(drop=True)


def metrics(results, kind: str | None = None) -> dict[str, float]:
    """Curve metrics of a laboratory results file (module docstring)."""
    kind = kind or kind_of(results)
    s = loading_records(results.series)
    if len(s) < MIN_RECORDS:
        raise ValueError(f"{results.path or 'results'}: {len(s)} records of loading, need {MIN_RECORDS}")
    if kind == "shear":
        return shear_curve_metrics(s["shear_strain"], s["stress_ratio"], s["height"], s["shear_disp"])
    s3 = s["stress_xx"] if kind == "biaxial" else 0.5 * (s["stress_xx"] + s["stress_zz"])
    return lab_curve_metrics(s["strain_axial"], s["q"], s["strain_vol"], s["strain_lateral"], s["stress_yy"], s3)
