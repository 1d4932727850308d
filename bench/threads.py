"""Both cores: refdem with two threads beside ``yade -j2`` on the bench's dense triaxial packings.

    python -m bench.threads --sizes 4000,16000 --steps 200 --rounds 2 --out DIR [--cache DIR] [--law LAW]

For each N the packing of ``demval bench`` (:func:`bench.throughput.prepare`, the same cache) of
the law's case (``--law``, :data:`bench.cases.LAW_CASES`: ``linear``, the default, on
``triaxial-dense``; ``hertz_mindlin`` on ``triaxial-hertz``; ``moment``, the cohesion-moment law
with rolling resistance, on ``triaxial-rolling``), then four engines, each in a process of its
own, alternated over ``rounds`` rounds: refdem (one thread), refdem with ``REFDEM_THREADS=2``
(:func:`refdem.compiled.threads`: the parallel contact pass of the law and Newton, bit-identical to
one thread), ``yade -j1`` and ``yade -j2``. The figure is the **wall time** of the step loop (with
two threads the CPU time is the sum over both), the minimum over the rounds: on a shared machine a
round in which another job took a core is slower, never faster. Writes ``DIR/bench/threads.json``
and ``threads.md`` (``threads-LAW.json``, ``threads-LAW.md`` for another law than ``linear``).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from bench.cases import LAW_CASES
from bench.throughput import prepare, run_refdem, run_yade

#: row name -> (runner, threads)
ENGINES = {"refdem": ("refdem", 1), "refdem-2t": ("refdem", 2), "yade": ("yade", 1), "yade-j2": ("yade", 2)}


def run_threads(sizes, steps: int, out_dir, *, cache_dir=None, rounds: int = 2, timeout_s: float = 3600.0,
                progress: bool = True, law: str = "linear") -> dict:
    out = Path(out_dir).resolve() / "bench"
    work = out / "threads-runs"
    work.mkdir(parents=True, exist_ok=True)
    cache_dir = Path(cache_dir).resolve() if cache_dir else out / "packings"
    runs = []
    for n in sizes:
        prepare(n, cache_dir, progress=progress, law=law)
        for r in range(rounds):
            for name, (runner, threads) in ENGINES.items():
                if progress:
                    print(f"threads ({law}): N = {n}, round {r + 1}: {name}", flush=True)
                raw = (run_refdem(n, steps, cache_dir, work, timeout_s, law=law, threads=threads)
                       if runner == "refdem" else run_yade(n, steps, cache_dir, work, timeout_s, law=law, threads=threads))
                runs.append(dict(raw, engine=name, n=n, round=r + 1, wall_ms_per_step=1e3 * raw["wall_s"] / steps,
                                 cpu_ms_per_step=1e3 * raw["cpu_s"] / steps, load_average=list(os.getloadavg())))
    best = {}
    for row in runs:
        key = (row["n"], row["engine"])
        if key not in best or row["wall_ms_per_step"] < best[key]["wall_ms_per_step"]:
            best[key] = row
    table = [dict(n=n, contacts=0.5 * (best[(n, "refdem")]["contacts_start"] + best[(n, "refdem")]["contacts_end"]),
                  **{e: best[(n, e)]["wall_ms_per_step"] for e in ENGINES}) for n in sizes]
    for row in table:
        row["refdem_2t_speedup"] = row["refdem"] / row["refdem-2t"]
        row["yade_j2_speedup"] = row["yade"] / row["yade-j2"]
        row["yade_j2_over_refdem_2t"] = row["yade-j2"] / row["refdem-2t"]
    result = {"law": law, "sizes": list(sizes), "steps": steps, "rounds": rounds, "table": table, "runs": runs}
    stem = "threads" if law == "linear" else f"threads-{law}"
    (out / f"{stem}.json").write_text(json.dumps(result, indent=1))
    (out / f"{stem}.md").write_text(markdown(result))
    return result


def markdown(result: dict) -> str:
    law = result.get("law", "linear")
    lines = [f"# Two threads: refdem beside yade -j2 (`python -m bench.threads --law {law}`, "
             f"case {LAW_CASES[law][0]} scaled)", "",
             f"Wall ms per loading step, minimum over {result['rounds']} alternated rounds of {result['steps']} steps.", "",
             "| N | contacts | refdem | refdem 2 threads | yade -j1 | yade -j2 | refdem 2t speed-up | yade -j2 speed-up | "
             "**yade -j2 / refdem 2t** |", "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in result["table"]:
        lines.append(f"| {r['n']} | {r['contacts']:.0f} | {r['refdem']:.2f} | {r['refdem-2t']:.2f} | {r['yade']:.2f} | "
                     f"{r['yade-j2']:.2f} | {r['refdem_2t_speedup']:.2f} | {r['yade_j2_speedup']:.2f} | "
                     f"**{r['yade_j2_over_refdem_2t']:.2f}** |")
    loads = [row["load_average"][0] for row in result["runs"]]
    lines += ["", f"Load average (1 min) during the runs: {min(loads):.1f}–{max(loads):.1f}.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.threads", description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="4000,16000", help="comma-separated numbers of spheres")
    parser.add_argument("--steps", type=int, default=200, help="timed loading steps per run")
    parser.add_argument("--rounds", type=int, default=2, help="alternated rounds (the minimum is kept)")
    parser.add_argument("--out", default="reports/latest", help="writes OUT/bench/threads.{json,md}")
    parser.add_argument("--cache", default=None, help="packing cache (default OUT/bench/packings)")
    parser.add_argument("--law", default="linear", choices=sorted(LAW_CASES),
                        help="contact law, on its bench case (bench.cases.LAW_CASES)")
    args = parser.parse_args(argv)
    sizes = [int(x) for x in args.sizes.split(",") if x]
    if not sizes or min(sizes) < 1 or args.steps < 1 or args.rounds < 1:
        parser.error("--sizes: whole numbers >= 1; --steps, --rounds: >= 1")
    result = run_threads(sizes, args.steps, args.out, cache_dir=args.cache, rounds=args.rounds, law=args.law)
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
