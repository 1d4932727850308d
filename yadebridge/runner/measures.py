"""Physics of the records (NumPy, no YADE): energies, overlaps, box extents, the escape rule."""

import numpy as np


def quat_rotate(q, v):
    """Rotate vectors by unit quaternions.

    q : (N, 4) w, x, y, z;  v : (N, 3)  ->  (N, 3)  R(q) v
    (v' = v + 2w (u x v) + 2 u x (u x v), u = (x, y, z)).
    """
    w = q[:, :1]
    u = q[:, 1:]
    uv = np.cross(u, v)
    return v + 2.0 * w * uv + 2.0 * np.cross(u, uv)


def kinetic_energy(mass, inertia, vel, angvel, ori):
    """Translational and rotational kinetic energy of all bodies.

    mass (N,), inertia (N, 3) principal moments in the body frame, vel (N, 3), angvel (N, 3)
    in the global frame, ori (N, 4) w, x, y, z.  Returns (E_trans, E_rot) as floats:
    E_trans = Σ ½ m v·v,  E_rot = Σ ½ ω'·(I ω') with ω' = R(q)ᵀ ω the body-frame angular velocity.
    """
    conj = ori * np.array([1.0, -1.0, -1.0, -1.0])
    w_body = quat_rotate(conj, angvel)
    e_trans = 0.5 * float(np.sum(mass * np.einsum("ij,ij->i", vel, vel)))
    e_rot = 0.5 * float(np.sum(inertia * w_body * w_body))
    return e_trans, e_rot


def elastic_energies(kn, ks, fn, fs):
    """Elastic energy stored in the linear contact springs (yade-formulas §3.1).

    kn, ks (C,) [N/m], fn, fs (C, 3) normal and shear force [N].
    Returns (Σ ½ |Fn|²/kn, Σ ½ |Fs|²/ks); contacts with ks = 0 store no shear energy.
    """
    if len(kn) == 0:
        return 0.0, 0.0
    e_n = 0.5 * float(np.sum(np.einsum("ij,ij->i", fn, fn) / kn))
    fs2 = np.einsum("ij,ij->i", fs, fs)
    e_s = 0.5 * float(np.sum(np.divide(fs2, ks, out=np.zeros_like(fs2), where=ks > 0)))
    return e_n, e_s


def capped_potential(angle, stiffness, limit, capped):
    """Potential of a total-form moment min(k |angle|, limit): 1/2 k angle^2 below the cap,
    limit |angle| - limit^2/(2k) above it (the form is reversible, refdem.laws.cohesion_moment)."""
    angle = np.abs(angle)
    with np.errstate(divide="ignore", invalid="ignore"):
        above = limit * angle - 0.5 * limit ** 2 / stiffness
    return np.where(capped & (stiffness * angle > limit), above, 0.5 * stiffness * angle ** 2)


def rolling_elastic_energy(form, m):
    """Elastic energy of the contact moments [J] from :func:`moment_arrays` ``m``: incremental
    form 1/2 |Mb|^2/kr + 1/2 |Mt|^2/ktw, total form the capped potential of the rotation; only
    contacts with the moment law count."""
    return float(np.sum(contact_rolling_energies(form, m)))


def contact_rolling_energies(form, m):
    """Per-contact elastic energy of the moments (C,) [J] (see :func:`rolling_elastic_energy`;
    0 where the moment law is off), refdem's history field ``rolling_energy``."""
    on = m["moment_law"]
    out = np.zeros(len(on))
    if not on.any():
        return out
    kr, ktw = m["kr"][on], m["ktw"][on]
    if form == "incremental":
        mb, mt = m["moment_bending"][on], m["moment_twist"][on]
        with np.errstate(divide="ignore", invalid="ignore"):
            e = 0.5 * (np.where(kr > 0, np.einsum("ij,ij->i", mb, mb) / kr, 0.0)
                       + np.where(ktw > 0, np.einsum("ij,ij->i", mt, mt) / ktw, 0.0))
    else:
        fn = np.sqrt(np.einsum("ij,ij->i", m["fn"][on], m["fn"][on]))
        roll, tw = m["max_roll"][on], m["max_twist"][on]
        bend = np.sqrt(np.einsum("ij,ij->i", m["bending"][on], m["bending"][on]))
        e = (capped_potential(bend, kr, roll * fn, roll >= 0)
             + capped_potential(m["twist"][on], ktw, tw * fn, tw >= 0))
    out[on] = e
    return out


def first_nonfinite(arrays):
    """First (body id, quantity name) whose value is not finite, or None.

    arrays : dict name -> (N, k) array, checked in the dict's order.
    """
    for name, a in arrays.items():
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            return int(np.argmax(bad)), name
    return None


