"""CPU time of a laboratory case's two parts on refdem, in-process: the packing preparation and the loading.

    python -m bench.lab_cpu CASE [OUT]

Prepares the packing of CASE (a bundled name or a .toml path) into OUT (default: a new temporary
folder; a packing already there with the same key is reused, then the preparation figure is
only the check), then runs the loading stages from it into a new temporary file, and prints
``time.process_time()`` of each. Numba and the compiled loops are imported before the clocks start
(their load is start-up, not stepping). Comparing two source trees: run this with each tree first on
``PYTHONPATH``, from a folder that is not a source tree (``python -m`` puts the working folder first
on the path).
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from demval.case import load_case
from demval.runs import resolve_case
from refdem.run import run_resolved


def case_and_folder(argv, usage: str):
    """``CASE [OUT]`` of a bench script -> (case, OUT or a new temporary folder), Numba's loops
    loaded first (their load is start-up, not stepping); None (usage printed) without a case."""
    try:
        import refdem.compiled.sphere_contacts  # noqa: F401  (Numba loaded before the clocks)
    except ImportError:
        pass
    if len(argv) < 2:
        print(usage, file=sys.stderr)
        return None
    return load_case(argv[1]), Path(argv[2]) if len(argv) > 2 else Path(tempfile.mkdtemp())


def main(argv) -> int:
    given = case_and_folder(argv, __doc__)
    if given is None:
        return 2
    case, out = given
    t = time.process_time()
    resolved = resolve_case(case, out, progress=False)
    preparation = time.process_time() - t
    t = time.process_time()
    run_resolved(resolved, Path(tempfile.mkdtemp()) / "ref.h5", progress=False)
    loading = time.process_time() - t
    print(f"{case.name}: preparation {preparation:.2f} s CPU, loading {loading:.2f} s CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
