"""Regression baselines: small JSON files of metrics (not curves) in ``reports/baselines/``.

``demval baseline update`` runs a subset of cases on both engines and writes one file per case;
``demval check`` reruns the subset and exits 1 with a table of what drifted (metric, baseline,
now, tolerance) and of what the run was made from. The subsets (:data:`SUBSETS`) hold only
*deterministic* problems, so that a run reproduces its baseline to round-off on any machine and
the tolerance can be tight (:data:`validation.tolerances.BASELINE`):

* elementary cases: final velocity and spin of every free body, the final kinetic energy, the
  friction dissipation and the largest number of contacts;
* laboratory tests stopped inside the shared-state window (tests/lab/test_shared_state.py, where
  the engines agree to 1e-6): q, p, εv and porosity at the end of the window, and the modulus and
  Poisson's ratio fitted over it (T/N, height and normal stress for the shear box).

The windows start from **shipped packings** (``reports/baselines/packings/<label>.h5``), not from
a packing prepared on the machine at hand: the preparation (a random cloud compacted over
thousands of steps) is chaotic, and a last-bit difference of one NumPy kernel (AVX-512's ``exp``
against AVX2's) grows into another packing. The preparation is checked on its own, statistically:
``demval check`` prepares each window's packing afresh and judges its porosity, coordination and
stress against the ensemble of :data:`~validation.tolerances.PREPARATION_SEEDS` packings recorded
with the baseline (a prediction interval, :func:`preparation_interval`).

A metric drifts when |now − baseline| > tolerance × scale, its scale being the magnitude of its
family (the body's speed for a velocity component, |q| for q, ...), stored beside the value. Each
baseline also records its inputs (case hash, packing file hash, library versions, the CPU and the
SIMD paths NumPy runs, :mod:`validation.environment`), and that the two engines agreed when it was
written; on a drift the table says which inputs differ now.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from demval.case import list_bundled_cases, load_case
from demval.lab import packing_key
from demval.results import read_results
from demval.runs import prepare_packing
from validation import environment
from validation import tolerances as tol
from validation.junit import Suite, write
from validation.metrics import slope
from validation.runner import Task, case_tasks, run_tasks

BASELINE_DIR = Path(__file__).resolve().parent.parent / "reports" / "baselines"
FORMAT = "demval-baseline/2"


@dataclass(frozen=True)
class Entry:
    """A case of a subset: bundled ``case`` with ``overrides``, stored as ``label``; ``shipped``:
    a laboratory window that loads the packing shipped beside the baselines."""

    label: str
    case: str
    overrides: tuple[str, ...] = ()
    shipped: bool = False

    def packing_file(self, directory=None) -> Path:
        return Path(directory or BASELINE_DIR) / "packings" / f"{self.label}.h5"


_ELEMENTARY = tuple(Entry(n, n) for n in ("impact-head-on", "impact-damped", "oblique-box-sliding",
                                           "incline-rolling", "incline-sliding"))
#: laboratory windows: the overrides of tests/lab/test_shared_state.py, recorded every 10 steps
_WINDOWS = (
    Entry("triaxial-window", "triaxial-small", ("sample.count=120", "sample.box=[0.07, 0.07, 0.07]",
                                                "stages[1].stop.axial_strain=0.001", "stages[1].record_every=10"),
          shipped=True),
    Entry("biaxial-window", "biaxial-small", ("sample.count=120", "stages[1].stop.axial_strain=0.0005",
                                              "stages[1].record_every=10"), shipped=True),
)
#: the shear box inside its window (u/h <= 0.2 %, where the engines agree to 1e-12)
_SHEAR_WINDOW = (Entry("shear-window", "shear-small", ("sample.count=120", "stages[2].stop.shear_strain=0.002",
                                                       "stages[2].record_every=10"), shipped=True),)
#: the periodic cell's windows (docs/periodic.md): 100 spheres, the loading's first ~200 steps
_PERIODIC_WINDOWS = (
    Entry("triaxial-periodic-window", "triaxial-periodic", ("sample.count=100", "stages[1].y={strain_rate = 1.0}",
                                                            "stages[1].stop.axial_strain=0.002",
                                                            "stages[1].record_every=10"), shipped=True),
    Entry("shear-periodic-window", "shear-periodic", ("sample.count=100", "stages[1].stop.shear_strain=0.002",
                                                      "stages[1].record_every=10"), shipped=True),
)
SUBSETS = {"fast": _ELEMENTARY + _WINDOWS, "ci": _ELEMENTARY + _WINDOWS + _SHEAR_WINDOW + _PERIODIC_WINDOWS}


def subset(name: str) -> tuple[Entry, ...]:
    if name not in SUBSETS:
        raise ValueError(f"unknown subset {name!r} (allowed: {', '.join(SUBSETS)})")
    bundled = set(list_bundled_cases())
    return tuple(e for e in SUBSETS[name] if e.case in bundled)


def sha256_of(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# --- metrics of one run ----------------------------------------------------------------------------
def _m(value, scale) -> dict:
    value = float(value)
    return {"value": value, "scale": float(max(abs(value), abs(float(scale))))}


def run_metrics(res) -> dict[str, dict]:
    """{name: {"value", "scale"}} of one results file (module docstring)."""
    s = res.series
    if "q" in s or "stress_ratio" in s:
        return _lab_metrics(s)
    out = {}
    fin = res.final["bodies"]
    free = ~np.asarray(fin["blocked"], bool)
    for i in np.flatnonzero(free.any(axis=1)):
        v, w = np.asarray(fin["vel"][i], float), np.asarray(fin["angvel"][i], float)
        speed = float(np.abs(res.bodies["vel"][:, i]).max()) if res.bodies else float(np.abs(v).max())
        spin = float(np.abs(res.bodies["angvel"][:, i]).max()) if res.bodies else float(np.abs(w).max())
        for k, axis in enumerate("xyz"):
            out[f"body{i}.vel_{axis}"] = _m(v[k], speed)
            out[f"body{i}.angvel_{axis}"] = _m(w[k], max(spin, 1e-300))
    energy = float(np.max(np.abs(s["kinetic_energy"])))
    out["kinetic_energy_end"] = _m(s["kinetic_energy"].iloc[-1], energy)
    out["friction_dissipation_end"] = _m(s["friction_dissipation"].iloc[-1], energy)
    out["max_contacts"] = _m(s["n_contacts"].max(), 1)
    return out


def _lab_metrics(s) -> dict[str, dict]:
    last = s.iloc[-1]
    if "stress_ratio" in s:
        keys = ("stress_ratio", "height", "normal_stress", "porosity")
        out = {f"{k}_end": _m(last[k], np.abs(s[k]).max()) for k in keys}
        out["shear_modulus_ratio"] = _m(slope(s["shear_strain"], s["stress_ratio"]), 0)
        return out
    out = {f"{k}_end": _m(last[k], np.abs(s[k]).max()) for k in ("q", "p", "strain_vol", "porosity")}
    out["E_window"] = _m(slope(s["strain_axial"], s["q"]), 0)
    out["poisson_window"] = _m(-slope(s["strain_axial"], s["strain_lateral"]), 0)
    return out


# --- the preparation, judged statistically ----------------------------------------------------------
def preparation_metrics(res) -> dict[str, float]:
    """Porosity, coordination and the confining stress a prepared packing reached (its last record:
    p, or the normal stress of the shear box)."""
    last = res.series.iloc[-1]
    stress = "normal_stress" if "normal_stress" in res.series else "p"
    return {"porosity": float(last["porosity"]), "coordination": float(last["coordination"]),
            "stress": float(last[stress])}


def preparation_interval(values, fresh: int = 1) -> tuple[float, float]:
    """(mean, half width) of the two-sided prediction interval of the mean of ``fresh`` new packings
    from the recorded ensemble ``values``: t(1 - alpha/2, n - 1) sd sqrt(1/m + 1/n)
    (:data:`~validation.tolerances.PREPARATION_ALPHA`)."""
    from scipy import stats

    v = np.asarray(values, float)
    n = len(v)
    t = stats.t.ppf(1.0 - tol.PREPARATION_ALPHA / 2, n - 1)
    return float(v.mean()), float(t * v.std(ddof=1) * np.sqrt(1.0 / fresh + 1.0 / n))


def prepare_shipped_packing(entry: Entry, directory=None, *, progress: bool = True) -> Path:
    """Prepare ``entry``'s packing on refdem (its case seed) and copy it to :meth:`Entry.packing_file`."""

    target = entry.packing_file(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="demval-packing-") as tmp:
        made = prepare_packing(load_case(entry.case, list(entry.overrides)), tmp, progress=progress)
        shutil.copyfile(made, target)
    return target


