"""Job validation (pure Python; the schema's one home): :func:`validate_job` checks a job dict
against ``demval-yade-job/1`` and names the file, the field and the allowed range of the first
problem. The laboratory keys are checked by :mod:`.lab_schema`."""

import math
import os

from .formats import DOF_LETTERS, JOB_FORMAT, JobError, QUATERNION_NORM_TOL, SHAPES, TIMESTEPPERS
from .lab_schema import _validate_lab
from .mindlin import CONTACT_MODELS, MINDLIN_CONTACT_KEYS, _MINDLIN_DAMPING_KEYS


class _Checker:
    """Small helpers raising :class:`JobError` with '<source>: <field> ...' messages."""

    def __init__(self, source):
        self.source = source

    def fail(self, field, what, value):
        raise JobError("job file %s: %s %s, got %r" % (self.source, field, what, value))

    def keys(self, obj, field, required, optional=()):
        if not isinstance(obj, dict):
            self.fail(field, "must be a JSON object", obj)
        missing = [k for k in required if k not in obj]
        if missing:
            self.fail(field, "lacks the required key(s) %s" % ", ".join(missing), sorted(obj))
        unknown = sorted(set(obj) - set(required) - set(optional))
        if unknown:
            allowed = ", ".join(list(required) + list(optional))
            self.fail(field, "has unknown key(s) %s (allowed: %s)" % (", ".join(unknown), allowed),
                      sorted(obj))

    def number(self, value, field, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False):
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
              and math.isfinite(value))
        if ok:
            ok = ((value > lo if lo_open else value >= lo)
                  and (value < hi if hi_open else value <= hi))
        if not ok:
            rng = "%s%s, %s%s" % ("(" if lo_open else "[", lo, hi, ")" if hi_open else "]")
            self.fail(field, "must be a finite number in %s" % rng, value)
        return float(value)

    def integer(self, value, field, lo=0):
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= lo):
            self.fail(field, "must be an integer >= %d" % lo, value)
        return int(value)

    def boolean(self, value, field):
        if not isinstance(value, bool):
            self.fail(field, "must be true or false", value)
        return value

    def string(self, value, field):
        if not isinstance(value, str):
            self.fail(field, "must be a string", value)
        return value

    def vector(self, value, field, n=3, positive=False):
        if not (isinstance(value, (list, tuple)) and len(value) == n):
            self.fail(field, "must be a list of %d numbers" % n, value)
        return [self.number(v, "%s[%d]" % (field, k), lo=0.0 if positive else -math.inf,
                            lo_open=positive) for k, v in enumerate(value)]

    def unit_quaternion(self, value, field):
        q = self.vector(value, field, n=4)
        norm = math.sqrt(sum(c * c for c in q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            self.fail(field, "must be a unit quaternion [w, x, y, z] (| |q| - 1 | <= %g)"
                      % QUATERNION_NORM_TOL, value)
        return q

    def dofs(self, value, field):
        s = self.string(value, field)
        if any(c not in DOF_LETTERS for c in s) or len(set(s)) != len(s):
            self.fail(field, "must be a string of distinct letters from %r" % DOF_LETTERS, value)
        return s


_TOP_REQUIRED = ("format", "case_name", "materials", "bodies", "numerics", "run", "output_dir")
_MATERIAL_KEYS = ("name", "young", "stiffness_ratio", "friction_deg", "density")
_BODY_COMMON = ("shape", "center", "orientation", "velocity", "angular_velocity", "material",
                "blocked_dofs")
_CONTACT_KEYS = ("id1", "id2", "normal", "shear_force", "kn", "ks", "tan_phi")
#: optional keys of a material: contact moments and cohesion (CohFrictMat, yade-formulas §2.2)
_ROLLING_KEYS = ("alpha_kr", "alpha_ktw", "eta_roll", "eta_twist", "form")
_COHESION_KEYS = ("normal", "shear", "fragile", "set_on")
ROLLING_FORMS = ("total", "incremental")
COHESION_SET_ON = ("new_contacts", "initial")
#: optional keys of a restart contact of the moment law (refdem.physics_cohesive.MOMENT_FIELDS)
_MOMENT_CONTACT_KEYS = ("ori1_0", "ori2_0", "moment_bending", "moment_twist", "cohesive",
                        "normal_adhesion", "shear_adhesion", "fragile", "unp")
_NUMERICS_REQUIRED = ("dt", "timestepper", "damping", "damp_gravity", "gravity", "verlet_dist")
_RUN_REQUIRED = ("record_every", "record_bodies", "flush_every_s", "monitors")
_MONITOR_KEYS = ("check_every", "max_overlap_fraction", "energy_growth_factor")


def validate_job(job, source="<job>"):
    """Check a job dict against the ``demval-yade-job/1`` schema.

    Parameters
    ----------
    job : dict
        Parsed job file.
    source : str
        Name used in error messages (the job file path).

    Returns
    -------
    dict
        The same job with all numbers as floats/ints, ``contacts`` present (possibly empty),
        ``run.steps`` / ``run.duration`` / ``numerics.gsts_safety`` present (possibly None) and
        ``lab`` present (None, or the checked laboratory protocol of :func:`_validate_lab`).

    Raises
    ------
    JobError
        On the first problem, naming the file, the field and the allowed range.
    """
    c = _Checker(source)
    c.keys(job, "job", _TOP_REQUIRED, ("contacts", "lab", "contact"))
    if job["format"] != JOB_FORMAT:
        c.fail("format", "must be %r" % JOB_FORMAT, job["format"])
    out = {"format": JOB_FORMAT, "case_name": c.string(job["case_name"], "case_name")}

    mats = job["materials"]
    if not (isinstance(mats, list) and mats):
        c.fail("materials", "must be a non-empty list", mats)
    out["materials"] = []
    for k, m in enumerate(mats):
        f = "materials[%d]" % k
        # the linear law needs stiffness_ratio, Hertz-Mindlin poisson (_validate_contact_model)
        c.keys(m, f, _MATERIAL_KEYS[:2] + _MATERIAL_KEYS[3:],
               ("rolling", "cohesion") + _MATERIAL_LAW_KEYS)
        out["materials"].append({
            "rolling": _validate_rolling(c, m.get("rolling"), f + ".rolling"),
            "cohesion": _validate_cohesion(c, m.get("cohesion"), f + ".cohesion"),
            "name": c.string(m["name"], f + ".name"),
            "young": c.number(m["young"], f + ".young", lo=0.0, lo_open=True),
            **_validate_material_law_keys(c, m, f, contact_model_of(job)),
            "friction_deg": c.number(m["friction_deg"], f + ".friction_deg", 0.0, 90.0,
                                     hi_open=True),
            "density": c.number(m["density"], f + ".density", lo=0.0, lo_open=True),
        })
    out["contact"] = _validate_contact_model(c, job.get("contact"), out["materials"])

    for key, sub in (("form", "rolling"), ("set_on", "cohesion")):
        values = set(m[sub][key] for m in out["materials"] if m[sub] is not None)
        if len(values) > 1:
            c.fail("materials[*].%s.%s" % (sub, key), "must be the same for all materials",
                   sorted(values))

    bodies = job["bodies"]
    if not (isinstance(bodies, list) and bodies):
        c.fail("bodies", "must be a non-empty list", bodies)
    out["bodies"] = [_validate_body(c, b, k, len(mats)) for k, b in enumerate(bodies)]

    contacts = job.get("contacts", [])
    if contacts is None:
        contacts = []
    if not isinstance(contacts, list):
        c.fail("contacts", "must be a list", contacts)
    out["contacts"] = [_validate_contact(c, ct, k, len(bodies)) for k, ct in enumerate(contacts)]

    out["numerics"] = _validate_numerics(c, job["numerics"])
    has_lab = job.get("lab") is not None
    out["run"] = _validate_run(c, job["run"], lab=has_lab)
    out["lab"] = _validate_lab(c, job["lab"], out["bodies"]) if has_lab else None
    od = c.string(job["output_dir"], "output_dir")
    if not os.path.isabs(od):
        c.fail("output_dir", "must be an absolute path", od)
    out["output_dir"] = od
    return out


# ---- the contact law: linear (default) or Hertz-Mindlin (MindlinPhys) -------------------------
#: material keys of one law or the other; contact-model keys of a Hertz-Mindlin job
_MATERIAL_LAW_KEYS = ("stiffness_ratio", "poisson")



def contact_model_of(job):
    """The contact model of a (raw or validated) job: ``job["contact"]["model"]`` or "linear"."""
    contact = job.get("contact") if isinstance(job, dict) else None
    return contact.get("model", "linear") if isinstance(contact, dict) else "linear"


def _validate_material_law_keys(c, m, f, model):
    """stiffness_ratio (linear law) or poisson (Hertz-Mindlin), the other one refused."""
    needed, other = ("poisson", "stiffness_ratio") if model == "hertz_mindlin" else \
        ("stiffness_ratio", "poisson")
    if other in m:
        c.fail(f + "." + other, "is not allowed with contact model %r (it needs %s)" % (model, needed),
               m[other])
    if needed not in m:
        c.fail(f, "lacks the key %s (required by contact model %r)" % (needed, model), sorted(m))
    if needed == "poisson":
        return {"poisson": c.number(m["poisson"], f + ".poisson", -1.0, 0.5, lo_open=True)}
    # poisson = 0 gives ks = 0/0 = NaN in Ip2_FrictMat_FrictMat_FrictPhys (yade-formulas §2.1)
    return {"stiffness_ratio": c.number(m["stiffness_ratio"], f + ".stiffness_ratio", lo=0.0, lo_open=True)}


def _validate_contact_model(c, contact, materials):
    """``contact`` = {"model": "linear" | "hertz_mindlin", damping keys of one family}; None = linear."""
    if contact is None:
        return {"model": "linear"}
    c.keys(contact, "contact", ("model",), _MINDLIN_DAMPING_KEYS)
    model = contact["model"]
    if model not in CONTACT_MODELS:
        c.fail("contact.model", "must be one of %s" % ", ".join(CONTACT_MODELS), model)
    out = {"model": model}
    given = [k for k in _MINDLIN_DAMPING_KEYS if k in contact]
    if given and model != "hertz_mindlin":
        c.fail("contact." + given[0], "is only allowed with contact model 'hertz_mindlin'", contact[given[0]])
    if any(k.startswith("restitution") for k in given) and any(k.startswith("beta") for k in given):
        c.fail("contact", "mixes restitution and beta damping keys (give one family)", sorted(given))
    for k in given:
        lo, hi = (0.05, 1.0) if k.startswith("restitution") else (0.0, 10.0)
        out[k] = c.number(contact[k], "contact." + k, lo, hi)
    if model == "hertz_mindlin" and any(m["rolling"] is not None or m["cohesion"] is not None
                                        for m in materials):
        c.fail("materials", "have rolling or cohesion blocks, not allowed with contact model "
               "'hertz_mindlin'", [m["name"] for m in materials])
    return out



def _validate_body(c, b, k, n_materials):
    f = "bodies[%d]" % k
    if not isinstance(b, dict):
        c.fail(f, "must be a JSON object", b)
    shape = b.get("shape")
    if shape not in SHAPES:
        c.fail(f + ".shape", "must be one of %s" % ", ".join(SHAPES), shape)
    size_key = "radius" if shape == "sphere" else "half_size"
    c.keys(b, f, _BODY_COMMON + (size_key,), () if shape == "sphere" else ("angular_momentum",))
    out = {
        "shape": shape,
        "center": c.vector(b["center"], f + ".center"),
        "orientation": c.unit_quaternion(b["orientation"], f + ".orientation"),
        "velocity": c.vector(b["velocity"], f + ".velocity"),
        "angular_velocity": c.vector(b["angular_velocity"], f + ".angular_velocity"),
        "material": c.integer(b["material"], f + ".material"),
        "blocked_dofs": c.dofs(b["blocked_dofs"], f + ".blocked_dofs"),
    }
    if out["material"] >= n_materials:
        c.fail(f + ".material", "must be an index into materials (0..%d)" % (n_materials - 1),
               out["material"])
    if shape == "sphere":
        out["radius"] = c.number(b["radius"], f + ".radius", lo=0.0, lo_open=True)
    else:
        out["half_size"] = c.vector(b["half_size"], f + ".half_size", positive=True)
        if b.get("angular_momentum") is not None:
            out["angular_momentum"] = c.vector(b["angular_momentum"], f + ".angular_momentum")
    return out


def _validate_rolling(c, r, f):
    """None, or the checked rolling block (eta_* None = elastic)."""
    if r is None:
        return None
    c.keys(r, f, ("alpha_kr", "alpha_ktw", "form"), ("eta_roll", "eta_twist"))
    out = {"alpha_kr": c.number(r["alpha_kr"], f + ".alpha_kr", lo=0.0, lo_open=True),
           "alpha_ktw": c.number(r["alpha_ktw"], f + ".alpha_ktw", lo=0.0, lo_open=True)}
    for key in ("eta_roll", "eta_twist"):
        out[key] = None if r.get(key) is None else c.number(r[key], f + "." + key, lo=0.0)
    if r["form"] not in ROLLING_FORMS:
        c.fail(f + ".form", "must be one of %s" % ", ".join(ROLLING_FORMS), r["form"])
    out["form"] = r["form"]
    return out


def _validate_cohesion(c, co, f):
    """None, or the checked cohesion block."""
    if co is None:
        return None
    c.keys(co, f, _COHESION_KEYS)
    if co["set_on"] not in COHESION_SET_ON:
        c.fail(f + ".set_on", "must be one of %s" % ", ".join(COHESION_SET_ON), co["set_on"])
    return {"normal": c.number(co["normal"], f + ".normal", lo=0.0),
            "shear": c.number(co["shear"], f + ".shear", lo=0.0),
            "fragile": c.boolean(co["fragile"], f + ".fragile"), "set_on": co["set_on"]}


def _validate_contact(c, ct, k, n_bodies):
    f = "contacts[%d]" % k
    c.keys(ct, f, _CONTACT_KEYS, _MOMENT_CONTACT_KEYS + MINDLIN_CONTACT_KEYS)
    out = {"id1": c.integer(ct["id1"], f + ".id1"), "id2": c.integer(ct["id2"], f + ".id2")}
    for key in ("id1", "id2"):
        if out[key] >= n_bodies:
            c.fail(f + "." + key, "must be a body index (0..%d)" % (n_bodies - 1), out[key])
    if out["id1"] == out["id2"]:
        c.fail(f + ".id2", "must differ from id1", out["id2"])
    out["normal"] = c.vector(ct["normal"], f + ".normal")
    if abs(math.sqrt(sum(v * v for v in out["normal"])) - 1.0) > 1e-6:
        c.fail(f + ".normal", "must be a unit vector", ct["normal"])
    out["shear_force"] = c.vector(ct["shear_force"], f + ".shear_force")
    out["kn"] = c.number(ct["kn"], f + ".kn", lo=0.0, lo_open=True)
    out["ks"] = c.number(ct["ks"], f + ".ks", lo=0.0, lo_open=True)
    out["tan_phi"] = c.number(ct["tan_phi"], f + ".tan_phi", lo=0.0)
    for key in _MOMENT_CONTACT_KEYS:
        if key in ct:
            n = {"ori1_0": 4, "ori2_0": 4, "moment_bending": 3, "moment_twist": 3}.get(key)
            out[key] = c.vector(ct[key], f + "." + key, n=n) if n else c.number(ct[key], f + "." + key)
    for key in MINDLIN_CONTACT_KEYS:
        if key in ct:
            out[key] = (c.vector(ct[key], f + "." + key) if key == "shear_elastic"
                        else c.number(ct[key], f + "." + key, lo=0.0, lo_open=True))
    return out


def _validate_numerics(c, n):
    c.keys(n, "numerics", _NUMERICS_REQUIRED, ("gsts_safety",))
    out = {
        "dt": c.number(n["dt"], "numerics.dt", lo=0.0, lo_open=True),
        "timestepper": n["timestepper"],
        "damping": c.number(n["damping"], "numerics.damping", 0.0, 1.0, hi_open=True),
        "damp_gravity": c.boolean(n["damp_gravity"], "numerics.damp_gravity"),
        "gravity": c.vector(n["gravity"], "numerics.gravity"),
        "verlet_dist": c.number(n["verlet_dist"], "numerics.verlet_dist"),
        "gsts_safety": None,
    }
    if out["timestepper"] not in TIMESTEPPERS:
        c.fail("numerics.timestepper", "must be one of %s" % ", ".join(TIMESTEPPERS),
               out["timestepper"])
    if out["timestepper"] == "global_stiffness":
        if n.get("gsts_safety") is None:
            c.fail("numerics.gsts_safety", "is required with timestepper 'global_stiffness'", None)
        # up to 10 as the case's dt_factor: stability sweeps go past the critical value on purpose
        out["gsts_safety"] = c.number(n["gsts_safety"], "numerics.gsts_safety", 0.0, 10.0,
                                      lo_open=True)
    return out


def _validate_run(c, r, lab=False):
    c.keys(r, "run", _RUN_REQUIRED, ("steps", "duration"))
    steps, duration = r.get("steps"), r.get("duration")
    if lab:
        # the stages set the length; an integer run.steps is an overall cap
        if duration is not None:
            c.fail("run.duration", "must be null in a laboratory job (the stages set the length; "
                   "run.steps may cap it)", duration)
    elif (steps is None) == (duration is None):
        c.fail("run", "needs exactly one of steps / duration (the other null or absent)",
               {"steps": steps, "duration": duration})
    out = {
        "steps": None if steps is None else c.integer(steps, "run.steps"),
        "duration": None if duration is None else c.number(duration, "run.duration", lo=0.0,
                                                           lo_open=True),
        "record_every": c.integer(r["record_every"], "run.record_every", lo=1),
        "record_bodies": c.boolean(r["record_bodies"], "run.record_bodies"),
        "flush_every_s": c.number(r["flush_every_s"], "run.flush_every_s", lo=0.0, lo_open=True),
    }
    m = r["monitors"]
    c.keys(m, "run.monitors", _MONITOR_KEYS)
    out["monitors"] = {
        "check_every": c.integer(m["check_every"], "run.monitors.check_every", lo=1),
        "max_overlap_fraction": c.number(m["max_overlap_fraction"],
                                         "run.monitors.max_overlap_fraction", lo=0.0, lo_open=True),
        "energy_growth_factor": c.number(m["energy_growth_factor"],
                                         "run.monitors.energy_growth_factor", lo=1.0, lo_open=True),
    }
    return out
