"""Parameter sweeps: a grid of case overrides run on Dask, one results file per run, resumable.

    demval sweep triaxial-small --grid dt_factor=0.1,0.2,0.4 --grid I=1e-4,1e-3 --engine both

A grid axis is either a ``--set`` key path (``numerics.damping``, ``stages[1].friction_deg``) or
one of the short and derived names of :data:`AXES`:

==================  ==========================================================================
axis                overrides
==================  ==========================================================================
``dt_factor``       ``numerics.dt_factor`` (P-wave fraction, or the global stepper's safety)
``damping``         ``numerics.damping``
``skin``            ``numerics.skin`` (Verlet skin / smallest radius)
``I``               the strain rate of every strain-controlled axis of the loading stages, as
                    the inertial number I = rate d sqrt(rho / p) (d mean diameter, rho the
                    sample density, p the stage's mean confining stress), sign kept
``N``               ``sample.count`` = N and ``sample.box`` scaled by (N / N0)^(1/dim) so the
                    cloud keeps its solid fraction
``seed``            ``seed`` (an ensemble axis: :mod:`validation.pareto` averages over it)
==================  ==========================================================================

Every grid point is a :class:`SweepRun` named by the hash of its case and overrides
(:meth:`SweepRun.key`); it writes ``<out>/runs/<key>/<case>/<engine>.h5`` (the layout of
:func:`demval.engines.run_engine`) and ``<out>/runs/<key>/point.json``. A results file is written
atomically when its run ends, so an interrupted run left no file and runs again; a run whose
file ends ``ok`` or ``unstable`` is finished and is not redone, one that ended otherwise
(``failed``, ``timeout``) runs again on the next sweep (:data:`FINAL_STATUSES`).

Laboratory cases prepare their packing once per distinct packing (the overrides of ``sample``,
``seed`` and ``materials`` change it; the others do not) with the case's own numerics, in
``<out>/packings/``; every run loads from it, so a sweep of the loading settings compares runs from
the very same initial state. A run may mark some of its rolling overrides *loading-only*
(:attr:`SweepRun.loading_only`, keys of :data:`LOADING_ONLY`): its packing is then prepared
without them, with the base case's rolling values, and shared with every run of the same seed that
differs only in those; the loading runs with them, the restart contacts refitted to the run's
rolling stiffnesses and caps (:func:`demval.lab.refit_moment_contacts`). That is a paired design:
the variants of one seed start from one packing, so that packing-to-packing scatter does not
swamp a small effect.

Runs go to a Dask ``distributed`` cluster: a ``LocalCluster`` of one single-threaded worker
process per core by default, or the scheduler at ``--scheduler ADDRESS``. The summary table
(``summary.csv``, ``summary.json``) has one row per run and engine: the axes, status, message,
steps, wall time and results path.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import tomllib
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from demval import cache, lock
from demval.case import load_case
from demval.engines import ENGINES, result_path, run_engine
from demval.lab import is_lab, packing_key, refit_moment_contacts, resolve_loading
from demval.resolve import resolve
from demval.results import ResultsError, read_results
from demval.runs import prepare_packing
from demval.sample import field_of
from validation import pareto
from validation.pareto import stability_threshold

#: the short axis names and the ``--set`` key each stands for
SET_ALIASES = {"dt_factor": "numerics.dt_factor", "damping": "numerics.damping", "skin": "numerics.skin",
               "seed": "seed"}
#: derived axes (see the module docstring)
DERIVED = ("I", "N")
AXES = (*SET_ALIASES, *DERIVED)
#: override keys that change a laboratory packing (everything else only changes the loading)
PACKING_KEYS = ("sample", "seed", "materials", "kind")
#: the material keys a run may apply to its loading only (:attr:`SweepRun.loading_only`): the
#: rolling and twist stiffnesses and caps, which :func:`demval.lab.refit_moment_contacts` gives the
#: restart contacts (a changed ks or kn would need the contacts' stiffnesses refitted as well)
LOADING_ONLY = re.compile(r"^materials\.[^.=]+\.rolling\.(alpha_kr|alpha_ktw|eta_roll|eta_twist)=")


class SweepError(ValueError):
    """A grid that cannot be run as given (the message names the axis and what is allowed)."""


# ------------------------------------------------------------------------------------------------
# the grid
def split_values(text: str) -> list[str]:
    """Split ``"0.1,0.2,[1,0,0]"`` at the commas outside brackets and quotes."""
    out, depth, quote, cur = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return [v for v in out if v]


def grid_value(text: str):
    """One value of a grid axis, read as TOML (``0.1``, ``[1, 0, 0]``, ``"text"``); a bare word stays a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_grid(specs: Sequence[str]) -> dict[str, list]:
    """``["dt_factor=0.1,0.2", "I=1e-3"]`` -> ``{"dt_factor": [0.1, 0.2], "I": [0.001]}``.

    Raises :class:`SweepError` for a spec without ``=`` or values, or an axis given twice.
    """
    grid: dict[str, list] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        name = name.strip()
        if not sep or not name or not values.strip():
            raise SweepError(f"--grid {spec!r}: expected AXIS=v1,v2,... (axes: {', '.join(AXES)} or a --set key path)")
        if name in grid:
            raise SweepError(f"--grid {name} given twice")
        grid[name] = [grid_value(v) for v in split_values(values)]
    return grid


