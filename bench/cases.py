"""The scenes of ``demval bench`` and the environment of its child processes."""
from __future__ import annotations

import os
from pathlib import Path

from demval.case import load_case

REPO = Path(__file__).resolve().parents[1]
#: the packing of the bench case: compaction stop rule (looser than the bundled case's 0.01: the
#: bench needs a dense, jammed sample, not a fully relaxed one) and its step cap
PREP_UNBALANCED = 0.05
PREP_MAX_STEPS = 20000
#: the bundled case of each contact law the bench runs, with its sphere count and box side [m]
#: (``moment``: the cohesion-moment law with rolling resistance, incremental form)
LAW_CASES = {"linear": ("triaxial-dense", 300, 0.1), "hertz_mindlin": ("triaxial-hertz", 200, 0.08),
             "moment": ("triaxial-rolling", 200, 0.08)}


def bench_case(n: int, law: str = "linear"):
    """The bundled case of ``law`` (:data:`LAW_CASES`: ``triaxial-dense`` for the linear law,
    ``triaxial-hertz`` for Hertz–Mindlin, ``triaxial-rolling`` for the moment law) with ``n`` spheres, its box side grown as
    (n/count)^(1/3) (0.1 m (n/300)^(1/3) for ``triaxial-dense``)."""
    if n < 10:
        raise ValueError(f"demval bench: sizes must be >= 10 spheres, got {n}")
    name, count, box = LAW_CASES[law]
    side = box * (n / count) ** (1.0 / 3.0)
    return load_case(name, [
        f"sample.count={n}", f"sample.box=[{side},{side},{side}]",
        f"stages.0.stop.unbalanced={PREP_UNBALANCED}", f"stages.0.stop.max_steps={PREP_MAX_STEPS}",
    ])


def child_env() -> dict:
    """The environment of a bench child process: one thread, unbuffered, this repository first on the path."""
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env
