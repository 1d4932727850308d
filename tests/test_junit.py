"""JUnit XML of `demval check --junit` and `demval report --junit`, validated against the schema
CI readers use (tests/data/junit.xsd)."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import xmlschema

from validation import baseline as B
from validation import junit
from validation.compare import Check
from validation.report import verdict

SCHEMA = xmlschema.XMLSchema(Path(__file__).parent / "data" / "junit.xsd")


def _rows():
    ok = {"a": {"value": 1.0, "scale": 1.0}, "b": {"value": 2.0, "scale": 2.0}}
    return {"impact-damped": {"case_sha256": "x", "packing": None,
                              "engines": {"ref": {"status": "ok", "metrics": ok},
                                          "yade": {"status": "failed", "message": "boom", "metrics": {}}}},
            "triaxial-window": {"case_sha256": "y", "packing": {"sha256": "z"},
                                "engines": {"ref": {"status": "ok", "metrics": ok}},
                                "preparation": {"porosity": [0.46], "coordination": [4.0]}}}


def test_check_junit_is_valid_and_names_every_metric(tmp_path):
    drifts = [B.Drift("impact-damped", "ref", "b", 2.0, 2.5, 1e-6),
              B.Drift("impact-damped", "yade", "status", None, None, None, "failed: boom"),
              B.Drift("triaxial-window", "prepare", "porosity", 0.46, 0.50, 0.01, "outside")]
    path = B.write_check_junit(tmp_path / "check.xml", "fast", _rows(), drifts, directory=tmp_path)
    SCHEMA.validate(str(path))
    root = ET.parse(path).getroot()
    cases = {(c.get("classname"), c.get("name")): c for c in root.iter("testcase")}
    assert set(cases) == {("check.impact-damped.ref", "a"), ("check.impact-damped.ref", "b"),
                          ("check.impact-damped.yade", "status"), ("check.triaxial-window.ref", "a"),
                          ("check.triaxial-window.ref", "b"), ("check.triaxial-window.prepare", "porosity"),
                          ("check.triaxial-window.prepare", "coordination")}
    assert cases[("check.impact-damped.ref", "b")].find("failure") is not None
    assert cases[("check.impact-damped.ref", "a")].find("failure") is None
    assert cases[("check.impact-damped.yade", "status")].find("error") is not None
    assert cases[("check.triaxial-window.prepare", "porosity")].find("failure") is not None
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("7", "2", "1")


def test_report_junit_is_valid_with_skips_and_verdicts(tmp_path):
    rows = [{"label": "impact", "errors": [], "engines": {"ref": {}, "yade": {}},
             "checks": [Check("exact", "pos", 1e-12, 1e-9, True), Check("metric", "E", None, None, None, "shown"),
                        Check("analytic", "duration", 5e-2, 2e-3, False, "5 % off")]},
            {"label": "broken", "errors": ["ValueError: x"], "engines": {}, "checks": []}]
    path = junit.write_report_junit(tmp_path / "report.xml", rows, verdict)
    SCHEMA.validate(str(path))
    root = ET.parse(path).getroot()
    suites = root.findall("testsuite")
    assert [s.get("name") for s in suites] == ["demval report: impact", "demval report: broken"]
    assert (suites[0].get("tests"), suites[0].get("failures"), suites[0].get("skipped")) == ("4", "2", "1")
    assert suites[1].get("errors") == "1" and suites[1].get("failures") == "1"  # the error and a failed verdict


def test_the_schema_rejects_what_ci_readers_reject(tmp_path):
    """The schema is not a rubber stamp: a test case without a name, or a count that is no number."""
    bad = tmp_path / "bad.xml"
    bad.write_text('<testsuites><testsuite name="s" tests="x" failures="0" errors="0">'
                   '<testcase classname="c"/></testsuite></testsuites>')
    with pytest.raises(xmlschema.XMLSchemaValidationError):
        SCHEMA.validate(str(bad))


def test_demval_check_writes_junit(tmp_path, monkeypatch):
    from demval.cli import main

    monkeypatch.setattr(B, "subset", lambda name: (B.Entry("impact-damped", "impact-damped"),))
    path = tmp_path / "out" / "check.xml"
    code = main(["check", "--subset", "fast", "--quiet", "--junit", str(path)])
    SCHEMA.validate(str(path))
    root = ET.parse(path).getroot()
    assert code == 0 and int(root.get("tests")) >= 30 and root.get("failures") == "0"
