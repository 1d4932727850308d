"""The records container and the monitors.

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
"""

import math

import numpy as np

from .formats import BODY_KEYS, SERIES_KEYS, YADE_ENERGY_PREFIX
from .measures import first_nonfinite, worst_overlap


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
