"""Laboratory tests on refdem: the servo-controlled wall box (YADE's TriaxialStressController),
stages with stop rules, and the measurements a triaxial or biaxial test records.

* :mod:`refdem.lab.triaxial` — the servo engine (:class:`TriaxialStressController`), growth;
* :mod:`refdem.lab.measures` — strains, wall stresses, q, p, porosity, coordination, unbalanced
  force, Love–Weber stress (compression positive);
* :mod:`refdem.lab.protocol` — the lab dict (:func:`parse_lab`), friction changes, the stage loop
  (:class:`LabRun`).

A lab run goes through :func:`refdem.run.run_resolved` when ``resolved.extra["lab"]`` is set.
"""
from refdem.lab.measures import LAB_SERIES, LabMeasures
from refdem.lab.protocol import LabRun, LabSpec, LabSpecError, Stage, StopRule, lab_engine, parse_lab, set_contact_friction
from refdem.lab.triaxial import WALL_NAMES, TriaxialStressController, grow_particles

__all__ = [
    "LAB_SERIES", "LabMeasures", "LabRun", "LabSpec", "LabSpecError", "Stage", "StopRule",
    "TriaxialStressController", "WALL_NAMES", "grow_particles", "lab_engine", "parse_lab", "set_contact_friction",
]
