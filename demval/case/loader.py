"""Finding and loading case files."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Iterable, Sequence

from .errors import CaseError, display_path
from .model import Case, case_table
from .overrides import Override, OverrideError, apply_overrides, parse_override

__all__ = ["CASES_DIR", "load_case", "find_case", "list_bundled_cases"]

#: The bundled cases: ``<repo>/cases/<name>.toml``.
CASES_DIR = Path(__file__).resolve().parents[2] / "cases"


def list_bundled_cases() -> list[str]:
    """Names of the bundled cases, sorted."""
    return sorted(p.stem for p in CASES_DIR.glob("*.toml"))


def find_case(name_or_path: str | Path) -> Path:
    """The file of a case.

    A :class:`~pathlib.Path`, or a string containing a path separator or ending in ``.toml``, is
    a file path; any other string names a bundled case (``cases/<name>.toml``).

    Raises
    ------
    CaseError
        If the file does not exist; for a bundled name the message lists the bundled cases.
    """
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text or os.sep in text:
        path = Path(name_or_path)
        if not path.is_file():
            raise CaseError(display_path(path), "no such case file")
        return path
    path = CASES_DIR / f"{text}.toml"
    if not path.is_file():
        raise CaseError(text, f"no bundled case {text!r} (bundled: "
                        f"{', '.join(list_bundled_cases()) or 'none'}); to load a file, give a "
                        "path ending in .toml")
    return path


def _read_toml(path: Path, label: str) -> dict:
    try:
        data = path.read_bytes()
        if data.startswith(b"\xef\xbb\xbf"):  # TOML forbids it; tomllib's own message does not say so
            raise CaseError(label, "the file starts with a UTF-8 byte-order mark (BOM): remove the BOM "
                                   "(save it as UTF-8 without BOM)")
        return tomllib.loads(data.decode("utf-8"))
    except OSError as err:
        raise CaseError(label, f"cannot read the file ({err.strerror})") from None
    except UnicodeDecodeError:
        raise CaseError(label, "the file is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as err:
        raise CaseError(label, f"not valid TOML: {err}") from None


def _root_schema(raw: dict):
    kind = raw.get("kind")
    return case_table(kind if isinstance(kind, str) else None)


def _related(a: str, b: str) -> bool:
    """Whether key paths ``a`` and ``b`` are equal or one contains the other."""
    short, long = sorted((a, b), key=len)
    return long == short or long.startswith((short + ".", short + "["))


def _label(label: str, overrides: Sequence[Override], keys: Iterable[str]) -> str:
    """``file (with --set ...)`` naming the overrides related to ``keys`` (all if none is)."""
    keys = tuple(keys)
    blamed = [o for o in overrides if any(_related(o.key, k) for k in keys)] or overrides
    return f"{label} (with {' '.join('--set ' + o.text for o in blamed)})"


def load_case(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Case:
    """Load, override and validate a case.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled case name (``"impact-head-on"``) or a file path (see :func:`find_case`).
    overrides : sequence of str
        ``key.path=value`` strings (the CLI's ``--set``), applied in order to the raw file
        before validation (see :mod:`demval.case.overrides`).

    Returns
    -------
    Case

    Raises
    ------
    CaseError
        One message naming the file, the override(s) involved, the key path and what is
        allowed, e.g. ``cases/x.toml (with --set numerics.damping=2): numerics.damping = 2 is
        out of range (allowed 0 <= damping < 1)``.
    """
    if isinstance(overrides, (str, bytes)):
        raise TypeError("overrides must be a sequence of 'key.path=value' strings, not a string")
    path = find_case(name_or_path)
    label = display_path(path)
    raw = _read_toml(path, label)
    parsed: list[Override] = []
    try:
        for text in overrides:
            parsed.append(parse_override(text))
        raw = apply_overrides(raw, parsed, _root_schema)
    except OverrideError as err:
        raise CaseError(f"{label} (with --set {err.override})", err.detail, err.keys) from None
    try:
        return Case.from_dict(raw, path)
    except CaseError as err:
        if not parsed:
            raise
        raise CaseError(_label(label, parsed, err.keys), err.detail, err.keys) from None
