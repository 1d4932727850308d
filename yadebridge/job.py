"""Job files for the YADE runner and the runner's outputs, on our side of the bridge.

The job schema (format ``demval-yade-job/1``) has its single home in
:func:`yadebridge.runner.schema.validate_job`, the consumer inside YADE; this module re-exports the
constants and adds what our side needs:

* :func:`write_job` — validate and write a job atomically (``allow_nan=False``: JSON has no NaN),
* :func:`read_records`, :func:`read_json` — the runner's ``records.npz`` / ``*.json`` into NumPy,
* :func:`restart_job` — a job that continues from a ``final_state.json``.

A laboratory job is an ordinary job plus the key ``lab`` (kind, walls, thickness,
stress_update_every, stages; see :mod:`yadebridge.runner.tsc`, "Laboratory runs"); its records add
the series :data:`LAB_SERIES_KEYS` and :data:`LAB_DIAGNOSTIC_KEYS`, its summary a ``lab`` entry
with the stages as run.

Example::

    job = {...}                                   # see tests/yadebridge/conftest.py
    write_job(job, workdir / "job.json")
    run = run_yade_job(workdir / "job.json", workdir, timeout_s=60)   # yadebridge.process
    run.records["pos"].shape                      # (records, bodies, 3)
"""

from __future__ import annotations

import copy
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .runner.files import umask_mode
from .runner.formats import (BODY_KEYS, EXIT_BAD_JOB, FINAL_STATE_FILE, FINAL_STATE_FORMAT,
                             JOB_FORMAT, PROGRESS_TAG, RECORDS_FILE, SERIES_KEYS, SUMMARY_FILE,
                             SUMMARY_FORMAT, YADE_ENERGY_PREFIX, JobError)
from .runner.lab_schema import (LAB_DIAGNOSTIC_KEYS, LAB_KINDS, LAB_SERIES_KEYS, LAB_WALLS,
                                STOP_REASONS)
from .runner.schema import validate_job

__all__ = [
    "JOB_FORMAT", "SUMMARY_FORMAT", "FINAL_STATE_FORMAT", "RECORDS_FILE", "FINAL_STATE_FILE",
    "SUMMARY_FILE", "PROGRESS_TAG", "SERIES_KEYS", "BODY_KEYS", "YADE_ENERGY_PREFIX",
    "LAB_KINDS", "LAB_WALLS", "LAB_SERIES_KEYS", "LAB_DIAGNOSTIC_KEYS", "STOP_REASONS",
    "EXIT_BAD_JOB", "JobError", "validate_job", "write_job", "read_job", "read_records",
    "read_json", "restart_job",
]


def write_job(job: dict, path) -> Path:
    """Validate ``job`` and write it as JSON to ``path`` atomically (temp file + os.replace).

    Raises :class:`JobError` for a job that violates the schema and ``ValueError`` for NaN or
    infinite numbers. Returns the path written.
    """
    path = Path(path)
    validate_job(job, source=str(path))
    text = json.dumps(job, indent=1, allow_nan=False)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    os.fchmod(fd, umask_mode())
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def read_job(path) -> dict:
    """Read and validate a job file (raises :class:`JobError`)."""
    with open(path, "r", encoding="utf-8") as fh:
        return validate_job(json.load(fh), source=str(path))


def read_records(path) -> dict[str, np.ndarray]:
    """Load ``records.npz`` (a file, or a directory holding it) into a dict of arrays.

    Series have shape (R,), body arrays (R, N, 3) and ``orientation`` (R, N, 4) w, x, y, z.
    Returns an empty dict if the file does not exist or cannot be read (e.g. a run killed before
    its first flush).
    """
    path = Path(path)
    if path.is_dir():
        path = path / RECORDS_FILE
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError):
        return {}


def read_json(path) -> dict | None:
    """Load a JSON output file of the runner, or None if it is absent or unreadable."""
    try:
        with open(path, "r", encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def restart_job(job: dict, final_state: dict, *, steps: int | None = None,
                duration: float | None = None, output_dir=None) -> dict:
    """A job that continues ``job`` from ``final_state`` (the runner's ``final_state.json``).

    Bodies take the final positions, velocities, orientations, sphere radii (a growth stage
    changes them) and, for boxes, the angular momentum that YADE's aspherical integrator
    advances; ``contacts`` become the final contacts (normal, shear force, kn, ks, tanφ) and
    ``numerics.dt`` the final dt. A material whose friction angle was changed during the run
    (a laboratory stage's ``friction_deg``) takes the final angle. Exactly one of ``steps`` /
    ``duration`` sets the length of the continuation; a laboratory job keeps its ``lab`` (edit
    its stages for the continuation) and takes ``steps`` as a cap, ``duration`` must then be
    None. With a fixed time step the continuation reproduces the uninterrupted run (see
    :mod:`yadebridge.runner.scene` for what is not carried over: YADE's energy accumulators, the
    time-stepper's growth memory and, in laboratory runs, the TSC's memory).
    """
    lab = job.get("lab") is not None
    if (not lab and (steps is None) == (duration is None)) or (lab and duration is not None):
        raise ValueError("restart_job: give exactly one of steps / duration "
                         "(a laboratory job: at most a steps cap)")
    new = copy.deepcopy(job)
    if len(final_state["bodies"]) != len(job["bodies"]):
        raise ValueError("restart_job: final state has %d bodies, the job %d"
                         % (len(final_state["bodies"]), len(job["bodies"])))
    for b, fb in zip(new["bodies"], final_state["bodies"]):
        b["center"] = list(fb["pos"])
        b["velocity"] = list(fb["vel"])
        b["angular_velocity"] = list(fb["angvel"])
        b["orientation"] = list(fb["orientation"])
        if b["shape"] == "box" and fb.get("angular_momentum") is not None:
            b["angular_momentum"] = list(fb["angular_momentum"])    # exact for free boxes
        if b["shape"] == "sphere" and fb.get("radius") is not None:
            b["radius"] = fb["radius"]
    new["contacts"] = [{k: c[k] for k in ("id1", "id2", "normal", "shear_force", "kn", "ks",
                                          "tan_phi")} for c in final_state["contacts"]]
    for m, fm in zip(new["materials"], final_state.get("materials", ())):
        phi = fm.get("friction_rad")
        # only a changed angle is rewritten: degrees -> radians need not round-trip exactly
        if phi is not None and phi != math.radians(m["friction_deg"]):
            m["friction_deg"] = math.degrees(phi)
    new["numerics"]["dt"] = final_state["dt"]
    new["run"]["steps"] = steps
    new["run"]["duration"] = duration
    if output_dir is not None:
        new["output_dir"] = str(output_dir)
    return new
