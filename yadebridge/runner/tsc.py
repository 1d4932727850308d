"""The triaxial and biaxial protocol: TSC settings, stages and their stop rules, the driver inside
YADE.

Laboratory runs (job key ``lab``: the lab contract of issue 4, checked by :func:`_validate_lab`)
    Triaxial (six walls) and biaxial (2D: spheres blocking ``zXY``, z walls idle) tests driven by
    YADE's ``TriaxialStressController`` (TSC, yade-formulas §7.1, pkg/dem/TriaxialStressController.cpp),
    inserted after the InteractionLoop and the GlobalStiffnessTimeStepper, before Newton. Fixed
    settings: wall ids (TSC order left, right, bottom, top, back, front, set at construction:
    TSC copies them only at its first step), ``thickness``, ``computeStressStrainInterval =
    stiffnessUpdateInterval = radiusControlInterval = stress_update_every``; biaxial
    ``wall_back_activated = wall_front_activated = False``. Per stage
    (:func:`tsc_stage_attributes`): goals converted to TSC's tension-positive convention (stress
    goal -σ with its stressMask bit, strain-rate goal -rate), ``max_vel``, ``stressDamping``,
    ``strainDamping``, ``maxMultiplier``, ``finalMaxMultiplier`` and ``internalCompaction`` =
    (method == "growth"). TSC's own traps apply as in YADE: the steady wall speed is 3.75
    max_vel_i with max_vel_i = 3 L_i/(w+h+d) max_vel; growth switches to finalMaxMultiplier for
    good once |meanStress| >= |goal| and its meanStress averages all six walls, so a biaxial
    growth stage ends with (σxx+σyy)/3 at the goal. There is one TSC for the whole run; a new
    stage only changes its attributes, so its memory (wall translations, stiffness) carries over.

    Stages (:class:`LabProtocol`): step k is the k-th step of the run; stage j covers steps
    s_j+1 .. s_{j+1}. After every step the recorder checks the current stage's stop rules in
    the order steps (k - s_j >= steps), axial_strain (strain_y >= value, from the two y walls),
    unbalanced (``utils.unbalancedForce() <= u`` and every stress-controlled axis within
    ``stress_tolerance`` of its goal, wall stresses as in the series below; only on the steps
    where TSC refreshed, i.e. O.iter % stress_update_every == 0 during the step), max_steps
    (ends the stage "ok" with a note in the summary message). When one holds, the step is
    recorded and the next stage's settings and friction change (``utils.setContactFriction``:
    materials of dynamic bodies and tanφ = tan(min φ) of every live contact, yade-formulas §7.6)
    are applied, acting from the next step on; the first stage's friction change is applied
    before step 1. The run ends with the last stage (or at an integer ``run.steps`` cap;
    ``run.duration`` must be null and ``run.record_every`` is not used). ``summary.json`` gets a
    ``lab`` entry listing every stage's start and end step, why it ended and the TSC attributes
    it ran with, read back from YADE at its end (``tsc``).

    Records: step 0, and in each stage its first step, every ``record_every`` steps counted from
    the stage start and its last step. Besides the series above, :data:`LAB_SERIES_KEYS`
    (:func:`lab_series`, compression positive, from the positions x^k of the record, the forces
    of step k and the live contacts; never from TSC's 10-step cached values): ``stage``, strains
    -ln(L/L0) (L inner distances, L0 at the run start; axial = y, lateral = mean of x and z or
    x in 2D, volumetric = sum over x, y(, z)), wall stresses σ_ii = (F_minus - F_plus)/(2 A_i)
    with F the force of the wall on the sample (:func:`wall_stresses`), q and p
    (:func:`invariants`), porosity (3D spheres / 2D discs), coordination (2 x sphere–sphere
    contacts with |Fn| > 0 per sphere), unbalanced (:func:`unbalanced_force`) and the Love–Weber
    stress lw_* (:func:`love_weber_stress`, V = w h d); plus ``yade_unbalanced_force``, YADE's
    own ``unbalancedForce()`` at the same record (equal to ``unbalanced`` to round-off). At step
    0 no force exists yet: the force-based series are 0 and unbalanced is NaN. In a biaxial job
    the z walls' inner faces should be 1 m apart so that stresses are per unit length [N/m]
    (d enters every area and V). ``lab.disc_mass`` (biaxial) gives every sphere the mass of a
    unit-thickness disc (:func:`apply_disc_masses`).
"""

