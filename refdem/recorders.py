"""Recorders: the series and body arrays a results file holds (reporters on the step loop, as in OpenMM).

A record describes the scene after ``step`` completed steps, exactly what YADE holds after
``O.run(step)``: positions x^k, mid-step velocities v^{k-1/2}, and the forces of step k
(computed at x^{k-1}).
"""
from __future__ import annotations

import numpy as np

from demval.contract.fields import BODY_FIELDS, ENERGY_SERIES, SERIES  # noqa: F401
from refdem.laws import hertz_mindlin  # a module reference: tests plant bugs in its energies
from refdem.laws.cohesion_moment import rolling_elastic_energy


def kinetic_energy(bodies) -> float:
    """1/2 m v_i^2 over free translational DOFs + 1/2 I_i w_i^2 over free rotational DOFs [J].

    Imposed motions (blocked DOFs) are not counted: what drives them is ``boundary_work``.
    (``np.add.reduce(x, None)`` is what ``np.sum(x)`` calls, without its Python wrapper.)
    """
    total = np.add.reduce
    trans = 0.5 * total(np.where(~bodies.blocked[:, :3], bodies.mass[:, None] * bodies.vel**2, 0.0), None)
    rot = 0.5 * total(np.where(~bodies.blocked[:, 3:], bodies.inertia * bodies.angvel**2, 0.0), None)
    return float(trans + rot)


def elastic_energies(scene) -> tuple[float, float, int]:
    """Sum of 1/2 |Fn|^2/kn and 1/2 |Fs|^2/ks over real contacts, and their number (``np.add.reduce``
    as in :func:`kinetic_energy`)."""
    en = es = 0.0
    count = 0
    total = np.add.reduce
    for table in scene.contacts.values():
        if len(table) == 0:  # no pairs, no real contact
            continue
        idx = table.real_ids()
        if len(idx) == 0:
            continue
        h = table.history
        count += len(idx)
        if "kno" in h:  # Hertz–Mindlin: 2/5 kno un^2.5 and the elastic shear spring

            normal, shear = hertz_mindlin.elastic_energies(table, idx)
            en, es = en + normal, es + shear
            continue
        fn, fs = h["normal_force"][idx], h["shear_force"][idx]
        en += 0.5 * float(total(np.einsum("ij,ij->i", fn, fn) / h["kn"][idx], None))
        ks = h["ks"][idx]
        es += 0.5 * float(total(np.einsum("ij,ij->i", fs, fs)[ks > 0] / ks[ks > 0], None))
    return en, es, count


class Recorder:
    """Collects series rows (and body arrays when asked) in memory.

    ``extra(scene) -> dict`` adds more series to every record (a laboratory run's series); the
    same keys at every record.
    """

    def __init__(self, record_bodies: bool, extra=None):
        self.record_bodies = record_bodies
        self.extra = extra
        self.rows = {k: [] for k in SERIES}
        self.body_rows = {k: [] for k in BODY_FIELDS}
        self.last_step = None

    def __call__(self, scene) -> tuple[float, float]:
        if self.last_step == scene.step:
            return self.latest
        kin = kinetic_energy(scene.bodies)
        en, es, count = elastic_energies(scene)
        e = scene.energy
        values = dict(
            time=scene.time,
            step=scene.step,
            dt=scene.dt,
            kinetic_energy=kin,
            elastic_energy_normal=en,
            elastic_energy_shear=es,
            friction_dissipation=e.get("friction_dissipation", 0.0),
            damping_dissipation=e.get("damping_dissipation", 0.0),
            gravity_work=e.get("gravity_work", 0.0),
            boundary_work=e.get("boundary_work", 0.0),
            n_contacts=count,
        )
        if "viscous_dissipation" in e:  # a law with contact viscosity (refdem.laws.hertz_mindlin)
            values["viscous_dissipation"] = e["viscous_dissipation"]
        if "rolling_dissipation" in e:  # the cohesion-moment law runs (refdem.laws.cohesion_moment)

            values.update(elastic_energy_rolling=rolling_elastic_energy(scene),
                          rolling_dissipation=e["rolling_dissipation"])
        if self.extra is not None:
            values.update(self.extra(scene))
        for k, v in values.items():
            self.rows.setdefault(k, []).append(v)
        if self.record_bodies:
            b = scene.bodies
            for k, arr in zip(BODY_FIELDS, (b.pos, b.vel, b.angvel, b.force, b.torque, b.ori)):
                self.body_rows[k].append(arr.copy())
        self.last_step = scene.step
        self.latest = (kin, en + es)
        return self.latest

    def series(self) -> dict[str, np.ndarray]:
        out = {k: np.asarray(v, dtype=float) for k, v in self.rows.items()}
        out["step"] = out["step"].astype(np.int64)
        out["n_contacts"] = out["n_contacts"].astype(np.int64)
        if "stage" in out:
            out["stage"] = out["stage"].astype(np.int64)
        return out

    def bodies(self, radius: np.ndarray) -> dict[str, np.ndarray] | None:
        if not self.record_bodies or not self.body_rows["pos"]:
            return None
        out = {k: np.stack(v) for k, v in self.body_rows.items()}
        out["radius"] = radius.copy()
        return out
