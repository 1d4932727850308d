"""Throughput and memory of refdem beside ``yade -j1`` on dense triaxial samples (``demval bench``).

For each N: the bundled ``triaxial-dense`` case scaled to N spheres (box side grown as N^(1/3), so
the cloud has the same solid fraction), compacted once on refdem (cached by the packing key, see
:func:`demval.runs.prepare_packing`), then ``steps`` steps of its loading stage (servo walls,
strain-rate axial loading, friction 30 deg, global-stiffness time step) on each engine, each in a
process of its own (:mod:`bench.refdem_steps`, :mod:`bench.yade_steps`). Both time only their step
loop: no recording, no monitors.

Reported per engine and N (``<out>/bench/bench.json``, ``bench.md``, ``throughput.png``):

* particle-steps/s = N steps / t and contact-steps/s = C steps / t, C the mean number of real
  contacts over the timed steps, t the process CPU time of the loop (the wall time is reported
  too; on a shared machine it includes waiting for a core);
* refdem / YADE ratio of particle-steps/s (> 1: refdem is faster);
* memory per particle: refdem, the bytes of its scene arrays plus the peak of one step's
  temporaries (``tracemalloc``); YADE, its peak resident memory (``ru_maxrss``) above the process
  before the bodies were made; and the whole process's peak RSS for both;
* the scaling exponent b of cost ~ N^b (least squares on log t/step against log N);
* the colliders (:mod:`bench.colliders`): time per search and per step at each N.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from bench.cases import LAW_CASES, PREP_MAX_STEPS, PREP_UNBALANCED, REPO, bench_case, child_env  # noqa: F401
from bench.colliders import MAX_SEARCH_S, collider_rows
from bench.refdem_steps import loading_simulation
from bench.small_scenes import SMALL_STEPS, markdown as small_markdown, run_small
from demval.lab import resolve_loading
from demval.runs import prepare_packing
from refdem.engines import Collider
from yadebridge.bridge import job_from_resolved
from yadebridge.job import write_job
from yadebridge.process import find_yade, yade_version

DEFAULT_SIZES = (1000, 4000, 16000)
#: the sizes the Hertz–Mindlin law is benched at by default (``demval bench --hertz-sizes``)
HERTZ_SIZES = (4000,)


#: the suffix of an engine's row name under each law of :data:`bench.cases.LAW_CASES`
LAW_LABELS = {"linear": "", "hertz_mindlin": "-hertz", "moment": "-moment"}


def engine_label(engine: str, law: str) -> str:
    """The row name of an engine under a law: ``refdem``, ``yade`` (linear), ``refdem-hertz``,
    ``yade-moment``, ..."""
    return engine + LAW_LABELS[law]


def prepare(n: int, cache_dir, progress: bool = True, law: str = "linear") -> Path:
    return prepare_packing(bench_case(n, law), cache_dir, progress=progress)


#: the refdem variants of the bench: engine name -> refdem kernels (refdem.compiled)
REFDEM_VARIANTS = {"refdem": "auto", "refdem-numpy": "numpy"}


def run_refdem(n: int, steps: int, cache_dir, work: Path, timeout_s: float, engine: str = "refdem",
               law: str = "linear", threads: int = 1) -> dict:
    """One refdem variant (:data:`REFDEM_VARIANTS`): ``refdem`` runs the compiled contact passes
    when Numba is installed, ``refdem-numpy`` always the NumPy reference path; ``threads`` > 1 (row
    ``refdem-{threads}t``) the compiled loops' parallel forms (``REFDEM_THREADS``)."""
    label = engine_label(engine, law) + (f"-{threads}t" if threads > 1 else "")
    out = work / f"{label}-{n}.json"
    env = dict(child_env(), REFDEM_KERNELS=REFDEM_VARIANTS[engine], REFDEM_THREADS=str(threads))
    subprocess.run([sys.executable, "-m", "bench.refdem_steps", str(n), str(steps), str(cache_dir), str(out), "20",
                    law], check=True, env=env, timeout=timeout_s, cwd=REPO, stdin=subprocess.DEVNULL)
    return dict(json.loads(out.read_text()), engine=label)


