"""Every tolerance of the comparisons and the ensemble plan of the bundled cases, in one place.

Each tolerance says why it has its value, and a test shows that it catches a planted bug
(tests/planted.py), i.e. that none is too loose to catch anything: every ``ANALYTIC`` entry in
tests/test_tolerances_planted.py, ``EXACT`` in tests/crossengine/test_contact_law_matrix.py,
``WINDOW`` in tests/lab/test_shared_state.py, ``BASELINE`` in tests/test_baseline.py.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerance:
    """A relative tolerance ``value`` (|a − b| / scale) and the reason for it."""

    value: float
    why: str


#: exact comparison of elementary cases, record by record, every body quantity (pos ... torque).
EXACT = Tolerance(1e-9, "both engines evaluate the same formulas in double precision; measured "
                        "agreement 1e-19..1e-15 over these runs (tests/crossengine): 1e-9 leaves "
                        "room for a summation order, while ks x1.1 on the sliding sphere moves "
                        "its state by 6e-2")

#: shared-state window of the laboratory tests (q, εv; T/N and height in shear), records at the
#: same step in the window.
WINDOW = Tolerance(1e-6, "acceptance of issue 4; the engines start 1e-13 apart and chaos grows "
                         "it ~10x per 30-60 steps (tests/lab/test_shared_state.py), so inside the "
                         "window the difference is round-off (measured 1e-11..1e-13), while "
                         "ks x1.1 moves q in the window by 8e-5 (biaxial) to >1e-4 (triaxial)")

#: the window, in axial strain (u/h for shear), by kind; measured where the 1e-6 agreement ends
#: on 120-sphere samples: 0.22 % (triaxial), 0.114 % (biaxial) (tests/lab/test_shared_state.py);
#: the windows are about half of that.
WINDOW_STRAIN = {"triaxial": 1e-3, "biaxial": 5e-4, "shear": 2e-3}

#: error against the analytic answer, by the name :func:`validation.analytic.reference_for` gives;
#: each is a few times the discretisation error measured with the bundled dt (t_c / 1000 or so).
ANALYTIC = {
    "head-on impact": Tolerance(2e-3, "duration and peak overlap are found between records of "
                                      "dt = t_c/1038: interpolation error ~1e-3 (measured "
                                      "1e-6 undamped); kn x1.1 shifts the duration by 5 %"),
    "oblique impact in gross sliding": Tolerance(1e-3, "leapfrog error at dt = t_c/1467 is "
                                                       "1.8e-4; friction +2 deg changes the spin by 11 %"),
    "oblique impact in the stick regime": Tolerance(1e-3, "measured 3.5e-4 (Ks/Kn = 2/7) and 2.4e-5 "
                                                         "(8/7) on both engines at dt = t_c/1467: the "
                                                         "closed form takes the arm R, the contact's is "
                                                         "R - un/2 (un/R <= 4.7e-4); ks x 1.1 moves "
                                                         "v_t' by 5.8e-3 (2/7) and the spin by 1.6e-2 v_t/R (8/7)"),
    "sphere on an incline": Tolerance(1e-3, "the fitted acceleration's error with records every 10 "
                                            "steps is ~1e-5 (rolling) .. 1e-4 (sliding)"),
    "sphere on an incline with rolling resistance": Tolerance(1e-3, "measured 7.5e-5 over the bundled "
                                                                   "0.1 s (both engines; the friction arm "
                                                                   "is R - un/2, the cap's R), 1.2e-4 over "
                                                                   "0.03 s; the moment cap at R/2 is off by ~50 %"),
    "hertz head-on impact": Tolerance(1e-3, "the fit of Thornton et al. (2013) B7 behind e_n: measured "
                                            "|e - e_n| <= 2e-4 for e_n = 0.9 .. 0.2; undamped, d_max, t_c "
                                            "and F_max agree to 1.5e-7 at dt = t_c/1830; damping growing "
                                            "as un^(1/2) instead of un^(1/4) moves e by > 1e-2"),
    "hertz wall impact": Tolerance(1e-3, "as the head-on impact (|e - e_n| <= 2e-4 measured); the "
                                         "reduced mass with the fixed plate instead of the sphere's "
                                         "mass moves e by > 1e-2"),
    "hertz oblique impact": Tolerance(2e-3, "the spin of gross sliding: torque arm R - un/2 against the "
                                            "rigid-body R, measured 8.5e-4 at 45 deg; v_t'/v_t and e_n "
                                            "agree to 4e-9"),
}

#: finer limits of the Hertz–Mindlin analytic tests (tests/refdem/test_hertz_analytic.py), by
#: quantity: the closed forms of the undamped impact are O(dt^2) accurate (measured <= 1.5e-7 at
#: dt = t_c/1830), the restitution is limited by the B7 fit, the spin by the torque arm.
HERTZ_ANALYTIC = {
    "peak_overlap": 1e-6, "duration": 1e-6, "peak_force": 1e-6, "restitution_undamped": 1e-6,
    "restitution_damped": 1e-3, "normal": 1e-6, "tangential": 1e-6, "spin": 2e-3,
}

#: metrics of regression baselines (``demval check``): the fast subset runs only deterministic
#: problems (elementary cases; laboratory runs inside the shared-state window), where a run is
#: reproducible to round-off.
BASELINE = Tolerance(1e-6, "the subset's runs are deterministic and the windows start from shipped "
                           "packings: re-runs agree bit for bit on one machine, and with NumPy's "
                           "AVX-512 and AVX2 kernels switched off they move by <= 6.1e-11 of a metric's "
                           "scale (the windows; elementary cases <= 2.9e-12), one ulp on every packing "
                           "position by <= 2.9e-10 (tests/test_baseline.py); ks x1.1 moves q at the end "
                           "of the triaxial window by 4.7e-4, friction +1 deg on YADE by 0.14")

#: significance of one ensemble comparison (validation.ensemble.judge, a Welch test against the
#: scatter two YADE ensembles measure). With ~10 metrics per case and 3 ensemble cases a report
#: makes ~30 comparisons: at 1 % agreeing engines fail somewhere by chance about one report in four
#: at worst (the metrics are correlated, so less often); at 5 % most reports would. With 5 packings
#: and a 4 % scatter, a 15 % shift of a mean is caught 99 % of the time, 10 % 78 %
#: (tests/test_ensemble.py). Measured scatter between packings of the bundled 300-sphere dense
#: sample: peak q 16 %, residual q 12 %, E50 10 % (sd): the ensembles resolve shifts of ~40 % there,
#: gross errors only; finer judgement needs larger samples or more packings.
ENSEMBLE_ALPHA = 0.01

#: fewer members than this in an ensemble and its comparison is shown, not judged: with the
#: scatter s of the packings, the limit of validation.ensemble.judge for equal ensembles of n is
#: 6.6 s at n = 2 (Welch's dof 2.7), 3.2 s at n = 3, 2.0 s at n = 5 (tests/test_ensemble.py); at
#: n = 2 a shift must exceed ~100 % of the bundled dense sample's peak q (s = 16 %) to fail: a
#: limit that cannot fail.
ENSEMBLE_MIN_MEMBERS = 3

#: ensemble sizes (number of packings, seeds seed, seed+1, ...) of the bundled cases; the report
#: also runs a second YADE ensemble (seeds + 1000) as the noise floor (validation/ensemble.py).
#: Five seeds: issue 4's minimum; the report's budget (<= 20 min on 2 cores) leaves no more.
#: triaxial-periodic: three packings (ENSEMBLE_MIN_MEMBERS), the periodic cell's answer beside the
#: walled ensembles; one seed costs ~2 min of CPU (docs/periodic.md §12).
ENSEMBLES = {"triaxial-dense": 5, "triaxial-loose": 5, "shear-small": 5, "triaxial-hertz": 5, "triaxial-periodic": 3}
#: the second YADE ensemble's seeds start here past the first ensemble's
NOISE_SEED_OFFSET = 1000

#: the preparation check of ``demval check``: packings prepared afresh (their seeds' random clouds,
#: compacted on this machine) against the ensemble of packings recorded with the baselines. The
#: preparation is chaotic (the last bit of one machine's ``exp`` gives another packing), so it is
#: judged statistically: the mean of the m fresh packings passes when it lies inside the two-sided
#: prediction interval mean +- t(1 - alpha/2, n - 1) sd sqrt(1/m + 1/n) of the n recorded ones. At
#: n = 16, m = 3 that is +-2.6 sd of one packing's scatter: compacting the 120-sphere triaxial
#: window with friction 30 deg instead of 0 moves the mean of its 3 fresh packings' porosity by
#: +4.8 sd and their coordination by -5.2 sd (measured; tests/test_baseline.py), while a false
#: alarm needs a 1-in-1000 draw per metric.
PREPARATION_ALPHA = 1e-3
#: packings recorded per window case by ``demval baseline update`` (seeds seed .. seed + n - 1)
PREPARATION_SEEDS = 16
#: packings ``demval check`` prepares afresh per window case (seeds seed .. seed + m - 1)
PREPARATION_CHECK_SEEDS = 3
