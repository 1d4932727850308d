"""Laboratory tests: generate a sample, prepare it once, load it on each engine from the same state.

The seed paper's procedure (its Sect. 4.1, YADE's GenTriaxialTest): a random, non-overlapping
cloud of spheres in a box larger than the target, compacted isotropically to a confining stress
(with a compaction friction: 0 gives the densest sample) by servo-controlled walls or by radius
growth. Here the *preparation* stages of a case (``prepare = true``) run once, on refdem; the
packing (spheres, walls and contacts with their history) is saved and every engine runs the
remaining stages from that very state (:func:`demval.resolve.restart_state`).

Walls are six fixed boxes, body ids 0-5 in TriaxialStressController's order (left, right,
bottom, top, back, front), followed by the spheres. The sample occupies [0, w] x [0, h] x [0, d];
in the biaxial test the spheres lie in z = 0 with DOFs ``zXY`` blocked and the z walls stand idle
at z = +-depth/2 with depth = 1 m, so that stresses are forces per unit length.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from demval.contract.bodies import BodyState, blocked_mask, disc_mass_inertia, shape_mass_inertia
from demval.contract.fields import WALL_NAMES
from demval.resolve import ResolvedRun, material_table, restart_state, time_step

BIAXIAL_DEPTH = 1.0
#: solid fraction above which random insertion is hopeless
MAX_CLOUD_FRACTION = {"triaxial": 0.3, "biaxial": 0.45}  # random sequential insertion jams near 0.38 (3D) and 0.55 (2D)


class SampleError(ValueError):
    """The sample cannot be generated as asked (the message says why and what to change)."""


# --- access to the case's laboratory sections ------------------------------------------------------
def sample_of(case):
    return getattr(case, "sample", None) or case.sections["sample"]


def stages_of(case):
    return tuple(getattr(case, "stages", None) or case.sections["stages"])


def _get(obj, name, default=None):
    return obj.get(name, default) if isinstance(obj, dict) else getattr(obj, name, default)


# --- the cloud ------------------------------------------------------------------------------------
def draw_radii(sample, rng: np.random.Generator) -> np.ndarray:
    """Radii from a mean and a uniform spread, or from sieve fractions (by volume), largest first."""
    n = int(_get(sample, "count"))
    sieve = _get(sample, "sieve")
    if sieve:
        r = np.array([row[0] for row in sieve], float)
        frac = np.array([row[1] for row in sieve], float)
        # number fractions from volume fractions: n_i ~ f_i / r_i^3
        weights = frac / r**3
        counts = np.floor(n * weights / weights.sum()).astype(int)
        counts[np.argmax(frac)] += n - counts.sum()
        radii = np.repeat(r, counts)
    else:
        mean, spread = float(_get(sample, "radius")), float(_get(sample, "radius_spread", 0.0))
        radii = mean * (1.0 + spread * rng.uniform(-1.0, 1.0, n))
    return np.sort(radii)[::-1]


def random_cloud(radii: np.ndarray, box, rng: np.random.Generator, planar: bool = False, max_tries: int = 2000) -> np.ndarray:
    """Non-overlapping random centres inside ``box`` (spheres entirely inside), largest first.

    Random sequential insertion with a hash grid of cell size 2 r_max. ``planar``: z = 0 (discs).
    Raises :class:`SampleError` when a sphere finds no room after ``max_tries`` attempts.
    """
    box = np.asarray(box, float)
    cell = 2.0 * radii.max()
    grid: dict[tuple, list[int]] = {}
    pos = np.zeros((len(radii), 3))
    for i, r in enumerate(radii):
        lo, hi = np.full(3, r), box - r
        if planar:
            lo[2] = hi[2] = 0.0
        if np.any(hi < lo):
            raise SampleError(f"a sphere of radius {r:g} m does not fit in the sample box {box.tolist()}")
        for _ in range(max_tries):
            x = rng.uniform(lo, hi)
            key = tuple((x // cell).astype(int))
            near = [
                j
                for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in ((0,) if planar else (-1, 0, 1))
                for j in grid.get((key[0] + dx, key[1] + dy, key[2] + dz), ())
            ]
            if not near or np.all(np.linalg.norm(pos[near] - x, axis=1) >= radii[near] + r):
                pos[i] = x
                grid.setdefault(key, []).append(i)
                break
        else:
            raise SampleError(
                f"no room for sphere {i} of {len(radii)} after {max_tries} tries: enlarge sample.box or reduce sample.count"
            )
    return pos


def _cloud_fraction(radii, box, planar) -> float:
    if planar:
        return float(np.sum(np.pi * radii**2) / (box[0] * box[1]))
    return float(np.sum(4.0 / 3.0 * np.pi * radii**3) / np.prod(box))


# --- walls and the initial state ---------------------------------------------------------------------
def wall_boxes(size, thickness: float, planar: bool) -> tuple[np.ndarray, np.ndarray]:
    """Centres and half sizes of the 6 walls around [0,w]x[0,h]x[0,d] (planar: z walls at +-depth/2).

    Wall faces are 1.5 x the sample size (as YADE's aabbWalls) so that a moving wall never lets a
    sphere out at the edges.
    """
    w, h = size[0], size[1]
    d = BIAXIAL_DEPTH if planar else size[2]
    zc = 0.0 if planar else d / 2
    c = np.array([w / 2, h / 2, zc])
    ext = 1.5 * np.array([w, h, d]) / 2
    t = thickness / 2
    centres, halves = [], []
    for axis in range(3):
        lo_face = -d / 2 if (planar and axis == 2) else 0.0
        hi_face = lo_face + (w, h, d)[axis]
        for face, sign in ((lo_face, -1.0), (hi_face, 1.0)):
            centre = c.copy()
            centre[axis] = face + sign * t
            half = ext.copy()
            half[axis] = t
            centres.append(centre)
            halves.append(half)
    return np.array(centres), np.array(halves)


def initial_state(case) -> BodyState:
    """Walls (ids 0-5) and the spheres of the sample, as the body arrays of :mod:`demval.resolve`."""
    return sample_state(case)[0]


def sample_state(case) -> tuple[BodyState, dict | None]:
    """The sample's body arrays and live contacts (None but for an ``.h5`` sample file): a random
    cloud in six walls, or the spheres of ``sample.file`` (:func:`read_sample_file`)."""
    if case.kind == "shear":
        from demval.shearbox import shear_initial_state

        return shear_initial_state(case), None
    sample = sample_of(case)
    if _get(sample, "file"):
        return read_sample_file(case)
    planar = case.kind == "biaxial"
    rng = np.random.default_rng(case.seed)
    size = list(map(float, _get(sample, "box")))
    box = np.array(size + [0.0]) if planar else np.array(size)
    radii = draw_radii(sample, rng)
    frac = _cloud_fraction(radii, box, planar)
    if frac > MAX_CLOUD_FRACTION[case.kind]:
        raise SampleError(
            f"{case.source or case.name}: sample.box {size} is too small for {len(radii)} spheres: solid fraction "
            f"{frac:.3f} > {MAX_CLOUD_FRACTION[case.kind]} (enlarge sample.box or reduce sample.count / sample.radius)"
        )
    return _walled_state(case, size, random_cloud(radii, box, rng, planar=planar), radii), None


def _walled_state(case, size, pos: np.ndarray, radii: np.ndarray) -> BodyState:
    """Six walls around [0, w] x [0, h] x [0, d] (ids 0-5), then the spheres at ``pos``."""
    sample = sample_of(case)
    planar = case.kind == "biaxial"
    index = {name: i for i, name in enumerate(case.materials)}
    mat = index[_get(sample, "material")]
    wall_mat = index[_get(sample, "wall_material") or _get(sample, "material")]
    wc, wh = wall_boxes(size if not planar else size + [BIAXIAL_DEPTH], float(_get(sample, "wall_thickness", 0.01)), planar)
    n_w, n_s = len(wc), len(radii)
    n = n_w + n_s
    blocked = np.zeros((n, 6), bool)
    blocked[:n_w] = True
    if planar:
        blocked[n_w:] = blocked_mask("zXY")
    return BodyState(
        pos=np.concatenate((wc, pos)),
        radius=np.concatenate((np.zeros(n_w), radii)),
        half_size=np.concatenate((wh, np.zeros((n_s, 3)))),
        ori=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        vel=np.zeros((n, 3)),
        angvel=np.zeros((n, 3)),
        material=np.concatenate((np.full(n_w, wall_mat), np.full(n_s, mat))).astype(np.int64),
        blocked=blocked,
    )


# --- samples from files ------------------------------------------------------------------------------
#: a sample file's spheres may overlap by this fraction of the smaller radius, and stand out of the
#: walls by this fraction of their radius (a compacted packing overlaps by ~1 % of r)
FILE_OVERLAP_TOL = 0.05
HDF5_SUFFIXES = (".h5", ".hdf5")


def sample_file_path(case) -> Path | None:
    """``sample.file`` resolved against the case file's folder (the working directory for a case
    that was not read from a file), or None."""
    name = _get(sample_of(case), "file") if case.kind in MAX_CLOUD_FRACTION else None
    if not name:
        return None
    path = Path(name).expanduser()
    if not path.is_absolute():
        path = (Path(case.source).parent if case.source else Path.cwd()) / path
    return path


def sample_file_sha256(case) -> str | None:
    """SHA-256 of the sample file's bytes (None without one): what a packing or a cached result of
    the case depends on besides the case itself."""
    path = sample_file_path(case)
    if path is None:
        return None
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise SampleError(f"{case.source or case.name}: sample.file = {path}: cannot be read ({exc.strerror or exc})") from None


def read_sphere_text(path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Centres (N, 3) and radii (N,) of a text file of ``x y z r`` rows (YADE's ``export.text``;
    ``#`` starts a comment, blank lines are skipped). Raises :class:`SampleError` naming the line."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise SampleError(f"{where}: {path} is not a text file of x y z r rows (use a .h5 name for a packing file)") from None
    except OSError as exc:
        raise SampleError(f"{where}: {path} cannot be read ({exc.strerror or exc})") from None
    rows = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.split()
        if len(fields) != 4:
            raise SampleError(f"{where}: {path} line {number}: {len(fields)} columns, expected 4 (x y z r in metres)")
        try:
            values = [float(x) for x in fields]
        except ValueError:
            raise SampleError(f"{where}: {path} line {number}: {line!r} is not four numbers (x y z r)") from None
        if not all(np.isfinite(values)) or not values[3] > 0:
            raise SampleError(f"{where}: {path} line {number}: {line!r}: every value must be finite and r > 0")
        rows.append(values)
    if not rows:
        raise SampleError(f"{where}: {path} has no x y z r rows")
    arr = np.array(rows)
    return arr[:, :3].copy(), arr[:, 3].copy()


def write_sphere_text(path, pos: np.ndarray, radius: np.ndarray) -> Path:
    """Spheres as a text file of ``x y z r`` rows under YADE's ``#format x_y_z_r`` header (what
    ``yade.export.text`` writes; :func:`read_sphere_text` reads it back bit for bit)."""
    path = Path(path)
    rows = "".join(f"{x!r} {y!r} {z!r} {r!r}\n" for (x, y, z), r in zip(np.asarray(pos, float).tolist(),
                                                                      np.asarray(radius, float).tolist()))
    path.write_text("#format x_y_z_r\n" + rows)
    return path


def read_sample_file(case) -> tuple[BodyState, dict | None]:
    """The body arrays (and, from an ``.h5`` packing, the live contacts) of ``sample.file``,
    checked: sphere count, overlaps and the walls (:data:`FILE_OVERLAP_TOL`), the plane of a
    biaxial sample. The case's materials apply: ``sample.wall_material`` to the walls,
    ``sample.material`` to the spheres."""
    path = sample_file_path(case)
    sample = sample_of(case)
    where = f"{case.source or case.name}: sample.file"
    if not path.is_file():
        raise SampleError(f"{where} = {path}: no such file")
    planar = case.kind == "biaxial"
    if path.suffix.lower() in HDF5_SUFFIXES:
        state, contacts = _packing_file_state(case, path, where)
    else:
        pos, radii = read_sphere_text(path, where)
        size = list(map(float, _get(sample, "box")))
        if planar and np.any(np.abs(pos[:, 2]) > 1e-9 * radii):
            k = int(np.argmax(np.abs(pos[:, 2]) > 1e-9 * radii))
            raise SampleError(f"{where} = {path}: sphere {k} has z = {pos[k, 2]:g}; a biaxial sample lies in z = 0")
        hi = np.array(size + [0.0]) if planar else np.array(size)
        lo_gap = pos - radii[:, None] * (1.0 - FILE_OVERLAP_TOL)
        hi_gap = pos + radii[:, None] * (1.0 - FILE_OVERLAP_TOL)
        axes = 2 if planar else 3
        out = np.flatnonzero(np.any((lo_gap[:, :axes] < 0.0) | (hi_gap[:, :axes] > hi[:axes]), axis=1))
        if len(out):
            k = int(out[0])
            raise SampleError(f"{where} = {path}: {len(out)} sphere(s) stand out of the walls of sample.box = {size} by more "
                              f"than {FILE_OVERLAP_TOL:g} r (the first: sphere {k} at {pos[k].tolist()}, r = {radii[k]:g}); "
                              "the walls bound [0, w] x [0, h] x [0, d]")
        state, contacts = _walled_state(case, size, pos, radii), None
    spheres = state.radius > 0
    n = int(spheres.sum())
    if n != _get(sample, "count"):
        raise SampleError(f"{where} = {path} holds {n} spheres; sample.count = {_get(sample, 'count')} (make them agree)")
    _check_overlaps(state.pos[spheres], state.radius[spheres], f"{where} = {path}")
    return state, contacts


def _check_overlaps(pos: np.ndarray, radii: np.ndarray, where: str) -> None:
    from scipy.spatial import cKDTree

    pairs = cKDTree(pos).query_pairs(2.0 * float(radii.max()), output_type="ndarray")
    if not len(pairs):
        return
    i, j = pairs[:, 0], pairs[:, 1]
    overlap = radii[i] + radii[j] - np.linalg.norm(pos[i] - pos[j], axis=1)
    bad = overlap > FILE_OVERLAP_TOL * np.minimum(radii[i], radii[j])
    if bad.any():
        k = int(np.argmax(overlap / np.minimum(radii[i], radii[j])))
        raise SampleError(f"{where}: {int(bad.sum())} pair(s) of spheres overlap by more than {FILE_OVERLAP_TOL:g} of the "
                          f"smaller radius (worst: spheres {i[k]} and {j[k]}, overlap {overlap[k]:.3g} m)")


def _packing_file_state(case, path: Path, where: str) -> tuple[BodyState, dict | None]:
    """Walls, spheres and contacts of a laboratory packing or results file, with the case's materials."""
    from demval.results import read_results

    try:
        res = read_results(path)
        state, contacts = restart_state(res)
    except (OSError, KeyError, ValueError) as exc:
        raise SampleError(f"{where} = {path}: not a readable demval packing or results file ({type(exc).__name__}: {exc})") from None
    walls = np.flatnonzero(state.radius <= 0)
    if not np.array_equal(walls, np.arange(len(WALL_NAMES))):
        raise SampleError(f"{where} = {path}: not a laboratory packing (its bodies 0-5 must be the six walls, then spheres)")
    planar = case.kind == "biaxial"
    free = state.blocked[len(WALL_NAMES):]
    if planar != bool(np.all(free == blocked_mask("zXY"))):
        raise SampleError(f"{where} = {path}: a {'3D' if planar else 'biaxial (2D)'} packing, the case is of kind {case.kind!r}")
    index = {name: i for i, name in enumerate(case.materials)}
    sample = sample_of(case)
    material = np.full(len(state), index[_get(sample, "material")], np.int64)
    material[walls] = index[_get(sample, "wall_material") or _get(sample, "material")]
    return dataclasses.replace(state, material=material), contacts


