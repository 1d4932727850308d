"""Laboratory protocol: the schema of the job key "lab" (triaxial, biaxial and shear box; see
:mod:`.tsc`, "Laboratory runs", and :mod:`.shear`, "Simple-shear box")."""


from .formats import DOF_LETTERS


LAB_KINDS = ("triaxial", "biaxial")
#: wall names in TriaxialStressController's internal order (yade-formulas §7.1)
LAB_WALLS = ("left", "right", "bottom", "top", "back", "front")
#: axis (0 = x, 1 = y, 2 = z) of each wall of LAB_WALLS
LAB_WALL_AXIS = (0, 0, 1, 1, 2, 2)
LAB_METHODS = ("walls", "growth")
#: per-axis controls; "idle" only for the z axis of a biaxial test
AXIS_CONTROLS = ("stress", "strain_rate", "idle")
#: why a stage ended, in the order the rules are tried
STOP_REASONS = ("steps", "axial_strain", "shear_strain", "unbalanced", "max_steps")
#: TSC defaults of the growth multipliers (pkg/dem/TriaxialStressController.hpp)
TSC_MAX_MULTIPLIER = 1.001
TSC_FINAL_MAX_MULTIPLIER = 1.00001
#: series a laboratory run records besides SERIES_KEYS, each (R,), compression positive
LAB_SERIES_KEYS = ("stage", "strain_x", "strain_y", "strain_z", "strain_axial", "strain_lateral",
                   "strain_vol", "stress_xx", "stress_yy", "stress_zz", "q", "p", "porosity",
                   "coordination", "unbalanced", "lw_xx", "lw_yy", "lw_zz", "lw_xy", "lw_xz",
                   "lw_yz")
#: YADE's own unbalancedForce() at the same records (a cross-check of the "unbalanced" series)
LAB_DIAGNOSTIC_KEYS = ("yade_unbalanced_force",)
#: relative tolerance on thickness == 2 half_size of a wall along its axis
WALL_THICKNESS_RTOL = 1e-9

_LAB_KEYS = ("kind", "walls", "thickness", "stress_update_every", "stages")
_STAGE_REQUIRED = ("name", "control", "method", "max_vel", "stress_damping", "strain_damping",
                   "record_every", "stop")
_STAGE_OPTIONAL = ("max_multiplier", "final_max_multiplier", "friction_deg")
_STOP_OPTIONAL = ("steps", "axial_strain", "unbalanced", "stress_tolerance")


def _validate_lab(c, lab, bodies):
    """Check the laboratory protocol (lab contract of issue 4) against the job's bodies.

    Returns a dict with the same keys plus ``wall_ids`` (6 body ids in :data:`LAB_WALLS` order),
    every stage complete (optional keys filled: multipliers with TSC's defaults, absent
    ``friction_deg`` and stop rules as None) and ``disc_mass`` (bool, default False).
    """
    if isinstance(lab, dict) and lab.get("kind") == "shear":
        return _validate_shear_lab(c, lab, bodies)
    c.keys(lab, "lab", _LAB_KEYS, ("disc_mass",))
    kind = lab["kind"]
    if kind not in LAB_KINDS:
        c.fail("lab.kind", "must be one of %s" % ", ".join(LAB_KINDS), kind)
    out = {"kind": kind,
           "thickness": c.number(lab["thickness"], "lab.thickness", lo=0.0, lo_open=True),
           "stress_update_every": c.integer(lab["stress_update_every"],
                                            "lab.stress_update_every", lo=1),
           "disc_mass": c.boolean(lab.get("disc_mass", False), "lab.disc_mass")}
    if out["disc_mass"] and kind != "biaxial":
        c.fail("lab.disc_mass", "is only allowed for kind 'biaxial'", True)
    out["walls"], out["wall_ids"] = _validate_lab_walls(c, lab["walls"], bodies, out["thickness"])
    spheres = [k for k, b in enumerate(bodies) if b["shape"] == "sphere"]
    if not spheres:
        c.fail("bodies", "must contain at least one sphere in a laboratory job", len(bodies))
    if kind == "biaxial":
        for k in spheres:
            if not all(d in bodies[k]["blocked_dofs"] for d in "zXY"):
                c.fail("bodies[%d].blocked_dofs" % k, "must block z, X and Y in a biaxial test "
                       "(spheres move in the x-y plane and spin about z)",
                       bodies[k]["blocked_dofs"])
    stages = lab["stages"]
    if not (isinstance(stages, list) and stages):
        c.fail("lab.stages", "must be a non-empty list", stages)
    out["stages"] = [_validate_stage(c, st, "lab.stages[%d]" % k, kind)
                     for k, st in enumerate(stages)]
    return out


