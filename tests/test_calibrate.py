"""Calibration (demval.calibrate): overrides, the 1-D searches, the seed's order on a synthetic
material with known answers, targets files, resumption after an interruption, the study tables.

The optimiser logic runs on a synthetic runner (one JSON file per run, written like the sweep's
results files: a finished run has its file) and a closed-form "material" whose macroscopic values
follow the seed's trends; the real engines are exercised by the slow test at the end.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from demval import calibrate as cal
from demval.case import load_case

CASE = str(Path(__file__).resolve().parents[1] / "cases" / "calibration" / "triaxial-calib.toml")
TRUTH = dict(stiffness_ratio=0.35, young=8e7, friction_deg=24.0, alpha_kr=0.6, eta_roll=0.15)
START = dict(stiffness_ratio=0.8, young=3e7, friction_deg=35.0, alpha_kr=0.15, eta_roll=0.05)


def synthetic_material(p: dict, seed: int) -> dict:
    """Closed-form macroscopic response with the seed's trends (Fig. 7-10) and a seed-dependent
    scatter: nu falls with Ks/Kn, E ∝ Kn, psi rises with mu, the residual with alpha_kr, the peak
    with eta_roll (and with the others, as in the seed)."""
    noise = 0.002 * math.sin(7.0 * seed)
    a, mu, akr, eta = p["stiffness_ratio"], p["friction_deg"], p.get("alpha_kr", 0.3), p.get("eta_roll", 0.1)
    nu = (1 - a) / (4 + a) + 0.02 * math.tanh(mu / 30) + noise
    e = 0.2 * p["young"] * (1 + 0.8 * a) * (1 + 0.002 * mu)
    psi = 0.6 * mu - 5.0 + 2.0 * math.log(akr / 0.3) * 0.2 + 20 * noise
    res = 20.0 + 0.2 * mu + 6.0 * math.log1p(akr) + 3.0 * eta + 50 * noise
    peak = res + 0.3 * mu + 40.0 * eta + 2.0 * akr
    return dict(E_initial=e, poisson=nu, psi=psi, phi_residual=res, phi_peak=peak, peak_q=1e4 * peak,
                residual_q=1e4 * res, strain_at_peak=0.02, final_strain_vol=-0.01)


class FakeRunner:
    """Runs the synthetic material: one file ``out/runs/<key>/<engine>.json`` per run, skipped when
    it exists (as :func:`demval.sweep.execute`); ``stop_after``: raise KeyboardInterrupt once that
    many runs have been executed (an interrupted study)."""

    def __init__(self, out: Path, stop_after: int | None = None):
        self.out, self.stop_after, self.executed = Path(out), stop_after, 0

    _cases: dict = {}

    def parameters(self, run):
        """The parameters the run's overrides really give the case (cached without the seed)."""
        over, seed = run.overrides[:-1], int(run.overrides[-1].split("=")[1])
        if over not in self._cases:
            self._cases[over] = cal.base_parameters(load_case(run.case, list(over)))
        return self._cases[over], seed

    def __call__(self, runs, engines):
        rows = []
        for run in runs:
            for engine in engines:
                path = self.out / "runs" / run.key() / f"{engine}.json"
                reused = path.exists()
                if not reused:
                    if self.stop_after is not None and self.executed >= self.stop_after:
                        raise KeyboardInterrupt
                    params, seed = self.parameters(run)
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_text(json.dumps(dict(params=params, seed=seed, engine=engine)))
                    self.executed += 1
                rows.append(dict(key=run.key(), engine=engine, status="ok", message="", path=str(path),
                                 reused=reused, wall_time_s=1.0, steps=1))
        return rows


def read_fake(path) -> dict:
    d = json.loads(Path(path).read_text())
    m = synthetic_material(d["params"], d["seed"])
    if d["engine"] == "yade":
        m = {k: v * (1.0 + 1e-3) for k, v in m.items()}  # a slightly different engine
    return m


def ensembles(out, stop_after=None, seeds=(1, 2, 3)):
    return cal.Ensembles(CASE, out, seeds=seeds, runner=FakeRunner(out, stop_after), reader=read_fake)


