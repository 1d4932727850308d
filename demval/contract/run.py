"""The resolved run: everything an engine needs, explicit."""
from __future__ import annotations

from dataclasses import dataclass, field

from demval.contract.bodies import BodyState
from demval.contract.materials import MaterialTable


@dataclass
class ResolvedRun:
    """Everything an engine needs, explicit.

    case : the case (the schema's ``Case``: name, seed, numerics, run and monitor settings)
    state : the bodies to start from (walls first in a laboratory run)
    contacts : live contacts to restart from (arrays keyed by field, ``fields.RESTART_CONTACT_FIELDS``), or None
    dt : the time step [s] (the initial/default one for the global-stiffness stepper)
    steps : number of steps, or None to run until ``duration``
    extra : ``{"lab": the laboratory protocol as JSON}`` for a laboratory run
    """

    case: object
    materials: MaterialTable
    state: BodyState
    dt: float
    steps: int | None
    duration: float | None
    timestepper: str
    safety: float
    skin: float
    contacts: dict | None = None
    extra: dict = field(default_factory=dict)