def run_yade(n: int, steps: int, cache_dir, work: Path, timeout_s: float, law: str = "linear", threads: int = 1) -> dict:
    """``yade -j{threads}`` on the bench packing (row ``yade``, or ``yade-j{threads}``)."""
    case = bench_case(n, law)
    resolved = resolve_loading(case, prepare(n, cache_dir, progress=False, law=law))
    label = engine_label("yade", law) + (f"-j{threads}" if threads > 1 else "")
    job = write_job(job_from_resolved(resolved, work), work / f"job-{label}-{n}.json")
    out = work / f"{label}-{n}.json"
    log = work / f"{label}-{n}.log"
    with open(log, "w", encoding="utf-8") as fh:
        subprocess.run([find_yade(), f"-j{threads}", "-x", "-n", str(REPO / "bench" / "yade_steps.py"), str(job),
                        str(steps), str(out)], check=True, env=dict(child_env(), OMP_NUM_THREADS=str(threads)),
                       timeout=timeout_s, cwd=work,
                       stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    return dict(json.loads(out.read_text()), engine=label)


def summarise(row: dict, n: int) -> dict:
    """Add the throughput and memory figures to a raw engine row."""
    steps = row["steps"]
    contacts = 0.5 * (row["contacts_start"] + row["contacts_end"])
    row = dict(row, n=n, contacts=contacts)
    row["ms_per_step"] = 1e3 * row["cpu_s"] / steps
    row["wall_ms_per_step"] = 1e3 * row["wall_s"] / steps
    row["particle_steps_per_s"] = n * steps / row["cpu_s"]
    row["contact_steps_per_s"] = contacts * steps / row["cpu_s"]
    row["peak_rss_mb"] = row["max_rss_bytes"] / 2**20
    if "state_bytes" in row:  # refdem: its arrays + the temporaries of a step (tracemalloc)
        row["bytes_per_particle"] = (row["state_bytes"] + row["step_peak_bytes"]) / n
    else:  # YADE: peak RSS above the process before the bodies were made
        row["bytes_per_particle"] = max(row["max_rss_bytes"] - row["max_rss_before_bytes"], 0) / n
    return row


def scaling_exponent(ns, ms) -> float:
    """b of ``cost = a N^b`` (least squares in log-log); NaN with fewer than two sizes."""
    ns, ms = np.asarray(ns, float), np.asarray(ms, float)
    ok = np.isfinite(ms) & (ms > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(ns[ok]), np.log(ms[ok]), 1)[0])


def run_bench(sizes=DEFAULT_SIZES, steps: int = 200, out_dir="reports/latest", *, cache_dir=None,
              engines=("refdem", "refdem-numpy", "yade"), colliders: bool = True, progress: bool = True,
              timeout_s: float = 3600.0, hertz_sizes=HERTZ_SIZES, small: bool = False, small_steps: int | None = None) -> dict:
    """Run the benchmark and write ``<out_dir>/bench/{bench.json, bench.md, throughput.png}``.

    ``small``: also the small-scene series (:mod:`bench.small_scenes`, ``small_steps`` timed steps
    per run), on ``refdem`` and, when among ``engines``, ``yade``.

    ``hertz_sizes``: the sizes at which the Hertz–Mindlin law (``triaxial-hertz`` scaled) also runs,
    on ``refdem`` and ``yade`` (rows ``refdem-hertz``, ``yade-hertz``)."""

    out = Path(out_dir).resolve() / "bench"  # absolute: the engine processes run in other folders
    out.mkdir(parents=True, exist_ok=True)
    cache_dir = Path(cache_dir).resolve() if cache_dir else out / "packings"
    work = out / "runs"
    work.mkdir(parents=True, exist_ok=True)
    rows, collider_table, slow = [], [], set()
    for n in sizes:
        if progress:
            print(f"bench: N = {n}: packing", flush=True)
        prepare(n, cache_dir, progress=progress)
        ref = None
        for engine in engines:
            if progress:
                print(f"bench: N = {n}: {steps} steps on {engine}", flush=True)
            if engine in REFDEM_VARIANTS:
                raw = run_refdem(n, steps, cache_dir, work, timeout_s, engine)
            else:
                raw = run_yade(n, steps, cache_dir, work, timeout_s)
            row = summarise(raw, n)
            rows.append(row)
            ref = row if engine == "refdem" else ref
        if colliders:
            sim = loading_simulation(n, cache_dir)
            rate = ref["searches"] / ref["steps"] if ref else 0.0

            skin = sim.engine(Collider).verlet.skin
            for row in collider_rows(sim.scene, skin, rate, skip=slow):
                row["n"] = n
                if row["search_s"] > MAX_SEARCH_S:
                    slow.add(row["method"])
                collider_table.append(row)
    for n in hertz_sizes:
        if progress:
            print(f"bench: N = {n}, Hertz-Mindlin: packing", flush=True)
        prepare(n, cache_dir, progress=progress, law="hertz_mindlin")
        for engine in (e for e in engines if e in ("refdem", "yade")):
            if progress:
                print(f"bench: N = {n}, Hertz-Mindlin: {steps} steps on {engine}", flush=True)
            raw = (run_refdem(n, steps, cache_dir, work, timeout_s, engine, law="hertz_mindlin") if engine == "refdem"
                   else run_yade(n, steps, cache_dir, work, timeout_s, law="hertz_mindlin"))
            rows.append(summarise(raw, n))
    result = {"sizes": list(sizes), "hertz_sizes": list(hertz_sizes), "steps": steps, "rows": rows,
              "colliders": collider_table, "ratios_hertz": ratios(rows, "refdem-hertz", "yade-hertz"),
              "ratios": ratios(rows), "ratios_numpy": ratios(rows, "refdem-numpy"), "scaling": {e: scaling_exponent([r["n"] for r in rows if r["engine"] == e],
                                                                      [r["ms_per_step"] for r in rows if r["engine"] == e])
                                                  for e in engines},
              "machine": machine_info()}
    if small:
        result["small"] = run_small(out / "small", steps=small_steps or SMALL_STEPS, progress=progress,
                                    engines=tuple(e for e in engines if e in ("refdem", "yade")), timeout_s=timeout_s)
    (out / "bench.json").write_text(json.dumps(result, indent=1))
    (out / "bench.md").write_text(markdown(result))
    plot(result, out / "throughput.png")
    return result