import math

import numpy as np

from .formats import DOF_LETTERS
from .lab_measures import lab_box_size, lab_series, wall_stresses
from .lab_schema import LAB_WALLS


def tsc_fixed_attributes(lab):
    """TriaxialStressController attributes set once (ids, thickness, intervals, active walls).

    The ids must be set before the engine's first step: TSC copies them into its internal table
    only then (``first`` in pkg/dem/TriaxialStressController.cpp). The radius-control interval
    of the growth method is the refresh interval too.
    """
    ids = dict(zip(LAB_WALLS, lab["wall_ids"]))
    n = lab["stress_update_every"]
    attrs = {"wall_%s_id" % name: ids[name] for name in LAB_WALLS}
    attrs.update(thickness=lab["thickness"], computeStressStrainInterval=n,
                 stiffnessUpdateInterval=n, radiusControlInterval=n)
    for name in LAB_WALLS:
        attrs["wall_%s_activated" % name] = not (lab["kind"] == "biaxial"
                                                 and name in ("back", "front"))
    return attrs


def tsc_stage_attributes(stage):
    """TSC attributes of one stage, converted to TSC's tension-positive convention.

    stress goal_i = -σ_i [Pa] (stressMask bit i set), strain-rate goal_i = -rate_i [1/s];
    idle axes: goal 0, bit clear. method "growth" = internalCompaction.
    """
    goals, mask = [0.0, 0.0, 0.0], 0
    for a, (what, value) in enumerate(stage["control"]):
        if what == "stress":
            goals[a], mask = -value, mask | (1 << a)
        elif what == "strain_rate":
            goals[a] = -value
    return {"goal1": goals[0], "goal2": goals[1], "goal3": goals[2], "stressMask": mask,
            "internalCompaction": stage["method"] == "growth", "max_vel": stage["max_vel"],
            "stressDamping": stage["stress_damping"], "strainDamping": stage["strain_damping"],
            "maxMultiplier": stage["max_multiplier"],
            "finalMaxMultiplier": stage["final_max_multiplier"]}


def balanced(stop, control, unbalanced, stresses):
    """The unbalanced / stress_tolerance rule: unbalanced <= u and, on every stress-controlled
    axis, |σ_i - goal_i| <= tol |goal_i|.  stresses : (3,) compression positive."""
    if not unbalanced <= stop["unbalanced"]:        # NaN (no contact yet) never passes
        return False
    tol = stop["stress_tolerance"]
    return all(abs(stresses[a] - goal) <= tol * abs(goal)
               for a, (what, goal) in enumerate(control) if what == "stress")