# --- the protocol --------------------------------------------------------------------------------------
def _control(axis_spec):
    if axis_spec is None:
        return ["idle", 0.0]
    kind = _get(axis_spec, "kind")
    if kind is None:  # a plain {"stress": x} / {"strain_rate": x} table
        (kind, value), = dict(axis_spec).items()
    else:
        value = _get(axis_spec, "value")
    return [str(kind), float(value)]


def stage_dict(stage, planar: bool) -> dict:
    stop = _get(stage, "stop")
    out = {
        "name": _get(stage, "name"),
        "control": [_control(_get(stage, "x")), _control(_get(stage, "y")), ["idle", 0.0] if planar else _control(_get(stage, "z"))],
        "method": _get(stage, "method", "walls"),
        "max_vel": float(_get(stage, "max_vel", 1.0)),
        "stress_damping": float(_get(stage, "stress_damping", 0.25)),
        "strain_damping": float(_get(stage, "strain_damping", 0.99)),
        "max_multiplier": float(_get(stage, "max_multiplier", 1.001)),
        "final_max_multiplier": float(_get(stage, "final_max_multiplier", 1.00001)),
        "record_every": int(_get(stage, "record_every", 100)),
        "stop": {k: _get(stop, k) for k in ("max_steps", "steps", "axial_strain", "unbalanced", "stress_tolerance")},
    }
    phi = _get(stage, "friction_deg")
    if phi is not None:
        out["friction_deg"] = float(phi)
    return out


