"""Declarative schema for case files: typed keys, checks, and tables.

A case file is described by a tree of nodes:

* :class:`Key` -- a leaf value with a type (:class:`ValueType`), a default and a check;
* :class:`Table` -- a TOML table with a fixed set of entries, built into a frozen dataclass;
* :class:`TableMap` -- a table of user-named tables (``[materials.NAME]``);
* :class:`TableList` -- an array of tables (``[[bodies]]``).

``node.read(raw, path)`` checks a raw ``tomllib`` value against the node and returns the
converted value (floats for numbers, tuples for vectors, built objects for tables), or raises
:class:`~demval.case.errors.Invalid` naming the key path and what is allowed. The same tree is
walked by ``--set`` overrides (to refuse paths that do not exist) and by the documentation
generator (``python -m demval.case.docs``), so every rule has one home.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Callable, Union

from .errors import Invalid

__all__ = [
    "REQUIRED", "ValueType", "FLOAT", "INT", "BOOL", "STRING", "STRING_OR_BOOL", "Vector",
    "VEC3", "VEC4", "Vectors", "Rows", "Check", "Interval", "Each", "Choice", "Pattern",
    "DofString", "UnitQuaternion", "Key", "Refused", "Table", "TableMap", "TableList", "Node",
    "DOFS", "join", "index", "show", "fmt_number",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of a key that must be given.
REQUIRED: Any = _Required()


# ----------------------------------------------------------------------------------------------
# Formatting


def fmt_number(x: float | int) -> str:
    """Short text for a bound or default: ``0``, ``0.5``, ``1e13``, ``1e-9``, ``3600.0``."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if x != 0 and not 1e-4 <= abs(x) < 1e6:
        mantissa, exponent = f"{x:.12e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return str(x) if isinstance(x, int) else repr(float(x))


def show(value: Any, limit: int = 80) -> str:
    """A raw value as TOML-like text for messages: ``"high"``, ``1.5``, ``[1, 0, 0]``, ``true``."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = '"' + value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    elif isinstance(value, float):
        text = repr(value)
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(show(v, limit) for v in value) + "]"
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {show(v, limit)}" for k, v in value.items()) + "}"
    else:
        text = str(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def join(path: str, key: str) -> str:
    """Key path of entry ``key`` in the table at ``path`` (``"numerics" + "dt"``)."""
    return f"{path}.{key}" if path else key


def index(path: str, i: int) -> str:
    """Key path of element ``i`` of the array at ``path`` (``"bodies[2]"``)."""
    return f"{path}[{i}]"


# ----------------------------------------------------------------------------------------------
# Value types: convert a raw TOML value or refuse it


class _WrongType(Exception):
    pass


class _NotFinite(Exception):
    pass


def _is_number(v: Any) -> bool:
    """True for int and float; booleans are refused as numbers."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite_float(v: Any) -> float:
    if not _is_number(v):
        raise _WrongType
    f = float(v)
    if not math.isfinite(f):
        raise _NotFinite
    return f


@dataclass(frozen=True)
class ValueType:
    """How a raw value is converted.

    Attributes
    ----------
    name : str
        Name in the documentation tables (``float``, ``int``, ``[float, float, float]``).
    expected : str
        Phrase in error messages (``a number``).
    convert : callable
        raw value -> converted value; raises ``_WrongType`` or ``_NotFinite``.
    """

    name: str
    expected: str
    convert: Callable[[Any], Any]


def _convert_int(v: Any) -> int:
    # Floats are refused, even integral ones such as 1000.0: a count is written as an integer.
    if isinstance(v, bool) or not isinstance(v, int):
        raise _WrongType
    return v


def _convert_bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise _WrongType
    return v


def _convert_str(v: Any) -> str:
    if not isinstance(v, str):
        raise _WrongType
    return v


def _convert_str_or_bool(v: Any) -> str | bool:
    if not isinstance(v, (str, bool)):
        raise _WrongType
    return v


FLOAT = ValueType("float", "a number", _finite_float)
INT = ValueType("int", "an integer (written without a decimal point)", _convert_int)
BOOL = ValueType("bool", "true or false", _convert_bool)
STRING = ValueType("string", "a string", _convert_str)
STRING_OR_BOOL = ValueType("string or bool", "a string, true or false", _convert_str_or_bool)


def Vector(n: int) -> ValueType:
    """A list of ``n`` finite numbers, converted to a tuple of floats."""

    def convert(v: Any) -> tuple[float, ...]:
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise _WrongType
        return tuple(_finite_float(x) for x in v)

    return ValueType("[" + ", ".join(["float"] * n) + "]", f"a list of {n} numbers", convert)


