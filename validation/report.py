"""The main job: every bundled case on each engine, then ``report.md`` and ``index.html``.

Per case: status, steps and run time of each engine; the worst record-by-record relative
difference refdem vs YADE (positions ... torques); the error against the analytic solution where
the case poses one (:func:`validation.analytic.reference_for`); a plot of the energy terms.
"""
from __future__ import annotations

import html
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from demval.case import list_bundled_cases, load_case  # noqa: E402
from demval.engines import resolve_case, run_engine  # noqa: E402
from demval.results import read_results  # noqa: E402
from validation.analytic import reference_for  # noqa: E402

QUANTITIES = ("pos", "vel", "angvel", "force", "torque")
AGREEMENT_TOL = 1e-9  # elementary cases, every body quantity (tests/crossengine)
LAB_AGREEMENT_TOL = 1e-6  # q in the shared-state window of laboratory tests (tests/lab)
ANALYTIC_TOL = {"head-on impact": 2e-3, "oblique impact in gross sliding": 1e-3, "sphere on an incline": 1e-3}


def engine_difference(ref, yade) -> float | None:
    """max over quantities of max|ref - yade| / max|yade| (bodies recorded by both), else None."""
    if not ref.bodies or not yade.bodies or ref.bodies["pos"].shape != yade.bodies["pos"].shape:
        return None
    worst = 0.0
    for q in QUANTITIES:
        a, b = ref.bodies[q], yade.bodies[q]
        scale = np.max(np.abs(b))
        worst = max(worst, float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a))))
    return worst


#: strain window in which the engines are compared record by record in laboratory tests (chaos
#: beyond it, see tests/lab/test_shared_state.py)
LAB_WINDOW = 0.001


def lab_difference(ref, yade) -> float | None:
    """max |q_ref - q_yade| / max |q_yade| over the records both engines took at the same step with
    0 < axial strain <= LAB_WINDOW; None when there is no such record (then nothing was compared)."""
    if "q" not in ref.series or "q" not in yade.series:
        return None
    a = ref.series.set_index("step")
    b = yade.series.set_index("step")
    steps = a.index.intersection(b.index)
    steps = [k for k in steps if k > 0 and a.at[k, "strain_axial"] <= LAB_WINDOW]
    if not steps:
        return None
    qa, qb = a.loc[steps, "q"].to_numpy(), b.loc[steps, "q"].to_numpy()
    return float(np.max(np.abs(qa - qb)) / max(np.max(np.abs(qb)), 1e-300))


def lab_metrics(res) -> dict:
    s = res.series
    k = int(np.argmax(s["q"].to_numpy()))
    return dict(peak_q=float(s["q"].iloc[k]), strain_at_peak=float(s["strain_axial"].iloc[k]),
                final_strain_vol=float(s["strain_vol"].iloc[-1]), final_q=float(s["q"].iloc[-1]))


