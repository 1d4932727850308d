"""The packing preparation's cost and quality on a small sample (docs/preparation.md).

triaxial-small's compaction stage (frictionless, 10 kPa, stop at unbalanced <= 0.01 with every
stress within 1 %, ``dt_factor = 1``) on 80 spheres in a 6 cm box, seeds 5, 6 and 8. Measured
with ``python -m bench.preparation --cases triaxial-small --seeds 10 --set sample.count=80 --set
"sample.box=[0.06,0.06,0.06]"`` (seeds 0-9, mean ± sd):

    numerics.dt_factor (0.5) throughout:  6561 ± 3438 steps, porosity 0.4815 ± 0.0070, Z 3.79 ± 0.13
    stage dt_factor = 1 (the case now):   2668 ± 1194 steps, porosity 0.4809 ± 0.0080, Z 3.76 ± 0.17

Seeds 5, 6, 8 take 1471 + 1721 + 1751 = 4943 steps now and 11781 + 4781 + 3961 = 20523 with the
stage's dt_factor ignored. Each packing must end by its stop rule within 8000 steps (the ten-seed
mean now + 4.5 standard deviations) and the three within 14000 (the mean of a sum of three + 2.9 of
its standard deviations, 3 x 2668 + 2.9 x 1194 sqrt(3)): a change that only moves the chaotic
packings (another summation order) fails it rarely (0.2 % for a normal spread; the steps have a
longer tail), the ignored dt_factor (seed 5: 11781 steps) fails it. Quality: the mean porosity and coordination of the three inside the
10-seed ensemble of before ± 4 standard errors of a mean of three (:data:`QUALITY_BAND`); the stress and the unbalanced
force are the stop rule's, checked at the end.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from bench.preparation import measure_packing
from demval.case import CaseError, load_case
from demval.contract.contact_physics import NEW_MOMENT_HISTORY
from demval.lab import resolve_loading
from demval.resolve import restart_state
from demval.results import read_results
from planted import plant

SMALL = ["sample.count=80", "sample.box=[0.06, 0.06, 0.06]", "stages[0].stop.max_steps=8000"]
SEEDS = (5, 6, 8)


@dataclass(frozen=True)
class Budget:
    """A small preparation's step budget and quality band (the module docstring)."""
    case: str
    steps: int  # the three seeds' sum
    #: the before ensemble (numerics.dt_factor throughout, seeds 0-9): mean, and the larger standard
    #: deviation of the two ten-seed ensembles (before, now)
    porosity: tuple[float, float]
    coordination: tuple[float, float]


#: triaxial-small (frictionless; the numbers above)
BUDGETS = {"triaxial-small": Budget("triaxial-small", 14000, (0.4815, 0.0080), (3.787, 0.17))}
#: the quality band in standard errors of a mean of three. The packings are chaotic: another CPU
#: (NumPy's X86_V3 SIMD instead of AVX-512) draws other packings from the same seeds, and there the
#: three seeds' mean coordination was 3.525, 2.4 standard errors below the ten-seed mean now: a
#: band of 3 standard errors of the before ensemble's spread failed on a correct preparation. The
#: test guards a gross loss of quality (the planted bugs fail on steps or stability); the ensemble
#: statistics of docs/preparation.md judge the fine one.
QUALITY_BAND = 4.0


def preparation_problems(tmp_path, name: str = "triaxial-small") -> list[str]:
    """What is wrong with the small preparations of ``name`` at :data:`SEEDS` (empty: within budget
    and band); stops at the first packing that did not end by its stop rule."""
    budget = BUDGETS[name]
    rows, problems = [], []
    for seed in SEEDS:
        row = measure_packing(name, seed, SMALL, folder=tmp_path / f"seed-{seed}")
        if row["status"] != "ok" or row["stop"]["compaction"] != "unbalanced":
            return [f"seed {seed}: {row['status']}, the compaction ended by {row['stop']['compaction']} "
                    f"after {row['steps']} steps"]
        rows.append(row)
    steps = sum(r["steps"] for r in rows)
    if steps > budget.steps:
        problems.append(f"{steps} steps for seeds {SEEDS}, budget {budget.steps}")
    for key, (mean, sd) in (("porosity", budget.porosity), ("coordination", budget.coordination)):
        now = float(np.mean([r[key] for r in rows]))
        if abs(now - mean) > QUALITY_BAND * sd / np.sqrt(len(rows)):
            problems.append(f"mean {key} {now:.4f}, the before ensemble's {mean} ± {QUALITY_BAND} x {sd}/sqrt({len(rows)})")
    for r in rows:
        if abs(r["stress_ratio"] - 1.0) > 0.01 or not r["unbalanced"] <= 0.01:
            problems.append(f"seed {r['seed']}: stress/goal {r['stress_ratio']:.4f}, unbalanced {r['unbalanced']:.4f}")
    return problems


@pytest.mark.parametrize("name", list(BUDGETS))
def test_small_preparation_within_step_budget_and_quality_band(tmp_path, name):
    assert preparation_problems(tmp_path, name) == []


@pytest.mark.parametrize("name, bug", [("triaxial-small", "servo_gain_sign_flipped"),
                                       ("triaxial-small", "preparation_dt_x3"),
                                       ("triaxial-small", "preparation_dt_ignored")])
def test_planted_preparation_bug_is_caught(tmp_path, monkeypatch, name, bug):
    plant(monkeypatch, bug)
    assert preparation_problems(tmp_path, name)