VEC3 = Vector(3)
VEC4 = Vector(4)


def Vectors(*lengths: int) -> ValueType:
    """A list of finite numbers of one of ``lengths`` (e.g. 2 or 3), converted to a tuple."""

    def convert(v: Any) -> tuple[float, ...]:
        if not isinstance(v, (list, tuple)) or len(v) not in lengths:
            raise _WrongType
        return tuple(_finite_float(x) for x in v)

    names = " or ".join("[" + ", ".join(["float"] * n) + "]" for n in lengths)
    counts = " or ".join(str(n) for n in lengths)
    return ValueType(names, f"a list of {counts} numbers", convert)


def Rows(width: int, what: str) -> ValueType:
    """A non-empty list of rows, each a list of ``width`` finite numbers; a tuple of tuples.

    ``what`` names a row in messages (``"[radius, volume fraction]"``).
    """

    def convert(v: Any) -> tuple[tuple[float, ...], ...]:
        if not isinstance(v, (list, tuple)) or not v:
            raise _WrongType
        if not all(isinstance(row, (list, tuple)) and len(row) == width for row in v):
            raise _WrongType
        return tuple(tuple(_finite_float(x) for x in row) for row in v)

    name = "[[" + ", ".join(["float"] * width) + "], ...]"
    return ValueType(name, f"a non-empty list of {what} rows of {width} numbers", convert)


# ----------------------------------------------------------------------------------------------
# Checks: refuse a converted value that is outside the allowed set (and possibly normalise it)


class _Reject(Exception):
    def __init__(self, detail: str = ""):
        super().__init__(detail)
        self.detail = detail


class Check:
    """A constraint on a converted value.

    ``check(value)`` returns the (possibly normalised) value or raises ``_Reject``;
    ``check.allowed(key)`` is the text after "allowed" in messages and documentation (after
    "allowed:" when ``check.listing`` is true); ``check.verb`` is the phrase used when the value
    is refused.
    """

    verb = "is out of range"
    listing = False

    def __call__(self, value: Any) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def allowed(self, key: str) -> str:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass(frozen=True)