# --- running the subset ----------------------------------------------------------------------------
def engines_available() -> tuple[str, ...]:
    return ("ref", "yade") if shutil.which("yade") else ("ref",)


def run_subset(entries, root, *, directory=None, engines=None, jobs: int = 2, progress: bool = True,
               preparation_seeds: int = tol.PREPARATION_CHECK_SEEDS) -> dict[str, dict]:
    """Run ``entries`` afresh into ``root``; -> {label: {"case", "overrides", "case_sha256",
    "packing", "engines": {engine: {"engine_version", "status", "metrics"}}, "preparation"}}.

    A shipped window loads :meth:`Entry.packing_file` from ``directory``; its preparation is also
    run afresh at ``preparation_seeds`` seeds (from the case seed on) and measured
    (``"preparation": {metric: [value per seed]}``).
    """

    engines = tuple(engines or engines_available())
    tasks, preps = {}, {}
    for e in entries:
        case = load_case(e.case, list(e.overrides))
        shipped = e.packing_file(directory) if e.shipped else None
        if shipped is not None and not shipped.exists():
            raise FileNotFoundError(f"{shipped}: the shipped packing of {e.label} is missing "
                                    "(demval baseline update --packings writes it)")
        tasks[e] = case_tasks(e.case, Path(root) / e.label, overrides=e.overrides, seeds=(case.seed,),
                              engines=engines, packing=case.kind != "dynamics", packing_file=shipped)
        if e.shipped:
            preps[e] = [Task(e.case, tuple(e.overrides), case.seed + k, "prepare", str(Path(root) / f"{e.label}-prep"))
                        for k in range(preparation_seeds)]
    every = [t for ts in tasks.values() for t in ts] + [t for ts in preps.values() for t in ts]
    done = run_tasks(every, jobs=jobs, progress=progress, fresh=True, desc="check")
    out = {}
    for e, ts in tasks.items():
        case = load_case(e.case, list(e.overrides))
        row = {"case": e.case, "overrides": list(e.overrides), "case_sha256": case.sha256(), "packing": None,
               "engines": {}}
        if e.shipped:
            row["packing"] = {"file": e.packing_file(directory).relative_to(Path(directory or BASELINE_DIR)).as_posix(),
                              "sha256": sha256_of(e.packing_file(directory)), "packing_key": packing_key(case)}
        for t in ts:
            o = done[t]
            if t.engine == "prepare" and not o.error:
                continue
            if o.error:
                row["engines"][t.engine] = {"status": "error", "message": o.error, "metrics": {}}
                continue
            res = read_results(o.path)
            row["engines"][t.engine] = {"engine_version": str(res.attrs["engine_version"]), "status": res.status,
                                        "message": str(res.attrs.get("message", "")),
                                        "metrics": run_metrics(res) if res.status == "ok" else {}}
        if e in preps:
            row["preparation"] = {}
            for t in preps[e]:
                if done[t].error:
                    row["preparation_error"] = done[t].error
                    continue
                made = prepare_packing(t.load(), t.out_dir, progress=False)  # made above: only found here
                for k, v in preparation_metrics(read_results(made)).items():
                    row["preparation"].setdefault(k, []).append(v)
        out[e.label] = row
    return out