def grid_points(grid: dict[str, list]) -> list[dict]:
    """The Cartesian product of the axes, in the order given (the last axis varies fastest)."""
    names = list(grid)
    return [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]


# ------------------------------------------------------------------------------------------------
# derived axes
def _fmt(x: float) -> str:
    return repr(float(x))


def mean_diameter(sample) -> float:
    """Mean diameter d of the sample's spheres [m] (sieve: the volume-fraction-weighted mean)."""
    sieve = field_of(sample, "sieve")
    if sieve:
        r = [row[0] for row in sieve]
        f = [row[1] for row in sieve]
        return 2.0 * sum(a * b for a, b in zip(r, f)) / sum(f)
    return 2.0 * float(field_of(sample, "radius"))


def inertial_rate_factor(case, stage) -> float:
    """``d sqrt(rho / p)`` [s] of a stage: the strain rate of inertial number I is I / that.

    p is the mean of the stage's stress-controlled axes (the confinement), rho the density of the
    sample's material (GDR MiDi 2004: I = rate d / sqrt(p / rho)).
    """
    sample = case.sample
    rho = case.materials[sample.material].density
    stresses = [abs(ax.value) for ax in stage.axes if ax is not None and ax.kind == "stress"]
    if not stresses:
        raise SweepError(f"{case.name}: stage {stage.name!r} has no stress-controlled axis, so the "
                         "inertial number I has no confining pressure p")
    p = sum(stresses) / len(stresses)
    return mean_diameter(sample) * math.sqrt(rho / p)


def shear_inertial_overrides(case, value: float) -> list[str]:
    """Shear-box stages (cnl, cnd) at inertial number I: shear_speed = I h / (d sqrt(rho / sigma_n)).

    The shear rate is shear_speed / h with h the sample's cloud height ``sample.box[1]`` (the
    height under load is smaller: the I reached is larger by the compaction ratio), sigma_n the
    stage's normal stress or, for cnd, that of the last compression stage before it.
    """
    sample = case.sample
    rho = case.materials[sample.material].density
    out, sigma = [], None
    for i, stage in enumerate(case.stages):
        if stage.normal_stress is not None:
            sigma = stage.normal_stress
        if stage.control in ("cnl", "cnd") and not stage.prepare:
            if sigma is None:
                raise SweepError(f"{case.name}: stage {stage.name!r} has no normal stress before it for the inertial number I")
            speed = value * float(sample.box[1]) / (mean_diameter(sample) * math.sqrt(rho / sigma))
            out.append(f"stages[{i}].shear_speed={_fmt(speed)}")
    if not out:
        raise SweepError(f"{case.name}: no shear stage (cnl, cnd) for the inertial number I")
    return out


