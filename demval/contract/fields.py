"""The field tables of the run contract, each in one place.

Both engines and the YADE runner name the same things with these strings: the degrees of
freedom, the six walls of a laboratory sample, the series of a results file, the history fields a
contact carries from one run into its restart.
"""
from __future__ import annotations

#: order of the degrees of freedom of a body's blocked mask (YADE ``State.blockedDOFs`` letters)
DOF_LETTERS = "xyzXYZ"

#: the six walls (plates) of a laboratory sample, body ids 0..5 in this order
WALL_NAMES = ("left", "right", "bottom", "top", "back", "front")

#: ``run.record_bodies = "auto"`` records the bodies of runs with at most this many bodies
AUTO_RECORD_MAX_BODIES = 100


def records_bodies(setting, n_bodies: int) -> bool:
    """``run.record_bodies`` resolved for a run of ``n_bodies`` bodies ("auto": at most
    :data:`AUTO_RECORD_MAX_BODIES`)."""
    if setting == "auto":
        return n_bodies <= AUTO_RECORD_MAX_BODIES
    return bool(setting)


def dof_text(mask) -> str:
    """The letters of the set DOFs of a (6,) mask in :data:`DOF_LETTERS` order."""
    return "".join(letter for letter, b in zip(DOF_LETTERS, mask) if b)


# --- series of a results file (docs/results.md, "series/") --------------------------------------
#: energy series every engine records, in this order
ENERGY_SERIES = (
    "kinetic_energy",
    "elastic_energy_normal",
    "elastic_energy_shear",
    "friction_dissipation",
    "damping_dissipation",
    "gravity_work",
    "boundary_work",
)
#: the series of a dynamics run, in this order
SERIES = ("time", "step", "dt", *ENERGY_SERIES, "n_contacts")
#: the series every results file has
REQUIRED_SERIES = ("time", "step", "dt", "kinetic_energy", "n_contacts")
#: bodies/ arrays (records x bodies x width)
BODY_SERIES_WIDTH = {"pos": 3, "vel": 3, "angvel": 3, "force": 3, "torque": 3, "orientation": 4}
#: the per-body record fields, in this order
BODY_FIELDS = tuple(BODY_SERIES_WIDTH)
#: final/bodies arrays and their trailing shapes (docs/results.md, "final/")
FINAL_BODY_SHAPES = {"pos": (3,), "radius": (), "half_size": (3,), "vel": (3,), "angvel": (3,),
                     "orientation": (4,), "material": (), "blocked": (6,), "mass": (), "inertia": (3,)}

#: series every laboratory run records, in this order (after the dynamics series)
LAB_SERIES = (
    "stage",
    "strain_x", "strain_y", "strain_z", "strain_axial", "strain_lateral", "strain_vol",
    "stress_xx", "stress_yy", "stress_zz", "q", "p",
    "porosity", "coordination", "unbalanced",
    "lw_xx", "lw_yy", "lw_zz", "lw_xy", "lw_xz", "lw_yz",
)
#: series a shear run records after the dynamics series, in this order
SHEAR_SERIES = (
    "stage", "shear_disp", "shear_strain", "normal_stress", "shear_stress", "shear_stress_top",
    "shear_stress_bottom", "stress_ratio", "height", "porosity", "coordination", "unbalanced",
    "lw_xx", "lw_yy", "lw_zz", "lw_xy", "lw_xz", "lw_yz",
)
#: the shear box's loading controls (YADE's KinemCTDEngine, KinemCNLEngine, KinemCNDEngine)
SHEAR_CONTROLS = ("compression", "cnl", "cnd")

# --- contact history fields -----------------------------------------------------------------------
#: history fields a contact of the moment law has besides the base ones
#: (booleans stored as 0.0 / 1.0: an erased contact reads as non-cohesive, no moment law)
MOMENT_FIELDS: dict[str, tuple[int, ...]] = {
    "ori1_0": (4,),  # orientation of body 1 when the contact (or its cohesion) was created
    "ori2_0": (4,),  # orientation of body 2 then
    "moment_bending": (3,),  # Mb on body 2 [N m]
    "moment_twist": (3,),  # Mt on body 2 [N m]
    "kr": (),  # rolling stiffness [N m/rad]
    "ktw": (),  # twist stiffness [N m/rad]
    "max_roll": (),  # rolling cap per unit |Fn| [m] (< 0: none)
    "max_twist": (),  # twist cap per unit |Fn| [m] (< 0: none)
    "moment_law": (),  # 1.0 where both materials have a rolling block
    "cohesive": (),  # 1.0 while cohesion is intact (YADE: not cohesionBroken)
    "normal_adhesion": (),  # [N]
    "shear_adhesion": (),  # [N]
    "fragile": (),  # 1.0: cohesion lost for good once exceeded (YADE's default, also non-cohesive)
    "unp": (),  # plastic normal displacement of non-fragile cohesive contacts [m]
    "disables_friction": (),  # 1.0: shear strength = adhesion only while cohesive
    "rolling_energy": (),  # elastic energy of the moments of the last update [J]
}
#: how a restart carries the moment-law state (fields of ``MOMENT_FIELDS`` to restore)
MOMENT_RESTART_FIELDS = tuple(MOMENT_FIELDS)
#: moment-law restart fields a YADE job carries (its Ip2 recomputes the stiffnesses and caps)
MOMENT_JOB_FIELDS = ("ori1_0", "ori2_0", "moment_bending", "moment_twist", "cohesive", "normal_adhesion",
                     "shear_adhesion", "fragile", "unp")

#: history fields of a Hertz–Mindlin contact besides the base ones; ``kn``/``ks`` of the base
#: fields hold the *tangent* stiffnesses of the last update (the time stepper reads them)
HERTZ_FIELDS: dict[str, tuple[int, ...]] = {
    "kno": (),  # Fn = kno un^1.5 [N/m^1.5]
    "kso": (),  # ks = kso un^0.5 [N/m^1.5]
    "shear_elastic": (3,),  # elastic (spring) part of the shear force on body 2 [N]
}

#: the contact models of a case's ``[contact] model`` and the history fields each adds to the base ones
CONTACT_MODEL_FIELDS: dict[str, dict[str, tuple[int, ...]]] = {"linear": {}, "hertz_mindlin": HERTZ_FIELDS}

#: contact fields a restart needs (the rest are recomputed by the first step)
RESTART_CONTACT_FIELDS = ("kind", "id1", "id2", "normal", "shear_force", "kn", "ks", "tan_phi", "un", "normal_force",
                          "contact_point",
                          *MOMENT_RESTART_FIELDS,  # the moment-law state, where the file has it
                          *HERTZ_FIELDS)  # the Hertz-Mindlin state, where the file has it
