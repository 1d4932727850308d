"""Analytic answers of elementary Hertz–Mindlin contact problems, and how to measure them.

Closed forms (written from the contact mechanics, not from either engine; refdem's law is in
refdem/laws/hertz_mindlin.py, YADE's in pkg/dem/HertzMindlin.cpp):

Hertz normal contact of two elastic spheres, reduced mass m* (the sphere's mass against a fixed
body), effective modulus and radius (Johnson 1985, Eq. 4.22-4.23)

    E* = 1 / ((1 - nu1^2)/E1 + (1 - nu2^2)/E2),   R* = R1 R2 / (R1 + R2),   Fn = kno d^(3/2),
    kno = 4/3 E* sqrt(R*)                                                            (A1)

YADE's rule for a box contact gives the sphere's radius for both bodies: R* = R/2 against a wall.
An undamped impact at relative normal speed v conserves 1/2 m* v^2 = 2/5 kno d^(5/2) at the peak:

    d_max = (5 m* v^2 / (4 kno))^(2/5),   F_max = kno d_max^(3/2)                    (A2)
    t_c = 2 int_0^d_max dd / sqrt(v^2 - 4 kno d^(5/2) / (5 m*)) = C d_max / v,
    C = 2 int_0^1 dx / sqrt(1 - x^(5/2)) = 4/5 B(2/5, 1/2) = 2.94328...              (A3)

and the rebound speed is v (e = 1). With viscous damping c = 2 beta sqrt(m* kn), kn = 3/2 kno d^(1/2)
(the Tsuji et al. 1992 form), the restitution coefficient is independent of v; Thornton et al.
(2013) Eq. B6-B7 give beta for a target e (refdem.physics_hertz.thornton_damping_ratio): the
measured e must equal the requested one to the accuracy of their fit.

Mindlin's tangential stiffness without slip (Mindlin 1949; Johnson 1985 Eq. 7.33 per body):

    ks = 8 G* sqrt(R* d),   G* = 1 / ((2 - nu1)/G1 + (2 - nu2)/G2),  G_i = E_i / (2 (1 + nu_i))   (A4)

Oblique impact on a fixed wall in gross sliding (the contact slides during the whole impact):
rigid-body impulses with |J_t| = mu |J_n| (:func:`validation.analytic.oblique_sliding_rebound`).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import beta as _beta

from validation.analytic import measure_impact, oblique_sliding_rebound, pair_overlap, plane_overlap

#: the constant C of (A3): 4/5 B(2/5, 1/2)
HERTZ_DURATION = 0.8 * float(_beta(0.4, 0.5))


def effective_modulus(e1: float, nu1: float, e2: float, nu2: float) -> float:
    """E* of (A1)."""
    return 1.0 / ((1.0 - nu1**2) / e1 + (1.0 - nu2**2) / e2)


def hertz_kno(e1, nu1, e2, nu2, r1, r2) -> float:
    """kno = 4/3 E* sqrt(R*) of (A1) [N/m^1.5]."""
    return 4.0 / 3.0 * effective_modulus(e1, nu1, e2, nu2) * math.sqrt(r1 * r2 / (r1 + r2))


def mindlin_kso(e1, nu1, e2, nu2, r1, r2) -> float:
    """kso = 8 G* sqrt(R*) of (A4): ks = kso sqrt(d) [N/m^1.5]."""
    g1, g2 = e1 / (2.0 * (1.0 + nu1)), e2 / (2.0 * (1.0 + nu2))
    return 8.0 / ((2.0 - nu1) / g1 + (2.0 - nu2) / g2) * math.sqrt(r1 * r2 / (r1 + r2))


def peak_overlap(v: float, m_eff: float, kno: float) -> float:
    """d_max of (A2)."""
    return (5.0 * m_eff * v**2 / (4.0 * kno)) ** 0.4


def peak_force(v: float, m_eff: float, kno: float) -> float:
    """F_max = kno d_max^(3/2) of (A2)."""
    return kno * peak_overlap(v, m_eff, kno) ** 1.5


def contact_duration(v: float, m_eff: float, kno: float) -> float:
    """t_c = C d_max / v of (A3)."""
    return HERTZ_DURATION * peak_overlap(v, m_eff, kno) / v


# --- the problems the bundled cases pose --------------------------------------------------------
def _material(case, body):
    m = case.materials[body.material]
    return m.young, m.poisson


def _mass(case, body) -> float:
    return 4.0 / 3.0 * math.pi * body.radius**3 * case.materials[body.material].density


def _mu(case) -> float:
    return math.tan(math.radians(min(m.friction_deg for m in case.materials.values())))


def expected_restitution(case) -> float:
    """The normal restitution coefficient the case asks for (1 without damping)."""
    c = case.contact
    if c.restitution is not None:
        return c.restitution
    if c.beta_n is not None and c.beta_n != 0.0:
        raise ValueError("damping given as beta_n: no closed-form restitution to compare with")
    return 1.0


def _impact_errors(case, res, overlap, v_in, v_out, m_eff, kno, force) -> dict[str, float]:
    e_expected = expected_restitution(case)
    errors = dict(restitution=abs(v_out / v_in - e_expected))
    if e_expected == 1.0:  # the closed forms (A2), (A3) are those of the undamped contact
        got = measure_impact(np.asarray(res.series["time"]), overlap)
        errors.update(
            peak_overlap=abs(got["peak_overlap"] / peak_overlap(v_in, m_eff, kno) - 1),
            duration=abs(got["duration"] / contact_duration(v_in, m_eff, kno) - 1),
            peak_force=abs(float(np.max(np.linalg.norm(force, axis=1))) / peak_force(v_in, m_eff, kno) - 1),
        )
    return errors


def head_on_errors(case, res) -> dict[str, float]:
    """Two free spheres along x: restitution |e - e_n|; undamped also relative errors of d_max,
    t_c and F_max."""
    b1, b2 = case.bodies[0], case.bodies[1]
    m1, m2 = _mass(case, b1), _mass(case, b2)
    kno = hertz_kno(*_material(case, b1), *_material(case, b2), b1.radius, b2.radius)
    v_in = b1.velocity[0] - b2.velocity[0]
    vel = res.bodies["vel"][-1]
    return _impact_errors(case, res, pair_overlap(res.bodies["pos"], res.bodies["radius"], 0, 1), v_in,
                          vel[1, 0] - vel[0, 0], m1 * m2 / (m1 + m2), kno, res.bodies["force"][:, 0])


def wall_errors(case, res) -> dict[str, float]:
    """A sphere falling along -z on the top face of a fixed box (body 1): m* = m, R* = R/2."""
    s, box = case.bodies[0], case.bodies[1]
    kno = hertz_kno(*_material(case, s), *_material(case, box), s.radius, s.radius)
    top = box.center[2] + box.half_size[2]
    overlap = plane_overlap(res.bodies["pos"], res.bodies["radius"], 0, (0.0, 0.0, top), (0.0, 0.0, 1.0))
    v_in = -s.velocity[2]
    return _impact_errors(case, res, overlap, v_in, res.bodies["vel"][-1, 0, 2], _mass(case, s), kno,
                          res.bodies["force"][:, 0])


def oblique_angles(case) -> list[tuple[int, float]]:
    """(body, angle from the normal [deg]) of the spheres of an oblique-impact case."""
    return [(k, math.degrees(math.atan2(b.velocity[0], -b.velocity[2])))
            for k, b in enumerate(case.bodies) if b.shape == "sphere"]


def oblique_rebounds(case, res) -> list[dict]:
    """Per sphere: angle, tangential restitution v_t'/v_t, normal restitution, rebound spin w R / v_n
    (measured) and, in gross sliding, the impulse-theory values."""
    mu = _mu(case)
    out = []
    for k, angle in oblique_angles(case):
        b = case.bodies[k]
        v_t, v_n = b.velocity[0], -b.velocity[2]
        vel, w = res.bodies["vel"][-1, k], res.bodies["angvel"][-1, k]
        row = dict(body=k, angle=angle, tangential=vel[0] / v_t, normal=vel[2] / v_n,
                   spin=w[1] * b.radius / v_n, sliding=v_t > 3.5 * mu * 2.0 * v_n)
        if row["sliding"]:
            ratio, spin = oblique_sliding_rebound(mu, 1.0, v_n, v_t, b.radius)
            row.update(expected_tangential=ratio, expected_spin=spin * b.radius / v_n)
        out.append(row)
    return out


def oblique_errors(case, res) -> dict[str, float]:
    """Gross-sliding spheres: relative errors of v_t'/v_t and of the spin; every sphere: |e_n - 1|."""
    errors = {}
    for row in oblique_rebounds(case, res):
        a = f"{row['angle']:.0f}deg"
        errors[f"normal_{a}"] = abs(row["normal"] - 1.0)
        if row["sliding"]:
            errors[f"tangential_{a}"] = abs(row["tangential"] / row["expected_tangential"] - 1)
            errors[f"spin_{a}"] = abs(row["spin"] / row["expected_spin"] - 1)
    if not errors:
        raise ValueError("no sphere in the case")
    return errors


def reference_for(case):
    """(name, errors function) of the Hertz–Mindlin problem this case poses, or None."""
    if case.contact.model != "hertz_mindlin" or case.kind != "dynamics" or any(case.numerics.gravity):
        return None
    bodies = case.bodies
    free = [b.shape == "sphere" and not b.blocked for b in bodies]
    if case.numerics.damping != 0.0 or any(any(b.angular_velocity) for b in bodies):
        return None
    if len(bodies) == 2 and all(free) and _mu(case) == 0.0 and not any(bodies[0].velocity[1:]) \
            and not any(bodies[1].velocity[1:]) and not any(np.subtract(bodies[0].center, bodies[1].center)[1:]):
        return "hertz head-on impact", head_on_errors
    boxes = [b for b in bodies if b.shape == "box"]
    if len(boxes) == 1 and bodies[-1].shape == "box" and bodies[-1].fixed and all(free[:-1]):
        spheres = bodies[:-1]
        if len(spheres) == 1 and not any(spheres[0].velocity[:2]):
            return "hertz wall impact", wall_errors
        if all(s.velocity[2] < 0 and not s.velocity[1] for s in spheres):
            return "hertz oblique impact", oblique_errors
    return None
