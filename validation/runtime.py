"""The report's run-time table: process CPU per case, refdem beside YADE, like for like.

A case's runs are its tasks (validation/runner.py): per seed, a preparation (refdem only, the
packing both engines load), a refdem run and a YADE run; an ensemble adds YADE-only seeds (the
noise floor). The ratio compares the same work: the refdem and YADE runs of the seeds that ran
on both engines, neither from the cache nor failed. YADE's CPU includes its start-up (≈ 1 s per
process); the preparation is shown apart, and beside the ratio as (refdem + preparation) / YADE.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class CaseRunTime:
    """CPU seconds of one case's runs; ``seeds``: the seeds compared (both engines ran them)."""

    case: str
    seeds: int
    prepare_cpu_s: float
    ref_cpu_s: float
    yade_cpu_s: float
    other_cpu_s: float  # runs outside the comparison: YADE-only seeds, cached or failed runs

    @property
    def ratio(self) -> float | None:
        """refdem / YADE CPU of the compared seeds (None when no seed ran on both)."""
        return self.ref_cpu_s / self.yade_cpu_s if self.seeds and self.yade_cpu_s > 0 else None

    @property
    def ratio_with_preparation(self) -> float | None:
        return (self.ref_cpu_s + self.prepare_cpu_s) / self.yade_cpu_s if self.seeds and self.yade_cpu_s > 0 else None

    def to_dict(self) -> dict:
        return {**asdict(self), "ratio": self.ratio, "ratio_with_preparation": self.ratio_with_preparation}


def case_run_times(done) -> list[CaseRunTime]:
    """``done``: {Task: Outcome} of a report; -> one entry per case (the task's root folder), in
    the order the cases first appear, and a last entry ``all`` summing them."""
    runs = defaultdict(dict)  # case -> seed -> engine -> Outcome
    for task, outcome in done.items():
        runs[Path(task.root).name].setdefault(task.seed, {})[task.engine] = outcome
    rows = [_case_row(case, by_seed) for case, by_seed in runs.items()]
    if not rows:
        return rows
    total = CaseRunTime("all", sum(r.seeds for r in rows), *(sum(getattr(r, f) for r in rows) for f in
                                                            ("prepare_cpu_s", "ref_cpu_s", "yade_cpu_s", "other_cpu_s")))
    return rows + [total]


def _case_row(case: str, by_seed: dict) -> CaseRunTime:
    seeds, prepare, ref, yade, other = 0, 0.0, 0.0, 0.0, 0.0
    for engines in by_seed.values():
        compared = all(e in engines and _counts(engines[e]) for e in ("ref", "yade"))
        if compared:
            seeds += 1
            ref += engines["ref"].cpu_s
            yade += engines["yade"].cpu_s
            prepare += engines["prepare"].cpu_s if "prepare" in engines else 0.0
        else:
            other += sum(o.cpu_s for o in engines.values())
    return CaseRunTime(case, seeds, prepare, ref, yade, other)


def _counts(outcome) -> bool:
    return not outcome.cached and outcome.error is None


def table_rows(times: list[dict]) -> list[tuple[str, ...]]:
    """Rows of the report's table from :meth:`CaseRunTime.to_dict` entries: case, seeds,
    preparation, refdem, YADE, the two ratios, other runs."""
    def ratio(x):
        return "–" if x is None else f"{x:.2f}"
    return [(t["case"], str(t["seeds"]), f"{t['prepare_cpu_s']:.1f}", f"{t['ref_cpu_s']:.1f}", f"{t['yade_cpu_s']:.1f}",
             ratio(t["ratio"]), ratio(t["ratio_with_preparation"]), f"{t['other_cpu_s']:.1f}") for t in times]


TABLE_HEAD = ("case", "seeds on both", "preparation CPU [s]", "refdem CPU [s]", "YADE CPU [s]", "refdem / YADE",
              "(refdem + preparation) / YADE", "other runs CPU [s]")
CAPTION = ("Process CPU per case (validation/runtime.py): refdem and YADE runs of the seeds both engines ran, "
           "neither cached nor failed; YADE's includes its start-up. The preparation (refdem only) makes the "
           "packing both load. Other runs: YADE-only noise seeds, cached or failed runs.")
