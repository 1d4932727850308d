"""What the suite needs besides Python, and the explicit opt-outs: no test is skipped silently.

The cross-engine tests need the ``yade`` executable, the report's browser test a headless
Chromium with its driver and selenium. When one is missing the run fails with how to install it,
unless the user opts out with ``DEMVAL_NO_YADE=1`` / ``DEMVAL_NO_BROWSER=1``; then the tests that
need it are skipped and the summary says so loudly (tests/conftest.py). ``python tests/engines.py``
(the first line of ``make test``) checks the same before anything runs.
"""
from __future__ import annotations

import os
import shutil
import sys
from importlib.util import find_spec

#: tool -> (opt-out variable, pytest marker of the tests that need it, how to install it)
TOOLS = {
    "yade": ("DEMVAL_NO_YADE", "yade", "apt-get install -y yade (scripts/setup.sh does it with root or sudo)"),
    "browser": ("DEMVAL_NO_BROWSER", "browser",
                "apt-get install -y chromium chromium-driver (scripts/setup.sh does it) and pip install selenium"),
}


def present(tool: str) -> bool:
    if tool == "yade":
        return shutil.which("yade") is not None
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    return bool(chromium and shutil.which("chromedriver") and find_spec("selenium") is not None)


def opted_out(tool: str) -> bool:
    """``DEMVAL_NO_YADE=1`` / ``DEMVAL_NO_BROWSER=1`` exactly (as ``demval check`` reads it)."""
    return os.environ.get(TOOLS[tool][0]) == "1"


def problems() -> list[str]:
    """One message per missing tool the user has not opted out of."""
    out = []
    for tool, (variable, _, install) in TOOLS.items():
        if not present(tool) and not opted_out(tool):
            what = "the yade executable is not on PATH" if tool == "yade" else "headless Chromium (chromium, chromedriver, selenium) is missing"
            out.append(f"{what}, so the tests that need it cannot run. Install it: {install}; "
                       f"or run without them, explicitly: `{variable}=1 make test`.")
    return out


def opt_out_banner(skipped: dict[str, int]) -> list[str]:
    """Lines saying what an opted-out run did not run (``skipped``: tool -> number of tests)."""
    lines = []
    for tool, (variable, _, install) in TOOLS.items():
        if opted_out(tool):
            lines.append(f"NOT RUN ({variable}=1): {skipped.get(tool, 0)} test(s) or module(s) needing {tool} skipped — "
                         + ("every cross-engine comparison with YADE (record by record, shared-state windows, restarts)"
                            if tool == "yade" else "the HTML report in a browser")
                         + f"; install: {install}")
    return lines


if __name__ == "__main__":
    messages = problems()
    for m in messages:
        print(f"make test: {m}", file=sys.stderr)
    for tool, (variable, _, _) in TOOLS.items():
        if opted_out(tool):
            print(f"make test: {variable}=1: the tests that need {tool} will be skipped", file=sys.stderr)
    sys.exit(1 if messages else 0)