def _validate_lab_walls(c, walls, bodies, thickness):
    c.keys(walls, "lab.walls", LAB_WALLS)
    ids = [c.integer(walls[name], "lab.walls." + name) for name in LAB_WALLS]
    for name, i in zip(LAB_WALLS, ids):
        f = "lab.walls." + name
        if i >= len(bodies):
            c.fail(f, "must be a body index (0..%d)" % (len(bodies) - 1), i)
        b = bodies[i]
        if b["shape"] != "box":
            c.fail(f, "must be the id of a box (body %d is a %s)" % (i, b["shape"]), i)
        if sorted(b["blocked_dofs"]) != sorted(DOF_LETTERS):
            c.fail("bodies[%d].blocked_dofs" % i, "must be 'xyzXYZ' for the %s wall" % name,
                   b["blocked_dofs"])
        if max(abs(b["orientation"][0]) - 1.0, *map(abs, b["orientation"][1:])) > 1e-12:
            c.fail("bodies[%d].orientation" % i, "must be [1, 0, 0, 0] (axis-aligned %s wall)"
                   % name, b["orientation"])
        half = b["half_size"][LAB_WALL_AXIS[LAB_WALLS.index(name)]]
        if abs(2.0 * half - thickness) > WALL_THICKNESS_RTOL * thickness:
            c.fail("lab.thickness", "must equal 2 x half_size of the %s wall along its axis "
                   "(%r)" % (name, 2.0 * half), thickness)
    if len(set(ids)) != 6:
        c.fail("lab.walls", "must name 6 different bodies", walls)
    for a, (lo, hi) in enumerate(((0, 1), (2, 3), (4, 5))):
        inner = bodies[ids[hi]]["center"][a] - bodies[ids[lo]]["center"][a] - thickness
        if not inner > 0.0:
            c.fail("lab.walls", "%s/%s: centre distance minus thickness along %s must be > 0"
                   % (LAB_WALLS[lo], LAB_WALLS[hi], "xyz"[a]), inner)
    return {name: i for name, i in zip(LAB_WALLS, ids)}, ids


def _validate_stage(c, st, f, kind):
    c.keys(st, f, _STAGE_REQUIRED, _STAGE_OPTIONAL)
    out = {"name": c.string(st["name"], f + ".name")}
    ctrl = st["control"]
    if not (isinstance(ctrl, list) and len(ctrl) == 3):
        c.fail(f + ".control", "must be a list of 3 [kind, value] pairs (axes x, y, z)", ctrl)
    out["control"] = []
    for a, pair in enumerate(ctrl):
        fa = "%s.control[%d]" % (f, a)
        if not (isinstance(pair, list) and len(pair) == 2):
            c.fail(fa, "must be a [kind, value] pair", pair)
        what = pair[0]
        idle_axis = kind == "biaxial" and a == 2
        if idle_axis:
            if what != "idle":
                c.fail(fa, "must be ['idle', 0] (the z walls of a biaxial test never move)", pair)
            value = c.number(pair[1], fa + "[1]", 0.0, 0.0)
        elif what == "stress":
            value = c.number(pair[1], fa + "[1]", lo=0.0, lo_open=True)   # [Pa], compression +
        elif what == "strain_rate":
            value = c.number(pair[1], fa + "[1]")                       # [1/s], compression +
        else:
            c.fail(fa + "[0]", "must be 'stress' or 'strain_rate' for axis %s of a %s test"
                   % ("xyz"[a], kind), what)
        out["control"].append([what, value])
    method = st["method"]
    if method not in LAB_METHODS:
        c.fail(f + ".method", "must be one of %s" % ", ".join(LAB_METHODS), method)
    if method == "growth" and any(w == "strain_rate" for w, _ in out["control"]):
        c.fail(f + ".method", "'growth' needs every active axis stress-controlled",
               out["control"])
    out["method"] = method
    out["max_vel"] = c.number(st["max_vel"], f + ".max_vel", lo=0.0, lo_open=True)
    out["stress_damping"] = c.number(st["stress_damping"], f + ".stress_damping", 0.0, 1.0,
                                     hi_open=True)
    out["strain_damping"] = c.number(st["strain_damping"], f + ".strain_damping", 0.0, 1.0,
                                     hi_open=True)
    mm = st.get("max_multiplier")
    out["max_multiplier"] = (TSC_MAX_MULTIPLIER if mm is None else
                             c.number(mm, f + ".max_multiplier", 1.0, 1.1, lo_open=True))
    fm = st.get("final_max_multiplier")
    out["final_max_multiplier"] = (TSC_FINAL_MAX_MULTIPLIER if fm is None else
                                   c.number(fm, f + ".final_max_multiplier", 1.0,
                                            out["max_multiplier"], lo_open=True))
    if out["final_max_multiplier"] > out["max_multiplier"]:
        c.fail(f + ".final_max_multiplier", "must be <= max_multiplier (%r)"
               % out["max_multiplier"], out["final_max_multiplier"])
    phi = st.get("friction_deg")
    out["friction_deg"] = None if phi is None else c.number(phi, f + ".friction_deg", 0.0, 90.0,
                                                            hi_open=True)
    out["record_every"] = c.integer(st["record_every"], f + ".record_every", lo=1)
    out["stop"] = _validate_stop(c, st["stop"], f + ".stop")
    return out


