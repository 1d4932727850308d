"""Job builders and run helpers shared by the YADE bridge tests."""

import copy
import shutil

import numpy as np
import pytest

from yadebridge.job import write_job
from yadebridge.process import run_yade_job

HAVE_YADE = shutil.which("yade") is not None
#: apply to tests that run the real yade binary
needs_yade = [pytest.mark.yade,
              pytest.mark.skipif(not HAVE_YADE, reason="the 'yade' executable is not on PATH "
                                 "(apt-get install -y yade)")]


def material(name="glass", young=4.8e10, stiffness_ratio=0.25, friction_deg=0.0, density=2500.0):
    return {"name": name, "young": young, "stiffness_ratio": stiffness_ratio,
            "friction_deg": friction_deg, "density": density}


def sphere(center, radius, velocity=(0, 0, 0), angular_velocity=(0, 0, 0), material=0,
           blocked_dofs="", orientation=(1, 0, 0, 0)):
    return {"shape": "sphere", "center": list(center), "radius": radius,
            "orientation": list(orientation), "velocity": list(velocity),
            "angular_velocity": list(angular_velocity), "material": material,
            "blocked_dofs": blocked_dofs}


def box(center, half_size, velocity=(0, 0, 0), material=0, blocked_dofs="xyzXYZ",
        orientation=(1, 0, 0, 0)):
    return {"shape": "box", "center": list(center), "half_size": list(half_size),
            "orientation": list(orientation), "velocity": list(velocity),
            "angular_velocity": [0, 0, 0], "material": material, "blocked_dofs": blocked_dofs}


def make_job(output_dir, materials, bodies, *, dt, steps=None, duration=None, damping=0.0,
             gravity=(0, 0, 0), record_every=1, record_bodies=True, case_name="test",
             timestepper="fixed", check_every=100, max_overlap_fraction=0.5,
             energy_growth_factor=1000.0, flush_every_s=2.0):
    return {
        "format": "demval-yade-job/1", "case_name": case_name,
        "materials": copy.deepcopy(materials), "bodies": copy.deepcopy(bodies), "contacts": [],
        "numerics": {"dt": dt, "timestepper": timestepper, "gsts_safety": 0.8,
                     "damping": damping, "damp_gravity": True, "gravity": list(gravity),
                     "verlet_dist": -0.5},
        "run": {"steps": steps, "duration": duration, "record_every": record_every,
                "record_bodies": record_bodies, "flush_every_s": flush_every_s,
                "monitors": {"check_every": check_every,
                             "max_overlap_fraction": max_overlap_fraction,
                             "energy_growth_factor": energy_growth_factor}},
        "output_dir": str(output_dir),
    }


def head_on_job(output_dir, steps=2000, v=1.0, **kw):
    """Two glass spheres R = 1 cm approaching at ±v along x, 0.1 µm apart; no friction."""
    r = 0.01
    bodies = [sphere((0, 0, 0), r, velocity=(v, 0, 0)),
              sphere((2 * r + 1e-7, 0, 0), r, velocity=(-v, 0, 0))]
    return make_job(output_dir, [material()], bodies, dt=1e-8, steps=steps, **kw)


def sliding_job(output_dir, steps=3000, damping=0.2, friction_deg=30.0, **kw):
    """Body 1 slides at 1 m/s on the fixed box 0 under gravity, starting at its static overlap;
    body 2 falls freely far from both."""
    young, r, rho, g = 1e8, 0.01, 2500.0, 9.81
    m = rho * 4.0 / 3.0 * np.pi * r ** 3
    un0 = m * g / (young * r)                      # kn = E R for equal materials (facts §2.1)
    bodies = [box((0, 0, -0.01), (1.0, 1.0, 0.01)),
              sphere((0, 0, r - un0), r, velocity=(1.0, 0, 0)),
              sphere((0.5, 0.5, 0.5), r)]
    mats = [material("grit", young=young, stiffness_ratio=0.3, friction_deg=friction_deg,
                     density=rho)]
    return make_job(output_dir, mats, bodies, dt=1e-6, steps=steps, damping=damping,
                    gravity=(0, 0, -g), **kw)


def run_job(job, tmp_path, name="job", timeout_s=120, **kw):
    """Write ``job`` into tmp_path/name/job.json (output_dir is rewritten) and run it."""
    d = tmp_path / name
    d.mkdir(parents=True, exist_ok=True)
    job = dict(job, output_dir=str(d))
    path = write_job(job, d / "job.json")
    return run_yade_job(path, d, timeout_s=timeout_s, progress=False, **kw)
