"""The laboratory measures written twice — refdem.lab.measures (on a refdem scene) and the YADE
runner's lab_measures (on arrays, inside yade) — give the same bits on the same inputs, for the
ones whose arithmetic is the same today: log strains, wall stresses, q and p, porosity. (The
unbalanced force and the Love–Weber stress sum in another order on each side: equal to
round-off only, not checked here.) Until one home serves both, this keeps the copies from
drifting apart."""
from __future__ import annotations

import numpy as np
import pytest

from refdem.lab import measures as ref
from yadebridge.runner import lab_measures as runner

RNG = np.random.default_rng(20261217)
STATES = [(RNG.uniform(0.04, 0.09, 3), RNG.uniform(0.04, 0.09, 3), RNG.normal(0.0, 50.0, (6, 3)),
           RNG.uniform(0.002, 0.006, 120)) for _ in range(50)]


@pytest.mark.parametrize("kind", ["triaxial", "biaxial"])
def test_strains_stresses_invariants_and_porosity_are_the_same_bits(kind):
    for size, size0, wall_force, radii in STATES:
        assert np.array_equal(runner.lab_strains(size, size0), ref.log_strains(size, size0))
        stress = runner.wall_stresses(wall_force, size)
        assert np.array_equal(stress, ref.wall_stresses(wall_force, size))
        both = ref.invariants(stress, ref.log_strains(size, size0), kind)
        assert runner.invariants(kind, stress) == (both["q"], both["p"])
        assert runner.lab_porosity(kind, radii, size) == ref.porosity(radii, size, kind)

