"""Sweeps, the plan: the grid, its axes (short, derived), the runs it expands to, the bundled grids.

A grid (axis -> values, :func:`parse_grid`) expands to one :class:`SweepRun` per point
(:func:`plan`), each with the case overrides of its axes (:func:`point_overrides`, the derived
axes ``I`` and ``N`` by :func:`derived_overrides`); :mod:`demval.sweep` describes the method.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from demval.case import load_case
from demval.lab import is_lab, packing_key
from demval.sample import field_of

#: the short axis names and the ``--set`` key each stands for
SET_ALIASES = {"dt_factor": "numerics.dt_factor", "damping": "numerics.damping", "skin": "numerics.skin",
               "seed": "seed"}
#: derived axes (see the module docstring)
DERIVED = ("I", "N")
AXES = (*SET_ALIASES, *DERIVED)
#: override keys that change a laboratory packing (everything else only changes the loading)
PACKING_KEYS = ("sample", "seed", "materials", "kind")
#: the material keys a run may apply to its loading only (:attr:`SweepRun.loading_only`): the
#: rolling and twist stiffnesses and caps, which :func:`demval.lab.refit_moment_contacts` gives the
#: restart contacts (a changed ks or kn would need the contacts' stiffnesses refitted as well)
LOADING_ONLY = re.compile(r"^materials\.[^.=]+\.rolling\.(alpha_kr|alpha_ktw|eta_roll|eta_twist)=")


class SweepError(ValueError):
    """A grid that cannot be run as given (the message names the axis and what is allowed)."""


# ------------------------------------------------------------------------------------------------
# the grid
def split_values(text: str) -> list[str]:
    """Split ``"0.1,0.2,[1,0,0]"`` at the commas outside brackets and quotes."""
    out, depth, quote, cur = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return [v for v in out if v]


def grid_value(text: str):
    """One value of a grid axis, read as TOML (``0.1``, ``[1, 0, 0]``, ``"text"``); a bare word stays a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_grid(specs: Sequence[str]) -> dict[str, list]:
    """``["dt_factor=0.1,0.2", "I=1e-3"]`` -> ``{"dt_factor": [0.1, 0.2], "I": [0.001]}``.

    Raises :class:`SweepError` for a spec without ``=`` or values, or an axis given twice.
    """
    grid: dict[str, list] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        name = name.strip()
        if not sep or not name or not values.strip():
            raise SweepError(f"--grid {spec!r}: expected AXIS=v1,v2,... (axes: {', '.join(AXES)} or a --set key path)")
        if name in grid:
            raise SweepError(f"--grid {name} given twice")
        grid[name] = [grid_value(v) for v in split_values(values)]
    return grid


def grid_points(grid: dict[str, list]) -> list[dict]:
    """The Cartesian product of the axes, in the order given (the last axis varies fastest)."""
    names = list(grid)
    return [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]


# ------------------------------------------------------------------------------------------------
# derived axes
def _fmt(x: float) -> str:
    return repr(float(x))


def mean_diameter(sample) -> float:
    """Mean diameter d of the sample's spheres [m] (sieve: the volume-fraction-weighted mean)."""
    sieve = field_of(sample, "sieve")
    if sieve:
        r = [row[0] for row in sieve]
        f = [row[1] for row in sieve]
        return 2.0 * sum(a * b for a, b in zip(r, f)) / sum(f)
    return 2.0 * float(field_of(sample, "radius"))


def inertial_rate_factor(case, stage) -> float:
    """``d sqrt(rho / p)`` [s] of a stage: the strain rate of inertial number I is I / that.

    p is the mean of the stage's stress-controlled axes (the confinement), rho the density of the
    sample's material (GDR MiDi 2004: I = rate d / sqrt(p / rho)).
    """
    sample = case.sample
    rho = case.materials[sample.material].density
    stresses = [abs(ax.value) for ax in stage.axes if ax is not None and ax.kind == "stress"]
    if not stresses:
        raise SweepError(f"{case.name}: stage {stage.name!r} has no stress-controlled axis, so the "
                         "inertial number I has no confining pressure p")
    p = sum(stresses) / len(stresses)
    return mean_diameter(sample) * math.sqrt(rho / p)


