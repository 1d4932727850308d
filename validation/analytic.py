"""Analytic answers of elementary contact problems, and how to measure them in a results file.

Each ``expected_*`` is a closed-form solution of the linear contact model; each ``measure_*``
reads the same quantity from recorded body arrays (records x bodies x 3, recorded every step).
"""
from __future__ import annotations

import numpy as np

from demval.contract.quaternion import rotation_angle, to_matrix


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


#: a solid sphere's I / (m R^2)
SOLID_SPHERE_INERTIA = 0.4


def tangential_frequency_ratio(stiffness_ratio: float, inertia_factor: float = SOLID_SPHERE_INERTIA) -> float:
    """omega_t / omega_n of a sphere on a fixed wall with linear springs kn, ks = kappa kn.

    Contact point tangential displacement u, normal z, tangent x, spin about y, arm R:
      m dv/dt = -ks u,   I dw/dt = R ks u,   du/dt = v - R w
      =>  d2u/dt2 = -ks u (1/m + R^2/I) = -ks u / m_t,   m_t = m / (1 + m R^2/I)  (= 2m/7, solid)
    so omega_t = sqrt(ks/m_t) and omega_n = sqrt(kn/m) (m* = m on a wall):
      r = omega_t/omega_n = sqrt(kappa (1 + 1/inertia_factor))  (= sqrt(7 kappa/2)).
    r = 1 at kappa = 2/7: equal tangential and normal periods.
    """
    return float(np.sqrt(stiffness_ratio * (1.0 + 1.0 / inertia_factor)))


def oblique_stick_rebound(stiffness_ratio: float, mu: float, v_n: float, v_t: float,
                          inertia_factor: float = SOLID_SPHERE_INERTIA) -> tuple[float, float]:
    """Sphere (no initial spin) hitting a fixed wall whose contact point sticks throughout.

    With r = omega_t/omega_n (:func:`tangential_frequency_ratio`) and the contact lasting
    t_c = pi/omega_n, the stick solution is u = v_t/omega_t sin(omega_t t), hence
      du/dt(t_c) = v_t cos(pi r),   Delta(du/dt) = -v_t (1 - cos(pi r)),
    and with m Delta v = -ks int u dt = m_t Delta(du/dt), I Delta w = -R m_t Delta(du/dt):
      v_t'/v_t  = 1 - m_t/m (1 - cos(pi r)),             m_t/m = 1/(1 + 1/inertia_factor) (= 2/7)
      w' R/v_t  = m_t R^2/I (1 - cos(pi r))              (= 5/7 (1 - cos(pi r)))
    Returns (v_t'/v_t, w' R / v_t).

    The contact must not slip: ks |u(t)| <= mu kn un(t), un = v_n/omega_n sin(omega_n t), i.e.
    kappa v_t |sin(r theta)| / (r sin theta) <= mu v_n for theta in (0, pi). For a non-integer r the
    left side diverges at theta -> pi (u is not 0 when un returns to 0): the contact slips at the
    end of the impact, and this is only the mu -> infinity limit, so it is refused. For an integer
    r = 1, 2, 3 ... (kappa = 2 r^2/7 for a solid sphere) |sin(r theta)/(r sin theta)| <= 1, with
    equality at theta -> 0: the contact sticks throughout iff v_t <= mu v_n / kappa. r = 1 gives
    v_t' = 3/7 v_t, w' R = 10/7 v_t (the contact point's velocity reverses); r = 2 gives v_t' = v_t,
    w' = 0.
    """
    r = tangential_frequency_ratio(stiffness_ratio, inertia_factor)
    if abs(r - round(r)) > 1e-9:
        raise ValueError(f"omega_t/omega_n = {r:.6g} is not an integer: the contact slips at the end of the impact")
    if v_t > mu * v_n / stiffness_ratio:
        raise ValueError(f"v_t = {v_t:g} > mu v_n / kappa = {mu * v_n / stiffness_ratio:g}: the contact slips")
    mass_share = 1.0 / (1.0 + 1.0 / inertia_factor)
    change = 1.0 - np.cos(np.pi * r)
    return 1.0 - mass_share * change, mass_share / inertia_factor * change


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


