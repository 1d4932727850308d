"""Regression baselines: small JSON files of metrics (not curves) in ``reports/baselines/``.

``demval baseline update`` runs a subset of cases on both engines and writes one file per case;
``demval check`` reruns the subset and exits 1 with a table of what drifted (metric, baseline,
now, tolerance). The subsets (:data:`SUBSETS`) hold only *deterministic* problems, so that a run
reproduces its baseline to round-off and the tolerance can be tight
(:data:`validation.tolerances.BASELINE`):

* elementary cases: final velocity and spin of every free body, the final kinetic energy, the
  friction dissipation and the largest number of contacts;
* laboratory tests stopped inside the shared-state window (tests/lab/test_shared_state.py, where
  the engines agree to 1e-6): q, p, εv and porosity at the end of the window, and the modulus and
  Poisson's ratio fitted over it (T/N, height and normal stress for the shear box).

A metric drifts when |now − baseline| > tolerance × scale, its scale being the magnitude of its
family (the body's speed for a velocity component, |q| for q, ...), stored beside the value.
"""
from __future__ import annotations

import json
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from validation import tolerances as tol
from validation.metrics import slope

BASELINE_DIR = Path(__file__).resolve().parent.parent / "reports" / "baselines"
FORMAT = "demval-baseline/1"


@dataclass(frozen=True)
class Entry:
    """A case of a subset: bundled ``case`` with ``overrides``, stored as ``label``."""

    label: str
    case: str
    overrides: tuple[str, ...] = ()


_ELEMENTARY = tuple(Entry(n, n) for n in ("impact-head-on", "impact-damped", "oblique-box-sliding",
                                           "incline-rolling", "incline-sliding"))
#: laboratory windows: the overrides of tests/lab/test_shared_state.py, recorded every 10 steps
_WINDOWS = (
    Entry("triaxial-window", "triaxial-small", ("sample.count=120", "sample.box=[0.07, 0.07, 0.07]",
                                                "stages[1].stop.axial_strain=0.001", "stages[1].record_every=10")),
    Entry("biaxial-window", "biaxial-small", ("sample.count=120", "stages[1].stop.axial_strain=0.0005",
                                              "stages[1].record_every=10")),
)
#: the shear box inside its window (u/h <= 0.2 %, where the engines agree to 1e-12)
_SHEAR_WINDOW = (Entry("shear-window", "shear-small", ("sample.count=120", "stages[2].stop.shear_strain=0.002",
                                                       "stages[2].record_every=10")),)
SUBSETS = {"fast": _ELEMENTARY + _WINDOWS, "ci": _ELEMENTARY + _WINDOWS + _SHEAR_WINDOW}


def subset(name: str) -> tuple[Entry, ...]:
    from demval.case import list_bundled_cases

    if name not in SUBSETS:
        raise ValueError(f"unknown subset {name!r} (allowed: {', '.join(SUBSETS)})")
    bundled = set(list_bundled_cases())
    return tuple(e for e in SUBSETS[name] if e.case in bundled)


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


# --- running the subset ----------------------------------------------------------------------------
def engines_available() -> tuple[str, ...]:
    return ("ref", "yade") if shutil.which("yade") else ("ref",)


def run_subset(entries, root, *, engines=None, jobs: int = 2, progress: bool = True) -> dict[str, dict]:
    """Run ``entries`` afresh into ``root``; -> {label: {"case_sha256", "overrides", "engines":
    {engine: {"engine_version", "status", "metrics"}}}}."""
    from demval.case import load_case
    from demval.results import read_results
    from validation.runner import case_tasks, run_tasks

    engines = tuple(engines or engines_available())
    tasks = {}
    for e in entries:
        case = load_case(e.case, list(e.overrides))
        tasks[e] = case_tasks(e.case, Path(root) / e.label, overrides=e.overrides, seeds=(case.seed,),
                              engines=engines, packing=case.kind != "dynamics")
    done = run_tasks([t for ts in tasks.values() for t in ts], jobs=jobs, progress=progress, fresh=True, desc="check")
    out = {}
    for e, ts in tasks.items():
        case = load_case(e.case, list(e.overrides))
        row = {"case": e.case, "overrides": list(e.overrides), "case_sha256": case.sha256(), "engines": {}}
        for t in ts:
            o = done[t]
            if t.engine == "prepare" and not o.error:
                continue
            if o.error:
                row["engines"][t.engine] = {"status": "error", "message": o.error, "metrics": {}}
                continue
            res = read_results(o.path)
            row["engines"][t.engine] = {"engine_version": str(res.attrs["engine_version"]), "status": res.status,
                                        "metrics": run_metrics(res) if res.status == "ok" else {}}
        out[e.label] = row
    return out


