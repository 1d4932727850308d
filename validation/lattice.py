"""Closed-form stresses of regular sphere lattices in a periodic cell (linear contacts kn, ks).

Setting and conventions (refdem.periodic, YADE ``Shop::getStress``): equal spheres of radius R;
a contact's force on body 2 is F = Fn + Fs with Fn = kn un n, un = 2R - l the overlap, l the
centre distance, n the unit vector from 1 to 2; the cell stress is

    sigma_ij = 1/V sum_c F_i (x1 - x2)_j = -1/V sum_c l F_i n_j        tension positive     (L1)

The lattice deforms affinely with the cell, x = F_cell X (F_cell = YADE ``Cell.trsf``): a centro-
symmetric lattice in the periodic cell is in equilibrium under any affine motion (every sphere
sees each contact and its opposite), so the affine motion is the solution.

**Simple cubic, uniaxial strain (exact, any strain).** Spacing a = 2R (touching at the start),
F_cell = diag(1 + e, 1, 1), e < 0 (compression; a contact opens for e > 0). Per sphere: one
x contact with l = a (1 + e), un = -2R e, Fn = kn un n; volume a^3 (1 + e). By (L1)

    sigma_xx = -l kn un / V = -2R (1 + e) kn (-2R e) / (8 R^3 (1 + e)) = kn e / (2R)        (L2)

exactly (the 1 + e of the branch cancels that of the volume); y and z contacts have un = 0 and
no tangential motion (the relative velocity L (x2 - x1) is along x and vanishes for them), so
sigma_yy = sigma_zz = 0 and every off-diagonal term is 0.

**FCC, small strain: the cubic stiffness.** Nearest neighbours at distance 2R along the 12
directions n = (±1, ±1, 0)/sqrt(2) and permutations; the cubic cell a = 2 sqrt(2) R holds 4 spheres
and 24 contacts, V = 16 sqrt(2) R^3. Under a small affine strain with rotation W (spin) and strain E
(symmetric), the sphere spin follows W (YADE's Newton adds the cell's change of spin, refdem.periodic.newton
N4), and the anti-ratcheting relative velocity of a contact is

    vr = alpha L (l n) - W (2R n) = 2R (L - W) n = 2R E n       (alpha = 2R / l, pkg/dem/ScGeom.cpp)

so the normal force is -2R kn (n.E n) n and the (accumulated) shear force -2R ks (E n - (n.E n) n).
With l = 2R, (L1) gives, to first order in E,

    sigma_ij = 4R^2/V sum_c [ (kn - ks) n_i n_j n_k n_l E_kl + ks E_ik n_k n_j ]            (L3)

The sums over the 24 contacts are twice those over the 12 directions:
sum n_x^4 = 2, sum n_x^2 n_y^2 = 1, sum n_i n_j = 4 delta_ij, odd products 0. Hence the cubic
stiffness sigma_xx = C11 E_xx + C12 (E_yy + E_zz), sigma_xy = 2 C44 E_xy with

    C11 = 8R^2/V (2 (kn - ks) + 4 ks) = (kn + ks) / (sqrt(2) R)
    C12 = 8R^2/V (kn - ks)            = (kn - ks) / (2 sqrt(2) R)                           (L4)
    C44 = 8R^2/V (kn - ks + 2 ks)     = (kn + ks) / (2 sqrt(2) R)

(check: with ks = 0 the Cauchy relation C12 = C44 of central pair forces holds). The terms left
out are of relative order |E| (the change of l, n and of the volume) and, with a prestress
sigma_0, of order sigma_0 / C11 (the rotation of the existing forces): a strain of 1e-8 keeps
them near 1e-8 relative. Linear springs carry no tension: a shear must be applied on top of an
isotropic compression larger than it, or half of the contacts open.
"""
from __future__ import annotations

import math

import numpy as np


def simple_cubic_sites(n: int, spacing: float = 1.0) -> np.ndarray:
    """(n^3,3) sites of a simple cubic lattice of ``spacing``, from the origin."""
    g = np.arange(n, dtype=float) * spacing
    return np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T


def fcc_sites(n: int) -> np.ndarray:
    """(4 n^3,3) sites of an FCC lattice of cubic cell 1 (coordinates exact in binary; touching
    spheres have R = sqrt(1/2)/2, so that 2R and the neighbour distance round alike)."""
    basis = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]])
    return (simple_cubic_sites(n)[:, None, :] + basis[None]).reshape(-1, 3)


#: radius of touching spheres on :func:`fcc_sites`
FCC_RADIUS = 0.5 * math.sqrt(0.5)


def simple_cubic_uniaxial_stress(kn: float, radius: float, strain: float) -> np.ndarray:
    """(3,3) stress (L2) of the touching simple cubic lattice under F = diag(1 + strain, 1, 1), strain <= 0."""
    if strain > 0.0:
        raise ValueError("the simple cubic closed form (L2) holds in compression (strain <= 0): contacts open in tension")
    sigma = np.zeros((3, 3))
    sigma[0, 0] = kn * strain / (2.0 * radius)
    return sigma


def fcc_stiffness(kn: float, ks: float, radius: float) -> tuple[float, float, float]:
    """(C11, C12, C44) [Pa] of (L4)."""
    root2 = math.sqrt(2.0)
    return (kn + ks) / (root2 * radius), (kn - ks) / (2.0 * root2 * radius), (kn + ks) / (2.0 * root2 * radius)


def cubic_stress(stiffness: tuple[float, float, float], strain: np.ndarray) -> np.ndarray:
    """(3,3) stress C : E of a cubic medium (C11, C12, C44) for a (3,3) small strain E (symmetric part used)."""
    c11, c12, c44 = stiffness
    e = 0.5 * (np.asarray(strain, float) + np.asarray(strain, float).T)
    sigma = 2.0 * c44 * e
    np.fill_diagonal(sigma, (c11 - c12) * np.diag(e) + c12 * np.trace(e))
    return sigma


def small_strain(trsf: np.ndarray) -> np.ndarray:
    """(3,3) E = sym(F) - I of a deformation gradient (YADE ``Cell.getSmallStrain``)."""
    trsf = np.asarray(trsf, float)
    return 0.5 * (trsf + trsf.T) - np.eye(3)
