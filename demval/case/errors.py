"""Errors raised while reading a case file."""

from __future__ import annotations

from pathlib import Path

__all__ = ["CaseError", "Invalid", "display_path"]


class CaseError(ValueError):
    """A case file (or a ``--set`` override) is not valid.

    The message is one line, ``"<source>: <detail>"``, e.g.
    ``cases/x.toml: numerics.damping = 1.5 is out of range (allowed 0 <= damping < 1)``.

    Attributes
    ----------
    source : str
        Where the case came from: a file name, possibly followed by the overrides that were
        applied (``cases/x.toml (with --set numerics.damping=2)``), or ``"<dict>"``.
    detail : str
        The message without the source.
    keys : tuple of str
        Key paths the error is about (``"numerics.damping"``, ``"bodies[2]"``); used to tell
        which override caused it.
    """

    def __init__(self, source: str, detail: str, keys: tuple[str, ...] = ()):
        super().__init__(f"{source}: {detail}")
        self.source = source
        self.detail = detail
        self.keys = tuple(keys)


class Invalid(Exception):
    """Internal: a validation failure before the source is known.

    Raised by the schema and the case rules with the key paths involved; the reader turns it into
    a :class:`CaseError` that names the file.
    """

    def __init__(self, detail: str, *keys: str):
        super().__init__(detail)
        self.detail = detail
        self.keys = keys


def display_path(path: str | Path) -> str:
    """How a case file is named in messages: relative to the working directory when inside it."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