def shear_inertial_overrides(case, value: float) -> list[str]:
    """Shear-box stages (cnl, cnd) at inertial number I: shear_speed = I h / (d sqrt(rho / sigma_n)).

    The shear rate is shear_speed / h with h the sample's cloud height ``sample.box[1]`` (the
    height under load is smaller: the I reached is larger by the compaction ratio), sigma_n the
    stage's normal stress or, for cnd, that of the last compression stage before it.
    """
    sample = case.sample
    rho = case.materials[sample.material].density
    out, sigma = [], None
    for i, stage in enumerate(case.stages):
        if stage.normal_stress is not None:
            sigma = stage.normal_stress
        if stage.control in ("cnl", "cnd") and not stage.prepare:
            if sigma is None:
                raise SweepError(f"{case.name}: stage {stage.name!r} has no normal stress before it for the inertial number I")
            speed = value * float(sample.box[1]) / (mean_diameter(sample) * math.sqrt(rho / sigma))
            out.append(f"stages[{i}].shear_speed={_fmt(speed)}")
    if not out:
        raise SweepError(f"{case.name}: no shear stage (cnl, cnd) for the inertial number I")
    return out


def derived_overrides(case, axis: str, value) -> list[str]:
    """The ``--set`` strings of a derived axis value on ``case``."""
    if axis == "I" and case.kind == "shear":
        return shear_inertial_overrides(case, float(value))
    if axis == "I":
        if case.kind not in ("triaxial", "biaxial"):
            raise SweepError(f"axis I (inertial number) needs a laboratory case, not kind {case.kind!r}")
        out = []
        for i, stage in enumerate(case.stages):
            if stage.prepare:
                continue
            for k, ax in enumerate(stage.axes):
                if ax is not None and ax.kind == "strain_rate":
                    rate = math.copysign(float(value) / inertial_rate_factor(case, stage), ax.value or 1.0)
                    out.append(f"stages[{i}].{'xyz'[k]}.strain_rate={_fmt(rate)}")
        if not out:
            raise SweepError(f"{case.name}: no loading stage has a strain-rate axis for the inertial number I")
        return out
    if axis == "N":
        if case.kind not in ("triaxial", "biaxial", "shear"):
            raise SweepError(f"axis N (sample count) needs a laboratory case, not kind {case.kind!r}")
        if getattr(case.sample, "file", None):
            raise SweepError(f"axis N (sample count) needs a generated sample; {case.name} reads its "
                             f"{case.sample.count} spheres from sample.file = {case.sample.file!r}")
        n = int(value)
        if n < 2 or n != value:
            raise SweepError(f"axis N = {value!r}: a sample count is an integer >= 2")
        dim = 2 if case.kind == "biaxial" else 3
        scale = (n / case.sample.count) ** (1.0 / dim)
        box = [float(x) * scale for x in case.sample.box]
        if dim == 2 and len(box) == 3:
            box[2] = float(case.sample.box[2])
        return [f"sample.count={n}", f"sample.box=[{', '.join(_fmt(x) for x in box)}]"]
    raise SweepError(f"unknown derived axis {axis!r}")


def point_overrides(case, point: dict) -> list[str]:
    """The ``--set`` strings of one grid point (aliases and derived axes expanded)."""
    out = []
    for axis, value in point.items():
        if axis in DERIVED:
            out.extend(derived_overrides(case, axis, value))
        else:
            key = SET_ALIASES.get(axis, axis)
            text = json.dumps(value) if isinstance(value, (str, list)) else repr(value)
            if isinstance(value, bool):
                text = "true" if value else "false"
            out.append(f"{key}={text}")
    return out


