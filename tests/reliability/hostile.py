"""Count what hostile inputs and faults do to a demval tree (the table of docs/reliability.md).

    .venv/bin/python tests/reliability/hostile.py [--tree DIR] [--out DIR] [--only FAMILY]

Runs every input of :data:`INPUTS` as ``python -m demval.cli ...`` with ``PYTHONPATH=DIR`` (default:
this checkout) and every fault of :data:`FAULTS`, then prints one line per input and the counts:
inputs tried, clear errors (exit 2, one line, no traceback), tracebacks, silent acceptances (a bad
input that ran, or a run whose result hides what went wrong), and for the faults the scenarios
that lost or corrupted data. Point ``--tree`` at an export of an older commit
(``git archive COMMIT | tar -x -C DIR``) to count before a change. Takes a few minutes; needs
``yade`` for the YADE inputs and faults (skipped without it).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
TREE = HERE.parents[2]
HAVE_YADE = shutil.which("yade") is not None
SMALL = ["--set", "run.steps=5"]


class Runner:
    def __init__(self, tree: Path, work: Path):
        self.tree, self.work = tree, work
        self.env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")

    def demval(self, *argv, timeout=60.0, env=None):
        """(returncode or None on timeout, stdout, stderr)."""
        try:
            done = subprocess.run([sys.executable, "-m", "demval.cli", *map(str, argv)], capture_output=True, text=True,
                                  timeout=timeout, cwd=self.work, env=env or self.env)
            return done.returncode, done.stdout, done.stderr
        except subprocess.TimeoutExpired as exc:
            return None, str(exc.stdout or ""), str(exc.stderr or "")

    def python(self, code: str, timeout=120.0) -> str:
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout,
                              cwd=self.work, env=self.env)
        if done.returncode:
            raise RuntimeError(done.stderr[-2000:])
        return done.stdout.strip()

    def start(self, *argv):
        return subprocess.Popen([sys.executable, "-m", "demval.cli", *map(str, argv)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=self.work, env=self.env)


def digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def h5_status(r: Runner, path) -> str:
    return r.python(f"import h5py; print(h5py.File({str(path)!r}, 'r').attrs['status'])")


# --- files the inputs use ----------------------------------------------------------------------------
def make_files(r: Runner) -> dict:
    """A good results file and its broken variants (h5py edits), a BOM case, a file for --out."""
    w = r.work
    rc, _, err = r.demval("run", "impact-head-on", "--out", w / "good", "--quiet", "--set", "run.steps=10")
    assert rc == 0, err
    good = w / "good" / "impact-head-on" / "ref.h5"
    edits = {
        "no_series": "del f['series']", "no_final": "del f['final']", "bad_status": "f.attrs['status'] = 'weird'",
        "wrong_shape": "del f['final/bodies/pos']; f['final/bodies/pos'] = np.zeros((2, 2))",
        "series_lengths": "del f['series/time']; f['series/time'] = np.zeros(3)",
        "negative_material": "del f['final/bodies/material']; f['final/bodies/material'] = np.array([0, -1])",
        "final_lacks_radius": "del f['final/bodies/radius']",
        "material_index": "del f['final/bodies/material']; f['final/bodies/material'] = np.array([0, 7])",
        "nan_positions": "del f['final/bodies/pos']; f['final/bodies/pos'] = np.full((2, 3), np.nan)",
        "failed_run": "f.attrs['status'] = 'failed'",
        "other_case": "f.attrs['case_name'] = 'incline-rolling'",
        "unstable_nan_records": "f.attrs['status'] = 'unstable'; p = f['bodies/pos']; p[...] = np.nan",
    }
    files = {"good": good}
    for name, code in edits.items():
        path = w / f"{name}.h5"
        shutil.copy(good, path)
        r.python(f"import h5py, numpy as np\nwith h5py.File({str(path)!r}, 'r+') as f:\n    {code}")
        files[name] = path
    data = good.read_bytes()
    for name, content in {"truncated": data[: len(data) // 3], "garbage": bytes(range(256)) * 40, "empty": b"",
                          "text": b"name = 'not hdf5'\n"}.items():
        (w / f"{name}.h5").write_bytes(content)
        files[name] = w / f"{name}.h5"
    r.python(f"import h5py\nwith h5py.File({str(w / 'foreign.h5')!r}, 'w') as f:\n    f['x'] = [1, 2, 3]")
    files["foreign_hdf5"] = w / "foreign.h5"
    files["directory"] = w / "good"
    files["missing"] = w / "nothing-here.h5"
    case = (r.tree / "cases" / "impact-head-on.toml").read_bytes()
    (w / "bom.toml").write_bytes(b"\xef\xbb\xbf" + case)
    (w / "a-file").write_text("")
    files["a-file"] = w / "a-file"
    # a triaxial-small sample whose spheres are discs of a biaxial test, another case's, one without walls
    for name, code in {"lab_biaxial_discs": "blocked[6:] = blocked_mask('zXY')", "lab_other_case": "name = 'biaxial-small'",
                       "lab_no_walls": "radius[0] = 0.01"}.items():
        r.python(LAB_FILE.format(path=w / f"{name}.h5", change=code))
        files[name] = w / f"{name}.h5"
    return files


LAB_FILE = """
from demval.case import load_case
from demval.lab import initial_state
from demval.results import write_results
from refdem.scene import blocked_mask
case = load_case("triaxial-small")
st = initial_state(case)
blocked, radius, name = st.blocked.copy(), st.radius.copy(), "triaxial-small"
{change}
final = dict(bodies=dict(pos=st.pos, radius=radius, half_size=st.half_size, vel=st.vel, angvel=st.angvel,
             orientation=st.ori, material=st.material, blocked=blocked, mass=st.radius * 0 + 1.0,
             inertia=st.pos * 0 + 1.0), time=0.0, step=0, dt=1e-6)