def engine_agreement(row: dict) -> dict[str, float]:
    """{metric: |ref - yade| / scale} of one subset row (both engines ran it)."""
    ref, yade = row["engines"]["ref"]["metrics"], row["engines"]["yade"]["metrics"]
    return {m: abs(ref[m]["value"] - yade[m]["value"]) / max(ref[m]["scale"], 1e-300) for m in ref if m in yade}


def agreement_tolerance(row: dict) -> float:
    """How close the engines must be for a baseline to be written: record by record (elementary
    cases, :data:`~validation.tolerances.EXACT`) or in the shared-state window (WINDOW)."""
    return (tol.WINDOW if row.get("packing") else tol.EXACT).value


def update_baselines(name: str = "ci", *, directory=None, progress: bool = True, jobs: int = 2, entries=None,
                     engines=None, packings: bool = False) -> list[Path]:
    """Run subset ``name`` (or ``entries``) and write ``<directory>/<label>.json`` per case; -> the files.

    ``packings``: prepare the shipped packings afresh (also done for any that is missing). A
    baseline of both engines is written only when they agree (:func:`engine_agreement`).
    """
    directory = Path(directory or BASELINE_DIR)
    directory.mkdir(parents=True, exist_ok=True)
    entries = tuple(entries if entries is not None else subset(name))
    made_from = {}
    for e in entries:
        if not e.shipped:
            continue
        old = _read_baseline(directory / f"{e.label}.json") or {}
        if packings or not e.packing_file(directory).exists():
            prepare_shipped_packing(e, directory, progress=progress)
            made_from[e.label] = environment.describe(yade=False)
        else:
            made_from[e.label] = ((old.get("inputs") or {}).get("packing") or {}).get("made_on")
    with tempfile.TemporaryDirectory(prefix="demval-baseline-") as tmp:
        rows = run_subset(entries, tmp, directory=directory, engines=engines, jobs=jobs, progress=progress,
                          preparation_seeds=tol.PREPARATION_SEEDS)
    env = environment.describe()
    paths = []
    for label, row in rows.items():
        bad = {e: v for e, v in row["engines"].items() if v["status"] != "ok"}
        if bad or row.get("preparation_error"):
            raise RuntimeError(f"{label}: not writing a baseline of a failed run: {bad or row['preparation_error']}")
        agreement = None
        if {"ref", "yade"} <= set(row["engines"]):
            agreement = engine_agreement(row)
            limit = agreement_tolerance(row)
            worst = max(agreement, key=agreement.get)
            if agreement[worst] > limit:
                raise RuntimeError(f"{label}: the engines disagree on {worst} by {agreement[worst]:.3g} of its scale "
                                   f"(> {limit:g}): not writing a baseline that is not physics both engines share")
        inputs = {"case_sha256": row["case_sha256"], "environment": env}
        if row["packing"]:
            inputs["packing"] = {**row["packing"], "made_on": made_from.get(label)}
        body = {"format": FORMAT, "label": label, "tolerance": tol.BASELINE.value, "why": tol.BASELINE.why,
                "case": row["case"], "overrides": row["overrides"], "case_sha256": row["case_sha256"],
                "inputs": inputs, "engine_agreement": agreement, "engines": row["engines"]}
        if "preparation" in row:
            body["preparation"] = {"seeds": tol.PREPARATION_SEEDS, "alpha": tol.PREPARATION_ALPHA,
                                   "values": row["preparation"]}
        path = directory / f"{label}.json"
        _write_json(path, body)
        paths.append(path)
    return paths


