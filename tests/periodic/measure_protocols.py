"""Print the figures of tests/periodic/test_protocol*.py (docs/periodic.md §8):

    cd tests/periodic && ../../.venv/bin/python measure_protocols.py
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent)]

import test_protocol as lattice  # noqa: E402
import test_protocol_yade as windows  # noqa: E402
from demval.contract.periodic import PeriodicSimpleShear, PeriodicTriaxial  # noqa: E402


def main():
    print("lattice, triaxial (T1):", lattice.triaxial_errors())
    print("lattice, simple shear (T2):", lattice.shear_errors())
    with tempfile.TemporaryDirectory() as tmp:
        tri = PeriodicTriaxial(confining_stress=5e4, axial_strain=0.2, strain_rate=1.0, record_every=windows.EVERY,
                               max_steps=windows.STEPS)
        print("200-sphere window, triaxial:", windows.window_errors(tri, Path(tmp) / "t"))
        shear = PeriodicSimpleShear(normal_stress=5e4, shear_rate=2.0, shear_strain=0.3, record_every=windows.EVERY,
                                    max_steps=windows.STEPS)
        print("200-sphere window, simple shear:", windows.window_errors(shear, Path(tmp) / "s"))


if __name__ == "__main__":
    main()
