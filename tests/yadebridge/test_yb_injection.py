"""Real YADE: strings of the job are data, never code."""

import os

from yb_helpers import head_on_job, needs_yade, run_job

pytestmark = needs_yade


def hostile(marker):
    return [
        "\"; import os; os.system('touch %s')" % marker,
        "'; __import__('os').system('touch %s'); '" % marker,
        "\"\"\"\nimport os\nos.system('touch %s')\n\"\"\"" % marker,
        "x')\nO.engines=[]\nPyRunner(command='import os; os.system(\"touch %s\")')#" % marker,
        "ünï\u00e7ode \\n \\\" {braces} %s %%d" % marker,
    ]


def test_strings_are_not_executed(tmp_path):
    marker = tmp_path / "PWNED"
    names = hostile(marker)
    tmp_marker_existed = os.path.exists("/tmp/PWNED")
    if not tmp_marker_existed:
        names.append("\"; import os; os.system('touch /tmp/PWNED')")
    job = head_on_job(None, steps=50)
    job["case_name"] = "\n".join(names)
    job["materials"][0]["name"] = names[0]
    job["materials"].extend(dict(job["materials"][0], name=n) for n in names[1:])
    run = run_job(job, tmp_path, "hostile")
    assert run.status == "ok", run.message
    assert not marker.exists()
    if not tmp_marker_existed:
        assert not os.path.exists("/tmp/PWNED")
    assert run.summary["case_name"] == job["case_name"]
    assert run.final_state["case_name"] == job["case_name"]
    assert run.summary["material_names"] == names
    assert run.records["step"][-1] == 50
