"""Verdicts as JUnit XML, the test-report format CI systems display (GitLab, Jenkins, GitHub
actions that read test reports): ``<testsuites>`` of ``<testsuite>`` of ``<testcase>``, a failed
case carrying ``<failure message=...>``, one not judged ``<skipped>``.

``demval check --junit FILE``: one suite per case of the subset, one test case per engine and
metric (and per preparation metric). ``demval report --junit FILE``: one suite per case of the
report, one test case per check, plus the case's verdict. tests/test_junit.py validates both
against tests/data/junit.xsd, the elements and attributes those readers use.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path


class Suite:
    """One ``<testsuite>``: test cases added with :meth:`case`, counts filled in by :func:`write`."""

    def __init__(self, name: str):
        self.element = ET.Element("testsuite", name=name)

    def case(self, classname: str, name: str, *, failure: str | None = None, skipped: str | None = None,
             error: str | None = None, output: str | None = None) -> None:
        tc = ET.SubElement(self.element, "testcase", classname=classname, name=name, time="0")
        if error is not None:
            ET.SubElement(tc, "error", message=_one_line(error), type="error").text = error
        elif failure is not None:
            ET.SubElement(tc, "failure", message=_one_line(failure), type="drift").text = failure
        elif skipped is not None:
            ET.SubElement(tc, "skipped", message=_one_line(skipped))
        if output:
            ET.SubElement(tc, "system-out").text = output


def _one_line(text: str) -> str:
    line = text.strip().splitlines()[0] if text.strip() else ""
    return line[:500]


def write(path, name: str, suites: list[Suite]) -> Path:
    """Write ``suites`` under ``<testsuites name=...>`` to ``path`` (atomically)."""
    root = ET.Element("testsuites", name=name)
    totals = dict(tests=0, failures=0, errors=0, skipped=0)
    for s in suites:
        counts = dict(tests=len(s.element.findall("testcase")),
                      failures=len(s.element.findall("testcase/failure")),
                      errors=len(s.element.findall("testcase/error")),
                      skipped=len(s.element.findall("testcase/skipped")))
        for k, v in counts.items():
            s.element.set(k, str(v))
            totals[k] += v
        s.element.set("time", "0")
        root.append(s.element)
    for k, v in totals.items():
        root.set(k, str(v))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part")
    ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
    os.replace(tmp, path)
    return path


def write_report_junit(path, rows, verdict) -> Path:
    """The verdicts of ``demval report``: per case its checks and its overall verdict."""
    suites = []
    for r in rows:
        suite = Suite(f"demval report: {r['label']}")
        cls = f"report.{r['label']}"
        for e in r["errors"]:
            suite.case(cls, "run", error=e)
        for c in r["checks"]:
            name = f"{c.kind}: {c.name}"
            detail = f"{c.detail} (value {c.value!r}, tolerance {c.tolerance!r})"
            if c.passed is None:
                suite.case(cls, name, skipped=c.detail or "not judged")
            else:
                suite.case(cls, name, failure=None if c.passed else detail)
        suite.case(cls, "verdict", failure=None if verdict(r) else "the case does not pass (see its checks)")
        suites.append(suite)
    return write(path, "demval report", suites)
