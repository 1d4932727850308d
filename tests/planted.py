"""Planted bugs: each analytic test is shown to fail when one formula of refdem is wrong.

Most bugs live in refdem (its NumPy functors); ``resolve_ks_ratio_x1.1`` lives in the case ->
engine translation both engines share (demval/resolve.py), so it reaches YADE's job too and only
a check against the case's own numbers (an analytic answer) can see it.
"""
from __future__ import annotations

import dataclasses

import numpy as np

import demval.contract.contact_physics
import demval.lab
import demval.resolve
import demval.shearbox
import refdem.geometry.sphere_sphere
import refdem.recorders
import refdem.integrator
import refdem.lab.protocol
import refdem.lab.triaxial
import refdem.laws.cundall_strack
import refdem.laws.cohesion_moment
import refdem.physics
import refdem.physics_cohesive
import refdem.scene
import refdem.timestep

#: every bug ``plant`` knows, with what it breaks
BUGS = {
    "kn_x1.1": "normal stiffness 10 % too large",
    "ks_x1.1": "shear stiffness 10 % too large",
    "kn_arithmetic": "arithmetic instead of harmonic mean of E_i R_i",
    "friction_plus_2deg": "contact friction angle 2 degrees too large",
    "damping_sign_flipped": "Cundall damping adds energy instead of removing it",
    "damping_sign_v_old": "damping sign taken from v^(n-1/2) instead of v^(n-1/2) + dt/2 a",
    "no_ratcheting_correction": "alpha = 1 in the sphere-sphere relative velocity",
    "arm_r": "torque arm r instead of r - un/2",
    "no_shear_rotation": "old shear force not rotated onto the new contact plane",
    "gsts_sqrt2": "global-stiffness step with sqrt(2) instead of YADE's 1.41044",
    "inertia_half": "sphere inertia 1/2 m R^2 instead of 2/5 m R^2",
    "kr_x1.1": "rolling stiffness 10 % too large",
    "roll_cap_half": "rolling cap with the effective radius R1 R2/(R1 + R2) instead of min(eta_a R1, eta_b R2)",
    "twist_ignored": "no twist moment (ktw = 0)",
    "twist_cap_from_roll": "twist capped with eta_roll instead of eta_twist",
    "adhesion_r_not_squared": "adhesion min(c) min(R) instead of min(c) min(R)^2 (times 1 m)",
    "shear_strength_no_friction": "cohesive shear strength a_s without the friction term",
    "cohesion_never_breaks": "fragile cohesion kept after the shear strength is exceeded",
    "gsts_no_moment_stiffness": "global-stiffness step ignoring kr and ktw",
    "shear_rotation_flipped": "old shear force rotated the wrong way (F + F x o, F + F x t)",
    "time_one_dt_ahead": "the time series recorded one step ahead (t + dt)",
    "resolve_ks_ratio_x1.1": "Ks/Kn x 1.1 in the case -> engine material table (both engines)",
    "compiled_ks_x1.1": "shear stiffness 10 % too large in the compiled contact pass only",
    "hertz_friction_plus_2deg": "Hertz-Mindlin contact friction angle 2 degrees too large",
    "servo_gain_sign_flipped": "the servo walls step along the force excess's opposite (TSC's gain sign flipped)",
    "preparation_dt_x3": "a preparation stage's dt_factor taken 3 x (the step beyond its stable limit)",
    "preparation_dt_ignored": "a preparation stage's dt_factor ignored (numerics.dt_factor throughout)",
    "preparation_moment_law_kept": "a preparation's moment_law = false ignored (the moment law runs)",
    "restart_moment_history_missing": "restart contacts without the moment history left so (the engines' zeros)",
}


