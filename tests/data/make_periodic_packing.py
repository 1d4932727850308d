"""Write tests/data/periodic_packing_64.json: 64 spheres compacted in a periodic cell by refdem.

    .venv/bin/python tests/data/make_periodic_packing.py

Random sequential addition of 64 spheres (radii uniform in [0.04, 0.06] m, seed 18) in a cubic
cell at solid fraction 0.25, then isotropic compaction with the PeriTriaxController to -50 kPa
(damping 0.4) until the controller is done. The state written (positions, velocities, radii, the
cell) is the start of the cross-engine windows of tests/periodic/test_crossengine.py;
deterministic (same seed, same file).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "periodic"))

from jobs import build_refdem  # noqa: E402

N, SEED, FRACTION = 64, 18, 0.25
MATERIAL = dict(young=1e8, ks_ratio=0.3, friction_rad=0.5, density=2600.0)


def random_addition(rng, radius, side):
    pos = []
    for r in radius:
        for _ in range(100_000):
            x = rng.uniform(0.0, side, 3)
            if all(np.linalg.norm((x - p) - side * np.round((x - p) / side)) > r + q for p, q in zip(pos, radius)):
                pos.append(x)
                break
        else:
            raise RuntimeError("random addition failed: lower FRACTION")
    return np.array(pos)


def main():
    rng = np.random.default_rng(SEED)
    radius = rng.uniform(0.04, 0.06, N)
    side = float((np.sum(4.0 / 3.0 * np.pi * radius**3) / FRACTION) ** (1.0 / 3.0))
    pos = random_addition(rng, radius, side)
    dt = 0.3 * float(np.min(radius / np.sqrt(MATERIAL["young"] / MATERIAL["density"])))
    job = dict(spheres=dict(pos=pos.tolist(), radius=radius.tolist()), material=MATERIAL,
               cell=dict(hsize=np.diag([side] * 3).tolist()), dt=dt, damping=0.4,
               controller=dict(goal=[-5e4] * 3, stress_mask=7, max_strain_rate=[0.5] * 3, max_unbalanced=1e-2,
                               abs_stress_tol=5e2, rel_stress_tol=1e-2, glob_update=5), phases=[])
    run = build_refdem(job)
    run.run(200_000, stop_when_done=True)
    scene, ctrl = run.scene, run.controller
    if not ctrl.done:
        raise RuntimeError("compaction did not finish")
    from refdem.periodic import cell_stress, porosity

    out = dict(spheres=dict(pos=scene.bodies.pos.tolist(), vel=scene.bodies.vel.tolist(),
                            angvel=scene.bodies.angvel.tolist(), radius=radius.tolist()),
               material=MATERIAL, cell=dict(hsize=scene.cell.hsize.tolist()), dt=dt,
               made_by=f"tests/data/make_periodic_packing.py: {scene.step} steps, porosity {porosity(scene):.4f}, "
                       f"stress diag {np.diag(cell_stress(scene)).round(1).tolist()} Pa")
    (HERE / "periodic_packing_64.json").write_text(json.dumps(out, indent=1))
    print(out["made_by"])


if __name__ == "__main__":
    main()
