"""The main job: every bundled case on both engines, then ``report.md``, ``index.html``, ``report.json``.

Per case: status, steps, run time and steps/s of each engine, engine versions, case hash and seed;
the checks of :mod:`validation.compare` (elementary cases: record by record and against the
analytic answer; laboratory tests: the shared-state window, and the curve metrics — judged by
ensembles where :data:`validation.tolerances.ENSEMBLES` asks for them, shown otherwise); curves with
ensemble bands, energies, the biaxial sample's force chains, a view of the 3D samples, ParaView
files. A summary at the top says what passed and what failed, by how much; the bench and sweep
pages (``<out>/bench/``, ``<out>/sweep/``) are linked when present.

Runs go through :mod:`validation.runner` (``jobs`` processes, results cached per file), so a
second report reruns only what changed. Budget on 2 cores (see README): the full report is the
sum of its runs divided by two plus a little; ``report.json`` records every run's wall time.

Every number printed comes from a results file named in ``report.json`` (tests/test_report.py
recomputes them).
"""
from __future__ import annotations

import html
import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from demval.case import list_bundled_cases, load_case
from demval.results import read_results
from validation import compare, plots, runtime
from validation import tolerances as tol
from validation.junit import write_report_junit
from validation.metrics import metric_table, metrics, unit_of
from validation.runner import Outcome, Task, case_tasks, run_tasks
from validation.vtk import write_series

LAB_KINDS = ("triaxial", "biaxial", "shear")
#: about this many VTK snapshots per run when bodies are recorded (small samples)
VTK_RECORDS = 20


@dataclass(frozen=True)
class CasePlan:
    """One case of the report: a bundled name (or path), ``overrides`` (``--set`` style), the
    ensemble size ``seeds`` (1: the case's own seed only) and the label it is shown under."""

    name: str
    overrides: tuple[str, ...] = ()
    seeds: int = 1
    label: str | None = None

    @property
    def title(self) -> str:
        return self.label or Path(self.name).stem


def default_plan() -> list[CasePlan]:
    """Every bundled case, with the ensemble sizes of :data:`validation.tolerances.ENSEMBLES`."""
    return [CasePlan(n, seeds=tol.ENSEMBLES.get(n, 1)) for n in list_bundled_cases()]


def fmt(x) -> str:
    """How every number is printed (tests/test_report.py parses it back)."""
    if x is None:
        return "–"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    return "nan" if not np.isfinite(x) else f"{x:.6g}"


# --- running ------------------------------------------------------------------------------------
def plan_tasks(plan, runs: Path, engines) -> dict[CasePlan, list[Task]]:
    out = {}
    for p in plan:
        case = load_case(p.name, list(p.overrides))
        seeds = [case.seed + i for i in range(p.seeds)]
        noise = [s + tol.NOISE_SEED_OFFSET for s in seeds] if p.seeds > 1 else []
        out[p] = case_tasks(p.name, runs / p.title, overrides=p.overrides, seeds=seeds, engines=engines, noise_seeds=noise,
                            packing=case.kind in LAB_KINDS)
    return out


def _rel(path: Path, out: Path) -> str:
    return Path(path).resolve().relative_to(out.resolve()).as_posix()