def derived_overrides(case, axis: str, value) -> list[str]:
    """The ``--set`` strings of a derived axis value on ``case``."""
    if axis == "I" and case.kind == "shear":
        return shear_inertial_overrides(case, float(value))
    if axis == "I":
        if case.kind not in ("triaxial", "biaxial"):
            raise SweepError(f"axis I (inertial number) needs a laboratory case, not kind {case.kind!r}")
        out = []
        for i, stage in enumerate(case.stages):
            if stage.prepare:
                continue
            for k, ax in enumerate(stage.axes):
                if ax is not None and ax.kind == "strain_rate":
                    rate = math.copysign(float(value) / inertial_rate_factor(case, stage), ax.value or 1.0)
                    out.append(f"stages[{i}].{'xyz'[k]}.strain_rate={_fmt(rate)}")
        if not out:
            raise SweepError(f"{case.name}: no loading stage has a strain-rate axis for the inertial number I")
        return out
    if axis == "N":
        if case.kind not in ("triaxial", "biaxial", "shear"):
            raise SweepError(f"axis N (sample count) needs a laboratory case, not kind {case.kind!r}")
        if getattr(case.sample, "file", None):
            raise SweepError(f"axis N (sample count) needs a generated sample; {case.name} reads its "
                             f"{case.sample.count} spheres from sample.file = {case.sample.file!r}")
        n = int(value)
        if n < 2 or n != value:
            raise SweepError(f"axis N = {value!r}: a sample count is an integer >= 2")
        dim = 2 if case.kind == "biaxial" else 3
        scale = (n / case.sample.count) ** (1.0 / dim)
        box = [float(x) * scale for x in case.sample.box]
        if dim == 2 and len(box) == 3:
            box[2] = float(case.sample.box[2])
        return [f"sample.count={n}", f"sample.box=[{', '.join(_fmt(x) for x in box)}]"]
    raise SweepError(f"unknown derived axis {axis!r}")


def point_overrides(case, point: dict) -> list[str]:
    """The ``--set`` strings of one grid point (aliases and derived axes expanded)."""
    out = []
    for axis, value in point.items():
        if axis in DERIVED:
            out.extend(derived_overrides(case, axis, value))
        else:
            key = SET_ALIASES.get(axis, axis)
            text = json.dumps(value) if isinstance(value, (str, list)) else repr(value)
            if isinstance(value, bool):
                text = "true" if value else "false"
            out.append(f"{key}={text}")
    return out


