"""Laboratory tests: generate a sample, prepare it once, load it on each engine from the same state.

The seed paper's procedure (its Sect. 4.1, YADE's GenTriaxialTest): a random, non-overlapping
cloud of spheres in a box larger than the target, compacted isotropically to a confining stress
(with a compaction friction: 0 gives the densest sample) by servo-controlled walls or by radius
growth. Here the *preparation* stages of a case (``prepare = true``) run once, on refdem; the
packing (spheres, walls and contacts with their history) is saved and every engine runs the
remaining stages from that very state (:func:`demval.resolve.restart_state`).

Walls are six fixed boxes, body ids 0-5 in TriaxialStressController's order (left, right,
bottom, top, back, front), followed by the spheres. The sample occupies [0, w] x [0, h] x [0, d];
in the biaxial test the spheres lie in z = 0 with DOFs ``zXY`` blocked and the z walls stand idle
at z = +-depth/2 with depth = 1 m, so that stresses are forces per unit length.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from demval.contract.bodies import BodyState, blocked_mask, disc_mass_inertia, shape_mass_inertia
from demval.contract.contact_physics import NEW_MOMENT_HISTORY, rotational_physics
from demval.case.laboratory import PERIODIC_CLOUD_FRACTION
from demval.contract.fields import DOF_LETTERS, MOMENT_FIELDS, WALL_NAMES
from demval.contract.periodic import CellPreparation, PeriodicSimpleShear, PeriodicTriaxial
from demval.contract.protocol import LAB_STOP_KEYS, ServoSettings
from demval.resolve import (ResolvedRun, RestartError, check_restart_state, material_table, restart_state,
                            time_step)
from demval.results import read_results
from demval.sample import cell_cloud
from demval.sample import (BIAXIAL_DEPTH, FILE_OVERLAP_TOL, MAX_CLOUD_FRACTION, SampleError, field_of,  # noqa: F401
                           draw_radii, random_cloud, read_sample_file, read_sphere_text, sample_file_path,
                           sample_file_sha256, sample_of, stages_of, walled_sample_state, wall_boxes,
                           write_sphere_text)
from demval.shearbox import shear_initial_state, shear_lab_dict

def initial_state(case) -> BodyState:
    """Walls (ids 0-5) and the spheres of the sample, as the body state of :mod:`demval.resolve`."""
    return sample_state(case)[0]


def sample_state(case) -> tuple[BodyState, dict | None]:
    """The sample's body state and live contacts (None but for an ``.h5`` sample file): the shear
    box's plates around a random cloud (:mod:`demval.shearbox`), a random cloud in six walls, or
    the spheres of ``sample.file`` (:func:`demval.sample.walled_sample_state`)."""
    if case.kind == "shear":
        return shear_initial_state(case), None
    return walled_sample_state(case)


# --- the protocol --------------------------------------------------------------------------------------
def _control(axis_spec):
    if axis_spec is None:
        return ["idle", 0.0]
    kind = field_of(axis_spec, "kind")
    if kind is None:  # a plain {"stress": x} / {"strain_rate": x} table
        (kind, value), = dict(axis_spec).items()
    else:
        value = field_of(axis_spec, "value")
    return [str(kind), float(value)]


def stage_dict(stage, planar: bool) -> dict:
    stop = field_of(stage, "stop")
    out = {
        "name": field_of(stage, "name"),
        "control": [_control(field_of(stage, "x")), _control(field_of(stage, "y")), ["idle", 0.0] if planar else _control(field_of(stage, "z"))],
        "method": field_of(stage, "method", "walls"),
        **ServoSettings.from_json(stage).to_json(),
        "record_every": int(field_of(stage, "record_every", 100)),
        "stop": {k: field_of(stop, k) for k in LAB_STOP_KEYS},
    }
    phi = field_of(stage, "friction_deg")
    if phi is not None:
        out["friction_deg"] = float(phi)
    factor = field_of(stage, "dt_factor")  # a frictionless preparation stage's time-step factor (refdem only)
    if factor is not None:
        out["dt_factor"] = float(factor)
    return out


def lab_dict(case, stages) -> dict:
    if case.kind == "shear":
        return shear_lab_dict(case, stages)
    planar = case.kind == "biaxial"
    sample = sample_of(case)
    return {
        "kind": case.kind,
        "walls": {name: i for i, name in enumerate(WALL_NAMES)},
        "thickness": float(field_of(sample, "wall_thickness", 0.01)),
        "stress_update_every": int(field_of(case.numerics, "stress_update_every", 10) or 10),
        "disc_mass": bool(case.kind == "biaxial" and field_of(sample_of(case), "disc_mass", False)),
        "stages": [stage_dict(s, planar) for s in stages],
    }


def with_disc_masses(case, state: BodyState, materials) -> BodyState:
    """Biaxial ``sample.disc_mass``: spheres get the mass and inertia of unit-thickness discs."""
    if not (case.kind == "biaxial" and field_of(sample_of(case), "disc_mass", False)):
        return state
    density = materials.density[state.material]
    return state.with_masses(*shape_mass_inertia(state.radius, state.half_size, density, disc_mass_inertia))


def resolved_lab(case, state: BodyState, contacts, stages) -> ResolvedRun:
    """A resolved run of ``stages`` from ``state`` (walls first, then spheres)."""
    materials = material_table(case)
    state = with_disc_masses(case, state, materials)
    num = case.numerics
    dt, safety, skin = time_step(state, materials, num)
    return ResolvedRun(
        case=case, materials=materials, state=state, dt=dt, steps=None, duration=None,
        timestepper=num.timestepper, safety=safety, skin=skin, contacts=contacts,
        extra={"lab": lab_dict(case, stages)},
    )


def split_stages(case):
    stages = stages_of(case)
    prep = tuple(s for s in stages if field_of(s, "prepare", False))
    rest = tuple(s for s in stages if not field_of(s, "prepare", False))
    return prep, rest


def packing_key(case) -> str:
    """Hash of everything the packing depends on: materials, sample (and the bytes of its file),
    numerics, seed, preparation stages."""
    d = case.to_dict()
    prep = [s for s in d.get("stages", []) if s.get("prepare")]
    key = {k: d.get(k) for k in ("kind", "seed", "materials", "sample", "numerics")}
    key["stages"] = prep
    if sample_file_path(case) is not None:
        key["sample_file_sha256"] = sample_file_sha256(case)
    return hashlib.sha256(json.dumps(key, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def packing_path(case, out_dir) -> Path:
    """Where the packing of ``case`` goes: the file name carries its key."""
    return Path(out_dir) / case.name / f"packing-{packing_key(case)[:16]}.h5"


def preparation_moment_law(case) -> bool:
    """Does the preparation of ``case`` run with the materials' moment law? False when its
    (frictionless) preparation stages say ``moment_law = false`` (the schema has them all agree,
    :func:`demval.case.laboratory.check_preparation_moment_law`)."""
    return all(field_of(s, "moment_law") is not False for s in split_stages(case)[0])


def resolve_preparation(case) -> ResolvedRun:
    """The preparation stages of ``case`` from its sample (:class:`SampleError` without one)."""
    prep, _ = split_stages(case)
    if not prep:
        raise SampleError(f"{case.source or case.name}: no preparation stage (prepare = true) to build the packing")
    state, contacts = sample_state(case)
    resolved = resolved_lab(case, state, contacts, prep)
    if not preparation_moment_law(case):  # without the materials' rolling and twisting moments
        resolved = dataclasses.replace(resolved, materials=dataclasses.replace(resolved.materials, moments=None))
    return resolved


def resolve_sample(case) -> ResolvedRun:
    """The stages of a case without preparation stages, from its sample itself (a file, or the
    random cloud)."""
    state, contacts = sample_state(case)
    return resolved_lab(case, state, contacts, stages_of(case))


def has_preparation(case) -> bool:
    return bool(split_stages(case)[0])


def resolve_loading(case, packing_path) -> ResolvedRun:
    """The non-preparation stages of ``case``, from a saved packing (or any lab results file of
    the same case: :func:`check_lab_start` says what differs otherwise)."""
    res = read_results(packing_path)
    state, contacts = restart_state(res)
    check_restart_state(res, state, len(material_table(case).names))
    check_lab_start(case, res, state)
    _, rest = split_stages(case)
    resolved = resolved_lab(case, state, contacts, rest)
    add_moment_history(resolved)
    return resolved


def expected_sphere_dofs(case) -> str:
    """The blocked DOFs of the spheres of a ``case.kind`` sample (``xyzXYZ`` letters)."""
    return "zXY" if case.kind == "biaxial" else ""


def check_lab_start(case, res, state: BodyState) -> None:
    """Can the loading of ``case`` start from the final state of ``res``? The same case (name),
    kind (the spheres' blocked DOFs: discs of a biaxial test block zXY), six fixed walls first,
    then ``sample.count`` spheres; raises :class:`demval.resolve.RestartError` saying what differs."""
    where = f"{res.path}"
    other = res.attrs.get("case_name")
    if other != case.name:
        raise RestartError(f"{where}: results of case {other!r}, not of {case.name!r} (a {case.kind} test)")
    n_w = len(WALL_NAMES)
    count = int(field_of(sample_of(case), "count"))
    if len(state) != count + n_w:
        raise RestartError(f"{where}: {len(state)} bodies, the case has {count + n_w} ({n_w} walls + {count} spheres)")
    walls_ok = np.all(state.radius[:n_w] == 0) and np.all(state.half_size[:n_w] > 0) and state.blocked[:n_w].all()
    if not walls_ok:
        raise RestartError(f"{where}: bodies 0-{n_w - 1} are not six fixed walls ({', '.join(WALL_NAMES)}) as a "
                           f"{case.kind} test has them")
    if not np.all(state.radius[n_w:] > 0):
        raise RestartError(f"{where}: bodies {n_w}.. are not all spheres")
    want = blocked_mask(expected_sphere_dofs(case))
    differ = ~np.all(state.blocked[n_w:] == want, axis=1)
    if differ.any():
        i = n_w + int(np.flatnonzero(differ)[0])
        have = "".join(d for d, b in zip(DOF_LETTERS, state.blocked[i]) if b) or "none"
        raise RestartError(f"{where}: sphere {i} has blocked DOFs {have!r}; the spheres of a {case.kind} test have "
                           f"{expected_sphere_dofs(case) or 'none'!r} (a packing of another kind)")


def refit_moment_contacts(resolved: ResolvedRun) -> None:
    """Give the restart contacts of ``resolved`` the rolling and twist physics of its own materials.

    In place: kr, ktw, max_roll, max_twist and moment_law of every contact (C,) from its frozen ks
    and the radii, as YADE's Ip2 computes them when a contact is created (yade-formulas §2.2; a
    box-sphere contact takes the sphere's radius for both). For a packing prepared with other
    rolling values than the loading's (a loading-only override, :mod:`demval.sweep`); a no-op
    without restart contacts or without a moment law.
    """
    c, st = resolved.contacts, resolved.state
    moments = getattr(resolved.materials, "moments", None)
    if not c or moments is None:
        return
    id1, id2 = np.asarray(c["id1"]), np.asarray(c["id2"])
    r2 = st.radius[id2]
    r1 = np.where(np.asarray(c["kind"]).astype(str) == "box_sphere", r2, st.radius[id1])
    mat = st.material
    (c["kr"], c["ktw"], c["max_roll"], c["max_twist"], c["moment_law"]) = rotational_physics(
        moments, mat[id1], mat[id2], r1, r2, np.asarray(c["ks"], float))


def add_moment_history(resolved: ResolvedRun) -> None:
    """Restart contacts without the moment law's history (a packing prepared with
    ``moment_law = false``) in a run with a moment law: each gets the history of a contact the
    law creates now, as both engines create it (:data:`NEW_MOMENT_HISTORY`, reference
    orientations the bodies' current ones: YADE's ``createInteraction`` takes them from the
    bodies) and the materials' rolling physics (:func:`refit_moment_contacts`). In place; a no-op
    without restart contacts, without a moment law, or when the contacts carry its history."""
    c, st = resolved.contacts, resolved.state
    if not c or getattr(resolved.materials, "moments", None) is None or "ori1_0" in c:
        return
    n = len(np.asarray(c["id1"]))
    for key, value in NEW_MOMENT_HISTORY.items():
        c[key] = np.full((n, *MOMENT_FIELDS[key]), value)
    c["ori1_0"], c["ori2_0"] = st.ori[np.asarray(c["id1"])].copy(), st.ori[np.asarray(c["id2"])].copy()
    refit_moment_contacts(resolved)


def is_lab(case) -> bool:
    return case.kind in ("triaxial", "biaxial", "shear")


# --- the periodic cell (sample.boundary = "periodic", docs/periodic.md) --------------------------------
#: PeriTriaxController's globUpdate in every periodic stage of a case: the stress is measured every step.
#: With YADE's 5 the controller predicts the stress between refreshes with a rate-to-stress factor
#: 1/l_i times its own rate law's (docs/periodic.md §12): the predicted stress crosses the goal, the
#: stress-controlled axes' rates switch sign, and these switches amplify round-off: from the same
#: 100-sphere packing, a triaxial loading at 0.1 1/s parts refdem from YADE by x10 every 10 steps
#: after step 60 (q: 2e-13 at step 60, 4e-2 at step 240) with 5, and stays within 3e-11 over 300 steps with 1.
CELL_GLOB_UPDATE = 1


def is_periodic(case) -> bool:
    """A laboratory case whose sample fills a periodic cell."""
    return is_lab(case) and bool(getattr(sample_of(case), "periodic", False))


def _cell_material(case) -> dict:
    """The spheres' FrictMat for the cell protocols: young, ks_ratio (YADE's poisson), density."""
    m = case.materials[sample_of(case).material]
    return dict(young=float(m.young), ks_ratio=float(m.stiffness_ratio), density=float(m.density))


def _frictions(case) -> tuple[float, float]:
    """(compaction, loading) friction [deg]: a stage's friction_deg, else unchanged from before it
    (the material's at the start), as in the walled stages."""
    prep, loading = stages_of(case)
    first = prep.friction_deg if prep.friction_deg is not None else case.materials[sample_of(case).material].friction_deg
    return float(first), float(loading.friction_deg if loading.friction_deg is not None else first)


def periodic_preparation(case) -> CellPreparation:
    """The preparation stage of a periodic case as :class:`demval.contract.periodic.CellPreparation`:
    the sample's count and radii, the case seed, the stage's stress (``normal_stress`` of the shear
    kind's compression), its stop rule as PeriTriaxController's maxUnbalanced / relStressTol, its
    max_steps; the shear kind's ``speed`` caps each face's speed at the start (max_strain_rate =
    speed / the cell's side)."""
    sample, (prep, _) = sample_of(case), stages_of(case)
    compaction, loading = _frictions(case)
    stress = prep.normal_stress if case.kind == "shear" else prep.x.value
    out = CellPreparation(count=int(sample.count), radius=float(sample.radius), stress=float(stress),
                          radius_spread=float(sample.radius_spread), seed=int(case.seed),
                          cloud_fraction=PERIODIC_CLOUD_FRACTION, compaction_friction_deg=compaction,
                          friction_deg=loading, max_unbalanced=float(prep.stop.unbalanced),
                          rel_stress_tol=float(prep.stop.stress_tolerance), glob_update=CELL_GLOB_UPDATE,
                          max_steps=int(prep.stop.max_steps))
    if case.kind == "shear":
        out = dataclasses.replace(out, max_strain_rate=float(prep.speed) / cell_cloud(out)["side"])
    return out


def periodic_loading(case, hsize):
    """The loading stage of a periodic case from the cell ``hsize`` it starts in:
    :class:`~demval.contract.periodic.PeriodicTriaxial` (y at its strain rate to stop.axial_strain,
    x and z at the confining stress) or :class:`~demval.contract.periodic.PeriodicSimpleShear`
    (L_xy = shear_speed / h0, h0 the cell's height, under the compression's normal stress, to
    stop.shear_strain = F_xy)."""
    prep, stage = stages_of(case)
    if case.kind == "shear":
        h0 = float(np.linalg.det(hsize)) / float(np.linalg.norm(hsize[:, 0]) * np.linalg.norm(hsize[:, 2]))
        return PeriodicSimpleShear(normal_stress=float(prep.normal_stress), shear_rate=float(stage.shear_speed) / h0,
                                   shear_strain=float(stage.stop.shear_strain), record_every=int(stage.record_every),
                                   glob_update=CELL_GLOB_UPDATE, max_steps=int(stage.stop.max_steps))
    return PeriodicTriaxial(confining_stress=float(stage.x.value), axial_strain=float(stage.stop.axial_strain),
                            strain_rate=float(stage.y.value), record_every=int(stage.record_every), axial_axis=1,
                            glob_update=CELL_GLOB_UPDATE, max_steps=int(stage.stop.max_steps))


def resolved_cell(case, state: BodyState, hsize, stage, friction_deg: float) -> ResolvedRun:
    """A resolved run of one periodic ``stage`` from ``state`` (spheres only) in the cell ``hsize``
    (3,3): ``extra["periodic"]`` holds the stage (``to_json``), its controls, the cell, the FrictMat,
    the friction and the damping; dt is the case's (fixed) step."""
    materials = material_table(case)
    dt, safety, skin = time_step(state, materials, case.numerics)
    periodic = dict(stage=stage.to_json(), controls=stage.controls(), hsize=np.asarray(hsize, float).tolist(),
                    material=_cell_material(case), friction_deg=float(friction_deg),
                    damping=float(case.numerics.damping))
    return ResolvedRun(case=case, materials=materials, state=state, dt=dt, steps=None, duration=None,
                       timestepper="fixed", safety=safety, skin=skin, contacts=None, extra={"periodic": periodic})


def resolve_cell_preparation(case) -> ResolvedRun:
    """The periodic preparation of ``case`` from its random cloud (:func:`demval.sample.cell_cloud`)."""
    prep = periodic_preparation(case)
    cloud = cell_cloud(prep)
    index = list(case.materials).index(sample_of(case).material)
    state = BodyState.boxes_then_spheres(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), cloud["pos"],
                                         cloud["radius"], index)
    return resolved_cell(case, state, np.diag([cloud["side"]] * 3), prep, prep.compaction_friction_deg)


def resolve_cell_loading(case, packing_path) -> ResolvedRun:
    """The loading stage of a periodic ``case`` from a periodic packing (the results file of its
    preparation, with ``final/cell/hsize``), in a fresh cell (F = I) of that shape."""
    res = read_results(packing_path)
    hsize = (res.final.get("cell") or {}).get("hsize")
    if hsize is None or np.shape(hsize) != (3, 3):
        raise RestartError(f"{res.path}: no final/cell/hsize (3x3): not a periodic packing, and {case.name} has "
                           'sample.boundary = "periodic"')
    if res.attrs.get("case_name") != case.name:
        raise RestartError(f"{res.path}: results of case {res.attrs.get('case_name')!r}, not of {case.name!r}")
    state, _ = restart_state(res)
    check_restart_state(res, state, len(case.materials))
    count = int(sample_of(case).count)
    if len(state) != count or not np.all(state.radius > 0):
        raise RestartError(f"{res.path}: {len(state)} bodies; the periodic case has {count} spheres and no walls")
    hsize = np.asarray(hsize, float)
    return resolved_cell(case, state, hsize, periodic_loading(case, hsize), _frictions(case)[1])
