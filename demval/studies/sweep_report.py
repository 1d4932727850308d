"""Sweeps, the report: the summary table of a sweep (one row per run and engine) and its axes.

The error tables, the Pareto plot and ``sweep.md`` built from it are :mod:`validation.pareto`'s.
"""
from __future__ import annotations

import json
from pathlib import Path

def write_summary(rows: list[dict], out: Path) -> tuple[Path, Path]:
    """``summary.csv`` and ``summary.json`` in ``out``."""
    import pandas as pd

    out = Path(out)
    pd.DataFrame(rows).to_csv(out / "summary.csv", index=False)
    (out / "summary.json").write_text(json.dumps(rows, indent=1))
    return out / "summary.csv", out / "summary.json"


def read_summary(out) -> list[dict]:
    return json.loads((Path(out) / "summary.json").read_text())


def axes_of(row: dict) -> dict:
    """The axis values of a summary row (``axis:`` columns, prefix removed)."""
    return {k[5:]: v for k, v in row.items() if k.startswith("axis:") and v == v}
