"""The periodic cell of refdem (YADE ``O.periodic = True``): see docs/periodic.md.

``PeriodicCell`` (cell.py), the images and their collider (geometry.py, collider.py), Newton with
the homogeneous deformation (newton.py), the cell stress (stress.py), ``PeriTriaxController``
(controller.py), and ``periodic_scene`` / ``PeriodicRun`` to run one (run.py).
"""
from refdem.periodic.cell import PeriodicCell
from refdem.periodic.controller import PeriTriaxController
from refdem.periodic.run import PeriodicRun, periodic_scene, record
from refdem.periodic.stress import cell_stress, porosity

__all__ = ["PeriodicCell", "PeriTriaxController", "PeriodicRun", "periodic_scene", "record", "cell_stress", "porosity"]