def truth_spec(tmp_path) -> cal.FitSpec:
    ens = ensembles(tmp_path / "truth")
    means = cal.measure_targets(ens, TRUTH)
    tol = dict(E=("rel_tolerance", 0.05), poisson=("tolerance", 0.01), psi=("tolerance", 0.5),
               phi_residual=("tolerance", 0.5), phi_peak=("tolerance", 0.5))
    path = tmp_path / "targets.toml"
    path.write_text(cal.targets_toml(CASE, 1e4, [1, 2, 3], means, tol, start=START, truth=TRUTH,
                                     recovery=dict(stiffness_ratio=0.1, young=0.1, friction_deg=0.05,
                                                   alpha_kr=0.3, eta_roll=0.2)))
    return cal.read_targets(path)


# ------------------------------------------------------------------------------------------------
def test_parameter_overrides_apply_to_the_case_and_name_one_run_per_set():
    case = load_case(CASE)
    over = cal.parameter_overrides(case, TRUTH)
    c = load_case(CASE, over)
    assert c.materials["sand"].young == 8e7 and c.materials["wall"].young == 8e7
    assert c.materials["sand"].stiffness_ratio == 0.35
    assert c.stages[1].friction_deg == 24.0 and c.stages[0].friction_deg == 0.0  # compaction untouched
    assert (c.materials["sand"].rolling.alpha_kr, c.materials["sand"].rolling.eta_roll) == (0.6, 0.15)
    assert cal.base_parameters(c) == TRUTH
    shuffled = dict(reversed(list(TRUTH.items())))
    assert cal.parameter_overrides(case, shuffled) == over
    with pytest.raises(cal.CalibrationError, match="unknown parameter 'kn'.*allowed"):
        cal.parameter_overrides(case, {"kn": 1.0})


def test_elastic_protocol_shortens_and_slows_only_the_loading_stage():
    case = load_case(CASE)
    c = load_case(CASE, cal.protocol_overrides(case, "elastic"))
    assert c.stages[1].stop.axial_strain == cal.ELASTIC_STRAIN
    assert c.stages[1].y.value == cal.ELASTIC_RATE and c.stages[1].record_every == cal.ELASTIC_RECORD_EVERY
    assert c.stages[0] == case.stages[0]
    assert cal.protocol_overrides(case, "rupture") == []
    with pytest.raises(cal.CalibrationError, match="unknown protocol"):
        cal.protocol_overrides(case, "cyclic")


@pytest.mark.parametrize("rising", [True, False])
def test_search_1d_finds_the_root_within_half_the_tolerance(rising):
    root = 0.37
    calls = []

    def f(x):
        calls.append(x)
        return (x - root) if rising else (root - x)

    out = cal.search_1d(f, 0.9, (0.05, 1.5), rising=rising, log=True, tolerance=0.01, max_evaluations=12)
    assert out["reached"] and abs(out["x"] - root) <= 0.005
    assert len(calls) == len(set(calls)) == len(out["evaluations"]) <= 12


def test_search_1d_out_of_reach_returns_the_bound_and_says_so():
    out = cal.search_1d(lambda x: x + 10.0, 0.5, (0.1, 1.0), rising=True, log=False, tolerance=0.1, max_evaluations=6)
    assert not out["reached"] and out["x"] == 0.1 and len(out["evaluations"]) == 2


def test_search_1d_stops_at_max_evaluations():
    n = []
    out = cal.search_1d(lambda x: (n.append(x), math.tanh(50 * (x - 0.3)))[1], 0.9, (0.01, 1.0),
                        rising=True, log=False, tolerance=1e-9, max_evaluations=4)
    assert len(n) == 4 and abs(out["f"]) == min(abs(math.tanh(50 * (x - 0.3))) for x in n)


def test_fit_recovers_a_known_parameter_set_in_the_seeds_order(tmp_path):
    spec = truth_spec(tmp_path)
    ens = ensembles(tmp_path / "fit")
    result = cal.run_fit(spec, ens, check_yade=True)
    first = [s for s in result["steps"] if s["passno"] == 1]
    assert [s["parameter"] for s in first] == list(cal.PARAMETERS)
    for eng in ("ref", "yade"):
        assert all(v["within"] for v in result["achieved"][eng].values()), result["achieved"][eng]
    for name, rec in result["recovered"].items():
        assert rec["within"], (name, rec)
    # young is the closed-form E ∝ Kn step: one run at the start value, one at the update, exact
    young = first[1]
    assert len(young["evaluations"]) == 2 and abs(young["miss"]) < 1e-4 * spec.targets["E"].value
    assert result["simulations"] == ens.simulations > 0
    json_path, md = cal.write_fit_report(result, tmp_path / "report")
    assert "Recovery" in md.read_text() and json.loads(json_path.read_text())["parameters"] == result["parameters"]


