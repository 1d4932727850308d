"""The simple-shear box of kind ``shear``: plates, the initial cloud, the lab dict of its stages.

Geometry of YADE's ``SimpleShear`` preprocessor (preprocessing/dem/SimpleShear.cpp) around the
inner box [0, L] x [0, H] x [0, W] (length, height, width; t the plate thickness), body ids in
the laboratory order::

    id  plate   centre                    half size
    0   left    (-t/2,    H/2, W/2)       (t/2, 5 (H/2 + t), W/2)     lateral, tilts
    1   right   (L + t/2, H/2, W/2)       (t/2, 5 (H/2 + t), W/2)     lateral, tilts
    2   bottom  (L/2, -t/2,    W/2)       (L/2, t/2, W/2)             plate_material
    3   top     (L/2, H + t/2, W/2)       (L/2, t/2, W/2)             plate_material, driven
    4   back    (L/2, H/2, -t/2)          (2.5 L/2, H/2 + t, t/2)
    5   front   (L/2, H/2, W + t/2)       (2.5 L/2, H/2 + t, t/2)

The lateral plates' centres are at mid-height, as the tilt law of the KinemSimpleShearBox engines
assumes (yade-formulas §7.4); the engines keep them there (they move by half the top plate's step).
"""
from __future__ import annotations

import numpy as np

from demval.contract.bodies import BodyState
from demval.contract.fields import WALL_NAMES  # noqa: F401
from demval.contract.protocol import SHEAR_STOP_KEYS, ShearServoSettings
from demval.resolve import material_table
from demval.sample import SampleError, draw_radii, field_of, random_cloud, sample_of

#: solid fraction of the initial cloud above which random insertion is hopeless (3D)
MAX_CLOUD_FRACTION = 0.3


def shear_box_plates(size, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres (6,3) and half sizes (6,3) of the plates around [0,L]x[0,H]x[0,W] (module table)."""
    length, height, width = map(float, size)
    t = float(thickness)
    lateral = (t / 2, 5.0 * (height / 2 + t), width / 2)
    plate = (length / 2, t / 2, width / 2)
    closing = (2.5 * length / 2, height / 2 + t, t / 2)
    centres = np.array([
        (-t / 2, height / 2, width / 2), (length + t / 2, height / 2, width / 2),
        (length / 2, -t / 2, width / 2), (length / 2, height + t / 2, width / 2),
        (length / 2, height / 2, -t / 2), (length / 2, height / 2, width + t / 2)])
    halves = np.array([lateral, lateral, plate, plate, closing, closing])
    return centres, halves


def shear_initial_state(case) -> BodyState:
    """Plates (ids 0-5) and a random cloud of spheres in the initial box (arrays of
    :mod:`demval.resolve`)."""
    sample = sample_of(case)
    rng = np.random.default_rng(case.seed)
    box = np.array(list(map(float, field_of(sample, "box"))))
    radii = draw_radii(sample, rng)
    fraction = float(np.sum(4.0 / 3.0 * np.pi * radii**3) / np.prod(box))
    if fraction > MAX_CLOUD_FRACTION:
        raise SampleError(
            f"{case.source or case.name}: sample.box {box.tolist()} is too small for {len(radii)} "
            f"spheres: solid fraction {fraction:.3f} > {MAX_CLOUD_FRACTION} (enlarge sample.box "
            "(its height) or reduce sample.count / sample.radius)")
    pos = random_cloud(radii, box, rng)
    materials = material_table(case)
    index = {name: i for i, name in enumerate(materials.names)}
    sphere = index[field_of(sample, "material")]
    plate = index[field_of(sample, "plate_material") or field_of(sample, "material")]
    wall = index[field_of(sample, "wall_material") or field_of(sample, "material")]
    centres, halves = shear_box_plates(box, float(field_of(sample, "wall_thickness", 0.001)))
    return BodyState.boxes_then_spheres(centres, halves, [wall, wall, plate, plate, wall, wall], pos, radii, sphere)


def shear_stage_dict(stage) -> dict:
    """One stage of the lab dict (the JSON-able form both engines read)."""
    stop = field_of(stage, "stop")
    out = {
        "name": field_of(stage, "name"),
        "control": field_of(stage, "control"),
        "normal_stress": field_of(stage, "normal_stress"),
        "speed": field_of(stage, "speed"),
        "shear_speed": field_of(stage, "shear_speed"),
        **ShearServoSettings.from_json(stage).to_json(),
        "record_every": int(field_of(stage, "record_every", 100)),
        "stop": {k: field_of(stop, k) for k in SHEAR_STOP_KEYS},
    }
    phi = field_of(stage, "friction_deg")
    if phi is not None:
        out["friction_deg"] = float(phi)
    factor = field_of(stage, "dt_factor")  # a frictionless preparation stage's time-step factor (refdem only)
    if factor is not None:
        out["dt_factor"] = float(factor)
    return out


def shear_lab_dict(case, stages) -> dict:
    """The lab dict of a shear case: ``kind``, plate ids, thickness, stages."""
    return {
        "kind": "shear",
        "walls": {name: i for i, name in enumerate(WALL_NAMES)},
        "thickness": float(field_of(sample_of(case), "wall_thickness", 0.001)),
        "stages": [shear_stage_dict(s) for s in stages],
    }
