"""Scene building inside YADE (one function per concern): materials, bodies, engines, restart
contacts.

Scene (yade-formulas §0, §2.1, §3.1, §4, §5, §9)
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
    new one exactly as in an uninterrupted run (yade-formulas §1.5). With a fixed time step a
    restarted run reproduces the uninterrupted one (measured: identical to the last bit on the
    cases of ``tests/yadebridge``). Not reproduced across a restart: YADE's energy accumulators
    (they start from zero again), the GlobalStiffnessTimeStepper growth cap (its memory of the
    previous dt starts at +inf) and the collider's internal state (no physical effect, §6).
"""

import math
import os

import numpy as np

from .formats import STEP_COMMAND
from .lab_schema import KINEM_SNAPSHOT_DIR
from .measures import quat_rotate
from .mindlin import MINDLIN_LAW_LABEL, mindlin_ip2_attributes
from .schema import contact_model_of
from .shear import make_kinem_engines
from .tsc import make_triaxial_controller


def uses_moment_law(job):
    """True when some material has a rolling or cohesion block: then every material is a
    CohFrictMat and the CohesionMoment law acts on every contact (yade-formulas §2.2, §3.2)."""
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
    """Append one FrictMat per job material to O.materials; return their ids (yade-formulas §2.1).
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
    unless a rotational DOF is blocked (yade-formulas §4, NewtonIntegrator.cpp)."""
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
    """Broad phase; no physical effect (yade-formulas §6)."""
    return yw.InsertionSortCollider([yw.Bo1_Sphere_Aabb(), yw.Bo1_Box_Aabb()],
                                    verletDist=numerics["verlet_dist"])


def make_interaction_loop(yw, job):
    """Geometry, contact physics and contact law functors (yade-formulas §1, §2.1, §3.1); the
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
    """GlobalStiffnessTimeStepper when asked (yade-formulas §5), else None."""
    if numerics["timestepper"] != "global_stiffness":
        return None
    return yw.GlobalStiffnessTimeStepper(timestepSafetyCoefficient=numerics["gsts_safety"],
                                         defaultDt=numerics["dt"])


def make_integrator(yw, numerics):
    """Leapfrog with Cundall damping (yade-formulas §4); kinSplit only splits the energy keys."""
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