def plant(monkeypatch, bug: str) -> None:
    """Plant ``bug`` in refdem's NumPy reference functors, and run that path: the compiled contact
    passes (refdem.compiled) are the same arithmetic, shown bit-identical to it in
    tests/refdem/test_compiled.py, so a bug caught in the reference is caught in them too.
    ``compiled_ks_x1.1`` is planted in the compiled pass itself (and runs that path)."""
    if bug not in BUGS:
        raise ValueError(f"unknown planted bug {bug!r} (known: {', '.join(BUGS)})")
    if bug == "compiled_ks_x1.1":
        # the compiled pair loop computes ks inline, harm(E_i R_i ratio_i): its ratio argument x 1.1 is ks x 1.1
        import refdem.compiled.sphere_contacts as compiled

        monkeypatch.setenv("REFDEM_KERNELS", "compiled")
        import inspect

        # the pair loop, called from Python on several threads and inside the one-call one-thread pass
        for name in ("_contact_pairs_loop", "_one_thread_table"):
            original = getattr(compiled, name)
            ratio_arg = list(inspect.signature(original.py_func).parameters).index("stiffness_ratio")

            def wrong(*args, original=original, ratio_arg=ratio_arg):
                args = list(args)
                args[ratio_arg] = 1.1 * args[ratio_arg]
                return original(*args)

            monkeypatch.setattr(compiled, name, wrong)
        return
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")
    if bug == "kn_x1.1":
        original = refdem.physics.frictional_contact_physics

        def wrong(*args):
            kn, ks, tp = original(*args)
            return 1.1 * kn, ks, tp

        monkeypatch.setattr(refdem.physics, "frictional_contact_physics", wrong)
    elif bug == "friction_plus_2deg":
        original = refdem.physics.frictional_contact_physics

        def wrong(*args):
            kn, ks, tp = original(*args)
            return kn, ks, np.tan(np.arctan(tp) + np.radians(2.0))

        monkeypatch.setattr(refdem.physics, "frictional_contact_physics", wrong)
    elif bug == "ks_x1.1":
        original = refdem.physics.frictional_contact_physics

        def wrong(*args):
            kn, ks, tp = original(*args)
            return kn, 1.1 * ks, tp

        monkeypatch.setattr(refdem.physics, "frictional_contact_physics", wrong)
    elif bug == "kn_arithmetic":
        monkeypatch.setattr(demval.contract.contact_physics, "harmonic_mean2", lambda a, b: 0.5 * (a + b))
    elif bug == "damping_sign_v_old":
        monkeypatch.setattr(refdem.integrator, "cundall_damping", lambda a, v, dt, lam: a * (1.0 - lam * np.sign(a * v)))
    elif bug == "no_ratcheting_correction":
        def alpha_one(v1, v2, w1, w2, r1, r2, un, n):
            return (v2 - v1) + np.cross(w2, -r2[:, None] * n) - np.cross(w1, r1[:, None] * n)

        monkeypatch.setattr(refdem.geometry.sphere_sphere, "incident_velocity_ratcheting", alpha_one)
    elif bug == "arm_r":
        monkeypatch.setattr(refdem.laws.cundall_strack, "torque_arms", lambda r1, r2, un: (r1, r2))
    elif bug == "no_shear_rotation":
        monkeypatch.setattr(refdem.laws.cundall_strack, "rotate", lambda v, o, t: v)
    elif bug == "hertz_friction_plus_2deg":  # refdem.physics_hertz is imported below, with the Hertz bugs
        original = refdem.physics_hertz.hertz_mindlin_contact_physics

        def wrong(*args, **kwargs):
            kno, kso, tp = original(*args, **kwargs)
            return kno, kso, np.tan(np.arctan(tp) + np.radians(2.0))

        monkeypatch.setattr(refdem.physics_hertz, "hertz_mindlin_contact_physics", wrong)
    elif bug == "shear_rotation_flipped":
        def flipped(vectors, orthonormal_axis, twist_axis):
            vectors = vectors + np.cross(vectors, orthonormal_axis)
            return vectors + np.cross(vectors, twist_axis)

        monkeypatch.setattr(refdem.laws.cundall_strack, "rotate", flipped)
    elif bug == "time_one_dt_ahead":
        original = refdem.recorders.Recorder.__call__

        def wrong(self, scene):
            fresh = self.last_step != scene.step
            out = original(self, scene)
            if fresh:
                self.rows["time"][-1] += scene.dt
            return out

        monkeypatch.setattr(refdem.recorders.Recorder, "__call__", wrong)
    elif bug == "resolve_ks_ratio_x1.1":
        original = demval.resolve.material_table

        def wrong(case):
            table = original(case)
            return dataclasses.replace(table, stiffness_ratio=1.1 * table.stiffness_ratio)

        for module in (demval.resolve, demval.lab, demval.shearbox):  # every importer of the translation
            monkeypatch.setattr(module, "material_table", wrong)
    elif bug == "servo_gain_sign_flipped":
        original = refdem.lab.triaxial.servo_translation
        monkeypatch.setattr(refdem.lab.triaxial, "servo_translation", lambda e, k, m: -original(e, k, m))
    elif bug in ("preparation_dt_x3", "preparation_dt_ignored"):
        original = refdem.lab.protocol.LabRun.set_stage_dt_factor

        def wrong(self, stage):
            if bug == "preparation_dt_ignored":
                stage = dataclasses.replace(stage, dt_factor=None)
            elif stage.dt_factor is not None:
                stage = dataclasses.replace(stage, dt_factor=3.0 * stage.dt_factor)
            original(self, stage)

        monkeypatch.setattr(refdem.lab.protocol.LabRun, "set_stage_dt_factor", wrong)
    elif bug == "preparation_moment_law_kept":
        monkeypatch.setattr(demval.lab, "preparation_moment_law", lambda case: True)
    elif bug == "restart_moment_history_missing":
        monkeypatch.setattr(demval.lab, "add_moment_history", lambda resolved: None)
    elif bug == "gsts_sqrt2":
        monkeypatch.setattr(refdem.timestep, "GSTS_FACTOR", np.sqrt(2.0))
    elif bug == "damping_sign_flipped":
        monkeypatch.setattr(
            refdem.integrator,
            "cundall_damping",
            lambda a, v, dt, lam: a * (1.0 + lam * np.sign(a * (v + 0.5 * dt * a))),
        )
    elif bug == "inertia_half":
        original = refdem.scene.sphere_mass_inertia

        def wrong(radius, density):
            m, inertia = original(radius, density)
            return m, inertia * 1.25  # 1/2 m R^2 instead of 2/5 m R^2

        monkeypatch.setattr(refdem.scene, "sphere_mass_inertia", wrong)
    elif bug in ("kr_x1.1", "roll_cap_half", "twist_ignored", "twist_cap_from_roll"):
        original = refdem.physics_cohesive.rotational_physics

        def wrong(cm, mat1, mat2, radius1, radius2, ks):
            kr, ktw, max_roll, max_twist, law = original(cm, mat1, mat2, radius1, radius2, ks)
            if bug == "kr_x1.1":
                kr = 1.1 * kr
            elif bug == "roll_cap_half":
                eta = refdem.physics_cohesive.cap_lengths(cm.eta_roll)
                max_roll = np.minimum(eta[mat1], eta[mat2]) * radius1 * radius2 / (radius1 + radius2)
            elif bug == "twist_ignored":
                ktw = 0.0 * ktw
            else:
                max_twist = max_roll
            return kr, ktw, max_roll, max_twist, law

        monkeypatch.setattr(refdem.physics_cohesive, "rotational_physics", wrong)
    elif bug == "adhesion_r_not_squared":
        def wrong(cm, mat1, mat2, radius1, radius2):
            r = np.minimum(radius1, radius2)
            return (np.minimum(cm.normal_cohesion[mat1], cm.normal_cohesion[mat2]) * r,
                    np.minimum(cm.shear_cohesion[mat1], cm.shear_cohesion[mat2]) * r)

        monkeypatch.setattr(refdem.physics_cohesive, "adhesions", wrong)
    elif bug in ("shear_strength_no_friction", "cohesion_never_breaks"):
        # a cohesive contact is created with one history flag set wrong
        field, value = ("disables_friction", 1.0) if bug == "shear_strength_no_friction" else ("fragile", 0.0)
        original = refdem.physics_cohesive.CohesiveFrictionalPhysics._set_cohesion

        def wrong(self, scene, table, geom, sel):
            original(self, scene, table, geom, sel)
            table.history[field][geom.idx[sel]] = value

        monkeypatch.setattr(refdem.physics_cohesive.CohesiveFrictionalPhysics, "_set_cohesion", wrong)
    elif bug == "gsts_no_moment_stiffness":
        original = refdem.timestep.GlobalStiffnessTimeStepper.__call__

        def wrong(self, scene):
            saved = {}
            for name, table in scene.contacts.items():
                if "kr" in table.history:
                    saved[name] = table.history.pop("kr"), table.history.pop("ktw")
            try:
                original(self, scene)
            finally:
                for name, (kr, ktw) in saved.items():
                    scene.contacts[name].history["kr"], scene.contacts[name].history["ktw"] = kr, ktw

        monkeypatch.setattr(refdem.timestep.GlobalStiffnessTimeStepper, "__call__", wrong)
    else:
        raise ValueError(f"unknown planted bug {bug!r} (known: {', '.join(BUGS)})")


