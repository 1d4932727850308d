"""Entry point inside YADE: ``yade -j1 -x -n yadebridge/runner/__main__.py job.json``.

``yade`` executes this file in its own namespace (``sys.argv == [this file, job.json]``), so the
runner's directory is imported here as a package under a private name, without the
``yadebridge`` package around it (whose ``__init__`` needs h5py, which YADE's Python lacks).
"""
import importlib.util
import os
import sys

PACKAGE = "demval_yade_runner"


def load_runner(directory):
    """The runner package in ``directory``, imported as :data:`PACKAGE` (once per process)."""
    if PACKAGE not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            PACKAGE, os.path.join(directory, "__init__.py"), submodule_search_locations=[directory])
        package = importlib.util.module_from_spec(spec)
        sys.modules[PACKAGE] = package
        spec.loader.exec_module(package)
    return sys.modules[PACKAGE]


if __name__ == "__main__":
    load_runner(os.path.dirname(os.path.abspath(sys.argv[0])))
    sys.exit(importlib.import_module(PACKAGE + ".main").main(sys.argv))
