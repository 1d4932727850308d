"""The ``demval`` command line.

    demval cases                                   list the bundled cases
    demval run CASE [--engine ref|yade|both] [--set key.path=value ...] [--out DIR] [--restart FILE]
    demval report [--out DIR] [--engine ...]       every bundled case, then the report
    demval vtk RESULTS.h5 DIR [--every N]          ParaView files of a run
    demval ensemble CASE [--seeds N]               ensemble agreement of a laboratory case
    demval baseline update [--subset fast|ci]      regression baselines into reports/baselines/
    demval check [--subset fast|ci] [--junit FILE] rerun a subset; exit 1 with a table of what drifted
    demval bench [--sizes 1000,4000,16000] [--steps N] [--small]  throughput of refdem beside yade -j1
    demval sweep CASE [--grid AXIS=v1,v2 ...] [--engine ...] [--out DIR] [--scheduler ADDRESS]
                                                   run time against error over a grid (docs/sweep.md)
    demval stability CASE --factors f1,f2,... [--engine ...]   time-step factor past critical
    demval calibrate study CASE [--param NAME=v1,v2 ...] [--seeds N]  the seed's Fig. 7-10 families
    demval calibrate fit TARGETS.toml [--check-yade]  contact parameters from macroscopic targets
"""
from __future__ import annotations

import argparse
import contextlib
import math
import re
import signal
import sys
from pathlib import Path

from demval.case import CaseError, list_bundled_cases, load_case
from demval.engines import ENGINES, result_path, run_engine
from demval.runs import resolve_case
from demval.lab import SampleError
from demval.lock import OutputBusy, output_lock
from demval.resolve import RestartError
from demval.results import ResultsError, read_results


def _engines(choice: str) -> tuple[str, ...]:
    return ENGINES if choice == "both" else (choice,)


# --- argument types: a bad value is argparse's usage error (exit 2) naming the option -------------
def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (allowed: an integer >= 1)") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is out of range (allowed: an integer >= 1)")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: a number > 0)") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text} is out of range (allowed: a finite number > 0)")
    return value


