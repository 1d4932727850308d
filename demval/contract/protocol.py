"""The laboratory protocol's servo settings, defaults and bounds in one place.

A stage of a triaxial or biaxial test drives its walls (or grows its spheres) with YADE's
TriaxialStressController (TSC); :class:`ServoSettings` holds the TSC keys of one stage with TSC's
defaults, and :data:`MULTIPLIER_RANGE` the range of its growth factors. The case schema
(demval.case.laboratory), the lab dict emitter (demval.lab) and refdem's parser
(refdem.lab.protocol) take them from here; the YADE runner's copies are checked against them
(tests/test_layering.py).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

#: ``1 < max_multiplier <= 1.1`` (and the same for ``final_max_multiplier``): the radius factor of
#: one growth step (TSC ``maxMultiplier``, ``finalMaxMultiplier``)
MULTIPLIER_RANGE = (1, 1.1)


@dataclass(frozen=True)
class ServoSettings:
    """The TSC keys of one stage (lab dict keys; TSC's names in brackets), with TSC's defaults.

    max_vel : wall speed limit per step [m/s], scaled per axis by 3 L_i/(w+h+d) (``max_vel``)
    stress_damping : (``stressDamping``), in [0, 1)
    strain_damping : strain-rate walls approach their speed like strain_damping^n (``strainDamping``), in [0, 1)
    max_multiplier : largest radius factor per growth step (``maxMultiplier``), in :data:`MULTIPLIER_RANGE`
    final_max_multiplier : the factor once the mean stress has reached the goal (``finalMaxMultiplier``),
        at most ``max_multiplier``
    """

    max_vel: float = 1.0
    stress_damping: float = 0.25
    strain_damping: float = 0.99
    max_multiplier: float = 1.001
    final_max_multiplier: float = 1.00001

    def to_json(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d: dict) -> "ServoSettings":
        """From the keys of a stage (a dict or a schema object); missing ones take the defaults."""
        get = d.get if isinstance(d, dict) else lambda k, default: getattr(d, k, default)
        return cls(**{f.name: float(get(f.name, f.default)) for f in fields(cls)})


#: TSC's defaults
SERVO_DEFAULTS = ServoSettings()
