"""Golden hashes of what the engines compute, to show that a refactor keeps every bit.

    python scripts/golden_hashes.py --out golden.json          # record
    python scripts/golden_hashes.py --compare golden.json      # rerun, print differences, exit 1 on any

What is hashed (SHA-256):

* every dataset of every refdem results file of the ``ci`` subset (validation.baseline.SUBSETS):
  the elementary cases from their body lists, the laboratory windows from their shipped packings,
  and the windows' preparations at the case seed, each run with both kernels (``compiled`` and
  ``numpy``, refdem.compiled.KERNEL_CHOICES, chosen through ``REFDEM_KERNELS``), plus the
  bundled dynamics cases of the laws the subset does not run (:data:`EXTRA_DYNAMICS`) and one RK4
  run (refdem.integrators_rk4) of impact-head-on;
* the root attributes of those files except :data:`TIMING_ATTRS` (wall-clock time);
* the YADE job (yadebridge.bridge.job_from_resolved) of every bundled case, as canonical JSON
  (sorted keys, no spaces): dynamics cases from their body lists; laboratory cases from their
  samples (the preparation stages, or all stages when there is none); the ``ci`` windows' loading
  from their shipped packings. Identical jobs and an unchanged runner give identical YADE results.

The hashes depend on this machine (NumPy build, CPU): record and compare on the same one.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

FORMAT = "demval-golden/1"
#: root attributes that measure the run rather than its result
TIMING_ATTRS = ("wall_time_s",)
KERNELS = ("compiled", "numpy")
JOB_OUTPUT_DIR = "/golden-output"
#: bundled dynamics cases outside the ci subset whose laws it does not run
EXTRA_DYNAMICS = ("hertz-head-on", "hertz-oblique", "hertz-wall-restitution", "incline-rolling-resistance")


def dataset_hash(value: np.ndarray) -> str:
    arr = np.ascontiguousarray(value)
    h = hashlib.sha256(f"{arr.dtype.str}{arr.shape}".encode())
    h.update(arr.tobytes())
    return h.hexdigest()


def attr_text(value) -> str:
    if isinstance(value, np.ndarray):
        return f"array:{dataset_hash(value)}"
    if isinstance(value, np.generic):
        return f"{type(value).__name__}:{value.item()!r}"
    return f"{type(value).__name__}:{value!r}"


def results_hashes(path) -> dict[str, str]:
    """{"/<dataset path>": hash, "@<attribute>": value text} of one HDF5 results file."""
    out = {}
    with h5py.File(path, "r") as f:
        for key, value in f.attrs.items():
            if key not in TIMING_ATTRS:
                out[f"@{key}"] = attr_text(value)

        def visit(name, item):
            if isinstance(item, h5py.Dataset):
                out[f"/{name}"] = dataset_hash(item[()])
        f.visititems(visit)
    return out


def job_hash(job: dict) -> str:
    text = json.dumps(job, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def refdem_runs(tmp: Path, kernel: str) -> dict[str, dict[str, str]]:
    """{label: hashes} of the ci subset's refdem files with ``kernel``."""
    from demval.case import load_case
    from demval.runs import resolve_case
    from demval.runs import prepare_packing
    from demval.resolve import resolve
    from refdem.integrators_rk4 import run_rk4
    from refdem.run import run_resolved
    from validation.baseline import subset

    os.environ["REFDEM_KERNELS"] = kernel
    out = {}
    for entry in subset("ci"):
        case = load_case(entry.case, list(entry.overrides))
        where = tmp / kernel / entry.label
        where.mkdir(parents=True)
        if entry.shipped:
            resolved = resolve_case(case, where, packing=entry.packing_file(), progress=False)
            prep = prepare_packing(case, where / "prep", progress=False)
            out[f"{entry.label}/prepare/{kernel}"] = results_hashes(prep)
        else:
            resolved = resolve_case(case, where, progress=False)
        out[f"{entry.label}/ref/{kernel}"] = results_hashes(run_resolved(resolved, where / "ref.h5", progress=False))
    for name in EXTRA_DYNAMICS:  # the Hertz-Mindlin and moment laws, outside the ci subset
        where = tmp / kernel / name
        where.mkdir(parents=True)
        resolved = resolve_case(load_case(name), where, progress=False)
        out[f"{name}/ref/{kernel}"] = results_hashes(run_resolved(resolved, where / "ref.h5", progress=False))
    rk4 = run_rk4(resolve(load_case("impact-head-on")), tmp / kernel / "rk4.h5")
    out[f"impact-head-on/rk4/{kernel}"] = results_hashes(rk4)
    return out