def sticking_contact_force(d_created, d_sheared, d_now, r1: float, r2: float, kn: float, ks: float, axis):
    """Force on body 2 of a sticking sphere-sphere contact whose bodies move in the plane normal
    to ``axis`` without spinning; d = x2 - x1 (records x 3 for ``d_sheared`` and ``d_now``).

    Write d = L (cos(theta), sin(theta)) in that plane. The relative tangential velocity at the
    contact with the anti-ratcheting factor alpha = (r1 + r2)/L (yade-formulas §1.5) is
    alpha L dtheta/dt t = (r1 + r2) dtheta/dt t, t = axis x n: an exact differential, so the shear
    displacement of a contact that turns with the pair is (r1 + r2)(theta - theta_created) however
    the bodies got there (a closed path leaves none: no ratcheting). Without alpha it would be
    the integral of L dtheta, which a closed path with varying overlap does not return to 0. An
    objective law carries the force with the turning normal, so
      Fn = kn (r1 + r2 - |d_now|) n,   Fs = -ks (r1 + r2) (theta(d_sheared) - theta(d_created)) t,
    n and t taken at d_now (the shear displacement can be a step ahead of the geometry).
    Returns records x 3.
    """
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    d_created = np.asarray(d_created, float)
    d_sheared, d_now = np.atleast_2d(d_sheared), np.atleast_2d(d_now)
    e1 = d_created / np.linalg.norm(d_created)
    e2 = np.cross(axis, e1)
    theta = np.arctan2(d_sheared @ e2, d_sheared @ e1)
    length = np.linalg.norm(d_now, axis=1)
    n = d_now / length[:, None]
    tangent = np.cross(axis, n)
    return (kn * (r1 + r2 - length))[:, None] * n - (ks * (r1 + r2) * theta)[:, None] * tangent


def rotating_pair_forces(d0, w, r1: float, r2: float, kn: float, ks: float, t_geometry, t_shear):
    """Force on body 2 of a sticking contact between two spheres driven at constant velocities,
    their relative velocity w perpendicular to their initial centre offset d0 (no spin).

    The offset d = d0 + w t turns by phi = atan(|w| t/|d0|) about d0 x w while the contact point
    rolls the arc (r1 + r2) phi (:func:`sticking_contact_force`): Fn = kn un n, un = r1 + r2 - |d|,
    Fs = -ks (r1 + r2) phi t on body 2, no part along n. (With the shear force not turned, Fs
    would keep its direction and gain a part -|Fs| sin(phi) along n.)

    t_geometry : times of the positions the force was computed from; t_shear : times up to which
    the shear displacement is accumulated (both arrays of the records). Returns records x 3.
    """
    d0, w = np.asarray(d0, float), np.asarray(w, float)
    at = lambda t: d0 + np.asarray(t, float)[:, None] * w
    return sticking_contact_force(d0, at(t_shear), at(t_geometry), r1, r2, kn, ks, np.cross(d0, w))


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
    kn, _, _ = contact_stiffness(case, 0, 1)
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


def _rebound(case, res):
    """Incoming (v_n, v_t) of the sphere hitting the box top (normal z, tangent x) and its final
    velocity and spin."""
    sphere = case.bodies[0]
    vel, w = res.bodies["vel"][-1, 0], res.bodies["angvel"][-1, 0]
    if vel[2] <= 0:
        raise ValueError("the sphere has not rebounded by the end of the run")
    return -sphere.velocity[2], sphere.velocity[0], vel, w


def oblique_errors(case, res) -> dict[str, float]:
    """A sphere hitting a horizontal box top (normal z) in gross sliding, no gravity, undamped."""
    v_n, v_t, vel, w = _rebound(case, res)
    ratio, spin = oblique_sliding_rebound(_mu(case), 1.0, v_n, v_t, case.bodies[0].radius)
    return dict(tangential=abs(vel[0] / v_t / ratio - 1), spin=abs(w[1] / spin - 1), normal=abs(vel[2] / v_n - 1))


def wall_stiffness_ratio(case) -> float:
    """ks/kn of the contact of the sphere (body 0) with the box (body 1), :func:`contact_stiffness`."""
    kn, ks, _ = contact_stiffness(case, 0, 1)
    return ks / kn


def oblique_stick_errors(case, res) -> dict[str, float]:
    """A sphere hitting a horizontal box top (normal z) whose contact sticks throughout
    (:func:`oblique_stick_rebound`), no gravity, undamped. The spin error is in units of v_t/R
    (the expected spin is 0 at omega_t = 2 omega_n)."""
    v_n, v_t, vel, w = _rebound(case, res)
    ratio, spin = oblique_stick_rebound(wall_stiffness_ratio(case), _mu(case), v_n, v_t)
    radius = case.bodies[0].radius
    return dict(tangential=abs(vel[0] / v_t / ratio - 1), spin=abs(w[1] * radius / v_t - spin),
                normal=abs(vel[2] / v_n - 1))


def contact_stiffness(case, i: int, j: int) -> tuple[float, float, float]:
    """kn, ks, tan(phi) a case's material block implies for the contact of bodies i and j:
    harmonic means of E R and E R Ks/Kn, tan(min phi) (yade-formulas §2.1), with R each sphere's own
    radius, or the sphere's radius on both sides of a box contact (§1.3)."""
    bodies = [case.bodies[i], case.bodies[j]]
    spheres = [b for b in bodies if b.shape == "sphere"]
    radii = [b.radius if b.shape == "sphere" else spheres[0].radius for b in bodies]
    mats = [case.materials[b.material] for b in bodies]
    kn = _harmonic(mats[0].young * radii[0], mats[1].young * radii[1])
    ks = _harmonic(mats[0].young * radii[0] * mats[0].stiffness_ratio, mats[1].young * radii[1] * mats[1].stiffness_ratio)
    return float(kn), float(ks), float(np.tan(np.radians(min(m.friction_deg for m in mats))))


