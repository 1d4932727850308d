"""The ``demval`` command line.

    demval cases                                   list the bundled cases
    demval run CASE [--engine ref|yade|both] [--set key.path=value ...] [--out DIR] [--restart FILE]
    demval report [--out DIR] [--engine ...]       every bundled case, then the report
    demval vtk RESULTS.h5 DIR [--every N]          ParaView files of a run
    demval ensemble CASE [--seeds N]               ensemble agreement of a laboratory case
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from demval.case import CaseError, list_bundled_cases, load_case
from demval.engines import ENGINES, resolve_case, run_engine
from demval.lab import SampleError
from demval.resolve import RestartError
from demval.results import read_results


def _engines(choice: str) -> tuple[str, ...]:
    return ENGINES if choice == "both" else (choice,)


def cmd_cases(args) -> int:
    for name in list_bundled_cases():
        case = load_case(name)
        print(f"{name:32s} {case.kind:10s} {case.description.splitlines()[0] if case.description else ''}")
    return 0


def cmd_run(args) -> int:
    case = load_case(args.case, args.set or [])
    resolved = resolve_case(case, args.out, restart=args.restart, progress=not args.quiet)
    worst = 0
    for engine in _engines(args.engine):
        path = run_engine(engine, resolved, args.out, progress=not args.quiet, threads=args.threads)
        res = read_results(path)
        print(f"{engine}: {res.status} {res.attrs['steps']} steps in {res.attrs['wall_time_s']:.2f} s -> {path}")
        if res.status != "ok":
            print(f"  {res.attrs['message']}", file=sys.stderr)
            worst = 1
    return worst


def cmd_report(args) -> int:
    from validation.report import build_report

    path = build_report(Path(args.out), engines=_engines(args.engine), progress=not args.quiet)
    print(f"report: {path}")
    return 0


def cmd_ensemble(args) -> int:
    import json

    from validation.ensemble import run_ensemble

    seeds = range(args.first_seed, args.first_seed + args.seeds)
    result = run_ensemble(args.case, seeds, args.out, overrides=args.set or [], progress=not args.quiet)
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
    from validation.vtk import write_series

    print(write_series(args.results, args.directory, every=args.every))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="demval", description="DEM verification: refdem beside YADE")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("cases", help="list the bundled cases").set_defaults(func=cmd_cases)
    r = sub.add_parser("run", help="run one case")
    r.add_argument("case", help="bundled case name or path to a .toml file")
    r.add_argument("--engine", choices=(*ENGINES, "both"), default="ref")
    r.add_argument("--set", action="append", metavar="KEY.PATH=VALUE", help="override a case key (repeatable)")
    r.add_argument("--out", default="out", type=Path, help="output directory (default: out)")
    r.add_argument("--restart", type=Path, metavar="RESULTS.h5",
                   help="start from the final state (bodies and contacts) of a results file of either engine")
    r.add_argument("--threads", type=int, default=1, help="YADE threads (results are not reproducible above 1)")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.set_defaults(func=cmd_run)
    rep = sub.add_parser("report", help="run every bundled case and write the report")
    rep.add_argument("--out", default="reports/latest", type=Path)
    rep.add_argument("--engine", choices=(*ENGINES, "both"), default="both")
    rep.add_argument("--quiet", action="store_true")
    rep.set_defaults(func=cmd_report)
    en = sub.add_parser("ensemble", help="a laboratory case over several seeds on both engines, with YADE's noise floor")
    en.add_argument("case")
    en.add_argument("--seeds", type=int, default=5)
    en.add_argument("--first-seed", type=int, default=1)
    en.add_argument("--set", action="append", metavar="KEY.PATH=VALUE")
    en.add_argument("--out", default=Path("out/ensemble"), type=Path)
    en.add_argument("--quiet", action="store_true")
    en.set_defaults(func=cmd_ensemble)
    v = sub.add_parser("vtk", help="ParaView files (.vtu per record, .pvd series, walls) from a results file")
    v.add_argument("results", type=Path)
    v.add_argument("directory", type=Path)
    v.add_argument("--every", type=int, default=1)
    v.set_defaults(func=cmd_vtk)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CaseError as exc:
        print(f"demval: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, RestartError, SampleError) as exc:
        print(f"demval: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # the yade bridge's "not installed" error, reported plainly
        if type(exc).__name__ == "YadeNotFound":
            print(f"demval: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
