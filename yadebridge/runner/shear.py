"""The simple-shear box: its stop rules, the Kinem engines and the driver inside YADE.

Simple-shear box (job ``lab.kind = "shear"``, :func:`_validate_shear_lab`, :class:`ShearDriver`)
    Six plates in LAB_WALLS order (SimpleShear geometry), no TSC. The real KinemCTDEngine
    (stage control "compression": compSpeed, targetSigma = normal_stress / 1000 kPa),
    KinemCNLEngine ("cnl": shearSpeed, max_vel, wallDamping) and KinemCNDEngine ("cnd") drive the
    plates, one engine per stage, placed after Newton as the SimpleShear preprocessor places them
    (before the recorder); only the current stage's engine is alive (``dead`` for the others), so
    a CNL stage measures its f0 / y0 at its own first step. Their side effects are contained, so
    YADE's engines are used rather than an equivalent: ``Key`` puts the .xml snapshots KinemCTD
    saves when it reaches its goal into ``output_dir/kinem_snapshots`` (deleted at the end of the
    run), and ``gammalim`` = +inf keeps CNL/CND from stopping (and CNL from pausing 5000 steps
    later) before the stage's own stop rule. Stop rules after every step: steps, shear_strain
    (u/h0 from the top plate's x), unbalanced with stress_tolerance (|F_top,y/S - goal| <= tol goal,
    then ``utils.unbalancedForce()``), max_steps. Records: :data:`SHEAR_SERIES_KEYS`
    (:func:`shear_series`) and ``yade_unbalanced_force``; the summary's ``lab.stages[*].tsc``
    holds the Kinem engine's attributes read back from YADE.
"""

import math
import os

import numpy as np

from .formats import DOF_LETTERS
from .lab_measures import shear_contact_area, shear_series
from .lab_schema import KINEM_SNAPSHOT_DIR, LAB_DIAGNOSTIC_KEYS, SHEAR_CONTROLS, SHEAR_SERIES_KEYS
from .tsc import LabProtocol


class ShearProtocol(LabProtocol):
    """The stages of a shear box: LabProtocol's bookkeeping with the shear stop rules."""

    def stop_reason(self, step, shear_strain=None, normal_stress=None, unbalanced=None):
        """First of SHEAR_STOP_REASONS that holds after ``step``; ``unbalanced`` is a callable
        (YADE's unbalancedForce), evaluated only when the normal stress is within tolerance."""
        stop, n = self.stage["stop"], step - self.start
        if stop["steps"] is not None and n >= stop["steps"]:
            return "steps"
        if stop["shear_strain"] is not None and shear_strain >= stop["shear_strain"]:
            return "shear_strain"
        if stop["unbalanced"] is not None:
            goal = self.stage["normal_stress"]
            if (abs(normal_stress - goal) <= stop["stress_tolerance"] * goal
                    and unbalanced() <= stop["unbalanced"]):
                return "unbalanced"
        if n >= stop["max_steps"]:
            return "max_steps"
        return None


def make_kinem_engines(yw, lab, snapshot_prefix):
    """One Kinem engine per stage (all dead but the first; :meth:`ShearDriver.apply_stage`).

    The real KinemCTDEngine / KinemCNLEngine / KinemCNDEngine act as in YADE; their side
    effects are contained: ``Key`` = ``snapshot_prefix`` puts the .xml snapshots they save into
    a scratch directory of the job, and ``gammalim`` = +inf keeps CNL/CND from ever stopping
    (and CNL from pausing 5000 steps later) before the stage's own stop rule.
    """
    os.makedirs(os.path.dirname(snapshot_prefix), exist_ok=True)
    ids = lab["wall_ids"]
    common = {"id_boxleft": ids[0], "id_boxright": ids[1], "id_boxbas": ids[2],
              "id_topbox": ids[3], "id_boxback": ids[4], "id_boxfront": ids[5],
              "Key": snapshot_prefix}
    engines = []
    for k, st in enumerate(lab["stages"]):
        if st["control"] == "compression":     # targetSigma in kPa (yade-formulas §7.4)
            e = yw.KinemCTDEngine(compSpeed=st["speed"], targetSigma=st["normal_stress"] / 1000.0,
                                  **common)
        elif st["control"] == "cnl":
            e = yw.KinemCNLEngine(shearSpeed=st["shear_speed"], gammalim=float("inf"),
                                  max_vel=st["max_vel"], wallDamping=st["wall_damping"], **common)
        else:
            e = yw.KinemCNDEngine(shearSpeed=st["shear_speed"], gammalim=float("inf"), **common)
        e.dead = k != 0
        engines.append(e)
    return engines


