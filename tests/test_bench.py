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
