"""The laboratory protocol's key tables, servo settings, defaults and bounds in one place.

A stage of a triaxial or biaxial test drives its walls (or grows its spheres) with YADE's
TriaxialStressController (TSC); :class:`ServoSettings` holds the TSC keys of one stage with TSC's
defaults, and :data:`MULTIPLIER_RANGE` the range of its growth factors. The case schema
(demval.case.laboratory), the lab dict emitter (demval.lab) and refdem's parser
(refdem.lab.protocol) take them from here; the shear box's stage keys, stop rules and servo
(:class:`ShearServoSettings`) are here too, for demval.case.shear, demval.shearbox and
refdem.lab.shear. The YADE runner's copies are checked against them
(tests/test_contract_tables.py).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

#: ``1 < max_multiplier <= 1.1`` (and the same for ``final_max_multiplier``): the radius factor of
#: one growth step (TSC ``maxMultiplier``, ``finalMaxMultiplier``)
MULTIPLIER_RANGE = (1, 1.1)


class _StageNumbers:
    """The float keys of a stage as a frozen dataclass: to and from the lab dict."""

    def to_json(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d):
        """From the keys of a stage (a dict or a schema object); missing ones take the defaults."""
        get = d.get if isinstance(d, dict) else lambda k, default: getattr(d, k, default)
        return cls(**{f.name: float(get(f.name, f.default)) for f in fields(cls)})


@dataclass(frozen=True)
class ServoSettings(_StageNumbers):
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


#: TSC's defaults
SERVO_DEFAULTS = ServoSettings()


# --- stop rules ----------------------------------------------------------------------------------------
#: ``stop.max_steps`` when a stage does not give it; it always applies
DEFAULT_MAX_STEPS = 1_000_000
#: the stop-rule keys of a triaxial or biaxial stage (``unbalanced`` goes with ``stress_tolerance``)
LAB_STOP_KEYS = ("max_steps", "steps", "axial_strain", "unbalanced", "stress_tolerance")
#: the stop-rule keys of a shear-box stage
SHEAR_STOP_KEYS = ("max_steps", "steps", "shear_strain", "unbalanced", "stress_tolerance")
#: the stop rules (besides ``max_steps``) each shear-box control allows
SHEAR_STOP_RULES = {"compression": ("steps", "unbalanced"), "cnl": ("steps", "shear_strain"),
                    "cnd": ("steps", "shear_strain")}


# --- the shear box's stages ----------------------------------------------------------------------------
#: the keys of a shear-box stage of the lab dict (the case's stage has ``prepare`` besides)
SHEAR_STAGE_KEYS = ("name", "control", "normal_stress", "speed", "shear_speed", "max_vel", "wall_damping",
                    "friction_deg", "record_every", "stop")
#: stage keys of the preparation only (refdem alone runs it; YADE's runner never reads them)
PREPARATION_ONLY_KEYS = ("dt_factor",)
#: the largest preparation step factor: at 1 the global-stiffness step 1.41044 sqrt(m / K) is
#: YADE's own estimate of the critical step of the contact springs, sqrt(2 m / K) for omega^2 <=
#: 2 K / m (yade-formulas §5); without friction the shear springs it counts carry no force. The
#: measured limit lies between 1.25 and 1.6, frictionless and at 30 deg (docs/preparation.md)
PREPARATION_DT_FACTOR_MAX = 1.0
#: the targets each shear-box control needs; the others of these three must be absent
SHEAR_CONTROL_NEEDS = {"compression": ("normal_stress", "speed"), "cnl": ("shear_speed",),
                       "cnd": ("shear_speed",)}


@dataclass(frozen=True)
class ShearServoSettings(_StageNumbers):
    """The normal servo of a ``cnl`` shear stage (KinemCNLEngine's names in brackets), with its defaults.

    max_vel : cap on the top plate's normal speed [m/s] (``max_vel``), > 0
    wall_damping : the plate moves by (1 - wall_damping) of the stiffness estimate (``wallDamping``), in [0, 1)
    """

    max_vel: float = 1.0
    wall_damping: float = 0.2


#: KinemCNLEngine's defaults
SHEAR_SERVO_DEFAULTS = ShearServoSettings()
