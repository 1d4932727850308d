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

from pathlib import Path

from demval.case import load_case
from demval.engines import ENGINES
# the sweep's parts (demval.studies): plan, execution, report; their names, as before, here
from demval.studies.sweep_plan import (AXES, BUNDLED, DERIVED, LOADING_ONLY, PACKING_KEYS, SET_ALIASES,  # noqa: F401
                                       SweepError, SweepRun, derived_overrides, grid_points, grid_value,
                                       inertial_rate_factor, mean_diameter, parse_grid, plan, point_overrides,
                                       shear_inertial_overrides, split_values)
from demval.studies.sweep_report import axes_of, read_summary, write_summary  # noqa: F401
from demval.studies.sweep_run import (FINAL_STATUSES, SCHEDULER_TIMEOUT_S, dask_client, execute,  # noqa: F401
                                      finished_status, is_done, prepare, resolved_run, result_file, run_sweep)
from validation import pareto
from validation.pareto import stability_threshold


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