# ------------------------------------------------------------------------------------------------
# one run
@dataclass(frozen=True)
class SweepRun:
    """One grid point of one case: ``case`` (name or path), its axes ``point`` and the ``overrides``
    they expand to (base ``--set`` first). Its key names its directory.

    ``loading_only``: those of ``overrides`` that apply to the loading only (keys of
    :data:`LOADING_ONLY`; laboratory cases): the packing is prepared without them.
    """

    case: str
    point: dict = field(hash=False)
    overrides: tuple[str, ...]
    loading_only: tuple[str, ...] = ()

    def __post_init__(self):
        for o in self.loading_only:
            if o not in self.overrides:
                raise SweepError(f"{self.case}: loading-only override {o!r} is not one of the run's overrides")
            if not LOADING_ONLY.match(o):
                raise SweepError(f"{self.case}: {o!r} cannot apply to the loading only (allowed: "
                                 "materials.NAME.rolling.alpha_kr, alpha_ktw, eta_roll, eta_twist)")

    def key(self) -> str:
        """12 hex digits of sha256 of the case name and the override list (and the loading-only
        marks, when there are any: a run with its own packing and a paired one differ)."""
        d = {"case": str(self.case), "overrides": list(self.overrides)}
        if self.loading_only:
            d["loading_only"] = list(self.loading_only)
        text = json.dumps(d, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def directory(self, out: Path) -> Path:
        return Path(out) / "runs" / self.key()

    def packing_overrides(self) -> tuple[str, ...]:
        """The overrides the packing may depend on: PACKING_KEYS and every stage override (only the
        preparation stages' reach the packing: :func:`packing_group` tells runs apart by the key),
        less the loading-only ones."""
        marked = list(self.loading_only)  # the last occurrence of each (a base --set may say the same)
        keep = []
        for o in reversed(self.overrides):
            if o in marked:
                marked.remove(o)
            elif o.split("=", 1)[0].split(".")[0].split("[")[0] in (*PACKING_KEYS, "stages"):
                keep.append(o)
        return tuple(reversed(keep))

    def packing_group(self) -> str:
        """Runs with the same group share one packing (the packing file's key; "" for a non-lab case)."""
        case = load_case(self.case, list(self.packing_overrides()))
        if not is_lab(case):
            if self.loading_only:
                raise SweepError(f"{self.case}: loading-only overrides need a laboratory case (a packing), "
                                 f"not kind {case.kind!r}")
            return ""
        return packing_key(case)


def plan(case_name: str, grid: dict[str, list], base: Sequence[str] = (), reference: dict | None = None,
         loading_only: Sequence[str] = ()) -> list[SweepRun]:
    """The runs of a grid (validated: every point's case is loaded once here).

    ``reference``: an extra point (axis -> value) added when the grid does not contain it.
    ``loading_only``: axes (``--set`` key paths of :data:`LOADING_ONLY`) whose overrides apply to
    the loading only (:attr:`SweepRun.loading_only`).
    """
    points = grid_points(grid)
    if reference and reference not in points:
        points.append(dict(reference))
    runs = []
    base_case = load_case(case_name, list(base))
    for point in points:
        own = point_overrides(base_case, point)
        overrides = (*base, *own)
        load_case(case_name, list(overrides))  # a bad value fails now, naming the override
        marked = tuple(o for o in own if o.split("=", 1)[0] in loading_only)
        runs.append(SweepRun(str(case_name), dict(point), tuple(overrides), marked))
    return runs


def result_file(run: SweepRun, out: Path, engine: str) -> Path:
    case = load_case(run.case, list(run.overrides))
    return result_path(run.directory(out), case.name, engine)


#: the endings a rerun keeps: ``ok``, and ``unstable`` (the time step's own verdict, which a rerun
#: reproduces). ``timeout`` depends on the machine's load and ``failed`` is mostly a run cut short
#: from outside (a YADE process killed by a signal, a runner fault since fixed), so both run again;
#: a deterministic failure then fails again, once per rerun, with its message in the summary.
FINAL_STATUSES = ("ok", "unstable")


def finished_status(path: Path) -> str | None:
    """The status of the results file at ``path``; None when there is none or it cannot be read."""
    try:
        return read_results(path).status
    except (FileNotFoundError, ResultsError):
        return None


def is_done(run: SweepRun, out: Path, engine: str) -> bool:
    """A results file exists (files are renamed into place only when complete) and its status is
    one of :data:`FINAL_STATUSES`."""
    return finished_status(result_file(run, out, engine)) in FINAL_STATUSES


def prepare(run: SweepRun, out: Path) -> str | None:
    """Prepare (or reuse) the packing of a laboratory run; returns its path (None: not a lab case)."""

    case = load_case(run.case, list(run.packing_overrides()))
    if not is_lab(case):
        return None
    return str(prepare_packing(case, Path(out) / "packings", progress=False))


def resolved_run(run: SweepRun, packing: str | None = None):
    """The :class:`demval.resolve.ResolvedRun` of ``run``: the loading stages from ``packing`` for a
    laboratory case, with the restart contacts refitted to the run's rolling physics when it has
    loading-only overrides (the packing was made with the base values); else the whole case."""

    case = load_case(run.case, list(run.overrides))
    if not packing:
        if run.loading_only:
            raise SweepError(f"{run.case}: a run with loading-only overrides needs its packing")
        return resolve(case)
    resolved = resolve_loading(case, packing)
    if run.loading_only:
        refit_moment_contacts(resolved)
    return resolved


def execute(run: SweepRun, out: Path, engine: str, packing: str | None = None) -> dict:
    """Run one engine on one grid point; the summary row. Skipped when its results file is
    reusable (:func:`demval.cache.reusable`: made from this very case content, engine and
    engines' source, readable, its status one of :data:`FINAL_STATUSES`), else run again (a run
    that does not complete never replaces a complete file). A concurrent sweep making the same
    file is waited for, and what it finished is reused."""

    out = Path(out)
    directory = run.directory(out)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "point.json").write_text(json.dumps({"case": run.case, "point": run.point, "overrides": list(run.overrides),
                                                      "loading_only": list(run.loading_only)}, indent=1))
    case = load_case(run.case, list(run.overrides))
    path = result_file(run, out, engine)
    key = cache.cache_key(case, engine)
    with lock.output_lock(path, wait=True):
        reused = cache.reusable(path, key, FINAL_STATUSES)
        if not reused:
            path = run_engine(engine, resolved_run(run, packing), directory, progress=False)
            cache.remember(path, key)
    res = read_results(path)
    return dict(key=run.key(), engine=engine, **{f"axis:{k}": v for k, v in run.point.items()},
                status=res.status, message=str(res.attrs.get("message", "")), steps=int(res.attrs["steps"]),
                wall_time_s=float(res.attrs["wall_time_s"]), reused=reused, path=str(path))


# ------------------------------------------------------------------------------------------------
# the sweep
#: seconds to wait for a --scheduler to answer
SCHEDULER_TIMEOUT_S = 10.0


