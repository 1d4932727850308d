"""Nothing crashes: every bad input is one clear line (exit 2), every run a recorded outcome.

The families of docs/reliability.md: broken results files given to ``--restart`` and ``vtk``,
laboratory restarts from another packing, values no double simulation represents, a BOM, the
command-line checks, a missing or misbehaving ``yade``, non-finite results."""
from __future__ import annotations

import shutil
import stat
from pathlib import Path

import h5py
import numpy as np
import pytest

from demval.case import load_case
from demval.cli import build_parser, main
from demval.results import read_results
from planted import plant_fault

HAVE_YADE = shutil.which("yade") is not None
needs_yade = pytest.mark.skipif(not HAVE_YADE, reason="the 'yade' executable is not on PATH")


def one_clear_line(capsys, *fragments) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1 and err.startswith("demval: "), err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    return err


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A complete refdem results file of impact-head-on (10 steps)."""
    out = tmp_path_factory.mktemp("good")
    assert main(["run", "impact-head-on", "--out", str(out), "--quiet", "--set", "run.steps=10"]) == 0
    return out / "impact-head-on" / "ref.h5"


def _edit(path, change):
    with h5py.File(path, "r+") as f:
        change(f)


def _replace(f, name, value):
    del f[name]
    f[name] = value


#: broken files: name -> how to make it from a good file in a folder (returns the path to give)
BROKEN = {
    "truncated": lambda g, d: _write(d / "t.h5", g.read_bytes()[: len(g.read_bytes()) // 3]),
    "garbage": lambda g, d: _write(d / "g.h5", bytes(range(256)) * 40),
    "empty": lambda g, d: _write(d / "e.h5", b""),
    "text": lambda g, d: _write(d / "x.h5", b"name = 'not hdf5'\n"),
    "foreign_hdf5": lambda g, d: _foreign(d / "f.h5"),
    "directory": lambda g, d: d,
    "missing": lambda g, d: d / "nothing-here.h5",
    "no_series": lambda g, d: _copy(g, d, lambda f: f.__delitem__("series")),
    "no_final": lambda g, d: _copy(g, d, lambda f: f.__delitem__("final")),
    "bad_status": lambda g, d: _copy(g, d, lambda f: f.attrs.__setitem__("status", "weird")),
    "wrong_shape": lambda g, d: _copy(g, d, lambda f: _replace(f, "final/bodies/pos", np.zeros((2, 2)))),
    "series_lengths": lambda g, d: _copy(g, d, lambda f: _replace(f, "series/time", np.zeros(3))),
    "negative_material": lambda g, d: _copy(g, d, lambda f: _replace(f, "final/bodies/material", np.array([0, -1]))),
    "final_lacks_radius": lambda g, d: _copy(g, d, lambda f: f["final/bodies"].__delitem__("radius")),
}
#: readable files no run may start from (exit 2 for --restart, a warning for vtk)
UNUSABLE = {
    "material_index": (lambda f: _replace(f, "final/bodies/material", np.array([0, 7])), "material(s)"),
    "nan_positions": (lambda f: _replace(f, "final/bodies/pos", np.full((2, 3), np.nan)), "non-finite pos"),
    "failed_run": (lambda f: f.attrs.__setitem__("status", "failed"), "the run ended failed"),
    "other_case": (lambda f: f.attrs.__setitem__("case_name", "incline-rolling"), "not 'impact-head-on'"),
}


def _write(path, data):
    path.write_bytes(data)
    return path


def _foreign(path):
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(3)
    return path


def _copy(good, d, change):
    path = d / f"c{len(list(d.iterdir()))}.h5"
    shutil.copy(good, path)
    _edit(path, change)
    return path


@pytest.mark.parametrize("kind", list(BROKEN))
def test_restart_and_vtk_from_a_broken_file(tmp_path, capsys, good, kind):
    bad = BROKEN[kind](good, tmp_path)
    assert main(["run", "impact-head-on", "--out", str(tmp_path / "o"), "--quiet", "--restart", str(bad)]) == 2
    one_clear_line(capsys, str(bad))
    assert main(["vtk", str(bad), str(tmp_path / "vtk")]) == 2
    one_clear_line(capsys, str(bad))


@pytest.mark.parametrize("kind", list(UNUSABLE))
def test_restart_refuses_a_state_no_run_starts_from(tmp_path, capsys, good, kind):
    change, fragment = UNUSABLE[kind]
    bad = _copy(good, tmp_path, change)
    assert main(["run", "impact-head-on", "--out", str(tmp_path / "o"), "--quiet", "--restart", str(bad)]) == 2
    one_clear_line(capsys, str(bad), fragment)


def test_vtk_of_a_failed_or_nan_run_says_so(tmp_path, capsys, good):
    bad = _copy(good, tmp_path, lambda f: (f.attrs.__setitem__("status", "unstable"),
                                           f.attrs.__setitem__("message", "step 3: planted"),
                                           _replace(f, "bodies/pos", np.full(f["bodies/pos"].shape, np.nan))))
    assert main(["vtk", str(bad), str(tmp_path / "vtk")]) == 0
    err = capsys.readouterr().err
    assert "ended unstable: step 3: planted" in err and "11 of 11 records have non-finite positions" in err


def test_vtk_of_a_failed_run_without_message_says_so(tmp_path, capsys, good):
    bad = _copy(good, tmp_path, lambda f: f.attrs.__setitem__("status", "failed"))
    assert main(["vtk", str(bad), str(tmp_path / "vtk")]) == 0
    assert "ended failed: no message" in capsys.readouterr().err


def test_vtk_every_must_be_positive(tmp_path, good, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["vtk", str(good), str(tmp_path), "--every", "0"])
    assert exit_.value.code == 2 and "--every: 0 is out of range" in capsys.readouterr().err


# --- laboratory restarts ------------------------------------------------------------------------------
def lab_file(tmp_path, name="triaxial-small", sphere_dofs="", wall_radius=0.0) -> Path:
    """A results file holding a triaxial-small sample (6 walls + 200 spheres, no contacts)."""
    from demval.lab import initial_state
    from demval.results import write_results
    from refdem.scene import blocked_mask

    case = load_case("triaxial-small")
    st = initial_state(case)
    blocked = st.blocked.copy()
    blocked[6:] = blocked_mask(sphere_dofs)
    radius = st.radius.copy()
    radius[0] = wall_radius or radius[0]
    final = dict(bodies=dict(pos=st.pos, radius=radius, half_size=st.half_size, vel=st.vel, angvel=st.angvel,
                             orientation=st.ori, material=st.material, blocked=blocked), time=0.0, step=0, dt=1e-6)
    attrs = dict(engine="refdem", engine_version="x", case_name=name, case_sha256="0", seed=0, dt=1e-6, steps=0,
                 wall_time_s=0.0, status="ok", message="")
    series = dict(time=[0.0], step=[0], dt=[1e-6], kinetic_energy=[0.0], n_contacts=[0])
    return write_results(tmp_path / f"{name}-{sphere_dofs or 'free'}-{wall_radius}.h5", attrs, series, None, final)


LAB_STARTS = {
    "biaxial_discs": (dict(sphere_dofs="zXY"), "sphere 6 has blocked DOFs 'zXY'; the spheres of a triaxial test have 'none'"),
    "other_case": (dict(name="biaxial-small"), "results of case 'biaxial-small', not of 'triaxial-small'"),
    "no_walls": (dict(wall_radius=0.01), "bodies 0-5 are not six fixed walls"),
}


def lab_start_refused(tmp_path, kind) -> str | None:
    from demval.lab import resolve_loading
    from demval.resolve import RestartError

    kw, _ = LAB_STARTS[kind]
    try:
        resolve_loading(load_case("triaxial-small"), lab_file(tmp_path, **kw))
    except RestartError as exc:
        return str(exc)
    return None


@pytest.mark.parametrize("kind", list(LAB_STARTS))
def test_a_laboratory_restart_says_what_differs(tmp_path, kind):
    assert LAB_STARTS[kind][1] in lab_start_refused(tmp_path, kind)
    assert lab_start_refused(tmp_path / "..", "biaxial_discs") is not None


def test_a_laboratory_restart_from_its_own_kind_is_accepted(tmp_path):
    from demval.lab import resolve_loading

    resolved = resolve_loading(load_case("triaxial-small"), lab_file(tmp_path))
    assert len(resolved.state.pos) == 206


@pytest.mark.parametrize("kind", list(LAB_STARTS))
def test_planted_count_only_restart_check_is_caught(tmp_path, monkeypatch, kind):
    plant_fault(monkeypatch, "restart_count_only")
    assert lab_start_refused(tmp_path, kind) is None


# --- values and files the case schema refuses ------------------------------------------------------------
@pytest.mark.parametrize("override, fragment", [
    ("bodies[0].center=[1e308,0,0]", "-1e6 <= center <= 1e6"),
    ("bodies[0].velocity=[0,1e308,0]", "-1e6 <= velocity <= 1e6"),
    ("bodies[1].angular_velocity=[0,0,-1e300]", "-1e9 <= angular_velocity <= 1e9"),
    ("numerics.dt=1e308", "1e-15 <= dt <= 1000.0"),
    ("numerics.dt=1e-320", "1e-15 <= dt <= 1000.0"),
    ("materials.glass.density=1e308", "0 < density <= 1e12"),
    ("run.duration=1e308", "at most 1e+09 steps"),
    ("run.duration=1e-12", "shorter than one time step"),
])
def test_values_beyond_a_double_simulation_are_clear_errors(tmp_path, capsys, override, fragment):
    steps = [] if override.startswith("run.duration") else ["--set", "run.steps=5"]
    argv = ["run", "impact-head-on", "--out", str(tmp_path), "--quiet", *steps, "--set", override]
    assert main(argv) == 2
    one_clear_line(capsys, fragment, "impact-head-on.toml")
    assert not (tmp_path / "impact-head-on" / "ref.h5").exists()


def test_a_bom_says_remove_the_bom(tmp_path, capsys):
    case = Path(load_case("impact-head-on").source)
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + case.read_bytes())
    assert main(["run", str(bom), "--out", str(tmp_path), "--quiet"]) == 2
    one_clear_line(capsys, "remove the BOM", "bom.toml")


@pytest.mark.parametrize("argv, fragment", [
    (["run", "impact-head-on", "--threads", "0"], "--threads: 0 is out of range"),
    (["run", "impact-head-on", "--out", "{file}"], "exists and is not a directory"),
    (["stability", "impact-head-on", "--factors", "a,b"], "'a' is not a number"),
    (["stability", "impact-head-on", "--factors", ""], "expected numbers separated by commas"),
    (["sweep", "impact-head-on", "--workers", "0"], "--workers: 0 is out of range"),
    (["sweep", "impact-head-on", "--window", "-1"], "--window: -1 is out of range"),
    (["sweep", "impact-head-on", "--scheduler", "bogus"], "is not a scheduler address"),
    (["report", "--jobs", "0"], "--jobs: 0 is out of range"),
    (["bench", "--sizes", "1000,,x"], "expected integers separated by commas"),
])
def test_command_line_checks(tmp_path, capsys, argv, fragment):
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    with pytest.raises(SystemExit) as exit_:
        main([a.replace("{file}", str(a_file)) for a in argv])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and fragment in err and "Traceback" not in err


def test_a_one_point_sweep_is_refused_before_running(tmp_path, capsys):
    assert main(["sweep", "impact-head-on", "--grid", "dt_factor=0.1", "--out", str(tmp_path), "--quiet"]) == 2
    assert "one setting only" in capsys.readouterr().out
    assert not (tmp_path / "runs").exists()


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, capsys, monkeypatch):
    import demval.studies.sweep_run

    monkeypatch.setattr(demval.studies.sweep_run, "SCHEDULER_TIMEOUT_S", 1.0)
    argv = ["sweep", "impact-head-on", "--grid", "dt_factor=0.1,0.2", "--scheduler", "tcp://127.0.0.1:9",
            "--out", str(tmp_path), "--quiet", "--set", "run.steps=5"]
    assert main(argv) == 2
    one_clear_line(capsys, "no Dask scheduler answered")


# --- yade missing or misbehaving -------------------------------------------------------------------------
def test_both_engines_without_yade_fail_before_refdem_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert main(["run", "impact-head-on", "--engine", "both", "--out", str(tmp_path), "--quiet"]) == 2
    one_clear_line(capsys, "apt-get install -y yade")
    assert not (tmp_path / "impact-head-on").exists()


def fake_version_yade(tmp_path, monkeypatch, version_behaviour: str) -> None:
    """A ``yade`` on PATH that runs the real one, except ``--version`` (``version_behaviour``)."""
    import yadebridge.process as process

    bindir = tmp_path / "bin"
    bindir.mkdir()
    exe = bindir / "yade"
    exe.write_text(f'#!/bin/bash\nif [ "$1" = "--version" ]; then {version_behaviour}; fi\nexec /usr/bin/yade "$@"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", f"{bindir}:/usr/bin:/bin")
    monkeypatch.setattr(process, "VERSION_TIMEOUT_S", 1.0)
    process._version_of.cache_clear()


@needs_yade
@pytest.mark.yade
@pytest.mark.parametrize("behaviour, label", [("sleep 30", "did not answer within 1 s"),
                                              ("echo broken >&2; exit 3", "exited 3 and printed 'broken'")])
def test_a_yade_version_failure_keeps_the_completed_run(tmp_path, monkeypatch, capsys, behaviour, label):
    import yadebridge.process as process

    fake_version_yade(tmp_path, monkeypatch, behaviour)
    try:
        assert main(["run", "impact-head-on", "--engine", "yade", "--out", str(tmp_path), "--quiet",
                     "--set", "run.steps=20"]) == 0
        res = read_results(tmp_path / "impact-head-on" / "yade.h5")
        assert res.status == "ok" and res.attrs["steps"] == 20
        assert res.attrs["engine_version"].startswith("unknown (") and label in res.attrs["engine_version"]
    finally:
        process._version_of.cache_clear()


# --- non-finite results --------------------------------------------------------------------------------
def status_under_huge_gravity(tmp_path, engine="ref") -> tuple[str, str]:
    from demval.engines import run_engine
    from demval.resolve import resolve

    case = load_case("impact-head-on", ["numerics.gravity=[0,-1e308,0]", "run.steps=200"])
    res = read_results(run_engine(engine, resolve(case), tmp_path, progress=False))
    return res.status, res.attrs["message"]


def test_non_finite_energy_is_unstable_naming_step_and_series(tmp_path):
    with np.errstate(over="ignore"):
        assert status_under_huge_gravity(tmp_path) == ("unstable", "step 1: non-finite kinetic_energy inf")


def test_planted_ratio_only_energy_check_is_caught(tmp_path, monkeypatch):
    plant_fault(monkeypatch, "energy_ratio_only")
    with np.errstate(over="ignore"):
        assert status_under_huge_gravity(tmp_path)[0] == "ok"


@needs_yade
@pytest.mark.yade
def test_non_finite_energy_is_unstable_on_yade(tmp_path):
    status, message = status_under_huge_gravity(tmp_path, "yade")
    assert status == "unstable" and message.startswith("step 1: ") and "non-finite" in message


@pytest.mark.parametrize("errors", [[0.0, 0.0], [np.nan, np.nan]])
def test_a_sweep_without_positive_errors_still_plots(tmp_path, errors):
    """Grid points whose errors are all 0 or NaN (a 20-step impact: no contact to compare): the
    Pareto plot is drawn on linear axes instead of failing after the summary was written."""
    import pandas as pd

    from validation import pareto

    table = pd.DataFrame(dict(engine=["ref", "ref"], dt_factor=[0.05, 0.1], seeds=[1, 1], status=["ok", "ok"],
                              message=["", ""], wall_time_s=[0.0037, 0.25], steps=[20, 20], error=errors,
                              reference=[False, False]))
    assert pareto.plot_pareto(table, tmp_path / "p.png", "no errors").stat().st_size > 1000


def test_bench_sizes_take_none_for_the_small_series_alone():
    """``demval bench --small --sizes ""`` (docs/performance.md): no large-scene sizes, not an error."""
    args = build_parser().parse_args(["bench", "--small", "--sizes", "", "--hertz-sizes", ""])
    assert args.sizes == [] and args.small
    assert build_parser().parse_args(["bench", "--sizes", "40,4000"]).sizes == [40, 4000]