class Interval(Check):
    """``lo <(=) value <(=) hi``; a missing bound is unbounded."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def __call__(self, value: float) -> float:
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            raise _Reject
        if self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi):
            raise _Reject
        return value

    def allowed(self, key: str) -> str:
        lo_op = "<" if self.lo_open else "<="
        hi_op = "<" if self.hi_open else "<="
        if self.lo is not None and self.hi is not None:
            return f"{fmt_number(self.lo)} {lo_op} {key} {hi_op} {fmt_number(self.hi)}"
        if self.lo is not None:
            return f"{key} {'>' if self.lo_open else '>='} {fmt_number(self.lo)}"
        if self.hi is not None:
            return f"{key} {hi_op} {fmt_number(self.hi)}"
        return "any value"


@dataclass(frozen=True)
class Each(Check):
    """Apply ``check`` to every component of a vector."""

    check: Check

    def __call__(self, value: tuple) -> tuple:
        return tuple(self.check(v) for v in value)

    def allowed(self, key: str) -> str:
        return "each component: " + self.check.allowed(key)


@dataclass(frozen=True)
class Choice(Check):
    """One of a fixed set of values; ``options`` may be a callable (a registry looked up late)."""

    options: Union[tuple, Callable[[], tuple]]
    verb: str = "is not allowed"
    listing = True

    def values(self) -> tuple:
        return self.options() if callable(self.options) else self.options

    def __call__(self, value: Any) -> Any:
        if not any(value == o and type(value) is type(o) for o in self.values()):
            raise _Reject
        return value

    def allowed(self, key: str) -> str:
        return ", ".join(show(o) for o in self.values())


@dataclass(frozen=True)
class Pattern(Check):
    """A string matching a regular expression (``description`` says it in words)."""

    regex: str
    description: str
    verb = "is not allowed"

    def __call__(self, value: str) -> str:
        if re.fullmatch(self.regex, value) is None:
            raise _Reject
        return value

    def allowed(self, key: str) -> str:
        return f"{key} matching {self.regex}, i.e. {self.description}"


#: Degrees of freedom in YADE's ``State.blockedDOFs`` order: translations x y z, rotations X Y Z.
DOFS = "xyzXYZ"


@dataclass(frozen=True)
class DofString(Check):
    """Characters from ``"xyzXYZ"``, each at most once; returned in that canonical order."""

    verb = "is not allowed"

    def __call__(self, value: str) -> str:
        if any(c not in DOFS for c in value) or len(set(value)) != len(value):
            raise _Reject
        return "".join(c for c in DOFS if c in value)

    def allowed(self, key: str) -> str:
        return f'characters from "{DOFS}", each at most once'


@dataclass(frozen=True)
class UnitQuaternion(Check):
    """A quaternion (w, x, y, z) whose norm is within ``tol`` of 1; returned normalised."""

    tol: float = 1e-6
    verb = "is not a unit quaternion"

    def __call__(self, value: tuple) -> tuple:
        norm = math.sqrt(sum(c * c for c in value))
        if not abs(norm - 1.0) < self.tol:
            raise _Reject(f"; its norm is {norm:.9g}")
        return tuple(c / norm for c in value)

    def allowed(self, key: str) -> str:
        return f"(w, x, y, z) with |norm - 1| < {fmt_number(self.tol)}"


# ----------------------------------------------------------------------------------------------
# Nodes


@dataclass(frozen=True)
class Key:
    """A leaf value.

    Attributes
    ----------
    name : str
        Key name in its table.
    type : ValueType
    default : Any
        ``REQUIRED``, ``None`` (optional, no value: the dataclass field is None) or a value of
        the converted type.
    check : Check or None
    unit : str
        SI unit shown in the documentation ("" for dimensionless).
    doc : str
        One-sentence meaning for the documentation table.
    """

    name: str
    type: ValueType
    default: Any = REQUIRED
    check: Check | None = None
    unit: str = ""
    doc: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def allowed(self) -> str:
        """The allowed-values text (without the word "allowed"), or ""."""
        return self.check.allowed(self.name) if self.check is not None else ""

    def _suffix(self) -> str:
        if self.check is None:
            return ""
        return f" (allowed{':' if self.check.listing else ''} {self.allowed()})"

    def missing(self, path: str) -> Invalid:
        return Invalid(f"missing required key {path}{self._suffix()}", path)

    def read(self, raw: Any, path: str) -> Any:
        """Convert and check ``raw``; ``path`` is this key's path (``bodies[2].radius``)."""
        try:
            value = self.type.convert(raw)
        except _WrongType:
            raise Invalid(f"{path} = {show(raw)} has the wrong type: expected {self.type.expected}"
                          f"{self._suffix()}", path) from None
        except _NotFinite:
            raise Invalid(f"{path} = {show(raw)} is not finite"
                          f"{self._suffix() or ' (allowed finite numbers)'}", path) from None
        if self.check is None:
            return value
        try:
            return self.check(value)
        except _Reject as reject:
            raise Invalid(f"{path} = {show(raw)} {self.check.verb}{self._suffix()}{reject.detail}",
                          path) from None


@dataclass(frozen=True)
class Refused(Key):
    """A key that a kind does not use: giving it, with any value, is an error saying why.

    A kind puts it in place of a core key (see :attr:`demval.case.kinds.Kind.replaces`); when
    the key is absent its value is ``default`` (e.g. ``()`` for ``bodies``, None for
    ``run.steps``), and :meth:`demval.case.model.Case.to_dict` does not write it. The message
    is ``<path> is not allowed for kind "<kind>": <why>``.

    Attributes
    ----------
    kind : str
        The kind that refuses the key.
    why : str
        The reason and what to do instead (``the sample is generated from [sample]``).
    """

    kind: str = ""
    why: str = ""

    @property
    def required(self) -> bool:
        return False

    def refusal(self, path: str) -> Invalid:
        return Invalid(f'{path} is not allowed for kind "{self.kind}": {self.why}', path)

    def read(self, raw: Any, path: str) -> Any:
        raise self.refusal(path)


def _expect_table(raw: Any, path: str, title: str) -> dict:
    if not isinstance(raw, dict):
        raise Invalid(f"{path} = {show(raw)} has the wrong type: expected a table {title}", path)
    return raw