def plot_lab(results: dict, path: Path) -> None:
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for engine, res in results.items():
        s = res.series
        style = "-" if engine == "ref" else "--"
        a1.plot(100 * s["strain_axial"], s["q"], style, label=engine)
        a2.plot(100 * s["strain_axial"], 100 * s["strain_vol"], style, label=engine)
    a1.set_xlabel("axial strain [%]"), a1.set_ylabel("q [Pa]")
    a2.set_xlabel("axial strain [%]"), a2.set_ylabel("volumetric strain [%] (contraction +)")
    a1.legend(), a2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_energies(results: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for engine, res in results.items():
        s = res.series
        style = "-" if engine == "ref" else "--"
        for key in ("kinetic_energy", "elastic_energy_normal", "friction_dissipation"):
            ax.plot(s["time"], s[key], style, label=f"{key} ({engine})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("energy [J]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_report(out: Path, engines=("ref", "yade"), progress: bool = True) -> Path:
    out = Path(out)
    runs = out / "runs"
    engines = tuple(engines)
    notes = []
    if "yade" in engines and shutil.which("yade") is None:
        engines = tuple(e for e in engines if e != "yade")
        notes.append("yade is not installed (apt-get install -y yade): refdem only.")
    rows = []
    names = list_bundled_cases()
    for name in tqdm(names, desc="cases", disable=not progress):
        case = load_case(name)
        resolved = resolve_case(case, runs, progress=progress)
        results = {e: read_results(run_engine(e, resolved, runs, progress=progress)) for e in engines}
        row = dict(name=name, kind=case.kind, sha=case.sha256()[:12], seed=case.seed, engines={})
        for e, res in results.items():
            a = res.attrs
            row["engines"][e] = dict(status=a["status"], steps=int(a["steps"]), wall=float(a["wall_time_s"]),
                                     version=a["engine_version"], message=a["message"])
        both = {"ref", "yade"} <= set(results)
        lab = "q" in results["ref"].series
        compare = lab_difference if lab else engine_difference
        row["difference"] = compare(results["ref"], results["yade"]) if both else None
        row["metrics"] = {e: lab_metrics(r) for e, r in results.items()} if lab else {}
        ref = reference_for(case)
        row["analytic"] = {}
        if ref is not None:
            row["reference"] = ref[0]
            for e, res in results.items():
                try:
                    row["analytic"][e] = max(ref[1](case, res).values())
                except (ValueError, KeyError) as exc:
                    row["analytic"][e] = f"not measurable: {exc}"
        png = out / "img" / f"{name}-{'curves' if lab else 'energy'}.png"
        png.parent.mkdir(parents=True, exist_ok=True)
        (plot_lab if lab else plot_energies)(results, png)
        row["plot"] = png.relative_to(out).as_posix()
        rows.append(row)
    return write_report(out, rows, engines, notes)


def _verdict(row) -> bool:
    ok = all(v["status"] == "ok" for v in row["engines"].values())
    if row["difference"] is not None:
        ok &= row["difference"] <= (LAB_AGREEMENT_TOL if row["metrics"] else AGREEMENT_TOL)
    elif len(row["engines"]) > 1:
        ok = False  # both engines ran but nothing could be compared: not a pass
    tol = ANALYTIC_TOL.get(row.get("reference", ""), None)
    for err in row["analytic"].values():
        ok &= isinstance(err, float) and tol is not None and err <= tol
    return bool(ok)


def write_report(out: Path, rows, engines, notes) -> Path:
    passed = sum(_verdict(r) for r in rows)
    lines = ["# demval report", "", f"**{passed} of {len(rows)} cases pass** (engines: {', '.join(engines)}; "
             f"agreement tolerance {AGREEMENT_TOL:g} relative, laboratory window {LAB_AGREEMENT_TOL:g}).", ""]
    lines += [f"- {n}" for n in notes]
    lines += ["", "| case | verdict | engine | status | steps | wall [s] | steps/s | ref vs yade | analytic error |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for e, v in r["engines"].items():
            diff = "not compared" if r["difference"] is None else f"{r['difference']:.2e}"
            an = r["analytic"].get(e, "")
            an = f"{an:.2e} ({r['reference']})" if isinstance(an, float) else an
            lines.append(f"| {r['name']} | {'pass' if _verdict(r) else 'FAIL'} | {e} {v['version']} | {v['status']} | "
                         f"{v['steps']} | {v['wall']:.2f} | {v['steps'] / max(v['wall'], 1e-9):.0f} | {diff} | {an} |")
    lab_rows = [r for r in rows if r["metrics"]]
    if lab_rows:
        lines += ["", f"Laboratory tests (ref vs yade above: q over the first {100 * LAB_WINDOW:g} % of axial strain):", "",
                  "| case | engine | peak q [Pa] | strain at peak | final q [Pa] | final strain_vol |", "|---|---|---|---|---|---|"]
        for r in lab_rows:
            for e, m in r["metrics"].items():
                lines.append(f"| {r['name']} | {e} | {m['peak_q']:.4g} | {m['strain_at_peak']:.4f} | {m['final_q']:.4g} | {m['final_strain_vol']:.4f} |")
    lines += ["", "Case hashes: " + ", ".join(f"{r['name']} {r['sha']}" for r in rows), ""]
    lines += [f"![{r['name']}]({r['plot']})" for r in rows]
    md = out / "report.md"
    out.mkdir(parents=True, exist_ok=True)
    md.write_text("\n".join(lines) + "\n")
    body = [f"<h1>demval report</h1><p id='summary'><b>{passed} of {len(rows)} cases pass</b></p>"]
    body += [f"<p>{html.escape(n)}</p>" for n in notes]
    body.append("<table border=1 cellpadding=4><tr><th>case</th><th>verdict</th><th>engine</th><th>status</th>"
                "<th>steps</th><th>wall [s]</th><th>ref vs yade</th><th>analytic error</th></tr>")
    for r in rows:
        for e, v in r["engines"].items():
            diff = "" if r["difference"] is None else f"{r['difference']:.2e}"
            an = r["analytic"].get(e, "")
            an = f"{an:.2e}" if isinstance(an, float) else html.escape(str(an))
            body.append(f"<tr><td>{html.escape(r['name'])}</td><td>{'pass' if _verdict(r) else 'FAIL'}</td><td>{e}</td>"
                        f"<td>{v['status']}</td><td>{v['steps']}</td><td>{v['wall']:.2f}</td><td>{diff}</td><td>{an}</td></tr>")
    body.append("</table>")
    body += [f"<h2>{html.escape(r['name'])}</h2><img src='{r['plot']}' alt='{html.escape(r['name'])} energies'>" for r in rows]
    (out / "index.html").write_text("<!doctype html><meta charset='utf-8'><title>demval report</title>" + "\n".join(body))
    return out / "index.html"
