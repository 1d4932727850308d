"""Stability monitors: a blow-up is a recorded outcome with a diagnostic, never a garbage curve.

Checked every ``check_every`` steps, at step 1 and at every record by both engines with the same rules
(the YADE runner's ``Monitor`` applies them to YADE's state):

1. non-finite positions, velocities or forces (names the body and the quantity), and a non-finite
   energy (kinetic, elastic, or an accumulated work or dissipation: names the series), which an
   energy ratio cannot catch (inf > 1000 x inf is false);
2. an overlap larger than ``max_overlap_fraction`` of the smaller radius (names the contact);
3. kinetic energy above ``energy_growth_factor`` times the reference energy (initial kinetic +
   elastic energy plus the magnitude of the work put in by gravity and by moving boundaries);
4. a sphere leaving the walls of a contained scene (:class:`EscapeDomain`, names the body and
   its distance outside).

Between full checks refdem runs :meth:`StabilityMonitor.sentinel` after every step: one reduction
over the positions and velocities (a NaN or inf anywhere shows in the sum the step it appears),
the largest overlap of the contacts and the escape rule, so a blow-up is caught within a step of
its first non-finite value, excessive overlap or escape.
"""
from __future__ import annotations

import math

import numpy as np

from demval.contract import quaternion
from refdem.compiled import module as compiled_module  # refdem.compiled.<name>, imported once


class Instability(RuntimeError):
    """Raised by :class:`StabilityMonitor`; the message names the step, the body or contact and the quantity."""


#: a contained sphere escapes when its centre is this many largest diameters outside the walls' box
CONTAINED_MARGIN_DIAMETERS = 1.0


def box_half_extents(half_size: np.ndarray, ori: np.ndarray) -> np.ndarray:
    """(B,3) half extents along the global axes of boxes of half sizes (B,3) and orientations (B,4):
    sum_j |R_ij| h_j."""
    return np.einsum("bij,bj->bi", np.abs(quaternion.to_matrix(ori)), half_size)


def closes_every_side(box_lo: np.ndarray, box_hi: np.ndarray, centres: np.ndarray) -> bool:
    """Do boxes (bounds (B,3), (B,3)) close the points ``centres`` (S,3) in on all six sides?

    Side -a (+a) of axis a is closed when one box lies wholly at or below the lowest (at or above
    the highest) centre along a and spans the centres' range along the two other axes: the six
    walls of a laboratory test, the shear box. A floor with one side wall (an open corner), a
    channel or an incline leave sides open: bodies may leave them.
    """
    c_lo, c_hi = centres.min(axis=0), centres.max(axis=0)
    for a in range(3):
        others = [k for k in range(3) if k != a]
        spans = np.all((box_lo[:, others] <= c_lo[others]) & (box_hi[:, others] >= c_hi[others]), axis=1)
        if not (spans & (box_hi[:, a] <= c_lo[a])).any() or not (spans & (box_lo[:, a] >= c_hi[a])).any():
            return False
    return True


class EscapeDomain:
    """Where the spheres must stay: the rule of monitor 4, fixed at the start of a run.

    Only *closed* scenes have walls to leave: boxes that close the initial sphere centres in on
    every side (:func:`closes_every_side`: the six walls of a laboratory test, the shear box). A sphere escapes when
    its centre lies more than ``CONTAINED_MARGIN_DIAMETERS`` x the largest sphere diameter outside
    the *current* bounding box of the boxes (walls move). In open scenes (no walls, a floor, an
    incline, a floor with a side wall) a body may fly anywhere: a sphere rolling off an incline,
    bouncing out of a corner or two spheres flying apart are physics, and a blow-up there is
    caught by the other monitors.
    """

    def __init__(self, pos, radius, half_size, ori, is_sphere):
        s, boxes = np.asarray(is_sphere, bool), ~np.asarray(is_sphere, bool)
        self.box_ids = np.flatnonzero(boxes)
        r = np.asarray(radius, float)
        self.margin = CONTAINED_MARGIN_DIAMETERS * 2.0 * float(r[s].max()) if s.any() else 0.0
        self._ori = self._ext = None
        self.contained = False
        if len(self.box_ids) >= 2 and s.any():
            ext = box_half_extents(half_size[boxes], ori[boxes])
            self.contained = closes_every_side(pos[boxes] - ext, pos[boxes] + ext, pos[s])

    def bounds(self, pos, half_size, ori) -> tuple[np.ndarray, np.ndarray]:
        """The current (lo, hi) a sphere centre must stay within (contained scenes only)."""
        b = self.box_ids
        if self._ori is None or not np.array_equal(ori[b], self._ori):  # walls rarely turn: cache
            self._ori = ori[b].copy()
            self._ext = box_half_extents(half_size[b], self._ori)
        centres = pos[b]
        return (centres - self._ext).min(axis=0) - self.margin, (centres + self._ext).max(axis=0) + self.margin


