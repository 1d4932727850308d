"""Fixed YADE runner: builds a scene from a JSON job file, runs it and writes the results.

This file runs INSIDE the ``yade`` executable (Debian's ``yade`` 2023.02a, system Python 3.11 with
NumPy and the standard library only)::

    yade -j1 -x -n runner_script.py job.json          # sys.argv == [runner_script.py, job.json]

It is a fixed program: no code is ever built from values of the job. Every parameter is read from
the JSON job file (format ``demval-yade-job/1``, schema in :func:`validate_job`), strings from the
job (case and material names) are only stored and echoed, and the only ``PyRunner`` command is the
constant ``'demval_step()'`` which calls a function defined here. The module imports nothing from
YADE at import time, so the schema, the energy formulas and the monitors can be imported and
tested with an ordinary Python (``from yadebridge.runner_script import validate_job``).

Scene (yade-facts §0, §2.1, §3.1, §4, §5, §9)
    one ``FrictMat`` per job material (``poisson`` = ks/kn ratio, ``frictionAngle`` in radians),
    ``utils.sphere`` / ``utils.box`` per job body (body id == index in the job), engines::

        ForceResetter, InsertionSortCollider([Bo1_Sphere_Aabb, Bo1_Box_Aabb], verletDist),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom, Ig2_Box_Sphere_ScGeom],
                        [Ip2_FrictMat_FrictMat_FrictPhys], [Law2_ScGeom_FrictPhys_CundallStrack]),
        [GlobalStiffnessTimeStepper(timestepSafetyCoefficient, defaultDt)],
        NewtonIntegrator(damping, gravity, dampGravity, kinSplit=True),
        PyRunner(iterPeriod=1, initRun=True, command='demval_step()')     # always last

    With ``contact = {"model": "hertz_mindlin", ...}`` (the case's ``[contact]`` table, damping keys
    as given) the materials' ``poisson`` is the real Poisson's ratio and the loop is
    ``[Ip2_FrictMat_FrictMat_MindlinPhys(en, es | betan, betas)]`` (constant MatchMakers) +
    ``[Law2_ScGeom_MindlinPhys_Mindlin(calcEnergy=True)]``; its friction and viscous dissipation
    accumulators are recorded as ``yade_energy_mindlinFrictionDissip`` / ``..ViscousDissip``, and
    the elastic energies as 2/5 kno un^2.5 and 1/2 |shearElastic|^2/ks (refdem.laws.hertz_mindlin).

    A box with no rotational DOF blocked is integrated by YADE's aspherical rule, which advances
    ``state.angMom``; its job ``angular_velocity`` is therefore also written as the angular
    momentum R diag(I) Rᵀ ω (or the job's ``angular_momentum``, kept in final states for exact
    restarts) — setting ``angVel`` alone would be ignored (measured: ω dropped to 0).

    Restart contacts (job ``contacts``) are created after the engines exist
    (``utils.createInteraction`` needs the dispatchers) and get the job's ``kn, ks, tanφ``, shear
    force and *stored* normal; the next step rotates that shear force from the stored normal to the
    new one exactly as in an uninterrupted run (yade-facts §1.5). With a fixed time step a
    restarted run reproduces the uninterrupted one (measured: identical to the last bit on the
    cases of ``tests/yadebridge``). Not reproduced across a restart: YADE's energy accumulators
    (they start from zero again), the GlobalStiffnessTimeStepper growth cap (its memory of the
    previous dt starts at +inf) and the collider's internal state (no physical effect, §6).

Records (the state after ``step`` completed steps, i.e. what YADE holds after ``O.run(step)``)
    The recorder is the last engine, so when it runs ``O.iter`` and ``O.time`` have not been
    incremented yet: ``step = O.iter + 1``, ``time = O.time + O.dt``. Per record: positions x^step,
    mid-step velocities v^(step-1/2) and ω^(step-1/2), orientations, and the forces/torques of the
    step just done (evaluated at x^(step-1)); step 0 is the initial state with zero forces. Records
    are taken at step 0, whenever ``step % record_every == 0``, at the final step and at the step
    where a monitor fired. Series (one value per record, see :data:`SERIES_KEYS`):

    * ``kinetic_energy`` = Σ_b ½ m_b v_b·v_b + ½ ω_b'·(I_b ω_b'), ω' = ω in the body frame and I_b
      the principal inertia (:func:`kinetic_energy`), with the velocity components of blocked DOFs
      set to zero first, as refdem counts it: imposed motions (driven walls) are not kinetic energy
      of the sample.
    * ``elastic_energy_normal`` = Σ ½ |Fn|²/kn and ``elastic_energy_shear`` = Σ ½ |Fs|²/ks over
      real contacts (:func:`elastic_energies`), with the forces held by the contacts (computed in
      the step just done). At step 0 no normal force exists yet: the normal part is then
      ½ kn max(un, 0)², un the current overlap (this matters for restarts only).
    * ``n_contacts`` = number of real interactions.
    * ``yade_energy_<key>`` for every key of ``O.energy`` (``O.trackEnergy = True``), see below.
      A key that YADE has not created yet at some record is stored as 0 there (an accumulator that
      was never added to is zero).

YADE's energy trackers (read from pkg/dem/NewtonIntegrator.cpp ``updateEnergy``,
pkg/dem/ElasticContactLaw.cpp, core/EnergyTracker.hpp, pkg/common/ForceResetter.hpp; checked on the
binary by ``tests/yadebridge/test_yade_energy.py``)
    "Resettable" keys are zeroed by ``ForceResetter`` at the start of every step and re-summed
    during the step; the others accumulate from the first step. A key appears at its first
    ``add``. In the formulas, for the step that produces record k: v, ω are the stored velocities
    *before* this step's Newton update (= the record at k-1), f, t the force and torque of this
    step (= the record at k, gravity not included), dt = O.dt of this step, λ = damping; sums run
    over every body that is not a clump member, fixed ones included.

    * ``kinTrans`` (resettable) = Σ ½ m |v|² with the velocities of record k-1, i.e. it lags
      ``kinetic_energy`` by one step: yade_energy_kinTrans[k] == translational part of record k-1.
    * ``kinRot`` (resettable) = Σ ½ ω·(I ω) (spheres), with ω of record k-1. For aspherical bodies
      YADE evaluates ½ ωᵀ (Rᵀ diag(I) R) ω with R the rotation matrix of the orientation, which is
      not the body-frame energy ½ ωᵀ R diag(I) Rᵀ ω used by ``kinetic_energy`` unless the body is
      unrotated or its inertia isotropic (only spinning rotated boxes differ). (``kinSplit=True``
      is set so that these two keys exist; with the default YADE writes their sum as ``kinetic``.)
    * ``gravWork`` (accumulated) += -dt Σ m g·v, v of record k-1 — negative when gravity feeds
      energy in. All bodies with mass count, blocked or fixed ones too (moving plates included).
    * ``nonviscDamp`` (accumulated, only if λ ≠ 0; bodies with ``state.isDamped``) +=
      λ dt Σ_b Σ_i ( |v_i| |f_i + m g_i| + |ω_i| |t_i| ), per Cartesian component, with v, ω of
      record k-1 and f, t of record k. Uses f + m g whatever ``dampGravity`` is, and neither
      blocked DOFs nor fixed bodies are excluded (a driven plate with a force adds to it).
    * ``plastDissip`` (accumulated) += Σ over contacts that slip in this step of
      ((F_trial - F_s)/ks)·F_s, F_trial the shear force before the radial return and F_s after
      it (only added when positive). Contacts that do not slip add nothing.
    * ``elastPotential`` (resettable) = Σ over the contacts processed by the law in this step of
      ½(|Fn|²/kn + |Fs|²/ks), after the radial return — equal to the elastic_energy_normal +
      elastic_energy_shear of the same record. Contacts erased in the step are not included.

    Energy balance, e.g. for the tests: kinTrans + kinRot + elastPotential + gravWork + plastDissip
    + nonviscDamp is constant up to the O(dt) time lag of the kinetic terms.

Monitors (every ``check_every`` steps and at every record; see :class:`Monitor`)
    non-finite position / velocity / force of any body; overlap un/min(R1, R2) of any contact above
    ``max_overlap_fraction`` (for a box contact both radii are the sphere's); kinetic energy above
    ``energy_growth_factor`` x E_ref with E_ref = initial (kinetic + elastic) + |gravWork| + work of
    blocked moving bodies + 1e-300; the initial elastic energy is taken after the first step,
    when initially overlapping bodies have become contacts; a sphere leaving the walls
    (:class:`EscapeDomain`, the rule of ``refdem.monitors``). A firing monitor ends the run with
    status "unstable", writes the records so far, the final state and the summary, and exits
    with code 0.

Laboratory runs (job key ``lab``: the lab contract of issue 4, checked by :func:`_validate_lab`)
    Triaxial (six walls) and biaxial (2D: spheres blocking ``zXY``, z walls idle) tests driven by
    YADE's ``TriaxialStressController`` (TSC, yade-facts §7.1, pkg/dem/TriaxialStressController.cpp),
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
    materials of dynamic bodies and tanφ = tan(min φ) of every live contact, yade-facts §7.6)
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

Outputs in ``output_dir`` (all written to a temporary name and moved into place with
``os.replace``, so readers never see half a file)
    ``records.npz`` — series arrays (R,) and, with ``record_bodies``, ``pos, vel, angvel, force,
    torque`` (R, N, 3) and ``orientation`` (R, N, 4) as w, x, y, z; rewritten every
    ``flush_every_s`` seconds and at the end. ``final_state.json`` — bodies and every real contact
    (restart input). ``summary.json`` — status, message, steps, time, wall time, YADE version,
    threads (and ``lab`` for laboratory runs). Final states also list every material's current
    friction angle. Progress: a line ``DEMVAL-PROGRESS <step> <total>`` on stdout about every
    second.

Remote-access ports
    Every ``yade`` process opens a TCP Python prompt (first free port from 9000 up) and an XML-RPC
    info server (first free port from 21000 up), both bound to all interfaces
    (``yade/remote.py: runServers``, called by ``/usr/bin/yade`` before the script runs; only
    skipped in MPI mode). Ports are chosen by trying ``bind`` on successive ports, which the kernel
    makes atomic, so concurrent runs simply get different ports. The runner shuts both servers
    down at startup (:func:`close_remote_servers`), so nothing listens while the simulation runs;
    the ports it closed are listed in the summary.

Threads
    ``yade -jN`` with N > 1 parallelises the interaction loop with OpenMP; the force summation
    order then changes from run to run and results are *not* reproducible (yade-facts §0). Use
    ``-j1`` (the default of ``yadebridge.process.run_yade_job``) for comparisons.

Exit codes: 0 = finished (status "ok" or "unstable" in the summary), 2 = invalid job file,
1 = any other error (partial records are still written).
"""

import gc
import json
import math
import os
import sys
import tempfile
import threading
import time
import traceback

import numpy as np

# --------------------------------------------------------------------------------------------
# Schema constants (shared with yadebridge.job, which re-exports them)
# --------------------------------------------------------------------------------------------
JOB_FORMAT = "demval-yade-job/1"
SUMMARY_FORMAT = "demval-yade-summary/1"
FINAL_STATE_FORMAT = "demval-yade-final-state/1"
RECORDS_FILE = "records.npz"
FINAL_STATE_FILE = "final_state.json"
SUMMARY_FILE = "summary.json"
PROGRESS_TAG = "DEMVAL-PROGRESS"
STEP_COMMAND = "demval_step()"
EXIT_BAD_JOB = 2

SHAPES = ("sphere", "box")
TIMESTEPPERS = ("fixed", "global_stiffness")
DOF_LETTERS = "xyzXYZ"
#: series stored in records.npz besides the ``yade_energy_<key>`` ones, each of shape (R,)
SERIES_KEYS = ("time", "step", "dt", "kinetic_energy", "elastic_energy_normal",
               "elastic_energy_shear", "n_contacts")
#: per-body arrays stored in records.npz when record_bodies is true, (R, N, 3) / (R, N, 4)
BODY_KEYS = ("pos", "vel", "angvel", "force", "torque", "orientation")
YADE_ENERGY_PREFIX = "yade_energy_"
#: relative tolerance on |q| = 1 for job orientations
QUATERNION_NORM_TOL = 1e-6


class JobError(ValueError):
    """Invalid job file; the message names the file, the field and the allowed values."""