def _validate_stop(c, stop, f):
    c.keys(stop, f, ("max_steps",), _STOP_OPTIONAL)
    get = lambda k: stop.get(k)     # noqa: E731  (absent == null)
    out = {"max_steps": c.integer(stop["max_steps"], f + ".max_steps", lo=1),
           "steps": None if get("steps") is None else c.integer(get("steps"), f + ".steps", lo=1),
           "axial_strain": None if get("axial_strain") is None else
           c.number(get("axial_strain"), f + ".axial_strain", 0.0, 1.0, lo_open=True,
                    hi_open=True),
           "unbalanced": None if get("unbalanced") is None else
           c.number(get("unbalanced"), f + ".unbalanced", lo=0.0, lo_open=True),
           "stress_tolerance": None if get("stress_tolerance") is None else
           c.number(get("stress_tolerance"), f + ".stress_tolerance", lo=0.0, lo_open=True)}
    if (out["unbalanced"] is None) != (out["stress_tolerance"] is None):
        c.fail(f, "needs unbalanced and stress_tolerance together (or neither)",
               {"unbalanced": get("unbalanced"), "stress_tolerance": get("stress_tolerance")})
    return out



#: stage controls of the shear box and the YADE engine each one drives
SHEAR_CONTROLS = {"compression": "KinemCTDEngine", "cnl": "KinemCNLEngine",
                  "cnd": "KinemCNDEngine"}
#: why a shear stage ended, in the order the rules are tried
SHEAR_STOP_REASONS = ("steps", "shear_strain", "unbalanced", "max_steps")
#: series a shear run records besides SERIES_KEYS, each (R,), compression positive
SHEAR_SERIES_KEYS = ("stage", "shear_disp", "shear_strain", "normal_stress", "shear_stress",
                     "shear_stress_top", "shear_stress_bottom", "stress_ratio", "height",
                     "porosity", "coordination", "unbalanced", "lw_xx", "lw_yy", "lw_zz",
                     "lw_xy", "lw_xz", "lw_yz")
#: sub-directory of output_dir that receives the Kinem engines' .xml snapshots (deleted at the end)
KINEM_SNAPSHOT_DIR = "kinem_snapshots"
_SHEAR_NEEDS = {"compression": ("normal_stress", "speed"), "cnl": ("shear_speed",),
                "cnd": ("shear_speed",)}
_SHEAR_STAGE_REQUIRED = ("name", "control", "record_every", "stop")
_SHEAR_STAGE_OPTIONAL = ("normal_stress", "speed", "shear_speed", "max_vel", "wall_damping",
                         "friction_deg")
_SHEAR_STOP_OPTIONAL = ("steps", "shear_strain", "unbalanced", "stress_tolerance")
#: KinemCNLEngine's defaults of the normal servo (pkg/dem/KinemSimpleShearBox.hpp)
KINEM_MAX_VEL = 1.0
KINEM_WALL_DAMPING = 0.2


