"""The sample of a laboratory test in six walls: the random cloud, the walls, sample files.

A triaxial or biaxial sample is six fixed boxes, body ids 0-5 in TriaxialStressController's order
(:data:`demval.contract.fields.WALL_NAMES`), followed by the spheres; :mod:`demval.lab` resolves
its runs, :mod:`demval.shearbox` builds the shear box's plates around the same cloud.
"""
from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from demval.contract.bodies import BodyState, blocked_mask
from demval.contract.fields import WALL_NAMES
from demval.resolve import restart_state
from demval.results import read_results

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


def field_of(obj, name, default=None):
    """``obj[name]`` of a dict (a laboratory section as JSON) or ``obj.name`` of a schema object."""
    return obj.get(name, default) if isinstance(obj, dict) else getattr(obj, name, default)


# --- the cloud ------------------------------------------------------------------------------------
def draw_radii(sample, rng: np.random.Generator) -> np.ndarray:
    """Radii from a mean and a uniform spread, or from sieve fractions (by volume), largest first."""
    n = int(field_of(sample, "count"))
    sieve = field_of(sample, "sieve")
    if sieve:
        r = np.array([row[0] for row in sieve], float)
        frac = np.array([row[1] for row in sieve], float)
        # number fractions from volume fractions: n_i ~ f_i / r_i^3
        weights = frac / r**3
        counts = np.floor(n * weights / weights.sum()).astype(int)
        counts[np.argmax(frac)] += n - counts.sum()
        radii = np.repeat(r, counts)
    else:
        mean, spread = float(field_of(sample, "radius")), float(field_of(sample, "radius_spread", 0.0))
        radii = mean * (1.0 + spread * rng.uniform(-1.0, 1.0, n))
    return np.sort(radii)[::-1]


def random_cloud(radii: np.ndarray, box, rng: np.random.Generator, planar: bool = False, max_tries: int = 2000,
                 periodic: bool = False) -> np.ndarray:
    """Non-overlapping random centres in ``box``, largest first.

    Random sequential insertion with a hash grid of cells at least 2 r_max wide. In walls (default)
    every sphere lies entirely inside the box. ``periodic``: the box is a periodic cell, the centres
    anywhere in [0, box) and the overlap test between nearest images (the grid wraps), so that a
    cell holds as many spheres as its volume allows. ``planar``: z = 0 (discs; not periodic).
    Raises :class:`SampleError` when a sphere finds no room after ``max_tries`` attempts.
    """
    box = np.asarray(box, float)
    cells = np.maximum(np.floor(box / (2.0 * radii.max())).astype(int), 1) if periodic else None
    cell = box / cells if periodic else np.full(3, 2.0 * radii.max())
    grid: dict[tuple, list[int]] = {}
    pos = np.zeros((len(radii), 3))
    for i, r in enumerate(radii):
        lo, hi = (np.zeros(3), box.copy()) if periodic else (np.full(3, r), box - r)
        if planar:
            lo[2] = hi[2] = 0.0
        if np.any(hi < lo):
            raise SampleError(f"a sphere of radius {r:g} m does not fit in the sample box {box.tolist()}")
        for _ in range(max_tries):
            x = rng.uniform(lo, hi)
            key = (x // cell).astype(int)
            keys = {tuple(np.mod(key + d, cells)) if periodic else tuple(key + d) for d in _GRID_NEIGHBOURS[planar]}
            near = [j for k in keys for j in grid.get(k, ())]
            branch = pos[near] - x
            if periodic:  # the nearest image of each neighbour
                branch -= box * np.round(branch / box)
            if not near or np.all(np.linalg.norm(branch, axis=1) >= radii[near] + r):
                pos[i] = x
                grid.setdefault(tuple(np.mod(key, cells)) if periodic else tuple(key), []).append(i)
                break
        else:
            remedy = ("reduce sample.radius_spread (the cell holds its cloud at a fixed solid fraction)"
                      if periodic else "enlarge sample.box or reduce sample.count")
            raise SampleError(f"no room for sphere {i} of {len(radii)} after {max_tries} tries: {remedy}")
    return pos


#: the grid offsets searched around a cell: 27 in 3D, the 9 of the z = 0 plane for discs
_GRID_NEIGHBOURS = {planar: np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                                      for dz in ((0,) if planar else (-1, 0, 1))]) for planar in (False, True)}


def cell_cloud(prep) -> dict:
    """The random cloud of a periodic-cell preparation (demval.contract.periodic.CellPreparation:
    count, radius, radius_spread, cloud_fraction, seed): radii, then centres in a cube of side
    (V_s / cloud_fraction)^(1/3), which is the cell, inserted periodically (:func:`random_cloud`).
    -> dict(radius, pos, side)."""
    rng = np.random.default_rng(prep.seed)
    radius = draw_radii(dict(count=prep.count, radius=prep.radius, radius_spread=prep.radius_spread), rng)
    side = float((np.sum(4.0 / 3.0 * np.pi * radius**3) / prep.cloud_fraction) ** (1.0 / 3.0))
    return dict(radius=radius, pos=random_cloud(radius, np.full(3, side), rng, periodic=True), side=side)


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


def walled_sample_state(case) -> tuple[BodyState, dict | None]:
    """The body state and live contacts (None but for an ``.h5`` sample file) of a triaxial or
    biaxial sample: a random cloud in six walls, or the spheres of ``sample.file``
    (:func:`read_sample_file`)."""
    sample = sample_of(case)
    if field_of(sample, "file"):
        return read_sample_file(case)
    planar = case.kind == "biaxial"
    rng = np.random.default_rng(case.seed)
    size = list(map(float, field_of(sample, "box")))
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
    mat = index[field_of(sample, "material")]
    wall_mat = index[field_of(sample, "wall_material") or field_of(sample, "material")]
    wc, wh = wall_boxes(size if not planar else size + [BIAXIAL_DEPTH], float(field_of(sample, "wall_thickness", 0.01)), planar)
    return BodyState.boxes_then_spheres(wc, wh, np.full(len(wc), wall_mat), pos, radii, mat,
                                        blocked_mask("zXY") if planar else None)


# --- samples from files ------------------------------------------------------------------------------
#: a sample file's spheres may overlap by this fraction of the smaller radius, and stand out of the
#: walls by this fraction of their radius (a compacted packing overlaps by ~1 % of r)
FILE_OVERLAP_TOL = 0.05
HDF5_SUFFIXES = (".h5", ".hdf5")


def sample_file_path(case) -> Path | None:
    """``sample.file`` resolved against the case file's folder (the working directory for a case
    that was not read from a file), or None."""
    name = field_of(sample_of(case), "file") if case.kind in MAX_CLOUD_FRACTION else None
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
        size = list(map(float, field_of(sample, "box")))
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
    if n != field_of(sample, "count"):
        raise SampleError(f"{where} = {path} holds {n} spheres; sample.count = {field_of(sample, 'count')} (make them agree)")
    _check_overlaps(state.pos[spheres], state.radius[spheres], f"{where} = {path}")
    return state, contacts


def _check_overlaps(pos: np.ndarray, radii: np.ndarray, where: str) -> None:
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
    material = np.full(len(state), index[field_of(sample, "material")], np.int64)
    material[walls] = index[field_of(sample, "wall_material") or field_of(sample, "material")]
    return dataclasses.replace(state, material=material), contacts
