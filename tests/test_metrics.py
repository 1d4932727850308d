"""Curve metrics on synthetic curves with known answers (definitions in validation/metrics.py)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from demval.results import Results
from validation import metrics as M

SIGMA3 = 1e4
E1, E2 = 2e7, 5e6  # bilinear rise: E1 up to 0.4 q_peak, then E2 up to the peak
Q_PEAK, Q_RES = 2e4, 1.5e4
NU = 0.25
CONTRACT, DILATE, E_PT = 0.5, -0.6, 0.004  # dεv/dε1 before and after the phase transition at E_PT


def triaxial_curve(n: int = 4001, top: float = 0.1):
    """(ε1, q, εv, ε3) of a bilinear-hardening, softening, contracting-then-dilating sample."""
    e = np.linspace(0.0, top, n)
    ea = 0.4 * Q_PEAK / E1
    ep = ea + 0.6 * Q_PEAK / E2
    q = np.where(e <= ea, E1 * e, np.where(e <= ep, 0.4 * Q_PEAK + E2 * (e - ea), np.nan))
    soft = ep + 0.02
    q = np.where(e > ep, np.where(e < soft, Q_PEAK + (Q_RES - Q_PEAK) * (e - ep) / 0.02, Q_RES), q)
    ev = np.where(e <= E_PT, CONTRACT * e, CONTRACT * E_PT + DILATE * (e - E_PT))
    e3 = np.where(e <= ea, -NU * e, -NU * ea + 0.5 * (ev - e - (CONTRACT * ea - ea)))
    return e, q, ev, e3, ea, ep


def test_triaxial_metrics_have_their_known_values():
    e, q, ev, e3, ea, ep = triaxial_curve()
    m = M.lab_curve_metrics(e, q, ev, e3, SIGMA3 + q, np.full_like(e, SIGMA3))
    assert m["E_initial"] == pytest.approx(E1, rel=1e-9)  # the initial part is the E1 branch
    e50 = ea + 0.1 * Q_PEAK / E2
    assert m["E50"] == pytest.approx(0.5 * Q_PEAK / e50, rel=1e-6)
    assert m["poisson"] == pytest.approx(NU, rel=1e-9)
    assert m["peak_q"] == pytest.approx(Q_PEAK, rel=1e-3)
    assert m["strain_at_peak"] == pytest.approx(ep, abs=1e-4)
    assert m["residual_q"] == pytest.approx(Q_RES)
    assert m["phi_peak"] == pytest.approx(np.degrees(np.arcsin(Q_PEAK / (Q_PEAK + 2 * SIGMA3))), abs=1e-2)
    assert m["phi_residual"] == pytest.approx(np.degrees(np.arcsin(Q_RES / (Q_RES + 2 * SIGMA3))))
    assert m["psi"] == pytest.approx(np.degrees(np.arcsin(-DILATE / (2 - DILATE))), rel=1e-6)
    assert m["final_strain_vol"] == pytest.approx(ev[-1])


def test_dilatancy_is_undefined_for_a_sample_that_contracts_to_the_end():
    e, q, _, e3, *_ = triaxial_curve()
    m = M.lab_curve_metrics(e, q, 0.3 * e, e3, SIGMA3 + q, np.full_like(e, SIGMA3))
    assert np.isnan(m["psi"])


def test_closed_forms():
    assert M.friction_angle_from_ratio(3.0) == pytest.approx(30.0)  # sin φ = 2/4
    assert M.friction_angle_from_ratio(1.0) == 0.0
    assert M.dilatancy_angle(0.0) == 0.0
    assert M.dilatancy_angle(-2 / 3) == pytest.approx(np.degrees(np.arcsin(0.25)))
    assert M.dilatancy_angle(0.5) < 0  # contraction: negative angle
    assert M.slope([0, 1, 2], [1, 3, 5]) == pytest.approx(2.0)
    assert np.isnan(M.slope([0, 1], [0, 1]))  # fewer than MIN_RECORDS
    assert M.first_crossing([0, 1, 2], [0, 10, 20], 15) == pytest.approx(1.5)
    assert np.isnan(M.first_crossing([0, 1], [0, 1], 2))


def test_initial_part_keeps_enough_records_on_a_coarse_curve():
    mask = M.initial_part(np.arange(5.0), np.array([0, 9, 10, 8, 7.0]))
    assert mask.tolist() == [True, True, True, False, False]  # 1 record below 30 %, extended to 3


def shear_curve(h0=0.02, n=2001):
    g = np.linspace(0.0, 0.2, n)
    ratio = np.where(g <= 0.02, 0.6 * g / 0.02, np.maximum(0.45, 0.6 - 0.15 * (g - 0.02) / 0.05))
    u = g * h0
    return g, ratio, h0 + 0.1 * u, u


def test_shear_metrics_have_their_known_values():
    g, ratio, h, u = shear_curve()
    m = M.shear_curve_metrics(g, ratio, h, u)
    assert m["peak_ratio"] == pytest.approx(0.6) and m["shear_strain_at_peak"] == pytest.approx(0.02)
    assert m["residual_ratio"] == pytest.approx(0.45)
    assert m["phi_peak"] == pytest.approx(np.degrees(np.arctan(0.6)))
    assert m["phi_residual"] == pytest.approx(np.degrees(np.arctan(0.45)))
    assert m["dilation"] == pytest.approx(0.1 * u[-1] / 0.02)
    assert m["dilation_rate"] == pytest.approx(0.1)


def _results(series: dict, attrs=None) -> Results:
    return Results(attrs=attrs or {}, series=pd.DataFrame(series))


def test_metrics_of_a_results_file_by_kind():
    e, q, ev, e3, *_ = triaxial_curve()
    tri = dict(stage=np.zeros_like(e), strain_axial=e, q=q, strain_vol=ev, strain_lateral=e3,
               stress_yy=SIGMA3 + q, stress_xx=np.full_like(e, SIGMA3), stress_zz=np.full_like(e, SIGMA3),
               strain_x=e3, strain_z=e3)
    r = _results(tri)
    assert M.kind_of(r) == "triaxial"
    assert M.metrics(r)["E_initial"] == pytest.approx(E1, rel=1e-9)
    # 2D: strain_z stays 0; sigma3 is stress_xx alone (stress_zz is not used)
    bi = {**tri, "strain_z": np.zeros_like(e), "stress_zz": np.zeros_like(e)}
    assert M.kind_of(_results(bi)) == "biaxial"
    assert M.metrics(_results(bi))["phi_residual"] == pytest.approx(M.metrics(r)["phi_residual"])
    assert M.unit_of(M.LAB_METRICS[0], "biaxial") == "N/m"
    g, ratio, h, u = shear_curve(n=201)
    sh = _results(dict(shear_strain=g, stress_ratio=ratio, height=h, shear_disp=u), {"kind": "shear"})
    assert M.kind_of(sh) == "shear" and M.metrics(sh)["peak_ratio"] == pytest.approx(0.6)
    with pytest.raises(ValueError, match="not a laboratory test"):
        M.kind_of(_results(dict(time=[0.0, 1.0])))


def test_only_the_last_stage_is_the_loading_curve():
    e, q, ev, e3, *_ = triaxial_curve(n=401)
    s = dict(stage=np.r_[np.zeros(5), np.ones(len(e) - 5)], strain_axial=e, q=q)
    assert len(M.loading_records(pd.DataFrame(s))) == len(e) - 5