attrs = dict(engine="refdem", engine_version="x", case_name=name, case_sha256="0", seed=0, dt=1e-6, steps=0,
             wall_time_s=0.0, status="ok", message="")
write_results("{path}", attrs, dict(time=[0.0], step=[0], dt=[1e-6], kinetic_energy=[0.0], n_contacts=[0]), None, final)
"""

BROKEN = ["truncated", "garbage", "empty", "text", "foreign_hdf5", "directory", "missing", "no_series", "no_final",
          "bad_status", "wrong_shape", "series_lengths", "negative_material", "final_lacks_radius"]
UNUSABLE = ["material_index", "nan_positions", "failed_run", "other_case"]
BAD_SETS = [
    "bodies[0].center=[1e308,0,0]", "bodies[0].velocity=[1e308,0,0]", "bodies[1].angular_velocity=[0,0,1e300]",
    "numerics.dt=1e308", "numerics.dt=1e-320", "materials.glass.density=1e308", "run.duration=1e308",
    "run.duration=1e-12", "numerics.damping=1.5", "bodies[0].radius=-1", "materials.glass.friction_deg=90",
    "numerics.nonsense=1", "numerics.dt=nan", "numerics.dt=inf", "bodies[0].center=[nan,0,0]", "run.steps=0",
    "run.steps=1e9999", "materials.glass.young=-1", "bodies[0].material=nothing", "seed=-1", "kind=strange",
    "bodies=[]", "materials={}", "run.record_every=0", "monitors.check_every=0",
]


def inputs(files: dict) -> list[dict]:
    """The hostile inputs: family, label, argv, expected outcome (error | run | warn) and, for runs,
    a check of the result (a name of :data:`CHECKS`)."""
    out = []
    for s in BAD_SETS:
        steps = [] if s.startswith("run.") else SMALL
        out.append(dict(family="case values (--set)", label=s, argv=["run", "impact-head-on", "--out", "o", "--quiet", *steps, "--set", s], expect="error"))
    for k in BROKEN + UNUSABLE:
        out.append(dict(family="--restart from a broken file", label=k,
                        argv=["run", "impact-head-on", "--out", "o", "--quiet", "--restart", files[k]], expect="error"))
    for k in BROKEN:
        out.append(dict(family="vtk of a broken file", label=k, argv=["vtk", files[k], "vtk-out"], expect="error"))
    out.append(dict(family="vtk of a broken file", label="--every 0", argv=["vtk", files["good"], "vtk-out", "--every", "0"], expect="error"))
    for k in ("failed_run", "unstable_nan_records"):
        out.append(dict(family="vtk of a failed or NaN run", label=k, argv=["vtk", files[k], "vtk-out"], expect="warn"))
    for k in ("lab_biaxial_discs", "lab_other_case", "lab_no_walls"):
        out.append(dict(family="laboratory --restart", label=k,
                        argv=["run", "triaxial-small", "--out", "o", "--quiet", "--restart", files[k]], expect="error"))
    args = [
        ("--threads 0", ["run", "impact-head-on", "--threads", "0", *SMALL]),
        ("--out is a file", ["run", "impact-head-on", "--out", files["a-file"], *SMALL]),
        ("--factors a,b", ["stability", "impact-head-on", "--factors", "a,b", "--out", "st"]),
        ("--factors ''", ["stability", "impact-head-on", "--factors", "", "--out", "st"]),
        ("--workers 0", ["sweep", "impact-head-on", "--grid", "dt_factor=0.1,0.2", "--workers", "0", "--out", "sw"]),
        ("--window -1", ["sweep", "impact-head-on", "--grid", "dt_factor=0.1,0.2", "--window", "-1", "--out", "sw"]),
        ("--scheduler bogus", ["sweep", "impact-head-on", "--grid", "dt_factor=0.1,0.2", "--scheduler", "bogus", "--out", "sw"]),
        ("one-point grid", ["sweep", "impact-head-on", "--grid", "dt_factor=0.1", "--set", "run.steps=5", "--out", "sw1", "--workers", "1", "--quiet"]),
        ("--every 0 (vtk)", ["vtk", files["good"], "v", "--every", "0"]),
        ("--jobs 0", ["report", "--jobs", "0", "--out", "rep"]),
        ("BOM at the start", ["run", "bom.toml", "--out", "o", "--quiet", *SMALL]),
    ]
    out += [dict(family="command line", label=label, argv=argv, expect="error") for label, argv in args]
    out.append(dict(family="non-finite results", label="gravity [0,-1e308,0]",
                    argv=["run", "impact-head-on", "--out", "nf", "--quiet", "--set", "numerics.gravity=[0,-1e308,0]",
                          "--set", "run.steps=200"], expect="run", check="unstable:nf/impact-head-on/ref.h5"))
    if HAVE_YADE:
        out.append(dict(family="non-finite results", label="gravity [0,-1e308,0] on yade",
                        argv=["run", "impact-head-on", "--engine", "yade", "--out", "nfy", "--quiet", "--set",
                              "numerics.gravity=[0,-1e308,0]", "--set", "run.steps=200"], expect="run",
                        check="unstable:nfy/impact-head-on/yade.h5"))
    out.append(dict(family="yade", label="--engine both, no yade on PATH", argv=["run", "impact-head-on", "--engine", "both",
                    "--out", "noyade", "--quiet", *SMALL], expect="error", env="no-yade", check="absent:noyade/impact-head-on/ref.h5"))
    if HAVE_YADE:
        for label, behaviour in (("yade --version hangs", "sleep 100"), ("yade --version fails", "exit 3")):
            out.append(dict(family="yade", label=label, argv=["run", "impact-head-on", "--engine", "yade", "--out",
                            f"ver-{len(out)}", "--quiet", "--set", "run.steps=20"], expect="run", env=behaviour,
                            check=f"ok:ver-{len(out)}/impact-head-on/yade.h5", timeout=150))
    return out


def classify(item: dict, rc, out: str, err: str, r: Runner) -> str:
    if "Traceback" in err:
        return "traceback"
    if rc is None:
        return "silent" if item["expect"] == "error" else "hang"
    check = item.get("check", "")
    if check.startswith("absent:") and (r.work / check[7:]).exists():
        return "silent"  # an error, but only after running what it should not have
    if item["expect"] == "error":
        lines = [ln for ln in err.strip().splitlines() if ln.strip()]
        one_line = rc == 2 and (len(lines) == 1 or any(": error: argument" in ln or ": error:" in ln for ln in lines)
                                or len([ln for ln in (err + out).splitlines() if ln.startswith("demval:")]) == 1)
        return "clear" if one_line else ("silent" if rc in (0, 1) else "other")
    if item["expect"] == "warn":
        return "clear" if rc == 0 and "warning" in err else ("silent" if rc == 0 else "other")
    if rc not in (0, 1):
        return "other"
    if check:
        want, path = check.split(":", 1)
        try:
            status = h5_status(r, r.work / path)
        except RuntimeError:
            return "lost"
        return "ran" if status == want else "silent"
    return "ran"


def run_inputs(r: Runner, only=None) -> list[dict]:
    files = make_files(r)
    rows = []
    for item in inputs(files):
        if only and only not in item["family"]:
            continue
        env = None
        if item.get("env") == "no-yade":
            env = dict(r.env, PATH=str(r.work / "empty-path"))
        elif item.get("env"):
            bindir = r.work / f"bin-{len(rows)}"
            bindir.mkdir()
            fake = bindir / "yade"
            fake.write_text(f'#!/bin/bash\nif [ "$1" = "--version" ]; then {item["env"]}; fi\nexec /usr/bin/yade "$@"\n')
            fake.chmod(0o755)
            env = dict(r.env, PATH=f"{bindir}:{os.environ['PATH']}")
        rc, out, err = r.demval(*item["argv"], timeout=item.get("timeout", 60.0), env=env)
        verdict = classify(item, rc, out, err, r)
        tail = (err.strip().splitlines() or [""])[-1][:150]
        rows.append(dict(family=item["family"], label=item["label"], outcome=verdict, rc=rc, said=tail))
        print(f"{verdict:9s} {item['family']:32s} {item['label']:36s} rc={rc} {tail}", flush=True)
    return rows


# --- faults ----------------------------------------------------------------------------------------------
def _children(pid):
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            pass
    return out


def fault_stale_sweep(r: Runner) -> str:
    case = r.work / "stale.toml"
    case.write_text((r.tree / "cases" / "impact-head-on.toml").read_text())
    argv = ["sweep", case, "--grid", "dt_factor=0.05,0.1", "--out", "stale", "--workers", "1", "--quiet"]
    r.demval(*argv, timeout=180)
    case.write_text(case.read_text().replace("young = 4.8e10", "young = 2.4e10"))
    rc, out, err = r.demval(*argv, timeout=180)
    m = re.search(r"\((\d+) reused", out)
    return "lost" if (m and int(m.group(1)) > 0) else ("ok" if m else f"other: {err[-200:]}")


def fault_incomplete_rerun(r: Runner) -> str:
    r.demval("run", "impact-head-on", "--out", "rerun", "--quiet", "--set", "run.steps=20")
    path = r.work / "rerun" / "impact-head-on" / "ref.h5"
    before = digest(path)
    r.demval("run", "impact-head-on", "--out", "rerun", "--quiet", "--set", "run.steps=5000000", "--set", "run.timeout_s=0.3")
    return "ok" if digest(path) == before else "lost"


def fault_killed_yade(r: Runner) -> str:
    r.demval("run", "impact-head-on", "--engine", "yade", "--out", "kill", "--quiet", "--set", "run.steps=20")
    path = r.work / "kill" / "impact-head-on" / "yade.h5"
    before = digest(path)
    t0 = time.time()
    proc = r.start("run", "impact-head-on", "--engine", "yade", "--out", "kill", "--quiet", "--set", "run.steps=5000000")
    log = path.parent / "yade" / "yade.log"
    while time.time() - t0 < 120 and not (_children(proc.pid) and log.stat().st_mtime >= t0
                                          and "DEMVAL-PROGRESS" in log.read_text(errors="replace")):
        time.sleep(0.1)
    for pid in _children(proc.pid):
        os.kill(pid, signal.SIGKILL)
    proc.communicate(timeout=120)
    return "ok" if path.exists() and digest(path) == before else "lost"


CACHE = """
import h5py, json
from pathlib import Path
from validation.runner import Task, execute
task = Task("impact-head-on", ("run.steps=20",), 0, "ref", {root!r})
first = execute(task)
{damage}
again = execute(task)
try:
    from demval.results import read_results
    status = read_results(again.path).status
