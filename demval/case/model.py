"""The case: a typed, frozen dataclass and the root schema it is read from.

:class:`Case` holds the sections of a case file; each core section has a dataclass and a
:class:`~.schema.Table` in :mod:`demval.case.sections` (re-exported here: ``Material``, ``MATERIAL``,
``Body``, ``BODY``, ...), the sections of the laboratory kinds (``[sample]``, ``[[stages]]``) are
in :mod:`demval.case.laboratory`. :meth:`Case.from_dict` validates a raw dict (as read by
``tomllib``) against them; :meth:`Case.to_dict` writes the resolved case back with every default
filled in, so ``Case.from_dict(case.to_dict()) == case``.

Every key, its unit, default and allowed range is listed in ``docs/cases.md`` (generated from
these modules by ``python -m demval.case.docs``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from demval.contract.fields import AUTO_RECORD_MAX_BODIES, records_bodies

from .errors import CaseError, Invalid, display_path
from .kinds import CORE_KEYS, get_kind, kind_names
from .schema import INT, STRING, Choice, Interval, Key, Pattern, Refused, Table, TableList, TableMap, index, join, show
from .sections import (BODY, COHESION, CONTACT, CONTACT_MODELS, MATERIAL, MAX_DENSITY, MAX_DT,  # noqa: F401
                       MAX_EXTENT, MAX_SPEED, MAX_SPIN, MAX_STEPS, MIN_DT, MONITORS, NUMERICS, ROLLING, RUN, Body,
                       Cohesion, Contact, Material, Monitors, Numerics, Rolling, RunSettings, Vec3)

__all__ = ["Material", "Contact", "CONTACT", "CONTACT_MODELS", "Rolling", "Cohesion", "Body", "Numerics", "RunSettings", "Monitors", "Case", "case_table",
           "MATERIAL", "ROLLING", "COHESION", "BODY", "NUMERICS", "RUN", "MONITORS", "AUTO_RECORD_MAX_BODIES"]


_SCALARS = (str, int, float, bool)


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def _plain(obj: Any) -> Any:
    """Dataclasses, tuples and dicts as JSON types; None-valued fields are left out.

    A dataclass with a ``to_dict()`` method is written by it (e.g. ``AxisControl`` as
    ``{"stress": 1e4}``, the way the file says it).
    """
    if isinstance(obj, _SCALARS):
        return obj
    if isinstance(obj, (tuple, list)):
        return [v if isinstance(v, _SCALARS) else _plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if dataclasses.is_dataclass(obj):
        if hasattr(obj, "to_dict"):
            return _plain(obj.to_dict())
        values = ((name, getattr(obj, name)) for name in _field_names(type(obj)))
        return {k: _plain(v) for k, v in values if v is not None}
    raise TypeError(f"cannot write {type(obj).__name__} to a case dict")


@dataclass(frozen=True)
class Case:
    """A validated case.

    Attributes
    ----------
    name, description, kind : str
    seed : int
    materials : dict[str, Material]
    bodies : tuple[Body, ...]
        Empty for the laboratory kinds (their sample is generated).
    numerics : Numerics
    run : RunSettings
    monitors : Monitors
    sections : dict[str, object]
        Extra sections of the kind (see :mod:`demval.case.kinds`); empty for ``dynamics``.
        The laboratory kinds have ``"sample"`` (a ``Sample``) and ``"stages"`` (a tuple of
        ``Stage``), also reachable as :attr:`sample` and :attr:`stages`.
    source : Path or None
        The file the case was read from (not part of equality or of ``sha256``).
    """

    name: str
    description: str
    kind: str
    seed: int
    materials: dict[str, Material]
    bodies: tuple[Body, ...]
    numerics: Numerics
    run: RunSettings
    monitors: Monitors
    contact: Contact = Contact()
    sections: dict[str, Any] = field(default_factory=dict)
    source: Path | None = field(default=None, compare=False)

    @classmethod
    def from_dict(cls, d: dict, source: str | Path = "<dict>") -> Case:
        """Validate a raw case dict.

        Parameters
        ----------
        d : dict
            As read by ``tomllib`` (not modified).
        source : str or Path
            A Path is the file the dict came from (stored in ``Case.source`` and named in
            errors); a string only labels errors.

        Raises
        ------
        CaseError
            One message naming the source, the key path and what is allowed.
        """
        label = display_path(source) if isinstance(source, Path) else str(source)
        try:
            case = read_case(d)
        except Invalid as err:
            raise CaseError(label, err.detail, err.keys) from None
        return dataclasses.replace(case, source=source if isinstance(source, Path) else None)

    def to_dict(self) -> dict:
        """The resolved case as plain JSON types, every default filled in.

        Keys the kind refuses (``bodies`` of a laboratory kind) are left out, so the dict
        reads back to an equal case.
        """
        d = _plain({f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                    if f.name not in ("sections", "source")})
        if self.contact.is_default:  # linear cases keep their dict (and hash) without [contact]
            del d["contact"]
        d.update(_plain(self.sections))
        _drop_refused(d, case_table(self.kind))
        return d

    def sha256(self) -> str:
        """SHA-256 of the canonical JSON (sorted keys, no whitespace) of :meth:`to_dict`."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    @property
    def sample(self) -> Any:
        """The ``[sample]`` section (``Sample``) of a laboratory kind; None for other kinds."""
        return self.sections.get("sample")

    @property
    def stages(self) -> tuple:
        """The ``[[stages]]`` (tuple of ``Stage``) of a laboratory kind; ``()`` for others."""
        return self.sections.get("stages", ())

    @property
    def body_count(self) -> int:
        """Number of bodies the engines simulate: the listed ones, or for a laboratory kind
        the sample's spheres plus its 6 walls."""
        sample = self.sample
        return len(self.bodies) + (sample.count + 6 if sample is not None else 0)

    @property
    def records_bodies(self) -> bool:
        """``run.record_bodies`` resolved: "auto" means at most 100 bodies (:attr:`body_count`)."""
        return records_bodies(self.run.record_bodies, self.body_count)


