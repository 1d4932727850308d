"""Per-step cost of small scenes on refdem beside ``yade -j1`` (``demval bench --small``).

The runs users make most are small: a sphere on a slope, a few hundred grains. There a step's
cost is mostly fixed (Python calls, NumPy dispatch per array operation), not per contact. This
series measures it on generated ``dynamics`` cases, N spheres of radius :data:`RADIUS` on a
simple cubic lattice at a spacing of ``2 R (1 - OVERLAP)`` (every lattice neighbour a contact from
the first step), released under gravity, in the scenes of :data:`SCENES`:

* ``free``: the spheres alone (sphere–sphere contacts only);
* ``walls``: on a fixed floor box with the identity orientation;
* ``rotated``: on a floor tilted by :data:`TILT_DEG` about y (a rotated box);
* ``moment``: on the flat floor, the grains with a rolling block (the cohesion-moment law,
  total form, YADE ``CohFrictMat``);
* ``blocked``: on the flat floor, every sphere with ``blocked_dofs = "yXZ"`` (a 2D scene).

For each scene and N in :data:`SMALL_SIZES` both engines run the same resolved case in a process
of their own, ``warmup`` steps first (Numba's compilation, YADE's first collider pass) and then
``steps`` timed steps (the step loop alone, as :mod:`bench.refdem_steps` and :mod:`bench.yade_steps`
time it). Reported: µs per step (CPU time of the loop), refdem / YADE, and the fixed cost per step:
the intercept a of the line ``t_step = a + b N`` through the smallest and the largest size of a
scene (a least-squares line over all sizes is pulled by the largest one, whose cost is mostly per
contact, to a negative intercept for YADE).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.cases import REPO, child_env
from demval.case import load_case
from demval.resolve import resolve
from refdem.run import make_simulation
from yadebridge.bridge import job_from_resolved
from yadebridge.job import write_job
from yadebridge.process import find_yade

#: sphere counts of the series
SMALL_SIZES = (1, 10, 100, 1000)
#: the scenes of the series (see the module docstring)
SCENES = ("free", "walls", "rotated", "moment", "blocked")
RADIUS = 0.01
#: relative overlap of lattice neighbours (the floor overlap R OVERLAP: about the static m g / kn)
OVERLAP = 1e-4
#: tilt of the ``rotated`` floor [deg]
TILT_DEG = 10.0
#: timed steps per run by default
SMALL_STEPS = 1000


def _vec(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def lattice(n: int) -> np.ndarray:
    """The first ``n`` nodes of a k x k x k cubic lattice (k = ceil(n^(1/3))), spacing 2R(1 - OVERLAP),
    lowest layer at z = 0."""
    k = max(1, math.ceil(round(n ** (1.0 / 3.0), 9)))
    step = 2.0 * RADIUS * (1.0 - OVERLAP)
    idx = np.array([(i, j, m) for m in range(k) for j in range(k) for i in range(k)][:n], float)
    return (idx - np.array([(k - 1) / 2.0, (k - 1) / 2.0, 0.0])) * step


def case_text(scene: str, n: int) -> str:
    """The TOML of the ``scene`` case with ``n`` spheres (every value a number of this module)."""
    if scene not in SCENES:
        raise ValueError(f"small scene {scene!r}: allowed {', '.join(SCENES)}")
    if n < 1:
        raise ValueError(f"small scene: sizes must be >= 1 sphere, got {n}")
    lines = [f'name = "small-{scene}-{n}"', 'description = "bench scene"', 'kind = "dynamics"', "",
             "[materials.grain]", "young = 1e7", "stiffness_ratio = 0.25", "friction_deg = 20.0", "density = 2500.0", ""]
    if scene == "moment":
        lines += ["[materials.grain.rolling]", "alpha_kr = 1.0", "eta_roll = 0.1", 'form = "total"', ""]
    pos = lattice(n)
    tilt = math.radians(TILT_DEG) if scene == "rotated" else 0.0
    top = -RADIUS * (1.0 - OVERLAP)  # the lowest layer overlaps the floor as its neighbours do
    thick = RADIUS
    floor = np.array([0.0, 0.0, top - thick])
    if tilt:  # the lattice turned with the floor about y, around the floor's centre
        c, s = math.cos(tilt), math.sin(tilt)
        d = pos - floor
        pos = floor + np.stack((c * d[:, 0] + s * d[:, 2], d[:, 1], -s * d[:, 0] + c * d[:, 2]), axis=1)
    blocked = 'blocked_dofs = "yXZ"' if scene == "blocked" else ""
    for p in pos:
        lines += ["[[bodies]]", 'shape = "sphere"', f"center = {_vec(p)}", f"radius = {RADIUS!r}", 'material = "grain"']
        lines += [blocked, ""] if blocked else [""]
    if scene != "free":
        side = float(np.ptp(lattice(n)[:, 0])) + 4.0 * RADIUS
        ori = (math.cos(tilt / 2.0), 0.0, math.sin(tilt / 2.0), 0.0)  # quaternion (w, x, y, z) of the tilt
        lines += ["[[bodies]]", 'shape = "box"', f"center = {_vec(floor)}",
                  f"half_size = {_vec((side, side, thick))}", f"orientation = {_vec(ori)}", 'material = "grain"',
                  "fixed = true", ""]
    lines += ["[numerics]", "dt_factor = 0.3", "damping = 0.0", "gravity = [0.0, 0.0, -9.81]", "",
              "[run]", "steps = 1", "allow_initial_overlap = true", ""]
    return "\n".join(lines)


def write_case(scene: str, n: int, work: Path) -> Path:
    path = Path(work) / f"small-{scene}-{n}.toml"
    path.write_text(case_text(scene, n))
    return path


def resolved_case(path):
    return resolve(load_case(path))


def measure_refdem(path, steps: int, warmup: int) -> dict:
    """Time ``steps`` steps (after ``warmup``) of the case at ``path`` on refdem, in this process."""
    from refdem.compiled import use_compiled

    sim = make_simulation(resolved_case(path))
    sim.run(warmup)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    sim.run(steps)
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    contacts = int(sum(int(t.real.sum()) for t in sim.scene.contacts.values()))
    return {"engine": "refdem", "steps": steps, "warmup": warmup, "wall_s": wall, "cpu_s": cpu,
            "kernels": "compiled" if use_compiled() else "numpy", "contacts_end": contacts}


def run_refdem(path: Path, steps: int, warmup: int, out: Path, timeout_s: float) -> dict:
    subprocess.run([sys.executable, "-m", "bench.small_scenes", str(path), str(steps), str(warmup), str(out)],
                   check=True, env=child_env(), timeout=timeout_s, cwd=REPO, stdin=subprocess.DEVNULL)
    return json.loads(out.read_text())


def run_yade(path: Path, steps: int, warmup: int, work: Path, timeout_s: float) -> dict:
    stem = path.stem
    job = write_job(job_from_resolved(resolved_case(path), work), work / f"job-{stem}.json")
    out, log = work / f"yade-{stem}.json", work / f"yade-{stem}.log"
    with open(log, "w", encoding="utf-8") as fh:
        subprocess.run([find_yade(), "-j1", "-x", "-n", str(REPO / "bench" / "yade_steps.py"), str(job), str(steps),
                        str(out), str(warmup)], check=True, env=child_env(), timeout=timeout_s, cwd=work,
                       stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    return json.loads(out.read_text())


def fixed_cost(ns, us) -> float:
    """Intercept a [µs] of the line ``us = a + b n`` through the smallest and the largest n; NaN with
    fewer than two sizes."""
    ns, us = np.asarray(ns, float), np.asarray(us, float)
    if len(set(ns.tolist())) < 2:
        return float("nan")
    lo, hi = int(np.argmin(ns)), int(np.argmax(ns))
    slope = (us[hi] - us[lo]) / (ns[hi] - ns[lo])
    return float(us[lo] - slope * ns[lo])


def run_small(work: Path, sizes=SMALL_SIZES, scenes=SCENES, steps: int = SMALL_STEPS, warmup: int = 50,
              engines=("refdem", "yade"), timeout_s: float = 1800.0, progress: bool = True) -> dict:
    """Run the series; rows (scene, n, engine, µs/step) and per scene and engine the fixed cost."""
    work = Path(work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for scene in scenes:
        for n in sizes:
            path = write_case(scene, n, work)
            for engine in engines:
                if progress:
                    print(f"bench: small scene {scene}, N = {n}: {steps} steps on {engine}", flush=True)
                raw = (run_refdem(path, steps, warmup, work / f"refdem-{path.stem}.json", timeout_s)
                       if engine == "refdem" else run_yade(path, steps, warmup, work, timeout_s))
                rows.append(dict(raw, scene=scene, n=n, engine=engine, us_per_step=1e6 * raw["cpu_s"] / steps,
                                 wall_us_per_step=1e6 * raw["wall_s"] / steps))
    fixed = {scene: {e: fixed_cost([r["n"] for r in rows if r["scene"] == scene and r["engine"] == e],
                                   [r["us_per_step"] for r in rows if r["scene"] == scene and r["engine"] == e])
                     for e in engines} for scene in scenes}
    return {"sizes": list(sizes), "scenes": list(scenes), "steps": steps, "warmup": warmup, "rows": rows,
            "fixed_us": fixed}


def small_ratio(rows, scene: str, n: int) -> float:
    """refdem / YADE µs per step of one scene and size (> 1: refdem is slower); NaN if one is missing."""
    by = {(r["engine"], r["scene"], r["n"]): r["us_per_step"] for r in rows}
    if ("refdem", scene, n) not in by or ("yade", scene, n) not in by:
        return float("nan")
    return by[("refdem", scene, n)] / by[("yade", scene, n)]


def markdown(small: dict) -> list[str]:
    """The small-scene section of ``bench.md``."""
    rows, sizes = small["rows"], small["sizes"]
    lines = ["## Small scenes: per-step cost (`demval bench --small`)", "",
             f"{small['steps']} timed steps after {small['warmup']} (CPU time of the step loop, µs per step; "
             "refdem / YADE > 1: refdem is slower). Fixed cost: intercept a of t = a + b N through the "
             "smallest and the largest N.", "",
             "| scene | " + " | ".join(f"N = {n} refdem / YADE µs (ratio)" for n in sizes)
             + " | fixed µs refdem / YADE |", "|---|" + "---:|" * (len(sizes) + 1)]
    by = {(r["engine"], r["scene"], r["n"]): r["us_per_step"] for r in rows}
    for scene in small["scenes"]:
        cells = []
        for n in sizes:
            ref, yade = by.get(("refdem", scene, n), math.nan), by.get(("yade", scene, n), math.nan)
            cells.append(f"{ref:.0f} / {yade:.0f} ({small_ratio(rows, scene, n):.2f})")
        f = small["fixed_us"][scene]
        cells.append(f"{f.get('refdem', math.nan):.0f} / {f.get('yade', math.nan):.0f}")
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    return lines + [""]


def main(argv) -> int:
    path, steps, warmup, out = argv[1], int(argv[2]), int(argv[3]), argv[4]
    with open(out, "w", encoding="utf-8") as fh:
        json.dump(measure_refdem(path, steps, warmup), fh)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
