"""The run inside YADE: :class:`Run` drives one job (records, monitors, laboratory driver, outputs),
:func:`main` builds the scene and runs it. Started by path through ``__main__.py`` (see the package
docstring).
"""

import gc
import json
import math
import os
import sys
import threading
import time
import traceback

import numpy as np

from .files import _json_float, _json_list, save_npz_atomic, write_json_atomic
from .formats import (EXIT_BAD_JOB, FINAL_STATE_FILE, FINAL_STATE_FORMAT, JobError, PROGRESS_TAG,
                      RECORDS_FILE, SUMMARY_FILE, SUMMARY_FORMAT)
from .lab_schema import LAB_DIAGNOSTIC_KEYS, LAB_SERIES_KEYS, STOP_REASONS
from .measures import EscapeDomain, elastic_energies, kinetic_energy, rolling_elastic_energy
from .mindlin import (MINDLIN_ENERGY_KEYS, MINDLIN_LAW_LABEL, find_law_functor,
                      hertz_elastic_energies, mindlin_arrays, mindlin_energies,
                      mindlin_restart_arrays)
from .records import Monitor, Recorder
from .scene import (apply_disc_masses, make_bodies, make_engines, make_materials,
                    make_restart_contacts, mass_inertia, moment_settings, uses_moment_law)
from .schema import contact_model_of, validate_job
from .shear import ShearDriver
from .state import body_arrays, contact_arrays, moment_arrays, moment_restart_arrays
from .tsc import LabDriver


def close_remote_servers():
    """Shut down the TCP prompt and XML-RPC servers ``/usr/bin/yade`` started; return their ports.

    They are found as ``socketserver.BaseServer`` instances among the live objects. ``shutdown``
    waits for the serving thread's next poll (<= 0.5 s), so it runs in a background thread.
    """
    import gc
    import socketserver
    servers = [o for o in gc.get_objects() if isinstance(o, socketserver.BaseServer)]
    ports = [int(s.server_address[1]) for s in servers]

    def _stop():
        for s in servers:
            try:
                s.shutdown()
                s.server_close()
            except Exception:       # closing is best effort; the process exits anyway
                pass
    threading.Thread(target=_stop, daemon=True).start()
    return ports



