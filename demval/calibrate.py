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

from pathlib import Path

from demval.engines import ENGINES
# the calibration's parts (demval.studies): plan, execution, report; their names, as before, here
from demval.studies.calibration_plan import (DEFAULT_BOUNDS, ELASTIC_RATE, ELASTIC_RECORD_EVERY,  # noqa: F401
                                             ELASTIC_STRAIN, FAMILIES, LOADING_PARAMETERS, PARAMETERS,
                                             PROTOCOL_METRICS, STEPS, TARGETS, UNITS, CalibrationError, Family,
                                             FitSpec, Step, Target, base_parameters, family_requests,
                                             parameter_overrides, parse_params, protocol_overrides, read_targets,
                                             study_families, targets_toml)
from demval.studies.calibration_report import (mean_curves, paired_ratios, plot_family, trend,  # noqa: F401
                                               write_fit_report, write_study_md)
from demval.studies.calibration_run import (Ensembles, Point, measure_targets, metric_range, read_metrics,  # noqa: F401
                                            run_fit, run_study, search_1d, sweep_runner)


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