# --- one case -----------------------------------------------------------------------------------
def assemble(p: CasePlan, tasks: list[Task], done: dict[Task, Outcome], out: Path, img: Path) -> dict:
    """The report row of one case: runs, checks, metrics, pictures, VTK links."""
    case = load_case(p.name, list(p.overrides))
    seed0 = case.seed
    row = dict(label=p.title, name=case.name, kind=case.kind, description=case.description, seed=seed0,
               sha=case.sha256(), seeds=p.seeds, engines={}, checks=[], errors=[], plots=[], vtk={},
               metrics={}, sources={})
    members: dict[str, list] = {}
    noise = {s + tol.NOISE_SEED_OFFSET for s in range(seed0, seed0 + p.seeds)} if p.seeds > 1 else set()
    for t in tasks:
        o = done[t]
        if o.error:
            row["errors"].append(f"{t.label}: {o.error}")
            continue
        if t.engine == "prepare":
            continue
        label = "yade_b" if t.seed in noise else t.engine
        res = read_results(o.path)
        members.setdefault(label, []).append(res)
        if t.seed == seed0:
            a = res.attrs
            wall = float(a["wall_time_s"])
            row["engines"][t.engine] = dict(status=a["status"], steps=int(a["steps"]), wall=wall,
                                            steps_per_s=int(a["steps"]) / max(wall, 1e-9),
                                            version=str(a["engine_version"]), message=str(a["message"]),
                                            cached=o.cached, file=_rel(o.path, out))
            row["sources"][t.engine] = _rel(o.path, out)
    primary = {e: members[e][0] for e in ("ref", "yade") if e in members}
    if not primary:
        return row
    row["checks"] += compare.status(primary)
    both = {"ref", "yade"} <= set(primary)
    if case.kind in LAB_KINDS:
        _lab(row, case, p, members, primary, both, img)
    else:
        if both:
            row["checks"] += compare.exact(primary["ref"], primary["yade"])
        row["checks"] += compare.analytic(case, primary)
        png = plots.plot_energies(primary, img / f"{p.title}-energy.png", f"{p.title}: energies")
        row["plots"].append(("energies", _rel(png, out)))
    return row


