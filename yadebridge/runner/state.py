"""Reading the YADE state into NumPy (bodies, contacts, moment-law and restart arrays)."""

import numpy as np

from .measures import contact_rolling_energies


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
