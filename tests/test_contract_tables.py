"""The YADE runner's key tables are the contract's (demval.contract): the runner
(yadebridge/runner/) runs inside ``yade`` and cannot import our packages, so it keeps its own
copies; this test derives each one from the contract so that they cannot drift."""
from __future__ import annotations

import dataclasses

import pytest

from yadebridge.runner import formats, lab_schema, mindlin, schema
from demval.case import laboratory as case_lab
from demval.case import shear as case_shear
from demval.case.laboratory import STAGE
from demval.contract import fields, protocol
from demval.contract.protocol import MULTIPLIER_RANGE, SERVO_DEFAULTS, ServoSettings
from refdem.lab import protocol as refdem_lab
from refdem.lab import shear as refdem_shear

TABLES = [
    ("DOF letters", formats.DOF_LETTERS, fields.DOF_LETTERS),
    ("wall names", lab_schema.LAB_WALLS, fields.WALL_NAMES),
    ("series", formats.SERIES_KEYS, tuple(k for k in fields.SERIES if k in formats.SERIES_KEYS)),
    ("body records", formats.BODY_KEYS, fields.BODY_FIELDS),
    ("laboratory series", lab_schema.LAB_SERIES_KEYS, fields.LAB_SERIES),
    ("shear series", lab_schema.SHEAR_SERIES_KEYS, fields.SHEAR_SERIES),
    ("shear controls", tuple(lab_schema.SHEAR_CONTROLS), fields.SHEAR_CONTROLS),
    ("contact models", tuple(mindlin.CONTACT_MODELS), tuple(fields.CONTACT_MODEL_FIELDS)),
    ("moment-law restart fields", schema._MOMENT_CONTACT_KEYS, fields.MOMENT_JOB_FIELDS),
    ("Hertz-Mindlin restart fields", mindlin.MINDLIN_CONTACT_KEYS, tuple(fields.HERTZ_FIELDS)),
    ("TSC multipliers", (lab_schema.TSC_MAX_MULTIPLIER, lab_schema.TSC_FINAL_MAX_MULTIPLIER),
     (SERVO_DEFAULTS.max_multiplier, SERVO_DEFAULTS.final_max_multiplier)),
    ("stop rules", ("max_steps", *lab_schema._STOP_OPTIONAL), protocol.LAB_STOP_KEYS),
    ("shear stop rules", ("max_steps", *lab_schema._SHEAR_STOP_OPTIONAL), protocol.SHEAR_STOP_KEYS),
    ("shear stage keys", sorted(lab_schema._SHEAR_STAGE_REQUIRED + lab_schema._SHEAR_STAGE_OPTIONAL),
     sorted(protocol.SHEAR_STAGE_KEYS)),
    ("shear control needs", sorted(lab_schema._SHEAR_NEEDS.items()), sorted(protocol.SHEAR_CONTROL_NEEDS.items())),
    ("Kinem servo defaults", (lab_schema.KINEM_MAX_VEL, lab_schema.KINEM_WALL_DAMPING),
     (protocol.SHEAR_SERVO_DEFAULTS.max_vel, protocol.SHEAR_SERVO_DEFAULTS.wall_damping)),
]


@pytest.mark.parametrize("what, runner_table, contract_table", TABLES, ids=[t[0] for t in TABLES])
def test_the_runner_table_is_the_contract_table(what, runner_table, contract_table):
    assert tuple(runner_table) == tuple(contract_table), what


def test_the_dynamics_series_the_runner_does_not_record_are_the_bridges():
    """The runner records the series it computes; the bridge derives the energy terms from YADE's
    ``O.energy`` keys (yadebridge/bridge.py), and together they are the contract's."""
    assert set(fields.SERIES) - set(formats.SERIES_KEYS) == {
        "friction_dissipation", "damping_dissipation", "gravity_work", "boundary_work"}


def test_servo_defaults_and_bounds_have_one_home():
    """The case schema's defaults and ranges are the contract's, and a stage dict round-trips."""
    keys = {k.name: k for k in STAGE.entries}
    for f in dataclasses.fields(ServoSettings):
        assert keys[f.name].default == getattr(SERVO_DEFAULTS, f.name), f.name
    for name in ("max_multiplier", "final_max_multiplier"):
        check = keys[name].check
        assert (check.lo, check.hi, check.lo_open, check.hi_open) == (*MULTIPLIER_RANGE, True, False), name
    custom = ServoSettings(max_vel=0.5, max_multiplier=1.01)
    assert ServoSettings.from_json(custom.to_json()) == custom
    assert ServoSettings.from_json({}) == SERVO_DEFAULTS


def _names(cls):
    return tuple(f.name for f in dataclasses.fields(cls))


#: each copy of the stop-rule and shear-stage keys in the schema and in refdem, and the contract's table
KEY_COPIES = [
    ("case stop rule", _names(case_lab.StopRule), protocol.LAB_STOP_KEYS),
    ("case stop table", tuple(k.name for k in case_lab.STOP.entries), protocol.LAB_STOP_KEYS),
    ("case shear stop", _names(case_shear.ShearStop), protocol.SHEAR_STOP_KEYS),
    ("case shear stop table", tuple(k.name for k in case_shear.SHEAR_STOP.entries), protocol.SHEAR_STOP_KEYS),
    ("case shear stage", tuple(n for n in _names(case_shear.ShearStage) if n not in ("prepare", *protocol.PREPARATION_ONLY_KEYS)),
     protocol.SHEAR_STAGE_KEYS),
    ("refdem stop rule", _names(refdem_lab.StopRule), protocol.LAB_STOP_KEYS),
    ("refdem shear stop rule", _names(refdem_shear.ShearStopRule), protocol.SHEAR_STOP_KEYS),
    ("refdem shear stage", tuple(n for n in _names(refdem_shear.ShearStage) if n not in protocol.PREPARATION_ONLY_KEYS),
     protocol.SHEAR_STAGE_KEYS),
]


@pytest.mark.parametrize("what, copy, contract_table", KEY_COPIES, ids=[t[0] for t in KEY_COPIES])
def test_the_stop_and_shear_stage_keys_are_the_contracts(what, copy, contract_table):
    assert tuple(copy) == tuple(contract_table), what


def test_shear_servo_defaults_have_one_home():
    """The case schema's shear servo defaults are the contract's, and they round-trip."""
    keys = {k.name: k for k in case_shear.SHEAR_STAGE.entries}
    for f in dataclasses.fields(protocol.ShearServoSettings):
        assert keys[f.name].default == getattr(protocol.SHEAR_SERVO_DEFAULTS, f.name), f.name
    custom = protocol.ShearServoSettings(max_vel=0.5, wall_damping=0.1)
    assert protocol.ShearServoSettings.from_json(custom.to_json()) == custom
    assert protocol.ShearServoSettings.from_json({}) == protocol.SHEAR_SERVO_DEFAULTS