def _lab(row, case, p, members, primary, both, img) -> None:
    kind = case.kind
    out = img.parent
    if both:
        row["checks"] += compare.window(primary["ref"], primary["yade"], kind)
    row["metrics"] = {e: metrics(r, kind) for e, r in primary.items()}
    ensemble = p.seeds > 1 and both and all(len(members.get(e, ())) >= 2 for e in ("ref", "yade", "yade_b"))
    if ensemble:
        per = {e: [metrics(r, kind) for r in members[e]] for e in ("ref", "yade", "yade_b")}
        row["ensemble_members"] = {e: [_rel(r.path, out) for r in members[e]] for e in per}
        row["checks"] += compare.ensemble_checks(kind, per)
    elif p.seeds > 1:
        row["errors"].append("ensemble incomplete: fewer than two good runs per engine")
    else:
        row["checks"] += compare.single_metrics(kind, row["metrics"])
    curves = {e: members[e] for e in ("ref", "yade", "yade_b") if e in members} if ensemble else \
        {e: [r] for e, r in primary.items()}
    png = plots.plot_curves(kind, curves, img / f"{p.title}-curves.png", f"{p.title}")
    row["plots"].append(("curves", _rel(png, out)))
    finals = {e: r.final for e, r in primary.items() if r.final}
    if finals:
        if kind == "biaxial":
            png = plots.plot_force_chains(finals, img / f"{p.title}-force-chains.png",
                                          f"{p.title}: force chains at the end (width ∝ |Fn|, red compression, blue tension)")
            row["plots"].append(("force chains", _rel(png, out)))
        else:
            view = dict(elevation=10.0, azimuth=0.0) if kind == "shear" else {}  # shear: along z, onto the x-y plane
            png = plots.plot_sample_view(finals, img / f"{p.title}-sample.png", f"{p.title}: the sample at the end", **view)
            row["plots"].append(("sample", _rel(png, out)))

    for e, r in primary.items():
        pvd = write_series(r, out / "vtk" / p.title / e, every=max(1, len(r.series) // VTK_RECORDS))
        row["vtk"][e] = {name: _rel(pvd.parent / name, out) for name in ("spheres.pvd", "final.vtu", "walls.vtu", "cell.vtu")
                         if (pvd.parent / name).exists()}


def verdict(row) -> bool:
    """Pass: no error, every judged check passes, and something was compared between engines
    when both ran (status alone is not a pass)."""
    if row["errors"] or not row["engines"]:
        return False
    judged = [c for c in row["checks"] if c.passed is not None]
    compared = [c for c in judged if c.kind != "status"]
    if len(row["engines"]) > 1 and not compared:
        return False
    return all(c.passed for c in judged)


# --- the whole report -----------------------------------------------------------------------------
def build_report(out: Path, plan=None, engines=("ref", "yade"), *, jobs: int = 2, progress: bool = True,
                 fresh: bool = False, junit=None) -> Path:
    """Run the plan (default: every bundled case) and write the report; -> ``out/index.html``.
    ``junit``: also write every check's verdict there as JUnit XML (validation/junit.py)."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs, img = out / "runs", out / "img"
    img.mkdir(exist_ok=True)
    engines = tuple(engines)
    notes = []
    if "yade" in engines and shutil.which("yade") is None:
        engines = tuple(e for e in engines if e != "yade")
        notes.append("yade is not installed (apt-get install -y yade): refdem only.")
    plan = list(plan or default_plan())
    if fresh and runs.exists():
        shutil.rmtree(runs)
    by_case = plan_tasks(plan, runs, engines)
    done = run_tasks([t for ts in by_case.values() for t in ts], jobs=jobs, progress=progress)
    rows = [assemble(p, ts, done, out, img) for p, ts in by_case.items()]
    if junit:
        write_report_junit(junit, rows, verdict)
    budget = dict(jobs=jobs, wall_s=time.perf_counter() - t0, runs=sum(t.engine != "prepare" for t in done),
                  cached=sum(o.cached for o in done.values()),
                  run_s={e: sum(o.wall_s for t, o in done.items() if t.engine == e) for e in ("prepare", "ref", "yade")},
                  cpu_s={e: sum(o.cpu_s for t, o in done.items() if t.engine == e) for e in ("prepare", "ref", "yade")},
                  case_cpu=[t.to_dict() for t in runtime.case_run_times(done)])
    return write_report(out, rows, engines, notes, budget, done)


def _summary(rows):
    passed = [r for r in rows if verdict(r)]
    failed = []
    for r in rows:
        for e in r["errors"]:
            failed.append((r["label"], "error", e, None, None))
        for c in r["checks"]:
            if c.passed is False:
                failed.append((r["label"], f"{c.kind}: {c.name}", c.detail, c.value, c.tolerance))
        if not verdict(r) and not r["errors"] and all(c.passed is not False for c in r["checks"]):
            failed.append((r["label"], "nothing compared", "both engines ran but no check compared them", None, None))
    closest = sorted(((c.margin, r["label"], c) for r in rows for c in r["checks"]
                      if c.passed and c.margin is not None), key=lambda x: -x[0])[:5]
    return passed, failed, closest


def _extras(out: Path):
    """Pages of ``demval bench``, ``demval sweep`` and ``demval calibrate`` written into the report directory."""
    extras = []
    for name, title in (("bench", "Throughput (demval bench)"), ("sweep", "Run time against error (demval sweep)"),
                        ("calibration", "Calibration (demval calibrate)")):
        d = out / name
        if d.is_dir():
            pages = sorted(d.glob("*.md")) + sorted(d.glob("*.html"))
            pngs = sorted(d.glob("*.png"))
            if pages or pngs:
                extras.append((title, [_rel(x, out) for x in pages], [_rel(x, out) for x in pngs]))
    return extras


def _check_dict(c: compare.Check) -> dict:
    d = asdict(c)
    d["values"] = json.loads(json.dumps(d["values"], default=float))
    return d


def write_report(out: Path, rows, engines, notes, budget, done) -> Path:
    passed, failed, closest = _summary(rows)
    extras = _extras(out)
    data = dict(engines=list(engines), notes=notes, budget=budget, passed=len(passed), cases=len(rows),
                rows=[{**{k: v for k, v in r.items() if k != "checks"}, "checks": [_check_dict(c) for c in r["checks"]],
                       "verdict": verdict(r)} for r in rows],
                runs=[dict(task=t.label, engine=t.engine, seed=t.seed, wall_s=o.wall_s, cpu_s=o.cpu_s, cached=o.cached,
                           file=_rel(o.path, out) if o.path else None, error=o.error) for t, o in done.items()])
    (out / "report.json").write_text(json.dumps(data, indent=1, default=float))
    (out / "report.md").write_text(markdown(rows, engines, notes, budget, passed, failed, closest, extras))
    (out / "index.html").write_text(to_html(rows, engines, notes, budget, passed, failed, closest, extras))
    return out / "index.html"


ENSEMBLE_CAPTION = ("Metrics, mean ± 95 % half-width over the packings (validation/metrics.py). Tolerance: the "
                    "difference of means chance gives, t·se with the scatter between packings that two YADE "
                    f"ensembles measure (Welch test at {tol.ENSEMBLE_ALPHA:g}, validation/ensemble.py):")
SINGLE_CAPTION = ("Metrics of the case's packing (validation/metrics.py); one packing per engine is not judged: past "
                  "the shared-state window the engines diverge by chaos, only ensembles can judge them:")


def _metric_rows(r):
    """(metric label, unit, refdem, yade, difference, tolerance, verdict) of a laboratory case."""
    kind = r["kind"]
    if kind not in LAB_KINDS:
        return []
    units = {m.name: unit_of(m, kind) for m in metric_table(kind)}
    out = []
    for c in r["checks"]:
        if c.kind not in ("metric", "ensemble"):
            continue
        if c.kind == "ensemble":
            val = {e: (f"{fmt(v[0])} ± {fmt(v[1])}" if np.isfinite(v[1]) else fmt(v[0])) for e, v in c.values.items()}
            tolerance = fmt(c.tolerance)
        else:
            val = {e: fmt(v) for e, v in c.values.items()}
            tolerance = "–"
        verdict_ = "not judged" if c.passed is None else ("pass" if c.passed else "FAIL")
        out.append((c.name, units[c.name], val.get("ref", "–"), val.get("yade", "–"), fmt(c.value), tolerance, verdict_,
                    val.get("yade_b")))
    return out


def _seeds(r) -> str:
    if r["seeds"] == 1:
        return str(r["seed"])
    return f"{r['seed']} .. {r['seed'] + r['seeds'] - 1} (+ noise ensemble)"


def _ensemble_note(r) -> str:
    n = r["seeds"]
    return "" if n == 1 else f" (ensemble of {n} packings per engine + {n} for the YADE noise floor)"


def markdown(rows, engines, notes, budget, passed, failed, closest, extras) -> str:
    L = ["# demval report", "",
         f"**{len(passed)} of {len(rows)} cases pass** (engines: {', '.join(engines)}). "
         f"Report built in {budget['wall_s']:.0f} s with {budget['jobs']} parallel runs "
         f"({budget['runs']} runs, {budget['cached']} from the cache).", ""]
    L += [f"- {n}" for n in notes]
    if failed:
        L += ["", "## What failed", "", "| case | check | value | tolerance | value / tolerance | detail |", "|---|---|---|---|---|---|"]
        for label, name, detail, v, t in failed:
            ratio = fmt(v / t) if v is not None and t else "–"
            L.append(f"| {label} | {name} | {fmt(v)} | {fmt(t)} | {ratio} | {detail} |")
    else:
        L += ["", "Nothing failed."]
    if closest:
        L += ["", "Closest passes (value / tolerance): " + ", ".join(f"{lab} {c.kind} {c.name} {fmt(m)}" for m, lab, c in closest)]
    if budget.get("case_cpu"):
        L += ["", "## Run time", "", runtime.CAPTION, "", "| " + " | ".join(runtime.TABLE_HEAD) + " |",
              "|" + "---|" * len(runtime.TABLE_HEAD)]
        L += ["| " + " | ".join(row) + " |" for row in runtime.table_rows(budget["case_cpu"])]
    L += ["", "## Cases", "", "| case | kind | verdict | seeds | case hash |", "|---|---|---|---|---|"]
    L += [f"| [{r['label']}](#{r['label']}) | {r['kind']} | {'pass' if verdict(r) else 'FAIL'} | "
          f"{_seeds(r)} | {r['sha'][:12]} |"
          for r in rows]
    for title, pages, pngs in extras:
        L += ["", f"## {title}", ""] + [f"- [{x}]({x})" for x in pages] + [f"![{title}]({x})" for x in pngs]
    for r in rows:
        L += ["", f"## {r['label']}", "", f"<a id='{r['label']}'></a>", "",
              (r["description"].splitlines()[0] if r["description"] else ""), "",
              f"kind {r['kind']}, seed {r['seed']}, case hash {r['sha'][:12]}, verdict **{'pass' if verdict(r) else 'FAIL'}**", ""]
        L += [f"- error: {e}" for e in r["errors"]]
        if r["engines"]:
            L += ["| engine | version | status | steps | wall [s] | steps/s | results file |", "|---|---|---|---|---|---|---|"]
            for e, v in r["engines"].items():
                L.append(f"| {e} | {v['version']} | {v['status']} | {v['steps']} | {v['wall']:.2f} | {v['steps_per_s']:.0f} | "
                         f"[{v['file']}]({v['file']}){' (cached)' if v['cached'] else ''} |")
        checks = [c for c in r["checks"] if c.kind not in ("metric", "ensemble")]
        if checks:
            L += ["", "| check | value | tolerance | verdict | detail |", "|---|---|---|---|---|"]
            for c in checks:
                L.append(f"| {c.kind}: {c.name} | {fmt(c.value)} | {fmt(c.tolerance)} | "
                         f"{'–' if c.passed is None else ('pass' if c.passed else 'FAIL')} | {c.detail} |")
        mrows = _metric_rows(r)
        if mrows:
            ens = any(c.kind == "ensemble" for c in r["checks"])
            head = "| metric | unit | refdem | YADE | difference | tolerance | verdict |"
            L += ["", (ENSEMBLE_CAPTION if ens else SINGLE_CAPTION), "", head, "|---|---|---|---|---|---|---|"]
            L += [f"| {m} | {u} | {a} | {b} | {d} | {t} | {v} |" for m, u, a, b, d, t, v, _ in mrows]
        if r["vtk"]:
            L += ["", "ParaView: " + ", ".join(f"[{e} {Path(f).name}]({f})" for e, files in r["vtk"].items() for f in files.values())]
        L += [""] + [f"![{r['label']} {what}]({png})" for what, png in r["plots"]]
    L += ["", "## Budget", "", f"Wall time {budget['wall_s']:.0f} s on {budget['jobs']} processes; run time summed per kind of run: "
          + ", ".join(f"{k} {v:.0f} s" for k, v in budget["run_s"].items()) + "; CPU time: "
          + ", ".join(f"{k} {v:.0f} s" for k, v in budget["cpu_s"].items()) + ".", ""]
    return "\n".join(L) + "\n"


CSS = """body{font-family:sans-serif;max-width:1150px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0;font-size:13px}td,th{border:1px solid #bbb;padding:3px 6px;text-align:left}
th{background:#eee}.pass{color:#0a0;font-weight:bold}.FAIL{color:#c00;font-weight:bold}img{max-width:100%;display:block;margin:.5em 0}
#summary{font-size:18px;padding:.5em;border:2px solid #888;background:#f6f6f6}"""


def _tag(v: str) -> str:
    return f"<span class='{v}'>{v}</span>" if v in ("pass", "FAIL") else html.escape(v)


def _table(head, rows) -> str:
    h = "".join(f"<th>{html.escape(x)}</th>" for x in head)
    body = "".join("<tr>" + "".join(f"<td>{x}</td>" for x in row) + "</tr>" for row in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def to_html(rows, engines, notes, budget, passed, failed, closest, extras) -> str:
    e = html.escape
    B = [f"<h1>demval report</h1><div id='summary'><b>{len(passed)} of {len(rows)} cases pass</b> "
         f"(engines: {e(', '.join(engines))}; built in {budget['wall_s']:.0f} s, {budget['jobs']} parallel runs, "
         f"{budget['runs']} runs, {budget['cached']} cached)"]
    if failed:
        B.append("<p>What failed:</p>" + _table(
            ("case", "check", "value", "tolerance", "value / tolerance", "detail"),
            [(f"<a href='#{e(lab)}'>{e(lab)}</a>", e(name), fmt(v), fmt(t), fmt(v / t) if v is not None and t else "–", e(d))
             for lab, name, d, v, t in failed]))
    else:
        B.append("<p>Nothing failed.</p>")
    if closest:
        B.append("<p>Closest passes (value / tolerance): " + e(", ".join(f"{lab} {c.kind} {c.name} {fmt(m)}" for m, lab, c in closest)) + "</p>")
    B.append("</div>")
    B += [f"<p>{e(n)}</p>" for n in notes]
    if budget.get("case_cpu"):
        B.append(f"<h2 id='run-time'>Run time</h2><p>{e(runtime.CAPTION)}</p>"
                 + _table(runtime.TABLE_HEAD, [tuple(map(e, row)) for row in runtime.table_rows(budget["case_cpu"])]))
    B.append(_table(("case", "kind", "verdict", "seeds", "case hash"),
                    [(f"<a href='#{e(r['label'])}'>{e(r['label'])}</a>", r["kind"], _tag("pass" if verdict(r) else "FAIL"),
                      str(r["seeds"]), r["sha"][:12]) for r in rows]))
    for title, pages, pngs in extras:
        B.append(f"<h2>{e(title)}</h2>" + "".join(f"<p><a href='{e(x)}'>{e(x)}</a></p>" for x in pages)
                 + "".join(f"<img src='{e(x)}' alt='{e(title)}'>" for x in pngs))
    for r in rows:
        B.append(f"<h2 id='{e(r['label'])}'>{e(r['label'])} — {_tag('pass' if verdict(r) else 'FAIL')}</h2>")
        B.append(f"<p>{e(r['description'])}</p><p>kind {e(r['kind'])}, seed {r['seed']}"
                 f"{_ensemble_note(r)}"
                 f", case hash <code>{r['sha'][:12]}</code></p>")
        B += [f"<p class='FAIL'>error: {e(x)}</p>" for x in r["errors"]]
        if r["engines"]:
            B.append(_table(("engine", "version", "status", "steps", "wall [s]", "steps/s", "results file"),
                            [(k, e(v["version"]), e(v["status"]), str(v["steps"]), f"{v['wall']:.2f}", f"{v['steps_per_s']:.0f}",
                              f"<a href='{e(v['file'])}'>{e(v['file'])}</a>{' (cached)' if v['cached'] else ''}")
                             for k, v in r["engines"].items()]))
        checks = [c for c in r["checks"] if c.kind not in ("metric", "ensemble")]
        if checks:
            B.append(_table(("check", "value", "tolerance", "verdict", "detail"),
                            [(e(f"{c.kind}: {c.name}"), fmt(c.value), fmt(c.tolerance),
                              _tag("–" if c.passed is None else ("pass" if c.passed else "FAIL")), e(c.detail)) for c in checks]))
        mrows = _metric_rows(r)
        if mrows:
            ens = any(c.kind == "ensemble" for c in r["checks"])
            B.append(f"<p>{e(ENSEMBLE_CAPTION if ens else SINGLE_CAPTION)}</p>")
            B.append(_table(("metric", "unit", "refdem", "YADE", "difference", "tolerance", "verdict"),
                            [(e(m), e(u), e(a), e(b), d, e(t), _tag(v)) for m, u, a, b, d, t, v, _ in mrows]))
        if r["vtk"]:
            B.append("<p>ParaView: " + ", ".join(f"<a href='{e(f)}'>{e(k)} {e(Path(f).name)}</a>"
                                                for k, files in r["vtk"].items() for f in files.values()) + "</p>")
        B += [f"<img src='{e(png)}' alt='{e(r['label'])} {e(what)}'>" for what, png in r["plots"]]
    B.append(f"<h2>Budget</h2><p>Wall time {budget['wall_s']:.0f} s on {budget['jobs']} processes; run time summed: "
             + e(", ".join(f"{k} {v:.0f} s" for k, v in budget["run_s"].items())) + "</p>")
    return f"<!doctype html><html><head><meta charset='utf-8'><title>demval report</title><style>{CSS}</style></head><body>" \
        + "\n".join(B) + "</body></html>\n"
