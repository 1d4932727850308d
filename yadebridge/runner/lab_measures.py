"""Laboratory measurements (NumPy, no YADE; compression positive throughout): strains, wall
stresses, the Love-Weber stress, unbalanced force, coordination, porosity, the rows of the
triaxial / biaxial and the shear-box series."""

import math

import numpy as np


def lab_box_size(pos, wall_ids, thickness):
    """Inner size of the wall box.

    pos : (N, 3) body positions; wall_ids : 6 ids in LAB_WALLS order; thickness : wall thickness.
    Returns (3,) [w, h, d] = centre distance of opposite walls - thickness (TSC width, height,
    depth, yade-formulas §7.1).
    """
    p = pos[np.asarray(wall_ids)]
    return np.array([p[1, 0] - p[0, 0], p[3, 1] - p[2, 1], p[5, 2] - p[4, 2]]) - thickness


def lab_strains(size, size0):
    """Logarithmic strains, shortening positive: e_i = -ln(L_i / L0_i).  (3,), (3,) -> (3,)"""
    return -np.log(np.asarray(size, float) / np.asarray(size0, float))


def wall_stresses(wall_forces, size):
    """Normal stress on each pair of opposite walls, compression positive.

    wall_forces : (6, 3) contact force ON each wall (``O.forces.f``), LAB_WALLS order;
    size : (3,) inner size [w, h, d].  Returns (3,) [σxx, σyy, σzz] with
    σ_ii = (F_minus,i - F_plus,i) / (2 A_i), F = force of the wall on the sample (= -f),
    A = (h d, w d, w h): the mean of TSC's two wall stresses of that axis with the sign flipped.
    """
    f = np.asarray(wall_forces, float)
    w, h, d = size
    area = np.array([h * d, w * d, w * h])
    axis = np.arange(3)
    return (f[2 * axis + 1, axis] - f[2 * axis, axis]) / (2.0 * area)


def love_weber_stress(pos, is_sphere, id1, id2, force2, point, volume):
    """Love–Weber stress of the sample, compression positive.

    σ = (1/V) Σ_c sym(f_c ⊗ l_c) over sphere–sphere contacts (l = x2 - x1, f = force on body 2)
    and sphere–box contacts (l = sphere centre - contact point, f = force on the sphere); a
    pushing contact has f ∥ l, hence positive.

    pos : (N, 3); is_sphere : (N,) bool; id1, id2 : (C,) int; force2 : (C, 3) Fn + Fs, the force
    on body 2 (yade-formulas §3.1); point : (C, 3) contact points; volume : V [m³].
    Returns (3, 3).

    Not the same code as refdem.lab.measures.love_weber_stress, which sums table by table
    (sphere–sphere, box–sphere) and takes the box as body 1 of every box–sphere contact: here a
    box may be either body (the sign of f follows) and all contacts are summed in one product,
    so the two agree to round-off, not to the bit.
    """
    id1, id2 = np.asarray(id1, np.int64), np.asarray(id2, np.int64)
    if len(id1) == 0:
        return np.zeros((3, 3))
    s1, s2 = is_sphere[id1], is_sphere[id2]
    branch = np.zeros((len(id1), 3))
    f = np.zeros((len(id1), 3))
    ss = s1 & s2
    branch[ss] = pos[id2[ss]] - pos[id1[ss]]
    f[ss] = force2[ss]
    box1 = ~s1 & s2                     # the usual sphere–box order: id1 = box (yade-formulas §1.3)
    branch[box1] = pos[id2[box1]] - point[box1]
    f[box1] = force2[box1]
    box2 = s1 & ~s2
    branch[box2] = pos[id1[box2]] - point[box2]
    f[box2] = -force2[box2]
    t = np.einsum("ci,cj->ij", f, branch)
    return 0.5 * (t + t.T) / volume


def unbalanced_force(force, mass, gravity, dynamic, contact_force):
    """YADE's unbalancedForce (yade-formulas §7.6, Shop::unbalancedForce).

    mean over dynamic bodies of |f + m g| / mean over real contacts of |Fn + Fs|.
    force : (N, 3); mass : (N,); gravity : (3,); dynamic : (N,) bool (not all DOFs blocked);
    contact_force : (C, 3) Fn + Fs.  NaN without contacts or dynamic bodies.
    """
    if len(contact_force) == 0 or not np.any(dynamic):
        return math.nan
    num = np.linalg.norm(force[dynamic] + mass[dynamic, None] * np.asarray(gravity), axis=1)
    den = np.linalg.norm(contact_force, axis=1).mean()
    return float(num.mean() / den) if den > 0 else math.nan


def coordination_number(id1, id2, fn, is_sphere):
    """2 x (sphere–sphere contacts with |Fn| > 0) / number of spheres.

    id1, id2 : (C,); fn : (C, 3) normal forces; is_sphere : (N,) bool.
    """
    id1, id2 = np.asarray(id1, np.int64), np.asarray(id2, np.int64)
    n_spheres = int(np.count_nonzero(is_sphere))
    if len(id1) == 0:
        return 0.0
    live = is_sphere[id1] & is_sphere[id2] & np.any(fn != 0.0, axis=1)
    return 2.0 * int(np.count_nonzero(live)) / n_spheres


def lab_porosity(kind, radii, size):
    """Porosity of the sample in the wall box.

    triaxial: 1 - Σ 4/3 π r³ / (w h d);  biaxial: 1 - Σ π r² / (w h) (discs, 2D).
    radii : (S,) current sphere radii; size : (3,) [w, h, d].
    """
    w, h, d = size
    if kind == "biaxial":
        return float(1.0 - np.sum(np.pi * radii ** 2) / (w * h))
    return float(1.0 - np.sum(4.0 / 3.0 * np.pi * radii ** 3) / (w * h * d))


