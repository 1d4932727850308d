"""The laboratory protocols of the periodic cell, engine-neutral (NumPy and the standard library only).

Three typed stages, each a frozen dataclass with ``to_json`` / ``from_json`` (plain dicts of
numbers), run by refdem (refdem.periodic.lab) and by YADE (yadebridge/runner/periodic.py) from the
same values:

``CellPreparation``
    a random cloud of ``count`` spheres (the project's cloud generator, demval.lab.random_cloud) in
    a cubic cell at solid fraction ``cloud_fraction``, then frictionless isotropic compaction with
    the PeriTriaxController (all three axes stress-controlled) to ``stress`` until its
    ``max_unbalanced`` test passes, then the friction set to ``friction_deg``.
``PeriodicTriaxial``
    the ``axial_axis`` strain-controlled (goal: total log strain ``-axial_strain``, at most
    ``strain_rate``), the two others stress-controlled at ``confining_stress`` (YADE stressMask).
``PeriodicSimpleShear``
    off-diagonal velocity gradient L_xy = ``shear_rate`` (v_x = shear_rate y), the normal axis y
    stress-controlled at ``normal_stress``, x and z strain-controlled at their strain of the stage
    start (held); ends when F_xy reaches ``shear_strain``.

Signs: the protocol speaks as the wall laboratory tests do, compression positive (a stress of
1e5 is a confining pressure of 100 kPa, an ``axial_strain`` of 0.05 a 5 % shortening); the
controller settings (:meth:`controls`) are in YADE's convention, tension positive (P1). Both
engines are given the same :meth:`controls`, so the translation has this one home.

    goal_i = -stress (stress axes) ; goal_i = -axial_strain or the held log strain (strain axes)  (P1)
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

class ProtocolError(ValueError):
    """A periodic protocol with a missing, unknown or out-of-range field."""


def _check(name: str, field_name: str, value, ok: bool, allowed: str):
    if not ok:
        raise ProtocolError(f"periodic protocol {name}: {field_name} = {value!r} is out of range ({allowed})")


def _positive(name, field_name, value):
    _check(name, field_name, value, isinstance(value, (int, float)) and not isinstance(value, bool)
           and math.isfinite(value) and value > 0.0, "a finite number > 0")


def _count(name, field_name, value, minimum=1):
    _check(name, field_name, value, isinstance(value, int) and not isinstance(value, bool) and value >= minimum,
           f"an integer >= {minimum}")


class _Stage:
    """to_json / from_json for the stage dataclasses (the field names are the JSON keys)."""

    kind: str = ""

    def to_json(self) -> dict:
        return dict(kind=self.kind, **dataclasses.asdict(self))

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return ("kind",) + tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def required_keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls)
                     if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)

    @classmethod
    def from_json(cls, data: dict, source: str = "periodic protocol"):
        if not isinstance(data, dict):
            raise ProtocolError(f"{source}: a {cls.kind} stage must be a table, got {type(data).__name__}")
        if data.get("kind", cls.kind) != cls.kind:
            raise ProtocolError(f"{source}: kind = {data.get('kind')!r}, expected {cls.kind!r}")
        unknown = sorted(set(data) - set(cls.keys()))
        missing = sorted(set(cls.required_keys()) - set(data))
        if unknown or missing:
            raise ProtocolError(f"{source}: {cls.kind} stage: unknown keys {unknown}, missing keys {missing} "
                                f"(allowed: {', '.join(cls.keys())})")
        values = {k: v for k, v in data.items() if k != "kind"}
        return cls(**values)


@dataclass(frozen=True)
class CellPreparation(_Stage):
    """A random cloud in the cell, frictionless isotropic compaction to ``stress`` [Pa, compression
    positive], then the friction set. Radii uniform in radius (1 +- radius_spread).

    The compaction runs at ``max_strain_rate`` until the mean stress first reaches
    ``settle_fraction`` of ``stress``, then at ``settle_strain_rate`` (the controller's rate is
    bang-bang at its limit while few contacts carry the load: YADE scripts lower
    ``maxStrainRate`` the same way), until the controller's maxUnbalanced test passes.

    ``glob_update`` is 1 (the controller measures the stress every step). With YADE's default 5
    the controller predicts the stress between its refreshes (pkg/dem/PeriIsoCompressor.cpp,
    ``action``: stress_i += L_ii dt / l_i * K_i / A_i, 1/l_i times the stiffness estimate its own
    rate law (goal - stress_i) A_i / (K_i dt) assumes) and tests its tolerance on that prediction: at a clamped
    rate the predicted stress crosses the goal after one step, the next rates change sign, and over
    the five steps the cell barely moves while the true stress sits off the goal by up to
    r dt K / (l A) (19 kPa at 100 spheres of 5 mm, E = 1e8, 50 kPa, 0.5 1/s): 100 spheres stalled
    for 200 000 steps (seeds 1, 2). Measured with glob_update = 1: 100, 200 and 400 spheres finish
    (docs/periodic.md §9)."""

    count: int
    radius: float
    stress: float
    radius_spread: float = 0.2
    seed: int = 0
    cloud_fraction: float = 0.3
    compaction_friction_deg: float = 0.0
    friction_deg: float = 30.0
    max_strain_rate: float = 5.0
    settle_strain_rate: float = 0.5
    settle_fraction: float = 0.8
    max_unbalanced: float = 0.01
    rel_stress_tol: float = 0.01
    glob_update: int = 1
    max_steps: int = 200_000
    kind = "preparation"

    def __post_init__(self):
        n = self.kind
        _count(n, "count", self.count, 2)
        _positive(n, "radius", self.radius)
        _positive(n, "stress", self.stress)
        _check(n, "radius_spread", self.radius_spread, 0.0 <= self.radius_spread < 1.0, "[0, 1)")
        _count(n, "seed", self.seed, 0)
        _check(n, "cloud_fraction", self.cloud_fraction, 0.0 < self.cloud_fraction <= 0.4, "(0, 0.4]")
        for name in ("compaction_friction_deg", "friction_deg"):
            value = getattr(self, name)
            _check(n, name, value, 0.0 <= value < 90.0, "[0, 90) degrees")
        _positive(n, "max_strain_rate", self.max_strain_rate)
        _positive(n, "settle_strain_rate", self.settle_strain_rate)
        _check(n, "settle_fraction", self.settle_fraction, 0.0 < self.settle_fraction <= 1.0, "(0, 1]")
        _positive(n, "max_unbalanced", self.max_unbalanced)
        _positive(n, "rel_stress_tol", self.rel_stress_tol)
        _count(n, "glob_update", self.glob_update)
        _count(n, "max_steps", self.max_steps)

    def controls(self, start_strain=(0.0, 0.0, 0.0)) -> dict:
        """PeriTriaxController settings (P1): all axes stress-controlled at -stress (the fast part)."""
        return dict(goal=[-self.stress] * 3, stress_mask=7, max_strain_rate=[self.max_strain_rate] * 3,
                    max_unbalanced=self.max_unbalanced, abs_stress_tol=self.rel_stress_tol * self.stress,
                    rel_stress_tol=self.rel_stress_tol, glob_update=self.glob_update, vel_grad_offdiag=None)


@dataclass(frozen=True)
class PeriodicTriaxial(_Stage):
    """Axial axis strain-controlled to the log strain ``-axial_strain`` at ``strain_rate`` at most,
    the lateral axes stress-controlled at ``confining_stress`` [Pa, compression positive]."""

    confining_stress: float
    axial_strain: float
    strain_rate: float
    record_every: int
    axial_axis: int = 1
    lateral_max_strain_rate: float = 1.0
    rel_stress_tol: float = 0.01
    glob_update: int = 5
    max_steps: int = 1_000_000
    kind = "triaxial"

    def __post_init__(self):
        n = self.kind
        _positive(n, "confining_stress", self.confining_stress)
        _check(n, "axial_strain", self.axial_strain, 0.0 < self.axial_strain < 1.0, "(0, 1): a shortening")
        _positive(n, "strain_rate", self.strain_rate)
        _count(n, "record_every", self.record_every)
        _check(n, "axial_axis", self.axial_axis, self.axial_axis in (0, 1, 2), "0, 1 or 2")
        _positive(n, "lateral_max_strain_rate", self.lateral_max_strain_rate)
        _positive(n, "rel_stress_tol", self.rel_stress_tol)
        _count(n, "glob_update", self.glob_update)
        _count(n, "max_steps", self.max_steps)

    def controls(self, start_strain=(0.0, 0.0, 0.0)) -> dict:
        """(P1): stress axes at -confining_stress, the axial goal -axial_strain (total log strain)."""
        a = self.axial_axis
        goal = [-self.confining_stress] * 3
        goal[a] = float(start_strain[a]) - self.axial_strain
        rates = [self.lateral_max_strain_rate] * 3
        rates[a] = self.strain_rate
        return dict(goal=goal, stress_mask=7 & ~(1 << a), max_strain_rate=rates, max_unbalanced=1e9,
                    abs_stress_tol=self.rel_stress_tol * self.confining_stress, rel_stress_tol=self.rel_stress_tol,
                    glob_update=self.glob_update, vel_grad_offdiag=None)

    def finished(self, trsf, start_strain=(0.0, 0.0, 0.0)) -> bool:
        """The axial log strain reached its goal (to YADE's 1e-6 of the strain-axis test)."""
        a = self.axial_axis
        return -(math.log(trsf[a][a]) - float(start_strain[a])) >= self.axial_strain - 1e-6


@dataclass(frozen=True)
class PeriodicSimpleShear(_Stage):
    """L_xy = ``shear_rate`` (v_x = shear_rate y) until F_xy = ``shear_strain``; y stress-controlled
    at ``normal_stress`` [Pa, compression positive]; x and z held at their stage-start strain."""

    normal_stress: float
    shear_rate: float
    shear_strain: float
    record_every: int
    normal_max_strain_rate: float = 1.0
    rel_stress_tol: float = 0.01
    glob_update: int = 5
    max_steps: int = 1_000_000
    kind = "simple_shear"

    def __post_init__(self):
        n = self.kind
        _positive(n, "normal_stress", self.normal_stress)
        _positive(n, "shear_rate", self.shear_rate)
        _check(n, "shear_strain", self.shear_strain, 0.0 < self.shear_strain <= 0.5,
               "(0, 0.5]: the cell is not flipped")
        _count(n, "record_every", self.record_every)
        _positive(n, "normal_max_strain_rate", self.normal_max_strain_rate)
        _positive(n, "rel_stress_tol", self.rel_stress_tol)
        _count(n, "glob_update", self.glob_update)
        _count(n, "max_steps", self.max_steps)

    def controls(self, start_strain=(0.0, 0.0, 0.0)) -> dict:
        """(P1): y at -normal_stress, x and z at their start strain; the off-diagonal L_xy."""
        goal = [float(start_strain[0]), -self.normal_stress, float(start_strain[2])]
        offdiag = [[0.0, self.shear_rate, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        return dict(goal=goal, stress_mask=2, max_strain_rate=[self.normal_max_strain_rate] * 3, max_unbalanced=1e9,
                    abs_stress_tol=self.rel_stress_tol * self.normal_stress, rel_stress_tol=self.rel_stress_tol,
                    glob_update=self.glob_update, vel_grad_offdiag=offdiag)

    def finished(self, trsf, start_strain=(0.0, 0.0, 0.0)) -> bool:
        return float(trsf[0][1]) >= self.shear_strain * (1.0 - 1e-9)


STAGES = {cls.kind: cls for cls in (CellPreparation, PeriodicTriaxial, PeriodicSimpleShear)}


def stage_from_json(data: dict, source: str = "periodic protocol"):
    """The stage dataclass named by ``data["kind"]``; a clear error otherwise."""
    kind = data.get("kind") if isinstance(data, dict) else None
    if kind not in STAGES:
        raise ProtocolError(f"{source}: kind = {kind!r}; allowed: {', '.join(STAGES)}")
    return STAGES[kind].from_json(data, source)


#: records of the periodic triaxial, as the wall laboratory tests have them (compression positive)
TRIAXIAL_RECORD_KEYS = ("step", "strain_x", "strain_y", "strain_z", "strain_axial", "strain_lateral", "strain_vol",
                        "stress_xx", "stress_yy", "stress_zz", "q", "p", "porosity", "coordination", "unbalanced",
                        "lw_xx", "lw_yy", "lw_zz", "lw_xy", "lw_xz", "lw_yz")
#: records of the periodic simple shear
SHEAR_RECORD_KEYS = TRIAXIAL_RECORD_KEYS + ("shear_strain", "shear_stress", "normal_stress", "stress_ratio", "height",
                                           "shear_disp")


def stage_record(raw: dict, stage, solid_volume: float, n_spheres: int, start_strain=(0.0, 0.0, 0.0)) -> dict:
    """One record of ``stage`` from what either engine reads after a step, compression positive.

    raw: ``step``, ``trsf`` and ``hsize`` (3,3), ``stress`` (3,3) the cell stress (S1, tension
    positive, YADE getStress), ``unbalanced``, ``n_loaded`` (contacts with Fn != 0).
    strain_i = -(ln F_ii - start_i);  stress_ii = -sigma_ii;  lw = -(sigma + sigma^T)/2;
    q = stress_axial - mean(lateral), p = tr/3 (the wall tests' definitions, axial axis y for the
    shear); porosity = 1 - V_s / det H; coordination = 2 n_loaded / N; simple shear:
    shear_strain = F_xy, shear_stress = sigma_xy (positive when resisting the +x shear),
    normal_stress = -sigma_yy, height = det H / (|h_x| |h_z|) (the distance between the cell's y
    faces, what the shear box calls its height), shear_disp = F_xy h0 with h0 = (F^-1 H)_yy the
    height at the stage start (the top face's x displacement over the bottom's, as the box's u).
    """
    trsf, sigma = np.asarray(raw["trsf"], float), np.asarray(raw["stress"], float)
    strain = -(np.log(np.diag(trsf)) - np.asarray(start_strain, float))
    compression = -np.diag(sigma)
    lw = -0.5 * (sigma + sigma.T)
    axial = stage.axial_axis if isinstance(stage, PeriodicTriaxial) else 1
    lateral = [k for k in range(3) if k != axial]
    out = dict(step=int(raw["step"]), strain_x=strain[0], strain_y=strain[1], strain_z=strain[2],
               strain_axial=strain[axial], strain_lateral=0.5 * (strain[lateral[0]] + strain[lateral[1]]),
               strain_vol=float(strain.sum()), stress_xx=compression[0], stress_yy=compression[1],
               stress_zz=compression[2], q=compression[axial] - 0.5 * (compression[lateral[0]] + compression[lateral[1]]),
               p=float(compression.sum()) / 3.0,
               porosity=1.0 - solid_volume / float(np.linalg.det(np.asarray(raw["hsize"], float))),
               coordination=2.0 * int(raw["n_loaded"]) / n_spheres, unbalanced=float(raw["unbalanced"]),
               lw_xx=lw[0, 0], lw_yy=lw[1, 1], lw_zz=lw[2, 2], lw_xy=lw[0, 1], lw_xz=lw[0, 2], lw_yz=lw[1, 2])
    if isinstance(stage, PeriodicSimpleShear):
        hsize = np.asarray(raw["hsize"], float)
        height = float(np.linalg.det(hsize)) / float(np.linalg.norm(hsize[:, 0]) * np.linalg.norm(hsize[:, 2]))
        start_height = float(np.linalg.solve(trsf, hsize)[1, 1])
        out.update(shear_strain=float(trsf[0, 1]), shear_stress=float(sigma[0, 1]), normal_stress=compression[1],
                   stress_ratio=float(sigma[0, 1]) / compression[1] if compression[1] != 0.0 else math.nan,
                   height=height, shear_disp=float(trsf[0, 1]) * start_height)
    return {k: float(v) if k != "step" else v for k, v in out.items()}


def settle_now(prep: CellPreparation, controller_stress) -> bool:
    """The compaction's switch to ``settle_strain_rate``: the mean controller stress (tension
    positive) has reached -settle_fraction stress."""
    return -sum(float(s) for s in controller_stress) / 3.0 >= prep.settle_fraction * prep.stress


#: the dynamics series of a periodic results file, before the records' keys (demval.contract.fields.REQUIRED_SERIES)
DYNAMICS_KEYS = ("time", "step", "dt", "kinetic_energy", "n_contacts", "stage")


def results_series(raws: list[dict], stage, radius, dt: float) -> dict[str, np.ndarray]:
    """The ``series/`` of a periodic results file from the raw records of either engine: time =
    step dt, the raw ``kinetic_energy`` and ``n_contacts`` (real contacts), ``stage`` = 0 (one stage
    a run), then the :func:`stage_record` keys (:data:`TRIAXIAL_RECORD_KEYS` or
    :data:`SHEAR_RECORD_KEYS`; the preparation's are the triaxial ones)."""
    radius = np.asarray(radius, float)
    volume = float(np.sum(4.0 / 3.0 * np.pi * radius**3))
    records = [stage_record(r, stage, volume, len(radius)) for r in raws]
    keys = SHEAR_RECORD_KEYS if isinstance(stage, PeriodicSimpleShear) else TRIAXIAL_RECORD_KEYS
    out = {"time": np.array([r["step"] * dt for r in raws], float),
           "step": np.array([r["step"] for r in raws], np.int64),
           "dt": np.full(len(raws), float(dt)),
           "kinetic_energy": np.array([r["kinetic_energy"] for r in raws], float),
           "n_contacts": np.array([r["n_contacts"] for r in raws], np.int64),
           "stage": np.zeros(len(raws), np.int64)}
    out.update({k: np.array([rec[k] for rec in records], float) for k in keys if k != "step"})
    return out



def cell_packing(resolved) -> dict:
    """The packing a resolved periodic run starts from (demval.lab.resolved_cell), as both engines
    take it: pos, vel, angvel, radius (N,...), hsize (3,3), material, friction_deg, dt, damping."""
    p, st = resolved.extra["periodic"], resolved.state
    return dict(pos=np.asarray(st.pos, float), vel=np.asarray(st.vel, float), angvel=np.asarray(st.angvel, float),
                radius=np.asarray(st.radius, float), hsize=np.asarray(p["hsize"], float), material=dict(p["material"]),
                friction_deg=float(p["friction_deg"]), dt=float(resolved.dt), damping=float(p["damping"]))
