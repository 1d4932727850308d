"""The Hertz-Mindlin law inside YADE (MindlinPhys): Ip2 damping attributes, elastic energies,
the arrays of its contacts and restarts, its energy accumulators."""

import numpy as np

from .state import vec3_array


CONTACT_MODELS = ("linear", "hertz_mindlin")
_MINDLIN_DAMPING_KEYS = ("restitution", "restitution_shear", "beta_n", "beta_s")
#: the job's damping keys -> Ip2_FrictMat_FrictMat_MindlinPhys attributes (MatchMaker values)
MINDLIN_IP2_ATTRIBUTES = {"restitution": "en", "restitution_shear": "es", "beta_n": "betan",
                          "beta_s": "betas"}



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
