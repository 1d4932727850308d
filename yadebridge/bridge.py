"""Our side of the bridge: a resolved run -> a YADE job -> the common results file.

The job file carries the parameters and the explicit initial state (the very arrays refdem starts
from); the fixed runner script builds the scene from it inside ``yade``; its outputs are turned
into the results file of :mod:`demval.results` with refdem's series names and conventions:

==========================  ===============================================================
results series              from YADE
==========================  ===============================================================
time, step, dt              recorder (step = O.iter + 1 in the last engine)
kinetic_energy              runner, from the body states, free DOFs only (as refdem)
elastic_energy_*            runner, ½|Fn|²/kn and ½|Fs|²/ks of the live contacts
friction_dissipation        ``O.energy['plastDissip']`` (the same formula as refdem); with the
                            cohesion-moment law ``O.energy['shearDissip']``
rolling_dissipation         moment law only: ``bendingDissip + twistDissip`` (incremental form);
                            NaN in the total form, whose cap YADE books every step although it
                            is reversible (refdem books 0 and counts the capped potential as
                            elastic energy)
elastic_energy_rolling      moment law only: runner, from the moments / rotations of the contacts
damping_dissipation         ``O.energy['nonviscDamp']`` (YADE's estimate λ dt Σ|v||f+mg|, *not*
                            refdem's exact discrete work: equal to O(dt))
gravity_work                ``-O.energy['gravWork']`` (velocities one half-step earlier than refdem)
boundary_work               not tracked by YADE: NaN
yade_energy_<key>           every ``O.energy`` key, as YADE computes it
==========================  ===============================================================
"""
from __future__ import annotations

import time as _time
from pathlib import Path

import numpy as np

from demval.contract.bodies import shape_mass_inertia
from demval.contract.fields import DOF_LETTERS, HERTZ_FIELDS, MOMENT_FIELDS, MOMENT_JOB_FIELDS, dof_text, records_bodies
from demval.contract.results_format import root_attrs
from demval.results import write_results
from yadebridge.job import write_job
from yadebridge.periodic import run_resolved_cell
from yadebridge.process import run_yade_job, yade_version


def _moment_blocks(mats, k: int) -> dict:
    """The job's ``rolling`` / ``cohesion`` blocks of material ``k`` (none for a plain FrictMat)."""
    cm = getattr(mats, "moments", None)
    if cm is None:
        return {}
    out = {}
    if cm.rolling[k]:
        out["rolling"] = dict(alpha_kr=float(cm.alpha_kr[k]), alpha_ktw=float(cm.alpha_ktw[k]),
                              eta_roll=cm.eta_roll[k], eta_twist=cm.eta_twist[k], form=cm.form)
    if cm.cohesive[k]:
        if cm.disables_friction[k]:
            raise ValueError(f"material {mats.names[k]!r}: cohesion.disables_friction is not supported by the YADE "
                             "runner (CohFrictPhys.cohesionDisablesFriction has no material or Ip2 setting); "
                             "run it on refdem only")
        out["cohesion"] = dict(normal=float(cm.normal_cohesion[k]), shear=float(cm.shear_cohesion[k]),
                               fragile=bool(cm.fragile[k]), set_on=cm.set_on)
    return out