def dask_client(scheduler: str | None, workers: int | None):
    """A Dask client of the scheduler at ``scheduler``, or of a local cluster of ``workers``
    processes; -> (client, the cluster this call made, or None)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"--scheduler {scheduler}: no Dask scheduler answered within {SCHEDULER_TIMEOUT_S:g} s "
                             f"({type(exc).__name__}: {exc})") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
    return Client(cluster), cluster


def run_sweep(runs: Sequence[SweepRun], out, engines: Sequence[str] = ("ref",), *, scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, client=None) -> list[dict]:
    """Run every (run, engine) not done yet on Dask; write and return the summary rows.

    ``client``: an existing ``dask.distributed.Client`` (else one is made from ``scheduler`` /
    ``workers``). Packings are prepared first, once each.
    """
    from dask.distributed import as_completed
    from tqdm import tqdm


    bad = [e for e in engines if e not in ENGINES]
    if bad:
        raise SweepError(f"unknown engine {bad[0]!r} (allowed: {', '.join(ENGINES)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    own = None
    if client is None:
        client, own = dask_client(scheduler, workers)
    try:
        packings: dict[str, object] = {}
        groups = {run.key(): run.packing_group() for run in runs}
        for run in runs:
            if groups[run.key()] not in packings:
                packings[groups[run.key()]] = client.submit(prepare, run, out, pure=False)
        token = uuid.uuid4().hex[:8]  # a task key per call: Dask would hand back a previous call's result
        tasks = {f"run-{run.key()}-{engine}-{token}": (run, engine) for run in runs for engine in engines}
        futures = [client.submit(execute, run, out, engine, packings[groups[run.key()]], key=key)
                   for key, (run, engine) in tasks.items()]
        rows = []
        with tqdm(total=len(futures), disable=not progress, desc="sweep", unit="run") as bar:
            for fut in as_completed(futures):
                try:
                    rows.append(fut.result())
                except Exception as exc:  # recorded, not fatal: no results file, so the next sweep retries
                    run, engine = tasks[fut.key]
                    rows.append(dict(key=run.key(), engine=engine, **{f"axis:{k}": v for k, v in run.point.items()},
                                     status="error", message=f"{type(exc).__name__}: {exc}", steps=0,
                                     wall_time_s=float("nan"), reused=False, path=""))
                bar.update(1)
                bar.set_postfix_str(f"{rows[-1]['engine']} {rows[-1]['status']}")
    finally:
        if own is not None:
            client.close()
            own.close()
    order = {(r.key(), e): i for i, (r, e) in enumerate((r, e) for r in runs for e in engines)}
    rows.sort(key=lambda row: order[(row["key"], row["engine"])])
    write_summary(rows, out)
    return rows


def write_summary(rows: list[dict], out: Path) -> tuple[Path, Path]:
    """``summary.csv`` and ``summary.json`` in ``out``."""
    import pandas as pd

    out = Path(out)
    pd.DataFrame(rows).to_csv(out / "summary.csv", index=False)
    (out / "summary.json").write_text(json.dumps(rows, indent=1))
    return out / "summary.csv", out / "summary.json"


def read_summary(out) -> list[dict]:
    return json.loads((Path(out) / "summary.json").read_text())


def axes_of(row: dict) -> dict:
    """The axis values of a summary row (``axis:`` columns, prefix removed)."""
    return {k[5:]: v for k, v in row.items() if k.startswith("axis:") and v == v}


# ------------------------------------------------------------------------------------------------
# bundled grids: what ``demval sweep CASE`` runs without --grid (each a few minutes on 2 cores)
BUNDLED = {
    "triaxial-small": dict(
        base=("stages[1].stop.axial_strain=0.01",),
        grid={"dt_factor": [0.2, 0.4, 0.8], "I": [2.5e-4, 1e-3, 4e-3], "damping": [0.2, 0.05]},
        window=0.0025,  # the deterministic window of a 200-sphere sample (validation.pareto)
    ),
    "shear-small": dict(
        base=("stages[2].stop.shear_strain=0.01",),
        grid={"dt_factor": [0.2, 0.5, 0.8], "I": [3.2e-5, 1.3e-4, 5.2e-4], "damping": [0.2, 0.05]},
        window=0.005,  # inside the ≈ 0.6 % u/h where the engines agree step for step on this sample
    ),
}


# ------------------------------------------------------------------------------------------------
# the commands
def _engines(choice: str) -> tuple[str, ...]:
    return ENGINES if choice == "both" else (choice,)


def _command_line(args, name: str) -> str:
    parts = [f"demval {name} {args.case}"]
    for g in getattr(args, "grid", None) or []:
        parts.append(f"--grid {g}")
    for s in args.set or []:
        parts.append(f"--set {s}")
    parts.append(f"--engine {args.engine}")
    return " ".join(parts)


def sweep_command(args) -> int:
    """``demval sweep``: run the grid, then the error table, the Pareto plot and ``sweep.md``."""
    bundled = BUNDLED.get(Path(str(args.case)).stem if not args.grid else None, {})
    try:
        grid = parse_grid(args.grid) if args.grid else dict(bundled.get("grid", {}))
        if not grid:
            raise SweepError(f"{args.case}: no --grid given and no bundled grid for this case "
                             f"(bundled: {', '.join(BUNDLED) or 'none'})")
        base = (*bundled.get("base", ()), *(args.set or []))
        settings = {tuple((k, repr(v)) for k, v in p.items() if k != "seed") for p in grid_points(grid)}
        if len(settings) < 2:
            raise SweepError(f"--grid {' '.join(args.grid or [])}: one setting only; a sweep compares two or more "
                             "(give an axis two values or more, e.g. dt_factor=0.2,0.4)")
        runs = plan(args.case, grid, base)
    except SweepError as exc:
        print(f"demval: {exc}", flush=True)
        return 2
    rows = run_sweep(runs, args.out, _engines(args.engine), scheduler=args.scheduler, workers=args.workers,
                     progress=not args.quiet)
    case = load_case(args.case, list(base))
    report = Path(args.report or args.out) / "sweep"
    if case.kind in pareto.CURVES:
        window = args.window or bundled.get("window") or 0.01
        table = pareto.analyse(rows, case.kind, window=window)
    else:
        window = 1.0
        table = pareto.analyse_elementary(rows)
    report.mkdir(parents=True, exist_ok=True)
    table.to_csv(report / f"errors_{case.name}.csv", index=False)
    png = pareto.plot_pareto(table, report / f"pareto_{case.name}.png", case.name)
    md = pareto.write_sweep_md(table, report / "sweep.md", case=case.name, window=window, command=_command_line(args, "sweep"))
    failed = sum(r["status"] == "error" for r in rows)
    print(f"{len(rows)} runs ({sum(r['reused'] for r in rows)} reused, {failed} errors): "
          f"{Path(args.out) / 'summary.csv'}, {png}, {md}")
    return 1 if failed else 0


def stability_command(args) -> int:
    """``demval stability``: the time-step factor swept past critical; the threshold per engine."""
    try:
        factors = [float(v) for v in split_values(args.factors)]
        runs = plan(args.case, {"dt_factor": factors}, tuple(args.set or []))
    except (SweepError, ValueError) as exc:
        print(f"demval: {exc}", flush=True)
        return 2
    engines = _engines(args.engine)
    rows = run_sweep(runs, args.out, engines, scheduler=args.scheduler, workers=args.workers, progress=not args.quiet)
    case = load_case(args.case, list(args.set or []))
    lines = [f"# Stability: {case.name}", "", f"Command: `demval stability {args.case} --factors {args.factors}"
             + "".join(f" --set {s}" for s in args.set or []) + f" --engine {args.engine}`", "",
             "| engine | largest stable factor | smallest unstable factor |", "|---|---|---|"]
    for engine in engines:
        mine = [r for r in rows if r["engine"] == engine]
        stable, unstable = stability_threshold([r["axis:dt_factor"] for r in mine], [r["status"] for r in mine])
        lines.append(f"| {engine} | {stable if stable is not None else '–'} | {unstable if unstable is not None else 'none seen'} |")
        print(f"{engine}: stable up to {stable}, unstable from {unstable}")
    lines += ["", "| engine | dt_factor | status | steps | message |", "|---|---|---|---|---|"]
    lines += [f"| {r['engine']} | {r['axis:dt_factor']:g} | {r['status']} | {r['steps']} | {r['message']} |" for r in rows]
    report = Path(args.report or args.out) / "sweep"
    report.mkdir(parents=True, exist_ok=True)
    path = report / f"stability_{case.name}.md"
    path.write_text("\n".join(lines) + "\n")
    print(path)
    return 0