def lab_dict(case, stages) -> dict:
    if case.kind == "shear":
        from demval.shearbox import shear_lab_dict

        return shear_lab_dict(case, stages)
    planar = case.kind == "biaxial"
    sample = sample_of(case)
    return {
        "kind": case.kind,
        "walls": {name: i for i, name in enumerate(WALL_NAMES)},
        "thickness": float(_get(sample, "wall_thickness", 0.01)),
        "stress_update_every": int(_get(case.numerics, "stress_update_every", 10) or 10),
        "disc_mass": bool(case.kind == "biaxial" and _get(sample_of(case), "disc_mass", False)),
        "stages": [stage_dict(s, planar) for s in stages],
    }


def with_disc_masses(case, state: BodyState, materials) -> BodyState:
    """Biaxial ``sample.disc_mass``: spheres get the mass and inertia of unit-thickness discs."""
    if not (case.kind == "biaxial" and _get(sample_of(case), "disc_mass", False)):
        return state
    density = materials.density[state.material]
    return state.with_masses(*shape_mass_inertia(state.radius, state.half_size, density, disc_mass_inertia))


def resolved_lab(case, state: BodyState, contacts, stages) -> ResolvedRun:
    """A resolved run of ``stages`` from ``state`` (walls first, then spheres)."""
    materials = material_table(case)
    state = with_disc_masses(case, state, materials)
    num = case.numerics
    dt, safety, skin = time_step(state, materials, num)
    return ResolvedRun(
        case=case, materials=materials, state=state, dt=dt, steps=None, duration=None,
        timestepper=num.timestepper, safety=safety, skin=skin, contacts=contacts,
        extra={"lab": lab_dict(case, stages)},
    )


