"""Shared fixtures (run a bundled case on refdem into a temporary directory), and no silent skips:
a run fails when ``yade`` or the headless browser is missing, unless opted out explicitly
(``DEMVAL_NO_YADE=1``, ``DEMVAL_NO_BROWSER=1``, tests/engines.py); an opted-out run skips the tests
that need the tool and says so in its summary."""
from __future__ import annotations

import pytest

import engines
from demval.case import load_case
from demval.resolve import resolve
from demval.results import read_results
from refdem.run import run_resolved


def pytest_configure(config):
    config.addinivalue_line("markers", "browser: needs headless Chromium, chromedriver and selenium")
    messages = engines.problems()
    if messages:
        raise pytest.UsageError("\n".join(messages))



def pytest_collection_modifyitems(config, items):
    for tool, (variable, marker, _) in engines.TOOLS.items():
        if not engines.opted_out(tool):
            continue
        skip = pytest.mark.skip(reason=f"{variable}=1: {tool} opted out")
        for item in items:
            if item.get_closest_marker(marker) is not None:
                item.add_marker(skip)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    not_run = {tool: 0 for tool in engines.TOOLS}
    for report in terminalreporter.stats.get("skipped", []):
        reason = str(report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr)
        for tool, (variable, _, _) in engines.TOOLS.items():
            # tests skipped by the opt-out, and modules that skip themselves when yade is missing
            if f"{variable}=1" in reason or (tool == "yade" and "yade is not installed" in reason):
                not_run[tool] += 1
    lines = engines.opt_out_banner(not_run)
    if lines:
        terminalreporter.section("NOT RUN: tools opted out", sep="!", red=True, bold=True)
        for line in lines:
            terminalreporter.write_line(line, red=True, bold=True)


def run_ref(tmp_path, name: str, overrides=()):
    """Load a bundled case (with ``--set``-style overrides), run it on refdem, read the results."""
    case = load_case(name, list(overrides))
    path = run_resolved(resolve(case), tmp_path / f"{case.name}-ref.h5", progress=False)
    return case, read_results(path)


@pytest.fixture
def ref_runner(tmp_path):
    return lambda name, overrides=(): run_ref(tmp_path, name, overrides)
