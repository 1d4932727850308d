"""The runner package runs inside ``yade``, whose Python has NumPy and the standard library only:
every module of yadebridge/runner/ imports nothing else (siblings relatively), and the package
loads by path, without ``yadebridge`` (whose ``__init__`` needs h5py) on the path."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

RUNNER = Path(__file__).resolve().parents[2] / "yadebridge" / "runner"
MODULES = sorted(RUNNER.glob("*.py"))


def outside_imports(path: Path) -> list[str]:
    """Top-level names of the absolute imports of ``path`` that are neither stdlib nor NumPy."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module]
        else:
            continue
        found += [n for n in names if n.split(".")[0] not in sys.stdlib_module_names | {"numpy", "yade"}]
    return found


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_a_runner_module_imports_only_numpy_the_stdlib_and_its_siblings(path):
    assert outside_imports(path) == []


def test_the_check_sees_an_import_from_the_repository(tmp_path):
    planted = tmp_path / "planted.py"
    planted.write_text("import numpy as np\nfrom .formats import JOB_FORMAT\nfrom yadebridge.job import read_json\n")
    assert outside_imports(planted) == ["yadebridge.job"]


def test_the_runner_loads_by_path_with_numpy_and_the_stdlib_only(tmp_path):
    """As inside yade: ``__main__.py`` loaded by path in an isolated Python started elsewhere;
    every runner module imports and nothing of this repository's other packages (nor h5py or
    SciPy) is loaded."""
    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('entry', {str(RUNNER / '__main__.py')!r})\n"
        "entry = importlib.util.module_from_spec(spec); spec.loader.exec_module(entry)\n"
        f"pkg = entry.load_runner({str(RUNNER)!r})\n"
        f"for name in {[p.stem for p in MODULES if not p.stem.startswith('__')]!r}:\n"
        "    importlib.import_module(pkg.__name__ + '.' + name)\n"
        "assert not [m for m in sys.modules if m.split('.')[0] in ('yadebridge', 'demval', 'refdem', 'h5py', 'scipy')]\n"
        "print(pkg.__name__)\n")
    out = subprocess.run([sys.executable, "-I", "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "demval_yade_runner"