def _drop_refused(d: dict, table: Table) -> None:
    """Remove from ``d`` (in place) the keys that are :class:`Refused` in ``table``, at any
    depth of nested tables."""
    for entry in table.entries:
        if entry.name not in d:
            continue
        if isinstance(entry, Refused):
            del d[entry.name]
        elif isinstance(entry, Table) and isinstance(d[entry.name], dict):
            _drop_refused(d[entry.name], entry)



NAME_REGEX = r"^[a-z0-9][a-z0-9._-]{0,63}$"

KIND_KEY = Key("kind", STRING, check=Choice(kind_names, verb="is not a known kind"),
               doc="Kind of case: selects extra sections and rules (see Kinds).")

_CORE_ENTRIES = (
    Key("name", STRING, check=Pattern(NAME_REGEX, "lower-case letters, digits, '.', '_', '-', "
                                                  "starting with a letter or digit, at most 64 "
                                                  "characters"),
        doc="Case name; it becomes a directory name."),
    Key("description", STRING, default="", doc="Free text (any characters)."),
    KIND_KEY,
    Key("seed", INT, default=0, check=Interval(0), doc="Random seed for anything random."),
    TableMap("materials", MATERIAL, title="[materials.NAME]",
             name_check=Pattern(r"^[A-Za-z_][A-Za-z0-9_-]*$",
                                "a letter or '_', then letters, digits, '_' or '-'")),
    TableList("bodies", BODY, title="[[bodies]]"),
    NUMERICS,
    RUN,
    MONITORS,
    CONTACT,
)
assert tuple(e.name for e in _CORE_ENTRIES) == CORE_KEYS


def case_table(kind: str | None) -> Table:
    """The root schema of a case of ``kind`` (core entries plus the kind's sections).

    ``kind=None`` (or an unregistered name) gives the core entries only. Core entries the kind
    replaces (``Kind.replaces``) are swapped for its own, in place.
    """
    known = kind in kind_names()
    sections = get_kind(kind).sections if known else ()
    replaced = {r.name: r for r in get_kind(kind).replaces} if known else {}
    core = tuple(replaced.get(e.name, e) for e in _CORE_ENTRIES)
    return Table("", title="(top level)", entries=core + tuple(sections),
                 build=lambda values, path: _build_case(values, sections))


