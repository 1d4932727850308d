"""Analytic answers of elementary contact problems, and how to measure them in a results file.

Each ``expected_*`` is a closed-form solution of the linear contact model; each ``measure_*``
reads the same quantity from recorded body arrays (records x bodies x 3, recorded every step).
"""
from __future__ import annotations

import numpy as np


# --- closed forms -------------------------------------------------------------------------------
def effective_mass(m1: float, m2: float = np.inf) -> float:
    """m* = m1 m2 / (m1 + m2) (m2 = inf for a fixed wall)."""
    return m1 if np.isinf(m2) else m1 * m2 / (m1 + m2)


def contact_duration(m_eff: float, kn: float, damping: float = 0.0) -> float:
    """Duration of a linear normal contact: pi sqrt(m*/kn) undamped.

    With Cundall damping the loading half-period has stiffness kn(1+lambda) and the unloading one
    kn(1-lambda): t_c = pi/2 sqrt(m*/kn) (1/sqrt(1+lambda) + 1/sqrt(1-lambda)).
    """
    return 0.5 * np.pi * np.sqrt(m_eff / kn) * (1.0 / np.sqrt(1.0 + damping) + 1.0 / np.sqrt(1.0 - damping))


def peak_overlap(v_rel: float, m_eff: float, kn: float, damping: float = 0.0) -> float:
    """Largest overlap v_rel sqrt(m*/(kn(1+lambda)))."""
    return v_rel * np.sqrt(m_eff / (kn * (1.0 + damping)))


def restitution(damping: float) -> float:
    """Normal coefficient of restitution under Cundall damping: sqrt((1-lambda)/(1+lambda))."""
    return np.sqrt((1.0 - damping) / (1.0 + damping))


def oblique_sliding_rebound(mu: float, e: float, v_n: float, v_t: float, radius: float) -> tuple[float, float]:
    """Sphere hitting a wall in gross sliding (no initial spin).

    Tangential impulse mu (1+e) m v_n:  v_t'/v_t = 1 - mu (1+e) / tan(theta), tan(theta) = v_t/v_n;
    rebound spin  w = 5/2 mu (1+e) v_n / R.  Valid while v_t > 7/2 mu (1+e) v_n (sliding throughout).
    """
    if v_t <= 3.5 * mu * (1.0 + e) * v_n:
        raise ValueError("the contact sticks before the end of the impact: not gross sliding")
    return 1.0 - mu * (1.0 + e) * v_n / v_t, 2.5 * mu * (1.0 + e) * v_n / radius


def incline_acceleration(theta: float, mu: float, g: float = 9.81) -> tuple[float, str]:
    """Acceleration of a solid sphere released on a slope theta: rolling 5/7 g sin(theta) when
    tan(theta) <= 7/2 mu, sliding g (sin(theta) - mu cos(theta)) otherwise."""
    if np.tan(theta) <= 3.5 * mu:
        return 5.0 / 7.0 * g * np.sin(theta), "rolling"
    return g * (np.sin(theta) - mu * np.cos(theta)), "sliding"


def incline_acceleration_resisted(theta: float, mu: float, eta: float, g: float = 9.81) -> tuple[float, str]:
    """The same with rolling resistance, the moment capped at eta R |Fn| (seed Eq. 7-8): at rest
    when tan(theta) <= eta (raises: no acceleration to compare); rolling 5/7 g (sin(theta) -
    eta cos(theta)) while that needs no more friction than mu (2/7 tan(theta) + 5/7 eta <= mu);
    sliding g (sin(theta) - mu cos(theta)) otherwise (the moment only slows the spin)."""
    if np.tan(theta) <= eta:
        raise ValueError(f"tan(theta) = {np.tan(theta):.4g} <= eta_roll = {eta:g}: the sphere stays at rest")
    if 2.0 / 7.0 * np.tan(theta) + 5.0 / 7.0 * eta <= mu:
        return 5.0 / 7.0 * g * (np.sin(theta) - eta * np.cos(theta)), "rolling"
    return g * (np.sin(theta) - mu * np.cos(theta)), "sliding"


