"""Calibration, the plan: which parameters, which case overrides, which families and targets.

The contact parameters the calibration fits, the macroscopic metric each is fitted against, the
overrides a parameter point makes to a case (:func:`parameter_overrides`,
:func:`protocol_overrides`), the seed's study families (its Figs. 7-10) and the targets file of a
fit (:func:`read_targets`); :mod:`demval.calibrate` describes the method.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Mapping, Sequence

from demval.case import load_case
from demval.studies.sweep_plan import grid_value, split_values


#: the calibrated contact parameters, in the seed's order
PARAMETERS = ("stiffness_ratio", "young", "friction_deg", "alpha_kr", "eta_roll")


#: the parameters that leave the packing alone: the friction is a loading-stage key, the rolling
#: ones are loading-only overrides (:attr:`demval.sweep.SweepRun.loading_only`)
LOADING_PARAMETERS = ("friction_deg", "alpha_kr", "eta_roll")


#: macroscopic targets -> (metric of validation.metrics, protocol that measures it)
TARGETS = {"poisson": ("poisson", "elastic"), "E": ("E_initial", "elastic"),
           "psi": ("psi", "rupture"), "phi_residual": ("phi_residual", "rupture"),
           "phi_peak": ("phi_peak", "rupture")}


#: metrics kept from each protocol
PROTOCOL_METRICS = {"elastic": ("E_initial", "poisson"),
                    "rupture": ("peak_q", "residual_q", "phi_peak", "phi_residual", "psi", "strain_at_peak",
                                "final_strain_vol", "E_initial", "poisson")}


#: the elastic protocol: a short, slow loading recorded densely
ELASTIC_STRAIN = 0.004


ELASTIC_RATE = 0.1


ELASTIC_RECORD_EVERY = 20


class CalibrationError(ValueError):
    """Bad calibration input, or a simulation that failed (the message names the file / run)."""


def _num(x: float) -> str:
    return repr(float(x))


def _sample_materials(case) -> tuple[str, str | None]:
    sample = getattr(case, "sample", None) or case.sections["sample"]
    return sample.material, getattr(sample, "wall_material", None)


def _loading_stages(case) -> list[int]:
    stages = getattr(case, "stages", None) or case.sections["stages"]
    return [i for i, s in enumerate(stages) if not s.prepare]


def parameter_overrides(case, params: Mapping[str, float]) -> list[str]:
    """The ``--set`` strings of a parameter set on a laboratory case (module table).

    ``young`` is set on the walls' material too (when the walls have their own), so that the
    sample's modulus scales with Kn (E ∝ Kn). Raises :class:`CalibrationError` for an unknown name.
    """
    unknown = [n for n in params if n not in PARAMETERS]
    if unknown:
        raise CalibrationError(f"unknown parameter {unknown[0]!r} (allowed: {', '.join(PARAMETERS)})")
    sand, wall = _sample_materials(case)
    out = []
    for name in sorted(params, key=PARAMETERS.index):  # one order: one run key per parameter set
        value = params[name]
        if name == "young":
            out.append(f"materials.{sand}.young={_num(value)}")
            if wall and wall != sand:
                out.append(f"materials.{wall}.young={_num(value)}")
        elif name == "stiffness_ratio":
            out.append(f"materials.{sand}.stiffness_ratio={_num(value)}")
        elif name == "friction_deg":
            out.extend(f"stages[{i}].friction_deg={_num(value)}" for i in _loading_stages(case))
        elif name in ("alpha_kr", "eta_roll"):
            out.append(f"materials.{sand}.rolling.{name}={_num(value)}")
    return out


def protocol_overrides(case, protocol: str) -> list[str]:
    """``elastic``: the last loading stage shortened and slowed (module docstring); ``rupture``: none."""
    if protocol == "rupture":
        return []
    if protocol != "elastic":
        raise CalibrationError(f"unknown protocol {protocol!r} (allowed: elastic, rupture)")
    i = _loading_stages(case)[-1]
    stage = (getattr(case, "stages", None) or case.sections["stages"])[i]
    out = [f"stages[{i}].stop.axial_strain={_num(ELASTIC_STRAIN)}", f"stages[{i}].record_every={ELASTIC_RECORD_EVERY}"]
    for k, ax in enumerate(stage.axes):
        if ax is not None and ax.kind == "strain_rate":
            out.append(f"stages[{i}].{'xyz'[k]}.strain_rate={_num(math.copysign(ELASTIC_RATE, ax.value or 1.0))}")
    return out


def base_parameters(case) -> dict[str, float]:
    """The case's own values of the :data:`PARAMETERS` (NaN where the case has no rolling block)."""
    sand, _ = _sample_materials(case)
    m = case.materials[sand]
    stages = getattr(case, "stages", None) or case.sections["stages"]
    phi = [stages[i].friction_deg for i in _loading_stages(case) if stages[i].friction_deg is not None]
    roll = m.rolling
    return dict(stiffness_ratio=m.stiffness_ratio, young=m.young, friction_deg=phi[-1] if phi else m.friction_deg,
                alpha_kr=roll.alpha_kr if roll else float("nan"),
                eta_roll=roll.eta_roll if roll and roll.eta_roll is not None else float("nan"))


