"""What a run was made on: library versions, the CPU and the SIMD paths NumPy dispatches to.

Recorded in every regression baseline (:mod:`validation.baseline`) so that a drift can be told
apart: the same inputs with other results is a change of physics; other inputs (a different NumPy,
a CPU without AVX-512) explain round-off differences. NumPy picks its kernels at import time from
the CPU features it finds (``numpy._core._multiarray_umath.__cpu_features__``): on a CPU with
AVX-512 its transcendental functions (``exp``, ``log``, ``power``, ``arccos``, ...) come from
SVML and differ from the AVX2 and baseline kernels in the last bits. ``NPY_DISABLE_CPU_FEATURES``
(e.g. ``X86_V4``) turns such paths off, which is how the tests stand in for another CPU.
"""
from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import shutil

from demval.engines import yade_version as ask

#: packages whose version decides what the engines compute
PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "h5py", "pandas")
#: CPU flags (Linux ``/proc/cpuinfo`` names) that decide which SIMD kernels NumPy and Numba use
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl", "avx512cd")


def cpu_model() -> str:
    """The CPU's model name (Linux), else what :mod:`platform` says."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_flags() -> list[str]:
    """The :data:`SIMD_FLAGS` this CPU has (empty where /proc/cpuinfo is not there)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), [])
    except OSError:
        flags = []
    return [f for f in SIMD_FLAGS if f in flags]


def numpy_simd() -> list[str]:
    """The dispatch targets NumPy runs on this machine (after ``NPY_DISABLE_CPU_FEATURES``)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # NumPy < 2
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    return [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]


def widest_simd_off() -> str:
    """The ``NPY_DISABLE_CPU_FEATURES`` value that switches off the widest SIMD level NumPy uses
    here (x86-64-v4, i.e. AVX-512 with its extensions, else x86-64-v3, i.e. AVX2), or "" when it
    runs on neither."""
    simd = numpy_simd()
    if "X86_V4" in simd:
        return " ".join([f for f in simd if f.startswith("AVX512_")] + ["X86_V4"])
    return "X86_V3" if "X86_V3" in simd else ""


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "missing"


@functools.cache
def yade_version() -> str:
    """The installed YADE's version, or ``missing``."""
    if not shutil.which("yade"):
        return "missing"

    try:
        return ask()
    except Exception as exc:  # noqa: BLE001 - a broken yade is recorded, not raised
        return f"unknown ({type(exc).__name__})"


def describe(yade: bool = True) -> dict:
    """{python, numpy, ..., yade, cpu, cpu_flags, numpy_simd, npy_disable_cpu_features}."""
    out = {"python": platform.python_version(), **{p: _version(p) for p in PACKAGES}}
    if yade:
        out["yade"] = yade_version()
    out.update(cpu=cpu_model(), cpu_flags=cpu_flags(), numpy_simd=numpy_simd(),
               npy_disable_cpu_features=os.environ.get("NPY_DISABLE_CPU_FEATURES", ""))
    return out


def differences(then: dict, now: dict) -> list[tuple[str, object, object]]:
    """(key, then, now) for every key of ``then`` whose value differs now."""
    return [(k, v, now.get(k)) for k, v in then.items() if now.get(k) != v]
