"""Registry of case kinds.

The ``kind`` key of a case file selects a :class:`Kind`: the extra top-level tables it allows
(its *sections*, read into ``Case.sections[name]``) and the rules it applies to the whole case.
``dynamics`` (free bodies, no boundary control) has no extra section; other kinds register
theirs with :func:`register_kind` (the laboratory kinds ``triaxial`` and ``biaxial`` are in
:mod:`demval.case.laboratory`)::

    register_kind(Kind(
        name="shear",
        doc="A shear box around a packing.",
        sections=(Table("box", entries=(...), build=..., title="[box]"),),
        replaces=(Refused("bodies", STRING, default=(), kind="shear", why="..."),),
        checks=(check_initial_overlap, ...),
    ))

A kind may also *replace* core entries (``replaces``): e.g. refuse ``[[bodies]]`` when the
bodies are generated, or use a ``[run]`` table without ``steps`` / ``duration``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from .overlap import check_initial_overlap
from .schema import Node, Table, TableList

if TYPE_CHECKING:  # pragma: no cover
    from .model import Case

__all__ = ["Kind", "register_kind", "get_kind", "kind_names", "CORE_KEYS"]

#: Top-level keys every kind has; a kind section may not reuse them.
CORE_KEYS = ("name", "description", "kind", "seed", "materials", "bodies", "numerics", "run",
             "monitors", "contact")


@dataclass(frozen=True)
class Kind:
    """A kind of case.

    Attributes
    ----------
    name : str
        Value of the ``kind`` key.
    doc : str
        One sentence for the documentation.
    sections : tuple of Table or TableList
        Extra top-level tables; each table's ``build`` makes the (frozen dataclass) object
        stored in ``Case.sections[table.name]`` (a tuple of them for a ``TableList``), and that
        object is written back by ``Case.to_dict`` field by field (or by its own ``to_dict``).
    replaces : tuple of nodes
        Core entries this kind reads differently, each named like the core key it replaces
        (a ``Refused`` key, or a table with other keys); the object it reads goes where the
        core one would (``Case.run``, ``Case.bodies``, ...).
    checks : tuple of callables
        ``check(case)`` rules on the whole validated case; they raise
        :class:`~demval.case.errors.Invalid` naming the key paths involved.
    """

    name: str
    doc: str
    sections: tuple[Table | TableList, ...] = ()
    checks: tuple[Callable[["Case"], None], ...] = ()
    replaces: tuple[Node, ...] = ()


_KINDS: dict[str, Kind] = {}


def register_kind(kind: Kind) -> Kind:
    """Add ``kind`` to the registry (a name may be registered once) and return it."""
    if kind.name in _KINDS and _KINDS[kind.name] != kind:
        raise ValueError(f"case kind {kind.name!r} is already registered")
    clash = [s.name for s in kind.sections if s.name in CORE_KEYS]
    if clash:
        raise ValueError(f"case kind {kind.name!r}: sections {clash} reuse core keys {CORE_KEYS}")
    alien = [r.name for r in kind.replaces if r.name not in CORE_KEYS]
    if alien:
        raise ValueError(f"case kind {kind.name!r}: replaces {alien}, which are not core keys "
                         f"{CORE_KEYS}")
    _KINDS[kind.name] = kind
    return kind


def get_kind(name: str) -> Kind:
    """The registered kind called ``name`` (KeyError if none)."""
    return _KINDS[name]


def kind_names() -> tuple[str, ...]:
    """Names of the registered kinds, in registration order."""
    return tuple(_KINDS)


register_kind(Kind(
    name="dynamics",
    doc="Bodies move freely under contacts, gravity and their initial velocities "
        "(impacts, sliding, rolling); listed bodies may not overlap initially.",
    checks=(check_initial_overlap,),
))
