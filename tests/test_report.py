"""The report's content: every case present, every image a valid PNG, every number traceable to a
results file (recomputed here from the files the report names), verdicts and the summary."""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import matplotlib.image
import numpy as np
import pandas as pd
import pytest

from demval.results import Results, read_results
from report_fixture import small_plan, small_report
from validation import compare
from validation.compare import Check
from validation.ensemble import summarize
from validation.metrics import metric_table, metrics
from validation.report import _summary, fmt, markdown, verdict

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def report() -> Path:
    return small_report()


@pytest.fixture(scope="module")
def data(report):
    return json.loads((report / "report.json").read_text())


def sections(md: str) -> dict[str, str]:
    """Markdown text per case section (``## label``)."""
    parts = re.split(r"^## ", md, flags=re.M)
    return {p.split("\n", 1)[0].strip(): p for p in parts[1:]}


def table_rows(text: str, first: str) -> list[list[str]]:
    """Rows (cells) of the markdown table whose header starts with ``| first |``."""
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        if line.startswith(f"| {first} |"):
            for row in lines[i + 2:]:
                if not row.startswith("|"):
                    break
                out.append([c.strip() for c in row.strip("|").split("|")])
    return out


def test_every_case_is_present_with_a_verdict(report, data):
    md, page = (report / "report.md").read_text(), (report / "index.html").read_text()
    labels = [p.title for p in small_plan()]
    assert [r["label"] for r in data["rows"]] == labels
    for label in labels:
        assert f"## {label}" in md and f"id='{label}'" in page
    assert f"**{data['passed']} of {len(labels)} cases pass**" in md
    assert f"<b>{data['passed']} of {len(labels)} cases pass</b>" in page
    assert all(not r["errors"] for r in data["rows"]), [r["errors"] for r in data["rows"]]


def test_every_image_exists_and_is_a_valid_png(report, data):
    md, page = (report / "report.md").read_text(), (report / "index.html").read_text()
    refs = set(re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)) | set(re.findall(r"<img src='([^']+)'", page))
    wanted = {png for r in data["rows"] for _, png in r["plots"]} | {"bench/throughput.png"}
    assert wanted <= refs
    for ref in refs:
        path = report / ref
        assert path.read_bytes()[:8] == PNG, ref
        h, w = matplotlib.image.imread(path).shape[:2]
        assert h >= 100 and w >= 100, ref
    kinds = {r["label"]: [what for what, _ in r["plots"]] for r in data["rows"]}
    assert "force chains" in kinds["biaxial-tiny"] and "sample" in kinds["triaxial-tiny"]
    assert all("curves" in kinds[r["label"]] for r in data["rows"] if r["kind"] != "dynamics")


def test_every_link_resolves(report):
    md, page = (report / "report.md").read_text(), (report / "index.html").read_text()
    links = set(re.findall(r"(?<!!)\[[^\]]*\]\(([^)#]+)\)", md)) | set(re.findall(r"href='([^'#]+)'", page))
    assert any(x.endswith(".pvd") for x in links) and any(x.endswith(".h5") for x in links)
    assert "bench/bench.md" in links
    for link in links:
        assert (report / link).is_file(), link


def _recompute_checks(row, files) -> list[Check]:
    res = {e: read_results(f) for e, f in files.items()}
    from demval.case import load_case

    plan = {p.title: p for p in small_plan()}[row["label"]]
    case = load_case(plan.name, list(plan.overrides))
    out = compare.status(res)
    if row["kind"] == "dynamics":
        if len(res) == 2:
            out += compare.exact(res["ref"], res["yade"])
        return out + compare.analytic(case, res)
    return out + (compare.window(res["ref"], res["yade"], row["kind"]) if len(res) == 2 else [])


def test_every_number_is_traceable_to_a_results_file(report, data):
    """Engines table, checks and metric tables of report.md, recomputed from the results files."""
    md = sections((report / "report.md").read_text())
    for row in data["rows"]:
        text = md[row["label"]]
        files = {e: report / f for e, f in row["sources"].items()}
        for cells in table_rows(text, "engine"):
            a = read_results(report / cells[6].split("](")[0].strip("["))
            assert cells[0] == ("ref" if a.attrs["engine"] == "refdem" else "yade")
            assert int(cells[3]) == a.attrs["steps"] and cells[4] == f"{a.attrs['wall_time_s']:.2f}"
            assert cells[5] == f"{a.attrs['steps'] / a.attrs['wall_time_s']:.0f}"
        got = {r[0]: r[1] for r in table_rows(text, "check")}
        for c in _recompute_checks(row, files):
            assert got.pop(f"{c.kind}: {c.name}") == fmt(c.value)
        assert not got, f"checks in the report that were not recomputed: {got}"
        mrows = table_rows(text, "metric")
        if row["kind"] == "dynamics":
            assert not mrows
            continue
        names = [m.name for m in metric_table(row["kind"])]
        assert [r[0] for r in mrows] == names
        if "ensemble_members" in row:
            per = {e: [metrics(read_results(report / f)) for f in fs] for e, fs in row["ensemble_members"].items()}
            for cells in mrows:
                for col, e in ((2, "ref"), (3, "yade")):
                    v = np.array([m[cells[0]] for m in per[e]])
                    v = v[np.isfinite(v)]
                    s = summarize(v)
                    assert cells[col] == f"{fmt(s.mean)} ± {fmt(s.half_width)}", (row["label"], cells)
            judged = {c.name: c for c in compare.ensemble_checks(row["kind"], per)}
            for cells in mrows:
                c = judged[cells[0]]
                verdict = "not judged" if c.passed is None else ("pass" if c.passed else "FAIL")
                assert (cells[4], cells[5], cells[6]) == (fmt(c.value), fmt(c.tolerance), verdict)
        else:
            m = {e: metrics(read_results(f)) for e, f in files.items()}
            for cells in mrows:
                assert cells[2] == fmt(m["ref"][cells[0]]) and cells[3] == fmt(m.get("yade", {}).get(cells[0]))