class LabProtocol:
    """Stages in order, their stop rules and their record steps.

    Steps are numbered as the records: step k is the k-th step of the run, the one that takes
    the state from k-1 to k; stage j covers steps start+1 .. end. ``iteration`` is YADE's
    ``O.iter`` during a step (= k - 1), the counter TSC uses for its refreshes.
    """

    def __init__(self, lab):
        self.lab = lab
        self.index = 0
        self.start = 0          # completed steps when the current stage began
        self.log = []           # one dict per ended stage

    @property
    def stage(self):
        return self.lab["stages"][self.index]

    @property
    def is_last(self):
        return self.index == len(self.lab["stages"]) - 1

    @property
    def wants_axial_strain(self):
        return self.stage["stop"]["axial_strain"] is not None

    def wants_balance(self, iteration):
        """True on the steps where TSC refreshes its stresses (iteration % N == 0) if the stage
        has the unbalanced rule: the only steps where that rule is checked."""
        return (self.stage["stop"]["unbalanced"] is not None
                and iteration % self.lab["stress_update_every"] == 0)

    def is_record_step(self, step):
        """First step of the stage and every record_every steps counted from its start."""
        n = step - self.start
        return n == 1 or n % self.stage["record_every"] == 0

    def stop_reason(self, step, strain_y=None, balance=None):
        """Name of the first stop rule (STOP_REASONS order) that holds after ``step``, or None.

        strain_y : axial strain (compression +) after the step, needed with an axial_strain
        rule; balance : (unbalanced, (3,) wall stresses) on refresh steps, else None.
        """
        stop, n = self.stage["stop"], step - self.start
        if stop["steps"] is not None and n >= stop["steps"]:
            return "steps"
        if stop["axial_strain"] is not None and strain_y >= stop["axial_strain"]:
            return "axial_strain"
        if balance is not None and balanced(stop, self.stage["control"], *balance):
            return "unbalanced"
        if n >= stop["max_steps"]:
            return "max_steps"
        return None

    def end_stage(self, step, reason, run_ends=False):
        """Close the current stage after ``step`` for ``reason`` (a STOP_REASONS entry, or
        "run.steps" / "unstable" when the run ends inside it); return the next stage, or None
        if it was the last one or ``run_ends``."""
        entry = {"index": self.index, "name": self.stage["name"], "start_step": self.start,
                 "end_step": step, "steps": step - self.start, "reason": reason}
        if reason == "max_steps":
            entry["note"] = ("stage %r ended at max_steps = %d before its stop rule held"
                             % (self.stage["name"], self.stage["stop"]["max_steps"]))
        elif reason == "run.steps":
            entry["note"] = ("the run.steps cap ended the run in stage %r" % self.stage["name"])
        self.log.append(entry)
        if self.is_last or run_ends:
            return None
        self.index += 1
        self.start = step
        return self.stage

    def max_total_steps(self, step):
        """Upper bound of the run length seen from ``step`` (for progress reports)."""
        left = self.stage["stop"]["max_steps"] - (step - self.start)
        left = min(left, self.stage["stop"]["steps"] or left)
        for st in self.lab["stages"][self.index + 1:]:
            left += min(st["stop"]["max_steps"], st["stop"]["steps"] or st["stop"]["max_steps"])
        return step + max(left, 0)



def make_triaxial_controller(yw, lab):
    """TriaxialStressController with the fixed attributes and those of the first stage."""
    tsc = yw.TriaxialStressController(**tsc_fixed_attributes(lab))
    for key, value in tsc_stage_attributes(lab["stages"][0]).items():
        setattr(tsc, key, value)
    return tsc



