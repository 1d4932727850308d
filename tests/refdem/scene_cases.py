"""Small dynamics cases built in code (dicts validated by the case schema), run on refdem."""
from __future__ import annotations

from demval.case import Case
from demval.resolve import resolve
from demval.results import read_results
from refdem.run import run_resolved


def material(young=1e8, ratio=0.25, friction=0.0, density=2500.0) -> dict:
    return dict(young=young, stiffness_ratio=ratio, friction_deg=friction, density=density)


def sphere(center, radius, velocity=(0.0, 0.0, 0.0), mat="m", **extra) -> dict:
    return dict(shape="sphere", center=list(center), radius=radius, velocity=list(velocity), material=mat, **extra)


def box(center, half_size, mat="m", **extra) -> dict:
    return dict(shape="box", center=list(center), half_size=list(half_size), material=mat, fixed=True, **extra)


def case_dict(bodies, *, materials=None, numerics=None, run=None, monitors=None, name="scene") -> dict:
    d = dict(name=name, kind="dynamics", materials=materials or {"m": material()}, bodies=list(bodies),
             numerics={"dt_factor": 0.1, "damping": 0.0, **(numerics or {})},
             run={"steps": 200, "record_every": 1, **(run or {})})
    if "dt" in d["numerics"]:
        d["numerics"].pop("dt_factor")
    if "duration" in d["run"]:
        d["run"].pop("steps")
    if monitors:
        d["monitors"] = monitors
    return d


def run_case(tmp_path, d: dict, label: str = "run"):
    """(case, results) of a case dict run on refdem."""
    case = Case.from_dict(d, label)
    path = run_resolved(resolve(case), tmp_path / f"{label}.h5", progress=False)
    return case, read_results(path)