def escaped(pos: np.ndarray, is_sphere: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[int, float] | None:
    """(body id, distance outside [lo, hi]) of the sphere farthest outside, or None if all are in."""
    out = np.maximum(lo - pos, 0.0) + np.maximum(pos - hi, 0.0)
    dist = np.where(is_sphere, np.linalg.norm(out, axis=1), 0.0)
    i = int(np.argmax(dist))
    return (i, float(dist[i])) if dist[i] > 0.0 else None


class StabilityMonitor:
    def __init__(self, check_every: int, max_overlap_fraction: float, energy_growth_factor: float):
        self.check_every = int(check_every)
        self.max_overlap_fraction = float(max_overlap_fraction)
        self.energy_growth_factor = float(energy_growth_factor)
        self.initial_energy = None
        self.domain = None
        self._r_min = None  # smallest sphere radius: a quick bound before the per-contact test
        self._compiled = None  # whether the sentinel's compiled pre-check runs (decided at its first call)

    def sentinel(self, scene) -> None:
        """The cheap check after every step: non-finite state anywhere, excessive overlap, escape.

        With Numba (:func:`refdem.compiled.use_compiled`) :meth:`_all_clear` first answers whether
        all three would find nothing, in compiled loops; when it cannot say so, the checks below run."""
        if self._use_compiled() and self._all_clear(scene):
            return
        b = scene.bodies
        if not (np.isfinite(b.pos.sum()) and np.isfinite(b.vel.sum()) and np.isfinite(b.angvel.sum())):
            self._check_finite(scene)
        self._check_overlaps(scene)
        self._check_escape(scene)

    def _use_compiled(self) -> bool:
        """Whether the compiled pre-checks run (decided at the first call, :func:`refdem.compiled.use_compiled`)."""
        if self._compiled is None:
            from refdem.compiled import use_compiled

            self._compiled = use_compiled()
        return self._compiled

    def _all_clear(self, scene, forces: bool = False, escape: bool = True) -> bool:
        """True when the sentinel's three checks provably find nothing (:mod:`refdem.compiled.checks`):
        a finite state (with ``forces``, the forces and torques too: :meth:`_check_finite`), no real
        ``un`` above the overlap limit, every centre within the escape bounds (unless not ``escape``)."""
        checks = compiled_module("checks")
        b = scene.bodies
        if not checks.finite_state(b.pos, b.vel, b.angvel):
            return False
        if forces and not checks.finite_state(b.force, b.torque, b.force):
            return False
        limit = self._overlap_limit(b)
        for table in scene.contacts.values():
            if len(table) and not checks.overlaps_within(table["un"], table.real, limit):
                return False
        if not escape:
            return True
        if self.domain is None:
            self.domain = EscapeDomain(b.pos, b.radius, b.half_size, b.ori, b.is_sphere)
        d = self.domain
        if not d.contained:
            return True
        return d._ori is not None and checks.inside_bounds(b.pos, b.ori, d.box_ids, d._ori, d._ext, d.margin)

    def reference_energy(self, scene, kinetic: float, elastic: float) -> float:
        # initial overlaps become contacts during step 1 (their forces are those of the initial
        # positions): the initial energy is the kinetic energy of step 0 plus the elastic one of step 1
        if scene.step == 0:
            self.initial_kinetic = kinetic
            self.initial_energy = kinetic + elastic
        elif scene.step == 1:
            self.initial_energy = max(self.initial_energy, self.initial_kinetic + elastic)
        e = scene.energy
        return self.initial_energy + abs(e.get("gravity_work", 0.0)) + abs(e.get("boundary_work", 0.0)) + 1e-300

    def _check_finite(self, scene) -> None:
        b, step = scene.bodies, scene.step
        for name in ("pos", "vel", "angvel", "force", "torque"):
            bad = ~np.isfinite(getattr(b, name)).all(axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise Instability(f"step {step}: body {i} has a non-finite {name} {getattr(b, name)[i].tolist()}")

    def _check_escape(self, scene) -> None:
        b = scene.bodies
        if self.domain is None:
            self.domain = EscapeDomain(b.pos, b.radius, b.half_size, b.ori, b.is_sphere)
        if not self.domain.contained:
            return
        lo, hi = self.domain.bounds(b.pos, b.half_size, b.ori)
        if np.all(b.pos.min(axis=0) >= lo) and np.all(b.pos.max(axis=0) <= hi):  # box centres lie within too
            return
        out = escaped(b.pos, b.is_sphere, lo, hi)
        if out is not None:
            i, dist = out
            raise Instability(
                f"step {scene.step}: sphere {i} left the walls: its centre {b.pos[i].tolist()} is {dist:.4g} m outside "
                f"the walls' bounding box grown by {self.domain.margin:.4g} m (lo {lo.tolist()}, hi {hi.tolist()})"
            )

    def _check_finite_energies(self, scene, kinetic: float, elastic: float) -> None:
        values = {"kinetic_energy": kinetic, "elastic_energy": elastic, **scene.energy}
        for name, value in values.items():  # a float (np.float64 too) by math.isfinite: np.isfinite's answer
            if not (math.isfinite(value) if isinstance(value, float) else np.all(np.isfinite(value))):
                raise Instability(f"step {scene.step}: non-finite {name} {value}")

    def check(self, scene, kinetic: float, elastic: float) -> None:
        """Monitors 1-4 (module docstring), in that order. With compiled kernels the state and
        overlap checks run only when :meth:`_all_clear` cannot say they find nothing; the escape
        check always runs (the full check stays independent of the sentinel's compiled bounds)."""
        clear = self._use_compiled() and self._all_clear(scene, forces=True, escape=False)
        if not clear:
            self._check_finite(scene)
        self._check_finite_energies(scene, kinetic, elastic)
        if not clear:
            self._check_overlaps(scene)
        self._check_escape(scene)
        ref = self.reference_energy(scene, kinetic, elastic)
        if kinetic > self.energy_growth_factor * ref:
            raise Instability(
                f"step {scene.step}: kinetic energy {kinetic:.4g} J exceeds {self.energy_growth_factor:g} x the reference "
                f"energy {ref:.4g} J (initial + |gravity work| + |boundary work|)"
            )

    def _overlap_limit(self, b) -> float:
        """The largest ``un`` no contact can exceed the limit with: the fraction of the smallest radius."""
        if self._r_min is None:
            self._r_min = float(b.radius[b.is_sphere].min()) if b.is_sphere.any() else np.inf
        return self.max_overlap_fraction * self._r_min

    def _check_overlaps(self, scene) -> None:
        b, step = scene.bodies, scene.step
        limit = self._overlap_limit(b)
        for table in scene.contacts.values():
            un = table["un"][table.real]
            if len(un) == 0 or un.max() <= limit:  # no contact can exceed
                continue
            idx = table.real_ids()
            r = np.where(b.is_sphere[table.id1[idx]], np.minimum(b.radius[table.id1[idx]], b.radius[table.id2[idx]]), b.radius[table.id2[idx]])
            frac = table["un"][idx] / r
            worst = int(np.argmax(frac))
            if frac[worst] > self.max_overlap_fraction:
                raise Instability(
                    f"step {step}: contact {int(table.id1[idx][worst])}-{int(table.id2[idx][worst])} overlaps by "
                    f"{frac[worst]:.3g} of the smaller radius (limit {self.max_overlap_fraction:g})"
                )


class SentinelEngine:
    """Runs :meth:`StabilityMonitor.sentinel` at the start of every step, on the state the previous
    step left (step count, positions and forces all of that step), for loops that do not call it
    themselves (the laboratory stage loop). Put it first in the engine list."""

    def __init__(self, monitor: StabilityMonitor):
        self.monitor = monitor

    def __call__(self, scene) -> None:
        if scene.step > 0:
            self.monitor.sentinel(scene)
