"""Fixtures for the case-file tests: a valid raw case and helpers that expect a CaseError."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from demval.case import Case, CaseError

#: Errors are reported against this (non-existent) file name; from_dict never opens it.
SOURCE = Path("cases/x.toml")

BASE = {
    "name": "base",
    "kind": "dynamics",
    "materials": {
        "glass": {"young": 4.8e10, "stiffness_ratio": 0.25, "friction_deg": 20.0,
                  "density": 2500.0},
    },
    "bodies": [
        {"shape": "sphere", "center": [0.0, 0.0, 0.02], "radius": 0.01, "material": "glass"},
        {"shape": "sphere", "center": [0.05, 0.0, 0.02], "radius": 0.01, "material": "glass",
         "velocity": [-1.0, 0.0, 0.0]},
        {"shape": "box", "center": [0.0, 0.0, -0.01], "half_size": [0.1, 0.1, 0.01],
         "material": "glass", "fixed": True},
    ],
    "numerics": {"dt": 1e-8},
    "run": {"steps": 100},
}


@pytest.fixture
def raw() -> dict:
    """A fresh copy of a valid raw case: spheres 0 and 1 above box 2 (a floor)."""
    return copy.deepcopy(BASE)


def _expect_error(d: dict, *fragments: str, source: Path | str = SOURCE) -> CaseError:
    """Validate ``d``, require a CaseError whose message starts with the source and contains
    every fragment; return the error."""
    with pytest.raises(CaseError) as info:
        Case.from_dict(d, source)
    message = str(info.value)
    label = str(source)
    assert message.startswith(label + ": "), message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    assert "\n" not in message
    return info.value


def _set_path(d: dict, path: str, value) -> dict:
    """Set ``a.b[2].c``-style ``path`` in ``d`` (creating tables) and return ``d``."""
    keys: list = []
    for part in path.split("."):
        name, *idx = part.replace("]", "").split("[")
        keys.append(name)
        keys.extend(int(i) for i in idx)
    node = d
    for k in keys[:-1]:
        node = node.setdefault(k, {}) if isinstance(k, str) else node[k]
    node[keys[-1]] = value
    return d


def _del_path(d: dict, path: str) -> dict:
    """Delete the key at ``path`` and return ``d``."""
    keys: list = []
    for part in path.split("."):
        name, *idx = part.replace("]", "").split("[")
        keys.append(name)
        keys.extend(int(i) for i in idx)
    node = d
    for k in keys[:-1]:
        node = node[k]
    del node[keys[-1]]
    return d


@pytest.fixture
def expect_error():
    """``expect_error(d, *fragments, source=SOURCE) -> CaseError``."""
    return _expect_error


@pytest.fixture
def set_path():
    """``set_path(d, "bodies[0].radius", value) -> d``."""
    return _set_path


@pytest.fixture
def del_path():
    """``del_path(d, "numerics.dt") -> d``."""
    return _del_path