# ------------------------------------------------------------------------------------------------
# one run
@dataclass(frozen=True)
class SweepRun:
    """One grid point of one case: ``case`` (name or path), its axes ``point`` and the ``overrides``
    they expand to (base ``--set`` first). Its key names its directory.

    ``loading_only``: those of ``overrides`` that apply to the loading only (keys of
    :data:`LOADING_ONLY`; laboratory cases): the packing is prepared without them.
    """

    case: str
    point: dict = field(hash=False)
    overrides: tuple[str, ...]
    loading_only: tuple[str, ...] = ()

    def __post_init__(self):
        for o in self.loading_only:
            if o not in self.overrides:
                raise SweepError(f"{self.case}: loading-only override {o!r} is not one of the run's overrides")
            if not LOADING_ONLY.match(o):
                raise SweepError(f"{self.case}: {o!r} cannot apply to the loading only (allowed: "
                                 "materials.NAME.rolling.alpha_kr, alpha_ktw, eta_roll, eta_twist)")

    def key(self) -> str:
        """12 hex digits of sha256 of the case name and the override list (and the loading-only
        marks, when there are any: a run with its own packing and a paired one differ)."""
        d = {"case": str(self.case), "overrides": list(self.overrides)}
        if self.loading_only:
            d["loading_only"] = list(self.loading_only)
        text = json.dumps(d, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def directory(self, out: Path) -> Path:
        return Path(out) / "runs" / self.key()

    def packing_overrides(self) -> tuple[str, ...]:
        """The overrides the packing may depend on: PACKING_KEYS and every stage override (only the
        preparation stages' reach the packing: :func:`packing_group` tells runs apart by the key),
        less the loading-only ones."""
        marked = list(self.loading_only)  # the last occurrence of each (a base --set may say the same)
        keep = []
        for o in reversed(self.overrides):
            if o in marked:
                marked.remove(o)
            elif o.split("=", 1)[0].split(".")[0].split("[")[0] in (*PACKING_KEYS, "stages"):
                keep.append(o)
        return tuple(reversed(keep))

    def packing_group(self) -> str:
        """Runs with the same group share one packing (the packing file's key; "" for a non-lab case)."""
        case = load_case(self.case, list(self.packing_overrides()))
        if not is_lab(case):
            if self.loading_only:
                raise SweepError(f"{self.case}: loading-only overrides need a laboratory case (a packing), "
                                 f"not kind {case.kind!r}")
            return ""
        return packing_key(case)


def plan(case_name: str, grid: dict[str, list], base: Sequence[str] = (), reference: dict | None = None,
         loading_only: Sequence[str] = ()) -> list[SweepRun]:
    """The runs of a grid (validated: every point's case is loaded once here).

    ``reference``: an extra point (axis -> value) added when the grid does not contain it.
    ``loading_only``: axes (``--set`` key paths of :data:`LOADING_ONLY`) whose overrides apply to
    the loading only (:attr:`SweepRun.loading_only`).
    """
    points = grid_points(grid)
    if reference and reference not in points:
        points.append(dict(reference))
    runs = []
    base_case = load_case(case_name, list(base))
    for point in points:
        own = point_overrides(base_case, point)
        overrides = (*base, *own)
        load_case(case_name, list(overrides))  # a bad value fails now, naming the override
        marked = tuple(o for o in own if o.split("=", 1)[0] in loading_only)
        runs.append(SweepRun(str(case_name), dict(point), tuple(overrides), marked))
    return runs


# ------------------------------------------------------------------------------------------------
# bundled grids: what ``demval sweep CASE`` runs without --grid (each a few minutes on 2 cores)
BUNDLED = {
    "triaxial-small": dict(
        base=("stages[1].stop.axial_strain=0.01",),
        grid={"dt_factor": [0.2, 0.4, 0.8], "I": [2.5e-4, 1e-3, 4e-3], "damping": [0.2, 0.05]},
        window=0.0025,  # the deterministic window of a 200-sphere sample (validation.pareto)
    ),
    "shear-small": dict(
        base=("stages[2].stop.shear_strain=0.01",),
        grid={"dt_factor": [0.2, 0.5, 0.8], "I": [3.2e-5, 1.3e-4, 5.2e-4], "damping": [0.2, 0.05]},
        window=0.005,  # inside the ≈ 0.6 % u/h where the engines agree step for step on this sample
    ),
}