def split_stages(case):
    stages = stages_of(case)
    prep = tuple(s for s in stages if _get(s, "prepare", False))
    rest = tuple(s for s in stages if not _get(s, "prepare", False))
    return prep, rest


def packing_key(case) -> str:
    """Hash of everything the packing depends on: materials, sample (and the bytes of its file),
    numerics, seed, preparation stages."""
    d = case.to_dict()
    prep = [s for s in d.get("stages", []) if s.get("prepare")]
    key = {k: d.get(k) for k in ("kind", "seed", "materials", "sample", "numerics")}
    key["stages"] = prep
    if sample_file_path(case) is not None:
        key["sample_file_sha256"] = sample_file_sha256(case)
    return hashlib.sha256(json.dumps(key, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def packing_cache_key(case) -> dict:
    """What a packing file is reused for: the packing's key (:func:`packing_key`) and the engines'
    source (:func:`validation.runner.code_fingerprint`)."""
    from validation.runner import code_fingerprint

    return {"packing": packing_key(case), "engine": "prepare", "code": code_fingerprint()}


def packing_path(case, out_dir) -> Path:
    """Where the packing of ``case`` goes: the file name carries its key."""
    return Path(out_dir) / case.name / f"packing-{packing_key(case)[:16]}.h5"


def _holding_the_packing(prepare):
    """``prepare(case, out_dir, ...)`` holding the packing file (:func:`demval.lock.output_lock`,
    waiting): a concurrent preparation of the same packing is waited for, then reused."""
    @functools.wraps(prepare)
    def locked(case, out_dir, **kw):
        from demval.lock import output_lock

        with output_lock(packing_path(case, out_dir), wait=True):
            return prepare(case, out_dir, **kw)
    return locked


@_holding_the_packing
def prepare_packing(case, out_dir, *, progress: bool = True) -> Path:
    """Run the preparation stages once on refdem (or reuse the packing made with the same key,
    when it is whole and made by the same engines' source: :func:`validation.runner.reusable`)."""
    from demval.results import read_results
    from refdem.run import run_resolved
    from validation.runner import remember, reusable

    # the file name carries the key: a packing is reused only for the very same preparation
    path = packing_path(case, out_dir)
    if reusable(path, packing_cache_key(case), ("ok",)):
        return path
    prep, _ = split_stages(case)
    if not prep:
        raise SampleError(f"{case.source or case.name}: no preparation stage (prepare = true) to build the packing")
    state, contacts = sample_state(case)
    path = run_resolved(resolved_lab(case, state, contacts, prep), path, progress=progress)
    res = read_results(path)
    if res.status != "ok":
        raise SampleError(f"{case.name}: preparing the packing ended {res.status}: {res.attrs['message']}")
    remember(path, packing_cache_key(case))
    return path


def resolve_sample(case) -> ResolvedRun:
    """The stages of a case without preparation stages, from its sample itself (a file, or the
    random cloud)."""
    state, contacts = sample_state(case)
    return resolved_lab(case, state, contacts, stages_of(case))


def has_preparation(case) -> bool:
    return bool(split_stages(case)[0])


def resolve_loading(case, packing_path) -> ResolvedRun:
    """The non-preparation stages of ``case``, from a saved packing (or any lab results file of
    the same case: :func:`check_lab_start` says what differs otherwise)."""
    from demval.resolve import check_restart_state
    from demval.results import read_results

    res = read_results(packing_path)
    state, contacts = restart_state(res)
    check_restart_state(res, state, len(material_table(case).names))
    check_lab_start(case, res, state)
    _, rest = split_stages(case)
    return resolved_lab(case, state, contacts, rest)


def expected_sphere_dofs(case) -> str:
    """The blocked DOFs of the spheres of a ``case.kind`` sample (``xyzXYZ`` letters)."""
    return "zXY" if case.kind == "biaxial" else ""


def check_lab_start(case, res, state: BodyState) -> None:
    """Can the loading of ``case`` start from the final state of ``res``? The same case (name),
    kind (the spheres' blocked DOFs: discs of a biaxial test block zXY), six fixed walls first,
    then ``sample.count`` spheres; raises :class:`demval.resolve.RestartError` saying what differs."""
    from demval.resolve import RestartError
    from refdem.scene import DOF_LETTERS

    where = f"{res.path}"
    other = res.attrs.get("case_name")
    if other != case.name:
        raise RestartError(f"{where}: results of case {other!r}, not of {case.name!r} (a {case.kind} test)")
    n_w = len(WALL_NAMES)
    count = int(_get(sample_of(case), "count"))
    if len(state) != count + n_w:
        raise RestartError(f"{where}: {len(state)} bodies, the case has {count + n_w} ({n_w} walls + {count} spheres)")
    walls_ok = np.all(state.radius[:n_w] == 0) and np.all(state.half_size[:n_w] > 0) and state.blocked[:n_w].all()
    if not walls_ok:
        raise RestartError(f"{where}: bodies 0-{n_w - 1} are not six fixed walls ({', '.join(WALL_NAMES)}) as a "
                           f"{case.kind} test has them")
    if not np.all(state.radius[n_w:] > 0):
        raise RestartError(f"{where}: bodies {n_w}.. are not all spheres")
    want = blocked_mask(expected_sphere_dofs(case))
    differ = ~np.all(state.blocked[n_w:] == want, axis=1)
    if differ.any():
        i = n_w + int(np.flatnonzero(differ)[0])
        have = "".join(d for d, b in zip(DOF_LETTERS, state.blocked[i]) if b) or "none"
        raise RestartError(f"{where}: sphere {i} has blocked DOFs {have!r}; the spheres of a {case.kind} test have "
                           f"{expected_sphere_dofs(case) or 'none'!r} (a packing of another kind)")


def refit_moment_contacts(resolved: ResolvedRun) -> None:
    """Give the restart contacts of ``resolved`` the rolling and twist physics of its own materials.

    In place: kr, ktw, max_roll, max_twist and moment_law of every contact (C,) from its frozen ks
    and the radii, as YADE's Ip2 computes them when a contact is created (yade-facts §2.2; a
    box-sphere contact takes the sphere's radius for both). For a packing prepared with other
    rolling values than the loading's (a loading-only override, :mod:`demval.sweep`); a no-op
    without restart contacts or without a moment law.
    """
    from refdem.physics_cohesive import rotational_physics

    c, st = resolved.contacts, resolved.state
    moments = getattr(resolved.materials, "moments", None)
    if not c or moments is None:
        return
    id1, id2 = np.asarray(c["id1"]), np.asarray(c["id2"])
    r2 = st.radius[id2]
    r1 = np.where(np.asarray(c["kind"]).astype(str) == "box_sphere", r2, st.radius[id1])
    mat = st.material
    (c["kr"], c["ktw"], c["max_roll"], c["max_twist"], c["moment_law"]) = rotational_physics(
        moments, mat[id1], mat[id2], r1, r2, np.asarray(c["ks"], float))


def is_lab(case) -> bool:
    return case.kind in ("triaxial", "biaxial", "shear")