class Run:
    """Drives one job inside YADE; :meth:`on_step` is called by the PyRunner after every step."""

    def __init__(self, yw, job, job_path, utils=None):
        self.O = yw.Omega()
        self.job = job
        self.job_path = job_path
        self.run_cfg = job["run"]
        self.out_dir = job["output_dir"]
        self.t_start = time.monotonic()
        self.status, self.message = "ok", ""
        self.error = None
        driver = ShearDriver if job.get("lab") is not None and job["lab"]["kind"] == "shear" else LabDriver
        self.lab = driver(yw, utils, job) if job.get("lab") is not None else None
        extra = getattr(self.lab, "series_keys", LAB_SERIES_KEYS + LAB_DIAGNOSTIC_KEYS) if self.lab is not None else ()
        self.moment_form = moment_settings(job)[0] if uses_moment_law(job) else None
        self.mindlin = contact_model_of(job) == "hertz_mindlin"
        if self.moment_form is not None:
            extra = ("elastic_energy_rolling",) + tuple(extra)
        self.recorder = Recorder(self.run_cfg["record_bodies"], extra_keys=extra)
        n = len(job["bodies"])
        self.mass, self.inertia = mass_inertia(self.O)
        blocked = [b["blocked_dofs"] for b in job["bodies"]]
        lin = np.array([[a in d for a in "xyz"] for d in blocked], dtype=bool).reshape(n, 3)
        rot = np.array([[a in d for a in "XYZ"] for d in blocked], dtype=bool).reshape(n, 3)
        self.monitor = Monitor(self.run_cfg["monitors"], lin, rot)
        self.monitor.domain = EscapeDomain(job["bodies"])
        self.last_flush = self.last_progress = time.monotonic()
        self.finished = False

    # -- progress and totals -----------------------------------------------------------------
    def total_steps(self, step, t):
        if self.lab is not None:
            total = self.lab.protocol.max_total_steps(step)
            cap = self.run_cfg["steps"]
            return total if cap is None else min(total, cap)
        if self.run_cfg["steps"] is not None:
            return self.run_cfg["steps"]
        remaining = max(self.run_cfg["duration"] - t, 0.0) / self.O.dt
        return step + int(math.ceil(remaining - 1e-9))

    def progress(self, step, t, force=False):
        now = time.monotonic()
        if force or now - self.last_progress >= 1.0:
            print("%s %d %d" % (PROGRESS_TAG, step, self.total_steps(step, t)), flush=True)
            self.last_progress = now

    # -- one record --------------------------------------------------------------------------
    def snapshot(self, step, t, dt, initial=False):
        """Read the state; return (series, energies, bodies, contacts)."""
        bodies = body_arrays(self.O, with_forces=not initial)
        contacts = contact_arrays(self.O)
        if self.lab is not None and self.lab.grows:      # growParticles scales m and I
            self.mass, self.inertia = mass_inertia(self.O)
        # as refdem: only free DOFs count, imposed motions are the boundary's business
        m = self.monitor
        e_tr, e_rot = kinetic_energy(self.mass, self.inertia, np.where(m.blocked_lin, 0.0, bodies["vel"]),
                                     np.where(m.blocked_rot, 0.0, bodies["angvel"]), bodies["orientation"])
        fn = contacts["fn"]
        if initial:   # no law has run yet: Fn = kn max(un, 0) n from the current overlap
            fn = (contacts["kn"] * np.maximum(contacts["un"], 0.0))[:, None] * contacts["normal"]
        if self.mindlin:
            kno, un, shear_elastic = mindlin_arrays(self.O)
            e_n, e_s = hertz_elastic_energies(kno, un, shear_elastic, contacts["ks"])
        else:
            e_n, e_s = elastic_energies(contacts["kn"], contacts["ks"], fn, contacts["fs"])
        series = {"time": t, "step": step, "dt": dt, "kinetic_energy": e_tr + e_rot,
                  "elastic_energy_normal": e_n, "elastic_energy_shear": e_s,
                  "n_contacts": len(contacts["kn"])}
        if self.moment_form is not None:
            series["elastic_energy_rolling"] = (0.0 if initial else rolling_elastic_energy(
                self.moment_form, moment_arrays(self.O)))
        if self.lab is not None:
            series.update(self.lab.series(bodies, contacts, self.mass, initial=initial))
        energies = dict(self.O.energy.items()) if self.O.trackEnergy else {}
        if self.mindlin:
            law = find_law_functor(self.O, MINDLIN_LAW_LABEL)
            energies.update(mindlin_energies(law) if law is not None and not initial
                            else dict.fromkeys(MINDLIN_ENERGY_KEYS, 0.0))
        return series, energies, bodies, contacts

    def record_initial(self):
        t, dt = self.O.time, self.O.dt
        series, energies, bodies, contacts = self.snapshot(0, t, dt, initial=True)
        self.recorder.add(series, energies, bodies)
        self.monitor.start(series["kinetic_energy"],
                           series["elastic_energy_normal"] + series["elastic_energy_shear"])
        msg = self.monitor.check(0, dt, bodies, contacts, series["kinetic_energy"], 0.0)
        self.progress(0, t, force=True)
        if msg is not None:
            self.status, self.message = "unstable", msg

    def is_final(self, step, t):
        """End of the run by its length (laboratory runs: only the optional run.steps cap)."""
        if self.lab is not None:
            return self.run_cfg["steps"] is not None and step >= self.run_cfg["steps"]
        if self.run_cfg["steps"] is not None:
            return step >= self.run_cfg["steps"]
        return t >= self.run_cfg["duration"] - 1e-6 * self.O.dt

    # -- PyRunner hook -----------------------------------------------------------------------
    def on_step(self):
        try:
            self._on_step()
        except BaseException as exc:   # keep the traceback; main() writes what exists, exits 1
            self.error = (exc, traceback.format_exc())
            self.pause()

    def pause(self):
        """Stop the loop after the current iteration; :meth:`wait_stopped` waits for that end."""
        self.paused_at = int(self.O.iter) + 1
        self.O.pause()

    def wait_stopped(self, timeout_s=60.0):
        """Wait until the iteration that called :meth:`pause` has really finished.

        ``O.pause()`` only clears the loop's running flag, and ``O.run(-1, True)`` returns as soon as
        it sees the flag cleared (it polls every 40 ms), possibly while the worker thread still runs
        the engines after the PyRunner (Newton) and increments ``O.iter``: reading the state then
        races with the step (seen once in ~10^2 runs as "run ended at step N-1").
        """
        target = getattr(self, "paused_at", None)
        deadline = time.monotonic() + timeout_s
        while target is not None and int(self.O.iter) < target and time.monotonic() < deadline:
            time.sleep(0.001)

    def _on_step(self):
        O = self.O
        step, t, dt = O.iter + 1, O.time + O.dt, O.dt
        reason = None
        if self.lab is not None:
            reason = self.lab.stop_reason(step, int(O.iter))
            final = (reason is not None and self.lab.protocol.is_last) or self.is_final(step, t)
            is_record = final or reason is not None or self.lab.protocol.is_record_step(step)
        else:
            final = self.is_final(step, t)
            is_record = final or step % self.run_cfg["record_every"] == 0
        is_check = is_record or step == 1 or step % self.monitor.check_every == 0
        if is_check:
            series, energies, bodies, contacts = self.snapshot(step, t, dt)
            e_el = series["elastic_energy_normal"] + series["elastic_energy_shear"]
            if self.lab is not None:
                self.monitor.w_extra = self.lab.energy_input_bound(e_el, energies)
            msg = self.monitor.check(step, dt, bodies, contacts, series["kinetic_energy"],
                                     energies.get("gravWork", 0.0), e_el)
            if msg is not None:
                self.status, self.message = "unstable", msg
                final = is_record = True
                reason = "unstable"
            if is_record:
                self.recorder.add(series, energies, bodies)
        if self.lab is not None and (reason is not None or final):
            self.end_lab_stage(step, reason or "run.steps", final)
        if final:
            self.finished = True
            self.pause()
        self.progress(step, t)
        if time.monotonic() - self.last_flush >= self.run_cfg["flush_every_s"]:
            self.flush()

    def end_lab_stage(self, step, reason, final):
        """Close the current stage after ``step``; unless the run ends, start the next one (its
        TSC settings and friction act from the next step on)."""
        settings = self.lab.tsc_settings()
        if self.lab.protocol.end_stage(step, reason, run_ends=final) is not None:
            self.lab.apply_stage()
        self.lab.protocol.log[-1]["tsc"] = settings

    # -- outputs -----------------------------------------------------------------------------
    def flush(self):
        save_npz_atomic(os.path.join(self.out_dir, RECORDS_FILE), self.recorder.arrays())
        self.last_flush = time.monotonic()

    def write_final_state(self):
        O = self.O
        bodies = body_arrays(O, with_forces=False)
        out_bodies = []
        for k, b in enumerate(self.job["bodies"]):
            d = {"id": k, "shape": b["shape"], "pos": _json_list(bodies["pos"][k]),
                 "vel": _json_list(bodies["vel"][k]), "angvel": _json_list(bodies["angvel"][k]),
                 "orientation": _json_list(bodies["orientation"][k]),
                 "blocked_dofs": b["blocked_dofs"], "material": b["material"]}
            if b["shape"] == "sphere":
                d["radius"] = _json_float(O.bodies[k].shape.radius)
            else:
                d["half_size"] = _json_list(O.bodies[k].shape.extents)
                d["angular_momentum"] = _json_list(O.bodies[k].state.angMom)
            out_bodies.append(d)
        c = contact_arrays(O)
        out_contacts = [{
            "id1": int(c["id1"][k]), "id2": int(c["id2"][k]),
            "normal": _json_list(c["normal"][k]), "shear_force": _json_list(c["fs"][k]),
            "normal_force": _json_list(c["fn"][k]),
            "kn": _json_float(c["kn"][k]), "ks": _json_float(c["ks"][k]),
            "tan_phi": _json_float(c["tan_phi"][k]),
            "penetration_depth": _json_float(c["un"][k]),
            "contact_point": _json_list(c["point"][k]),
        } for k in range(len(c["kn"]))]
        if self.mindlin:   # the Hertz-Mindlin history, for restarts (either engine)
            m = mindlin_restart_arrays(O)
            for k, ct in enumerate(out_contacts):
                ct.update({key: (_json_list(v[k]) if v.ndim > 1 else _json_float(v[k])) for key, v in m.items()})
        if self.moment_form is not None:   # the moment-law history, for restarts (either engine)
            m = moment_restart_arrays(O, self.moment_form)
            for k, ct in enumerate(out_contacts):
                ct.update({key: (_json_list(v[k]) if v.ndim > 1 else _json_float(v[k])) for key, v in m.items()})
        # friction angles as they are now (a laboratory stage may have changed them)
        materials = [{"name": m["name"], "friction_rad": _json_float(O.materials[k].frictionAngle)}
                     for k, m in enumerate(self.job["materials"])]
        write_json_atomic(os.path.join(self.out_dir, FINAL_STATE_FILE), {
            "format": FINAL_STATE_FORMAT, "case_name": self.job["case_name"],
            "step": int(O.iter), "time": _json_float(O.time), "dt": _json_float(O.dt),
            "materials": materials, "bodies": out_bodies, "contacts": out_contacts})

    def write_summary(self, threads, remote_ports):
        import yade.config
        O = self.O
        if self.lab is not None and self.status == "ok" and not self.message:
            self.message = "; ".join(e["note"] for e in self.lab.protocol.log if "note" in e)
        write_json_atomic(os.path.join(self.out_dir, SUMMARY_FILE), {
            "format": SUMMARY_FORMAT, "case_name": self.job["case_name"],
            "material_names": [m["name"] for m in self.job["materials"]],
            "status": self.status, "message": self.message,
            "steps": int(O.iter), "time": _json_float(O.time), "dt": _json_float(O.dt),
            "n_records": len(self.recorder),
            "wall_time_s": time.monotonic() - self.t_start,
            "yade_version": str(yade.config.version), "threads": threads,
            "reproducible": threads == 1, "remote_ports_closed": remote_ports,
            "job_file": os.path.abspath(self.job_path),
            **({"lab": self.lab_summary()} if self.lab is not None else {})})

    def lab_summary(self):
        """Kind and the stages as run: index, name, start/end step, reason (and note)."""
        return {"kind": self.job["lab"]["kind"], "stages": list(self.lab.protocol.log),
                "stages_completed": sum(1 for e in self.lab.protocol.log
                                        if e["reason"] in STOP_REASONS)}