def job_from_resolved(resolved, output_dir) -> dict:
    """The JSON job (format ``demval-yade-job/1``) of a resolved run."""
    case, st, mats = resolved.case, resolved.state, resolved.materials
    law_key = "stiffness_ratio" if mats.contact is None else "poisson"  # the key the law reads
    materials = [
        dict(name=name, young=float(mats.young[k]), **{law_key: float(getattr(mats, law_key)[k])},
             friction_deg=float(np.degrees(mats.friction_angle[k])), density=float(mats.density[k]),
             **_moment_blocks(mats, k))
        for k, name in enumerate(mats.names)
    ]
    bodies = []
    for k in range(len(st)):
        body = dict(
            center=st.pos[k].tolist(),
            orientation=st.ori[k].tolist(),
            velocity=st.vel[k].tolist(),
            angular_velocity=st.angvel[k].tolist(),
            material=int(st.material[k]),
            blocked_dofs=dof_text(st.blocked[k]),
        )
        if st.radius[k] > 0:
            body.update(shape="sphere", radius=float(st.radius[k]))
        else:
            body.update(shape="box", half_size=st.half_size[k].tolist())
        bodies.append(body)
    contacts = []
    if resolved.contacts:
        c = resolved.contacts
        for k in range(len(c["id1"])):
            contacts.append(dict(
                id1=int(c["id1"][k]), id2=int(c["id2"][k]), normal=np.asarray(c["normal"][k]).tolist(),
                shear_force=np.asarray(c["shear_force"][k]).tolist(), kn=float(c["kn"][k]),
                ks=float(c["ks"][k]), tan_phi=float(c["tan_phi"][k]),
                **{key: np.asarray(c[key][k], float).tolist() for key in MOMENT_JOB_FIELDS + tuple(HERTZ_FIELDS)
                   if key in c},
            ))
    num, run, mon = case.numerics, case.run, case.monitors
    return {
        "format": "demval-yade-job/1",
        "case_name": case.name,
        "materials": materials,
        "bodies": bodies,
        "contacts": contacts,
        "numerics": {
            "dt": resolved.dt,
            "timestepper": resolved.timestepper,
            "gsts_safety": resolved.safety,
            "damping": float(num.damping),
            "damp_gravity": bool(num.damp_gravity),
            "gravity": list(map(float, num.gravity)),
            # YADE's verletDist is the bound enlargement; ours is the same absolute skin
            "verlet_dist": float(resolved.skin),
        },
        "run": {
            "steps": resolved.steps,
            "duration": resolved.duration,
            "record_every": int(run.record_every),
            "record_bodies": records_bodies(run.record_bodies, len(bodies)),
            "flush_every_s": 2.0,
            "monitors": {
                "check_every": int(mon.check_every),
                "max_overlap_fraction": float(mon.max_overlap_fraction),
                "energy_growth_factor": float(mon.energy_growth_factor),
            },
        },
        "output_dir": str(Path(output_dir).resolve()),
        # the contact law when it is not the linear one, with the case's damping keys as given
        **({"contact": {"model": case.contact.model, **dict(mats.contact.given)}} if mats.contact is not None else {}),
        **({"lab": resolved.extra["lab"]} if "lab" in resolved.extra else {}),
    }


def _series(records: dict, form: str | None = None) -> dict[str, np.ndarray]:
    n = len(records.get("step", ()))
    get = lambda key: np.asarray(records.get(key, np.zeros(n)), float)  # noqa: E731
    out = {
        "time": get("time"),
        "step": np.asarray(records.get("step", np.zeros(n)), np.int64),
        "dt": get("dt"),
        "kinetic_energy": get("kinetic_energy"),
        "elastic_energy_normal": get("elastic_energy_normal"),
        "elastic_energy_shear": get("elastic_energy_shear"),
        "friction_dissipation": (get("yade_energy_plastDissip") + get("yade_energy_shearDissip")
                                 + get("yade_energy_mindlinFrictionDissip")),
        "damping_dissipation": get("yade_energy_nonviscDamp"),
        "gravity_work": -get("yade_energy_gravWork"),
        "boundary_work": np.full(n, np.nan),
        "n_contacts": np.asarray(records.get("n_contacts", np.zeros(n)), np.int64),
    }
    if "yade_energy_mindlinViscousDissip" in records:  # the Hertz-Mindlin law ran (contact viscosity)
        out["viscous_dissipation"] = get("yade_energy_mindlinViscousDissip")
    if "elastic_energy_rolling" in records:  # the moment law ran
        out["rolling_dissipation"] = (get("yade_energy_bendingDissip") + get("yade_energy_twistDissip")
                                      if form == "incremental" else np.full(n, np.nan))
    # everything else the runner records (laboratory series, YADE's energy keys) passes through
    body_keys = {"pos", "vel", "angvel", "force", "torque", "orientation"}
    out.update({k: np.asarray(v) for k, v in records.items() if k not in out and k not in body_keys and np.ndim(v) == 1})
    return out


