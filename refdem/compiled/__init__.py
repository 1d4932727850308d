"""Compiled forms of refdem's hottest pass (Numba), bit-identical to the NumPy reference.

The NumPy functors in :mod:`refdem.geometry`, :mod:`refdem.physics` and :mod:`refdem.laws` are
the reference: readable, one array operation per formula. :class:`SphereContactPass` does the
same arithmetic, term by term and in the same order, in one loop over the sphere–sphere pairs.
Why a compiled pass at all is measured in docs/performance.md: at N = 4000 the NumPy step is
bound by the memory traffic of its ≈ 50 per-contact temporaries, not by its operation count.

Numba is optional: :func:`available` says whether it imports; without it refdem runs the NumPy
path, with the same results. ``REFDEM_KERNELS=numpy`` in the environment forces that path.
"""
from __future__ import annotations

import importlib
import os

#: the kernel choices of :func:`refdem.engines.build_pipeline`
KERNEL_CHOICES = ("auto", "numpy", "compiled")


def available() -> bool:
    """True when Numba imports (the compiled pass can be used)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def use_compiled(choice: str = "auto") -> bool:
    """Whether a pipeline built with ``kernels=choice`` runs the compiled pass.

    ``auto``: when Numba is there, unless ``REFDEM_KERNELS=numpy``; ``compiled``: always (an
    ImportError names the missing package); ``numpy``: never.
    """
    if choice not in KERNEL_CHOICES:
        raise ValueError(f"kernels={choice!r}: allowed {', '.join(KERNEL_CHOICES)}")
    if choice == "numpy":
        return False
    if choice == "compiled":
        if not available():
            raise ImportError("kernels='compiled' needs the numba package (pip install numba)")
        return True
    env = os.environ.get("REFDEM_KERNELS", "auto")
    if env not in KERNEL_CHOICES:
        raise ValueError(f"REFDEM_KERNELS={env!r}: allowed {', '.join(KERNEL_CHOICES)}")
    if env != "auto":
        return use_compiled(env)
    return available()


def threads() -> int:
    """Threads of the compiled loops: ``REFDEM_THREADS`` in the environment, default 1 (the
    one-thread loops). With 2 or more, the linear contact pass and Newton's update run their
    parallel forms (:mod:`refdem.compiled.sphere_contacts`, :mod:`refdem.compiled.newton`), which
    give the same bits: each body's sums are gathered in the one-thread loop's contact order."""
    raw = os.environ.get("REFDEM_THREADS", "1")
    count = int(raw) if raw.strip().isdigit() else 0
    if count < 1:
        raise ValueError(f"REFDEM_THREADS={raw!r}: allowed a whole number >= 1 (1: one thread)")
    if count > 1:
        import numba

        if count > numba.config.NUMBA_NUM_THREADS:
            raise ValueError(f"REFDEM_THREADS={raw!r}: allowed 1 to {numba.config.NUMBA_NUM_THREADS} "
                             "(the threads Numba starts, NUMBA_NUM_THREADS)")
        use_threads(count)
    return count


_threads_set = None  # the count last given to numba.set_num_threads by use_threads
_modules: dict = {}  # name -> refdem.compiled.<name>, once imported by module()


def module(name: str):
    """``refdem.compiled.<name>``, imported at the first call (it needs Numba), then looked up: what
    the engines call every step, without an import statement's cost (and without keeping a module
    on an engine, which would make the engines impossible to deep-copy)."""
    found = _modules.get(name)
    if found is None:
        found = _modules[name] = importlib.import_module(f"refdem.compiled.{name}")
    return found


def use_threads(count: int) -> None:
    """``numba.set_num_threads(count)``, called only when the count differs from the last one set
    here (a call costs a few µs, and the contact passes ask for their count at every step)."""
    global _threads_set
    if count != _threads_set:
        import numba

        numba.set_num_threads(count)
        _threads_set = count
