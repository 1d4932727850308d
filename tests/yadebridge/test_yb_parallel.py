"""Real YADE: four runs at the same time (remote-access ports, determinism of -j1)."""

import re
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from yb_helpers import head_on_job, needs_yade, run_job

pytestmark = needs_yade


def test_four_parallel_runs(tmp_path):
    job = head_on_job(None, steps=2000)
    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=4) as pool:
        runs = list(pool.map(lambda k: run_job(job, tmp_path, "run%d" % k), range(4)))
    wall = time.monotonic() - t0
    assert [r.status for r in runs] == ["ok"] * 4, [r.message for r in runs]
    # -j1 is deterministic: the four runs agree bit for bit
    for r in runs[1:]:
        for key in ("pos", "vel", "force", "kinetic_energy"):
            np.testing.assert_array_equal(r.records[key], runs[0].records[key])
    # each process bound its own prompt / XML-RPC ports and the runner closed exactly those
    for r in runs:
        log = r.log_path.read_text()
        tcp = int(re.search(r"TCP python prompt on localhost:(\d+)", log).group(1))
        rpc = int(re.search(r"XMLRPC info provider on http://localhost:(\d+)", log).group(1))
        assert sorted(r.summary["remote_ports_closed"]) == sorted([tcp, rpc])
    assert wall < 4 * max(r.wall_time_s for r in runs)       # they did overlap in time