# --- measurements -------------------------------------------------------------------------------
def crossing_times(time: np.ndarray, signal: np.ndarray) -> np.ndarray:
    """Times where ``signal`` changes sign, by linear interpolation between records."""
    s = np.sign(signal)
    k = np.flatnonzero(s[:-1] * s[1:] < 0)
    frac = signal[k] / (signal[k] - signal[k + 1])
    return time[k] + frac * (time[k + 1] - time[k])


def pair_overlap(pos: np.ndarray, radius: np.ndarray, i: int, j: int) -> np.ndarray:
    """Overlap r_i + r_j - |x_j - x_i| per record (pos: records x bodies x 3)."""
    return radius[i] + radius[j] - np.linalg.norm(pos[:, j] - pos[:, i], axis=1)


def plane_overlap(pos: np.ndarray, radius: np.ndarray, i: int, point, normal) -> np.ndarray:
    """Overlap of sphere i with the plane through ``point`` of unit ``normal`` (pointing to the sphere)."""
    return radius[i] - (pos[:, i] - np.asarray(point)) @ np.asarray(normal)


def measure_impact(time: np.ndarray, overlap: np.ndarray) -> dict:
    """Contact start, end and duration (interpolated zero crossings) and peak overlap."""
    t = crossing_times(time, overlap)
    if len(t) < 2:
        raise ValueError(f"expected one contact (two crossings), found {len(t)} crossings")
    return dict(start=t[0], end=t[1], duration=t[1] - t[0], peak_overlap=float(overlap.max()))


def fit_acceleration(time: np.ndarray, displacement: np.ndarray) -> float:
    """Least-squares a of s(t) = s0 + v0 t + a t^2 / 2."""
    A = np.stack((np.ones_like(time), time, 0.5 * time**2), axis=1)
    coef, *_ = np.linalg.lstsq(A, displacement, rcond=None)
    return float(coef[2])


# --- references that recognise the problem a case poses ------------------------------------------
def _harmonic(a, b):
    return 2 * a * b / (a + b)


def _sphere_mass(case, i):
    b = case.bodies[i]
    return 4 / 3 * np.pi * b.radius**3 * case.materials[b.material].density


def _mu(case):
    return float(np.tan(np.radians(min(case.materials[b.material].friction_deg for b in case.bodies))))


def head_on_errors(case, res) -> dict[str, float]:
    """Two free spheres moving along the line of centres (x): duration, peak overlap, restitution."""
    b1, b2 = case.bodies[0], case.bodies[1]
    E1, E2 = case.materials[b1.material].young, case.materials[b2.material].young
    kn = _harmonic(E1 * b1.radius, E2 * b2.radius)
    m_eff = effective_mass(_sphere_mass(case, 0), _sphere_mass(case, 1))
    lam = case.numerics.damping
    v_in = np.subtract(b1.velocity, b2.velocity)[0]
    overlap = pair_overlap(res.bodies["pos"], res.bodies["radius"], 0, 1)
    got = measure_impact(np.asarray(res.series["time"]), overlap)
    vel = res.bodies["vel"][-1]
    e = (vel[1, 0] - vel[0, 0]) / v_in
    return dict(
        duration=abs(got["duration"] / contact_duration(m_eff, kn, lam) - 1),
        peak_overlap=abs(got["peak_overlap"] / peak_overlap(v_in, m_eff, kn, lam) - 1),
        restitution=abs(e / restitution(lam) - 1),
    )