class LabDriver:
    """The laboratory protocol inside YADE: stage settings of the TSC, friction changes, stop
    rules (evaluated by the recorder after every step) and the laboratory series."""

    def __init__(self, yw, utils, job):
        self.O = yw.Omega()
        self.utils = utils
        self.lab = job["lab"]
        self.protocol = LabProtocol(self.lab)
        self.tsc = [e for e in self.O.engines if isinstance(e, yw.TriaxialStressController)][0]
        bodies = job["bodies"]
        self.wall_ids = list(self.lab["wall_ids"])
        self.thickness = self.lab["thickness"]
        self.is_sphere = np.array([b["shape"] == "sphere" for b in bodies], dtype=bool)
        self.sphere_ids = np.flatnonzero(self.is_sphere)
        self.dynamic = np.array([sorted(b["blocked_dofs"]) != sorted(DOF_LETTERS)
                                 for b in bodies], dtype=bool)
        self.gravity = np.array(job["numerics"]["gravity"], dtype=float)
        pos0 = np.array([b["center"] for b in bodies], dtype=float)
        self.size0 = lab_box_size(pos0, self.wall_ids, self.thickness)
        self.grows = any(st["method"] == "growth" for st in self.lab["stages"])
        self.w_walls = self.w_growth = 0.0        # energy-monitor bounds [J]

    # -- stages --------------------------------------------------------------------------------
    def apply_stage(self):
        """Goals, masks, dampings, method of the current stage into the TSC (effective from the
        next step) and its friction change: utils.setContactFriction (yade-formulas §7.6)."""
        stage = self.protocol.stage
        for key, value in tsc_stage_attributes(stage).items():
            setattr(self.tsc, key, value)
        if stage["friction_deg"] is not None:
            self.utils.setContactFriction(math.radians(stage["friction_deg"]))

    def tsc_settings(self):
        """The TSC attributes this driver sets, read back from YADE's object (``dict()``)."""
        d = self.tsc.dict()
        keys = list(tsc_fixed_attributes(self.lab))
        keys += list(tsc_stage_attributes(self.protocol.stage))
        return {k: (d[k] if isinstance(d[k], (bool, int, str)) else float(d[k])) for k in keys}

    def stop_reason(self, step, iteration):
        """The stop rule of the current stage that holds after ``step`` (None if none); reads
        only what the rules need: two wall positions, and on refresh steps the six wall forces
        and YADE's unbalancedForce() (the same formula as :func:`unbalanced_force`)."""
        p = self.protocol
        strain_y = balance = None
        if p.wants_axial_strain:
            top, bottom = (self.O.bodies[self.wall_ids[k]].state.pos[1] for k in (3, 2))
            strain_y = -math.log((top - bottom - self.thickness) / self.size0[1])
        if p.wants_balance(iteration):
            pos = np.zeros((max(self.wall_ids) + 1, 3))
            force = np.zeros_like(pos)
            for i in self.wall_ids:
                pos[i] = self.O.bodies[i].state.pos
                force[i] = self.O.forces.f(i)
            sig = wall_stresses(force[self.wall_ids],
                                lab_box_size(pos, self.wall_ids, self.thickness))
            balance = (float(self.utils.unbalancedForce()), sig)
        return p.stop_reason(step, strain_y, balance)

    def energy_input_bound(self, e_el, energies):
        """Energy the protocol may have fed into the sample, for the energy monitor [J].

        Walls: the running maximum of -TSC.externalWork (TSC sums wall displacement · force on
        the wall every step, so -externalWork is the net work of the walls on the sample).
        Growth stages: YADE does not track what growing particles inject; the running maximum
        of (elastic energy + plastDissip + nonviscDamp) at the checks stands for it, which
        leaves the energy monitor little power in those stages (the overlap and non-finite
        monitors still act).
        """
        self.w_walls = max(self.w_walls, -float(self.tsc.externalWork))
        if self.protocol.stage["method"] == "growth":
            stored = e_el + energies.get("plastDissip", 0.0) + energies.get("nonviscDamp", 0.0)
            self.w_growth = max(self.w_growth, stored)
        return self.w_walls + self.w_growth

    # -- records -------------------------------------------------------------------------------
    def series(self, bodies, contacts, mass, initial=False):
        """LAB_SERIES_KEYS and LAB_DIAGNOSTIC_KEYS of a record. At step 0 (``initial``) no
        force exists yet: stresses, Love–Weber, coordination are 0 and unbalanced NaN."""
        if initial:
            contacts = dict(contacts, fn=np.zeros_like(contacts["fn"]),
                            fs=np.zeros_like(contacts["fs"]))
        radii = np.array([self.O.bodies[int(k)].shape.radius for k in self.sphere_ids])
        row = lab_series(self.lab["kind"], self.protocol.index, self.wall_ids, self.thickness,
                         self.size0, bodies["pos"], bodies["force"], radii, self.is_sphere,
                         mass, self.dynamic, self.gravity, contacts)
        row["yade_unbalanced_force"] = (math.nan if initial or len(contacts["id1"]) == 0
                                        else float(self.utils.unbalancedForce()))
        return row