def final_from_yade(final_state: dict, resolved) -> dict:
    """The runner's ``final_state.json`` in the layout of ``final/`` (see docs/results.md)."""
    bodies = final_state["bodies"]
    radius = np.array([b.get("radius", 0.0) for b in bodies], float)
    half = np.array([b.get("half_size", (0.0, 0.0, 0.0)) for b in bodies], float)
    material = np.array([b["material"] for b in bodies], np.int64)
    mass, inertia = shape_mass_inertia(radius, half, resolved.materials.density[material])
    contacts = final_state["contacts"]
    c = {
        "kind": np.array(["sphere_sphere" if radius[ct["id1"]] > 0 else "box_sphere" for ct in contacts], dtype=str),
        "id1": np.array([ct["id1"] for ct in contacts], np.int64),
        "id2": np.array([ct["id2"] for ct in contacts], np.int64),
    }
    for key, src in (("normal", "normal"), ("shear_force", "shear_force"), ("normal_force", "normal_force"),
                     ("contact_point", "contact_point")):
        c[key] = np.array([ct[src] for ct in contacts], float).reshape(-1, 3)
    for key, src in (("kn", "kn"), ("ks", "ks"), ("tan_phi", "tan_phi"), ("un", "penetration_depth")):
        c[key] = np.array([ct[src] for ct in contacts], float)
    if contacts and "kno" in contacts[0]:  # the Hertz-Mindlin law ran: its history, for restarts
        for key, shape in HERTZ_FIELDS.items():
            c[key] = np.array([ct[key] for ct in contacts], float).reshape((-1, *shape))
    if contacts and "ori1_0" in contacts[0]:  # the moment law ran: its history, for restarts
        for key, shape in MOMENT_FIELDS.items():
            c[key] = np.array([ct[key] for ct in contacts], float).reshape((-1, *shape))
    return dict(
        bodies=dict(
            pos=np.array([b["pos"] for b in bodies], float), radius=radius, half_size=half,
            vel=np.array([b["vel"] for b in bodies], float), angvel=np.array([b["angvel"] for b in bodies], float),
            orientation=np.array([b["orientation"] for b in bodies], float), material=material,
            blocked=np.array([[d in b["blocked_dofs"] for d in DOF_LETTERS] for b in bodies], bool),
            mass=mass, inertia=inertia,
        ),
        contacts=c if contacts else {},
        time=np.float64(final_state["time"]),
        step=np.int64(final_state["step"]),
        dt=np.float64(final_state["dt"]),
    )


def run_resolved(resolved, out_path, *, progress: bool = True, threads: int = 1) -> Path:
    """Run a resolved case in YADE; write ``out_path`` (YADE's log and job beside it, in ``yade/``)."""
    if "periodic" in resolved.extra:  # a periodic-cell stage (demval.lab.resolved_cell)
        return run_resolved_cell(resolved, out_path, threads=threads)
    out_path = Path(out_path)
    workdir = out_path.parent / "yade"
    workdir.mkdir(parents=True, exist_ok=True)
    job_path = write_job(job_from_resolved(resolved, workdir), workdir / "job.json")
    start = _time.perf_counter()
    run = run_yade_job(job_path, workdir, timeout_s=resolved.case.run.timeout_s, threads=threads, progress=progress)
    wall = run.summary.get("wall_time_s", run.wall_time_s) if run.summary else run.wall_time_s
    moments = getattr(resolved.materials, "moments", None)
    series = _series(run.records, None if moments is None else moments.form)
    bodies = None
    if "pos" in run.records:
        bodies = {k: run.records[k] for k in ("pos", "vel", "angvel", "force", "torque", "orientation") if k in run.records}
        bodies["radius"] = resolved.state.radius.copy()
    final = final_from_yade(run.final_state, resolved) if run.final_state else {}
    steps = int(series["step"][-1]) if len(series["step"]) else 0
    attrs = root_attrs(
        resolved.case,
        engine="yade",
        engine_version=yade_version(),
        dt=float(series["dt"][-1]) if len(series["dt"]) else resolved.dt,
        steps=steps,
        wall_time_s=float(wall if wall is not None else _time.perf_counter() - start),
        status=run.status,
        message=run.message or "",
        threads=threads,
        log=str(run.log_path) if run.log_path else "",
        **({"kind": "shear"} if resolved.extra.get("lab", {}).get("kind") == "shear" else {}),
    )
    return write_results(out_path, attrs, series, bodies, final)
