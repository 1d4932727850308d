"""Rolling resistance on refdem against the closed-form sphere on an incline (seed Eq. 7-8).

A sphere of radius R on a slope of angle theta with a rolling strength eta (cap M = eta R |Fn|)
and enough friction not to slip: it stays at rest iff tan(theta) <= eta, and above that it rolls
with a = 5/7 g (sin(theta) - eta cos(theta)) (m a = m g sin - F, I a/R = F R - eta R N, I = 2/5 m R^2).
Each check is shown to fail with the cap taken at the effective radius R1 R2/(R1+R2) (planted).
"""
from __future__ import annotations

import numpy as np
import pytest

from demval.case import Case, load_case
from demval.engines import run_engine
from demval.resolve import resolve
from demval.results import read_results
from planted import plant
from refdem.run import make_simulation
from validation.analytic import reference_for
from validation.tolerances import ANALYTIC

G, R, E, RHO, RATIO = 9.81, 0.01, 1e7, 2500.0, 0.25
ETA = 0.1
ROLLING_TOL = 0.01  # acceptance (issue 5); measured 8e-5 (the friction arm is R - un/2, the cap's R)


def incline_case(tan_theta: float, eta: float = ETA, form: str = "total", mu_deg: float = 30.0) -> dict:
    """A sphere resting (static overlap) on a fixed box tilted by atan(tan_theta) about y."""
    t = float(np.arctan(tan_theta))
    m = 4.0 / 3.0 * np.pi * R**3 * RHO
    un = m * G * np.cos(t) / (E * R)
    half = 0.01
    centre = (half + R - un) * np.array([np.sin(t), 0.0, np.cos(t)])
    mat = dict(young=E, stiffness_ratio=RATIO, friction_deg=mu_deg, density=RHO,
               rolling=dict(alpha_kr=1.0, eta_roll=eta, form=form))
    return dict(name="incline-rolling-resistance", kind="dynamics", materials={"m": mat},
                bodies=[dict(shape="sphere", center=centre.tolist(), radius=R, material="m"),
                        dict(shape="box", center=[0, 0, 0], half_size=[0.5, 0.2, half],
                             orientation=[float(np.cos(t / 2)), 0.0, float(np.sin(t / 2)), 0.0], material="m", fixed=True)],
                numerics=dict(dt_factor=0.3, gravity=[0, 0, -G]),
                run=dict(duration=0.1, record_every=10, allow_initial_overlap=True))


def travel(spec: dict) -> tuple[np.ndarray, np.ndarray]:
    """Times and distances down the slope of the sphere, every step."""
    sim = make_simulation(resolve(Case.from_dict(spec)))
    t = np.arctan2(spec["bodies"][1]["orientation"][2], spec["bodies"][1]["orientation"][0]) * 2
    down = np.array([np.cos(t), 0.0, -np.sin(t)])
    x0 = sim.scene.bodies.pos[0].copy()
    times, dist = [], []
    while sim.scene.time < spec["run"]["duration"]:
        sim.step()
        times.append(sim.scene.time)
        dist.append(float((sim.scene.bodies.pos[0] - x0) @ down))
    return np.array(times), np.array(dist)


def acceleration_error(tan_theta: float, form: str) -> float:
    t, s = travel(incline_case(tan_theta, form=form))
    a = 2.0 * np.polyfit(t, s, 2)[0]
    theta = np.arctan(tan_theta)
    return abs(a / (5.0 / 7.0 * G * (np.sin(theta) - ETA * np.cos(theta))) - 1.0)


def at_rest(tan_theta: float) -> bool:
    """At rest: it moves less than 1 % of what free rolling would cover (measured: 0.13 % at
    tan(theta) = 0.9 eta, the elastic settling of the springs; 11 % at 1.1 eta, 55 % with the
    planted cap)."""
    t, s = travel(incline_case(tan_theta))
    theta = np.arctan(tan_theta)
    return float(np.max(np.abs(s))) <= 1e-2 * 0.5 * 5.0 / 7.0 * G * np.sin(theta) * t[-1] ** 2


@pytest.mark.parametrize("form", ["total", "incremental"])
def test_rolls_with_resisted_acceleration(form):
    assert acceleration_error(2.0 * ETA, form) <= ROLLING_TOL


def test_at_rest_iff_tan_theta_below_eta():
    assert at_rest(0.9 * ETA)
    assert not at_rest(1.1 * ETA)


def test_rolling_checks_catch_a_wrong_cap_radius(monkeypatch):
    plant(monkeypatch, "roll_cap_half")
    assert acceleration_error(2.0 * ETA, "total") > 10 * ROLLING_TOL
    assert not at_rest(0.9 * ETA)


# --- the bundled case and its analytic reference (validation.analytic) ---------------------------
BUNDLED = "incline-rolling-resistance"


def bundled_error(out, duration: float = 0.03) -> float:
    """Error of the bundled case's refdem run (shortened, written under ``out``) against its reference."""
    case = load_case(BUNDLED, [f"run.duration={duration}"])
    _, errors = reference_for(case)
    res = read_results(run_engine("ref", resolve(case), out, progress=False))
    return max(errors(case, res).values())


def test_bundled_rolling_resistance_incline_has_its_own_reference():
    """The rolling-resistance incline is not taken for the plain rolling incline; a rolling block
    on one material only (no moment law) or without a cap (an elastic spring) is not either."""
    assert reference_for(load_case(BUNDLED))[0] == "sphere on an incline with rolling resistance"
    assert reference_for(load_case("incline-rolling"))[0] == "sphere on an incline"
    spec = incline_case(2.0 * ETA)
    spec["materials"]["box"] = {k: v for k, v in spec["materials"]["m"].items() if k != "rolling"}
    spec["bodies"][1]["material"] = "box"
    assert reference_for(Case.from_dict(spec))[0] == "sphere on an incline"
    spec = incline_case(2.0 * ETA)
    del spec["materials"]["m"]["rolling"]["eta_roll"]
    assert reference_for(Case.from_dict(spec)) is None


def test_bundled_case_meets_its_reference_and_a_wrong_cap_does_not(tmp_path, monkeypatch):
    """Measured: 7.5e-5 (full 0.1 s, both engines), 1.2e-4 over 0.03 s; with the cap at R/2 ~50 %."""
    limit = ANALYTIC["sphere on an incline with rolling resistance"].value
    assert bundled_error(tmp_path / "right") <= limit
    plant(monkeypatch, "roll_cap_half")
    assert bundled_error(tmp_path / "planted") > 10 * limit