def test_fit_rerun_after_an_interruption_continues_where_it_stopped(tmp_path):
    spec = truth_spec(tmp_path)
    full = cal.run_fit(spec, ensembles(tmp_path / "full"))
    k = 17
    with pytest.raises(KeyboardInterrupt):
        cal.run_fit(spec, ensembles(tmp_path / "cut", stop_after=k))
    again = ensembles(tmp_path / "cut")
    resumed = cal.run_fit(spec, again)
    assert resumed["parameters"] == full["parameters"]
    assert again.runner.executed == full["simulations"] - k   # nothing finished is redone
    assert again.reused >= k


def test_read_targets_names_file_and_field(tmp_path):
    good = dict(case=CASE, confining_stress=1e4, targets={"poisson": {"value": 0.2, "tolerance": 0.02}})

    def write(**changes):
        d = {**good, **changes}
        lines = [f"case = {json.dumps(d['case'])}", f"confining_stress = {d['confining_stress']!r}"]
        for k in ("seeds", "max_evaluations"):
            if k in d:
                lines.append(f"{k} = {json.dumps(d[k])}")
        lines.append("[targets]")
        lines += [f"{n} = {{ " + ", ".join(f"{a} = {b!r}" for a, b in t.items()) + " }" for n, t in d["targets"].items()]
        p = tmp_path / "t.toml"
        p.write_text("\n".join(lines) + "\n")
        return p

    spec = cal.read_targets(write())
    assert spec.targets["poisson"].tolerance == 0.02 and spec.seeds == [1, 2, 3]
    assert spec.start == cal.base_parameters(load_case(CASE))
    with pytest.raises(cal.CalibrationError, match=r"t\.toml: targets\.young: unknown target"):
        cal.read_targets(write(targets={"young": {"value": 1.0, "tolerance": 0.1}}))
    with pytest.raises(cal.CalibrationError, match="exactly one of tolerance"):
        cal.read_targets(write(targets={"E": {"value": 1e6}}))
    with pytest.raises(cal.CalibrationError, match=r"t\.toml: confining_stress = 20000 Pa but .*\[10000\.0\] Pa"):
        cal.read_targets(write(confining_stress=2e4))
    with pytest.raises(cal.CalibrationError, match="seeds"):
        cal.read_targets(write(seeds=[1]))
    with pytest.raises(cal.CalibrationError, match="no such targets file"):
        cal.read_targets(tmp_path / "missing.toml")


def test_study_tables_and_trends_on_the_synthetic_material(tmp_path):
    fams = cal.study_families(cal.parse_params(["stiffness_ratio=0.2,0.5,1.0", "young=2.5e7,5e7,1e8"]))
    ens = ensembles(tmp_path / "study", seeds=(1, 2))
    result = cal.run_study(CASE, tmp_path / "study", families=fams, engines=("ref", "yade"), ensembles=ens)
    t = {(r["family"], r["engine"], r["metric"]): r for r in result["trends"]}
    assert t[("stiffness_ratio", "ref", "poisson")]["steps"] == [-1, -1]
    e = t[("young", "yade", "E_initial")]
    assert e["r2"] > 0.999999 and abs(e["intercept"]) < 1e-6 * max(e["means"])  # E ∝ Kn
    assert result["simulations"] == 2 * 6 * 2 - 2 * 2   # the base point is shared by both families
    for f in result["files"]:
        assert Path(f).exists()
    with pytest.raises(cal.CalibrationError, match="--param 'kn=1'"):
        cal.parse_params(["kn=1"])
    with pytest.raises(cal.CalibrationError, match="every value > 0"):
        cal.parse_params(["young=-1"])