def oblique_errors(case, res) -> dict[str, float]:
    """A sphere hitting a horizontal box top (normal z) in gross sliding, no gravity, undamped."""
    sphere = case.bodies[0]
    v_n, v_t = -sphere.velocity[2], sphere.velocity[0]
    ratio, spin = oblique_sliding_rebound(_mu(case), 1.0, v_n, v_t, sphere.radius)
    vel, w = res.bodies["vel"][-1, 0], res.bodies["angvel"][-1, 0]
    if vel[2] <= 0:
        raise ValueError("the sphere has not rebounded by the end of the run")
    return dict(tangential=abs(vel[0] / v_t / ratio - 1), spin=abs(w[1] / spin - 1), normal=abs(vel[2] / v_n - 1))


def _rolling_strength(case):
    """eta_roll of the sphere-box contact when it has a capped contact moment, else None: the
    moment law acts only when both materials have a rolling block and kr > 0 (harmonic mean of
    the alpha_kr); the cap is min(eta_1 R, eta_2 R), both radii the sphere's (yade-facts §2.2)."""
    rolls = [case.materials[b.material].rolling for b in case.bodies]
    if any(r is None for r in rolls) or min(r.alpha_kr for r in rolls) <= 0.0:
        return None
    etas = [r.eta_roll for r in rolls]
    return None if any(e is None for e in etas) else float(min(etas))


def incline_errors(case, res) -> dict[str, float]:
    """A sphere released on a tilted box under gravity: the fitted acceleration down the slope
    (with rolling resistance when the contact has a capped moment, :func:`_rolling_strength`)."""
    from refdem.quaternion import rotation_angle, to_matrix

    box = case.bodies[1]
    q = np.array(box.orientation)
    theta = float(rotation_angle(q))
    g = np.asarray(case.numerics.gravity, float)
    eta = _rolling_strength(case)
    if eta is None:
        expected, regime = incline_acceleration(theta, _mu(case), float(np.linalg.norm(g)))
    else:
        expected, regime = incline_acceleration_resisted(theta, _mu(case), eta, float(np.linalg.norm(g)))
    normal = to_matrix(q) @ np.array([0.0, 0.0, 1.0])
    down = g - (g @ normal) * normal
    down /= np.linalg.norm(down)
    s = (res.bodies["pos"][:, 0] - res.bodies["pos"][0, 0]) @ down
    a = fit_acceleration(np.asarray(res.series["time"]), s)
    return {f"acceleration ({regime})": abs(a / expected - 1)}


def _is_free_sphere(b):
    return b.shape == "sphere" and not b.blocked


def reference_for(case):
    """(name, errors function) of the analytic solution this case poses, or None."""
    bodies = case.bodies
    if len(bodies) != 2 or case.kind != "dynamics":
        return None
    g = np.asarray(case.numerics.gravity, float)
    a, b = bodies
    if _is_free_sphere(a) and _is_free_sphere(b) and not g.any() and _mu(case) == 0.0:
        rel = np.subtract(a.velocity, b.velocity)
        if rel[0] > 0 and not rel[1:].any() and not np.subtract(a.center, b.center)[1:].any():
            return "head-on impact", head_on_errors
    if _is_free_sphere(a) and b.shape == "box" and b.blocked == "xyzXYZ":
        tilted = float(np.linalg.norm(b.orientation[1:])) > 0
        if not g.any() and not tilted and case.numerics.damping == 0 and a.velocity[2] < 0 and not any(a.angular_velocity):
            return "oblique impact in gross sliding", oblique_errors
        if g.any() and tilted and not any(a.velocity) and not any(a.angular_velocity):
            rolls = [case.materials[x.material].rolling for x in bodies]
            if any(case.materials[x.material].cohesion is not None for x in bodies):
                return None  # adhesion: no closed form here
            if _rolling_strength(case) is not None:
                return "sphere on an incline with rolling resistance", incline_errors
            if all(r is not None for r in rolls) and min(r.alpha_kr for r in rolls) > 0.0:
                return None  # an uncapped rolling spring: the sphere rocks, no closed form here
            return "sphere on an incline", incline_errors
    return None