@dataclass(frozen=True)
class Family:
    """One sensitivity family: ``parameter`` takes ``values`` (the others stay at the base), each
    point measured with ``protocol``; ``metrics`` are the ones plotted, the first the seed's."""

    parameter: str
    values: tuple
    protocol: str
    metrics: tuple
    figure: str


#: the seed's families for the bundled calibration case (``--param NAME=v1,v2`` replaces values)
FAMILIES = {
    "stiffness_ratio": Family("stiffness_ratio", (0.2, 0.5, 1.0), "elastic", ("poisson", "E_initial"), "Fig. 7 left"),
    "young": Family("young", (2.5e7, 5e7, 1e8), "elastic", ("E_initial", "poisson"), "Fig. 7 right"),
    "friction_deg": Family("friction_deg", (15.0, 25.0, 35.0), "rupture", ("phi_peak", "psi", "phi_residual"), "Fig. 8"),
    "alpha_kr": Family("alpha_kr", (0.1, 0.3, 1.0, 3.0), "rupture", ("phi_peak", "phi_residual", "psi", "peak_q"), "Fig. 9"),
    "eta_roll": Family("eta_roll", (0.03, 0.1, 0.3), "rupture", ("phi_peak", "phi_residual", "psi", "peak_q"), "Fig. 10"),
}


def parse_params(specs: Sequence[str]) -> dict[str, tuple]:
    """``["young=2.5e7,5e7"]`` -> ``{"young": (2.5e7, 5e7)}``; raises :class:`CalibrationError`."""
    out = {}
    for spec in specs or ():
        name, sep, values = spec.partition("=")
        name = name.strip()
        if name not in FAMILIES or not sep:
            raise CalibrationError(f"--param {spec!r}: expected NAME=v1,v2,... with NAME one of {', '.join(FAMILIES)}")
        try:
            vals = tuple(float(grid_value(v)) for v in split_values(values))
        except (TypeError, ValueError):
            raise CalibrationError(f"--param {spec!r}: the values must be numbers") from None
        if not vals or any(not (v > 0) for v in vals):
            raise CalibrationError(f"--param {spec!r}: give at least one value, every value > 0")
        out[name] = vals
    return out


def study_families(params: Mapping[str, tuple] | None = None) -> list[Family]:
    """The families to run: all of :data:`FAMILIES`, or only those named, with the values given."""
    if not params:
        return list(FAMILIES.values())
    return [Family(**{**asdict(FAMILIES[n]), "values": tuple(v)}) for n, v in params.items()]


def family_requests(fam: Family, base: Mapping[str, float]) -> list[tuple[dict, str]]:
    """(params, protocol) of each point: the base parameters with ``fam.parameter`` varied."""
    keep = {k: v for k, v in base.items() if math.isfinite(v)}
    return [({**keep, fam.parameter: float(v)}, fam.protocol) for v in fam.values]


