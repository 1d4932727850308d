"""``--set key.path=value`` overrides, applied to the raw case dict before validation.

Paths use dots and ``[i]`` (or ``.i``) for array elements: ``numerics.damping``,
``bodies[0].velocity``, ``bodies.0.radius``, ``materials.glass.young``. The value is read as a
TOML value (``0.3``, ``[1, 0, 0]``, ``true``, ``"text"``, ``{dt = 1e-9}``); a bare word that is
not valid TOML, such as ``global_stiffness``, is taken as a string.

A path must exist in the schema of the case's kind; materials and bodies must already exist in
the file (``--set`` does not create list elements or materials). Setting one key of an
exactly-one group (``numerics.dt`` / ``numerics.dt_factor``, ``run.duration`` / ``run.steps``,
``stages[i].x.stress`` / ``stages[i].x.strain_rate``, ``sample.radius`` / ``sample.sieve``)
removes the other from the file. A key the case's kind refuses (``run.steps`` of a
``triaxial`` case) is refused with the kind's reason.
"""

from __future__ import annotations

import copy
import re
import tomllib
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from .errors import Invalid
from .schema import Key, Refused, Table, TableList, TableMap, index, join

__all__ = ["Override", "OverrideError", "parse_override", "apply_overrides", "path_text"]

_SEGMENT = re.compile(r"(?P<name>[A-Za-z0-9_-]+)(?P<idx>(\[\d+\])*)")
_BARE_WORD = re.compile(r"[A-Za-z0-9_.+:/-]+")


class OverrideError(Invalid):
    """Internal: an override that cannot be parsed or applied; ``override`` names it."""

    def __init__(self, override: str, detail: str, *keys: str):
        super().__init__(detail, *keys)
        self.override = override


@dataclass(frozen=True)
class Override:
    """One parsed ``--set``.

    Attributes
    ----------
    text : str
        As given (``bodies.0.radius=0.02``).
    path : tuple of str and int
        Segments (``("bodies", 0, "radius")``).
    value : Any
        The parsed TOML value.
    """

    text: str
    path: tuple
    value: Any

    @property
    def key(self) -> str:
        """Canonical key path (``bodies[0].radius``)."""
        return path_text(self.path)


def path_text(path: Sequence) -> str:
    """Canonical text of a path: ``("bodies", 0, "radius")`` -> ``bodies[0].radius``."""
    out = ""
    for seg in path:
        out = index(out, seg) if isinstance(seg, int) else join(out, seg)
    return out


def _parse_value(text: str, override: str) -> Any:
    try:
        doc = tomllib.loads(f"value = {text}")
    except tomllib.TOMLDecodeError:
        doc = None
    if doc is not None and list(doc) == ["value"]:
        return doc["value"]
    if _BARE_WORD.fullmatch(text):
        return text
    raise OverrideError(override, f"the value {text!r} is not a TOML value (a string that is "
                        "not a single word must be quoted, e.g. --set 'description=\"two words\"')")


def parse_override(text: str) -> Override:
    """Parse ``key.path=value`` (raises ``OverrideError``)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise OverrideError(text, "expected key.path=value")
    path: list = []
    for part in key.split("."):
        m = _SEGMENT.fullmatch(part)
        if m is None:
            raise OverrideError(text, f"{key!r} is not a key path (use dots and "
                                "[i], e.g. bodies[0].radius)")
        name = m["name"]
        path.append(int(name) if name.isdigit() else name)
        path.extend(int(i) for i in re.findall(r"\[(\d+)\]", m["idx"]))
    return Override(text, tuple(path), _parse_value(value.strip(), text))


def apply_overrides(raw: dict, overrides: Sequence[Override],
                    schema_of: Callable[[dict], Table]) -> dict:
    """A deep copy of ``raw`` with ``overrides`` applied in order.

    Parameters
    ----------
    raw : dict
        The case as read from the file (not modified).
    overrides : sequence of Override
    schema_of : callable
        ``schema_of(raw) -> Table``: the root schema for the case as it stands (it depends on
        ``kind``, which an earlier override may have changed).

    Raises
    ------
    OverrideError
        If a path does not exist in the schema or names a material / body absent from the file.
    """
    raw = copy.deepcopy(raw)
    for ov in overrides:
        _apply(raw, ov, schema_of(raw))
    return raw


def _apply(raw: dict, ov: Override, root: Table) -> None:
    node: Any = root
    container: Any = raw
    here: list = []

    def fail(detail: str) -> OverrideError:
        return OverrideError(ov.text, detail, ov.key)

    for depth, seg in enumerate(ov.path):
        last = depth == len(ov.path) - 1
        where = path_text(here)
        if isinstance(node, Table):
            if not isinstance(seg, str) or seg not in node.names():
                raise fail(f"unknown key {path_text(here + [seg])} (allowed: "
                           f"{', '.join(node.names())})")
            child = node.entry(seg)
            if isinstance(child, Refused):  # a key the kind does not use: say why now
                raise fail(child.refusal(path_text(here + [seg])).detail)
        elif isinstance(node, TableMap):
            if not isinstance(seg, str) or seg not in container:
                raise fail(f"{path_text(here + [seg])} is not in the file (existing: "
                           f"{', '.join(map(str, container)) or 'none'}); --set cannot create "
                           f"new {node.title} tables")
            child = node.item
        else:
            assert isinstance(node, TableList)
            if not isinstance(seg, int):
                raise fail(f"{where} is an array: give an index, e.g. {index(where, 0)}")
            if seg >= len(container):
                raise fail(f"{path_text(here + [seg])} does not exist (the file has "
                           f"{len(container)} {where}); --set cannot create new list elements")
            child = node.item
        here.append(seg)
        if last:
            container[seg] = ov.value
            if isinstance(node, Table):
                for other in node.group_of(seg):
                    if other != seg:
                        container.pop(other, None)
            return
        if isinstance(child, Key):
            raise fail(f"{path_text(here)} is a value, not a table: {ov.key} does not exist")
        wanted = list if isinstance(child, TableList) else dict
        if isinstance(node, Table) and seg not in container:
            container[seg] = wanted()
        if not isinstance(container[seg], wanted):
            raise fail(f"{path_text(here)} in the file is not "
                       f"{'an array of tables' if wanted is list else 'a table'}; "
                       f"cannot set {ov.key}")
        node, container = child, container[seg]