# --- Hertz–Mindlin (refdem.physics_hertz, refdem.laws.hertz_mindlin) ---------------------------------
import refdem.laws.hertz_mindlin  # noqa: E402
import refdem.physics_hertz  # noqa: E402

HERTZ_BUGS = {
    "hertz_kso_one_minus_nu": "Mindlin kso with (1 - nu) instead of (2 - nu) in G*",
    "hertz_damping_half_power": "viscous coefficient growing as un^(1/2) instead of un^(1/4)",
    "hertz_reduced_mass_fixed": "reduced mass m1 m2/(m1 + m2) also against a fixed body",
    "hertz_wall_radius_r": "R* = R instead of R/2 for a sphere on a box",
    "hertz_energy_linear_spring": "normal elastic energy 1/2 |Fn|^2/kn (the linear spring's) instead of 2/5 kno un^2.5",
}
BUGS.update(HERTZ_BUGS)
_plant_before_hertz = plant


def plant(monkeypatch, bug: str) -> None:  # noqa: F811 - the Hertz bugs, then the others
    """:func:`plant` for the Hertz–Mindlin bugs (``HERTZ_BUGS``), the earlier ones otherwise."""
    if bug not in HERTZ_BUGS:
        return _plant_before_hertz(monkeypatch, bug)
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")
    physics = refdem.physics_hertz
    if bug == "hertz_kso_one_minus_nu":
        original = physics.hertz_mindlin_contact_physics

        def wrong(materials, mat1, mat2, radius1, radius2):
            kno, kso, tan_phi = original(materials, mat1, mat2, radius1, radius2)
            va, vb = materials.poisson[mat1], materials.poisson[mat2]
            ga = materials.young[mat1] / (2.0 * (1.0 + va))
            gb = materials.young[mat2] / (2.0 * (1.0 + vb))
            r_eff = radius1 * radius2 / (radius1 + radius2)
            return kno, 8.0 * np.sqrt(r_eff) / ((1.0 - va) / ga + (1.0 - vb) / gb), tan_phi

        monkeypatch.setattr(physics, "hertz_mindlin_contact_physics", wrong)
    elif bug == "hertz_damping_half_power":
        # c = 2 beta sqrt(m kn kn / k_ref): grows as un^(1/2); k_ref = kn of the aluminium impacts at un = 1e-5 m
        k_ref = 1.7e7
        monkeypatch.setattr(refdem.laws.hertz_mindlin, "viscous_coefficients",
                            lambda m, kn, ks, bn, bs: (2.0 * np.sqrt(m * kn * kn / k_ref) * bn,
                                                       2.0 * np.sqrt(m * ks * ks / k_ref) * bs))
    elif bug == "hertz_reduced_mass_fixed":
        monkeypatch.setattr(refdem.laws.hertz_mindlin, "reduced_mass",
                            lambda m1, m2, d1, d2: m1 * m2 / (m1 + m2))
    elif bug == "hertz_wall_radius_r":
        original = physics.HertzMindlinPhysics.__call__

        def wrong(self, scene, table, geom):  # sqrt(R*) of a box contact times sqrt(2): R* = R
            original(self, scene, table, geom)
            if table.name == "box_sphere" and geom.is_new.any():
                new = geom.idx[geom.is_new]
                table.history["kno"][new] *= np.sqrt(2.0)
                table.history["kso"][new] *= np.sqrt(2.0)

        monkeypatch.setattr(physics.HertzMindlinPhysics, "__call__", wrong)
    elif bug == "hertz_energy_linear_spring":
        original = refdem.laws.hertz_mindlin.elastic_energies

        def wrong(table, idx):
            _, shear = original(table, idx)
            fn, kn = table.history["normal_force"][idx], table.history["kn"][idx]
            loaded = kn > 0.0
            return 0.5 * float(np.sum(np.einsum("ij,ij->i", fn, fn)[loaded] / kn[loaded])), shear

        monkeypatch.setattr(refdem.laws.hertz_mindlin, "elastic_energies", wrong)


