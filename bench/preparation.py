"""The packing preparation of the bundled laboratory cases: steps, CPU and the packings' quality.

    python -m bench.preparation [--cases a,b] [--seeds N] [--loading] [--set key=value ...] [--json OUT]
    python -m bench.preparation --compare BEFORE.json AFTER.json
    python -m bench.preparation --compare-reports BEFORE/report.json AFTER/report.json

For each bundled laboratory case with preparation stages (``prepare = true``) and each of its
seeds (the report's: ``seed .. seed + n - 1`` with n from :data:`validation.tolerances.ENSEMBLES`,
1 for the other cases; ``--seeds`` sets n for every case), the preparation runs in-process on
refdem into a temporary folder. Per packing: the steps of each preparation stage, the CPU time
(``time.process_time()``; Numba and the compiled loops are loaded before the clocks start), and the
packing's quality at its last step: porosity, coordination, the stress reached over its goal
(triaxial / biaxial: the mean of the stress-controlled axes; shear: the normal stress) and the
unbalanced force. ``--loading`` also runs the loading stages on refdem from each packing and
adds the curve metrics the report judges (validation.metrics: peak and residual friction angles,
E50 where the kind has it; the shear box's peak and residual T/N).

Printed as a table per case: mean and sample standard deviation over the seeds. ``--json`` keeps
every packing's numbers; ``--compare`` reads two such files (before, after) and prints, per case,
the ratio of the mean steps and CPU, and for each quality the shift of the mean in units of the
before ensemble's standard deviation, with the verdict of :func:`same_quality`.
``--compare-reports`` reads two ``report.json`` files (``demval report``, or validation.report's
build_report on some cases) and prints, per case both hold, the preparation CPU of all its packings
(the noise ensemble's included) and, per ensemble metric, refdem's mean ± 95 % half-width before and
after, the shift in before standard deviations, and the report's verdict after.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import stats

from demval.case import list_bundled_cases, load_case
from demval.lab import has_preparation, is_lab, resolve_loading, resolve_preparation
from demval.results import read_results
from refdem.run import run_resolved
from validation import tolerances as tol
from validation.metrics import metrics

#: the packing's quality at the end of the preparation (the columns of the table)
QUALITY = ("porosity", "coordination", "stress_ratio", "unbalanced")
#: the qualities judged against the before ensemble; the stop rule's own (stress, unbalanced force)
#: are shown as their worst packing
JUDGED = ("porosity", "coordination")
STOP_RULE = ("stress_ratio", "unbalanced")
#: the loading metrics ``--loading`` adds, per kind (validation.metrics names)
LOADING = {"triaxial": ("phi_peak", "phi_residual", "E50"), "biaxial": ("phi_peak", "phi_residual", "E50"),
           "shear": ("phi_peak", "phi_residual")}
#: "the same quality": a mean shift of at most this many standard deviations of the before ensemble
#: (with at least two packings on each side, also no difference at SAME_ALPHA in Welch's test)
SAME_SD = 0.5
SAME_ALPHA = 0.05


def prep_cases() -> list[str]:
    """The bundled laboratory cases that have preparation stages."""
    out = []
    for name in list_bundled_cases():
        case = load_case(name)
        if is_lab(case) and has_preparation(case):
            out.append(name)
    return out


def report_seeds(case, n: int | None = None) -> list[int]:
    """The report's seeds of ``case`` (n packings from its own seed)."""
    n = tol.ENSEMBLES.get(case.name, 1) if n is None else n
    return [case.seed + i for i in range(n)]


def stress_ratio(case, last) -> float:
    """Stress reached over its goal at the last record: the mean over the stress-controlled axes
    of the last preparation stage (triaxial, biaxial) or the normal stress (shear)."""
    prep = [s for s in case.to_dict()["stages"] if s.get("prepare")]
    stage = prep[-1]
    if case.kind == "shear":
        return float(last["normal_stress"]) / float(stage["normal_stress"])
    ratios = []
    for axis in "xyz":
        ctl = stage.get(axis)
        if isinstance(ctl, dict) and "stress" in ctl:
            ratios.append(float(last[f"stress_{axis * 2}"]) / float(ctl["stress"]))
    return float(np.mean(ratios))


