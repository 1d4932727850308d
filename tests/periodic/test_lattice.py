"""Regular lattices in the periodic cell against their closed forms (validation/lattice.py, L2-L4), on refdem.

Each check is paired with a planted bug (tests/planted.py, ``PERIODIC_BUGS``) it must reject:
the shift velocity of the image dropped, the homogeneous-deformation velocity jump dropped, and the
solid volume instead of the cell volume in the stress.
"""
from __future__ import annotations

import numpy as np
import pytest

from jobs import lattice_expected_stress, lattice_job, run_refdem
from planted import plant

#: relative error allowed against the closed forms. The simple cubic form (L2) is exact: rounding
#: is left (measured 1e-15 on the stress, 1e-13 on the affine positions); the FCC forms (L4) are
#: first order in the strain of 1e-8 used here (measured 1.1e-8 uniaxial; 7.4e-8 sheared over all
#: components, 3.0e-9 on sigma_xy; positions 5e-8 of the displacements: tests/periodic/measure.py).
LATTICE_TOL = 1e-6

#: (lattice, loading, strain): the simple cubic exact at a finite strain, FCC at 1e-8
SCENES = {
    "simple_cubic_uniaxial": ("simple_cubic", "uniaxial", -1e-3),
    "fcc_uniaxial": ("fcc", "uniaxial", -1e-8),
    "fcc_shear": ("fcc", "shear", 1e-8),
}


def lattice_errors(name: str, run=run_refdem) -> dict:
    """Relative errors of one lattice scene on one engine: ``all`` (largest error of any stress
    component over the largest expected component), ``affine`` (positions against x = F X, over
    the largest displacement) and ``shear`` (of sigma_xy and sigma_yx over the expected sigma_xy,
    for the sheared scene)."""
    job = lattice_job(*SCENES[name])
    (rec,) = run(job)
    expected = lattice_expected_stress(job, rec["trsf"])
    sigma = rec["stress"]
    errors = {"all": float(np.abs(sigma - expected).max() / np.abs(expected).max())}
    # the premise of the closed forms: the lattice moved with the cell, x = F X (relative to the largest displacement)
    sites = np.array(job["spheres"]["pos"])
    affine = sites @ rec["trsf"].T
    errors["affine"] = float(np.abs(rec["pos"] - affine).max() / np.abs(affine - sites).max())
    if SCENES[name][1] == "shear":
        errors["shear"] = float(max(abs(sigma[0, 1] - expected[0, 1]), abs(sigma[1, 0] - expected[0, 1]))
                                / abs(expected[0, 1]))
    return errors


@pytest.mark.parametrize("name", list(SCENES))
def test_lattice_stress_matches_closed_form(name):
    errors = lattice_errors(name)
    assert max(errors.values()) <= LATTICE_TOL, errors


def test_simple_cubic_has_no_lateral_stress():
    """(L2): the y and z contacts touch without load, and nothing shears them."""
    job = lattice_job(*SCENES["simple_cubic_uniaxial"])
    (rec,) = run_refdem(job)
    sigma = rec["stress"]
    assert sigma[0, 0] < 0.0
    off = sigma.copy()
    off[0, 0] = 0.0
    assert np.abs(off).max() <= 1e-12 * abs(sigma[0, 0]), sigma
    assert len(rec["contacts"]["id1"]) == 3 * 64  # every neighbour pair is a contact, 1/3 loaded


@pytest.mark.parametrize("bug, name", [
    ("periodic_no_shift_velocity", "fcc_shear"),
    ("periodic_no_homo_deform", "fcc_uniaxial"),
    ("periodic_no_homo_deform", "simple_cubic_uniaxial"),
    ("periodic_solid_volume", "simple_cubic_uniaxial"),
    ("periodic_solid_volume", "fcc_uniaxial"),
])
def test_lattice_check_catches_planted_bug(monkeypatch, bug, name):
    plant(monkeypatch, bug)
    errors = lattice_errors(name)
    assert max(errors.values()) > 100 * LATTICE_TOL, errors