@dataclass(frozen=True)
class Target:
    """A macroscopic target: ``value`` ± ``tolerance`` (absolute, in the metric's unit)."""

    name: str
    value: float
    tolerance: float

    def within(self, x: float) -> bool:
        return bool(math.isfinite(x) and abs(x - self.value) <= self.tolerance)


@dataclass(frozen=True)
class Step:
    """One step of the seed's order: ``parameter`` set so that the ensemble mean of ``target``
    matches, searched in ``bounds`` (on a log scale when ``log``); ``rising``: the expected sign of
    the trend (the seed's Fig. 7-10), used to pick the side of the start to bracket."""

    parameter: str
    target: str
    rising: bool
    log: bool


#: the seed's order (Section 5); the young step is the closed-form E ∝ Kn update
STEPS = (Step("stiffness_ratio", "poisson", rising=False, log=True),
         Step("young", "E", rising=True, log=True),
         Step("friction_deg", "psi", rising=True, log=False),
         Step("alpha_kr", "phi_residual", rising=True, log=True),
         Step("eta_roll", "phi_peak", rising=True, log=True))


DEFAULT_BOUNDS = dict(stiffness_ratio=(0.05, 1.5), young=(1e5, 1e12), friction_deg=(5.0, 60.0),
                      alpha_kr=(0.02, 5.0), eta_roll=(0.01, 1.0))


UNITS = dict(E="Pa", poisson="-", psi="deg", phi_residual="deg", phi_peak="deg")


@dataclass
class FitSpec:
    """A targets file, read (:func:`read_targets`)."""

    case: str
    confining_stress: float
    seeds: list
    targets: dict            # name -> Target
    start: dict              # parameter -> value
    bounds: dict             # parameter -> (lo, hi)
    truth: dict              # parameter -> value (optional: the set that produced the targets)
    recovery: dict           # parameter -> allowed relative error of the recovered value
    max_evaluations: int
    source: str


def _case_confinement(case) -> list[float]:
    stages = getattr(case, "stages", None) or case.sections["stages"]
    return [abs(ax.value) for s in stages for ax in s.axes if ax is not None and ax.kind == "stress"]


