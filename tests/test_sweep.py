"""demval sweep: the grid, derived axes, hashing and resuming on Dask; validation.pareto's tables."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from demval.case import CaseError, load_case
from demval.sweep import (BUNDLED, SweepError, SweepRun, grid_points, inertial_rate_factor, parse_grid, plan,
                          point_overrides, run_sweep)
from validation import pareto


# --- the grid ----------------------------------------------------------------------------------
def test_parse_grid_values_and_errors():
    g = parse_grid(["dt_factor=0.1,0.2", "numerics.gravity=[0, 0, -9.81],[0, 0, 0]", "numerics.timestepper=fixed"])
    assert g == {"dt_factor": [0.1, 0.2], "numerics.gravity": [[0, 0, -9.81], [0, 0, 0]], "numerics.timestepper": ["fixed"]}
    assert grid_points({"a": [1, 2], "b": [3]}) == [{"a": 1, "b": 3}, {"a": 2, "b": 3}]
    with pytest.raises(SweepError, match="expected AXIS=v1,v2"):
        parse_grid(["dt_factor"])
    with pytest.raises(SweepError, match="given twice"):
        parse_grid(["damping=0.1", "damping=0.2"])


def test_inertial_number_axis():
    """I = rate d sqrt(rho / p): triaxial-small has d = 1 cm, rho = 2600, p = 10 kPa."""
    case = load_case("triaxial-small")
    factor = 0.01 * math.sqrt(2600 / 1e4)
    assert inertial_rate_factor(case, case.stages[1]) == pytest.approx(factor, rel=1e-12)
    (ov,) = point_overrides(case, {"I": 1e-3})
    assert ov.startswith("stages[1].y.strain_rate=")
    assert float(ov.split("=")[1]) == pytest.approx(1e-3 / factor, rel=1e-12)
    with pytest.raises(SweepError, match="needs a laboratory case"):
        point_overrides(load_case("impact-head-on"), {"I": 1e-3})


def test_inertial_number_axis_of_the_shear_box():
    """Shear box: I = (shear_speed / h) d sqrt(rho / sigma_n), h = cloud height, sigma_n of the cnl stage."""
    case = load_case("shear-small")
    (ov,) = point_overrides(case, {"I": 1e-3})
    i = next(k for k, s in enumerate(case.stages) if s.control == "cnl")
    assert ov.startswith(f"stages[{i}].shear_speed=")
    d, h = 2 * case.sample.radius, case.sample.box[1]
    sigma = [s.normal_stress for s in case.stages[: i + 1] if s.normal_stress is not None][-1]
    assert float(ov.split("=")[1]) / h * d * math.sqrt(2600.0 / sigma) == pytest.approx(1e-3, rel=1e-12)


def test_sample_count_axis_keeps_the_solid_fraction():
    case = load_case("triaxial-small")
    overrides = point_overrides(case, {"N": 1600})
    new = load_case("triaxial-small", overrides)
    assert new.sample.count == 1600
    frac = lambda c: c.sample.count / np.prod(c.sample.box)
    assert frac(new) == pytest.approx(frac(case), rel=1e-12)


def test_plan_keys_are_stable_and_bad_values_fail_early():
    runs = plan("impact-head-on", {"dt_factor": [0.1, 0.2], "damping": [0.0]})
    assert [r.overrides for r in runs] == [("numerics.dt_factor=0.1", "numerics.damping=0.0"),
                                           ("numerics.dt_factor=0.2", "numerics.damping=0.0")]
    again = plan("impact-head-on", {"dt_factor": [0.1, 0.2], "damping": [0.0]})
    assert [r.key() for r in runs] == [r.key() for r in again] and len({r.key() for r in runs}) == 2
    with pytest.raises(CaseError, match=r"numerics.damping = 2.0 is out of range"):
        plan("impact-head-on", {"damping": [2.0]})


def test_packing_overrides_split():
    run = SweepRun("triaxial-small", {}, ("numerics.dt_factor=0.2", "sample.count=100", "seed=3", "stages[1].y.strain_rate=0.1"))
    assert run.packing_overrides() == ("sample.count=100", "seed=3", "stages[1].y.strain_rate=0.1")


def test_packing_groups_follow_the_preparation_stages_only():
    """A loading-stage override shares the packing; a compaction-stage override does not."""
    base = SweepRun("triaxial-small", {}, ("numerics.dt_factor=0.2",))
    loading = SweepRun("triaxial-small", {}, ("stages[1].y.strain_rate=0.2",))
    compaction = SweepRun("triaxial-small", {}, ("stages[0].x.stress=20000.0", "stages[0].y.stress=20000.0",
                                                 "stages[0].z.stress=20000.0"))
    assert base.packing_group() == loading.packing_group() != compaction.packing_group()
    assert SweepRun("impact-head-on", {}, ()).packing_group() == ""


def test_bundled_grid_is_valid():
    for name, spec in BUNDLED.items():
        runs = plan(name, spec["grid"], spec["base"])
        assert len(runs) == int(np.prod([len(v) for v in spec["grid"].values()]))


# --- running and resuming ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client

    c = Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=":0")
    yield c
    c.close()


def test_sweep_runs_resumes_and_redoes_interrupted(tmp_path, client):
    runs = plan("impact-head-on", {"dt_factor": [0.05, 0.1]}, ("run.steps=300",))
    rows = run_sweep(runs, tmp_path, ("ref",), client=client, progress=False)
    assert [r["status"] for r in rows] == ["ok", "ok"] and not any(r["reused"] for r in rows)
    assert [r["axis:dt_factor"] for r in rows] == [0.05, 0.1]
    for run in runs:
        point = json.loads((tmp_path / "runs" / run.key() / "point.json").read_text())
        assert point["overrides"] == list(run.overrides)
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert list(summary["key"]) == [r.key() for r in runs]
    # finished runs are not redone; a run whose file is missing (interrupted: only a .part was left) is
    again = run_sweep(runs, tmp_path, ("ref",), client=client, progress=False)
    assert all(r["reused"] for r in again)
    path = tmp_path / "runs" / runs[1].key() / "impact-head-on" / "ref.h5"
    path.rename(path.with_name(".ref.h5.1234.part"))
    third = run_sweep(runs, tmp_path, ("ref",), client=client, progress=False)
    assert [r["reused"] for r in third] == [True, False] and path.exists()


def test_a_rerun_redoes_failed_and_timed_out_runs_and_keeps_unstable_ones(tmp_path, client):
    """A results file that ended failed / timeout is run again (and replaced); ok and unstable stay."""
    import h5py

    from demval.sweep import FINAL_STATUSES, finished_status, is_done

    runs = plan("impact-head-on", {"dt_factor": [0.05, 0.1, 0.2, 0.4]}, ("run.steps=300",))
    run_sweep(runs, tmp_path, ("ref",), client=client, progress=False)
    endings = ["failed", "timeout", "unstable", "ok"]
    for run, status in zip(runs, endings):
        path = tmp_path / "runs" / run.key() / "impact-head-on" / "ref.h5"
        with h5py.File(path, "r+") as f:
            f.attrs["status"] = status
        assert finished_status(path) == status and is_done(run, tmp_path, "ref") == (status in FINAL_STATUSES)
    again = run_sweep(runs, tmp_path, ("ref",), client=client, progress=False)
    assert [r["reused"] for r in again] == [False, False, True, True]
    assert [r["status"] for r in again] == ["ok", "ok", "unstable", "ok"]   # the redone ones replaced their files
    assert all(is_done(run, tmp_path, "ref") for run in runs)
    assert finished_status(tmp_path / "missing.h5") is None


def test_a_failing_run_is_a_row_not_a_crash(tmp_path, client, monkeypatch):
    import demval.studies.sweep_run as sweep_run

    def broken(run, out, engine, packing=None):
        raise RuntimeError("disk full")

    monkeypatch.setattr(sweep_run, "execute", broken)
    runs = plan("impact-head-on", {"dt_factor": [0.05]}, ("run.steps=10",))
    rows = run_sweep(runs, tmp_path, ("ref",), client=client, progress=False)
    assert rows[0]["status"] == "error" and rows[0]["message"] == "RuntimeError: disk full"
    with pytest.raises(SweepError, match="unknown engine 'nosuchengine'"):
        run_sweep(runs, tmp_path, ("nosuchengine",), client=client, progress=False)


# --- loading-only rolling overrides (a paired design) ---------------------------------------------------
CALIB = str(__import__("pathlib").Path(__file__).resolve().parents[1] / "cases" / "calibration" / "triaxial-calib.toml")
ALPHA = "materials.sand.rolling.alpha_kr"
#: 24 spheres compacted loosely and loaded for a few hundred steps: the physics, not the mechanics
TINY = ("sample.count=24", "sample.box=[0.03538, 0.03538, 0.03538]", "seed=2", "stages[0].stop.unbalanced=0.2",
        "stages[0].stop.stress_tolerance=0.1", "stages[1].stop.axial_strain=0.0002")


def _kr_factor(contacts, radius) -> np.ndarray:
    """kr / (r1 r2 ks) of the sphere-sphere contacts: the alpha_kr they were given (yade-formulas §2.2;
    the walls' material has no rolling block, so their contacts have kr = 0)."""
    ss = np.asarray(contacts["kind"]).astype(str) == "sphere_sphere"
    assert ss.sum() > 10 and np.all(np.asarray(contacts["kr"])[~ss] == 0.0)
    id1, id2 = np.asarray(contacts["id1"])[ss], np.asarray(contacts["id2"])[ss]
    return np.asarray(contacts["kr"])[ss] / (radius[id1] * radius[id2] * np.asarray(contacts["ks"])[ss])


def test_loading_only_marks_are_checked_and_keep_the_keys_apart():
    over = ("seed=1", f"{ALPHA}=2.0")
    paired = SweepRun(CALIB, {}, over, (f"{ALPHA}=2.0",))
    own = SweepRun(CALIB, {}, over)
    assert paired.key() != own.key()
    assert paired.packing_overrides() == ("seed=1",) and own.packing_overrides() == over
    assert paired.packing_group() == SweepRun(CALIB, {}, ("seed=1",)).packing_group() != own.packing_group()
    # a base --set of the same value keeps its place in the packing
    dup = SweepRun(CALIB, {}, (f"{ALPHA}=2.0", "seed=1", f"{ALPHA}=2.0"), (f"{ALPHA}=2.0",))
    assert dup.packing_overrides() == (f"{ALPHA}=2.0", "seed=1")
    with pytest.raises(SweepError, match="cannot apply to the loading only.*alpha_kr, alpha_ktw"):
        SweepRun(CALIB, {}, ("materials.sand.young=1e7",), ("materials.sand.young=1e7",))
    with pytest.raises(SweepError, match="is not one of the run's overrides"):
        SweepRun(CALIB, {}, (), (f"{ALPHA}=2.0",))


def test_runs_differing_only_in_a_loading_only_alpha_kr_share_one_packing_and_get_their_own_kr(tmp_path, client):
    """Two alpha_kr values from one packing (made with the case's alpha_kr = 0.3): one packing file;
    the restart contacts of each run, and the contacts its refdem run ends with, carry its own kr
    (without the refit the restart contacts would keep the packing's 0.3)."""
    from demval.results import read_results
    from demval.sweep import resolved_run

    runs = plan(CALIB, {ALPHA: [0.3, 2.0]}, TINY, loading_only=(ALPHA,))
    assert [r.loading_only for r in runs] == [(f"{ALPHA}=0.3",), (f"{ALPHA}=2.0",)]
    rows = run_sweep(runs, tmp_path, ("ref",), client=client, progress=False)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    (packing,) = (tmp_path / "packings").rglob("packing-*.h5")
    state = read_results(packing)
    assert _kr_factor(state.final["contacts"], np.asarray(state.final["bodies"]["radius"])) == pytest.approx(0.3, rel=1e-12)
    for run, row, alpha in zip(runs, rows, (0.3, 2.0)):
        resolved = resolved_run(run, str(packing))
        c, radius = resolved.contacts, resolved.state.radius
        np.testing.assert_allclose(_kr_factor(c, radius), alpha, rtol=1e-12)
        ss = np.asarray(c["kind"]).astype(str) == "sphere_sphere"
        np.testing.assert_allclose(c["max_roll"][ss], 0.1 * np.minimum(radius[c["id1"][ss]], radius[c["id2"][ss]]),
                                   rtol=1e-12)   # eta_roll min(r1, r2)
        fin = read_results(row["path"]).final
        np.testing.assert_allclose(_kr_factor(fin["contacts"], np.asarray(fin["bodies"]["radius"])), alpha, rtol=1e-12)


@pytest.mark.slow
@pytest.mark.yade
def test_a_loading_only_alpha_kr_reaches_the_yade_run_too(tmp_path, client):
    """YADE recreates the packing's contacts with its Ip2 from the job's materials: its run of a
    paired alpha_kr = 2 ends with kr = 2 r1 r2 ks on every sphere-sphere contact, as refdem's."""
    from demval.results import read_results

    runs = plan(CALIB, {ALPHA: [2.0]}, TINY, loading_only=(ALPHA,))
    rows = run_sweep(runs, tmp_path, ("ref", "yade"), client=client, progress=False)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    for row in rows:
        fin = read_results(row["path"]).final
        np.testing.assert_allclose(_kr_factor(fin["contacts"], np.asarray(fin["bodies"]["radius"])), 2.0, rtol=1e-9)


# --- errors, fronts, recommendations ------------------------------------------------------------------
def _rows_with_curves(tmp_path):
    """Synthetic sweep: q = sin-like curve + error proportional to dt_factor * I; cost ~ 1/(dt I)."""
    x = np.linspace(0, 0.01, 101)
    rows, curves = [], {}
    for engine in ("ref", "yade"):
        for dt in (0.1, 0.2, 0.4):
            for inertial in (1e-4, 1e-3):
                path = f"{engine}-{dt}-{inertial}"
                eps = 10 * dt * inertial
                curves[path] = pd.DataFrame(dict(strain_axial=x, q=1e4 * np.tanh(300 * x) * (1 + eps),
                                                 strain_vol=-0.1 * x * (1 + 2 * eps)))
                rows.append({"key": path, "engine": engine, "axis:dt_factor": dt, "axis:I": inertial,
                             "status": "ok", "message": "", "steps": 1, "wall_time_s": 1 / (dt * inertial), "path": path})
    return rows, curves.__getitem__


def test_analyse_against_the_converged_reference(tmp_path):
    rows, reader = _rows_with_curves(tmp_path)
    table = pareto.analyse(rows, "triaxial", window=0.01, reader=reader)
    ref = table[table["reference"]]
    assert set(ref["engine"]) == {"ref", "yade"} and (ref["dt_factor"] == 0.1).all() and (ref["I"] == 1e-4).all()
    row = table[(table.engine == "ref") & (table.dt_factor == 0.4) & (table.I == 1e-3)].iloc[0]
    # strain_vol = -0.1 x (1 + 2 eps): the difference is a ramp, RMS(ramp) / max(ramp) on the grid
    grid = np.linspace(0, 0.01, pareto.POINTS)
    eps, eps_ref = 10 * 0.4 * 1e-3, 10 * 0.1 * 1e-4
    expected = 2 * (eps - eps_ref) / (1 + 2 * eps_ref) * np.sqrt(np.mean(grid**2)) / grid.max()
    assert row["err_strain_vol"] == pytest.approx(expected, rel=1e-9)
    assert row["error"] == max(row["err_q"], row["err_strain_vol"])
    best = pareto.cheapest(table[table.engine == "ref"], 1e-2)
    assert (best["dt_factor"], best["I"]) == (0.4, 1e-3)  # every point reaches 1 %: the cheapest wins
    best = pareto.cheapest(table[table.engine == "ref"], 1e-3)
    assert (best["dt_factor"], best["I"]) == (0.4, 1e-4)
    md = pareto.write_sweep_md(table, tmp_path / "sweep.md", case="synthetic", window=0.01)
    assert "| ref | 0.001 | I = 0.0001, dt_factor = 0.4 |" in md.read_text()
    png = pareto.plot_pareto(table, tmp_path / "pareto_synthetic.png", "synthetic")
    assert png.stat().st_size > 10_000


def test_ensemble_axis_is_averaged():
    x = np.linspace(0, 1, 11)
    members = [(x, {"q": x + s}) for s in (-0.1, 0.1)]
    mean = pareto.mean_curves(members, x)
    np.testing.assert_allclose(mean["q"], x, atol=1e-15)


def test_pareto_front_and_thresholds():
    cost = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    err = np.array([0.5, 0.6, 0.1, np.nan, 0.05])
    assert pareto.pareto_front(cost, err).tolist() == [0, 2, 4]
    assert pareto.stability_threshold([0.5, 1.0, 1.5, 2.0, 3.0], ["ok", "ok", "unstable", "ok", "error"]) == (1.0, 1.5)
    assert pareto.stability_threshold([0.5, 1.0], ["ok", "ok"]) == (1.0, None)


def test_cost_at_error_uses_the_final_stretch():
    t = pd.DataFrame(dict(integrator="lf", force_evaluations=[10, 20, 40, 80], error=[1e-1, 1e-4, 2e-2, 1e-3]))
    # the lucky 1e-4 at 20 does not count: below 1e-2 for good only between 40 and 80 (log-log)
    frac = math.log(1e-2 / 2e-2) / math.log(1e-3 / 2e-2)
    assert pareto.cost_at_error(t, 1e-2)["lf"] == pytest.approx(40 * 2**frac)
    assert pareto.cost_at_error(t, 0.5)["lf"] == 10.0
    assert math.isnan(pareto.cost_at_error(t, 1e-4)["lf"])


def test_cli_sweep_reports_a_bad_grid(capsys):
    from demval.cli import main

    assert main(["sweep", "impact-head-on", "--grid", "dt_factor", "--quiet"]) == 2
    assert "expected AXIS=v1,v2" in capsys.readouterr().out


@pytest.mark.slow
def test_triaxial_sweep_loading_rate_dominates(tmp_path, client):
    """Real runs from one packing: 16x the inertial number costs > 3 % in q / ev on the first 0.25 %
    of axial strain, while 2x the time-step factor costs < 1 % (the bundled grid's finding)."""
    runs = plan("triaxial-small", {"dt_factor": [0.2, 0.4], "I": [2.5e-4, 4e-3]}, ("stages[1].stop.axial_strain=0.0025",))
    rows = run_sweep(runs, tmp_path, ("ref",), client=client, progress=False)
    table = pareto.analyse(rows, "triaxial", window=0.0025).set_index(["dt_factor", "I"])
    assert table.loc[(0.2, 4e-3), "error"] > 0.03
    assert table.loc[(0.4, 2.5e-4), "error"] < 0.01


def test_sample_count_axis_refuses_a_sample_read_from_a_file():
    case = load_case("triaxial-from-text")
    with pytest.raises(SweepError, match="needs a generated sample.*sample.file = 'packings/triaxial-120.txt'"):
        point_overrides(case, {"N": 200})