class ShearDriver:
    """The shear-box protocol inside YADE (the interface of :class:`LabDriver`): which Kinem
    engine is alive, friction changes, stop rules after every step, the shear series."""

    series_keys = SHEAR_SERIES_KEYS + LAB_DIAGNOSTIC_KEYS
    grows = False

    def __init__(self, yw, utils, job):
        self.O = yw.Omega()
        self.utils = utils
        self.lab = job["lab"]
        self.protocol = ShearProtocol(self.lab)
        self.kinem = [e for e in self.O.engines if isinstance(e, yw.KinemSimpleShearBox)]
        bodies = job["bodies"]
        self.wall_ids = list(self.lab["wall_ids"])
        self.thickness = self.lab["thickness"]
        self.half_size = np.array([bodies[i]["half_size"] for i in self.wall_ids], dtype=float)
        self.is_sphere = np.array([b["shape"] == "sphere" for b in bodies], dtype=bool)
        self.sphere_ids = np.flatnonzero(self.is_sphere)
        self.dynamic = np.array([sorted(b["blocked_dofs"]) != sorted(DOF_LETTERS)
                                 for b in bodies], dtype=bool)
        self.gravity = np.array(job["numerics"]["gravity"], dtype=float)
        top, bottom = bodies[self.wall_ids[3]]["center"], bodies[self.wall_ids[2]]["center"]
        self.x_top0 = float(top[0])
        self.height0 = float(top[1] - bottom[1] - self.thickness)
        self.w_input = 0.0

    def apply_stage(self):
        """Only the current stage's engine alive (from the next step on), its friction change."""
        for k, e in enumerate(self.kinem):
            e.dead = k != self.protocol.index
        stage = self.protocol.stage
        if stage["friction_deg"] is not None:
            self.utils.setContactFriction(math.radians(stage["friction_deg"]))

    def tsc_settings(self):
        """The current Kinem engine's attributes, read back from YADE (``dict()``)."""
        d = self.kinem[self.protocol.index].dict()
        keys = ("compSpeed", "targetSigma", "shearSpeed", "gamma", "max_vel",
                "wallDamping", "f0", "y0", "alpha")
        out = {k: float(d[k]) for k in keys if k in d}
        out["engine"] = SHEAR_CONTROLS[self.protocol.stage["control"]]
        return out

    def stop_reason(self, step, iteration):
        p = self.protocol
        stop = p.stage["stop"]
        strain = normal = None
        if stop["shear_strain"] is not None:
            strain = (self.O.bodies[self.wall_ids[3]].state.pos[0] - self.x_top0) / self.height0
        if stop["unbalanced"] is not None:
            pos = np.array([self.O.bodies[i].state.pos for i in self.wall_ids], dtype=float)
            normal = self.O.forces.f(self.wall_ids[3])[1] / shear_contact_area(pos, self.half_size)
        return p.stop_reason(step, strain, normal, lambda: float(self.utils.unbalancedForce()))

    def energy_input_bound(self, e_el, energies):
        """Work the plates may have fed in, for the energy monitor [J]: YADE does not track it;
        the running maximum of (elastic energy + plastDissip + nonviscDamp) stands for it."""
        stored = e_el + energies.get("plastDissip", 0.0) + energies.get("nonviscDamp", 0.0)
        self.w_input = max(self.w_input, stored)
        return self.w_input

    def series(self, bodies, contacts, mass, initial=False):
        """SHEAR_SERIES_KEYS and LAB_DIAGNOSTIC_KEYS of a record (step 0: no forces yet)."""
        if initial:
            contacts = dict(contacts, fn=np.zeros_like(contacts["fn"]),
                            fs=np.zeros_like(contacts["fs"]))
        radii = np.array([self.O.bodies[int(k)].shape.radius for k in self.sphere_ids])
        with np.errstate(invalid="ignore", divide="ignore"):
            row = shear_series(self.protocol.index, self.wall_ids, self.thickness, self.half_size,
                               self.x_top0, self.height0, bodies["pos"], bodies["force"], radii,
                               self.is_sphere, mass, self.dynamic, self.gravity, contacts)
        row["yade_unbalanced_force"] = (math.nan if initial or len(contacts["id1"]) == 0
                                        else float(self.utils.unbalancedForce()))
        return row

    def cleanup(self, output_dir):
        """Delete the Kinem engines' snapshots (scratch directory of the job)."""
        import shutil
        shutil.rmtree(os.path.join(output_dir, KINEM_SNAPSHOT_DIR), ignore_errors=True)