except Exception as exc:
    status = type(exc).__name__
print(json.dumps([again.cached, status]))
"""


def fault_report_cache(r: Runner, damage: str) -> str:
    code = {"failed": "f = h5py.File(first.path, 'r+'); f.attrs['status'] = 'failed'; f.close()",
            "truncated": "d = Path(first.path).read_bytes(); Path(first.path).write_bytes(d[: len(d) // 2])"}[damage]
    cached, status = json.loads(r.python(CACHE.format(root=str(r.work / f"cache-{damage}"), damage=code)))
    return "lost" if cached or status != "ok" else "ok"


def fault_two_sweeps(r: Runner) -> str:
    argv = ["sweep", "impact-head-on", "--grid", "dt_factor=0.02,0.04", "--set", "run.steps=3000", "--out", "twice",
            "--workers", "1", "--quiet"]
    procs = [r.start(*argv) for _ in range(2)]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    executed = sum(int(m.group(1)) - int(m.group(2)) for o in outs for m in [re.search(r"(\d+) runs \((\d+) reused", o)] if m)
    return "ok" if executed == 2 else f"lost ({executed} runs for 2 points)"


def fault_two_yade_runs(r: Runner) -> str:
    argv = ["run", "impact-head-on", "--engine", "yade", "--out", "shared", "--quiet", "--set", "run.steps=40000"]
    procs = [r.start(*argv)]
    time.sleep(3.0)
    procs.append(r.start(*argv))
    rcs = []
    for p in procs:
        p.communicate(timeout=300)
        rcs.append(p.returncode)
    return "ok" if rcs[1] == 2 else f"lost (both ran: exit codes {rcs}, one log)"


def fault_open_corner(r: Runner) -> str:
    """A sphere bouncing out of a floor + side wall corner: both engines must end ok."""
    case = r.work / "corner.toml"
    case.write_text(CORNER)
    engine = "both" if HAVE_YADE else "ref"
    rc, out, err = r.demval("run", case, "--engine", engine, "--out", "corner", "--quiet", timeout=180)
    return "ok" if rc == 0 else f"valid run stopped: {err.strip().splitlines()[-1][:120] if err.strip() else rc}"


CORNER = """name = "open-corner"
kind = "dynamics"
[materials.m]
young = 1e7
stiffness_ratio = 0.25
friction_deg = 30.0
density = 2500.0
[[bodies]]
shape = "sphere"
center = [0.0, 0.015, 0.0]
radius = 0.01
velocity = [4.0, -1.0, 0.0]
material = "m"
[[bodies]]
shape = "box"
center = [0.0, -0.005, 0.0]
half_size = [0.1, 0.005, 0.1]
material = "m"
fixed = true
[[bodies]]
shape = "box"
center = [-0.105, 0.1, 0.0]
half_size = [0.005, 0.1, 0.1]
material = "m"
fixed = true
[numerics]
dt = 2e-5
gravity = [0.0, -9.81, 0.0]
[run]
steps = 3000
record_every = 100
"""


def run_faults(r: Runner, only=None) -> list[dict]:
    faults = [("stale sweep after a case edit", fault_stale_sweep), ("refdem rerun that times out", fault_incomplete_rerun),
              ("report cache: a failed file", lambda r: fault_report_cache(r, "failed")),
              ("report cache: a truncated file", lambda r: fault_report_cache(r, "truncated")),
              ("two identical sweeps at once", fault_two_sweeps), ("open corner, sphere flies out", fault_open_corner)]
    if HAVE_YADE:
        faults += [("yade child killed on a rerun", fault_killed_yade), ("two yade runs into one --out", fault_two_yade_runs)]
    rows = []
    for label, fn in faults:
        if only and only not in label:
            continue
        try:
            outcome = fn(r)
        except Exception as exc:  # the harness itself: reported, not fatal
            outcome = f"other: {type(exc).__name__}: {str(exc)[-200:]}"
        rows.append(dict(family="fault", label=label, outcome=outcome))
        print(f"{outcome.split()[0]:9s} fault: {label:40s} {outcome}", flush=True)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, default=TREE, help="the demval tree to test (default: this checkout)")
    p.add_argument("--out", type=Path, default=Path("out/hostile"), help="work folder (emptied first)")
    p.add_argument("--only", help="only the input families and faults whose name contains this")
    p.add_argument("--no-faults", action="store_true")
    p.add_argument("--no-inputs", action="store_true")
    args = p.parse_args(argv)
    work = args.out.resolve()
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    r = Runner(args.tree.resolve(), work)
    rows = [] if args.no_inputs else run_inputs(r, args.only)
    counts = {k: sum(row["outcome"] == k for row in rows) for k in ("clear", "ran", "traceback", "silent", "hang", "other")}
    faults = [] if args.no_faults else run_faults(r, args.only)
    lost = sum(not f["outcome"].startswith("ok") for f in faults)
    summary = dict(inputs=len(rows), **counts, faults=len(faults), faults_lost_or_wrong=lost)
    print(json.dumps(summary))
    (work / "hostile.json").write_text(json.dumps(dict(summary=summary, inputs=rows, faults=faults), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