def _validate_shear_lab(c, lab, bodies):
    """Check a lab protocol of kind "shear" (six plates in LAB_WALLS order, the stages).

    Returns the lab dict with ``wall_ids``, every stage complete (absent keys None, ``max_vel``
    1.0 and ``wall_damping`` 0.2 by default as in KinemSimpleShearBox) and ``disc_mass`` False.
    """
    c.keys(lab, "lab", ("kind", "walls", "thickness", "stages"))
    out = {"kind": "shear", "disc_mass": False,
           "thickness": c.number(lab["thickness"], "lab.thickness", lo=0.0, lo_open=True)}
    out["walls"], out["wall_ids"] = _validate_lab_walls(c, lab["walls"], bodies, out["thickness"])
    if not any(b["shape"] == "sphere" for b in bodies):
        c.fail("bodies", "must contain at least one sphere in a laboratory job", len(bodies))
    stages = lab["stages"]
    if not (isinstance(stages, list) and stages):
        c.fail("lab.stages", "must be a non-empty list", stages)
    out["stages"] = [_validate_shear_stage(c, st, "lab.stages[%d]" % k)
                     for k, st in enumerate(stages)]
    return out


def _validate_shear_stage(c, st, f):
    c.keys(st, f, _SHEAR_STAGE_REQUIRED, _SHEAR_STAGE_OPTIONAL)
    out = {"name": c.string(st["name"], f + ".name")}
    control = st["control"]
    if control not in SHEAR_CONTROLS:
        c.fail(f + ".control", "must be one of %s" % ", ".join(SHEAR_CONTROLS), control)
    out["control"] = control
    for key in ("normal_stress", "speed", "shear_speed"):
        value = st.get(key)
        if key in _SHEAR_NEEDS[control]:
            if value is None:
                c.fail(f + "." + key, "is required by a %r stage (> 0)" % control, value)
            out[key] = c.number(value, f + "." + key, lo=0.0, lo_open=True)
        elif value is not None:
            c.fail(f + "." + key, "is not used by a %r stage" % control, value)
        else:
            out[key] = None
    mv, wd = st.get("max_vel"), st.get("wall_damping")
    out["max_vel"] = KINEM_MAX_VEL if mv is None else c.number(mv, f + ".max_vel", lo=0.0,
                                                               lo_open=True)
    out["wall_damping"] = KINEM_WALL_DAMPING if wd is None else c.number(
        wd, f + ".wall_damping", 0.0, 1.0, hi_open=True)
    phi = st.get("friction_deg")
    out["friction_deg"] = None if phi is None else c.number(phi, f + ".friction_deg", 0.0, 90.0,
                                                            hi_open=True)
    out["record_every"] = c.integer(st["record_every"], f + ".record_every", lo=1)
    stop = st["stop"]
    c.keys(stop, f + ".stop", ("max_steps",), _SHEAR_STOP_OPTIONAL)
    get = lambda k: stop.get(k)     # noqa: E731  (absent == null)
    s = {"max_steps": c.integer(stop["max_steps"], f + ".stop.max_steps", lo=1),
         "steps": None if get("steps") is None else c.integer(get("steps"), f + ".stop.steps", lo=1),
         "shear_strain": None if get("shear_strain") is None else
         c.number(get("shear_strain"), f + ".stop.shear_strain", 0.0, 1.0, lo_open=True),
         "unbalanced": None if get("unbalanced") is None else
         c.number(get("unbalanced"), f + ".stop.unbalanced", lo=0.0, lo_open=True),
         "stress_tolerance": None if get("stress_tolerance") is None else
         c.number(get("stress_tolerance"), f + ".stop.stress_tolerance", lo=0.0, lo_open=True)}
    if (s["unbalanced"] is None) != (s["stress_tolerance"] is None):
        c.fail(f + ".stop", "needs unbalanced and stress_tolerance together (or neither)",
               {"unbalanced": get("unbalanced"), "stress_tolerance": get("stress_tolerance")})
    if control == "compression" and s["shear_strain"] is not None:
        c.fail(f + ".stop.shear_strain", "is not a rule of a compression stage", s["shear_strain"])
    if control != "compression" and s["unbalanced"] is not None:
        c.fail(f + ".stop.unbalanced", "is a rule of compression stages only", s["unbalanced"])
    out["stop"] = s
    return out