def _read_baseline(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def write_check_junit(path, subset: str, rows: dict, drifts, directory=None) -> Path:
    """The verdicts of ``demval check``: ``rows`` of :func:`validation.baseline.run_subset`, ``drifts``
    the fatal ones of :func:`validation.baseline.compare_to_baselines`."""
    by_key = {}
    for d in drifts:
        by_key.setdefault((d.label, d.engine, d.metric), d)
    suites = []
    for label, row in rows.items():
        suite = Suite(f"demval check {subset}: {label}")
        base = _read_baseline(Path(directory or BASELINE_DIR) / f"{label}.json") or {}
        for engine, now in row["engines"].items():
            cls = f"check.{label}.{engine}"
            problem = by_key.get((label, engine, "status")) or by_key.get((label, engine, "-"))
            if problem is not None:
                suite.case(cls, "status", error=problem.note)
                continue
            for metric in (base.get("engines", {}).get(engine, {}).get("metrics") or now["metrics"]):
                d = by_key.get((label, engine, metric))
                suite.case(cls, metric, failure=None if d is None else
                           f"{metric}: baseline {d.baseline!r}, now {d.now!r}, tolerance {d.tolerance!r} {d.note}")
        for metric in row.get("preparation", {}):
            d = by_key.get((label, "prepare", metric))
            suite.case(f"check.{label}.prepare", metric, failure=None if d is None else
                       f"{metric}: ensemble mean {d.baseline!r}, now {d.now!r}, half width {d.tolerance!r}: {d.note}")
        for d in drifts:  # what names no metric of the rows (a missing baseline, a missing engine)
            if d.label == label and d.metric == "-" and d.engine not in row["engines"]:
                suite.case(f"check.{label}", "baseline", error=d.note)
        suites.append(suite)
    return write(path, f"demval check {subset}", suites)


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


# --- comparing ---------------------------------------------------------------------------------------
@dataclass
class Drift:
    label: str
    engine: str
    metric: str
    baseline: float | None
    now: float | None
    tolerance: float | None
    note: str = ""
    fatal: bool = True  # False: told, but not a failure (the case hash changed, its metrics did not)


def compare_to_baselines(rows: dict, directory=None) -> list[Drift]:
    """Every metric of ``rows`` (from :func:`run_subset`) against its baseline file."""
    directory = Path(directory or BASELINE_DIR)
    drifts = []
    for label, row in rows.items():
        path = directory / f"{label}.json"
        base = _read_baseline(path)
        if base is None:
            drifts.append(Drift(label, "-", "-", None, None, None, f"no baseline {path} (run: demval baseline update)"))
            continue
        if base.get("case_sha256") != row["case_sha256"]:
            drifts.append(Drift(label, "-", "case", None, None, None, "the case hash differs from the baseline's "
                                "(a changed case, or a new default key): review, then demval baseline update",
                                fatal=False))
        rtol = float(base.get("tolerance", tol.BASELINE.value))
        for engine, now in row["engines"].items():
            ref = base["engines"].get(engine)
            if ref is None:
                drifts.append(Drift(label, engine, "-", None, None, None, "engine not in the baseline"))
                continue
            if now["status"] != "ok":
                drifts.append(Drift(label, engine, "status", None, None, None, f"{now['status']}: {now.get('message', '')}"))
                continue
            for metric, b in ref["metrics"].items():
                if metric not in now["metrics"]:
                    drifts.append(Drift(label, engine, metric, b["value"], None, None, "missing now"))
                    continue
                v = now["metrics"][metric]["value"]
                limit = rtol * b["scale"]
                if not (abs(v - b["value"]) <= limit or (np.isnan(v) and np.isnan(b["value"]))):
                    drifts.append(Drift(label, engine, metric, b["value"], v, limit))
        drifts += _preparation_drifts(label, row, base)
    return drifts


def _preparation_drifts(label: str, row: dict, base: dict) -> list[Drift]:
    """The fresh preparation(s) of ``row`` against the ensemble recorded in ``base``."""
    if not row.get("preparation") and not row.get("preparation_error"):
        return []
    if row.get("preparation_error"):
        return [Drift(label, "prepare", "status", None, None, None, row["preparation_error"])]
    recorded = (base.get("preparation") or {}).get("values")
    if not recorded:
        return [Drift(label, "prepare", "-", None, None, None, "no preparation ensemble in the baseline "
                      "(run: demval baseline update)")]
    out = []
    for metric, values in recorded.items():
        fresh = row["preparation"].get(metric)
        if not fresh:
            out.append(Drift(label, "prepare", metric, None, None, None, "missing now"))
            continue
        mean, half = preparation_interval(values, len(fresh))
        now = float(np.mean(fresh))
        if not abs(now - mean) <= half:
            out.append(Drift(label, "prepare", metric, mean, now, half,
                             f"the mean of {len(fresh)} fresh packings is outside the "
                             f"{100 * (1 - tol.PREPARATION_ALPHA):g} % prediction interval of {len(values)} recorded ones"))
    return out


def input_differences(rows: dict, directory=None) -> dict[str, list[tuple[str, object, object]]]:
    """{label: [(input, then, now)]}: what each case's baseline was made from that differs now
    (case hash, packing file, versions, CPU, NumPy's SIMD paths)."""
    directory = Path(directory or BASELINE_DIR)
    now_env = environment.describe()
    out = {}
    for label, row in rows.items():
        base = _read_baseline(directory / f"{label}.json")
        if base is None:
            continue
        then = base.get("inputs") or {}
        diff = []
        if then.get("case_sha256", base.get("case_sha256")) != row["case_sha256"]:
            diff.append(("case_sha256", then.get("case_sha256"), row["case_sha256"]))
        if row.get("packing") and (then.get("packing") or {}).get("sha256") != row["packing"]["sha256"]:
            diff.append(("packing file", (then.get("packing") or {}).get("sha256"), row["packing"]["sha256"]))
        diff += environment.differences(then.get("environment") or {}, now_env)
        out[label] = diff
    return out


def drift_table(drifts) -> str:
    lines = [f"{'case':22s} {'engine':7s} {'metric':26s} {'baseline':>14s} {'now':>14s} {'tolerance':>10s}  note"]
    for d in drifts:
        f = (lambda x: "-" if x is None else f"{x:.8g}")  # noqa: E731
        lines.append(f"{d.label:22s} {d.engine:7s} {d.metric:26s} {f(d.baseline):>14s} {f(d.now):>14s} {f(d.tolerance):>10s}  {d.note}")
    return "\n".join(lines)


def inputs_table(drifts, differences: dict) -> str:
    """Per drifted case: the inputs that differ from the baseline's, or that none does."""
    lines = []
    for label in dict.fromkeys(d.label for d in drifts):
        diff = differences.get(label)
        if diff is None:
            continue
        if not diff:
            lines.append(f"{label}: the inputs are the baseline's (case, packing, versions, CPU, SIMD paths): "
                         "the results moved — a change of what the engines compute")
            continue
        lines.append(f"{label}: made from other inputs than the baseline:")
        lines += [f"    {key}: {then!s} -> {now!s}" for key, then, now in diff]
    return "\n".join(lines)


def check(name: str = "ci", *, directory=None, progress: bool = True, jobs: int = 2, entries=None,
          engines=None, preparation_seeds: int = tol.PREPARATION_CHECK_SEEDS) -> tuple[list[Drift], dict]:
    """Rerun subset ``name`` (or ``entries``) and compare; -> (drifts, rows). ``preparation_seeds``
    = 0 leaves the preparation check out."""
    with tempfile.TemporaryDirectory(prefix="demval-check-") as tmp:
        rows = run_subset(entries if entries is not None else subset(name), tmp, directory=directory,
                          engines=engines, jobs=jobs, progress=progress, preparation_seeds=preparation_seeds)
    return compare_to_baselines(rows, directory), rows


def _yade_metrics_not_compared(rows: dict, directory=None) -> tuple[int, int]:
    """(YADE metrics, cases) that the baselines hold and ``rows`` did not compare."""
    metrics = cases = 0
    for label in rows:
        base = _read_baseline(Path(directory or BASELINE_DIR) / f"{label}.json") or {}
        n = len(base.get("engines", {}).get("yade", {}).get("metrics", {}))
        metrics, cases = metrics + n, cases + (n > 0)
    return metrics, cases


def check_command(name: str = "ci", *, directory=None, progress: bool = True, jobs: int = 2, junit=None) -> int:
    """``demval check``: 0 when nothing drifted; 1 on a drift, or when the YADE baselines could not be
    compared (no ``yade``) unless ``DEMVAL_NO_YADE=1`` says so on purpose."""
    drifts, rows = check(name, directory=directory, progress=progress, jobs=jobs)
    n = sum(len(v["metrics"]) for r in rows.values() for v in r["engines"].values())
    n_prep = sum(len(r.get("preparation", {})) for r in rows.values())
    engines = sorted({e for r in rows.values() for e in r["engines"]})
    notes = [d for d in drifts if not d.fatal]
    fatal = [d for d in drifts if d.fatal]
    if junit:
        write_check_junit(junit, name, rows, fatal, directory=directory)
    if notes:
        print(drift_table(notes), file=sys.stderr)
    code = 0
    if fatal:
        print(f"demval check ({name}): {len(fatal)} of {n + n_prep} metrics drifted (engines: {', '.join(engines)})",
              file=sys.stderr)
        print(drift_table(fatal), file=sys.stderr)
        print(inputs_table(fatal, input_differences(rows, directory)), file=sys.stderr)
        code = 1
    else:
        print(f"demval check ({name}): {len(rows)} cases, {n} metrics within {tol.BASELINE.value:g} of the baselines, "
              f"{n_prep} preparation metrics within their ensembles (engines: {', '.join(engines)})")
    if "yade" not in engines:
        skipped, cases = _yade_metrics_not_compared(rows, directory)
        opted_out = os.environ.get("DEMVAL_NO_YADE") == "1"
        print(f"{'NOT COMPARED' if opted_out else 'demval check (' + name + ')'}: yade is not installed: the YADE "
              f"baselines were NOT compared ({skipped} YADE metrics of {cases} cases; apt-get install -y yade"
              f"{'' if opted_out else ', or DEMVAL_NO_YADE=1 to check refdem alone on purpose'})", file=sys.stderr)
        code = code or (0 if opted_out else 1)
    return code