def measure_packing(name: str, seed: int, overrides=(), loading: bool = False, folder=None) -> dict:
    """Prepare the packing of ``name`` at ``seed`` in ``folder`` (default: a new temporary one; and
    run its loading with ``loading``): steps, CPU seconds, quality (:data:`QUALITY`) and the
    loading metrics."""
    case = load_case(name, [*overrides, f"seed={seed}"])
    folder = Path(folder) if folder is not None else Path(tempfile.mkdtemp(prefix="prep-"))
    resolved = resolve_preparation(case)
    t = time.process_time()
    path = run_resolved(resolved, folder / "packing.h5", progress=False)
    cpu = time.process_time() - t
    res = read_results(path)
    stages = json.loads(res.attrs["lab_stages"])
    last = res.series.iloc[-1]
    row = dict(case=name, seed=seed, status=res.status, cpu_s=cpu,
               steps=int(sum(s["steps"] or 0 for s in stages)),
               stage_steps={s["name"]: s["steps"] for s in stages},
               stop={s["name"]: s["reason"] for s in stages},
               porosity=float(last["porosity"]), coordination=float(last["coordination"]),
               stress_ratio=stress_ratio(case, last), unbalanced=float(last["unbalanced"]))
    if loading and res.status == "ok":
        out = run_resolved(resolve_loading(case, path), folder / "loading.h5", progress=False)
        m = metrics(read_results(out))
        row.update({k: float(m[k]) for k in LOADING[case.kind] if k in m})
    return row


def summary(rows: list[dict], key: str) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for one packing) of ``key`` over ``rows``."""
    v = np.array([r[key] for r in rows if key in r], float)
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def same_quality(before, after) -> tuple[float, bool]:
    """Shift of the mean of ``after`` from the mean of ``before`` in before standard deviations,
    and whether it is "the same": at most :data:`SAME_SD` standard deviations, or (two packings
    or more on each side) no difference at :data:`SAME_ALPHA` in Welch's test."""
    b, a = np.asarray(before, float), np.asarray(after, float)
    sd = float(b.std(ddof=1)) if len(b) > 1 else 0.0
    shift = float(a.mean() - b.mean())
    z = shift / sd if sd > 0 else (0.0 if shift == 0 else np.inf)
    if abs(z) <= SAME_SD:
        return z, True
    if len(a) > 1 and len(b) > 1 and sd > 0:
        return z, bool(stats.ttest_ind(a, b, equal_var=False).pvalue > SAME_ALPHA)
    return z, False