# --------------------------------------------------------------------------------------------
# Job validation (pure Python; the schema's one home)
# --------------------------------------------------------------------------------------------
class _Checker:
    """Small helpers raising :class:`JobError` with '<source>: <field> ...' messages."""

    def __init__(self, source):
        self.source = source

    def fail(self, field, what, value):
        raise JobError("job file %s: %s %s, got %r" % (self.source, field, what, value))

    def keys(self, obj, field, required, optional=()):
        if not isinstance(obj, dict):
            self.fail(field, "must be a JSON object", obj)
        missing = [k for k in required if k not in obj]
        if missing:
            self.fail(field, "lacks the required key(s) %s" % ", ".join(missing), sorted(obj))
        unknown = sorted(set(obj) - set(required) - set(optional))
        if unknown:
            allowed = ", ".join(list(required) + list(optional))
            self.fail(field, "has unknown key(s) %s (allowed: %s)" % (", ".join(unknown), allowed),
                      sorted(obj))

    def number(self, value, field, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False):
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
              and math.isfinite(value))
        if ok:
            ok = ((value > lo if lo_open else value >= lo)
                  and (value < hi if hi_open else value <= hi))
        if not ok:
            rng = "%s%s, %s%s" % ("(" if lo_open else "[", lo, hi, ")" if hi_open else "]")
            self.fail(field, "must be a finite number in %s" % rng, value)
        return float(value)

    def integer(self, value, field, lo=0):
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= lo):
            self.fail(field, "must be an integer >= %d" % lo, value)
        return int(value)

    def boolean(self, value, field):
        if not isinstance(value, bool):
            self.fail(field, "must be true or false", value)
        return value

    def string(self, value, field):
        if not isinstance(value, str):
            self.fail(field, "must be a string", value)
        return value

    def vector(self, value, field, n=3, positive=False):
        if not (isinstance(value, (list, tuple)) and len(value) == n):
            self.fail(field, "must be a list of %d numbers" % n, value)
        return [self.number(v, "%s[%d]" % (field, k), lo=0.0 if positive else -math.inf,
                            lo_open=positive) for k, v in enumerate(value)]

    def unit_quaternion(self, value, field):
        q = self.vector(value, field, n=4)
        norm = math.sqrt(sum(c * c for c in q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            self.fail(field, "must be a unit quaternion [w, x, y, z] (| |q| - 1 | <= %g)"
                      % QUATERNION_NORM_TOL, value)
        return q

    def dofs(self, value, field):
        s = self.string(value, field)
        if any(c not in DOF_LETTERS for c in s) or len(set(s)) != len(s):
            self.fail(field, "must be a string of distinct letters from %r" % DOF_LETTERS, value)
        return s


_TOP_REQUIRED = ("format", "case_name", "materials", "bodies", "numerics", "run", "output_dir")
_MATERIAL_KEYS = ("name", "young", "stiffness_ratio", "friction_deg", "density")
_BODY_COMMON = ("shape", "center", "orientation", "velocity", "angular_velocity", "material",
                "blocked_dofs")
_CONTACT_KEYS = ("id1", "id2", "normal", "shear_force", "kn", "ks", "tan_phi")
#: optional keys of a material: contact moments and cohesion (CohFrictMat, yade-facts §2.2)
_ROLLING_KEYS = ("alpha_kr", "alpha_ktw", "eta_roll", "eta_twist", "form")
_COHESION_KEYS = ("normal", "shear", "fragile", "set_on")
ROLLING_FORMS = ("total", "incremental")
COHESION_SET_ON = ("new_contacts", "initial")
#: optional keys of a restart contact of the moment law (refdem.physics_cohesive.MOMENT_FIELDS)
_MOMENT_CONTACT_KEYS = ("ori1_0", "ori2_0", "moment_bending", "moment_twist", "cohesive",
                        "normal_adhesion", "shear_adhesion", "fragile", "unp")
_NUMERICS_REQUIRED = ("dt", "timestepper", "damping", "damp_gravity", "gravity", "verlet_dist")
_RUN_REQUIRED = ("record_every", "record_bodies", "flush_every_s", "monitors")
_MONITOR_KEYS = ("check_every", "max_overlap_fraction", "energy_growth_factor")


def validate_job(job, source="<job>"):
    """Check a job dict against the ``demval-yade-job/1`` schema.

    Parameters
    ----------
    job : dict
        Parsed job file.
    source : str
        Name used in error messages (the job file path).

    Returns
    -------
    dict
        The same job with all numbers as floats/ints, ``contacts`` present (possibly empty),
        ``run.steps`` / ``run.duration`` / ``numerics.gsts_safety`` present (possibly None) and
        ``lab`` present (None, or the checked laboratory protocol of :func:`_validate_lab`).

    Raises
    ------
    JobError
        On the first problem, naming the file, the field and the allowed range.
    """
    c = _Checker(source)
    c.keys(job, "job", _TOP_REQUIRED, ("contacts", "lab", "contact"))
    if job["format"] != JOB_FORMAT:
        c.fail("format", "must be %r" % JOB_FORMAT, job["format"])
    out = {"format": JOB_FORMAT, "case_name": c.string(job["case_name"], "case_name")}

    mats = job["materials"]
    if not (isinstance(mats, list) and mats):
        c.fail("materials", "must be a non-empty list", mats)
    out["materials"] = []
    for k, m in enumerate(mats):
        f = "materials[%d]" % k
        # the linear law needs stiffness_ratio, Hertz-Mindlin poisson (_validate_contact_model)
        c.keys(m, f, _MATERIAL_KEYS[:2] + _MATERIAL_KEYS[3:],
               ("rolling", "cohesion") + _MATERIAL_LAW_KEYS)
        out["materials"].append({
            "rolling": _validate_rolling(c, m.get("rolling"), f + ".rolling"),
            "cohesion": _validate_cohesion(c, m.get("cohesion"), f + ".cohesion"),
            "name": c.string(m["name"], f + ".name"),
            "young": c.number(m["young"], f + ".young", lo=0.0, lo_open=True),
            **_validate_material_law_keys(c, m, f, contact_model_of(job)),
            "friction_deg": c.number(m["friction_deg"], f + ".friction_deg", 0.0, 90.0,
                                     hi_open=True),
            "density": c.number(m["density"], f + ".density", lo=0.0, lo_open=True),
        })
    out["contact"] = _validate_contact_model(c, job.get("contact"), out["materials"])

    for key, sub in (("form", "rolling"), ("set_on", "cohesion")):
        values = set(m[sub][key] for m in out["materials"] if m[sub] is not None)
        if len(values) > 1:
            c.fail("materials[*].%s.%s" % (sub, key), "must be the same for all materials",
                   sorted(values))

    bodies = job["bodies"]
    if not (isinstance(bodies, list) and bodies):
        c.fail("bodies", "must be a non-empty list", bodies)
    out["bodies"] = [_validate_body(c, b, k, len(mats)) for k, b in enumerate(bodies)]

    contacts = job.get("contacts", [])
    if contacts is None:
        contacts = []
    if not isinstance(contacts, list):
        c.fail("contacts", "must be a list", contacts)
    out["contacts"] = [_validate_contact(c, ct, k, len(bodies)) for k, ct in enumerate(contacts)]

    out["numerics"] = _validate_numerics(c, job["numerics"])
    has_lab = job.get("lab") is not None
    out["run"] = _validate_run(c, job["run"], lab=has_lab)
    out["lab"] = _validate_lab(c, job["lab"], out["bodies"]) if has_lab else None
    od = c.string(job["output_dir"], "output_dir")
    if not os.path.isabs(od):
        c.fail("output_dir", "must be an absolute path", od)
    out["output_dir"] = od
    return out


# ---- the contact law: linear (default) or Hertz-Mindlin (MindlinPhys) -------------------------
#: material keys of one law or the other; contact-model keys of a Hertz-Mindlin job
_MATERIAL_LAW_KEYS = ("stiffness_ratio", "poisson")
CONTACT_MODELS = ("linear", "hertz_mindlin")
_MINDLIN_DAMPING_KEYS = ("restitution", "restitution_shear", "beta_n", "beta_s")
#: the job's damping keys -> Ip2_FrictMat_FrictMat_MindlinPhys attributes (MatchMaker values)
MINDLIN_IP2_ATTRIBUTES = {"restitution": "en", "restitution_shear": "es", "beta_n": "betan",
                          "beta_s": "betas"}


def contact_model_of(job):
    """The contact model of a (raw or validated) job: ``job["contact"]["model"]`` or "linear"."""
    contact = job.get("contact") if isinstance(job, dict) else None
    return contact.get("model", "linear") if isinstance(contact, dict) else "linear"


def _validate_material_law_keys(c, m, f, model):
    """stiffness_ratio (linear law) or poisson (Hertz-Mindlin), the other one refused."""
    needed, other = ("poisson", "stiffness_ratio") if model == "hertz_mindlin" else \
        ("stiffness_ratio", "poisson")
    if other in m:
        c.fail(f + "." + other, "is not allowed with contact model %r (it needs %s)" % (model, needed),
               m[other])
    if needed not in m:
        c.fail(f, "lacks the key %s (required by contact model %r)" % (needed, model), sorted(m))
    if needed == "poisson":
        return {"poisson": c.number(m["poisson"], f + ".poisson", -1.0, 0.5, lo_open=True)}
    # poisson = 0 gives ks = 0/0 = NaN in Ip2_FrictMat_FrictMat_FrictPhys (yade-facts §2.1)
    return {"stiffness_ratio": c.number(m["stiffness_ratio"], f + ".stiffness_ratio", lo=0.0, lo_open=True)}


def _validate_contact_model(c, contact, materials):
    """``contact`` = {"model": "linear" | "hertz_mindlin", damping keys of one family}; None = linear."""
    if contact is None:
        return {"model": "linear"}
    c.keys(contact, "contact", ("model",), _MINDLIN_DAMPING_KEYS)
    model = contact["model"]
    if model not in CONTACT_MODELS:
        c.fail("contact.model", "must be one of %s" % ", ".join(CONTACT_MODELS), model)
    out = {"model": model}
    given = [k for k in _MINDLIN_DAMPING_KEYS if k in contact]
    if given and model != "hertz_mindlin":
        c.fail("contact." + given[0], "is only allowed with contact model 'hertz_mindlin'", contact[given[0]])
    if any(k.startswith("restitution") for k in given) and any(k.startswith("beta") for k in given):
        c.fail("contact", "mixes restitution and beta damping keys (give one family)", sorted(given))
    for k in given:
        lo, hi = (0.05, 1.0) if k.startswith("restitution") else (0.0, 10.0)
        out[k] = c.number(contact[k], "contact." + k, lo, hi)
    if model == "hertz_mindlin" and any(m["rolling"] is not None or m["cohesion"] is not None
                                        for m in materials):
        c.fail("materials", "have rolling or cohesion blocks, not allowed with contact model "
               "'hertz_mindlin'", [m["name"] for m in materials])
    return out


def mindlin_ip2_attributes(contact, match_maker):
    """Ip2_FrictMat_FrictMat_MindlinPhys damping attributes of a validated ``contact``:
    ``en``/``es``/``betan``/``betas`` as constant MatchMakers (``match_maker(value)``)."""
    return {MINDLIN_IP2_ATTRIBUTES[k]: match_maker(contact[k]) for k in _MINDLIN_DAMPING_KEYS
            if k in contact}


def hertz_elastic_energies(kno, un, shear_elastic, ks):
    """Elastic energy of Hertz-Mindlin contacts (refdem.laws.hertz_mindlin.elastic_energies):
    (sum 2/5 kno un^(5/2), sum 1/2 |Fe|^2 / ks over ks > 0); (C,), (C,), (C, 3), (C,)."""
    normal = float(np.sum(0.4 * kno * np.power(np.maximum(un, 0.0), 2.5)))
    loaded = ks > 0.0
    fe2 = np.einsum("ij,ij->i", shear_elastic, shear_elastic)
    return normal, 0.5 * float(np.sum(fe2[loaded] / ks[loaded]))


def mindlin_arrays(O):
    """kno, un (C,) and shearElastic (C, 3) of the real (MindlinPhys) interactions."""
    rows = [(i.geom, i.phys) for i in O.interactions if i.isReal]
    return (np.array([p.kno for g, p in rows], dtype=float).reshape(len(rows)),
            np.array([g.penetrationDepth for g, p in rows], dtype=float).reshape(len(rows)),
            vec3_array([p.shearElastic for g, p in rows]))


#: optional keys of a restart contact of the Hertz-Mindlin law (refdem.physics_hertz.HERTZ_FIELDS):
#: MindlinPhys kno, kso and shearElastic (kn, ks are recomputed by the law every step)
MINDLIN_CONTACT_KEYS = ("kno", "kso", "shear_elastic")


def mindlin_restart_arrays(O):
    """kno, kso (C,) and shear_elastic (C, 3) of the real interactions, for restarts."""
    rows = [i.phys for i in O.interactions if i.isReal]
    return {"kno": np.array([p.kno for p in rows], dtype=float).reshape(len(rows)),
            "kso": np.array([p.kso for p in rows], dtype=float).reshape(len(rows)),
            "shear_elastic": vec3_array([p.shearElastic for p in rows])}


#: the label of the Mindlin law, whose energy accumulators (calcEnergy) the recorder reads
MINDLIN_LAW_LABEL = "demval_mindlin"
#: O.energy-like keys the runner adds for the Mindlin law: yade_energy_<key> in the records
MINDLIN_ENERGY_KEYS = ("mindlinFrictionDissip", "mindlinViscousDissip")


def find_law_functor(O, label):
    """The Law2 functor labelled ``label`` in the InteractionLoop of O.engines, or None."""
    for engine in O.engines:
        for functor in getattr(getattr(engine, "lawDispatcher", None), "functors", ()):
            if functor.label == label:
                return functor
    return None


def mindlin_energies(law):
    """The law's accumulators: friction dissipation, normal + shear viscous dissipation [J]."""
    return {"mindlinFrictionDissip": float(law.frictionDissipation),
            "mindlinViscousDissip": float(law.normDampDissip) + float(law.shearDampDissip)}


def _validate_body(c, b, k, n_materials):
    f = "bodies[%d]" % k
    if not isinstance(b, dict):
        c.fail(f, "must be a JSON object", b)
    shape = b.get("shape")
    if shape not in SHAPES:
        c.fail(f + ".shape", "must be one of %s" % ", ".join(SHAPES), shape)
    size_key = "radius" if shape == "sphere" else "half_size"
    c.keys(b, f, _BODY_COMMON + (size_key,), () if shape == "sphere" else ("angular_momentum",))
    out = {
        "shape": shape,
        "center": c.vector(b["center"], f + ".center"),
        "orientation": c.unit_quaternion(b["orientation"], f + ".orientation"),
        "velocity": c.vector(b["velocity"], f + ".velocity"),
        "angular_velocity": c.vector(b["angular_velocity"], f + ".angular_velocity"),
        "material": c.integer(b["material"], f + ".material"),
        "blocked_dofs": c.dofs(b["blocked_dofs"], f + ".blocked_dofs"),
    }
    if out["material"] >= n_materials:
        c.fail(f + ".material", "must be an index into materials (0..%d)" % (n_materials - 1),
               out["material"])
    if shape == "sphere":
        out["radius"] = c.number(b["radius"], f + ".radius", lo=0.0, lo_open=True)
    else:
        out["half_size"] = c.vector(b["half_size"], f + ".half_size", positive=True)
        if b.get("angular_momentum") is not None:
            out["angular_momentum"] = c.vector(b["angular_momentum"], f + ".angular_momentum")
    return out


def _validate_rolling(c, r, f):
    """None, or the checked rolling block (eta_* None = elastic)."""
    if r is None:
        return None
    c.keys(r, f, ("alpha_kr", "alpha_ktw", "form"), ("eta_roll", "eta_twist"))
    out = {"alpha_kr": c.number(r["alpha_kr"], f + ".alpha_kr", lo=0.0, lo_open=True),
           "alpha_ktw": c.number(r["alpha_ktw"], f + ".alpha_ktw", lo=0.0, lo_open=True)}
    for key in ("eta_roll", "eta_twist"):
        out[key] = None if r.get(key) is None else c.number(r[key], f + "." + key, lo=0.0)
    if r["form"] not in ROLLING_FORMS:
        c.fail(f + ".form", "must be one of %s" % ", ".join(ROLLING_FORMS), r["form"])
    out["form"] = r["form"]
    return out


def _validate_cohesion(c, co, f):
    """None, or the checked cohesion block."""
    if co is None:
        return None
    c.keys(co, f, _COHESION_KEYS)
    if co["set_on"] not in COHESION_SET_ON:
        c.fail(f + ".set_on", "must be one of %s" % ", ".join(COHESION_SET_ON), co["set_on"])
    return {"normal": c.number(co["normal"], f + ".normal", lo=0.0),
            "shear": c.number(co["shear"], f + ".shear", lo=0.0),
            "fragile": c.boolean(co["fragile"], f + ".fragile"), "set_on": co["set_on"]}


def _validate_contact(c, ct, k, n_bodies):
    f = "contacts[%d]" % k
    c.keys(ct, f, _CONTACT_KEYS, _MOMENT_CONTACT_KEYS + MINDLIN_CONTACT_KEYS)
    out = {"id1": c.integer(ct["id1"], f + ".id1"), "id2": c.integer(ct["id2"], f + ".id2")}
    for key in ("id1", "id2"):
        if out[key] >= n_bodies:
            c.fail(f + "." + key, "must be a body index (0..%d)" % (n_bodies - 1), out[key])
    if out["id1"] == out["id2"]:
        c.fail(f + ".id2", "must differ from id1", out["id2"])
    out["normal"] = c.vector(ct["normal"], f + ".normal")
    if abs(math.sqrt(sum(v * v for v in out["normal"])) - 1.0) > 1e-6:
        c.fail(f + ".normal", "must be a unit vector", ct["normal"])
    out["shear_force"] = c.vector(ct["shear_force"], f + ".shear_force")
    out["kn"] = c.number(ct["kn"], f + ".kn", lo=0.0, lo_open=True)
    out["ks"] = c.number(ct["ks"], f + ".ks", lo=0.0, lo_open=True)
    out["tan_phi"] = c.number(ct["tan_phi"], f + ".tan_phi", lo=0.0)
    for key in _MOMENT_CONTACT_KEYS:
        if key in ct:
            n = {"ori1_0": 4, "ori2_0": 4, "moment_bending": 3, "moment_twist": 3}.get(key)
            out[key] = c.vector(ct[key], f + "." + key, n=n) if n else c.number(ct[key], f + "." + key)
    for key in MINDLIN_CONTACT_KEYS:
        if key in ct:
            out[key] = (c.vector(ct[key], f + "." + key) if key == "shear_elastic"
                        else c.number(ct[key], f + "." + key, lo=0.0, lo_open=True))
    return out


def _validate_numerics(c, n):
    c.keys(n, "numerics", _NUMERICS_REQUIRED, ("gsts_safety",))
    out = {
        "dt": c.number(n["dt"], "numerics.dt", lo=0.0, lo_open=True),
        "timestepper": n["timestepper"],
        "damping": c.number(n["damping"], "numerics.damping", 0.0, 1.0, hi_open=True),
        "damp_gravity": c.boolean(n["damp_gravity"], "numerics.damp_gravity"),
        "gravity": c.vector(n["gravity"], "numerics.gravity"),
        "verlet_dist": c.number(n["verlet_dist"], "numerics.verlet_dist"),
        "gsts_safety": None,
    }
    if out["timestepper"] not in TIMESTEPPERS:
        c.fail("numerics.timestepper", "must be one of %s" % ", ".join(TIMESTEPPERS),
               out["timestepper"])
    if out["timestepper"] == "global_stiffness":
        if n.get("gsts_safety") is None:
            c.fail("numerics.gsts_safety", "is required with timestepper 'global_stiffness'", None)
        # up to 10 as the case's dt_factor: stability sweeps go past the critical value on purpose
        out["gsts_safety"] = c.number(n["gsts_safety"], "numerics.gsts_safety", 0.0, 10.0,
                                      lo_open=True)
    return out


def _validate_run(c, r, lab=False):
    c.keys(r, "run", _RUN_REQUIRED, ("steps", "duration"))
    steps, duration = r.get("steps"), r.get("duration")
    if lab:
        # the stages set the length; an integer run.steps is an overall cap
        if duration is not None:
            c.fail("run.duration", "must be null in a laboratory job (the stages set the length; "
                   "run.steps may cap it)", duration)
    elif (steps is None) == (duration is None):
        c.fail("run", "needs exactly one of steps / duration (the other null or absent)",
               {"steps": steps, "duration": duration})
    out = {
        "steps": None if steps is None else c.integer(steps, "run.steps"),
        "duration": None if duration is None else c.number(duration, "run.duration", lo=0.0,
                                                           lo_open=True),
        "record_every": c.integer(r["record_every"], "run.record_every", lo=1),
        "record_bodies": c.boolean(r["record_bodies"], "run.record_bodies"),
        "flush_every_s": c.number(r["flush_every_s"], "run.flush_every_s", lo=0.0, lo_open=True),
    }
    m = r["monitors"]
    c.keys(m, "run.monitors", _MONITOR_KEYS)
    out["monitors"] = {
        "check_every": c.integer(m["check_every"], "run.monitors.check_every", lo=1),
        "max_overlap_fraction": c.number(m["max_overlap_fraction"],
                                         "run.monitors.max_overlap_fraction", lo=0.0, lo_open=True),
        "energy_growth_factor": c.number(m["energy_growth_factor"],
                                         "run.monitors.energy_growth_factor", lo=1.0, lo_open=True),
    }
    return out


# --------------------------------------------------------------------------------------------
# Laboratory protocol: schema (the job key "lab"; see the module docstring, "Laboratory runs")
# --------------------------------------------------------------------------------------------
LAB_KINDS = ("triaxial", "biaxial")
#: wall names in TriaxialStressController's internal order (yade-facts §7.1)
LAB_WALLS = ("left", "right", "bottom", "top", "back", "front")
#: axis (0 = x, 1 = y, 2 = z) of each wall of LAB_WALLS
LAB_WALL_AXIS = (0, 0, 1, 1, 2, 2)
LAB_METHODS = ("walls", "growth")
#: per-axis controls; "idle" only for the z axis of a biaxial test
AXIS_CONTROLS = ("stress", "strain_rate", "idle")
#: why a stage ended, in the order the rules are tried
STOP_REASONS = ("steps", "axial_strain", "shear_strain", "unbalanced", "max_steps")
#: TSC defaults of the growth multipliers (pkg/dem/TriaxialStressController.hpp)
TSC_MAX_MULTIPLIER = 1.001
TSC_FINAL_MAX_MULTIPLIER = 1.00001
#: series a laboratory run records besides SERIES_KEYS, each (R,), compression positive
LAB_SERIES_KEYS = ("stage", "strain_x", "strain_y", "strain_z", "strain_axial", "strain_lateral",
                   "strain_vol", "stress_xx", "stress_yy", "stress_zz", "q", "p", "porosity",
                   "coordination", "unbalanced", "lw_xx", "lw_yy", "lw_zz", "lw_xy", "lw_xz",
                   "lw_yz")
#: YADE's own unbalancedForce() at the same records (a cross-check of the "unbalanced" series)
LAB_DIAGNOSTIC_KEYS = ("yade_unbalanced_force",)
#: relative tolerance on thickness == 2 half_size of a wall along its axis
WALL_THICKNESS_RTOL = 1e-9

_LAB_KEYS = ("kind", "walls", "thickness", "stress_update_every", "stages")
_STAGE_REQUIRED = ("name", "control", "method", "max_vel", "stress_damping", "strain_damping",
                   "record_every", "stop")
_STAGE_OPTIONAL = ("max_multiplier", "final_max_multiplier", "friction_deg")
_STOP_OPTIONAL = ("steps", "axial_strain", "unbalanced", "stress_tolerance")


def _validate_lab(c, lab, bodies):
    """Check the laboratory protocol (lab contract of issue 4) against the job's bodies.

    Returns a dict with the same keys plus ``wall_ids`` (6 body ids in :data:`LAB_WALLS` order),
    every stage complete (optional keys filled: multipliers with TSC's defaults, absent
    ``friction_deg`` and stop rules as None) and ``disc_mass`` (bool, default False).
    """
    if isinstance(lab, dict) and lab.get("kind") == "shear":
        return _validate_shear_lab(c, lab, bodies)
    c.keys(lab, "lab", _LAB_KEYS, ("disc_mass",))
    kind = lab["kind"]
    if kind not in LAB_KINDS:
        c.fail("lab.kind", "must be one of %s" % ", ".join(LAB_KINDS), kind)
    out = {"kind": kind,
           "thickness": c.number(lab["thickness"], "lab.thickness", lo=0.0, lo_open=True),
           "stress_update_every": c.integer(lab["stress_update_every"],
                                            "lab.stress_update_every", lo=1),
           "disc_mass": c.boolean(lab.get("disc_mass", False), "lab.disc_mass")}
    if out["disc_mass"] and kind != "biaxial":
        c.fail("lab.disc_mass", "is only allowed for kind 'biaxial'", True)
    out["walls"], out["wall_ids"] = _validate_lab_walls(c, lab["walls"], bodies, out["thickness"])
    spheres = [k for k, b in enumerate(bodies) if b["shape"] == "sphere"]
    if not spheres:
        c.fail("bodies", "must contain at least one sphere in a laboratory job", len(bodies))
    if kind == "biaxial":
        for k in spheres:
            if not all(d in bodies[k]["blocked_dofs"] for d in "zXY"):
                c.fail("bodies[%d].blocked_dofs" % k, "must block z, X and Y in a biaxial test "
                       "(spheres move in the x-y plane and spin about z)",
                       bodies[k]["blocked_dofs"])
    stages = lab["stages"]
    if not (isinstance(stages, list) and stages):
        c.fail("lab.stages", "must be a non-empty list", stages)
    out["stages"] = [_validate_stage(c, st, "lab.stages[%d]" % k, kind)
                     for k, st in enumerate(stages)]
    return out


def _validate_lab_walls(c, walls, bodies, thickness):
    c.keys(walls, "lab.walls", LAB_WALLS)
    ids = [c.integer(walls[name], "lab.walls." + name) for name in LAB_WALLS]
    for name, i in zip(LAB_WALLS, ids):
        f = "lab.walls." + name
        if i >= len(bodies):
            c.fail(f, "must be a body index (0..%d)" % (len(bodies) - 1), i)
        b = bodies[i]
        if b["shape"] != "box":
            c.fail(f, "must be the id of a box (body %d is a %s)" % (i, b["shape"]), i)
        if sorted(b["blocked_dofs"]) != sorted(DOF_LETTERS):
            c.fail("bodies[%d].blocked_dofs" % i, "must be 'xyzXYZ' for the %s wall" % name,
                   b["blocked_dofs"])
        if max(abs(b["orientation"][0]) - 1.0, *map(abs, b["orientation"][1:])) > 1e-12:
            c.fail("bodies[%d].orientation" % i, "must be [1, 0, 0, 0] (axis-aligned %s wall)"
                   % name, b["orientation"])
        half = b["half_size"][LAB_WALL_AXIS[LAB_WALLS.index(name)]]
        if abs(2.0 * half - thickness) > WALL_THICKNESS_RTOL * thickness:
            c.fail("lab.thickness", "must equal 2 x half_size of the %s wall along its axis "
                   "(%r)" % (name, 2.0 * half), thickness)
    if len(set(ids)) != 6:
        c.fail("lab.walls", "must name 6 different bodies", walls)
    for a, (lo, hi) in enumerate(((0, 1), (2, 3), (4, 5))):
        inner = bodies[ids[hi]]["center"][a] - bodies[ids[lo]]["center"][a] - thickness
        if not inner > 0.0:
            c.fail("lab.walls", "%s/%s: centre distance minus thickness along %s must be > 0"
                   % (LAB_WALLS[lo], LAB_WALLS[hi], "xyz"[a]), inner)
    return {name: i for name, i in zip(LAB_WALLS, ids)}, ids


def _validate_stage(c, st, f, kind):
    c.keys(st, f, _STAGE_REQUIRED, _STAGE_OPTIONAL)
    out = {"name": c.string(st["name"], f + ".name")}
    ctrl = st["control"]
    if not (isinstance(ctrl, list) and len(ctrl) == 3):
        c.fail(f + ".control", "must be a list of 3 [kind, value] pairs (axes x, y, z)", ctrl)
    out["control"] = []
    for a, pair in enumerate(ctrl):
        fa = "%s.control[%d]" % (f, a)
        if not (isinstance(pair, list) and len(pair) == 2):
            c.fail(fa, "must be a [kind, value] pair", pair)
        what = pair[0]
        idle_axis = kind == "biaxial" and a == 2
        if idle_axis:
            if what != "idle":
                c.fail(fa, "must be ['idle', 0] (the z walls of a biaxial test never move)", pair)
            value = c.number(pair[1], fa + "[1]", 0.0, 0.0)
        elif what == "stress":
            value = c.number(pair[1], fa + "[1]", lo=0.0, lo_open=True)   # [Pa], compression +
        elif what == "strain_rate":
            value = c.number(pair[1], fa + "[1]")                       # [1/s], compression +
        else:
            c.fail(fa + "[0]", "must be 'stress' or 'strain_rate' for axis %s of a %s test"
                   % ("xyz"[a], kind), what)
        out["control"].append([what, value])
    method = st["method"]
    if method not in LAB_METHODS:
        c.fail(f + ".method", "must be one of %s" % ", ".join(LAB_METHODS), method)
    if method == "growth" and any(w == "strain_rate" for w, _ in out["control"]):
        c.fail(f + ".method", "'growth' needs every active axis stress-controlled",
               out["control"])
    out["method"] = method
    out["max_vel"] = c.number(st["max_vel"], f + ".max_vel", lo=0.0, lo_open=True)
    out["stress_damping"] = c.number(st["stress_damping"], f + ".stress_damping", 0.0, 1.0,
                                     hi_open=True)
    out["strain_damping"] = c.number(st["strain_damping"], f + ".strain_damping", 0.0, 1.0,
                                     hi_open=True)
    mm = st.get("max_multiplier")
    out["max_multiplier"] = (TSC_MAX_MULTIPLIER if mm is None else
                             c.number(mm, f + ".max_multiplier", 1.0, 1.1, lo_open=True))
    fm = st.get("final_max_multiplier")
    out["final_max_multiplier"] = (TSC_FINAL_MAX_MULTIPLIER if fm is None else
                                   c.number(fm, f + ".final_max_multiplier", 1.0,
                                            out["max_multiplier"], lo_open=True))
    if out["final_max_multiplier"] > out["max_multiplier"]:
        c.fail(f + ".final_max_multiplier", "must be <= max_multiplier (%r)"
               % out["max_multiplier"], out["final_max_multiplier"])
    phi = st.get("friction_deg")
    out["friction_deg"] = None if phi is None else c.number(phi, f + ".friction_deg", 0.0, 90.0,
                                                            hi_open=True)
    out["record_every"] = c.integer(st["record_every"], f + ".record_every", lo=1)
    out["stop"] = _validate_stop(c, st["stop"], f + ".stop")
    return out


def _validate_stop(c, stop, f):
    c.keys(stop, f, ("max_steps",), _STOP_OPTIONAL)
    get = lambda k: stop.get(k)     # noqa: E731  (absent == null)
    out = {"max_steps": c.integer(stop["max_steps"], f + ".max_steps", lo=1),
           "steps": None if get("steps") is None else c.integer(get("steps"), f + ".steps", lo=1),
           "axial_strain": None if get("axial_strain") is None else
           c.number(get("axial_strain"), f + ".axial_strain", 0.0, 1.0, lo_open=True,
                    hi_open=True),
           "unbalanced": None if get("unbalanced") is None else
           c.number(get("unbalanced"), f + ".unbalanced", lo=0.0, lo_open=True),
           "stress_tolerance": None if get("stress_tolerance") is None else
           c.number(get("stress_tolerance"), f + ".stress_tolerance", lo=0.0, lo_open=True)}
    if (out["unbalanced"] is None) != (out["stress_tolerance"] is None):
        c.fail(f, "needs unbalanced and stress_tolerance together (or neither)",
               {"unbalanced": get("unbalanced"), "stress_tolerance": get("stress_tolerance")})
    return out


# --------------------------------------------------------------------------------------------
# Physics of the records (NumPy, no YADE)
# --------------------------------------------------------------------------------------------
def quat_rotate(q, v):
    """Rotate vectors by unit quaternions.

    q : (N, 4) w, x, y, z;  v : (N, 3)  ->  (N, 3)  R(q) v
    (v' = v + 2w (u x v) + 2 u x (u x v), u = (x, y, z)).
    """
    w = q[:, :1]
    u = q[:, 1:]
    uv = np.cross(u, v)
    return v + 2.0 * w * uv + 2.0 * np.cross(u, uv)


def kinetic_energy(mass, inertia, vel, angvel, ori):
    """Translational and rotational kinetic energy of all bodies.

    mass (N,), inertia (N, 3) principal moments in the body frame, vel (N, 3), angvel (N, 3)
    in the global frame, ori (N, 4) w, x, y, z.  Returns (E_trans, E_rot) as floats:
    E_trans = Σ ½ m v·v,  E_rot = Σ ½ ω'·(I ω') with ω' = R(q)ᵀ ω the body-frame angular velocity.
    """
    conj = ori * np.array([1.0, -1.0, -1.0, -1.0])
    w_body = quat_rotate(conj, angvel)
    e_trans = 0.5 * float(np.sum(mass * np.einsum("ij,ij->i", vel, vel)))
    e_rot = 0.5 * float(np.sum(inertia * w_body * w_body))
    return e_trans, e_rot


def elastic_energies(kn, ks, fn, fs):
    """Elastic energy stored in the linear contact springs (yade-facts §3.1).

    kn, ks (C,) [N/m], fn, fs (C, 3) normal and shear force [N].
    Returns (Σ ½ |Fn|²/kn, Σ ½ |Fs|²/ks); contacts with ks = 0 store no shear energy.
    """
    if len(kn) == 0:
        return 0.0, 0.0
    e_n = 0.5 * float(np.sum(np.einsum("ij,ij->i", fn, fn) / kn))
    fs2 = np.einsum("ij,ij->i", fs, fs)
    e_s = 0.5 * float(np.sum(np.divide(fs2, ks, out=np.zeros_like(fs2), where=ks > 0)))
    return e_n, e_s


def capped_potential(angle, stiffness, limit, capped):
    """Potential of a total-form moment min(k |angle|, limit): 1/2 k angle^2 below the cap,
    limit |angle| - limit^2/(2k) above it (the form is reversible, refdem.laws.cohesion_moment)."""
    angle = np.abs(angle)
    with np.errstate(divide="ignore", invalid="ignore"):
        above = limit * angle - 0.5 * limit ** 2 / stiffness
    return np.where(capped & (stiffness * angle > limit), above, 0.5 * stiffness * angle ** 2)


def rolling_elastic_energy(form, m):
    """Elastic energy of the contact moments [J] from :func:`moment_arrays` ``m``: incremental
    form 1/2 |Mb|^2/kr + 1/2 |Mt|^2/ktw, total form the capped potential of the rotation; only
    contacts with the moment law count."""
    return float(np.sum(contact_rolling_energies(form, m)))


def contact_rolling_energies(form, m):
    """Per-contact elastic energy of the moments (C,) [J] (see :func:`rolling_elastic_energy`;
    0 where the moment law is off), refdem's history field ``rolling_energy``."""
    on = m["moment_law"]
    out = np.zeros(len(on))
    if not on.any():
        return out
    kr, ktw = m["kr"][on], m["ktw"][on]
    if form == "incremental":
        mb, mt = m["moment_bending"][on], m["moment_twist"][on]
        with np.errstate(divide="ignore", invalid="ignore"):
            e = 0.5 * (np.where(kr > 0, np.einsum("ij,ij->i", mb, mb) / kr, 0.0)
                       + np.where(ktw > 0, np.einsum("ij,ij->i", mt, mt) / ktw, 0.0))
    else:
        fn = np.sqrt(np.einsum("ij,ij->i", m["fn"][on], m["fn"][on]))
        roll, tw = m["max_roll"][on], m["max_twist"][on]
        bend = np.sqrt(np.einsum("ij,ij->i", m["bending"][on], m["bending"][on]))
        e = (capped_potential(bend, kr, roll * fn, roll >= 0)
             + capped_potential(m["twist"][on], ktw, tw * fn, tw >= 0))
    out[on] = e
    return out


def first_nonfinite(arrays):
    """First (body id, quantity name) whose value is not finite, or None.

    arrays : dict name -> (N, k) array, checked in the dict's order.
    """
    for name, a in arrays.items():
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            return int(np.argmax(bad)), name
    return None


def worst_overlap(un, r1, r2):
    """Largest relative overlap un / min(r1, r2) over contacts.

    un, r1, r2 : (C,) penetration depth and the two contact radii (for a box contact both are the
    sphere radius).  Returns (index, fraction), or (None, 0.0) without contacts.
    """
    if len(un) == 0:
        return None, 0.0
    frac = un / np.minimum(r1, r2)
    k = int(np.argmax(frac))
    return k, float(frac[k])


#: escape monitor, as refdem.monitors: contained scenes: a sphere centre this many largest diameters outside the walls' box escapes
CONTAINED_MARGIN_DIAMETERS = 1.0


def box_extents(pos, half_size, ori):
    """(lo, hi) (B, 3) axis-aligned bounds of each box: pos, half_size (B, 3), ori (B, 4) w, x, y, z.

    The half extent along global axis i is sum_j |R_ij| h_j (column j of R = R e_j).
    """
    ext = np.zeros_like(pos)
    for j in range(3):
        e = np.zeros_like(pos)
        e[:, j] = half_size[:, j]
        ext += np.abs(quat_rotate(ori, e))
    return pos - ext, pos + ext


def box_bounds(pos, half_size, ori):
    """(lo, hi) (3,) axis-aligned bounds of all the boxes together (see :func:`box_extents`)."""
    lo, hi = box_extents(pos, half_size, ori)
    return lo.min(axis=0), hi.max(axis=0)


def closes_every_side(box_lo, box_hi, centres):
    """Do boxes (bounds (B, 3), (B, 3)) close the points ``centres`` (S, 3) in on all six sides?
    (refdem.monitors.closes_every_side: side +-a is closed by a box wholly beyond the extreme
    centre along a that spans the centres' range along the two other axes.)"""
    c_lo, c_hi = centres.min(axis=0), centres.max(axis=0)
    for a in range(3):
        others = [k for k in range(3) if k != a]
        spans = np.all((box_lo[:, others] <= c_lo[others]) & (box_hi[:, others] >= c_hi[others]),
                       axis=1)
        if not (spans & (box_hi[:, a] <= c_lo[a])).any() or \
                not (spans & (box_lo[:, a] >= c_hi[a])).any():
            return False
    return True


class EscapeDomain:
    """Where the spheres must stay (the rule of refdem.monitors.EscapeDomain, from the job's bodies).

    Only closed scenes (boxes closing the initial sphere centres in on every side:
    :func:`closes_every_side`) are checked: a sphere escapes more than CONTAINED_MARGIN_DIAMETERS largest diameters outside
    the *current* box bounds. In open scenes bodies may fly anywhere.
    """

    def __init__(self, bodies):
        self.is_sphere = np.array([b["shape"] == "sphere" for b in bodies], dtype=bool)
        pos = np.array([b["center"] for b in bodies], dtype=float).reshape(-1, 3)
        ori = np.array([b["orientation"] for b in bodies], dtype=float).reshape(-1, 4)
        r = np.array([b.get("radius", 0.0) if s else 0.0 for b, s in zip(bodies, self.is_sphere)])
        self.half_size = np.array([b["half_size"] if not s else (0.0, 0.0, 0.0)
                                   for b, s in zip(bodies, self.is_sphere)], dtype=float).reshape(-1, 3)
        s, boxes = self.is_sphere, ~self.is_sphere
        self.box_ids = np.flatnonzero(boxes)
        self.margin = CONTAINED_MARGIN_DIAMETERS * 2.0 * float(r[s].max()) if s.any() else 0.0
        self.contained = False
        if len(self.box_ids) >= 2 and s.any():
            blo, bhi = box_extents(pos[boxes], self.half_size[boxes], ori[boxes])
            self.contained = bool(closes_every_side(blo, bhi, pos[s]))

    def check(self, step, pos, ori):
        """None, or the message naming the sphere farthest outside and by how much."""
        if not self.contained:
            return None
        b = self.box_ids
        lo, hi = box_bounds(pos[b], self.half_size[b], ori[b])
        lo, hi = lo - self.margin, hi + self.margin
        out = np.maximum(lo - pos, 0.0) + np.maximum(pos - hi, 0.0)
        dist = np.where(self.is_sphere, np.sqrt((out * out).sum(axis=1)), 0.0)
        i = int(np.argmax(dist))
        if not dist[i] > 0.0:
            return None
        return ("step %d: sphere %d left the walls: its centre %s is %.4g m outside the walls' "
                "bounding box grown by %.4g m (lo %s, hi %s)"
                % (step, i, list(pos[i]), dist[i], self.margin, list(lo), list(hi)))


# --------------------------------------------------------------------------------------------
# Laboratory measurements (NumPy, no YADE; compression positive throughout)
# --------------------------------------------------------------------------------------------
def lab_box_size(pos, wall_ids, thickness):
    """Inner size of the wall box.

    pos : (N, 3) body positions; wall_ids : 6 ids in LAB_WALLS order; thickness : wall thickness.
    Returns (3,) [w, h, d] = centre distance of opposite walls - thickness (TSC width, height,
    depth, yade-facts §7.1).
    """
    p = pos[np.asarray(wall_ids)]
    return np.array([p[1, 0] - p[0, 0], p[3, 1] - p[2, 1], p[5, 2] - p[4, 2]]) - thickness


def lab_strains(size, size0):
    """Logarithmic strains, shortening positive: e_i = -ln(L_i / L0_i).  (3,), (3,) -> (3,)"""
    return -np.log(np.asarray(size, float) / np.asarray(size0, float))


def wall_stresses(wall_forces, size):
    """Normal stress on each pair of opposite walls, compression positive.

    wall_forces : (6, 3) contact force ON each wall (``O.forces.f``), LAB_WALLS order;
    size : (3,) inner size [w, h, d].  Returns (3,) [σxx, σyy, σzz] with
    σ_ii = (F_minus,i - F_plus,i) / (2 A_i), F = force of the wall on the sample (= -f),
    A = (h d, w d, w h): the mean of TSC's two wall stresses of that axis with the sign flipped.
    """
    f = np.asarray(wall_forces, float)
    w, h, d = size
    area = np.array([h * d, w * d, w * h])
    axis = np.arange(3)
    return (f[2 * axis + 1, axis] - f[2 * axis, axis]) / (2.0 * area)


def love_weber_stress(pos, is_sphere, id1, id2, force2, point, volume):
    """Love–Weber stress of the sample, compression positive.

    σ = (1/V) Σ_c sym(f_c ⊗ l_c) over sphere–sphere contacts (l = x2 - x1, f = force on body 2)
    and sphere–box contacts (l = sphere centre - contact point, f = force on the sphere); a
    pushing contact has f ∥ l, hence positive.

    pos : (N, 3); is_sphere : (N,) bool; id1, id2 : (C,) int; force2 : (C, 3) Fn + Fs, the force
    on body 2 (yade-facts §3.1); point : (C, 3) contact points; volume : V [m³].
    Returns (3, 3).
    """
    id1, id2 = np.asarray(id1, np.int64), np.asarray(id2, np.int64)
    if len(id1) == 0:
        return np.zeros((3, 3))
    s1, s2 = is_sphere[id1], is_sphere[id2]
    branch = np.zeros((len(id1), 3))
    f = np.zeros((len(id1), 3))
    ss = s1 & s2
    branch[ss] = pos[id2[ss]] - pos[id1[ss]]
    f[ss] = force2[ss]
    box1 = ~s1 & s2                     # the usual sphere–box order: id1 = box (yade-facts §1.3)
    branch[box1] = pos[id2[box1]] - point[box1]
    f[box1] = force2[box1]
    box2 = s1 & ~s2
    branch[box2] = pos[id1[box2]] - point[box2]
    f[box2] = -force2[box2]
    t = np.einsum("ci,cj->ij", f, branch)
    return 0.5 * (t + t.T) / volume


def unbalanced_force(force, mass, gravity, dynamic, contact_force):
    """YADE's unbalancedForce (yade-facts §7.6, Shop::unbalancedForce).

    mean over dynamic bodies of |f + m g| / mean over real contacts of |Fn + Fs|.
    force : (N, 3); mass : (N,); gravity : (3,); dynamic : (N,) bool (not all DOFs blocked);
    contact_force : (C, 3) Fn + Fs.  NaN without contacts or dynamic bodies.
    """
    if len(contact_force) == 0 or not np.any(dynamic):
        return math.nan
    num = np.linalg.norm(force[dynamic] + mass[dynamic, None] * np.asarray(gravity), axis=1)
    den = np.linalg.norm(contact_force, axis=1).mean()
    return float(num.mean() / den) if den > 0 else math.nan


def coordination_number(id1, id2, fn, is_sphere):
    """2 x (sphere–sphere contacts with |Fn| > 0) / number of spheres.

    id1, id2 : (C,); fn : (C, 3) normal forces; is_sphere : (N,) bool.
    """
    id1, id2 = np.asarray(id1, np.int64), np.asarray(id2, np.int64)
    n_spheres = int(np.count_nonzero(is_sphere))
    if len(id1) == 0:
        return 0.0
    live = is_sphere[id1] & is_sphere[id2] & np.any(fn != 0.0, axis=1)
    return 2.0 * int(np.count_nonzero(live)) / n_spheres


def lab_porosity(kind, radii, size):
    """Porosity of the sample in the wall box.

    triaxial: 1 - Σ 4/3 π r³ / (w h d);  biaxial: 1 - Σ π r² / (w h) (discs, 2D).
    radii : (S,) current sphere radii; size : (3,) [w, h, d].
    """
    w, h, d = size
    if kind == "biaxial":
        return float(1.0 - np.sum(np.pi * radii ** 2) / (w * h))
    return float(1.0 - np.sum(4.0 / 3.0 * np.pi * radii ** 3) / (w * h * d))


def invariants(kind, stress):
    """(q, p) from the axial-axis-y wall stresses [σxx, σyy, σzz].

    triaxial: q = σyy - (σxx + σzz)/2, p = (σxx + σyy + σzz)/3;
    biaxial:  q = σyy - σxx,          p = (σxx + σyy)/2.
    """
    sxx, syy, szz = stress
    if kind == "biaxial":
        return float(syy - sxx), float(0.5 * (sxx + syy))
    return float(syy - 0.5 * (sxx + szz)), float((sxx + syy + szz) / 3.0)


def lab_series(kind, stage, wall_ids, thickness, size0, pos, force, radii, is_sphere, mass,
               dynamic, gravity, contacts):
    """One row of the laboratory series (LAB_SERIES_KEYS) from a state, compression positive.

    stage : stage index; wall_ids : 6 ids (LAB_WALLS order); thickness : wall thickness;
    size0 : (3,) inner box size at the run start; pos, force : (N, 3) positions and forces of
    all bodies; radii : (S,) sphere radii; is_sphere, dynamic : (N,) bool; mass : (N,);
    gravity : (3,); contacts : real contacts, dict with id1, id2 (C,) and fn, fs, point (C, 3)
    (:func:`contact_arrays`). V = w h d (biaxial: w h times the z inner distance).
    """
    size = lab_box_size(pos, wall_ids, thickness)
    e = lab_strains(size, size0)
    sig = wall_stresses(force[np.asarray(wall_ids)], size)
    q, p = invariants(kind, sig)
    f2 = contacts["fn"] + contacts["fs"]
    w, h, d = size
    lw = love_weber_stress(pos, is_sphere, contacts["id1"], contacts["id2"], f2,
                           contacts["point"], w * h * d)
    lateral = e[0] if kind == "biaxial" else 0.5 * (e[0] + e[2])
    vol = e[0] + e[1] if kind == "biaxial" else e[0] + e[1] + e[2]
    return {
        "stage": stage, "strain_x": e[0], "strain_y": e[1], "strain_z": e[2],
        "strain_axial": e[1], "strain_lateral": lateral, "strain_vol": vol,
        "stress_xx": sig[0], "stress_yy": sig[1], "stress_zz": sig[2], "q": q, "p": p,
        "porosity": lab_porosity(kind, radii, size),
        "coordination": coordination_number(contacts["id1"], contacts["id2"], contacts["fn"],
                                            is_sphere),
        "unbalanced": unbalanced_force(force, mass, gravity, dynamic, f2),
        "lw_xx": lw[0, 0], "lw_yy": lw[1, 1], "lw_zz": lw[2, 2], "lw_xy": lw[0, 1],
        "lw_xz": lw[0, 2], "lw_yz": lw[1, 2],
    }


# --------------------------------------------------------------------------------------------
# Laboratory protocol: TSC settings and stages (pure Python)
# --------------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------------
# Simple-shear box (lab kind "shear"; see the module docstring, "Simple-shear box")
# --------------------------------------------------------------------------------------------
#: stage controls of the shear box and the YADE engine each one drives
SHEAR_CONTROLS = {"compression": "KinemCTDEngine", "cnl": "KinemCNLEngine",
                  "cnd": "KinemCNDEngine"}
#: why a shear stage ended, in the order the rules are tried
SHEAR_STOP_REASONS = ("steps", "shear_strain", "unbalanced", "max_steps")
#: series a shear run records besides SERIES_KEYS, each (R,), compression positive
SHEAR_SERIES_KEYS = ("stage", "shear_disp", "shear_strain", "normal_stress", "shear_stress",
                     "shear_stress_top", "shear_stress_bottom", "stress_ratio", "height",
                     "porosity", "coordination", "unbalanced", "lw_xx", "lw_yy", "lw_zz",
                     "lw_xy", "lw_xz", "lw_yz")
#: sub-directory of output_dir that receives the Kinem engines' .xml snapshots (deleted at the end)
KINEM_SNAPSHOT_DIR = "kinem_snapshots"
_SHEAR_NEEDS = {"compression": ("normal_stress", "speed"), "cnl": ("shear_speed",),
                "cnd": ("shear_speed",)}
_SHEAR_STAGE_REQUIRED = ("name", "control", "record_every", "stop")
_SHEAR_STAGE_OPTIONAL = ("normal_stress", "speed", "shear_speed", "max_vel", "wall_damping",
                         "friction_deg")
_SHEAR_STOP_OPTIONAL = ("steps", "shear_strain", "unbalanced", "stress_tolerance")


def _validate_shear_lab(c, lab, bodies):
    """Check a lab protocol of kind "shear" (six plates in LAB_WALLS order, the stages).

    Returns the lab dict with ``wall_ids``, every stage complete (absent keys None, ``max_vel``
    1.0 and ``wall_damping`` 0.2 by default as in KinemSimpleShearBox) and ``disc_mass`` False.
    """
    c.keys(lab, "lab", ("kind", "walls", "thickness", "stages"))
    out = {"kind": "shear", "disc_mass": False,
           "thickness": c.number(lab["thickness"], "lab.thickness", lo=0.0, lo_open=True)}
    out["walls"], out["wall_ids"] = _validate_lab_walls(c, lab["walls"], bodies, out["thickness"])
    if not any(b["shape"] == "sphere" for b in bodies):
        c.fail("bodies", "must contain at least one sphere in a laboratory job", len(bodies))
    stages = lab["stages"]
    if not (isinstance(stages, list) and stages):
        c.fail("lab.stages", "must be a non-empty list", stages)
    out["stages"] = [_validate_shear_stage(c, st, "lab.stages[%d]" % k)
                     for k, st in enumerate(stages)]
    return out


def _validate_shear_stage(c, st, f):
    c.keys(st, f, _SHEAR_STAGE_REQUIRED, _SHEAR_STAGE_OPTIONAL)
    out = {"name": c.string(st["name"], f + ".name")}
    control = st["control"]
    if control not in SHEAR_CONTROLS:
        c.fail(f + ".control", "must be one of %s" % ", ".join(SHEAR_CONTROLS), control)
    out["control"] = control
    for key in ("normal_stress", "speed", "shear_speed"):
        value = st.get(key)
        if key in _SHEAR_NEEDS[control]:
            if value is None:
                c.fail(f + "." + key, "is required by a %r stage (> 0)" % control, value)
            out[key] = c.number(value, f + "." + key, lo=0.0, lo_open=True)
        elif value is not None:
            c.fail(f + "." + key, "is not used by a %r stage" % control, value)
        else:
            out[key] = None
    mv, wd = st.get("max_vel"), st.get("wall_damping")
    out["max_vel"] = 1.0 if mv is None else c.number(mv, f + ".max_vel", lo=0.0, lo_open=True)
    out["wall_damping"] = 0.2 if wd is None else c.number(wd, f + ".wall_damping", 0.0, 1.0,
                                                          hi_open=True)
    phi = st.get("friction_deg")
    out["friction_deg"] = None if phi is None else c.number(phi, f + ".friction_deg", 0.0, 90.0,
                                                            hi_open=True)
    out["record_every"] = c.integer(st["record_every"], f + ".record_every", lo=1)
    stop = st["stop"]
    c.keys(stop, f + ".stop", ("max_steps",), _SHEAR_STOP_OPTIONAL)
    get = lambda k: stop.get(k)     # noqa: E731  (absent == null)
    s = {"max_steps": c.integer(stop["max_steps"], f + ".stop.max_steps", lo=1),
         "steps": None if get("steps") is None else c.integer(get("steps"), f + ".stop.steps", lo=1),
         "shear_strain": None if get("shear_strain") is None else
         c.number(get("shear_strain"), f + ".stop.shear_strain", 0.0, 1.0, lo_open=True),
         "unbalanced": None if get("unbalanced") is None else
         c.number(get("unbalanced"), f + ".stop.unbalanced", lo=0.0, lo_open=True),
         "stress_tolerance": None if get("stress_tolerance") is None else
         c.number(get("stress_tolerance"), f + ".stop.stress_tolerance", lo=0.0, lo_open=True)}
    if (s["unbalanced"] is None) != (s["stress_tolerance"] is None):
        c.fail(f + ".stop", "needs unbalanced and stress_tolerance together (or neither)",
               {"unbalanced": get("unbalanced"), "stress_tolerance": get("stress_tolerance")})
    if control == "compression" and s["shear_strain"] is not None:
        c.fail(f + ".stop.shear_strain", "is not a rule of a compression stage", s["shear_strain"])
    if control != "compression" and s["unbalanced"] is not None:
        c.fail(f + ".stop.unbalanced", "is a rule of compression stages only", s["unbalanced"])
    out["stop"] = s
    return out


def shear_contact_area(pos, half_size):
    """KinemSimpleShearBox Scontact: (x_right - e_x - x_left - e_x)(z_front - e_z - z_back - e_z).

    pos, half_size : (6, 3) centres and half sizes of the plates in LAB_WALLS order [m] -> m².
    """
    x_left, x_right = pos[0, 0] + half_size[0, 0], pos[1, 0] - half_size[1, 0]
    z_back, z_front = pos[4, 2] + half_size[4, 2], pos[5, 2] - half_size[5, 2]
    return float((x_right - x_left) * (z_front - z_back))


def shear_series(stage, wall_ids, thickness, half_size, x_top0, height0, pos, force, radii,
                 is_sphere, mass, dynamic, gravity, contacts):
    """One row of SHEAR_SERIES_KEYS from a state, compression positive.

    half_size : (6, 3) plate half sizes; x_top0, height0 : top-plate x and inner height at the
    run start; the rest as :func:`lab_series`. normal_stress = F_top,y / S; shear_stress = mean of
    -F_top,x / S and F_bottom,x / S (F = contact force on the plate, positive when resisting the
    +x shear); stress_ratio = shear_stress / normal_stress; V = S x height.
    """
    ids = np.asarray(wall_ids)
    p, f = pos[ids], force[ids]
    area = shear_contact_area(p, np.asarray(half_size, float))
    height = float(p[3, 1] - p[2, 1] - thickness)
    normal = float(f[3, 1]) / area
    tau_top, tau_bottom = -float(f[3, 0]) / area, float(f[2, 0]) / area
    tau = 0.5 * (tau_top + tau_bottom)
    volume = area * height
    f2 = contacts["fn"] + contacts["fs"]
    lw = love_weber_stress(pos, is_sphere, contacts["id1"], contacts["id2"], f2,
                           contacts["point"], volume)
    disp = float(p[3, 0]) - x_top0
    return {
        "stage": stage, "shear_disp": disp, "shear_strain": disp / height0,
        "normal_stress": normal, "shear_stress": tau, "shear_stress_top": tau_top,
        "shear_stress_bottom": tau_bottom,
        "stress_ratio": tau / normal if normal != 0.0 else math.nan, "height": height,
        "porosity": float(1.0 - np.sum(4.0 / 3.0 * np.pi * radii ** 3) / volume),
        "coordination": coordination_number(contacts["id1"], contacts["id2"], contacts["fn"],
                                            is_sphere),
        "unbalanced": unbalanced_force(force, mass, gravity, dynamic, f2),
        "lw_xx": lw[0, 0], "lw_yy": lw[1, 1], "lw_zz": lw[2, 2], "lw_xy": lw[0, 1],
        "lw_xz": lw[0, 2], "lw_yz": lw[1, 2],
    }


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
        if st["control"] == "compression":     # targetSigma in kPa (yade-facts §7.4)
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


# --------------------------------------------------------------------------------------------
# Atomic output
# --------------------------------------------------------------------------------------------
def umask_mode():
    """The mode the user's umask gives a new file (mkstemp's own is 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _atomic_write(path, write):
    """Write via ``write(fileobj)`` to a temporary file next to ``path``, then os.replace it
    (with the umask's mode, like any other file the user creates)."""
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=d)
    os.fchmod(fd, umask_mode())
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path, obj):
    """Atomically write ``obj`` as JSON (NaN/inf written as null-free JSON is not allowed)."""
    data = json.dumps(obj, indent=1, allow_nan=False).encode("utf-8")
    _atomic_write(path, lambda fh: fh.write(data))


def save_npz_atomic(path, arrays):
    """Atomically write a dict of arrays as an uncompressed .npz file."""
    _atomic_write(path, lambda fh: np.savez(fh, **arrays))


def _json_float(x):
    """Float for JSON; non-finite values become None (JSON has no NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _json_list(a):
    return [_json_float(x) for x in a]


# --------------------------------------------------------------------------------------------
# Records container
# --------------------------------------------------------------------------------------------
class Recorder:
    """Collects records in memory and turns them into the arrays of records.npz.

    Each record is a dict of series scalars (SERIES_KEYS + ``extra_keys``, e.g. the laboratory
    series), a dict of YADE energies and, optionally, the body arrays (N, 3) / (N, 4). Energy keys
    that appear later are zero-filled in earlier records.
    """

    def __init__(self, record_bodies, extra_keys=()):
        self.record_bodies = record_bodies
        self.keys = tuple(SERIES_KEYS) + tuple(extra_keys)
        self.series = {k: [] for k in self.keys}
        self.energies = []
        self.energy_keys = []
        self.bodies = {k: [] for k in BODY_KEYS}

    def __len__(self):
        return len(self.series["step"])

    @property
    def last_step(self):
        return self.series["step"][-1] if len(self) else None

    def add(self, series, energies, bodies):
        for k in self.keys:
            self.series[k].append(series[k])
        self.energies.append(dict(energies))
        for key in energies:
            if key not in self.energy_keys:
                self.energy_keys.append(key)
        if self.record_bodies:
            for k in BODY_KEYS:
                self.bodies[k].append(np.array(bodies[k], dtype=float))

    def arrays(self):
        """dict name -> array: series (R,), yade_energy_<key> (R,), body arrays (R, N, k)."""
        out = {}
        for k in self.keys:
            dtype = np.int64 if k in ("step", "n_contacts", "stage") else float
            out[k] = np.array(self.series[k], dtype=dtype)
        for key in self.energy_keys:
            out[YADE_ENERGY_PREFIX + key] = np.array([e.get(key, 0.0) for e in self.energies],
                                                     dtype=float)
        if self.record_bodies and len(self):
            for k in BODY_KEYS:
                out[k] = np.stack(self.bodies[k])
        return out


# --------------------------------------------------------------------------------------------
# Monitors
# --------------------------------------------------------------------------------------------
class Monitor:
    """Stability checks; :meth:`check` returns None or a message naming the step and the culprit.

    E_ref = E_kin(0) + max(E_el(0), E_el(1)) + |gravWork| + W_blocked + 1e-300 (E_el(1): initial
    overlaps become contacts in the first step; step 1 is always checked), where W_blocked
    accumulates |f_i v_i| + |t_i ω_i| dt over the *blocked* components of moving bodies at each
    check (times the steps since the previous check): an approximate upper bound of the work done on
    the packing by driven plates, so that loading does not trigger the monitor. ``w_extra`` is
    energy fed in by other means, set by laboratory runs (:meth:`LabDriver.energy_input_bound`).
    """

    def __init__(self, cfg, blocked_lin, blocked_rot):
        self.max_overlap = cfg["max_overlap_fraction"]
        self.growth = cfg["energy_growth_factor"]
        self.check_every = cfg["check_every"]
        self.blocked_lin = blocked_lin      # (N, 3) bool
        self.blocked_rot = blocked_rot      # (N, 3) bool
        self.e_kin0 = self.e_el0 = self.e_initial = None
        self.w_blocked = 0.0
        self.w_extra = 0.0      # energy fed in otherwise (particle growth), set by the run
        self.last_step = 0
        self.domain = None      # EscapeDomain, set by the run from the job's bodies

    def start(self, e_kin, e_el):
        """Initial energies (record 0). Contacts of bodies that overlap initially only exist
        after the first step, so the elastic part is raised to that of step 1 (see check)."""
        self.e_kin0, self.e_el0 = e_kin, e_el
        self.e_initial = e_kin + e_el

    def check(self, step, dt, bodies, contacts, e_kin, grav_work, e_el=0.0):
        if step == 1:
            self.e_initial = self.e_kin0 + max(self.e_el0, e_el)
        bad = first_nonfinite({"pos": bodies["pos"], "vel": bodies["vel"],
                               "force": bodies["force"]})
        if bad is not None:
            b, name = bad
            return ("step %d: body %d has a non-finite %s %s"
                    % (step, b, name, list(bodies[name][b])))
        for name, value in (("kinetic_energy", e_kin), ("elastic_energy", e_el),
                            ("gravity_work", grav_work)):
            if not math.isfinite(value):   # inf > factor x inf is false: the ratio cannot see it
                return "step %d: non-finite %s %r" % (step, name, value)
        k, frac = worst_overlap(contacts["un"], contacts["r1"], contacts["r2"])
        if k is not None and frac > self.max_overlap:
            return ("step %d: contact %d-%d overlaps by %.6g of the smaller radius "
                    "(un = %.6g m) > max_overlap_fraction %g"
                    % (step, contacts["id1"][k], contacts["id2"][k], frac, contacts["un"][k],
                       self.max_overlap))
        if self.domain is not None:
            msg = self.domain.check(step, bodies["pos"], bodies["orientation"])
            if msg is not None:
                return msg
        power = (np.abs(bodies["force"] * bodies["vel"]) * self.blocked_lin).sum() \
            + (np.abs(bodies["torque"] * bodies["angvel"]) * self.blocked_rot).sum()
        self.w_blocked += float(power) * dt * (step - self.last_step)
        self.last_step = step
        e_ref = self.e_initial + abs(grav_work) + self.w_blocked + self.w_extra + 1e-300
        if not e_kin <= self.growth * e_ref:     # also catches NaN
            return ("step %d: kinetic energy %.6g J > energy_growth_factor %g x E_ref %.6g J "
                    "(initial kinetic+elastic %.6g J, |gravWork| %.6g J, blocked-body work %.6g J, "
                    "growth %.6g J)"
                    % (step, e_kin, self.growth, e_ref, self.e_initial, abs(grav_work),
                       self.w_blocked, self.w_extra))
        return None


# --------------------------------------------------------------------------------------------
# Remote-access servers of the yade executable
# --------------------------------------------------------------------------------------------
def close_remote_servers():
    """Shut down the TCP prompt and XML-RPC servers ``/usr/bin/yade`` started; return their ports.

    They are found as ``socketserver.BaseServer`` instances among the live objects. ``shutdown``
    waits for the serving thread's next poll (<= 0.5 s), so it runs in a background thread.
    """
    import gc
    import socketserver
    servers = [o for o in gc.get_objects() if isinstance(o, socketserver.BaseServer)]
    ports = [int(s.server_address[1]) for s in servers]

    def _stop():
        for s in servers:
            try:
                s.shutdown()
                s.server_close()
            except Exception:       # closing is best effort; the process exits anyway
                pass
    threading.Thread(target=_stop, daemon=True).start()
    return ports


# --------------------------------------------------------------------------------------------
# Scene building inside YADE (one function per concern)
# --------------------------------------------------------------------------------------------
def uses_moment_law(job):
    """True when some material has a rolling or cohesion block: then every material is a
    CohFrictMat and the CohesionMoment law acts on every contact (yade-facts §2.2, §3.2)."""
    return any(m.get("rolling") is not None or m.get("cohesion") is not None
               for m in job["materials"])


def moment_settings(job):
    """(form, set_on, any cohesive material) of a moment-law job."""
    forms = [m["rolling"]["form"] for m in job["materials"] if m.get("rolling") is not None]
    cohs = [m["cohesion"]["set_on"] for m in job["materials"] if m.get("cohesion") is not None]
    return (forms[0] if forms else "total", cohs[0] if cohs else "new_contacts", bool(cohs))


def cohfrict_attributes(m):
    """CohFrictMat attributes of a job material: no rolling block -> no moments (alphas 0), no
    cohesion block -> not cohesive; eta None -> -1 (elastic)."""
    r, co = m.get("rolling"), m.get("cohesion")
    eta = lambda v: -1.0 if v is None else v                              # noqa: E731
    return dict(momentRotationLaw=r is not None,
                alphaKr=r["alpha_kr"] if r else 0.0, alphaKtw=r["alpha_ktw"] if r else 0.0,
                etaRoll=eta(r["eta_roll"]) if r else -1.0,
                etaTwist=eta(r["eta_twist"]) if r else -1.0,
                isCohesive=co is not None, normalCohesion=co["normal"] if co else 0.0,
                shearCohesion=co["shear"] if co else 0.0,
                fragile=co["fragile"] if co else True)


def make_materials(yw, materials):
    """Append one FrictMat per job material to O.materials; return their ids (yade-facts §2.1).
    With a rolling or cohesion block on any material every material is a CohFrictMat (§2.2)."""
    O = yw.Omega()
    ids = []
    cohfrict = uses_moment_law({"materials": materials})
    for m in materials:
        # FrictMat.poisson: the Ks/Kn ratio of the linear law, the real Poisson's ratio of Mindlin
        common = dict(young=m["young"], poisson=m.get("poisson", m.get("stiffness_ratio")),
                      frictionAngle=math.radians(m["friction_deg"]), density=m["density"])
        if cohfrict:
            mat = yw.CohFrictMat(**common, **cohfrict_attributes(m))
        else:
            mat = yw.FrictMat(**common)
        ids.append(O.materials.append(mat))
    return ids


def make_bodies(yw, utils, Vector3, Quaternion, bodies, material_ids):
    """Append spheres and boxes in job order (body id == job index) and set their states."""
    O = yw.Omega()
    for k, b in enumerate(bodies):
        q = Quaternion(*b["orientation"])                     # Quaternion(w, x, y, z)
        mat = material_ids[b["material"]]
        if b["shape"] == "sphere":
            body = utils.sphere(Vector3(*b["center"]), b["radius"], material=mat)
        else:
            body = utils.box(Vector3(*b["center"]), extents=Vector3(*b["half_size"]),
                             orientation=q, material=mat, fixed=(b["blocked_dofs"] == "xyzXYZ"))
        bid = O.bodies.append(body)
        if bid != k:
            raise RuntimeError("body %d got YADE id %d" % (k, bid))
        st = body.state
        st.blockedDOFs = b["blocked_dofs"]
        st.ori = q
        st.vel = Vector3(*b["velocity"])
        st.angVel = Vector3(*b["angular_velocity"])
        if uses_aspherical_integrator(b):
            st.angMom = Vector3(*angular_momentum(b, tuple(st.inertia)))


def uses_aspherical_integrator(body):
    """Boxes are aspherical; NewtonIntegrator integrates their angular momentum instead of ω
    unless a rotational DOF is blocked (yade-facts §4, NewtonIntegrator.cpp)."""
    return body["shape"] == "box" and not any(a in body["blocked_dofs"] for a in "XYZ")


def angular_momentum(body, inertia):
    """Global angular momentum L = R diag(I) Rᵀ ω of a job body (or the job's stored value).

    body : validated job body; inertia : principal moments (3,) in the body frame.
    A restart passes the exact ``angular_momentum`` of the final state: rebuilding it from ω is
    not exact because YADE's stored ω uses the orientation of the end of the step.
    """
    if body.get("angular_momentum") is not None:
        return [float(x) for x in body["angular_momentum"]]
    q = np.array([body["orientation"]], dtype=float)
    w = np.array([body["angular_velocity"]], dtype=float)
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    l_body = np.asarray(inertia, dtype=float) * quat_rotate(conj, w)
    return [float(x) for x in quat_rotate(q, l_body)[0]]


def make_collider(yw, numerics):
    """Broad phase; no physical effect (yade-facts §6)."""
    return yw.InsertionSortCollider([yw.Bo1_Sphere_Aabb(), yw.Bo1_Box_Aabb()],
                                    verletDist=numerics["verlet_dist"])


def make_interaction_loop(yw, job):
    """Geometry, contact physics and contact law functors (yade-facts §1, §2.1, §3.1); the
    ScGeom6D / CohFrictPhys / CohesionMoment set with ``always_use_moment_law`` when the job has
    rolling or cohesion (§1.6, §2.2, §3.2). The total form's per-step cap warnings are silenced."""
    if uses_moment_law(job):
        form, set_on, cohesive = moment_settings(job)
        from yade import log
        log.setLevel("Law2_ScGeom6D_CohFrictPhys_CohesionMoment", log.ERROR)
        return yw.InteractionLoop(
            [yw.Ig2_Sphere_Sphere_ScGeom6D(), yw.Ig2_Box_Sphere_ScGeom6D()],
            [yw.Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(
                setCohesionOnNewContacts=cohesive and set_on == "new_contacts",
                setCohesionNow=cohesive and set_on == "initial")],
            [yw.Law2_ScGeom6D_CohFrictPhys_CohesionMoment(
                always_use_moment_law=True, useIncrementalForm=form == "incremental")])
    if contact_model_of(job) == "hertz_mindlin":
        return yw.InteractionLoop(
            [yw.Ig2_Sphere_Sphere_ScGeom(), yw.Ig2_Box_Sphere_ScGeom()],
            [yw.Ip2_FrictMat_FrictMat_MindlinPhys(**mindlin_ip2_attributes(
                job["contact"], lambda v: yw.MatchMaker(algo="val", val=v)))],
            [yw.Law2_ScGeom_MindlinPhys_Mindlin(calcEnergy=True, label=MINDLIN_LAW_LABEL)])
    return yw.InteractionLoop(
        [yw.Ig2_Sphere_Sphere_ScGeom(), yw.Ig2_Box_Sphere_ScGeom()],
        [yw.Ip2_FrictMat_FrictMat_FrictPhys()],
        [yw.Law2_ScGeom_FrictPhys_CundallStrack()])


def make_timestepper(yw, numerics):
    """GlobalStiffnessTimeStepper when asked (yade-facts §5), else None."""
    if numerics["timestepper"] != "global_stiffness":
        return None
    return yw.GlobalStiffnessTimeStepper(timestepSafetyCoefficient=numerics["gsts_safety"],
                                         defaultDt=numerics["dt"])


def make_integrator(yw, numerics):
    """Leapfrog with Cundall damping (yade-facts §4); kinSplit only splits the energy keys."""
    return yw.NewtonIntegrator(damping=numerics["damping"], gravity=tuple(numerics["gravity"]),
                               dampGravity=numerics["damp_gravity"], kinSplit=True)


def make_engines(yw, job):
    """The engine list of the module docstring; the laboratory TSC goes before Newton."""
    engines = [yw.ForceResetter(), make_collider(yw, job["numerics"]),
               make_interaction_loop(yw, job)]
    ts = make_timestepper(yw, job["numerics"])
    if ts is not None:
        engines.append(ts)
    shear = job.get("lab") is not None and job["lab"]["kind"] == "shear"
    if job.get("lab") is not None and not shear:   # after the interactions and the time step, before Newton
        engines.append(make_triaxial_controller(yw, job["lab"]))
    engines.append(make_integrator(yw, job["numerics"]))
    if shear:                          # the Kinem engines after Newton, as SimpleShear places them
        engines.extend(make_kinem_engines(yw, job["lab"], os.path.join(
            job["output_dir"], KINEM_SNAPSHOT_DIR, "")))
    engines.append(yw.PyRunner(iterPeriod=1, initRun=True, command=STEP_COMMAND))
    return engines


def make_triaxial_controller(yw, lab):
    """TriaxialStressController with the fixed attributes and those of the first stage."""
    tsc = yw.TriaxialStressController(**tsc_fixed_attributes(lab))
    for key, value in tsc_stage_attributes(lab["stages"][0]).items():
        setattr(tsc, key, value)
    return tsc


def apply_disc_masses(O, job):
    """Biaxial ``disc_mass``: every sphere gets the mass of a disc of unit thickness,
    m = ρ π r² (1 m), and I = m r²/2 on all three axes (only I_z acts: X, Y are blocked)."""
    for k, b in enumerate(job["bodies"]):
        if b["shape"] != "sphere":
            continue
        rho = job["materials"][b["material"]]["density"]
        m = rho * math.pi * b["radius"] ** 2
        st = O.bodies[k].state
        st.mass = m
        i = 0.5 * m * b["radius"] ** 2
        st.inertia = type(st.inertia)(i, i, i)


def mass_inertia(O):
    """Current masses (N,) and principal inertias (N, 3) of all bodies (growth changes them)."""
    states = [b.state for b in O.bodies]
    return (np.array([s.mass for s in states], dtype=float),
            np.array([s.inertia for s in states], dtype=float).reshape(len(states), 3))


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
        next step) and its friction change: utils.setContactFriction (yade-facts §7.6)."""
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


def make_restart_contacts(yw, utils, Vector3, contacts):
    """Create the job's contacts and overwrite their stiffnesses, friction, shear force, normal."""
    O = yw.Omega()
    from yade.minieigenHP import Quaternion
    for ct in contacts:
        states = (O.bodies[ct["id1"]].state, O.bodies[ct["id2"]].state)
        keep = [st.ori for st in states]
        if "ori1_0" in ct:   # ScGeom6D's reference orientations are read-only: they are taken
            for st, q in zip(states, (ct["ori1_0"], ct["ori2_0"])):   # from the bodies at
                st.ori = Quaternion(*q)                             # creation, so create it there
        utils.createInteraction(ct["id1"], ct["id2"])
        for st, q in zip(states, keep):
            st.ori = q
        i = O.interactions[ct["id1"], ct["id2"]]
        # made real before this run: else the first step sees a "fresh" contact, and the
        # CohesionMoment law (Interaction::isFresh) zeroes the restored shear force
        i.iterMadeReal = -1
        i.phys.kn = ct["kn"]
        i.phys.ks = ct["ks"]
        i.phys.tangensOfFrictionAngle = ct["tan_phi"]
        i.phys.shearForce = Vector3(*ct["shear_force"])
        i.geom.normal = Vector3(*ct["normal"])
        if "moment_bending" in ct:
            i.phys.moment_bending = Vector3(*ct["moment_bending"])
            i.phys.moment_twist = Vector3(*ct["moment_twist"])
        if "kno" in ct:   # MindlinPhys: the Hertz coefficients and the elastic shear force
            i.phys.kno = ct["kno"]
            i.phys.kso = ct["kso"]
            i.phys.shearElastic = Vector3(*ct["shear_elastic"])
        if "cohesive" in ct:
            i.phys.cohesionBroken = not ct["cohesive"]
            i.phys.normalAdhesion = ct["normal_adhesion"]
            i.phys.shearAdhesion = ct["shear_adhesion"]
            i.phys.fragile = bool(ct["fragile"])
            i.phys.unp = ct["unp"]


# --------------------------------------------------------------------------------------------
# Reading the YADE state into NumPy
# --------------------------------------------------------------------------------------------
def vec3_array(vectors):
    """(len, 3) float array from YADE Vector3 objects.

    Indexing each vector is about 10x faster than letting NumPy iterate over them (measured:
    1.3 ms against 14 ms for 3000 vectors); the values are the same doubles.
    """
    return np.array([(v[0], v[1], v[2]) for v in vectors], dtype=float).reshape(-1, 3)


def body_arrays(O, with_forces=True):
    """pos, vel, angvel, force, torque (N, 3) and orientation (N, 4) w, x, y, z of all bodies."""
    states = [b.state for b in O.bodies]
    n = len(states)
    out = {
        "pos": vec3_array([s.pos for s in states]),
        "vel": vec3_array([s.vel for s in states]),
        "angvel": vec3_array([s.angVel for s in states]),
        # YADE's Quaternion indexes as x, y, z, w (Eigen coefficient order)
        "orientation": np.array([(q[3], q[0], q[1], q[2]) for q in (s.ori for s in states)],
                                dtype=float).reshape(n, 4),
    }
    if with_forces:
        out["force"] = vec3_array([O.forces.f(k) for k in range(n)])
        out["torque"] = vec3_array([O.forces.t(k) for k in range(n)])
    else:
        out["force"] = np.zeros((n, 3))
        out["torque"] = np.zeros((n, 3))
    return out


def contact_arrays(O):
    """Real interactions as arrays: id1, id2 (C,) int; normal, fn, fs, point (C, 3);
    un, r1, r2, kn, ks, tan_phi (C,)."""
    rows = [(i.id1, i.id2, i.geom, i.phys) for i in O.interactions if i.isReal]
    geom = [r[2] for r in rows]
    phys = [r[3] for r in rows]
    sca = lambda values: np.array(values, dtype=float).reshape(len(rows))   # noqa: E731
    return {
        "id1": np.array([r[0] for r in rows], dtype=np.int64),
        "id2": np.array([r[1] for r in rows], dtype=np.int64),
        "normal": vec3_array([g.normal for g in geom]),
        "point": vec3_array([g.contactPoint for g in geom]),
        "fn": vec3_array([p.normalForce for p in phys]),
        "fs": vec3_array([p.shearForce for p in phys]),
        "un": sca([g.penetrationDepth for g in geom]),
        "r1": sca([g.refR1 for g in geom]),
        "r2": sca([g.refR2 for g in geom]),
        "kn": sca([p.kn for p in phys]),
        "ks": sca([p.ks for p in phys]),
        "tan_phi": sca([p.tangensOfFrictionAngle for p in phys]),
    }


def moment_arrays(O):
    """Moment-law state of the real interactions (CohFrictPhys, ScGeom6D): kr, ktw, max_roll,
    max_twist, twist (C,), moment_law (C,) bool, moment_bending, moment_twist, bending, fn (C, 3)."""
    rows = [(i.geom, i.phys) for i in O.interactions if i.isReal]
    sca = lambda values: np.array(values, dtype=float).reshape(len(rows))   # noqa: E731
    return {
        "kr": sca([p.kr for g, p in rows]), "ktw": sca([p.ktw for g, p in rows]),
        "max_roll": sca([p.maxRollPl for g, p in rows]),
        "max_twist": sca([p.maxTwistPl for g, p in rows]),
        "twist": sca([g.twist for g, p in rows]),
        "moment_law": np.array([bool(p.momentRotationLaw) for g, p in rows], dtype=bool),
        "moment_bending": vec3_array([p.moment_bending for g, p in rows]),
        "moment_twist": vec3_array([p.moment_twist for g, p in rows]),
        "bending": vec3_array([g.bending for g, p in rows]),
        "fn": vec3_array([p.normalForce for g, p in rows]),
    }


def moment_restart_arrays(O, form):
    """The moment-law history of the real interactions in the layout of refdem's contact fields
    (refdem.physics_cohesive.MOMENT_FIELDS), so that a restart on either engine carries it:
    ori1_0, ori2_0 (C, 4) w, x, y, z (ScGeom6D initialOrientation1/2); moment_bending,
    moment_twist (C, 3); kr, ktw, max_roll, max_twist, unp, normal_adhesion, shear_adhesion,
    rolling_energy (C,); moment_law, cohesive (= not cohesionBroken), fragile, disables_friction
    (C,) as 0.0 / 1.0."""
    m = moment_arrays(O)
    rows = [(i.geom, i.phys) for i in O.interactions if i.isReal]
    quat = lambda qs: np.array([(q[3], q[0], q[1], q[2]) for q in qs], dtype=float).reshape(len(rows), 4)  # noqa: E731
    flag = lambda values: np.array([1.0 if v else 0.0 for v in values], dtype=float)  # noqa: E731
    sca = lambda values: np.array(values, dtype=float).reshape(len(rows))   # noqa: E731
    return {
        "ori1_0": quat([g.initialOrientation1 for g, p in rows]),
        "ori2_0": quat([g.initialOrientation2 for g, p in rows]),
        "moment_bending": m["moment_bending"], "moment_twist": m["moment_twist"],
        "kr": m["kr"], "ktw": m["ktw"], "max_roll": m["max_roll"], "max_twist": m["max_twist"],
        "moment_law": m["moment_law"].astype(float),
        "cohesive": flag([not p.cohesionBroken for g, p in rows]),
        "normal_adhesion": sca([p.normalAdhesion for g, p in rows]),
        "shear_adhesion": sca([p.shearAdhesion for g, p in rows]),
        "fragile": flag([p.fragile for g, p in rows]),
        "unp": sca([p.unp for g, p in rows]),
        "disables_friction": flag([p.cohesionDisablesFriction for g, p in rows]),
        "rolling_energy": contact_rolling_energies(form, m),
    }


# --------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------
class Run:
    """Drives one job inside YADE; :meth:`on_step` is called by the PyRunner after every step."""

    def __init__(self, yw, job, job_path, utils=None):
        self.O = yw.Omega()
        self.job = job
        self.job_path = job_path
        self.run_cfg = job["run"]
        self.out_dir = job["output_dir"]
        self.t_start = time.monotonic()
        self.status, self.message = "ok", ""
        self.error = None
        driver = ShearDriver if job.get("lab") is not None and job["lab"]["kind"] == "shear" else LabDriver
        self.lab = driver(yw, utils, job) if job.get("lab") is not None else None
        extra = getattr(self.lab, "series_keys", LAB_SERIES_KEYS + LAB_DIAGNOSTIC_KEYS) if self.lab is not None else ()
        self.moment_form = moment_settings(job)[0] if uses_moment_law(job) else None
        self.mindlin = contact_model_of(job) == "hertz_mindlin"
        if self.moment_form is not None:
            extra = ("elastic_energy_rolling",) + tuple(extra)
        self.recorder = Recorder(self.run_cfg["record_bodies"], extra_keys=extra)
        n = len(job["bodies"])
        self.mass, self.inertia = mass_inertia(self.O)
        blocked = [b["blocked_dofs"] for b in job["bodies"]]
        lin = np.array([[a in d for a in "xyz"] for d in blocked], dtype=bool).reshape(n, 3)
        rot = np.array([[a in d for a in "XYZ"] for d in blocked], dtype=bool).reshape(n, 3)
        self.monitor = Monitor(self.run_cfg["monitors"], lin, rot)
        self.monitor.domain = EscapeDomain(job["bodies"])
        self.last_flush = self.last_progress = time.monotonic()
        self.finished = False

    # -- progress and totals -----------------------------------------------------------------
    def total_steps(self, step, t):
        if self.lab is not None:
            total = self.lab.protocol.max_total_steps(step)
            cap = self.run_cfg["steps"]
            return total if cap is None else min(total, cap)
        if self.run_cfg["steps"] is not None:
            return self.run_cfg["steps"]
        remaining = max(self.run_cfg["duration"] - t, 0.0) / self.O.dt
        return step + int(math.ceil(remaining - 1e-9))

    def progress(self, step, t, force=False):
        now = time.monotonic()
        if force or now - self.last_progress >= 1.0:
            print("%s %d %d" % (PROGRESS_TAG, step, self.total_steps(step, t)), flush=True)
            self.last_progress = now

    # -- one record --------------------------------------------------------------------------
    def snapshot(self, step, t, dt, initial=False):
        """Read the state; return (series, energies, bodies, contacts)."""
        bodies = body_arrays(self.O, with_forces=not initial)
        contacts = contact_arrays(self.O)
        if self.lab is not None and self.lab.grows:      # growParticles scales m and I
            self.mass, self.inertia = mass_inertia(self.O)
        # as refdem: only free DOFs count, imposed motions are the boundary's business
        m = self.monitor
        e_tr, e_rot = kinetic_energy(self.mass, self.inertia, np.where(m.blocked_lin, 0.0, bodies["vel"]),
                                     np.where(m.blocked_rot, 0.0, bodies["angvel"]), bodies["orientation"])
        fn = contacts["fn"]
        if initial:   # no law has run yet: Fn = kn max(un, 0) n from the current overlap
            fn = (contacts["kn"] * np.maximum(contacts["un"], 0.0))[:, None] * contacts["normal"]
        if self.mindlin:
            kno, un, shear_elastic = mindlin_arrays(self.O)
            e_n, e_s = hertz_elastic_energies(kno, un, shear_elastic, contacts["ks"])
        else:
            e_n, e_s = elastic_energies(contacts["kn"], contacts["ks"], fn, contacts["fs"])
        series = {"time": t, "step": step, "dt": dt, "kinetic_energy": e_tr + e_rot,
                  "elastic_energy_normal": e_n, "elastic_energy_shear": e_s,
                  "n_contacts": len(contacts["kn"])}
        if self.moment_form is not None:
            series["elastic_energy_rolling"] = (0.0 if initial else rolling_elastic_energy(
                self.moment_form, moment_arrays(self.O)))
        if self.lab is not None:
            series.update(self.lab.series(bodies, contacts, self.mass, initial=initial))
        energies = dict(self.O.energy.items()) if self.O.trackEnergy else {}
        if self.mindlin:
            law = find_law_functor(self.O, MINDLIN_LAW_LABEL)
            energies.update(mindlin_energies(law) if law is not None and not initial
                            else dict.fromkeys(MINDLIN_ENERGY_KEYS, 0.0))
        return series, energies, bodies, contacts

    def record_initial(self):
        t, dt = self.O.time, self.O.dt
        series, energies, bodies, contacts = self.snapshot(0, t, dt, initial=True)
        self.recorder.add(series, energies, bodies)
        self.monitor.start(series["kinetic_energy"],
                           series["elastic_energy_normal"] + series["elastic_energy_shear"])
        msg = self.monitor.check(0, dt, bodies, contacts, series["kinetic_energy"], 0.0)
        self.progress(0, t, force=True)
        if msg is not None:
            self.status, self.message = "unstable", msg

    def is_final(self, step, t):
        """End of the run by its length (laboratory runs: only the optional run.steps cap)."""
        if self.lab is not None:
            return self.run_cfg["steps"] is not None and step >= self.run_cfg["steps"]
        if self.run_cfg["steps"] is not None:
            return step >= self.run_cfg["steps"]
        return t >= self.run_cfg["duration"] - 1e-6 * self.O.dt

    # -- PyRunner hook -----------------------------------------------------------------------
    def on_step(self):
        try:
            self._on_step()
        except BaseException as exc:   # keep the traceback; main() writes what exists, exits 1
            self.error = (exc, traceback.format_exc())
            self.pause()

    def pause(self):
        """Stop the loop after the current iteration; :meth:`wait_stopped` waits for that end."""
        self.paused_at = int(self.O.iter) + 1
        self.O.pause()

    def wait_stopped(self, timeout_s=60.0):
        """Wait until the iteration that called :meth:`pause` has really finished.

        ``O.pause()`` only clears the loop's running flag, and ``O.run(-1, True)`` returns as soon as
        it sees the flag cleared (it polls every 40 ms), possibly while the worker thread still runs
        the engines after the PyRunner (Newton) and increments ``O.iter``: reading the state then
        races with the step (seen once in ~10^2 runs as "run ended at step N-1").
        """
        target = getattr(self, "paused_at", None)
        deadline = time.monotonic() + timeout_s
        while target is not None and int(self.O.iter) < target and time.monotonic() < deadline:
            time.sleep(0.001)

    def _on_step(self):
        O = self.O
        step, t, dt = O.iter + 1, O.time + O.dt, O.dt
        reason = None
        if self.lab is not None:
            reason = self.lab.stop_reason(step, int(O.iter))
            final = (reason is not None and self.lab.protocol.is_last) or self.is_final(step, t)
            is_record = final or reason is not None or self.lab.protocol.is_record_step(step)
        else:
            final = self.is_final(step, t)
            is_record = final or step % self.run_cfg["record_every"] == 0
        is_check = is_record or step == 1 or step % self.monitor.check_every == 0
        if is_check:
            series, energies, bodies, contacts = self.snapshot(step, t, dt)
            e_el = series["elastic_energy_normal"] + series["elastic_energy_shear"]
            if self.lab is not None:
                self.monitor.w_extra = self.lab.energy_input_bound(e_el, energies)
            msg = self.monitor.check(step, dt, bodies, contacts, series["kinetic_energy"],
                                     energies.get("gravWork", 0.0), e_el)
            if msg is not None:
                self.status, self.message = "unstable", msg
                final = is_record = True
                reason = "unstable"
            if is_record:
                self.recorder.add(series, energies, bodies)
        if self.lab is not None and (reason is not None or final):
            self.end_lab_stage(step, reason or "run.steps", final)
        if final:
            self.finished = True
            self.pause()
        self.progress(step, t)
        if time.monotonic() - self.last_flush >= self.run_cfg["flush_every_s"]:
            self.flush()

    def end_lab_stage(self, step, reason, final):
        """Close the current stage after ``step``; unless the run ends, start the next one (its
        TSC settings and friction act from the next step on)."""
        settings = self.lab.tsc_settings()
        if self.lab.protocol.end_stage(step, reason, run_ends=final) is not None:
            self.lab.apply_stage()
        self.lab.protocol.log[-1]["tsc"] = settings

    # -- outputs -----------------------------------------------------------------------------
    def flush(self):
        save_npz_atomic(os.path.join(self.out_dir, RECORDS_FILE), self.recorder.arrays())
        self.last_flush = time.monotonic()

    def write_final_state(self):
        O = self.O
        bodies = body_arrays(O, with_forces=False)
        out_bodies = []
        for k, b in enumerate(self.job["bodies"]):
            d = {"id": k, "shape": b["shape"], "pos": _json_list(bodies["pos"][k]),
                 "vel": _json_list(bodies["vel"][k]), "angvel": _json_list(bodies["angvel"][k]),
                 "orientation": _json_list(bodies["orientation"][k]),
                 "blocked_dofs": b["blocked_dofs"], "material": b["material"]}
            if b["shape"] == "sphere":
                d["radius"] = _json_float(O.bodies[k].shape.radius)
            else:
                d["half_size"] = _json_list(O.bodies[k].shape.extents)
                d["angular_momentum"] = _json_list(O.bodies[k].state.angMom)
            out_bodies.append(d)
        c = contact_arrays(O)
        out_contacts = [{
            "id1": int(c["id1"][k]), "id2": int(c["id2"][k]),
            "normal": _json_list(c["normal"][k]), "shear_force": _json_list(c["fs"][k]),
            "normal_force": _json_list(c["fn"][k]),
            "kn": _json_float(c["kn"][k]), "ks": _json_float(c["ks"][k]),
            "tan_phi": _json_float(c["tan_phi"][k]),
            "penetration_depth": _json_float(c["un"][k]),
            "contact_point": _json_list(c["point"][k]),
        } for k in range(len(c["kn"]))]
        if self.mindlin:   # the Hertz-Mindlin history, for restarts (either engine)
            m = mindlin_restart_arrays(O)
            for k, ct in enumerate(out_contacts):
                ct.update({key: (_json_list(v[k]) if v.ndim > 1 else _json_float(v[k])) for key, v in m.items()})
        if self.moment_form is not None:   # the moment-law history, for restarts (either engine)
            m = moment_restart_arrays(O, self.moment_form)
            for k, ct in enumerate(out_contacts):
                ct.update({key: (_json_list(v[k]) if v.ndim > 1 else _json_float(v[k])) for key, v in m.items()})
        # friction angles as they are now (a laboratory stage may have changed them)
        materials = [{"name": m["name"], "friction_rad": _json_float(O.materials[k].frictionAngle)}
                     for k, m in enumerate(self.job["materials"])]
        write_json_atomic(os.path.join(self.out_dir, FINAL_STATE_FILE), {
            "format": FINAL_STATE_FORMAT, "case_name": self.job["case_name"],
            "step": int(O.iter), "time": _json_float(O.time), "dt": _json_float(O.dt),
            "materials": materials, "bodies": out_bodies, "contacts": out_contacts})

    def write_summary(self, threads, remote_ports):
        import yade.config
        O = self.O
        if self.lab is not None and self.status == "ok" and not self.message:
            self.message = "; ".join(e["note"] for e in self.lab.protocol.log if "note" in e)
        write_json_atomic(os.path.join(self.out_dir, SUMMARY_FILE), {
            "format": SUMMARY_FORMAT, "case_name": self.job["case_name"],
            "material_names": [m["name"] for m in self.job["materials"]],
            "status": self.status, "message": self.message,
            "steps": int(O.iter), "time": _json_float(O.time), "dt": _json_float(O.dt),
            "n_records": len(self.recorder),
            "wall_time_s": time.monotonic() - self.t_start,
            "yade_version": str(yade.config.version), "threads": threads,
            "reproducible": threads == 1, "remote_ports_closed": remote_ports,
            "job_file": os.path.abspath(self.job_path),
            **({"lab": self.lab_summary()} if self.lab is not None else {})})

    def lab_summary(self):
        """Kind and the stages as run: index, name, start/end step, reason (and note)."""
        return {"kind": self.job["lab"]["kind"], "stages": list(self.lab.protocol.log),
                "stages_completed": sum(1 for e in self.lab.protocol.log
                                        if e["reason"] in STOP_REASONS)}


_RUN = None


def demval_step():
    """The PyRunner command target (constant command string, see module docstring)."""
    _RUN.on_step()


def load_job(path):
    """Read and validate a job file; raises JobError (also for unreadable JSON)."""
    try:
        with open(path, "r", encoding="utf-8") as fh:
            raw = json.load(fh)
    except (OSError, ValueError) as exc:
        raise JobError("job file %s: cannot be read as JSON: %s" % (path, exc))
    return validate_job(raw, source=path)


def main(argv):
    """Entry point inside yade: ``argv = [runner_script.py, job.json]``. Returns the exit code."""
    global _RUN
    if len(argv) != 2:
        sys.stderr.write("usage: yade -j1 -x -n runner_script.py job.json\n")
        return EXIT_BAD_JOB
    remote_ports = close_remote_servers()
    try:
        job = load_job(argv[1])
        if not os.path.isdir(job["output_dir"]):
            raise JobError("job file %s: output_dir %r is not an existing directory"
                           % (argv[1], job["output_dir"]))
    except JobError as exc:
        sys.stderr.write("demval runner: %s\n" % exc)
        return EXIT_BAD_JOB

    import yade.wrapper as yw
    from yade import utils
    from yade.minieigenHP import Quaternion, Vector3
    O = yw.Omega()
    threads = int(os.environ.get("OMP_NUM_THREADS", "1"))

    O.reset()
    make_bodies(yw, utils, Vector3, Quaternion, job["bodies"],
                make_materials(yw, job["materials"]))
    if job["lab"] is not None and job["lab"]["disc_mass"]:
        apply_disc_masses(O, job)
    O.engines = make_engines(yw, job)
    make_restart_contacts(yw, utils, Vector3, job["contacts"])
    O.dt = job["numerics"]["dt"]
    O.trackEnergy = True

    _RUN = run = Run(yw, job, argv[1], utils)
    if run.lab is not None:
        run.lab.apply_stage()          # the first stage's friction change, before step 1
    # The ~10^5 objects alive now (modules, scene wrappers) live until the end; keeping them out
    # of the cyclic garbage collector's scans halves the cost of a record (measured: 35 -> 18 ms
    # for 1000 spheres and 2400 contacts).
    gc.freeze()
    # the PyRunner executes its command in __main__'s namespace; make the hook reachable there
    sys.modules["__main__"].__dict__["demval_step"] = demval_step
    try:
        run.record_initial()
        if run.status == "ok" and not run.is_final(0, O.time):
            if job["run"]["steps"] is not None and run.lab is None:
                O.run(job["run"]["steps"], True)
            else:
                O.run(-1, True)
            run.wait_stopped()
        if run.error is not None:
            raise run.error[0]
        if run.recorder.last_step != int(O.iter):     # e.g. steps == 0 after the initial record
            if int(O.iter) != 0:
                raise RuntimeError("run ended at step %d without a final record" % O.iter)
        run.flush()
        run.write_final_state()
        run.write_summary(threads, remote_ports)
        if hasattr(run.lab, "cleanup"):
            run.lab.cleanup(job["output_dir"])
        run.progress(int(O.iter), O.time, force=True)
        return 0
    except BaseException:
        if run.error is not None:
            sys.stderr.write(run.error[1])
        else:
            traceback.print_exc()
        try:
            run.flush()
            run.status = "error"
            run.message = "runner error: see the log"
            run.write_summary(threads, remote_ports)
        except Exception:
            traceback.print_exc()
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
