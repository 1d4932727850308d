"""Write tests/data/periodic_packing_200.h5: 200 spheres prepared in the periodic cell by refdem.

    .venv/bin/python tests/data/make_periodic_packing_200.py

The preparation of demval.contract.periodic (``PREPARATION`` below: a random cloud, frictionless
isotropic compaction with the PeriTriaxController to 50 kPa, then friction 30 deg) on refdem; the
packing is the start of the cross-engine windows of tests/periodic/test_protocol_yade.py.
Deterministic (same seed, same file); shipped, since the compaction is chaotic (a last-bit
difference grows into another packing, validation/baseline.py). The shipped file was made before
the cell's cloud was inserted periodically (demval.sample.random_cloud ``periodic``, commit
73254af): this script now draws another cloud, so it makes another packing of the same recipe.
"""
from __future__ import annotations

from pathlib import Path

from demval.sample import cell_cloud
from refdem.periodic.lab import prepare, save_packing
from demval.contract.periodic import CellPreparation

HERE = Path(__file__).resolve().parent
PACKING = HERE / "periodic_packing_200.h5"
#: E, Ks/Kn, density of the packing's FrictMat
MATERIAL = dict(young=1e8, ks_ratio=0.5, density=2600.0)
#: glob_update = 5: the controller setting the shipped file was made with (the default is 1 now, CellPreparation)
PREPARATION = CellPreparation(count=200, radius=0.005, stress=5e4, radius_spread=0.2, seed=1, friction_deg=30.0,
                              glob_update=5)


def main():
    packing, _ = prepare(PREPARATION, MATERIAL, cell_cloud(PREPARATION))
    save_packing(packing, PACKING)
    print(packing["made_by"])


if __name__ == "__main__":
    main()
