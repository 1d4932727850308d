"""Case files: schema, loading, validation.

A case is a TOML file (``cases/<name>.toml``; every key is documented in ``docs/cases.md``)
read into frozen dataclasses::

    from demval.case import load_case
    case = load_case("impact-head-on", overrides=["numerics.damping=0.3"])
    case.bodies[0].radius, case.numerics.dt, case.sha256()

    lab = load_case("triaxial-small", overrides=["stages[1].stop.axial_strain=0.02"])
    lab.sample.count, lab.stages[1].y.kind, lab.stages[1].control

Bad input raises one :class:`CaseError` naming the file, the key path and what is allowed.
"""

from .errors import CaseError
from .kinds import Kind, get_kind, kind_names, register_kind
from .laboratory import AxisControl, Sample, Stage, StopRule
from .shear import ShearSample, ShearStage, ShearStop
from .loader import find_case, list_bundled_cases, load_case
from .model import Body, Case, Material, Monitors, Numerics, RunSettings
from .overlap import closest_point_on_box
from .quaternion import quaternion_to_matrix

__all__ = [
    "load_case", "Case", "Material", "Body", "Numerics", "RunSettings", "Monitors", "CaseError",
    "find_case", "list_bundled_cases", "closest_point_on_box", "quaternion_to_matrix",
    "Kind", "register_kind", "get_kind", "kind_names",
    "Sample", "AxisControl", "Stage", "StopRule", "ShearSample", "ShearStage", "ShearStop",
]
