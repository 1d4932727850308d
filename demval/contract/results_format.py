"""The results file's format (docs/results.md): its name, statuses and root attributes."""
from __future__ import annotations

FORMAT = "demval-results/1"
STATUSES = ("ok", "unstable", "timeout", "failed")
#: endings that are whole results: the run went to its end or a monitor stopped it (a rerun
#: reproduces both); ``timeout`` and ``failed`` are runs cut short
COMPLETE_STATUSES = ("ok", "unstable")
REQUIRED_ATTRS = ("engine", "engine_version", "case_name", "case_sha256", "seed", "dt", "steps", "wall_time_s",
                  "status", "message")


def root_attrs(case, *, engine: str, engine_version: str, dt: float, steps: int, wall_time_s: float,
               status: str, message: str, **extra) -> dict:
    """The root attributes of a results file of ``case`` (:data:`REQUIRED_ATTRS`, then ``extra``)."""
    return dict(
        engine=engine, engine_version=engine_version, case_name=case.name, case_sha256=case.sha256(),
        seed=case.seed, dt=dt, steps=steps, wall_time_s=wall_time_s, status=status, message=message, **extra,
    )