@pytest.mark.parametrize("overrides, message", [
    (["stages[1].dt_factor=1.0"], "for preparation stages only"),
    (["materials.sand.cohesion.normal=1e3", "materials.sand.cohesion.shear=1e3", "stages[0].dt_factor=1.0"],
     "for a preparation without cohesion"),
    (["stages[0].dt_factor=1.5"], "allowed 0 < dt_factor <= 1"),
])
def test_stage_dt_factor_refused_outside_a_preparation_or_with_cohesion(overrides, message):
    with pytest.raises(CaseError, match=message):
        load_case("triaxial-small", overrides)


# --- the moment law left out of a frictionless preparation (stages[i].moment_law = false) -------------
#: triaxial-rolling's compaction on the small sample; triaxial-small's is the same stage and sample
#: but for the rolling block
ROLLING_SMALL = [*SMALL, "seed=5"]


def _prepare(name, tmp_path, overrides=()):
    """(row of :func:`measure_packing`, restart state, restart contacts) of ``name``'s small packing."""
    row = measure_packing(name, 5, [*SMALL, *overrides], folder=tmp_path / name)
    res = read_results(tmp_path / name / "packing.h5")
    return row, *restart_state(res)


def test_moment_law_adds_nothing_to_a_frictionless_preparation(tmp_path):
    """With the moment law on (the case's ``moment_law = false`` undone), 600 steps into the
    compaction of triaxial-rolling: no shear force acts and the normal forces pass through the
    centres, so the spheres turn by rounding alone and every moment is below 1e-9 of its cap
    eta_roll min(R) |Fn| (measured: 1e-14 of it; at the end of the full compaction
    |M| <= 1.2e-17 N m against caps of ~1e-4 N m, |omega| <= 2e-13 rad/s)."""
    _, state, c = _prepare("triaxial-rolling", tmp_path, ["stages[0].moment_law=true", "stages[0].stop.max_steps=600"])
    assert "moment_bending" in c and len(c["id1"]) > 50
    cap = np.asarray(c["max_roll"]) * np.linalg.norm(np.asarray(c["normal_force"]), axis=1)
    assert cap.max() > 0
    for key in ("moment_bending", "moment_twist"):
        assert np.linalg.norm(np.asarray(c[key]), axis=1).max() <= 1e-9 * cap.max(), key
    assert np.abs(np.asarray(c["shear_force"])).max() == 0.0
    assert np.abs(state.angvel).max() < 1e-9


def preparation_without_moments_problems(tmp_path) -> list[str]:
    """What is wrong with triaxial-rolling's small preparation (moment_law = false) and the loading's
    restart contacts from it (empty: nothing)."""
    rolling, state, c = _prepare("triaxial-rolling", tmp_path)
    plain, plain_state, _ = _prepare("triaxial-small", tmp_path)
    problems = []
    if rolling["steps"] != plain["steps"] or not np.array_equal(state.pos, plain_state.pos):
        problems.append(f"the preparation without moments took {rolling['steps']} steps, the plain one "
                        f"{plain['steps']}, and their packings differ")
    loading = resolve_loading(load_case("triaxial-rolling", ROLLING_SMALL), tmp_path / "triaxial-rolling" / "packing.h5")
    lc, st = loading.contacts, loading.state
    if not all(key in lc for key in NEW_MOMENT_HISTORY) or "ori1_0" not in lc:
        return [*problems, "the loading's restart contacts carry no moment history"]
    for key, value in NEW_MOMENT_HISTORY.items():
        if not np.all(np.asarray(lc[key]) == value):
            problems.append(f"restart contacts' {key} is not a new contact's {value}")
    for side, ids in (("ori1_0", lc["id1"]), ("ori2_0", lc["id2"])):
        if not np.array_equal(np.asarray(lc[side]), st.ori[np.asarray(ids)]):
            problems.append(f"restart contacts' {side} are not the bodies' orientations")
    spheres = np.asarray(lc["kind"]).astype(str) == "sphere_sphere"
    r1, r2 = st.radius[np.asarray(lc["id1"])], st.radius[np.asarray(lc["id2"])]
    kr = r1 * r2 * np.asarray(lc["ks"])  # alpha_kr = 1 on both sides (cases/triaxial-rolling.toml)
    if not np.allclose(np.asarray(lc["kr"])[spheres], kr[spheres], rtol=1e-12, atol=0):
        problems.append("restart contacts' kr is not alpha_kr R1 R2 ks")
    return problems


def test_preparation_without_moments_is_the_plain_one_and_the_loading_gets_them(tmp_path):
    assert preparation_without_moments_problems(tmp_path) == []


@pytest.mark.parametrize("bug", ["preparation_moment_law_kept", "restart_moment_history_missing"])
def test_planted_moment_law_bug_is_caught(tmp_path, monkeypatch, bug):
    plant(monkeypatch, bug)
    assert preparation_without_moments_problems(tmp_path)


@pytest.mark.parametrize("name, overrides, message", [
    ("triaxial-rolling", ["stages[1].moment_law=false"], "for preparation stages only"),
    ("triaxial-rolling", ["stages[0].friction_deg=30"], "frictionless preparation only; the stage compacts with friction 30"),
    ("triaxial-small", ["stages[0].moment_law=false"], "no material has a rolling block"),
    ("triaxial-rolling", ["materials.sand.cohesion.normal=1e3", "materials.sand.cohesion.shear=1e3"], "is cohesive"),
])
def test_stage_moment_law_refused_outside_a_frictionless_preparation(name, overrides, message):
    with pytest.raises(CaseError, match=message):
        load_case(name, overrides)


def test_stage_dt_factor_allowed_with_friction():
    # stable up to 1 with friction as without (docs/preparation.md); triaxial-loose does not use it
    assert load_case("triaxial-loose", ["stages[0].dt_factor=1.0"]).stages[0].dt_factor == 1.0
    assert load_case("triaxial-loose").stages[0].dt_factor is None
