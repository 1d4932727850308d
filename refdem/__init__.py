"""refdem — a readable, vectorised reference DEM for spheres and boxes.

The seed paper's abstractions (Kozicki & Donzé 2008): *bodies* (:class:`~refdem.scene.Bodies`,
arrays), *interactions* (:class:`~refdem.interactions.ContactTable`, one per shape pair) and
*engines* run in a loop (:mod:`refdem.engines`), with geometry functors dispatched on shape pairs
(:mod:`refdem.geometry`), contact physics (:mod:`refdem.physics`) and laws (:mod:`refdem.laws`).
Formulas follow YADE 2023.02a exactly so that both engines can be compared step by step.

Build a scene in code::

    from refdem import Scene, MaterialTable, build_pipeline, Simulation
"""
__version__ = "0.1.0"

from refdem.engines import Simulation, build_pipeline  # noqa: E402
from refdem.scene import Bodies, MaterialTable, Scene, pwave_time_step  # noqa: E402

__all__ = ["Bodies", "MaterialTable", "Scene", "Simulation", "build_pipeline", "pwave_time_step", "__version__"]
