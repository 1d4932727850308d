"""The results file both engines write (HDF5, SI units; layout in docs/results.md).

    /                attrs: engine, engine_version, case_name, case_sha256, seed, dt, steps,
                            wall_time_s, status (ok | unstable | timeout | failed), message, format
    /series/<name>   1-D, one row per record (time, step, kinetic_energy, ...)
    /bodies/<name>   records x bodies x 3 (pos, vel, angvel, force, torque), x 4 (orientation),
                     and radius (bodies,) — present when bodies were recorded
    /final/<name>    the state to restart from: bodies (pos, radius, half_size, vel, angvel,
                     orientation, ...) and contacts/<field> (id1, id2, normal, shear_force, ...)

Files are written to a temporary name in the same directory and renamed when complete, so an
interrupted run never leaves a file that looks finished; a run that ends ``failed`` or ``timeout``
never replaces a complete (``ok`` / ``unstable``) file: it lands beside it as
``<stem>.<status>.h5`` (:func:`attempt_path`). :func:`read_results` checks the layout of
docs/results.md and raises :class:`ResultsError` (the path and what is wrong) for anything else.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from demval.contract.fields import BODY_SERIES_WIDTH, FINAL_BODY_SHAPES, REQUIRED_SERIES
from demval.contract.results_format import COMPLETE_STATUSES, FORMAT, REQUIRED_ATTRS, STATUSES  # noqa: F401


class ResultsError(ValueError):
    """A file that is not a readable results file of docs/results.md (the message names the path
    and what is wrong)."""


@dataclass
class Results:
    """A results file in memory: ``attrs`` dict, ``series`` DataFrame, ``bodies`` and ``final`` dicts."""

    attrs: dict
    series: pd.DataFrame
    bodies: dict = field(default_factory=dict)
    final: dict = field(default_factory=dict)
    path: Path | None = None

    @property
    def status(self) -> str:
        return self.attrs["status"]


def _write_group(group: h5py.Group, data: dict) -> None:
    for key, value in data.items():
        if isinstance(value, dict):
            _write_group(group.create_group(key), value)
        else:
            arr = np.asarray(value)
            if arr.dtype.kind in "UO":
                arr = arr.astype("S")
            group.create_dataset(key, data=arr)


def _read_group(group: h5py.Group) -> dict:
    out = {}
    for key, item in group.items():
        if isinstance(item, h5py.Group):
            out[key] = _read_group(item)
        else:
            arr = item[()]
            if isinstance(arr, np.ndarray) and arr.dtype.kind == "S":
                arr = arr.astype(str)
            out[key] = arr
    return out


def _umask_mode() -> int:
    """The mode the user's umask gives a new file (mkstemp's files are 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def temp_beside(path: Path, suffix: str = ".part") -> Path:
    """An empty temporary file beside ``path`` (hidden name ``.<name>.<random><suffix>``), with
    the umask's mode."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.fchmod(fd, _umask_mode())
    os.close(fd)
    return Path(tmp)


def attempt_path(path, status: str) -> Path:
    """Where a run that ended ``status`` goes when a complete file already holds ``path``:
    ``ref.h5`` -> ``ref.failed.h5`` beside it."""
    path = Path(path)
    return path.with_name(f"{path.stem}.{status}{path.suffix}")


def is_complete(path) -> bool:
    """True when ``path`` is a readable results file whose status is one of COMPLETE_STATUSES."""
    try:
        return read_results(path).status in COMPLETE_STATUSES
    except (ResultsError, FileNotFoundError):
        return False


def write_results(path, attrs: dict, series: dict, bodies: dict | None = None, final: dict | None = None) -> Path:
    """Write a results file atomically; returns the path written.

    ``series`` values must be 1-D of equal length; ``status`` must be one of ``STATUSES``. A run
    that did not complete (``failed``, ``timeout``) never replaces a complete file at ``path``: it
    is written to :func:`attempt_path` instead, and that path is returned.
    """
    path = Path(path)
    missing = [k for k in REQUIRED_ATTRS if k not in attrs]
    if missing:
        raise ValueError(f"results attrs missing: {', '.join(missing)}")
    if attrs["status"] not in STATUSES:
        raise ValueError(f"status {attrs['status']!r} not in {STATUSES}")
    lengths = {k: len(np.asarray(v)) for k, v in series.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"series of unequal length: {lengths}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if attrs["status"] not in COMPLETE_STATUSES and is_complete(path):
        path = attempt_path(path, attrs["status"])
    tmp = temp_beside(path)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            for k, v in attrs.items():
                f.attrs[k] = "" if v is None else v
            _write_group(f.create_group("series"), {k: np.asarray(v) for k, v in series.items()})
            if bodies:
                _write_group(f.create_group("bodies"), bodies)
            _write_group(f.create_group("final"), final or {})
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _fail(path, what: str):
    raise ResultsError(f"{path}: {what} (layout: docs/results.md)")


def _check_layout(path: Path, res: Results) -> None:
    """The checks of docs/results.md a reader relies on; raises :class:`ResultsError`."""
    a = res.attrs
    if a.get("format") != FORMAT:
        _fail(path, f"attribute format is {a.get('format')!r}, not {FORMAT!r}: not a demval results file")
    missing = [k for k in REQUIRED_ATTRS if k not in a]
    if missing:
        _fail(path, f"root attributes missing: {', '.join(missing)}")
    if a["status"] not in STATUSES:
        _fail(path, f"status {a['status']!r} is not one of {', '.join(STATUSES)}")
    lost = [k for k in REQUIRED_SERIES if k not in res.series]
    if lost:
        _fail(path, f"series/ lacks {', '.join(lost)}")
    n_rec = len(res.series)
    for name, width in BODY_SERIES_WIDTH.items():
        arr = res.bodies.get(name)
        if arr is not None and (np.ndim(arr) != 3 or np.shape(arr)[0] != n_rec or np.shape(arr)[2] != width):
            _fail(path, f"bodies/{name} has shape {np.shape(arr)}, expected ({n_rec}, bodies, {width})")
    if a["status"] in COMPLETE_STATUSES and "bodies" not in res.final:
        _fail(path, f"a run that ended {a['status']!r} without final/bodies: the file is incomplete")
    fb = res.final.get("bodies")
    if fb is None:
        return
    if not isinstance(fb, dict):
        _fail(path, "final/bodies is not a group")
    lost = [k for k in ("pos", "radius", "half_size", "vel", "angvel", "orientation", "material", "blocked") if k not in fb]
    if lost:
        _fail(path, f"final/bodies lacks {', '.join(lost)}")
    n = len(np.atleast_1d(fb["pos"]))
    for name, tail in FINAL_BODY_SHAPES.items():
        if name in fb and np.shape(fb[name]) != (n, *tail):
            _fail(path, f"final/bodies/{name} has shape {np.shape(fb[name])}, expected {(n, *tail)}")
    material = np.asarray(fb["material"])
    if material.dtype.kind not in "iu" or (n and material.min() < 0):
        _fail(path, "final/bodies/material must hold material indices (integers >= 0)")
    c = res.final.get("contacts") or {}
    if len(c.get("id1", ())):
        for name in ("id1", "id2"):
            ids = np.asarray(c.get(name, ()))
            if ids.dtype.kind not in "iu" or ids.shape != np.shape(c["id1"]) or ids.min() < 0 or ids.max() >= n:
                _fail(path, f"final/contacts/{name} must hold body ids in [0, {n})")


def read_results(path) -> Results:
    """Read and check a results file written by either engine.

    Raises :class:`ResultsError` (path and what is wrong) for a directory, a file that is not HDF5
    (empty, truncated, text), a foreign HDF5 file, or one whose layout breaks docs/results.md;
    ``FileNotFoundError`` when there is no file.
    """
    path = Path(path)
    if path.is_dir():
        _fail(path, "is a directory, not a results file")
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such results file")
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
            if attrs.get("format") != FORMAT:
                _fail(path, f"attribute format is {attrs.get('format')!r}, not {FORMAT!r}: not a demval results file")
            if not isinstance(f.get("series"), h5py.Group):
                _fail(path, "no series/ group")
            raw = _read_group(f["series"])
            bad = {k: np.shape(v) for k, v in raw.items() if np.ndim(v) != 1}
            if bad or len({len(v) for v in raw.values()}) > 1:
                _fail(path, f"series/ must be 1-D of one length, got shapes {({k: np.shape(v) for k, v in raw.items()})}")
            series = pd.DataFrame(raw)
            bodies = _read_group(f["bodies"]) if isinstance(f.get("bodies"), h5py.Group) else {}
            final = _read_group(f["final"]) if isinstance(f.get("final"), h5py.Group) else {}
    except ResultsError:
        raise
    except (OSError, KeyError, ValueError, TypeError, AttributeError, RuntimeError, IndexError, OverflowError) as exc:
        _fail(path, f"cannot be read as HDF5 ({type(exc).__name__}: {exc}); empty, truncated or not a results file")
    res = Results(attrs=attrs, series=series, bodies=bodies, final=final, path=path)
    _check_layout(path, res)
    return res
