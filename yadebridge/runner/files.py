"""Atomic output: every file is written to a temporary name and moved into place with
``os.replace``, so readers never see half a file."""

import json
import math
import os
import tempfile

import numpy as np


def umask_mode():
    """The mode the user's umask gives a new file (mkstemp's own is 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _atomic_write(path, write):
    """Write via ``write(fileobj)`` to a temporary file next to ``path``, then os.replace it
    (with the umask's mode, like any other file the user creates)."""
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=d)
    os.fchmod(fd, umask_mode())
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path, obj):
    """Atomically write ``obj`` as JSON (NaN/inf written as null-free JSON is not allowed)."""
    data = json.dumps(obj, indent=1, allow_nan=False).encode("utf-8")
    _atomic_write(path, lambda fh: fh.write(data))


def save_npz_atomic(path, arrays):
    """Atomically write a dict of arrays as an uncompressed .npz file."""
    _atomic_write(path, lambda fh: np.savez(fh, **arrays))


def _json_float(x):
    """Float for JSON; non-finite values become None (JSON has no NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _json_list(a):
    return [_json_float(x) for x in a]