def table(rows: list[dict]) -> str:
    keys = ["steps", "cpu_s", *QUALITY, *sorted({k for r in rows for ks in LOADING.values() for k in ks if k in r})]
    lines = ["| case | seeds | " + " | ".join(keys) + " |", "|---|---:|" + "---:|" * len(keys)]
    for name in dict.fromkeys(r["case"] for r in rows):
        mine = [r for r in rows if r["case"] == name]
        cells = []
        for k in keys:
            if not any(k in r for r in mine):
                cells.append("")
                continue
            mean, sd = summary(mine, k)
            cells.append(f"{mean:.4g} ± {sd:.2g}" if k not in ("steps",) else f"{mean:.0f} ± {sd:.0f}")
        lines.append(f"| {name} | {len(mine)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def compare(before: list[dict], after: list[dict]) -> str:
    """Per case: before/after mean steps and CPU, their ratios, and each quality's shift."""
    head = ("| case | packings | steps before | steps after | steps ÷ | CPU before s | CPU after s | CPU ÷ | "
            "quality: mean shift in sd of before (one packing: before → after); the stop rule's worst packing |")
    lines = [head, "|---|---|---:|---:|---:|---:|---:|---:|---|"]
    total = {"b": 0.0, "a": 0.0}
    for name in dict.fromkeys(r["case"] for r in before):
        b = [r for r in before if r["case"] == name]
        a = [r for r in after if r["case"] == name]
        if not a:
            continue
        sb, sa = summary(b, "steps")[0], summary(a, "steps")[0]
        cb, ca = summary(b, "cpu_s")[0], summary(a, "cpu_s")[0]
        total["b"] += cb * len(b)
        total["a"] += ca * len(a)
        shifts = []
        for k in [*JUDGED, *{k for ks in LOADING.values() for k in ks}]:
            vb = [r[k] for r in b if k in r and np.isfinite(r[k])]
            va = [r[k] for r in a if k in r and np.isfinite(r[k])]
            if len(vb) < 2:
                if vb and va:
                    shifts.append(f"{k} {np.mean(vb):.4g} → {np.mean(va):.4g}")
                continue
            if va:
                z, ok = same_quality(vb, va)
                shifts.append(f"{k} {z:+.2f}{'' if ok else ' (differs)'}")
        worst = {k: (max(abs(r[k] - (1.0 if k == "stress_ratio" else 0.0)) for r in b),
                     max(abs(r[k] - (1.0 if k == "stress_ratio" else 0.0)) for r in a)) for k in STOP_RULE}
        shifts.append(f"max |stress/goal - 1| {worst['stress_ratio'][0]:.4f} → {worst['stress_ratio'][1]:.4f}, "
                      f"max unbalanced {worst['unbalanced'][0]:.4f} → {worst['unbalanced'][1]:.4f}")
        lines.append(f"| {name} | {len(b)} / {len(a)} | {sb:.0f} | {sa:.0f} | {sb / sa:.2f} | {cb:.2f} | {ca:.2f} | {cb / ca:.2f} | "
                     + ", ".join(shifts) + " |")
    lines.append(f"| all packings (CPU sum) | | | | | {total['b']:.1f} | {total['a']:.1f} | "
                 f"{total['b'] / max(total['a'], 1e-12):.2f} | |")
    return "\n".join(lines)


def report_comparison(before: dict, after: dict) -> str:
    """Two report.json files side by side: preparation CPU per case, refdem's ensemble metrics."""
    def prep_cpu(report, name):
        runs = [r for r in report["runs"] if r["engine"] == "prepare" and r["task"].startswith(f"{name} seed ")]
        return sum(r["cpu_s"] for r in runs), len(runs)

    lines = ["| case | packings | preparation CPU before s | after s | ÷ |", "|---|---:|---:|---:|---:|"]
    rows_b = {r["name"]: r for r in before["rows"]}
    names = [r["name"] for r in after["rows"] if r["name"] in rows_b]
    for name in names:
        (cb, nb), (ca, na) = prep_cpu(before, name), prep_cpu(after, name)
        if nb and na:
            lines.append(f"| {name} | {na} | {cb:.1f} | {ca:.1f} | {cb / max(ca, 1e-12):.2f} |")
    lines += ["", "| case | metric | refdem before | refdem after | shift (sd before) | ensemble check after |",
              "|---|---|---:|---:|---:|---|"]
    for name in names:
        checks_b = {c["name"]: c for c in rows_b[name]["checks"] if c["kind"] == "ensemble"}
        for c in (c for r in after["rows"] if r["name"] == name for c in r["checks"] if c["kind"] == "ensemble"):
            b = checks_b.get(c["name"])
            if b is None:
                continue
            (mb, hb, nb), (ma, ha, na) = b["values"]["ref"], c["values"]["ref"]
            sd = hb * np.sqrt(nb) / stats.t.ppf(0.975, nb - 1) if nb > 1 else 0.0
            shift = (ma - mb) / sd if sd > 0 else 0.0
            verdict = {True: "pass", False: "FAIL", None: "not judged"}[c.get("passed")]
            lines.append(f"| {name} | {c['name']} | {mb:.4g} ± {hb:.2g} | {ma:.4g} ± {ha:.2g} | {shift:+.2f} | {verdict} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.preparation", description=__doc__.splitlines()[0])
    ap.add_argument("--cases", help="comma-separated case names (default: every bundled case with a preparation)")
    ap.add_argument("--seeds", type=int, help="packings per case (default: the report's ensemble size)")
    ap.add_argument("--loading", action="store_true", help="also run the loading on refdem (curve metrics)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="a case override key=value")
    ap.add_argument("--json", type=Path, help="write every packing's numbers here")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    ap.add_argument("--compare-reports", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = ap.parse_args(argv)
    if args.compare_reports:
        before, after = (json.loads(p.read_text()) for p in args.compare_reports)
        print(report_comparison(before, after))
        return 0
    if args.compare:
        before, after = (json.loads(p.read_text()) for p in args.compare)
        print(compare(before, after))
        return 0
    try:
        import refdem.compiled.sphere_contacts  # noqa: F401  (Numba loaded before the clocks)
    except ImportError:
        pass
    names = args.cases.split(",") if args.cases else prep_cases()
    rows = []
    for name in names:
        for seed in report_seeds(load_case(name), args.seeds):
            row = measure_packing(name, seed, args.overrides, args.loading)
            print(f"{name} seed {seed}: {row['status']}, {row['steps']} steps {row['stage_steps']}, "
                  f"{row['cpu_s']:.2f} s CPU, porosity {row['porosity']:.4f}, Z {row['coordination']:.2f}, "
                  f"stress/goal {row['stress_ratio']:.4f}, unbalanced {row['unbalanced']:.4f}", flush=True)
            rows.append(row)
            if args.json:
                args.json.write_text(json.dumps(rows, indent=1))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
