"""The command line, the results file contract and refdem's stability monitors."""
from __future__ import annotations

import os

import h5py
import numpy as np
import pytest

from demval import results as results_mod
from demval.case import load_case
from demval.cli import main
from demval.resolve import resolve
from demval.results import read_results, write_results
from refdem.run import run_resolved


def test_run_writes_ref_file(tmp_path, capsys):
    assert main(["run", "impact-head-on", "--out", str(tmp_path), "--quiet", "--set", "run.steps=50"]) == 0
    res = read_results(tmp_path / "impact-head-on" / "ref.h5")
    assert res.attrs["engine"] == "refdem" and res.status == "ok" and res.attrs["steps"] == 50
    assert list(res.series["step"])[:2] == [0, 1] and res.bodies["pos"].shape == (51, 2, 3)
    assert res.attrs["case_sha256"] == load_case("impact-head-on", ["run.steps=50"]).sha256()


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("numerics.damping=1.5", "numerics.damping = 1.5 is out of range"),
        ("bodies[0].radius=-1", "bodies[0].radius"),
        ("materials.glass.friction_deg=90", "friction_deg"),
        ("numerics.nonsense=1", "nonsense"),
    ],
)
def test_bad_set_is_a_clear_error(tmp_path, capsys, override, fragment):
    assert main(["run", "impact-head-on", "--out", str(tmp_path), "--quiet", "--set", override]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "impact-head-on.toml" in err and override in err


def test_missing_yade_is_exit_2_with_install_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # nothing on PATH
    assert main(["run", "impact-head-on", "--engine", "yade", "--out", str(tmp_path), "--quiet"]) == 2
    assert "apt-get install -y yade" in capsys.readouterr().err


def test_interrupted_write_leaves_no_finished_file(tmp_path, monkeypatch):
    target = tmp_path / "r.h5"

    def broken(group, data):
        raise KeyboardInterrupt

    monkeypatch.setattr(results_mod, "_write_group", broken)
    attrs = dict(engine="refdem", engine_version="x", case_name="c", case_sha256="0", seed=0, dt=1.0, steps=0,
                 wall_time_s=0.0, status="ok", message="")
    with pytest.raises(KeyboardInterrupt):
        write_results(target, attrs, {"time": np.zeros(1)})
    assert not target.exists() and not any(tmp_path.iterdir())


def test_results_reject_bad_status_and_ragged_series(tmp_path):
    attrs = dict(engine="refdem", engine_version="x", case_name="c", case_sha256="0", seed=0, dt=1.0, steps=0,
                 wall_time_s=0.0, status="fine", message="")
    with pytest.raises(ValueError, match="status"):
        write_results(tmp_path / "a.h5", attrs, {"time": np.zeros(1)})
    attrs["status"] = "ok"
    with pytest.raises(ValueError, match="unequal"):
        write_results(tmp_path / "a.h5", attrs, {"time": np.zeros(2), "step": np.zeros(3)})


PRESSED_PAIR = ["bodies[1].center=[0.0199, 0.0, 0.0]", "bodies[0].velocity=[0.0,0.0,0.0]",
                "bodies[1].velocity=[0.0,0.0,0.0]", "run.allow_initial_overlap=true", "run.steps=400"]


def test_pressed_pair_below_critical_step_is_stable(tmp_path):
    # omega dt = sqrt(kn/m*) dt = 0.91 < 2: leapfrog is stable
    case = load_case("impact-head-on", PRESSED_PAIR + ["numerics.dt=3e-6"])
    res = read_results(run_resolved(resolve(case), tmp_path / "r.h5", progress=False))
    assert res.status == "ok", res.attrs["message"]


def test_time_step_past_critical_is_unstable_with_a_diagnostic(tmp_path):
    # omega dt = 3.0 > 2: the pair is thrown apart with 9x its elastic energy in one step (limit set to 5x)
    case = load_case("impact-head-on", PRESSED_PAIR + ["numerics.dt=1e-5", "monitors.check_every=1", "monitors.energy_growth_factor=5"])
    res = read_results(run_resolved(resolve(case), tmp_path / "r.h5", progress=False))
    assert res.status == "unstable"
    msg = res.attrs["message"]
    assert msg.startswith("step ") and ("kinetic energy" in msg or "overlaps" in msg), msg
    assert res.attrs["steps"] < 10


def test_cli_restart_continues_a_run(tmp_path):
    base = ["run", "oblique-box-sliding", "--quiet", "--set"]
    assert main([*base, "run.steps=1600", "--out", str(tmp_path / "full")]) == 0
    assert main([*base, "run.steps=800", "--out", str(tmp_path / "a")]) == 0
    first = tmp_path / "a" / "oblique-box-sliding" / "ref.h5"
    assert main([*base, "run.steps=800", "--out", str(tmp_path / "b"), "--restart", str(first)]) == 0
    full = read_results(tmp_path / "full" / "oblique-box-sliding" / "ref.h5")
    cont = read_results(tmp_path / "b" / "oblique-box-sliding" / "ref.h5")
    assert np.array_equal(cont.bodies["vel"][1:], full.bodies["vel"][801:])  # same engine: bit for bit


def test_cli_restart_from_a_missing_file_is_exit_2(tmp_path, capsys):
    assert main(["run", "impact-head-on", "--quiet", "--restart", str(tmp_path / "nope.h5")]) == 2
    assert "nope.h5" in capsys.readouterr().err


def test_cli_vtk_writes_a_series(tmp_path):
    assert main(["run", "impact-head-on", "--out", str(tmp_path), "--quiet", "--set", "run.steps=20"]) == 0
    assert main(["vtk", str(tmp_path / "impact-head-on" / "ref.h5"), str(tmp_path / "vtk"), "--every", "5"]) == 0
    assert (tmp_path / "vtk" / "spheres.pvd").exists() and (tmp_path / "vtk" / "final.vtu").exists()