def positive_floats(text: str) -> str:
    """A comma-separated list of numbers > 0 (kept as text for the command's own parsing)."""
    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or any(not p for p in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers separated by commas, e.g. 0.5,1,2")
    for p in parts:
        positive_float(p)
    return text


def positive_ints(text: str) -> list[int]:
    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or any(not p for p in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected integers separated by commas, e.g. 1000,4000")
    return [positive_int(p) for p in parts]


def sizes_or_none(text: str) -> list[int]:
    """:func:`positive_ints`, or ``''`` for none (``demval bench --small --sizes ""``: the small series alone)."""
    return [] if not text.strip() else positive_ints(text)


def output_dir(text: str) -> Path:
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a directory (give a directory for the outputs)")
    return path


def scheduler_address(text: str) -> str:
    """A Dask scheduler address: [tcp://|tls://|inproc://]host:port."""
    if not re.fullmatch(r"(tcp|tls|inproc|ucx)://[^\s/:]+(:\d{1,5})?|[^\s/:]+:\d{1,5}", text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a scheduler address (expected tcp://HOST:PORT or HOST:PORT)")
    return text


def cmd_cases(args) -> int:
    for name in list_bundled_cases():
        case = load_case(name)
        print(f"{name:32s} {case.kind:10s} {case.description.splitlines()[0] if case.description else ''}")
    return 0


def cmd_run(args) -> int:
    engines = _engines(args.engine)
    if "yade" in engines:  # before any run: a missing yade is the user's to fix, not a late surprise
        from yadebridge import find_yade

        find_yade()
    case = load_case(args.case, args.set or [])
    worst = 0
    with contextlib.ExitStack() as held:  # the engines' results files: OutputBusy names a holder
        for engine in engines:
            held.enter_context(output_lock(result_path(args.out, case.name, engine)))
        resolved = resolve_case(case, args.out, restart=args.restart, progress=not args.quiet)
        for engine in engines:
            path = run_engine(engine, resolved, args.out, progress=not args.quiet, threads=args.threads)
            res = read_results(path)
            print(f"{engine}: {res.status} {res.attrs['steps']} steps in {res.attrs['wall_time_s']:.2f} s -> {path}")
            if res.status != "ok":
                print(f"  {res.attrs['message']}", file=sys.stderr)
                worst = 1
    return worst


def cmd_report(args) -> int:
    from validation.report import build_report

    path = build_report(Path(args.out), engines=_engines(args.engine), progress=not args.quiet,
                        jobs=args.jobs, fresh=args.fresh, junit=args.junit)
    print(f"report: {path.resolve()}")
    return 0


def cmd_baseline(args) -> int:
    from validation.baseline import update_baselines

    for path in update_baselines(args.subset, directory=args.dir, progress=not args.quiet, jobs=args.jobs,
                                 packings=args.packings):
        print(f"baseline: {path}")
    return 0


def cmd_check(args) -> int:
    from validation.baseline import check_command

    return check_command(args.subset, directory=args.dir, progress=not args.quiet, jobs=args.jobs, junit=args.junit)


def cmd_ensemble(args) -> int:
    import json

    from validation.ensemble import run_ensemble

    seeds = range(args.first_seed, args.first_seed + args.seeds)
    result = run_ensemble(args.case, seeds, args.out, overrides=args.set or [], progress=not args.quiet, jobs=args.jobs)
    print(f"{'metric':18s} {'refdem':>22s} {'yade':>22s} {'|diff|':>10s} {'noise':>10s}  verdict")
    for metric, v in result["comparison"].items():
        r, y = v["ref"], v["yade"]
        print(f"{metric:18s} {r.mean:12.5g} +- {r.half_width:<8.3g}{y.mean:12.5g} +- {y.half_width:<8.3g}"
              f"{v['difference']:10.3g} {v['noise_floor']:10.3g}  {'pass' if v['passed'] else 'FAIL'}")
    path = args.out / "ensemble.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"case": args.case, "seeds": list(seeds), "runs": result["runs"]}, indent=1))
    return 0 if all(v["passed"] for v in result["comparison"].values()) else 1


def cmd_vtk(args) -> int:
    import numpy as np

    from validation.vtk import write_series

    res = read_results(args.results)
    if res.status != "ok":
        said = (str(res.attrs["message"]).strip().splitlines() or ["no message"])[0][:200]
        print(f"demval: warning: {args.results} ended {res.status}: {said}; the files show the state it stopped in",
              file=sys.stderr)
    pos = res.bodies.get("pos")
    if pos is not None and not np.isfinite(pos).all():
        bad = int((~np.isfinite(pos).all(axis=(1, 2))).sum())
        print(f"demval: warning: {bad} of {len(pos)} records have non-finite positions (written as they are)",
              file=sys.stderr)
    print(write_series(res, args.directory, every=args.every))
    return 0


def cmd_sweep(args) -> int:
    from demval.sweep import sweep_command

    return sweep_command(args)


def cmd_stability(args) -> int:
    from demval.sweep import stability_command

    return stability_command(args)


def cmd_calibrate(args) -> int:
    from demval.calibrate import fit_command, study_command

    return study_command(args) if args.action == "study" else fit_command(args)


def cmd_bench(args) -> int:
    from bench.throughput import run_bench

    sizes = args.sizes
    engines = ("refdem", "refdem-numpy") + (() if args.no_yade else ("yade",))
    hertz_sizes = [int(x) for x in args.hertz_sizes.split(",") if x.strip()]
    result = run_bench(sizes, args.steps, args.out, cache_dir=args.cache, engines=engines,
                       colliders=not args.no_colliders, progress=not args.quiet, hertz_sizes=hertz_sizes,
                       small=args.small, small_steps=args.small_steps)
    for n, ratio in result["ratios"].items():
        print(f"N = {n}: refdem / yade particle-steps/s = {ratio:.2f} "
              f"(NumPy reference path: {result['ratios_numpy'].get(n, float('nan')):.2f})")
    for n, ratio in result["ratios_hertz"].items():
        print(f"N = {n}, Hertz-Mindlin: refdem / yade particle-steps/s = {ratio:.2f}")
    print(f"bench: {Path(args.out) / 'bench' / 'bench.md'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="demval", description="DEM verification: refdem beside YADE")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("cases", help="list the bundled cases").set_defaults(func=cmd_cases)
    r = sub.add_parser("run", help="run one case")
    r.add_argument("case", help="bundled case name or path to a .toml file")
    r.add_argument("--engine", choices=(*ENGINES, "both"), default="ref")
    r.add_argument("--set", action="append", metavar="KEY.PATH=VALUE", help="override a case key (repeatable)")
    r.add_argument("--out", default="out", type=output_dir, help="output directory (default: out)")
    r.add_argument("--restart", type=Path, metavar="RESULTS.h5",
                   help="start from the final state (bodies and contacts) of a results file of either engine")
    r.add_argument("--threads", type=positive_int, default=1, help="YADE threads (results are not reproducible above 1)")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.set_defaults(func=cmd_run)
    rep = sub.add_parser("report", help="run every bundled case and write the report")
    rep.add_argument("--out", default="reports/latest", type=output_dir)
    rep.add_argument("--engine", choices=(*ENGINES, "both"), default="both")
    rep.add_argument("--jobs", type=positive_int, default=2, help="engine runs at a time (default 2)")
    rep.add_argument("--fresh", action="store_true", help="ignore cached results files")
    rep.add_argument("--junit", type=Path, metavar="FILE", help="also write every check's verdict as JUnit XML")
    rep.add_argument("--quiet", action="store_true")
    rep.set_defaults(func=cmd_report)
    bl = sub.add_parser("baseline", help="regression baselines (metrics of a subset of cases)")
    bl.add_argument("action", choices=("update",))
    bl.add_argument("--subset", choices=("fast", "ci"), default="ci")
    bl.add_argument("--dir", type=Path, default=None, help="baseline directory (default reports/baselines)")
    bl.add_argument("--jobs", type=positive_int, default=2)
    bl.add_argument("--packings", action="store_true",
                    help="prepare the shipped packings of the laboratory windows afresh (reports/baselines/packings/)")
    bl.add_argument("--quiet", action="store_true")
    bl.set_defaults(func=cmd_baseline)
    ck = sub.add_parser("check", help="rerun a subset against the baselines; exit 1 when a metric drifted")
    ck.add_argument("--subset", choices=("fast", "ci"), default="ci")
    ck.add_argument("--dir", type=Path, default=None, help="baseline directory (default reports/baselines)")
    ck.add_argument("--jobs", type=positive_int, default=2)
    ck.add_argument("--junit", type=Path, metavar="FILE", help="also write the verdicts as JUnit XML (one test case per metric)")
    ck.add_argument("--quiet", action="store_true")
    ck.set_defaults(func=cmd_check)
    en = sub.add_parser("ensemble", help="a laboratory case over several seeds on both engines, with YADE's noise floor")
    en.add_argument("case")
    en.add_argument("--seeds", type=positive_int, default=5)
    en.add_argument("--first-seed", type=int, default=1)
    en.add_argument("--set", action="append", metavar="KEY.PATH=VALUE")
    en.add_argument("--out", default=Path("out/ensemble"), type=output_dir)
    en.add_argument("--jobs", type=positive_int, default=2, help="engine runs at a time (default 2)")
    en.add_argument("--quiet", action="store_true")
    en.set_defaults(func=cmd_ensemble)
    sw = sub.add_parser("sweep", help="a grid of settings on Dask: run time against error, Pareto plot, recommended settings")
    sw.add_argument("case")
    sw.add_argument("--grid", action="append", metavar="AXIS=V1,V2,...",
                    help="a grid axis: dt_factor, damping, skin, I (inertial number), N (sample count), seed, "
                         "or any --set key path (repeatable; default: the case's bundled grid)")
    sw.add_argument("--set", action="append", metavar="KEY.PATH=VALUE", help="override for every run")
    sw.add_argument("--engine", choices=(*ENGINES, "both"), default="ref")
    sw.add_argument("--out", default=Path("out/sweep"), type=output_dir, help="runs, packings and summary (default: out/sweep)")
    sw.add_argument("--report", type=Path, help="where the sweep/ folder (Pareto plot, sweep.md) goes (default: --out)")
    sw.add_argument("--window", type=positive_float, help="compared abscissa range, e.g. 0.01 = 1 %% axial strain")
    sw.add_argument("--scheduler", metavar="ADDRESS", type=scheduler_address, help="a Dask scheduler (default: a local cluster, one worker per core)")
    sw.add_argument("--workers", type=positive_int, help="local cluster size (default: the number of cores)")
    sw.add_argument("--quiet", action="store_true")
    sw.set_defaults(func=cmd_sweep)
    st = sub.add_parser("stability", help="sweep the time-step factor past critical; the factor where each engine goes unstable")
    st.add_argument("case")
    st.add_argument("--factors", required=True, metavar="F1,F2,...", type=positive_floats, help="numerics.dt_factor values")
    st.add_argument("--set", action="append", metavar="KEY.PATH=VALUE")
    st.add_argument("--engine", choices=(*ENGINES, "both"), default="both")
    st.add_argument("--out", default=Path("out/stability"), type=output_dir)
    st.add_argument("--report", type=Path)
    st.add_argument("--scheduler", metavar="ADDRESS", type=scheduler_address)
    st.add_argument("--workers", type=positive_int)
    st.add_argument("--quiet", action="store_true")
    st.set_defaults(func=cmd_stability)
    ca = sub.add_parser("calibrate", help="contact parameters from triaxial targets (the seed's Section 5, docs/calibration.md)")
    cas = ca.add_subparsers(dest="action", required=True)
    cs = cas.add_parser("study", help="sensitivity families of the seed's Fig. 7-10, ensemble means per point")
    cs.add_argument("case")
    cs.add_argument("--param", action="append", metavar="NAME=V1,V2,...",
                    help="a family: young, stiffness_ratio, friction_deg, alpha_kr, eta_roll (default: all five)")
    cs.add_argument("--seeds", type=positive_int, default=3)
    cs.add_argument("--first-seed", type=int, default=1)
    cs.add_argument("--set", action="append", metavar="KEY.PATH=VALUE", help="override for every run")
    cs.add_argument("--engine", choices=(*ENGINES, "both"), default="both")
    cs.add_argument("--out", default=Path("out/calibration"), type=output_dir)
    cs.add_argument("--report", type=Path, help="where the calibration/ folder goes (default: --out)")
    cs.add_argument("--scheduler", metavar="ADDRESS", type=scheduler_address)
    cs.add_argument("--workers", type=positive_int)
    cs.set_defaults(func=cmd_calibrate)
    cf = cas.add_parser("fit", help="contact parameters from macroscopic targets, in the seed's order")
    cf.add_argument("targets", type=Path, help="a targets TOML file (docs/calibration.md)")
    cf.add_argument("--engine", choices=("ref", "yade"), default="ref")
    cf.add_argument("--check-yade", action="store_true", help="rerun the final parameters on YADE against the tolerances")
    cf.add_argument("--out", default=Path("out/calibration-fit"), type=output_dir)
    cf.add_argument("--report", type=Path, help="where the calibration/ folder goes (default: --out)")
    cf.add_argument("--scheduler", metavar="ADDRESS", type=scheduler_address)
    cf.add_argument("--workers", type=positive_int)
    cf.set_defaults(func=cmd_calibrate)
    be = sub.add_parser("bench", help="throughput and memory of refdem beside yade -j1 on dense triaxial samples")
    be.add_argument("--sizes", default="1000,4000,16000", type=sizes_or_none, help="comma-separated numbers of spheres; '' for none")
    be.add_argument("--steps", type=positive_int, default=200, help="timed loading steps per engine and size")
    be.add_argument("--out", default="reports/latest", type=output_dir, help="writes OUT/bench/")
    be.add_argument("--cache", type=Path, default=None, help="packing cache (default OUT/bench/packings)")
    be.add_argument("--hertz-sizes", default="4000", help="sizes of the Hertz-Mindlin runs (triaxial-hertz scaled); '' for none")
    be.add_argument("--small", action="store_true", help="also the small-scene series (1-1000 spheres; bench.small_scenes)")
    be.add_argument("--small-steps", type=int, default=None, help="timed steps per small-scene run (default 1000)")
    be.add_argument("--no-yade", action="store_true", help="refdem only")
    be.add_argument("--no-colliders", action="store_true", help="skip the collider comparison")
    be.add_argument("--quiet", action="store_true")
    be.set_defaults(func=cmd_bench)
    v = sub.add_parser("vtk", help="ParaView files (.vtu per record, .pvd series, walls) from a results file")
    v.add_argument("results", type=Path)
    v.add_argument("directory", type=Path)
    v.add_argument("--every", type=positive_int, default=1)
    v.set_defaults(func=cmd_vtk)
    return p


def _terminate(signum, frame):
    """SIGTERM unwinds like Ctrl-C: YADE's process group is killed, temporary files removed, locks
    released, and no complete result is touched."""
    raise KeyboardInterrupt(f"signal {signum}")


#: errors that are the user's to fix: one line, exit 2
USER_ERRORS = (CaseError, FileNotFoundError, IsADirectoryError, RestartError, SampleError, ResultsError, OutputBusy)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from demval.calibrate import CalibrationError
    from demval.sweep import SweepError
    from yadebridge import YadeNotFound
    from yadebridge.job import JobError

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.func(args)
    except (*USER_ERRORS, SweepError, CalibrationError, YadeNotFound, JobError) as exc:
        print(f"demval: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("demval: interrupted; complete results are kept, the interrupted run left no results file",
              file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