# --- the reliability faults (issue 14): the behaviours the reliability tests must catch -------------
#: each fault puts back one way results were lost or a bad outcome passed, with what it does
FAULTS = {
    "reuse_by_status": "a sweep reuses any readable ok/unstable file of the point's folder (no case-content, engine or source key)",
    "cache_by_key_file": "the report's cache serves a file whose key file matches, whatever its status or state",
    "failed_replaces_complete": "a run that did not complete replaces the complete results file",
    "energy_ratio_only": "non-finite energies pass (inf > 1000 x inf is false)",
    "escape_bounding_box": "the escape rule for any boxes whose bounding box holds the sphere centres",
    "restart_count_only": "a laboratory restart checks the body count only",
    "no_lock": "no lock on an output folder",
}


def plant_fault(monkeypatch, fault: str) -> None:
    """Put back ``fault`` (see :data:`FAULTS`) in this process (and in processes it forks)."""
    import contextlib
    import json
    from pathlib import Path

    import demval.lab
    import demval.lock
    import demval.results
    import refdem.monitors
    import demval.cache
    from yadebridge.runner import measures as runner_measures

    if fault == "reuse_by_status":
        def old(path, key, statuses=None):
            from demval.sweep import finished_status

            return finished_status(path) in (statuses or ("ok", "unstable"))

        monkeypatch.setattr(demval.cache, "reusable", old)
    elif fault == "cache_by_key_file":
        def old(path, key, statuses=None):
            try:
                return Path(path).exists() and json.loads(demval.cache.key_path(path).read_text()) == key
            except (OSError, ValueError):
                return False

        monkeypatch.setattr(demval.cache, "reusable", old)
    elif fault == "failed_replaces_complete":
        monkeypatch.setattr(demval.results, "is_complete", lambda path: False)
    elif fault == "energy_ratio_only":
        monkeypatch.setattr(refdem.monitors.StabilityMonitor, "_check_finite_energies", lambda self, *a: None)
    elif fault == "escape_bounding_box":
        def old(box_lo, box_hi, centres):
            return bool(np.all((centres >= box_lo.min(axis=0)) & (centres <= box_hi.max(axis=0))))

        monkeypatch.setattr(refdem.monitors, "closes_every_side", old)
        monkeypatch.setattr(runner_measures, "closes_every_side", old)
    elif fault == "restart_count_only":
        def old(case, res, state):
            from demval.resolve import RestartError

            if len(state.pos) != demval.lab.field_of(demval.lab.sample_of(case), "count") + len(demval.lab.WALL_NAMES):
                raise RestartError(f"{res.path}: {len(state.pos)} bodies")

        monkeypatch.setattr(demval.lab, "check_lab_start", old)
    elif fault == "no_lock":
        import demval.cli

        unlocked = lambda directory, wait=False: contextlib.nullcontext(directory)  # noqa: E731
        monkeypatch.setattr(demval.lock, "output_lock", unlocked)
        monkeypatch.setattr(demval.cli, "output_lock", unlocked)
    else:
        raise ValueError(f"unknown planted fault {fault!r} (known: {', '.join(FAULTS)})")


