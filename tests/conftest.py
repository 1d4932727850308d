"""Shared fixtures: run a bundled case on refdem into a temporary directory."""
from __future__ import annotations

import pytest

from demval.case import load_case
from demval.resolve import resolve
from demval.results import read_results
from refdem.run import run_resolved


def run_ref(tmp_path, name: str, overrides=()):
    """Load a bundled case (with ``--set``-style overrides), run it on refdem, read the results."""
    case = load_case(name, list(overrides))
    path = run_resolved(resolve(case), tmp_path / f"{case.name}-ref.h5", progress=False)
    return case, read_results(path)


@pytest.fixture
def ref_runner(tmp_path):
    return lambda name, overrides=(): run_ref(tmp_path, name, overrides)