_RUN = None


def demval_step():
    """The PyRunner command target (constant command string, see module docstring)."""
    _RUN.on_step()


def load_job(path):
    """Read and validate a job file; raises JobError (also for unreadable JSON)."""
    try:
        with open(path, "r", encoding="utf-8") as fh:
            raw = json.load(fh)
    except (OSError, ValueError) as exc:
        raise JobError("job file %s: cannot be read as JSON: %s" % (path, exc))
    return validate_job(raw, source=path)


def main(argv):
    """Entry point inside yade: ``argv = [__main__.py, job.json]``. Returns the exit code."""
    global _RUN
    if len(argv) != 2:
        sys.stderr.write("usage: yade -j1 -x -n yadebridge/runner/__main__.py job.json\n")
        return EXIT_BAD_JOB
    remote_ports = close_remote_servers()
    try:
        job = load_job(argv[1])
        if not os.path.isdir(job["output_dir"]):
            raise JobError("job file %s: output_dir %r is not an existing directory"
                           % (argv[1], job["output_dir"]))
    except JobError as exc:
        sys.stderr.write("demval runner: %s\n" % exc)
        return EXIT_BAD_JOB

    import yade.wrapper as yw
    from yade import utils
    from yade.minieigenHP import Quaternion, Vector3
    O = yw.Omega()
    threads = int(os.environ.get("OMP_NUM_THREADS", "1"))

    O.reset()
    make_bodies(yw, utils, Vector3, Quaternion, job["bodies"],
                make_materials(yw, job["materials"]))
    if job["lab"] is not None and job["lab"]["disc_mass"]:
        apply_disc_masses(O, job)
    O.engines = make_engines(yw, job)
    make_restart_contacts(yw, utils, Vector3, job["contacts"])
    O.dt = job["numerics"]["dt"]
    O.trackEnergy = True

    _RUN = run = Run(yw, job, argv[1], utils)
    if run.lab is not None:
        run.lab.apply_stage()          # the first stage's friction change, before step 1
    # The ~10^5 objects alive now (modules, scene wrappers) live until the end; keeping them out
    # of the cyclic garbage collector's scans halves the cost of a record (measured: 35 -> 18 ms
    # for 1000 spheres and 2400 contacts).
    gc.freeze()
    # the PyRunner executes its command in __main__'s namespace; make the hook reachable there
    sys.modules["__main__"].__dict__["demval_step"] = demval_step
    try:
        run.record_initial()
        if run.status == "ok" and not run.is_final(0, O.time):
            if job["run"]["steps"] is not None and run.lab is None:
                O.run(job["run"]["steps"], True)
            else:
                O.run(-1, True)
            run.wait_stopped()
        if run.error is not None:
            raise run.error[0]
        if run.recorder.last_step != int(O.iter):     # e.g. steps == 0 after the initial record
            if int(O.iter) != 0:
                raise RuntimeError("run ended at step %d without a final record" % O.iter)
        run.flush()
        run.write_final_state()
        run.write_summary(threads, remote_ports)
        if hasattr(run.lab, "cleanup"):
            run.lab.cleanup(job["output_dir"])
        run.progress(int(O.iter), O.time, force=True)
        return 0
    except BaseException:
        if run.error is not None:
            sys.stderr.write(run.error[1])
        else:
            traceback.print_exc()
        try:
            run.flush()
            run.status = "error"
            run.message = "runner error: see the log"
            run.write_summary(threads, remote_ports)
        except Exception:
            traceback.print_exc()
        return 1
