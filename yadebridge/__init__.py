"""yadebridge — run a demval case in Debian's YADE and get refdem's results file.

``run_resolved(resolved, path)`` writes the job file, runs ``yade -j1 -x -n runner/__main__.py job.json``
(:mod:`yadebridge.process`) and converts the runner's outputs (:mod:`yadebridge.bridge`).
"""
from yadebridge.bridge import job_from_resolved, run_resolved
from yadebridge.process import YadeNotFound, YadeRun, find_yade, run_yade_job, yade_version

__all__ = ["YadeNotFound", "YadeRun", "find_yade", "job_from_resolved", "run_resolved", "run_yade_job", "yade_version"]
