"""The YADE runner's key tables are the contract's (demval.contract): the runner
(yadebridge/runner/) runs inside ``yade`` and cannot import our packages, so it keeps its own
copies; this test derives each one from the contract so that they cannot drift."""
from __future__ import annotations

import dataclasses

import pytest

from yadebridge.runner import formats, lab_schema, mindlin, schema
from demval.case.laboratory import STAGE
from demval.contract import fields
from demval.contract.protocol import MULTIPLIER_RANGE, SERVO_DEFAULTS, ServoSettings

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
