"""Run time against error of a sweep: errors against a converged reference, Pareto fronts, the
cheapest settings that reach a target error.

For a laboratory case each run gives curves y(x) of its loading stages (:data:`CURVES`: q and
the volumetric strain against the axial strain for the triaxial and biaxial tests, the stress
ratio and the height against the shear strain for the shear box). The error of a curve is

    e_y = sqrt(mean_k (y(x_k) - y_ref(x_k))^2) / max_k |y_ref(x_k)|,   x_k uniform on [x0, x_w]

(a normalised RMS difference on ``POINTS`` abscissae up to the window end x_w), and the error of a
run is the largest of its curves' errors. Beyond a few tenths of a percent of strain a 200-sphere
sample is chaotic (yade-formulas §10: 1e-12 m/s in one velocity gives 1e-3 in q at 1.6 % and 3 % at
2.5 %), so a single-sample reference is meaningful only on a window of small strain; past it,
compare ensembles: put ``seed`` on the grid and curves are averaged over the seeds of each point
(and of the reference) before the error is taken.

The reference of a sweep is the grid point with every *convergence axis* (:data:`CONVERGENCE_AXES`:
the time-step factor and the strain rate / inertial number) at its smallest value and every
other axis at its first listed value; each engine is compared with its own reference. The cost of
a run is its wall time (``wall_time_s`` of the results file).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from demval.case import load_case
from demval.contract.contact_physics import frictional_contact_physics
from demval.engines import run_rk4, run_to
from demval.resolve import material_table, resolve
from demval.results import read_results
from validation import analytic
from validation.analytic import reference_for

#: kind -> (abscissa series, curve series)
CURVES = {
    "triaxial": ("strain_axial", ("q", "strain_vol")),
    "biaxial": ("strain_axial", ("q", "strain_vol")),
    "shear": ("shear_strain", ("stress_ratio", "height")),
}
#: axes whose smallest value is the converged end (smaller dt, slower loading)
CONVERGENCE_AXES = ("dt_factor", "numerics.dt_factor", "I")
#: abscissae of the error integral
POINTS = 200
#: target errors of the recommendations
TARGETS = (1e-2, 1e-3)


# ------------------------------------------------------------------------------------------------
# curves and errors
def curves_of(series: pd.DataFrame, kind: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """x (R,) and each curve (R,) of a results series, with the x of the first record as 0."""
    xname, ynames = CURVES[kind]
    missing = [n for n in (xname, *ynames) if n not in series]
    if missing:
        raise KeyError(f"results series lack {', '.join(missing)} (kind {kind!r} needs {xname}, {', '.join(ynames)})")
    x = series[xname].to_numpy(float)
    return x - x[0], {n: series[n].to_numpy(float) for n in ynames}


def resample(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """y(x) linearly interpolated at ``grid`` (x sorted by value first; NaN beyond the data)."""
    order = np.argsort(x, kind="stable")
    return np.interp(grid, x[order], y[order], left=np.nan, right=np.nan)


def mean_curves(members: list[tuple[np.ndarray, dict]], grid: np.ndarray) -> dict[str, np.ndarray]:
    """Ensemble mean of several runs' curves on ``grid`` (NaN where any member has no data)."""
    names = members[0][1].keys()
    return {n: np.mean([resample(x, c[n], grid) for x, c in members], axis=0) for n in names}


