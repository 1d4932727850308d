"""The results file both engines write (HDF5, SI units; layout in docs/results.md).

    /                attrs: engine, engine_version, case_name, case_sha256, seed, dt, steps,
                            wall_time_s, status (ok | unstable | timeout | failed), message, format
    /series/<name>   1-D, one row per record (time, step, kinetic_energy, ...)
    /bodies/<name>   records x bodies x 3 (pos, vel, angvel, force, torque), x 4 (orientation),
                     and radius (bodies,) — present when bodies were recorded
    /final/<name>    the state to restart from: bodies (pos, radius, half_size, vel, angvel,
                     orientation, ...) and contacts/<field> (id1, id2, normal, shear_force, ...)

Files are written to a temporary name in the same directory and renamed when complete, so an
interrupted run never leaves a file that looks finished.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

FORMAT = "demval-results/1"
STATUSES = ("ok", "unstable", "timeout", "failed")
REQUIRED_ATTRS = ("engine", "engine_version", "case_name", "case_sha256", "seed", "dt", "steps", "wall_time_s", "status", "message")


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


def write_results(path, attrs: dict, series: dict, bodies: dict | None = None, final: dict | None = None) -> Path:
    """Write a results file atomically; returns its path.

    ``series`` values must be 1-D of equal length; ``status`` must be one of ``STATUSES``.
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
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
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


def read_results(path) -> Results:
    """Read a results file written by either engine."""
    path = Path(path)
    with h5py.File(path, "r") as f:
        attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
        series = pd.DataFrame(_read_group(f["series"]))
        bodies = _read_group(f["bodies"]) if "bodies" in f else {}
        final = _read_group(f["final"]) if "final" in f else {}
    return Results(attrs=attrs, series=series, bodies=bodies, final=final, path=path)