def worst_overlap(un, r1, r2):
    """Largest relative overlap un / min(r1, r2) over contacts.

    un, r1, r2 : (C,) penetration depth and the two contact radii (for a box contact both are the
    sphere radius).  Returns (index, fraction), or (None, 0.0) without contacts.
    """
    if len(un) == 0:
        return None, 0.0
    frac = un / np.minimum(r1, r2)
    k = int(np.argmax(frac))
    return k, float(frac[k])


#: escape monitor, as refdem.monitors: contained scenes: a sphere centre this many largest diameters outside the walls' box escapes
CONTAINED_MARGIN_DIAMETERS = 1.0


def box_extents(pos, half_size, ori):
    """(lo, hi) (B, 3) axis-aligned bounds of each box: pos, half_size (B, 3), ori (B, 4) w, x, y, z.

    The half extent along global axis i is sum_j |R_ij| h_j (column j of R = R e_j).
    """
    ext = np.zeros_like(pos)
    for j in range(3):
        e = np.zeros_like(pos)
        e[:, j] = half_size[:, j]
        ext += np.abs(quat_rotate(ori, e))
    return pos - ext, pos + ext


def box_bounds(pos, half_size, ori):
    """(lo, hi) (3,) axis-aligned bounds of all the boxes together (see :func:`box_extents`)."""
    lo, hi = box_extents(pos, half_size, ori)
    return lo.min(axis=0), hi.max(axis=0)


def closes_every_side(box_lo, box_hi, centres):
    """Do boxes (bounds (B, 3), (B, 3)) close the points ``centres`` (S, 3) in on all six sides?
    (refdem.monitors.closes_every_side: side +-a is closed by a box wholly beyond the extreme
    centre along a that spans the centres' range along the two other axes.)"""
    c_lo, c_hi = centres.min(axis=0), centres.max(axis=0)
    for a in range(3):
        others = [k for k in range(3) if k != a]
        spans = np.all((box_lo[:, others] <= c_lo[others]) & (box_hi[:, others] >= c_hi[others]),
                       axis=1)
        if not (spans & (box_hi[:, a] <= c_lo[a])).any() or \
                not (spans & (box_lo[:, a] >= c_hi[a])).any():
            return False
    return True


class EscapeDomain:
    """Where the spheres must stay (the rule of refdem.monitors.EscapeDomain, from the job's bodies).

    Only closed scenes (boxes closing the initial sphere centres in on every side:
    :func:`closes_every_side`) are checked: a sphere escapes more than CONTAINED_MARGIN_DIAMETERS largest diameters outside
    the *current* box bounds. In open scenes bodies may fly anywhere.
    """

    def __init__(self, bodies):
        self.is_sphere = np.array([b["shape"] == "sphere" for b in bodies], dtype=bool)
        pos = np.array([b["center"] for b in bodies], dtype=float).reshape(-1, 3)
        ori = np.array([b["orientation"] for b in bodies], dtype=float).reshape(-1, 4)
        r = np.array([b.get("radius", 0.0) if s else 0.0 for b, s in zip(bodies, self.is_sphere)])
        self.half_size = np.array([b["half_size"] if not s else (0.0, 0.0, 0.0)
                                   for b, s in zip(bodies, self.is_sphere)], dtype=float).reshape(-1, 3)
        s, boxes = self.is_sphere, ~self.is_sphere
        self.box_ids = np.flatnonzero(boxes)
        self.margin = CONTAINED_MARGIN_DIAMETERS * 2.0 * float(r[s].max()) if s.any() else 0.0
        self.contained = False
        if len(self.box_ids) >= 2 and s.any():
            blo, bhi = box_extents(pos[boxes], self.half_size[boxes], ori[boxes])
            self.contained = bool(closes_every_side(blo, bhi, pos[s]))

    def check(self, step, pos, ori):
        """None, or the message naming the sphere farthest outside and by how much."""
        if not self.contained:
            return None
        b = self.box_ids
        lo, hi = box_bounds(pos[b], self.half_size[b], ori[b])
        lo, hi = lo - self.margin, hi + self.margin
        out = np.maximum(lo - pos, 0.0) + np.maximum(pos - hi, 0.0)
        dist = np.where(self.is_sphere, np.sqrt((out * out).sum(axis=1)), 0.0)
        i = int(np.argmax(dist))
        if not dist[i] > 0.0:
            return None
        return ("step %d: sphere %d left the walls: its centre %s is %.4g m outside the walls' "
                "bounding box grown by %.4g m (lo %s, hi %s)"
                % (step, i, list(pos[i]), dist[i], self.margin, list(lo), list(hi)))
