"""The small report that tests/test_report*.py and tests/test_html_report.py read, built once per
test session: elementary cases, and laboratory tests cut down to a few dozen spheres and 1 % strain
(one of them as an ensemble of two packings, so that bands and ensemble rows are exercised)."""
from __future__ import annotations

import functools
import tempfile
from pathlib import Path

from demval.case import list_bundled_cases
from validation.report import CasePlan, build_report

# the tiny windows keep the packings their planted-bug tolerances were measured on (the compaction at
# numerics.dt_factor, as before the bundled cases took dt_factor = 1: tests/test_report_planted.py's
# ks x 1.1 acts through the contacts made during loading, fewer from those packings)
TINY_TRIAXIAL = ("sample.count=60", "sample.box=[0.06, 0.06, 0.06]", "stages[0].dt_factor=0.5",
                 "stages[1].y.strain_rate=0.5", "stages[1].stop.axial_strain=0.01")
TINY_BIAXIAL = ("sample.count=60", "sample.box=[0.06, 0.06]", "stages[0].dt_factor=0.5",
                "stages[1].y.strain_rate=0.5", "stages[1].stop.axial_strain=0.01")
TINY_SHEAR = ("sample.count=80", "stages[2].stop.shear_strain=0.01")


def small_plan() -> list[CasePlan]:
    plan = [CasePlan("impact-damped"), CasePlan("oblique-box-sliding"), CasePlan("incline-sliding"),
            CasePlan("triaxial-small", TINY_TRIAXIAL, seeds=2, label="triaxial-tiny"),
            CasePlan("biaxial-small", TINY_BIAXIAL, label="biaxial-tiny")]
    if "shear-small" in list_bundled_cases():
        plan.append(CasePlan("shear-small", TINY_SHEAR, label="shear-tiny"))
    return plan


@functools.cache
def small_report() -> Path:
    """Directory of the report (index.html, report.md, report.json, runs/, img/, vtk/)."""
    out = Path(tempfile.mkdtemp(prefix="demval-report-"))
    write_extras(out)
    build_report(out, small_plan(), jobs=2, progress=False)
    return out


def write_extras(out: Path) -> None:
    """A bench page and plot as ``demval bench`` leaves them, for the report to link."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "bench").mkdir(parents=True, exist_ok=True)
    (out / "bench" / "bench.md").write_text("# bench\n\n| N | ratio |\n|---|---|\n| 1000 | 1.0 |\n")
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([1, 2], [1, 2])
    fig.savefig(out / "bench" / "throughput.png")
    plt.close(fig)