def update_baselines(name: str = "ci", *, directory=None, progress: bool = True, jobs: int = 2, entries=None,
                     engines=None) -> list[Path]:
    """Run subset ``name`` (or ``entries``) and write ``<directory>/<label>.json`` per case; -> the files."""
    directory = Path(directory or BASELINE_DIR)
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="demval-baseline-") as tmp:
        rows = run_subset(entries if entries is not None else subset(name), tmp, engines=engines, jobs=jobs,
                          progress=progress)
    paths = []
    for label, row in rows.items():
        bad = {e: v for e, v in row["engines"].items() if v["status"] != "ok"}
        if bad:
            raise RuntimeError(f"{label}: not writing a baseline of a failed run: {bad}")
        path = directory / f"{label}.json"
        path.write_text(json.dumps({"format": FORMAT, "label": label, "tolerance": tol.BASELINE.value,
                                    "why": tol.BASELINE.why, **row}, indent=1) + "\n")
        paths.append(path)
    return paths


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
        if not path.exists():
            drifts.append(Drift(label, "-", "-", None, None, None, f"no baseline {path} (run: demval baseline update)"))
            continue
        base = json.loads(path.read_text())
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
    return drifts


def drift_table(drifts) -> str:
    lines = [f"{'case':22s} {'engine':6s} {'metric':26s} {'baseline':>14s} {'now':>14s} {'tolerance':>10s}  note"]
    for d in drifts:
        f = (lambda x: "-" if x is None else f"{x:.8g}")  # noqa: E731
        lines.append(f"{d.label:22s} {d.engine:6s} {d.metric:26s} {f(d.baseline):>14s} {f(d.now):>14s} {f(d.tolerance):>10s}  {d.note}")
    return "\n".join(lines)


def check(name: str = "ci", *, directory=None, progress: bool = True, jobs: int = 2, entries=None,
          engines=None) -> tuple[list[Drift], dict]:
    """Rerun subset ``name`` (or ``entries``) and compare; -> (drifts, rows)."""
    with tempfile.TemporaryDirectory(prefix="demval-check-") as tmp:
        rows = run_subset(entries if entries is not None else subset(name), tmp, engines=engines, jobs=jobs,
                          progress=progress)
    return compare_to_baselines(rows, directory), rows


def check_command(name: str = "ci", *, directory=None, progress: bool = True, jobs: int = 2) -> int:
    drifts, rows = check(name, directory=directory, progress=progress, jobs=jobs)
    n = sum(len(v["metrics"]) for r in rows.values() for v in r["engines"].values())
    engines = sorted({e for r in rows.values() for e in r["engines"]})
    notes = [d for d in drifts if not d.fatal]
    drifts = [d for d in drifts if d.fatal]
    if notes:
        print(drift_table(notes), file=sys.stderr)
    if drifts:
        print(f"demval check ({name}): {len(drifts)} of {n} metrics drifted (engines: {', '.join(engines)})", file=sys.stderr)
        print(drift_table(drifts), file=sys.stderr)
        return 1
    print(f"demval check ({name}): {len(rows)} cases, {n} metrics within {tol.BASELINE.value:g} of the baselines "
          f"(engines: {', '.join(engines)})")
    return 0
