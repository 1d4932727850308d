"""Run a resolved case on refdem and write its results file (:class:`refdem.runner.Runner` with
the protocol of the run: dynamics, the triaxial / biaxial servo, the shear box)."""
from __future__ import annotations

from pathlib import Path

from demval.contract.run import ResolvedRun
from refdem.lab.protocol import LabProtocol
from refdem.lab.shear import ShearProtocol
from refdem.periodic import lab as periodic_lab
from refdem.runner import Protocol, Runner, final_state, make_simulation, results_attrs, seed_contacts  # noqa: F401


def protocol_of(resolved: ResolvedRun) -> Protocol:
    """A laboratory run (``resolved.extra["lab"]``) has the servo's or the shear box's protocol."""
    lab = resolved.extra.get("lab")
    if lab is None:
        return Protocol()
    return ShearProtocol(resolved) if lab.get("kind") == "shear" else LabProtocol(resolved)


def run_resolved(resolved: ResolvedRun, out_path, *, progress: bool = True) -> Path:
    """Run to the end (or to an instability or the timeout) and write ``out_path`` atomically.

    A laboratory run records each stage's ``record_every`` plus the first and last step of every
    stage, with the lab series after the dynamics series (:class:`refdem.lab.protocol.LabProtocol`).
    """
    if "periodic" in resolved.extra:  # a periodic-cell stage (demval.lab.resolved_cell)
        return periodic_lab.run_resolved(resolved, out_path, progress=progress)
    return Runner(resolved, protocol_of(resolved), progress=progress).run(out_path)