def invariants(kind, stress):
    """(q, p) from the axial-axis-y wall stresses [σxx, σyy, σzz].

    triaxial: q = σyy - (σxx + σzz)/2, p = (σxx + σyy + σzz)/3;
    biaxial:  q = σyy - σxx,          p = (σxx + σyy)/2.
    """
    sxx, syy, szz = stress
    if kind == "biaxial":
        return float(syy - sxx), float(0.5 * (sxx + syy))
    return float(syy - 0.5 * (sxx + szz)), float((sxx + syy + szz) / 3.0)


def lab_series(kind, stage, wall_ids, thickness, size0, pos, force, radii, is_sphere, mass,
               dynamic, gravity, contacts):
    """One row of the laboratory series (LAB_SERIES_KEYS) from a state, compression positive.

    stage : stage index; wall_ids : 6 ids (LAB_WALLS order); thickness : wall thickness;
    size0 : (3,) inner box size at the run start; pos, force : (N, 3) positions and forces of
    all bodies; radii : (S,) sphere radii; is_sphere, dynamic : (N,) bool; mass : (N,);
    gravity : (3,); contacts : real contacts, dict with id1, id2 (C,) and fn, fs, point (C, 3)
    (:func:`contact_arrays`). V = w h d (biaxial: w h times the z inner distance).
    """
    size = lab_box_size(pos, wall_ids, thickness)
    e = lab_strains(size, size0)
    sig = wall_stresses(force[np.asarray(wall_ids)], size)
    q, p = invariants(kind, sig)
    f2 = contacts["fn"] + contacts["fs"]
    w, h, d = size
    lw = love_weber_stress(pos, is_sphere, contacts["id1"], contacts["id2"], f2,
                           contacts["point"], w * h * d)
    lateral = e[0] if kind == "biaxial" else 0.5 * (e[0] + e[2])
    vol = e[0] + e[1] if kind == "biaxial" else e[0] + e[1] + e[2]
    return {
        "stage": stage, "strain_x": e[0], "strain_y": e[1], "strain_z": e[2],
        "strain_axial": e[1], "strain_lateral": lateral, "strain_vol": vol,
        "stress_xx": sig[0], "stress_yy": sig[1], "stress_zz": sig[2], "q": q, "p": p,
        "porosity": lab_porosity(kind, radii, size),
        "coordination": coordination_number(contacts["id1"], contacts["id2"], contacts["fn"],
                                            is_sphere),
        "unbalanced": unbalanced_force(force, mass, gravity, dynamic, f2),
        "lw_xx": lw[0, 0], "lw_yy": lw[1, 1], "lw_zz": lw[2, 2], "lw_xy": lw[0, 1],
        "lw_xz": lw[0, 2], "lw_yz": lw[1, 2],
    }



def shear_contact_area(pos, half_size):
    """KinemSimpleShearBox Scontact: (x_right - e_x - x_left - e_x)(z_front - e_z - z_back - e_z).

    pos, half_size : (6, 3) centres and half sizes of the plates in LAB_WALLS order [m] -> m².
    """
    x_left, x_right = pos[0, 0] + half_size[0, 0], pos[1, 0] - half_size[1, 0]
    z_back, z_front = pos[4, 2] + half_size[4, 2], pos[5, 2] - half_size[5, 2]
    return float((x_right - x_left) * (z_front - z_back))


def shear_series(stage, wall_ids, thickness, half_size, x_top0, height0, pos, force, radii,
                 is_sphere, mass, dynamic, gravity, contacts):
    """One row of SHEAR_SERIES_KEYS from a state, compression positive.

    half_size : (6, 3) plate half sizes; x_top0, height0 : top-plate x and inner height at the
    run start; the rest as :func:`lab_series`. normal_stress = F_top,y / S; shear_stress = mean of
    -F_top,x / S and F_bottom,x / S (F = contact force on the plate, positive when resisting the
    +x shear); stress_ratio = shear_stress / normal_stress; V = S x height.
    """
    ids = np.asarray(wall_ids)
    p, f = pos[ids], force[ids]
    area = shear_contact_area(p, np.asarray(half_size, float))
    height = float(p[3, 1] - p[2, 1] - thickness)
    normal = float(f[3, 1]) / area
    tau_top, tau_bottom = -float(f[3, 0]) / area, float(f[2, 0]) / area
    tau = 0.5 * (tau_top + tau_bottom)
    volume = area * height
    f2 = contacts["fn"] + contacts["fs"]
    lw = love_weber_stress(pos, is_sphere, contacts["id1"], contacts["id2"], f2,
                           contacts["point"], volume)
    disp = float(p[3, 0]) - x_top0
    return {
        "stage": stage, "shear_disp": disp, "shear_strain": disp / height0,
        "normal_stress": normal, "shear_stress": tau, "shear_stress_top": tau_top,
        "shear_stress_bottom": tau_bottom,
        "stress_ratio": tau / normal if normal != 0.0 else math.nan, "height": height,
        "porosity": float(1.0 - np.sum(4.0 / 3.0 * np.pi * radii ** 3) / volume),
        "coordination": coordination_number(contacts["id1"], contacts["id2"], contacts["fn"],
                                            is_sphere),
        "unbalanced": unbalanced_force(force, mass, gravity, dynamic, f2),
        "lw_xx": lw[0, 0], "lw_yy": lw[1, 1], "lw_zz": lw[2, 2], "lw_xy": lw[0, 1],
        "lw_xz": lw[0, 2], "lw_yz": lw[1, 2],
    }