@pytest.mark.slow
def test_real_elastic_ensemble_on_refdem(tmp_path):
    """One real elastic evaluation (2 seeds, refdem): finite E and nu, and the rerun redoes nothing."""
    ens = cal.Ensembles(CASE, tmp_path, seeds=(1, 2))
    try:
        pt = ens.evaluate(cal.base_parameters(ens.case), "elastic")
        assert pt.new_runs == 2 and 1e6 < pt.mean["E_initial"] < 1e8 and 0.0 < pt.mean["poisson"] < 0.5
        again = ens.evaluate(cal.base_parameters(ens.case), "elastic")
        assert again.new_runs == 0 and again.mean == pt.mean
    finally:
        ens.close()


def test_a_failed_run_raises_in_the_fit_and_is_left_out_of_the_study(tmp_path):
    inner = FakeRunner(tmp_path)

    def runner(runs, engines):
        rows = inner(runs, engines)
        rows[0] = {**rows[0], "status": "failed", "message": "yade exited with code 1"}
        return rows

    p = cal.base_parameters(load_case(CASE))
    with pytest.raises(cal.CalibrationError, match="yade exited with code 1"):
        cal.Ensembles(CASE, tmp_path, runner=runner, reader=read_fake).evaluate(p, "elastic")
    ens = cal.Ensembles(CASE, tmp_path, runner=runner, reader=read_fake, strict=False)
    pt = ens.evaluate(p, "elastic")
    assert np.isnan(pt.values["poisson"][0]) and np.isfinite(pt.mean["poisson"]) and len(ens.failures) == 1
    assert "seed 1: failed: yade exited" in ens.failures[0]


def test_the_report_links_the_calibration_pages_when_present(tmp_path):
    """validation.report lists <report>/calibration/ (study.md, fit.md, the family plots) once written."""
    from validation.report import _extras

    assert not [e for e in _extras(tmp_path) if e[0].startswith("Calibration")]
    fams = cal.study_families(cal.parse_params(["young=2.5e7,5e7"]))
    ens = ensembles(tmp_path / "study", seeds=(1, 2))
    cal.run_study(CASE, tmp_path / "study", families=fams, report=tmp_path, ensembles=ens)
    (calib,) = [e for e in _extras(tmp_path) if e[0].startswith("Calibration")]
    assert "calibration/study.md" in calib[1] and calib[2] == ["calibration/study_young.png"]


# ------------------------------------------------------------------------------------------------
# the rolling parameters on shared packings, flat metrics, paired ratios
def test_rolling_parameters_share_the_packing_of_a_seed_and_the_others_do_not(tmp_path):
    """alpha_kr and eta_roll are loading-only overrides: a seed's runs that differ only in them
    share one packing (made with the case's rolling values); young changes the packing."""
    ens = ensembles(tmp_path)
    p = cal.base_parameters(ens.case)
    a = ens.runs(p, "rupture")
    b = ens.runs({**p, "alpha_kr": 2.0, "eta_roll": 0.4}, "rupture")
    c = ens.runs({**p, "young": 1e8}, "rupture")
    assert all(r.loading_only == ("materials.sand.rolling.alpha_kr=2.0", "materials.sand.rolling.eta_roll=0.4") for r in b)
    assert [r.packing_group() for r in a] == [r.packing_group() for r in b]
    assert len({r.packing_group() for r in a}) == 3                          # one packing per seed
    assert all(x.packing_group() != y.packing_group() for x, y in zip(a, c))
    assert len({r.key() for r in a + b}) == 6                                # one run per set and seed


def read_nearly_flat(path) -> dict:
    """The synthetic material with a residual angle almost blind to alpha_kr (0.05 deg per unit of
    ln alpha_kr: 0.28 deg over the bounds 0.02..5, below the 0.5 deg tolerance)."""
    d = json.loads(Path(path).read_text())
    akr = d["params"].get("alpha_kr", 0.3)
    m = synthetic_material({**d["params"], "alpha_kr": 0.3}, d["seed"])
    m["phi_residual"] += FLAT_SLOPE * math.log(akr / 0.3)
    return m


FLAT_SLOPE = 0.05


