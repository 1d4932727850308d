"""The bench's bookkeeping: ratios per refdem variant, the scaling exponent, the page."""
from __future__ import annotations

import math

import pytest

from bench.throughput import markdown, ratios, scaling_exponent, summarise


def raw(engine, cpu_s, contacts=100, **extra):
    return dict(engine=engine, steps=10, cpu_s=cpu_s, wall_s=cpu_s, contacts_start=contacts, contacts_end=contacts,
                max_rss_bytes=2**27, max_rss_before_bytes=2**26, **extra)


def rows():
    out = []
    for n, (fast, plain, yade) in {1000: (0.01, 0.03, 0.008), 4000: (0.02, 0.05, 0.04)}.items():
        out += [summarise(raw("refdem", fast, kernels="compiled", state_bytes=10, step_peak_bytes=10), n),
                summarise(raw("refdem-numpy", plain, kernels="numpy", state_bytes=10, step_peak_bytes=10), n),
                summarise(raw("yade", yade), n)]
    return out


def test_ratios_per_variant():
    r = rows()
    for engine, expected in (("refdem", {"1000": 0.8, "4000": 2.0}), ("refdem-numpy", {"1000": 0.8 / 3, "4000": 0.8})):
        got = ratios(r, engine)
        assert got.keys() == expected.keys()
        assert all(math.isclose(got[n], expected[n], rel_tol=1e-12) for n in got), (engine, got)


def test_scaling_exponent_of_a_power_law():
    assert math.isclose(scaling_exponent([1000, 4000, 16000], [1.0, 4.0**1.2, 16.0**1.2]), 1.2)
    assert math.isnan(scaling_exponent([1000], [1.0]))


def test_page_names_both_refdem_paths():
    r = rows()
    result = {"steps": 10, "rows": r, "colliders": [], "ratios": ratios(r), "ratios_numpy": ratios(r, "refdem-numpy"),
              "scaling": {"refdem": 0.5, "refdem-numpy": 0.3, "yade": 1.0},
              "machine": {"cpus": 2, "load_average": [0.5], "python": "3", "numpy": "2", "scipy": "1", "yade": "x"}}
    page = markdown(result)
    assert "(refdem kernels: compiled): N = 1000: **0.80**, N = 4000: **2.00**" in page
    assert "refdem-numpy (the NumPy reference path) / YADE: N = 1000: 0.27, N = 4000: 0.80" in page
    assert page.count("| 4000 | refdem-numpy |") == 1


@pytest.mark.yade
def test_bench_runs_from_a_relative_output_folder(tmp_path, monkeypatch):
    """``make report`` passes ``--out reports/latest``: the engine processes run in other folders,
    so every path handed to them must still point at the files (a relative one did not)."""
    from bench.throughput import run_bench

    monkeypatch.chdir(tmp_path)
    result = run_bench(sizes=(40,), steps=5, out_dir="rel", colliders=False, progress=False, hertz_sizes=(40,))
    assert {r["engine"] for r in result["rows"]} == {"refdem", "refdem-numpy", "yade", "refdem-hertz", "yade-hertz"}
    assert set(result["ratios_hertz"]) == {"40"}
    assert all(r["contacts"] > 0 for r in result["rows"])
    assert (tmp_path / "rel" / "bench" / "bench.md").is_file() and (tmp_path / "rel" / "bench" / "throughput.png").is_file()


def test_small_scene_cases_load_and_touch(tmp_path):
    """Every small scene is a valid case whose lattice neighbours (and floor) are contacts at the start."""
    from bench.small_scenes import SCENES, resolved_case, write_case
    from refdem.run import make_simulation

    for scene in SCENES:
        sim = make_simulation(resolved_case(write_case(scene, 8, tmp_path)))
        sim.run(1)
        real = {name: int(t.real.sum()) for name, t in sim.scene.contacts.items()}
        assert real["sphere_sphere"] == 12, (scene, real)  # the 12 edges of a 2 x 2 x 2 cube
        assert real.get("box_sphere", 0) == (0 if scene == "free" else 4), (scene, real)


def test_small_scene_fixed_cost_and_page():
    from bench.small_scenes import fixed_cost, markdown, small_ratio

    assert math.isclose(fixed_cost([1, 10, 101], [52.0, 70.0, 252.0]), 50.0, rel_tol=1e-12)  # through 1 and 101
    assert math.isnan(fixed_cost([10], [5.0]))
    rows = [dict(scene="walls", n=n, engine=e, us_per_step=u)
            for n, e, u in ((1, "refdem", 30.0), (1, "yade", 10.0), (10, "refdem", 40.0), (10, "yade", 20.0))]
    assert math.isclose(small_ratio(rows, "walls", 1), 3.0)
    assert math.isnan(small_ratio(rows, "walls", 100))
    page = "\n".join(markdown({"rows": rows, "sizes": [1, 10], "scenes": ["walls"], "steps": 5, "warmup": 1,
                               "fixed_us": {"walls": {"refdem": 28.9, "yade": 8.9}}}))
    assert "| walls | 30 / 10 (3.00) | 40 / 20 (2.00) | 29 / 9 |" in page