def rotating_pair_errors(case, res) -> dict[str, float]:
    """Two blocked spheres driven across their line of centres (:func:`rotating_pair_forces`):
    the recorded force on body 2 against the closed form, relative to its largest value, for the
    normal part and the shear part (records from step 1; the force of step k is computed from the
    positions of record k-1 with the shear displacement accumulated up to step k)."""
    a, b = case.bodies
    kn, ks, tan_phi = contact_stiffness(case, 0, 1)
    time = np.asarray(res.series["time"])
    expected = rotating_pair_forces(np.subtract(b.center, a.center), np.subtract(b.velocity, a.velocity),
                                    a.radius, b.radius, kn, ks, time[:-1], time[1:])
    pos = res.bodies["pos"]
    n = pos[:-1, 1] - pos[:-1, 0]
    n /= np.linalg.norm(n, axis=1)[:, None]
    got = res.bodies["force"][1:, 1]
    normal_exp = np.einsum("ij,ij->i", expected, n)
    shear_exp = expected - normal_exp[:, None] * n
    if np.any(np.linalg.norm(shear_exp, axis=1) > tan_phi * normal_exp):
        raise ValueError("the closed form slides: |Fs| > tan(phi) |Fn| somewhere (raise the friction angle)")
    normal_got = np.einsum("ij,ij->i", got, n)
    shear_got = got - normal_got[:, None] * n
    return dict(normal=float(np.max(np.abs(normal_got - normal_exp)) / np.max(np.abs(normal_exp))),
                shear=float(np.max(np.linalg.norm(shear_got - shear_exp, axis=1)) / np.max(np.linalg.norm(shear_exp, axis=1))))


def planar_shear_errors(case, res, axis=(0.0, 0.0, 1.0)) -> dict[str, float]:
    """Final shear force of every sphere-sphere contact against :func:`sticking_contact_force`,
    for spheres that do not spin and move in the plane normal to ``axis``, touching from the start
    (contacts created by the first step), recorded every step.

    The final contacts are those of the last step N, computed from the positions x^(N-1) (the
    record before last); the shear displacement of step k uses the stored velocity v^(k-3/2), i.e.
    x^(k-2) -> x^(k-1), and the first step the initial velocity: the contact's reference is
    x^(-1) = x^0 - v^0 dt (yade-formulas §1.5). Each error is relative to ks (r1 + r2) max|theta|
    over the run, by contact "id1-id2".
    """
    axis = np.asarray(axis, float)
    pos = res.bodies["pos"]
    dt = float(np.asarray(res.series["dt"])[-1])
    created = np.array([b.center for b in case.bodies]) - dt * np.array([b.velocity for b in case.bodies])
    fin = res.final["contacts"]
    errors = {}
    for c, (i, j) in enumerate(zip(np.asarray(fin["id1"]), np.asarray(fin["id2"]))):
        i, j = int(i), int(j)
        r1, r2 = case.bodies[i].radius, case.bodies[j].radius
        kn, ks, tan_phi = contact_stiffness(case, i, j)
        d = pos[:-1, j] - pos[:-1, i]
        expected = sticking_contact_force(created[j] - created[i], d, d, r1, r2, kn, ks, axis)
        n = d / np.linalg.norm(d, axis=1)[:, None]
        normal = np.einsum("ij,ij->i", expected, n)
        shear = expected - normal[:, None] * n
        scale = np.linalg.norm(shear, axis=1)
        if np.any(scale > tan_phi * normal):
            raise ValueError(f"contact {i}-{j}: the closed form slides (|Fs| > tan(phi) |Fn|): no stick answer")
        errors[f"{i}-{j}"] = float(np.linalg.norm(np.asarray(fin["shear_force"][c]) - shear[-1]) / scale.max())
    return errors


def _rolling_strength(case):
    """eta_roll of the sphere-box contact when it has a capped contact moment, else None: the
    moment law acts only when both materials have a rolling block and kr > 0 (harmonic mean of
    the alpha_kr); the cap is min(eta_1 R, eta_2 R), both radii the sphere's (yade-formulas §2.2)."""
    rolls = [case.materials[b.material].rolling for b in case.bodies]
    if any(r is None for r in rolls) or min(r.alpha_kr for r in rolls) <= 0.0:
        return None
    etas = [r.eta_roll for r in rolls]
    return None if any(e is None for e in etas) else float(min(etas))


def incline_errors(case, res) -> dict[str, float]:
    """A sphere released on a tilted box under gravity: the fitted acceleration down the slope
    (with rolling resistance when the contact has a capped moment, :func:`_rolling_strength`)."""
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
            v_n, v_t = -a.velocity[2], a.velocity[0]
            if v_t > 3.5 * _mu(case) * 2.0 * v_n:  # e = 1 undamped
                return "oblique impact in gross sliding", oblique_errors
            try:
                oblique_stick_rebound(wall_stiffness_ratio(case), _mu(case), v_n, v_t)
            except ValueError:
                return None  # partial slip: no closed form here
            return "oblique impact in the stick regime", oblique_stick_errors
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