def _build_case(v: dict, sections: tuple[Table, ...]) -> Case:
    """Cross-section rules: material references, then the kind's own checks."""
    for i, body in enumerate(v["bodies"]):
        if body.material not in v["materials"]:
            where = join(index("bodies", i), "material")
            raise Invalid(f"{where} = {show(body.material)} names no material "
                          f"(allowed: {', '.join(v['materials'])})", where)
    _check_moment_blocks(v["materials"])
    _check_contact_materials(v["contact"], v["materials"])
    if v["contact"].model != "linear" and v["kind"] not in NONLINEAR_LAW_KINDS:
        raise Invalid(f'contact.model = "{v["contact"].model}" is not allowed for kind "{v["kind"]}" '
                      f'(allowed: kinds {", ".join(NONLINEAR_LAW_KINDS)}; the shear box runs the linear law)',
                      "contact.model", "kind")
    names = [s.name for s in sections]
    case = Case(**{k: v[k] for k in CORE_KEYS}, sections={n: v[n] for n in names})
    for check in get_kind(case.kind).checks:
        check(case)
    return case


def _check_moment_blocks(materials: dict) -> None:
    """One rolling form and one cohesion ``set_on`` per case (YADE sets them on the law / Ip2)."""
    for block, key in (("rolling", "form"), ("cohesion", "set_on")):
        given = {name: getattr(getattr(m, block), key) for name, m in materials.items()
                 if getattr(m, block) is not None}
        if len(set(given.values())) > 1:
            paths = [f"materials.{name}.{block}.{key}" for name in given]
            listing = ", ".join(f"{p} = {show(val)}" for p, val in zip(paths, given.values()))
            raise Invalid(f"{listing} differ (allowed: one {block}.{key} for the whole case)", *paths)


#: the kinds that may run a contact law other than the linear one
NONLINEAR_LAW_KINDS = ("dynamics", "triaxial", "biaxial")

#: material keys of each contact model: (required, refused)
_MODEL_MATERIAL_KEYS = {"linear": ("stiffness_ratio", "poisson"), "hertz_mindlin": ("poisson", "stiffness_ratio")}


def _check_contact_materials(contact: Contact, materials: dict) -> None:
    """Each material gives the key its contact law needs and not the other law's; the Hertz–Mindlin
    law has no rolling or cohesion block (YADE's MindlinPhys has its own moment options)."""
    needed, refused = _MODEL_MATERIAL_KEYS[contact.model]
    law = f'contact.model = "{contact.model}"'
    for name, m in materials.items():
        where = f"materials.{name}"
        if getattr(m, refused) is not None:
            raise Invalid(f"{where}.{refused} is not allowed with {law} (it needs {needed}: "
                          f"allowed {MATERIAL.entry(needed).allowed()})", f"{where}.{refused}")
        if getattr(m, needed) is None:
            raise Invalid(f"missing required key {where}.{needed} (required by {law}; allowed "
                          f"{MATERIAL.entry(needed).allowed()})", f"{where}.{needed}")
        if contact.model != "linear":
            for block in ("rolling", "cohesion"):
                if getattr(m, block) is not None:
                    raise Invalid(f"{where}.{block} is not allowed with {law} (contact moments and "
                                  f"cohesion are linear-law blocks)", f"{where}.{block}")


def read_case(raw: Any) -> Case:
    """Validate a raw case dict (raises :class:`~demval.case.errors.Invalid`)."""
    if not isinstance(raw, dict):
        raise Invalid(f"a case must be a table of keys, got {show(raw)}")
    if "kind" not in raw:
        raise KIND_KEY.missing("kind")
    kind = KIND_KEY.read(raw["kind"], "kind")
    return case_table(kind).read(raw, "")