def curve_errors(run: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> dict[str, float]:
    """Normalised RMS error of each curve (both on the same grid); NaN if the run is incomplete."""
    out = {}
    for name, r in ref.items():
        y = run[name]
        ok = np.isfinite(r)
        if not ok.any() or not np.isfinite(y[ok]).all():
            out[name] = float("nan")
            continue
        scale = float(np.max(np.abs(r[ok])))
        out[name] = float(np.sqrt(np.mean((y[ok] - r[ok]) ** 2)) / scale) if scale > 0 else float("nan")
    return out


# ------------------------------------------------------------------------------------------------
# a sweep's table
def _axes(row: dict) -> dict:
    return {k[5:]: v for k, v in row.items() if k.startswith("axis:") and v == v}


def reference_axes(rows: list[dict]) -> dict:
    """The reference point of a sweep (see the module docstring); ``seed`` is left out."""
    values: dict[str, list] = {}
    for row in rows:
        for k, v in _axes(row).items():
            if k != "seed" and v not in values.setdefault(k, []):
                values[k].append(v)
    return {k: (min(v) if k in CONVERGENCE_AXES else v[0]) for k, v in values.items()}


def analyse(rows: list[dict], kind: str, *, window: float, reader=None) -> pd.DataFrame:
    """The sweep table with errors: one row per grid point (seeds averaged) and engine.

    Columns: the axes, ``engine``, ``status`` (``ok`` when every member is), ``seeds``,
    ``wall_time_s`` (mean over seeds), ``steps``, ``err_<curve>`` and ``error`` (the largest),
    ``reference`` (True on the reference point). ``window`` is the end x_w of the compared
    abscissa range (e.g. 0.01 = 1 % axial strain).
    """
    reader = reader or (lambda path: read_results(path).series)
    grid = np.linspace(0.0, window, POINTS)
    ref_axes = reference_axes(rows)
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        point = {k: v for k, v in _axes(row).items() if k != "seed"}
        groups.setdefault((row["engine"], tuple(sorted(point.items()))), []).append(row)
    curves = {}
    for key, members in groups.items():
        good = [m for m in members if m["status"] == "ok"]
        if len(good) == len(members):
            try:
                curves[key] = mean_curves([curves_of(reader(m["path"]), kind) for m in good], grid)
            except KeyError:
                curves[key] = None
    table = []
    for (engine, point), members in groups.items():
        point = dict(point)
        ref_key = (engine, tuple(sorted(ref_axes.items())))
        ref = curves.get(ref_key)
        mine = curves.get((engine, tuple(sorted(point.items()))))
        errs = curve_errors(mine, ref) if (mine is not None and ref is not None) else {n: float("nan") for n in CURVES[kind][1]}
        bad = [m for m in members if m["status"] != "ok"]
        table.append(dict(
            engine=engine, **point, seeds=len(members),
            status="ok" if not bad else bad[0]["status"], message=bad[0]["message"] if bad else "",
            wall_time_s=float(np.mean([m["wall_time_s"] for m in members])),
            steps=int(np.mean([m["steps"] for m in members])),
            **{f"err_{n}": e for n, e in errs.items()},
            error=float(np.max(list(errs.values()))) if all(np.isfinite(list(errs.values()))) else float("nan"),
            reference=point == ref_axes,
        ))
    return pd.DataFrame(table)


def pareto_front(cost: np.ndarray, error: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points (no other point is both cheaper and more accurate),
    sorted by cost. NaN errors are never on the front."""
    idx = [i for i in np.argsort(cost, kind="stable") if np.isfinite(error[i]) and np.isfinite(cost[i])]
    front, best = [], np.inf
    for i in idx:
        if error[i] < best:
            front.append(i)
            best = error[i]
    return np.array(front, dtype=int)


def cheapest(table: pd.DataFrame, target: float) -> pd.Series | None:
    """The least-cost non-reference row whose error is at most ``target`` (None if none)."""
    ok = table[(table["error"] <= target) & ~table["reference"]]
    return None if ok.empty else ok.loc[ok["wall_time_s"].idxmin()]


# ------------------------------------------------------------------------------------------------
# outputs
def axis_columns(table: pd.DataFrame) -> list[str]:
    fixed = {"engine", "seeds", "status", "message", "wall_time_s", "steps", "error", "reference"}
    return [c for c in table.columns if c not in fixed and not c.startswith("err_")]


def plot_pareto(table: pd.DataFrame, path: Path, title: str) -> Path:
    """Error against wall time, one panel per engine, the Pareto front joined, the targets dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    engines = list(dict.fromkeys(table["engine"]))
    fig, axes = plt.subplots(1, len(engines), figsize=(5.5 * len(engines), 4.2), squeeze=False)
    axes_cols = axis_columns(table)
    for ax, engine in zip(axes[0], engines):
        t = table[(table["engine"] == engine) & ~table["reference"]].reset_index(drop=True)
        cost, err = t["wall_time_s"].to_numpy(float), t["error"].to_numpy(float)
        ax.scatter(cost, err, s=22, color="0.5", label="runs")
        front = pareto_front(cost, err)
        if len(front):
            ax.plot(cost[front], err[front], "o-", color="C3", label="Pareto front")
            for i in front:
                ax.annotate(", ".join(f"{c}={t.loc[i, c]:g}" for c in axes_cols), (cost[i], err[i]),
                            fontsize=6, xytext=(3, 3), textcoords="offset points")
        for target in TARGETS:
            ax.axhline(target, ls="--", lw=0.8, color="k")
        # log axes need a positive point to show (a grid whose errors are all 0 or NaN has none)
        shown = np.isfinite(cost) & np.isfinite(err) & (cost > 0) & (err > 0)
        if shown.any():
            ax.set_xscale("log")
            ax.set_yscale("log")
        else:
            ax.text(0.5, 0.5, "no positive finite error to plot", transform=ax.transAxes, ha="center")
        ax.set_xlabel("wall time per run [s]")
        ax.set_ylabel("error (max of normalised RMS curve errors)")
        ax.set_title(f"{title}: {engine}")
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "–" if not np.isfinite(v) else f"{v:.3g}"
    return str(v)


def markdown_table(table: pd.DataFrame, columns: list[str]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join(_fmt(row[c]) for c in columns) + " |")
    return "\n".join(lines)


def write_sweep_md(table: pd.DataFrame, path: Path, *, case: str, window: float, command: str = "") -> Path:
    """``sweep.md``: the recommended settings per engine and target, then every run."""
    axes_cols = axis_columns(table)
    err_cols = [c for c in table.columns if c.startswith("err_")]
    lines = [f"# Run time against error: {case}", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    ref = table[table["reference"]]
    lines += [f"Error = largest normalised RMS difference of the curves ({', '.join(c[4:] for c in err_cols)}) "
              f"from the engine's own converged reference on the first {window:g} of the abscissa; "
              "cost = wall time of one run.", ""]
    if not ref.empty:
        lines += ["Reference: " + ", ".join(f"{c} = {_fmt(ref.iloc[0][c])}" for c in axes_cols), ""]
    lines += ["## Recommended settings (least cost reaching the target)", "",
              "| engine | target | settings | error | wall time [s] | speed-up vs reference |", "|---|---|---|---|---|---|"]
    for engine in dict.fromkeys(table["engine"]):
        t = table[table["engine"] == engine]
        ref_cost = t[t["reference"]]["wall_time_s"]
        for target in TARGETS:
            best = cheapest(t, target)
            if best is None:
                lines.append(f"| {engine} | {target:g} | not reached on this grid | | | |")
                continue
            speed = f"{float(ref_cost.iloc[0]) / best['wall_time_s']:.3g}x" if len(ref_cost) else ""
            lines.append(f"| {engine} | {target:g} | " + ", ".join(f"{c} = {_fmt(best[c])}" for c in axes_cols)
                         + f" | {best['error']:.3g} | {best['wall_time_s']:.3g} | {speed} |")
    lines += ["", "## All runs", "", markdown_table(table, ["engine", *axes_cols, "seeds", "status", "steps", "wall_time_s", *err_cols, "error"])]
    bad = table[table["status"] != "ok"]
    if not bad.empty:
        lines += ["", "## Runs that did not finish", ""]
        lines += [f"- {r['engine']} " + ", ".join(f"{c} = {_fmt(r[c])}" for c in axes_cols) + f": {r['status']}: {r['message']}"
                  for _, r in bad.iterrows()]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------------------------------------
# stability thresholds
def stability_threshold(factors, statuses) -> tuple[float | None, float | None]:
    """(largest stable factor below the first unstable one, smallest unstable factor).

    ``statuses`` are results statuses; "unstable" counts as unstable, anything else that is not
    "ok" is ignored. (None, None) entries where the sweep saw no such factor.
    """
    pairs = sorted((float(f), s) for f, s in zip(factors, statuses) if s in ("ok", "unstable"))
    first_bad = next((f for f, s in pairs if s == "unstable"), None)
    stable = [f for f, s in pairs if s == "ok" and (first_bad is None or f < first_bad)]
    return (max(stable) if stable else None), first_bad


# ------------------------------------------------------------------------------------------------
# elementary cases: the error is against the closed form, not against a reference run
def analyse_elementary(rows: list[dict]) -> pd.DataFrame:
    """The sweep table of a dynamics case with an analytic answer (:func:`validation.analytic.reference_for`).

    ``error`` is the largest relative error of the analytic quantities (``err_<quantity>`` each).
    """
    import json


    table = []
    for row in rows:
        entry = dict(engine=row["engine"], **_axes(row), seeds=1, status=row["status"], message=row["message"],
                     wall_time_s=row["wall_time_s"], steps=row["steps"], reference=False)
        errs = {}
        if row["status"] == "ok":
            point = json.loads((Path(row["path"]).parents[1] / "point.json").read_text())
            case = load_case(point["case"], point["overrides"])
            found = reference_for(case)
            if found is None:  # only run time is tabulated
                entry["message"] = f"{case.name}: no analytic answer (validation.analytic.reference_for)"
            else:
                try:
                    errs = found[1](case, read_results(row["path"]))
                except ValueError as exc:  # e.g. the contact had not ended by the last step
                    entry["message"] = str(exc)
        entry.update({f"err_{k}": float(v) for k, v in errs.items()})
        entry["error"] = float(max(errs.values())) if errs else float("nan")
        table.append(entry)
    return pd.DataFrame(table)


# ------------------------------------------------------------------------------------------------
# integrators at equal error (elementary cases)
def integrator_comparison(case_name: str, divisions=(4, 8, 16, 32, 64, 128, 256), out_dir="out/integrators") -> pd.DataFrame:
    """Leapfrog and RK4 on an elementary case at dt = t_ref / n for each n of ``divisions``.

    t_ref is the case's own analytic contact duration (:func:`validation.analytic.contact_duration`
    of the first two bodies). Columns: integrator, n, dt, steps, force_evaluations, wall_time_s,
    err_<quantity> (analytic errors, :func:`validation.analytic.reference_for`) and error, their
    largest except the peak overlap: that one is read off the records (every step), so it measures
    the sampling (O(dt^2) for any integrator), not the integration.
    """

    base = load_case(case_name)
    b1, b2 = base.bodies[:2]
    materials = material_table(base)
    index = {name: i for i, name in enumerate(materials.names)}
    kn = float(frictional_contact_physics(materials, np.array([index[b1.material]]), np.array([index[b2.material]]),
                                          np.array([b1.radius]), np.array([b2.radius]))[0][0])
    m = [4 / 3 * np.pi * b.radius**3 * base.materials[b.material].density for b in (b1, b2)]
    t_c = analytic.contact_duration(analytic.effective_mass(*m), kn, base.numerics.damping)
    duration = float((base.run.steps or 0) * (base.numerics.dt or 0) or base.run.duration)
    rows = []
    for n in divisions:
        dt = float(t_c / n)
        case = load_case(case_name, [f"numerics.dt={dt!r}", f"run.duration={duration!r}", "run.record_every=1"])
        for name, runner in (("leapfrog", lambda r, p: run_to("ref", r, p, progress=False)), ("rk4", run_rk4)):
            path = Path(out_dir) / case_name / f"{name}-{n}.h5"
            res = read_results(runner(resolve(case), path))
            errors = analytic.reference_for(case)[1](case, res)
            steps = int(res.attrs["steps"])
            rows.append(dict(integrator=name, n=n, dt=dt, steps=steps,
                             force_evaluations=int(res.attrs.get("force_evaluations", steps)),
                             wall_time_s=float(res.attrs["wall_time_s"]),
                             error=float(max(v for k, v in errors.items() if k != "peak_overlap")),
                             **{f"err_{k}": float(v) for k, v in errors.items()}))
    return pd.DataFrame(rows)


def cost_at_error(table: pd.DataFrame, target: float) -> dict[str, float]:
    """Force evaluations each integrator needs to reach ``target`` and stay there at every finer
    step of the table (log-log interpolation before the first such run; NaN if none)."""
    out = {}
    for name, t in table.groupby("integrator"):
        t = t.sort_values("force_evaluations")
        err, cost = t["error"].to_numpy(), t["force_evaluations"].to_numpy(float)
        above = np.flatnonzero(err > target)
        k = 0 if not len(above) else above[-1] + 1  # first run of the final stretch below target
        if k >= len(err):
            out[name] = float("nan")
        elif k == 0:
            out[name] = float(cost[0])
        else:
            e0, e1, c0, c1 = np.log(err[k - 1]), np.log(err[k]), np.log(cost[k - 1]), np.log(cost[k])
            out[name] = float(np.exp(c0 + (np.log(target) - e0) / (e1 - e0) * (c1 - c0)))
    return out