@pytest.mark.skipif(shutil.which("yade") is None, reason="yade is not installed (apt-get install -y yade)")
def test_the_small_cases_pass_on_both_engines(data):
    failed = {r["label"]: [c for c in r["checks"] if c["passed"] is False] for r in data["rows"] if not r["verdict"]}
    assert not failed
    assert all(set(r["engines"]) == {"ref", "yade"} for r in data["rows"])
    ens = [r for r in data["rows"] if "ensemble_members" in r]
    assert ens and all(len(v) == 2 for r in ens for v in r["ensemble_members"].values())
    # two packings per ensemble: shown with their bands, not judged (validation.tolerances.ENSEMBLE_MIN_MEMBERS)
    assert all(c["passed"] is None for r in ens for c in r["checks"] if c["kind"] == "ensemble")


def test_a_second_build_comes_from_the_cache(report, tmp_path, monkeypatch):
    """Same cases, same engine source: nothing reruns (the fingerprint is pinned to the one the
    first build saw, since the source may change while the suite runs in a working tree)."""
    import demval.cache
    from validation.report import build_report

    out = tmp_path / "again"
    shutil.copytree(report, out)
    key = json.loads(next((out / "runs").rglob("ref.h5.key")).read_text())
    monkeypatch.setattr(demval.cache, "code_fingerprint", lambda: key["code"])
    build_report(out, small_plan(), jobs=1, progress=False)
    again = json.loads((out / "report.json").read_text())
    first = json.loads((report / "report.json").read_text())
    assert again["budget"]["cached"] == again["budget"]["runs"] > 0
    assert [r["checks"] for r in again["rows"]] == [r["checks"] for r in first["rows"]]


def test_a_changed_case_or_engine_source_is_not_taken_from_the_cache(report, data):
    from demval.cache import reusable

    path = report / data["rows"][0]["sources"]["ref"]
    key = json.loads(path.with_name(path.name + ".key").read_text())
    assert reusable(path, key)
    assert not reusable(path, {**key, "code": "0" * 64})
    assert not reusable(path, {**key, "case_sha256": "0" * 64})


# --- verdicts and the summary on hand-made rows ------------------------------------------------------
def _row(checks, engines=("ref", "yade"), errors=()):
    return dict(label="x", kind="dynamics", seed=0, seeds=1, sha="0" * 64, description="", errors=list(errors),
                engines={e: dict(status="ok", steps=1, wall=1.0, steps_per_s=1.0, version="v", message="", cached=False,
                                 file="f") for e in engines}, checks=checks, plots=[], vtk={}, metrics={}, sources={})


def test_nothing_compared_is_not_a_pass():
    ok = [Check("status", "ref status", None, None, True), Check("status", "yade status", None, None, True)]
    assert not verdict(_row(ok))
    assert verdict(_row(ok + [Check("exact", "pos", 1e-12, 1e-9, True)]))
    assert not verdict(_row(ok + [Check("exact", "pos", 1e-8, 1e-9, False)]))
    assert not verdict(_row(ok + [Check("exact", "pos", 1e-12, 1e-9, True)], errors=["boom"]))
    assert verdict(_row(ok[:1], engines=("ref",)))  # refdem alone: its status is all there is
    shown = [Check("metric", "peak_q", 1.0, None, None)]
    assert not verdict(_row(ok + shown))  # a metric shown, not judged, is not a comparison


def test_the_summary_says_what_failed_and_by_how_much():
    row = _row([Check("status", "ref status", None, None, True), Check("window", "q", 3e-6, 1e-6, False, "12 records")])
    passed, failed, closest = _summary([row])
    assert not passed and failed == [("x", "window: q", "12 records", 3e-6, 1e-6)]
    md = markdown([row], ("ref", "yade"), [], dict(wall_s=1.0, jobs=2, runs=2, cached=0, run_s={}, cpu_s={}),
                  passed, failed, closest, [])
    assert "**0 of 1 cases pass**" in md and "| x | window: q | 3e-06 | 1e-06 | 3 | 12 records |" in md


def test_window_compares_only_shared_steps_inside_the_window():
    def lab(steps, q, strain):
        return Results(attrs={}, series=pd.DataFrame({"step": steps, "q": q, "strain_vol": q, "strain_axial": strain}))

    a = lab([0, 50, 100, 150, 5000], [0, 1.0, 2.0, 3.0, 9.0], [0, 2e-4, 4e-4, 6e-4, 0.1])
    b = lab([0, 50, 100, 160, 5100], [0, 1.0, 2.0 * (1 + 1e-7), 3.5, 7.0], [0, 2e-4, 4e-4, 6e-4, 0.1])
    c = compare.window(a, b, "triaxial", upto=1e-3)
    assert c[0].value == pytest.approx(1e-7, rel=1e-6) and c[0].passed  # 150/160 not shared, 5000 outside
    far = lab([0, 5000], [0, 9.0], [0, 0.1])
    assert all(not x.passed and "nothing compared" in x.detail for x in compare.window(far, far, "triaxial"))
