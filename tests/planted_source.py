"""Bugs planted in a copy of the project's source, for the code a monkeypatch cannot reach: the
compiled (Numba) contact pass and the runner that runs inside ``yade`` (yadebridge/runner/).

``planted_copy(bug, dest)`` copies the packages, the bundled cases and the baselines to ``dest``
and edits one formula there, in one file or in several (each edit must match the sources exactly
the number of times it expects, counted over all of the bug's files, so a refactor that moves the
formula fails loudly instead of planting nothing);
``run_python(copy, code)`` runs Python code against the copy.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

TOP = Path(__file__).resolve().parent.parent
COPIED = ("demval", "refdem", "yadebridge", "validation", "bench", "cases", "reports/baselines")

#: bug -> (file or tuple of files, [(old, new, occurrences)]), with what it breaks
SOURCE_BUGS = {
    "compiled_ks_x1.1": ("refdem/compiled/sphere_contacts.py",
                         [("h_ks[p] = 2.0 * ksa * ksb / (ksa + ksb)",
                           "h_ks[p] = 1.1 * (2.0 * ksa * ksb / (ksa + ksb))", 1)],
                         "shear stiffness of new contacts 10 % too large, in the compiled pass only"),
    "compiled_shear_rotation_flipped": ("refdem/compiled/sphere_contacts.py",
                                        [("o0, o1, o2 = m1 * n2 - m2 * n1, m2 * n0 - m0 * n2, m0 * n1 - m1 * n0",
                                          "o0, o1, o2 = m2 * n1 - m1 * n2, m0 * n2 - m2 * n0, m1 * n0 - m0 * n1", 1)],
                                        "the old shear force turned the wrong way onto the new contact plane, "
                                        "in the compiled pass only"),
    # the compiled rotated-box and orientation paths (caught by tests/refdem/test_compiled.py)
    "compiled_rotated_box_as_wall": ("refdem/compiled/sphere_contacts.py",
                                     [("if closest.shape[0] > 0:  # rotated boxes", "if closest.shape[0] < 0:  # rotated boxes", 1)],
                                     "a rotated box's closest points taken as an unrotated box's, in the compiled passes only"),
    "compiled_boundary_work_always_zero": ("refdem/compiled/newton.py", [("    return zero\n", "    return True\n", 1)],
                                           "the boundary products called all zero (moving walls' work skipped), "
                                           "compiled Newton only (caught by tests/refdem/test_compiled_servo.py)"),
    "compiled_one_thread_sums_dropped": ("refdem/compiled/sphere_contacts.py",
                                         [("    if kept:\n        _publish_sums(body_force, body_torque, sums)",
                                           "    if False:\n        _publish_sums(body_force, body_torque, sums)", 1)],
                                         "the one-thread pass never adds its side sums to the bodies' forces "
                                         "(caught by tests/refdem/test_compiled.py)"),
    # the compiled closest points of rotated boxes (caught by tests/refdem/test_compiled_closest_points.py)
    "compiled_closest_points_transposed": ("refdem/compiled/sphere_contacts.py",
                                           [("l0 = ((0.0 + r[0, 0] * x0) + r[1, 0] * x1) + r[2, 0] * x2",
                                             "l0 = ((0.0 + r[0, 0] * x0) + r[0, 1] * x1) + r[0, 2] * x2", 1)],
                                           "the sphere centre turned by R instead of R^T into the box frame, in the "
                                           "compiled closest points only"),
    "compiled_closest_points_order": ("refdem/compiled/sphere_contacts.py",
                                      [("on_box[p, i] = 0.0 + ((r[i, 0] * c0 + r[i, 2] * c2) + r[i, 1] * c1)",
                                        "on_box[p, i] = ((0.0 + r[i, 0] * c0) + r[i, 1] * c1) + r[i, 2] * c2", 1)],
                                      "R clamp(.) summed in index order, not in NumPy einsum's order, in the "
                                      "compiled closest points only"),
    "compiled_orientation_sign": ("refdem/compiled/newton.py",
                                  [("o3 = aw * bz + ax * by - ay * bx + az * bw", "o3 = aw * bz + ax * by + ay * bx + az * bw", 1)],
                                  "one sign of the quaternion product of the orientation update, compiled Newton only"),
    # the compiled cohesion-moment pass (caught by tests/refdem/test_compiled_moment.py)
    "compiled_incremental_twist_sign": ("refdem/compiled/moment_contacts.py",
                                        [("- ktw * (x0 * dt)", "+ ktw * (x0 * dt)", 1)],
                                        "the x component of the incremental twisting moment's increment with the "
                                        "wrong sign, in the compiled moment pass only"),
    "compiled_cohesion_kept_on_breaking": ("refdem/compiled/moment_contacts.py",
                                           [("h_cohesive[p] = h_adh_n[p] = h_adh_s[p] = 0.0",
                                             "h_cohesive[p] = h_adh_n[p] = 0.0", 1)],
                                           "a fragile contact broken in shear keeps its shear adhesion, in the "
                                           "compiled moment pass only"),
    "compiled_reference_not_conjugated": ("refdem/compiled/moment_contacts.py",
                                          [("h_ori1[p, 0], -h_ori1[p, 1]", "h_ori1[p, 0], h_ori1[p, 1]", 1)],
                                          "body 1's reference orientation not conjugated in the total form's relative "
                                          "rotation, in the compiled moment pass only"),
    # the compiled servo walls (caught by tests/refdem/test_compiled_servo.py)
    "compiled_servo_cap_unscaled": ("refdem/compiled/servo.py",
                                    [("max_step = 3.0 * size[a] / total * max_vel * dt", "max_step = max_vel * dt", 1)],
                                    "the servo's speed cap not scaled per axis (3 L_a / (w + h + d)), compiled servo only"),
    # the compiled step engines (caught by tests/refdem/test_compiled_servo.py)
    "compiled_boundary_work_of_angular_velocity": ("refdem/compiled/newton.py",
                                                   [("out_t[k, d] = force[c, d] * vel[c, d] if blocked_t[k, d] else 0.0",
                                                     "out_t[k, d] = force[c, d] * angvel[c, d] if blocked_t[k, d] else 0.0", 1)],
                                                   "the boundary work of a wall's translation with its angular velocity, compiled Newton only"),
    "compiled_verlet_check_twice_the_threshold": ("refdem/compiled/checks.py",
                                                  [("        if not moved <= threshold:", "        if not moved <= 2.0 * threshold:", 1)],
                                                  "the compiled Verlet check lets bodies move a whole skin before a search"),
    "compiled_stiffness_step_without_z_rotation": ("refdem/compiled/timestep.py",
                                                  [("math.sqrt(_minimum(t2, _minimum(_minimum(r0, r1), r2)))",
                                                    "math.sqrt(_minimum(t2, _minimum(r0, r1)))", 1)],
                                                  "the global-stiffness step without the rotational bound about z, "
                                                  "compiled reduction only"),
    "compiled_verlet_half_turn": ("refdem/compiled/checks.py",
                                  [("moved = moved + 2.0 * math.asin(x) * math.sqrt(", "moved = moved + math.asin(x) * math.sqrt(", 1)],
                                  "the compiled Verlet check counts half a turned box's angle "
                                  "(caught by tests/refdem/test_fixed_costs.py)"),
    "compiled_sentinel_escape_unchecked": ("refdem/compiled/checks.py",
                                           [("            if not (pos[i, k] >= lo and pos[i, k] <= hi):",
                                             "            if False:", 1)],
                                           "the sentinel's compiled pre-check calls every centre inside the walls "
                                           "(caught by tests/refdem/test_stability.py)"),
    # the compiled linear pass's gather (caught by tests/refdem/test_compiled_threads.py)
    "compiled_gather_reversed": ("refdem/compiled/sphere_contacts.py",
                                 [("for q in range(start[b], start[b + 1]):",
                                   "for q in range(start[b + 1] - 1, start[b] - 1, -1):", 1)],
                                 "each body's contacts summed in reverse table order, in the compiled gather only"),
    # the per-body gather of the Hertz–Mindlin and moment passes (caught by
    # tests/refdem/test_compiled_threads.py: two threads against one)
    "compiled_gather_order_per_thread": ("refdem/compiled/body_sums.py",
                                         [("                p = order[q]\n",
                                           "                p = order[q] if numba.get_thread_id() == 0 else "
                                           "order[start[b] + start[b + 1] - 1 - q]\n", 1)],
                                         "the bodies of the second thread sum their contacts in reverse table "
                                         "order, in the Hertz–Mindlin and moment passes' gather only"),
    # the compiled periodic pass (caught by tests/periodic/test_compiled_periodic.py)
    "compiled_periodic_no_shift_velocity": ("refdem/compiled/sphere_contacts.py",
                                            [("u0, u1, u2 = u0 + closest[p, 3], u1 + closest[p, 4], u2 + closest[p, 5]",
                                              "u0, u1, u2 = u0 + 0.0, u1 + 0.0, u2 + 0.0", 1)],
                                            "the image of body 2 moves with body 2 only (no shift velocity "
                                            "L H_prev c), in the compiled periodic pass only"),
    "compiled_periodic_shift_sign": ("refdem/compiled/sphere_contacts.py",
                                     [("x0, x1, x2 = x0 + closest[p, 0], x1 + closest[p, 1], x2 + closest[p, 2]",
                                       "x0, x1, x2 = x0 - closest[p, 0], x1 - closest[p, 1], x2 - closest[p, 2]", 1)],
                                     "body 2's image shifted by -H c instead of H c, in the compiled periodic pass only"),
    "compiled_periodic_cell_dist_kept": ("refdem/compiled/periodic_contacts.py",
                                         [("table[CELL_DIST][ended] = 0.0", "pass", 1)],
                                         "an ended contact keeps its cell distance (the reference's erase zeroes "
                                         "it), in the compiled periodic pass only"),
    "compiled_periodic_no_convective": ("refdem/compiled/newton.py",
                                        [("a = a + convective[b, k]", "a = a + 0.0 * convective[b, k]", 1)],
                                        "Newton in the cell without the convective term L_prev v (homoDeform = 2), "
                                        "in the compiled loop only"),
    "compiled_periodic_damping_total_velocity": ("refdem/compiled/newton.py",
                                                 [("u = vel[b, k] - mean_vel[b, k]", "u = vel[b, k]", 1)],
                                                 "the damping's sign from the total velocity instead of the "
                                                 "fluctuation v - L_prev x, in the compiled loop only"),
    # the periodic loop's compiled per-step work (caught by tests/periodic/test_compiled_cell.py)
    "compiled_nearest_image_zero_sign": ("refdem/compiled/periodic_cell.py",
                                         [("r = math.copysign(0.0, s)", "r = 0.0", 1)],
                                         "a zero cell distance always -0.0 (the reference's -round keeps the "
                                         "sign of s), in the compiled nearest image only"),
    "compiled_nearest_image_two_offsets": ("refdem/compiled/periodic_cell.py",
                                           [("for o1 in (-1.0, 0.0, 1.0):", "for o1 in (0.0, 1.0):", 1)],
                                           "the sheared cell's images searched over 18 neighbours, not 27, in the "
                                           "compiled nearest image only"),
    "compiled_stress_branch_sign": ("refdem/compiled/periodic_cell.py",
                                    [("l0 = (pos[i, 0] - pos[j, 0]) - shift[q, 0]",
                                      "l0 = (pos[i, 0] - pos[j, 0]) + shift[q, 0]", 1)],
                                    "the cell stress's branch with +H c on x, in the compiled sum only"),
    "compiled_stiffness_ks_as_kn": ("refdem/compiled/periodic_cell.py",
                                    [("total[k] += n * kn[p] + (1.0 - n) * ks[p]",
                                      "total[k] += n * kn[p] + (1.0 - n) * kn[p]", 1)],
                                    "the controller's mean stiffness with kn for ks, in the compiled sum only"),
    "compiled_pairwise_sum_sequential_block": ("refdem/compiled/periodic_cell.py",
                                               [("res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))",
                                                 "res = (((r0 + r1) + r2) + r3) + ((r4 + r5) + (r6 + r7))", 1)],
                                               "NumPy's pairwise summation combined in another order, in the "
                                               "compiled unbalanced force only"),
    "compiled_cell_check_without_deformation": ("refdem/compiled/checks.py",
                                                [("bound = 2.0 * math.sqrt(u_sq) + math.sqrt(deviation_sq) * reach",
                                                  "bound = 2.0 * math.sqrt(u_sq)", 1)],
                                                "the compiled re-search check of the periodic collider forgets the "
                                                "cell's own deformation"),
    "yade_friction_plus_1deg": (("yadebridge/runner/scene.py", "yadebridge/runner/tsc.py",
                                 "yadebridge/runner/shear.py", "yadebridge/runner/periodic.py"),
                                [('math.radians(m["friction_deg"])', 'math.radians(m["friction_deg"] + 1.0)', 2),
                                 ('math.radians(stage["friction_deg"])', 'math.radians(stage["friction_deg"] + 1.0)', 2)],
                                "YADE's friction angles (materials and stage changes) 1 degree too large"),
    # edges that break the layers of docs/architecture.md (caught by tests/test_layering.py)
    "layering_engine_imports_orchestration": ("refdem/run.py",
                                              [("from refdem.runner import Protocol, Runner,",
                                                "from demval.lab import is_lab  # noqa: F401\nfrom refdem.runner import Protocol, Runner,", 1)],
                                              "refdem imports demval's laboratory resolution"),
    "layering_contract_imports_h5py": ("demval/contract/run.py",
                                       [("from demval.contract.bodies import BodyState",
                                         "import h5py  # noqa: F401\nfrom demval.contract.bodies import BodyState", 1)],
                                       "the contract imports h5py"),
    "layering_import_inside_a_function": ("demval/lab.py",
                                          [("def is_lab(case) -> bool:\n",
                                            "def is_lab(case) -> bool:\n    from demval.sample import sample_of  # noqa: F401\n", 1)],
                                          "a first-party import inside a function"),
    "layering_import_cycle": ("demval/resolve.py",
                              [("from demval.results import read_results\n",
                                "from demval.results import read_results\nimport demval.lab  # noqa: F401,E402\n", 1)],
                              "demval.resolve imports demval.lab, which imports demval.resolve"),
    "layering_runner_imports_scipy": ("yadebridge/runner/measures.py",
                                      [("import numpy as np\n", "import numpy as np\nimport scipy  # noqa: F401\n", 1)],
                                      "the runner inside yade imports SciPy"),
}


def planted_copy(bug: str, dest) -> Path:
    """A copy of the project in ``dest`` with ``bug`` planted; -> ``dest``."""
    if bug not in SOURCE_BUGS:
        raise ValueError(f"unknown source bug {bug!r} (known: {', '.join(SOURCE_BUGS)})")
    dest = Path(dest)
    for name in COPIED:
        shutil.copytree(TOP / name, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    rels, edits, _ = SOURCE_BUGS[bug]
    rels = (rels,) if isinstance(rels, str) else rels
    texts = {rel: (dest / rel).read_text() for rel in rels}
    for old, new, count in edits:
        found = sum(text.count(old) for text in texts.values())
        if found != count:
            raise AssertionError(f"{', '.join(rels)}: {old!r} occurs {found} times, expected {count}: "
                                 f"update SOURCE_BUGS[{bug!r}]")
        texts = {rel: text.replace(old, new) for rel, text in texts.items()}
    for rel, text in texts.items():
        (dest / rel).write_text(text)
    return dest


def run_python(copy, code: str, env: dict | None = None, timeout: float = 900) -> subprocess.CompletedProcess:
    """Run ``code`` with the copy's packages first on the path (this interpreter, its site-packages)."""
    environ = {**os.environ, **(env or {}), "PYTHONPATH": str(copy)}
    return subprocess.run([sys.executable, "-c", code], cwd=copy, env=environ, capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)