def yade_jobs() -> dict[str, str]:
    """{label: hash} of the YADE job of every bundled case (module docstring)."""
    from demval.case import list_bundled_cases, load_case
    from demval.runs import resolve_case
    from demval.lab import is_lab, is_periodic, resolve_cell_preparation, resolved_lab, sample_state, split_stages
    from validation.baseline import subset
    from yadebridge.bridge import job_from_resolved as walled_job
    from yadebridge.periodic import cell_job

    def job_from_resolved(resolved, output):  # a periodic run has its own job (yadebridge/periodic.py)
        if "periodic" in resolved.extra:
            return cell_job(resolved, f"{output}/periodic_out.json")
        return walled_job(resolved, output)

    out = {}
    for name in list_bundled_cases():
        case = load_case(name)
        if is_periodic(case):
            resolved = resolve_cell_preparation(case)
        elif is_lab(case):
            prep, rest = split_stages(case)
            state, contacts = sample_state(case)
            resolved = resolved_lab(case, state, contacts, prep or rest)
        else:
            resolved = resolve_case(case, JOB_OUTPUT_DIR, progress=False)
        out[f"job/{name}"] = job_hash(job_from_resolved(resolved, JOB_OUTPUT_DIR))
    for entry in subset("ci"):
        if entry.shipped:
            case = load_case(entry.case, list(entry.overrides))
            resolved = resolve_case(case, JOB_OUTPUT_DIR, packing=entry.packing_file(), progress=False)
            out[f"job/{entry.label}"] = job_hash(job_from_resolved(resolved, JOB_OUTPUT_DIR))
    return out


def golden() -> dict:
    runs = {}
    with tempfile.TemporaryDirectory(prefix="demval-golden-") as tmp:
        for kernel in KERNELS:
            runs.update(refdem_runs(Path(tmp), kernel))
    return {"format": FORMAT, "excluded_attrs": list(TIMING_ATTRS), "runs": runs, "jobs": yade_jobs()}


def differences(old: dict, new: dict) -> list[str]:
    """Lines naming every entry that differs, is missing or is new (empty: identical)."""
    lines = []
    for section in ("runs", "jobs"):
        a, b = old.get(section, {}), new.get(section, {})
        for label in sorted(set(a) | set(b)):
            if label not in b:
                lines.append(f"{section} {label}: missing now")
            elif label not in a:
                lines.append(f"{section} {label}: new")
            elif section == "jobs":
                if a[label] != b[label]:
                    lines.append(f"{section} {label}: job differs")
            else:
                for key in sorted(set(a[label]) | set(b[label])):
                    was, now = a[label].get(key), b[label].get(key)
                    if was != now:
                        lines.append(f"{section} {label} {key}: {was} -> {now}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--out", type=Path, help="write the golden hashes to this JSON file")
    group.add_argument("--compare", type=Path, help="rerun and compare with this JSON file")
    args = ap.parse_args(argv)
    now = golden()
    if args.out:
        args.out.write_text(json.dumps(now, indent=1, sort_keys=True))
        print(f"{args.out}: {len(now['runs'])} results files, {len(now['jobs'])} jobs")
        return 0
    lines = differences(json.loads(args.compare.read_text()), now)
    for line in lines:
        print(line)
    print(f"{len(lines)} difference(s) against {args.compare} "
          f"({len(now['runs'])} results files, {len(now['jobs'])} jobs)")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