def read_targets(path) -> FitSpec:
    """Read and check a targets TOML file (format in docs/calibration.md).

    Raises :class:`CalibrationError` naming the file and the field for anything out of place.
    """
    path = Path(path)
    where = str(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"{where}: no such targets file") from None
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{where}: not valid TOML: {exc}") from None
    allowed = {"case", "confining_stress", "seeds", "targets", "start", "bounds", "truth", "recovery", "max_evaluations"}
    extra = sorted(set(doc) - allowed)
    if extra:
        raise CalibrationError(f"{where}: unknown key {extra[0]!r} (allowed: {', '.join(sorted(allowed))})")
    if "case" not in doc:
        raise CalibrationError(f"{where}: 'case' is missing (a bundled case name or a .toml path relative to this file)")
    case = str(doc["case"])
    if case.endswith(".toml") and not Path(case).is_absolute():
        case = str((path.parent / case).resolve())
    loaded = load_case(case)
    sigma = doc.get("confining_stress")
    if not isinstance(sigma, (int, float)) or not sigma > 0:
        raise CalibrationError(f"{where}: confining_stress = {sigma!r}: a stress > 0 [Pa] is required")
    conf = _case_confinement(loaded)
    if not conf or any(abs(c - sigma) > 1e-9 * sigma for c in conf):
        raise CalibrationError(f"{where}: confining_stress = {sigma:g} Pa but the case {loaded.name} confines at "
                               f"{sorted(set(conf))} Pa (allowed: the case's confinement; make a case at {sigma:g} Pa)")
    seeds = doc.get("seeds", [1, 2, 3])
    if not isinstance(seeds, list) or len(seeds) < 2 or not all(isinstance(x, int) and x >= 0 for x in seeds):
        raise CalibrationError(f"{where}: seeds = {seeds!r}: a list of at least two integers >= 0")
    raw = doc.get("targets", {})
    if not isinstance(raw, dict) or not raw:
        raise CalibrationError(f"{where}: [targets] is missing (allowed names: {', '.join(TARGETS)})")
    targets = {}
    for name, t in raw.items():
        f = f"{where}: targets.{name}"
        if name not in TARGETS:
            raise CalibrationError(f"{f}: unknown target (allowed: {', '.join(TARGETS)})")
        if not isinstance(t, dict) or not isinstance(t.get("value"), (int, float)):
            raise CalibrationError(f"{f}: expected {{ value = ..., tolerance = ... }} or rel_tolerance")
        if sum(k in t for k in ("tolerance", "rel_tolerance")) != 1:
            raise CalibrationError(f"{f}: give exactly one of tolerance (absolute) and rel_tolerance")
        tol = float(t["tolerance"]) if "tolerance" in t else float(t["rel_tolerance"]) * abs(float(t["value"]))
        if not tol > 0:
            raise CalibrationError(f"{f}: the tolerance must be > 0")
        targets[name] = Target(name, float(t["value"]), tol)
    base = base_parameters(loaded)
    start = {**base, **{k: float(v) for k, v in doc.get("start", {}).items()}}
    for name, v in start.items():
        if name not in PARAMETERS:
            raise CalibrationError(f"{where}: start.{name}: unknown parameter (allowed: {', '.join(PARAMETERS)})")
    for name in ("alpha_kr", "eta_roll"):
        if not math.isfinite(start[name]) and any(s.parameter == name and s.target in targets for s in STEPS):
            raise CalibrationError(f"{where}: start.{name} is needed (the case {loaded.name} has no rolling block)")
    bounds = dict(DEFAULT_BOUNDS)
    for name, b in doc.get("bounds", {}).items():
        if name not in PARAMETERS or not (isinstance(b, list) and len(b) == 2 and 0 < b[0] < b[1]):
            raise CalibrationError(f"{where}: bounds.{name} = {b!r}: expected [lo, hi] with 0 < lo < hi for one of "
                                   f"{', '.join(PARAMETERS)}")
        bounds[name] = (float(b[0]), float(b[1]))
    for name, v in start.items():
        if math.isfinite(v) and not bounds[name][0] <= v <= bounds[name][1]:
            raise CalibrationError(f"{where}: start.{name} = {v:g} is outside bounds {list(bounds[name])}")
    truth = {k: float(v) for k, v in doc.get("truth", {}).items()}
    recovery = {k: float(v) for k, v in doc.get("recovery", {}).items()}
    n = doc.get("max_evaluations", 6)
    if not isinstance(n, int) or n < 2:
        raise CalibrationError(f"{where}: max_evaluations = {n!r}: an integer >= 2 (per step)")
    return FitSpec(case, float(sigma), list(seeds), targets, start, bounds, truth, recovery, n, where)


def targets_toml(case: str, confining_stress: float, seeds, means: Mapping[str, float],
                 tolerances: Mapping[str, tuple[str, float]], *, start: Mapping[str, float] | None = None,
                 truth: Mapping[str, float] | None = None, recovery: Mapping[str, float] | None = None) -> str:
    """The text of a targets file: ``means`` (target -> value) with ``tolerances`` (target ->
    ("tolerance" | "rel_tolerance", amount)); ``truth`` / ``recovery`` for a recovery test."""
    lines = [f"case = {json.dumps(str(case))}", f"confining_stress = {float(confining_stress)!r}",
             f"seeds = {list(int(s) for s in seeds)}", "", "[targets]"]
    for name, value in means.items():
        kind, amount = tolerances[name]
        lines.append(f"{name} = {{ value = {float(value)!r}, {kind} = {float(amount)!r} }}  # {UNITS[name]}")
    for title, table in (("start", start), ("truth", truth), ("recovery", recovery)):
        if table:
            lines += ["", f"[{title}]"] + [f"{k} = {float(v)!r}" for k, v in table.items()]
    return "\n".join(lines) + "\n"
