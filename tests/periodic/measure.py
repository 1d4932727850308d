"""Print what the periodic checks measure (the figures of docs/periodic.md §7).

    .venv/bin/python tests/periodic/measure.py [--no-yade]

The lattice errors on refdem (and YADE), refdem against YADE on the lattices and on the windows
of the 64-sphere packing, and the errors each planted periodic bug gives.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import refdem  # noqa: F401,E402 - before tests/ is on the path, whose tests/refdem folder would shadow it

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent)]

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import test_crossengine as windows  # noqa: E402
from jobs import lattice_job, run_refdem, run_yade  # noqa: E402
from planted import plant  # noqa: E402
from test_lattice import SCENES, lattice_errors  # noqa: E402


def show(label, errors):
    print(f"{label}: " + ", ".join(f"{k} {v:.2g}" for k, v in errors.items()))


def main(with_yade: bool) -> None:
    work = Path(tempfile.mkdtemp(prefix="periodic-measure-"))
    for name in SCENES:
        show(f"refdem {name} vs closed form", lattice_errors(name))
    for bug, name in [("periodic_no_shift_velocity", "fcc_shear"), ("periodic_no_homo_deform", "fcc_uniaxial"),
                      ("periodic_no_homo_deform", "simple_cubic_uniaxial"),
                      ("periodic_solid_volume", "simple_cubic_uniaxial"), ("periodic_solid_volume", "fcc_uniaxial")]:
        patch = pytest.MonkeyPatch()
        plant(patch, bug)
        show(f"planted {bug}, {name}", lattice_errors(name))
        patch.undo()
    if not with_yade:
        return
    for name in SCENES:
        kept = {}

        def yade(job, name=name):
            kept["r"] = run_yade(job, work / name)
            return kept["r"]

        show(f"yade {name} vs closed form", lattice_errors(name, run=yade))
        (ref,), (yad,) = run_refdem(lattice_job(*SCENES[name])), kept["r"]
        force = np.abs(yad["contacts"]["normal_force"]).max()
        show(f"refdem vs yade {name}", dict(
            stress=np.abs(ref["stress"] - yad["stress"]).max() / np.abs(yad["stress"]).max(),
            normal_force=np.abs(ref["contacts"]["normal_force"] - yad["contacts"]["normal_force"]).max() / force,
            shear_force=np.abs(ref["contacts"]["shear_force"] - yad["contacts"]["shear_force"]).max() / force))
    shear = np.zeros((3, 3))
    shear[0, 1] = 0.3
    job = windows.packing_job([dict(steps=200, vel_grad=np.diag([-0.2, 0.1, 0.1]).tolist(), record_every=20),
                               dict(steps=200, vel_grad=shear.tolist(), record_every=20)])
    show("window diagonal then shear, refdem vs yade", windows.window_errors(job, work / "window"))
    controller = dict(goal=[-8e4, -2e-3, -2e-3], stress_mask=1, max_strain_rate=[0.5, 0.5, 0.5],
                      max_unbalanced=1e-2, abs_stress_tol=5e2, rel_stress_tol=1e-2, glob_update=5)
    job = windows.packing_job([dict(steps=300, vel_grad=None, record_every=10)], controller=controller)
    show("window PeriTriaxController, refdem vs yade", windows.window_errors(job, work / "controller"))
    shear[2, 2] = -0.1
    for mode in (1, 0):
        job = windows.packing_job([dict(steps=100, vel_grad=shear.tolist(), record_every=20)], homo_deform=mode)
        show(f"window homoDeform={mode}, refdem vs yade", windows.window_errors(job, work / f"homo{mode}"))


if __name__ == "__main__":
    main(with_yade="--no-yade" not in sys.argv[1:])