def test_a_parameter_whose_target_is_flat_keeps_its_start_value_and_says_so(tmp_path):
    """The residual angle moves by less than its tolerance over alpha_kr's bounds: the alpha_kr
    step keeps the start value (not a bound, where a search would drift), in every pass, with the
    numbers; the other parameters are still fitted."""
    spec = truth_spec(tmp_path)
    ens = cal.Ensembles(CASE, tmp_path / "fit", runner=FakeRunner(tmp_path / "fit"), reader=read_nearly_flat)
    result = cal.run_fit(spec, ens)
    assert result["parameters"]["alpha_kr"] == START["alpha_kr"]
    rng = result["ranges"]["alpha_kr"]
    assert rng["bounds"] == list(cal.DEFAULT_BOUNDS["alpha_kr"]) and not rng["identifiable"]
    assert rng["change"] == pytest.approx(FLAT_SLOPE * math.log(5.0 / 0.02), rel=1e-9)
    assert all(result["ranges"][n]["identifiable"] for n in ("stiffness_ratio", "friction_deg", "eta_roll"))
    steps = [s for s in result["steps"] if s["parameter"] == "alpha_kr"]
    assert steps and all(not s["identifiable"] and s["value"] == START["alpha_kr"] for s in steps)
    assert "not identifiable at this sample size: phi_residual moves by +0.276" in steps[0]["note"]
    assert result["recovered"]["alpha_kr"]["identifiable"] is False and result["recovered"]["alpha_kr"]["within"] is None
    assert result["recovered"]["friction_deg"]["within"]
    _, md = cal.write_fit_report(result, tmp_path / "report")
    text = md.read_text()
    assert "no: not identifiable at this sample size" in text and "not identifiable (kept at the start)" in text


def test_paired_ratios_are_per_seed():
    pts = [cal.Point({}, "rupture", "ref", [1, 2, 3], {"q": np.array(v, float)})
           for v in ([10.0, 20.0, 30.0], [11.0, 21.0, 29.0], [5.0, np.nan, 60.0])]
    r = cal.paired_ratios(pts, "q")
    assert r["ratio_means"][0] == 1.0 and r["ratio_sds"][0] == 0.0 and r["rises"] == [0, 2, 1]
    assert r["ratio_means"][1] == pytest.approx(np.mean([1.1, 1.05, 29 / 30]), rel=1e-12)
    assert r["ratio_sds"][1] == pytest.approx(np.std([1.1, 1.05, 29 / 30], ddof=1), rel=1e-12)
    assert (r["ratio_min"][2], r["ratio_max"][2]) == (0.5, 2.0)


def test_the_study_tables_give_the_paired_ratios(tmp_path):
    """E ∝ Kn on every seed of the synthetic material: the paired ratio is exactly 2 with no spread."""
    fams = cal.study_families(cal.parse_params(["young=2.5e7,5e7"]))
    ens = ensembles(tmp_path / "study", seeds=(1, 2))
    result = cal.run_study(CASE, tmp_path / "study", families=fams, ensembles=ens)
    (t,) = [t for t in result["trends"] if t["metric"] == "E_initial"]
    assert t["ratio_means"] == pytest.approx([1.0, 2.0], rel=1e-12) and t["ratio_sds"][1] == pytest.approx(0.0, abs=1e-12)
    assert t["rises"] == [0, 2] and t["n_seeds"] == 2
    md = (tmp_path / "study" / "calibration" / "study.md").read_text()
    assert "Paired per-seed ratios to young=2.5e+07" in md and "| ref | E_initial | 2 ± 0 (2–2), 2/2 up |" in md


def test_search_1d_keeps_the_start_when_the_bound_is_out_of_reach_and_no_better():
    """Out of reach, and f moves by less than the tolerance between the start and the bound: the
    start is kept (the bound would be a guess the target cannot tell from the start)."""
    f = lambda x: -3.9 + 0.02 * math.log(x)   # noqa: E731  (0.03 from 1 to 5, tolerance 2)
    out = cal.search_1d(f, 1.0, (0.02, 5.0), rising=True, log=True, tolerance=2.0, max_evaluations=4)
    assert out["x"] == 1.0 and out["flat"] and not out["reached"]
    assert [x for x, _ in out["evaluations"]] == [1.0, 5.0]
    steep = cal.search_1d(lambda x: -3.9 + 2.0 * math.log(x), 1.0, (0.02, 5.0), rising=True, log=True,
                          tolerance=2.0, max_evaluations=4)   # 3.2 from 1 to 5: the bound is better
    assert steep["x"] == 5.0 and not steep["flat"]
