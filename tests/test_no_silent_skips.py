"""A run without yade fails with how to install it or opt out; an opted-out run says what it skipped."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).parent


def run(tmp_path, args, **env):
    """``args`` with the current interpreter, a PATH that has neither yade nor chromium."""
    empty = tmp_path / "bin"
    empty.mkdir(exist_ok=True)
    full = {k: v for k, v in os.environ.items() if not k.startswith("DEMVAL_NO_")} | {"PATH": str(empty)} | env
    return subprocess.run([sys.executable, *args], cwd=TESTS.parent, env=full, capture_output=True, text=True, timeout=300)


def test_missing_yade_fails_the_run_with_how_to_install_or_opt_out(tmp_path):
    out = run(tmp_path, [str(TESTS / "engines.py")], DEMVAL_NO_BROWSER="1")
    assert out.returncode == 1
    assert "apt-get install -y yade" in out.stderr and "DEMVAL_NO_YADE=1" in out.stderr
    out = run(tmp_path, ["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_metrics.py"], DEMVAL_NO_BROWSER="1")
    assert out.returncode != 0
    assert "yade executable is not on PATH" in out.stdout + out.stderr


def test_missing_browser_fails_the_run(tmp_path):
    out = run(tmp_path, [str(TESTS / "engines.py")], DEMVAL_NO_YADE="1")
    assert out.returncode == 1 and "DEMVAL_NO_BROWSER=1 make test" in out.stderr
    assert "yade executable is not on PATH" not in out.stderr and "DEMVAL_NO_YADE=1: the tests that need yade will be skipped" in out.stderr


def test_opted_out_run_passes_and_says_what_it_did_not_run(tmp_path):
    out = run(tmp_path, ["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_tangential_law.py", "-k", "time_is_step"],
              DEMVAL_NO_YADE="1", DEMVAL_NO_BROWSER="1")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "NOT RUN (DEMVAL_NO_YADE=1): 1 test(s)" in out.stdout
    assert "1 passed, 1 skipped" in out.stdout