@dataclass(frozen=True)
class Table:
    """A TOML table with a fixed set of entries.

    Attributes
    ----------
    name : str
        Key of this table in its parent ("" for the root, the item name for map/list items).
    entries : tuple of nodes
        Allowed entries, in documentation order.
    build : callable
        ``build(values: dict, path: str) -> object``: makes the result from the converted
        entries (and applies rules across entries, raising ``Invalid``). Default: the dict.
    exactly_one : tuple of (str, ...)
        Groups of keys of which exactly one must be given (``("dt", "dt_factor")``). A ``--set``
        of one key of a group removes the others.
    required : bool
        Whether the table must appear in its parent; if not, a missing table reads as ``{}``
        (or as None when ``nullable``).
    nullable : bool
        A missing (optional) table reads as None instead of being built from ``{}``; the
        parent's ``build`` decides whether it was needed.
    title : str
        How the table is written in TOML (``[numerics]``), for messages and documentation.
    doc : str
        Paragraph for the documentation.
    """

    name: str
    entries: tuple
    build: Callable[[dict, str], Any] = lambda values, path: values
    exactly_one: tuple[tuple[str, ...], ...] = ()
    required: bool = True
    nullable: bool = False
    title: str = ""
    doc: str = ""

    @cached_property
    def _name_set(self) -> frozenset[str]:
        return frozenset(e.name for e in self.entries)

    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    def entry(self, name: str) -> Node:
        for e in self.entries:
            if e.name == name:
                return e
        raise KeyError(name)

    def group_of(self, name: str) -> tuple[str, ...]:
        """The exactly-one group containing ``name`` (empty if none)."""
        return next((g for g in self.exactly_one if name in g), ())

    def unknown(self, key: str, path: str) -> Invalid:
        where = join(path, key)
        return Invalid(f"unknown key {where} (allowed: {', '.join(self.names())})", where)

    def read(self, raw: Any, path: str) -> Any:
        raw = _expect_table(raw, path, self.title)
        if not self._name_set.issuperset(raw):
            raise self.unknown(next(k for k in raw if k not in self._name_set), path)
        for pair in self.exactly_one:
            given = [k for k in pair if k in raw]
            paths = [join(path, k) for k in pair]
            if len(given) != 1:
                if len(pair) == 2:
                    what = "both given" if given else "both missing"
                else:
                    what = f"{' and '.join(given)} given" if given else "none given"
                raise Invalid(f"exactly one of {' / '.join(paths)} is required ({what})", *paths)
        values = {}
        for e in self.entries:
            if e.name in raw:
                values[e.name] = e.read(raw[e.name], join(path, e.name))
                continue
            where = join(path, e.name)
            if isinstance(e, Key):
                if e.required:
                    raise e.missing(where)
                values[e.name] = e.default
            elif e.required:
                raise Invalid(f"missing required table {e.title}", where)
            elif getattr(e, "nullable", False):
                values[e.name] = None
            else:
                values[e.name] = e.read({}, where)
        return self.build(values, path)


@dataclass(frozen=True)
class TableMap:
    """A table of user-named tables, e.g. ``[materials.glass]``; reads to ``dict[name, item]``."""

    name: str
    item: Table
    name_check: Pattern
    min_items: int = 1
    required: bool = True
    title: str = ""
    doc: str = ""

    def read(self, raw: Any, path: str) -> dict:
        raw = _expect_table(raw, path, self.title)
        if len(raw) < self.min_items:
            raise Invalid(f"{path} is empty (at least {self.min_items} {self.item.title} table "
                          "is required)", path)
        out = {}
        for name, sub in raw.items():
            where = join(path, name)
            try:
                self.name_check(name)
            except _Reject:
                raise Invalid(f"{path} name {show(name)} is not allowed "
                              f"(allowed {self.name_check.allowed('a name')})", where) from None
            if not isinstance(sub, dict):
                raise Invalid(f"{where} = {show(sub)} has the wrong type: expected a table "
                              f"{self.item.title} with keys {', '.join(self.item.names())}", where)
            out[name] = self.item.read(sub, where)
        return out


@dataclass(frozen=True)
class TableList:
    """An array of tables, e.g. ``[[bodies]]``; reads to a tuple of items."""

    name: str
    item: Table
    min_items: int = 1
    required: bool = True
    title: str = ""
    doc: str = ""

    def read(self, raw: Any, path: str) -> tuple:
        if not isinstance(raw, list) or not all(isinstance(x, dict) for x in raw):
            raise Invalid(f"{path} = {show(raw)} has the wrong type: expected an array of tables "
                          f"{self.title}", path)
        if len(raw) < self.min_items:
            raise Invalid(f"{path} is empty (at least {self.min_items} {self.title} table is "
                          "required)", path)
        return tuple(self.item.read(sub, index(path, i)) for i, sub in enumerate(raw))


Node = Union[Key, Table, TableMap, TableList]