# --- the periodic cell (refdem.periodic, issue 18) --------------------------------------------------
import refdem.periodic.geometry  # noqa: E402
import refdem.periodic.newton  # noqa: E402
import refdem.periodic.stress  # noqa: E402
import demval.contract.periodic  # noqa: E402

PERIODIC_BUGS = {
    "periodic_no_shift_velocity": "the image of body 2 moves with body 2 only: no shift velocity L H_prev c",
    "periodic_no_homo_deform": "Newton without the velocity jump (L - L_prev) x of the homogeneous deformation",
    "periodic_solid_volume": "the cell stress divided by the volume of the solid instead of the cell's",
    "periodic_shear_rate_yx": "the simple-shear rate on L_yx (v_y = rate x) instead of L_xy",
    "periodic_stress_goal_sign": "the protocols' stress-controlled goals with the wrong sign (tension instead of compression)",
}
BUGS.update(PERIODIC_BUGS)
_plant_before_periodic = plant


def plant(monkeypatch, bug: str) -> None:  # noqa: F811 - the periodic bugs, then the others
    """:func:`plant` for the periodic-cell bugs (``PERIODIC_BUGS``), the earlier ones otherwise."""
    if bug not in PERIODIC_BUGS:
        return _plant_before_periodic(monkeypatch, bug)
    # the reference path: the compiled periodic pass is shown bit-identical to it
    # (tests/periodic/test_compiled_periodic.py, with its own bugs planted in the compiled copy)
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")
    if bug == "periodic_no_shift_velocity":
        monkeypatch.setattr(refdem.periodic.geometry, "image_velocity", lambda velocity2, shift_velocity: velocity2)
    elif bug == "periodic_no_homo_deform":
        monkeypatch.setattr(refdem.periodic.newton, "mean_field_jump", lambda d_vel_grad, pos: np.zeros_like(pos))
    elif bug == "periodic_solid_volume":
        monkeypatch.setattr(refdem.periodic.stress, "stress_volume", refdem.periodic.stress.solid_volume)
    elif bug == "periodic_shear_rate_yx":
        protocol = demval.contract.periodic
        right = protocol.PeriodicSimpleShear.controls

        def shear_on_yx(self, start_strain=(0.0, 0.0, 0.0)):
            c = right(self, start_strain)
            c["vel_grad_offdiag"] = [[0.0, 0.0, 0.0], [self.shear_rate, 0.0, 0.0], [0.0, 0.0, 0.0]]
            return c
        monkeypatch.setattr(protocol.PeriodicSimpleShear, "controls", shear_on_yx)
    elif bug == "periodic_stress_goal_sign":
        protocol = demval.contract.periodic
        for cls in (protocol.CellPreparation, protocol.PeriodicTriaxial, protocol.PeriodicSimpleShear):
            def flipped(self, start_strain=(0.0, 0.0, 0.0), _right=cls.controls):
                c = _right(self, start_strain)
                c["goal"] = [-g if c["stress_mask"] & (1 << k) else g for k, g in enumerate(c["goal"])]
                return c
            monkeypatch.setattr(cls, "controls", flipped)