def ratios(rows, engine: str = "refdem", reference: str = "yade") -> dict:
    """N -> ``engine``/``reference`` ratio of particle-steps/s (only where both ran)."""
    by = {(r["engine"], r["n"]): r for r in rows}
    return {str(n): by[(engine, n)]["particle_steps_per_s"] / by[(reference, n)]["particle_steps_per_s"]
            for (e, n) in by if e == engine and (reference, n) in by}


def machine_info() -> dict:
    import platform

    import scipy

    info = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "cpus": os.cpu_count(), "load_average": list(os.getloadavg())}
    try:
        info["yade"] = yade_version()
    except Exception:  # no yade: the refdem-only bench still runs
        info["yade"] = None
    return info


def markdown(result: dict) -> str:
    rows = result["rows"]
    lines = ["# Throughput: refdem beside YADE (`demval bench`)", "",
             f"Dense triaxial samples, {result['steps']} loading steps per engine and N, one core each; "
             "times are the CPU time of the step loop (wall time in brackets). Memory per particle: "
             "refdem, its scene arrays + the peak of a step's temporaries (tracemalloc); YADE, its peak RSS "
             "above the process before the bodies were made. Peak RSS is the whole process.", "",
             "| N | engine | contacts | ms/step (wall) | particle-steps/s | contact-steps/s | peak RSS MB | B/particle |",
             "|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['n']} | {r['engine']} | {r['contacts']:.0f} | {r['ms_per_step']:.2f} "
                     f"({r['wall_ms_per_step']:.2f}) | {r['particle_steps_per_s']:.3g} | "
                     f"{r['contact_steps_per_s']:.3g} | {r['peak_rss_mb']:.0f} | {r['bytes_per_particle']:.0f} |")
    kernels = {r["engine"]: r.get("kernels") for r in rows if r["engine"] in REFDEM_VARIANTS}
    lines += ["", f"refdem / YADE particle-steps/s (refdem kernels: {kernels.get('refdem', '?')}): " + (", ".join(
        f"N = {n}: **{v:.2f}**" for n, v in result["ratios"].items()) or "(YADE not run)"), "",
        "refdem-numpy (the NumPy reference path) / YADE: " + (", ".join(
            f"N = {n}: {v:.2f}" for n, v in result.get("ratios_numpy", {}).items()) or "(not run)"), "",
        "Hertz–Mindlin law (`triaxial-hertz` scaled; rows `refdem-hertz`, `yade-hertz`), refdem / YADE: " + (
            ", ".join(f"N = {n}: **{v:.2f}**" for n, v in result.get("ratios_hertz", {}).items()) or "(not run)"), "",
        "Scaling exponent b of cost ~ N^b: " + ", ".join(
            f"{e} {b:.2f}" for e, b in result["scaling"].items() if not math.isnan(b)), ""]
    if result["colliders"]:
        lines += ["## Colliders (sphere-pair search on the same packing)", "",
                  "Per step = check without search + search x (searches per step of the refdem run).", "",
                  "| N | method | pairs | ms/search | ms/check | ms/step |", "|---:|---|---:|---:|---:|---:|"]
        for c in result["colliders"]:
            lines.append(f"| {c['n']} | {c['method']} | {c['pairs']} | {1e3 * c['search_s']:.2f} | "
                         f"{1e3 * c['check_s']:.3f} | {1e3 * c['per_step_s']:.3f} |")
    if result.get("small"):
        lines += ["", *small_markdown(result["small"])]
    m = result["machine"]
    lines += ["", f"Machine: {m['cpus']} cores, load average {m['load_average'][0]:.1f} at the end; "
              f"Python {m['python']}, NumPy {m['numpy']}, SciPy {m['scipy']}, YADE {m['yade']}.", ""]
    return "\n".join(lines)


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for engine, style in (("refdem", "o-"), ("refdem-numpy", "^:"), ("yade", "s--"), ("refdem-hertz", "D"),
                          ("yade-hertz", "x")):
        rs = [r for r in result["rows"] if r["engine"] == engine]
        if not rs:
            continue
        ns = [r["n"] for r in rs]
        ax1.plot(ns, [r["particle_steps_per_s"] for r in rs], style, label=engine)
        b = result["scaling"].get(engine, float("nan"))
        ax2.plot(ns, [r["ms_per_step"] for r in rs], style, label=engine if math.isnan(b) else f"{engine} (b = {b:.2f})")
    for ax in (ax1, ax2):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("N spheres")
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # a bench of small scenes only has no rows here
            ax.legend()
    ax1.set_ylabel("particle-steps / s (one core)")
    ax2.set_ylabel("ms / step")
    fig.suptitle("Dense triaxial loading: refdem beside yade -j1")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
