"""VTK output for ParaView from a results file of either engine (layout in docs/results.md).

    write_snapshot(path, pos, radius, point_data)   one ``.vtu``: a vertex cell per sphere
    write_walls(path, final_bodies)                 the boxes of a scene as hexahedra
    particle_stress(final)                          per-sphere stress tensor (N, 3, 3)
    write_cell(path, hsize)                         a periodic cell as one hexahedron (parallelepiped)
    write_series(results, directory, every)         a ``.vtu`` per record, final.vtu, walls.vtu (or
                                                    cell.vtu) and a ``.pvd`` collection of the records

A periodic results file (``final/cell/hsize``) keeps its centres unwrapped, as both engines do; the
snapshots show them wrapped into the cell, and a contact with the image of body 2 shifted by the
cell distance c enters the stress at x_2 + H c (docs/periodic.md P4).

Spheres are points carrying a ``radius`` array: in ParaView show them with the "Point Gaussian"
representation (shader preset "Sphere", "Scale By Array" = radius, "Use Scale Function" off,
Gaussian radius 1) or a Glyph filter (sphere glyph, scale array radius, scale factor 2 since the
sphere source has radius 0.5). See docs/vtk.md.

The VTU format itself is written by ``meshio``. (N, 3, 3) tensors are stored as 9 components in
row-major order (xx xy xz yx ... zz), which ParaView shows as a tensor. Every file is written under a
temporary name in its directory and renamed when complete, so a file with the final name is whole.

Run as ``python3 -m validation.vtk RESULTS.h5 OUTDIR [--every N]``.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Callable

import meshio
import numpy as np

from demval.case.quaternion import quaternion_to_matrix
from demval.results import Results, read_results

#: point-data fields of a recorded snapshot: name in the .vtu -> name in ``bodies/``
RECORD_FIELDS = {"velocity": "vel", "angular_velocity": "angvel", "force": "force", "torque": "torque"}

#: corners of the unit cube in VTK_HEXAHEDRON order: bottom face (z-) counter-clockwise, then top
_HEX_CORNERS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=float,
)


# --------------------------------------------------------------------------------------------------
# files


def _atomic(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``.

    On any error (or interrupt) the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; snapshots are ordinary shared files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _point_array(path: Path, name: str, value, n: int) -> np.ndarray:
    """Check one point-data array of ``n`` points and return it as VTK stores it.

    (n,) and (n, 3) pass as they are, (n, 3, 3) becomes (n, 9) row-major; booleans become uint8.
    """
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{path}: point data {name!r} must be numeric, got dtype {arr.dtype}")
    if arr.shape[:1] != (n,) or arr.shape[1:] not in ((), (3,), (3, 3)):
        raise ValueError(f"{path}: point data {name!r} must have shape ({n},), ({n}, 3) or ({n}, 3, 3); got {arr.shape}")
    if arr.dtype.kind == "b":
        arr = arr.astype(np.uint8)
    return np.ascontiguousarray(arr.reshape(n, 9) if arr.ndim == 3 else arr)


def write_snapshot(path, pos, radius, point_data: dict | None = None) -> Path:
    """Write spheres as an UnstructuredGrid of vertex cells (one per sphere) to ``path`` (.vtu).

    Parameters
    ----------
    pos : (N, 3) sphere centres [m]
    radius : (N,) radii [m], written as the point array ``radius``
    point_data : name -> (N,), (N, 3) or (N, 3, 3) array; tensors are stored as 9 components

    Returns the path written.
    """
    path = Path(path)
    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"{path}: pos must have shape (N, 3), got {pos.shape}")
    n = len(pos)
    data = {"radius": _point_array(path, "radius", np.asarray(radius, dtype=float), n)}
    for name, value in (point_data or {}).items():
        if name in data:
            raise ValueError(f"{path}: point data {name!r} is reserved for the sphere radii")
        data[name] = _point_array(path, name, value, n)
    cells = [("vertex", np.arange(n, dtype=np.int64).reshape(n, 1))] if n else []
    mesh = meshio.Mesh(np.ascontiguousarray(pos), cells, point_data=data)
    return _atomic(path, lambda tmp: meshio.write(tmp, mesh, file_format="vtu"))


def box_corners(centre, half_size, orientation) -> np.ndarray:
    """Corners of boxes in VTK_HEXAHEDRON order; (B,3), (B,3), (B,4) quaternions -> (B, 8, 3)."""
    centre = np.asarray(centre, dtype=float).reshape(-1, 3)
    half = np.asarray(half_size, dtype=float).reshape(-1, 3)
    rot = quaternion_to_matrix(np.asarray(orientation, dtype=float).reshape(-1, 4))
    local = _HEX_CORNERS[None] * half[:, None, :]  # (B, 8, 3) in the body frame
    return centre[:, None, :] + np.einsum("bij,bkj->bki", rot, local)


def write_walls(path, final_bodies: dict) -> Path | None:
    """Write the boxes of ``final/bodies`` (those with radius 0) as hexahedra to ``path`` (.vtu).

    Cell data: ``id`` (body index in the case), ``velocity``, ``angular_velocity``.
    Returns the path, or None (nothing written) when the scene has no box.
    """
    path = Path(path)
    fb = final_bodies
    boxes = np.flatnonzero(np.asarray(fb["radius"]) == 0.0)
    if len(boxes) == 0:
        return None
    corners = box_corners(fb["pos"][boxes], fb["half_size"][boxes], fb["orientation"][boxes])
    cells = [("hexahedron", np.arange(8 * len(boxes), dtype=np.int64).reshape(-1, 8))]
    cell_data = {"id": [boxes.astype(np.int64)]}
    for name, key in (("velocity", "vel"), ("angular_velocity", "angvel")):
        if key in fb:
            cell_data[name] = [np.ascontiguousarray(np.asarray(fb[key], dtype=float)[boxes])]
    mesh = meshio.Mesh(corners.reshape(-1, 3), cells, cell_data=cell_data)
    return _atomic(path, lambda tmp: meshio.write(tmp, mesh, file_format="vtu"))


def write_pvd(path, entries) -> Path:
    """Write a ParaView collection listing ``entries``: iterable of (time [s], file name).

    File names are written relative to the directory of ``path``.
    """
    path = Path(path)
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for time, file in entries:
        rel = os.path.relpath(Path(file).resolve(), path.parent.resolve()) if Path(file).is_absolute() else str(file)
        ET.SubElement(coll, "DataSet", timestep=repr(float(time)), group="", part="0", file=Path(rel).as_posix())
    ET.indent(root)
    tree = ET.ElementTree(root)
    return _atomic(path, lambda tmp: tree.write(tmp, encoding="utf-8", xml_declaration=True))


# --------------------------------------------------------------------------------------------------
# per-sphere stress


def particle_stress(final: dict) -> np.ndarray:
    """Per-body stress from the contacts of ``final`` (the ``final/`` group); -> (N, 3, 3) [Pa].

        sigma_p = 1/V_p  sum_c sym( f_c (x) (x_p - x_c) ),   V_p = 4/3 pi r_p^3

    the Love-Weber average over the sphere volume, with ``f_c`` the force on body p at contact c
    (Fn + Fs on body 2, -(Fn + Fs) on body 1: yade-formulas §3.1) and ``x_c`` the contact point;
    compression positive. Bodies with radius 0 (boxes) get zeros.

    The forces and contact points of ``final/`` are those of the last step, computed at the
    positions x^(k-1) before it (docs/results.md), so the centres used are
    x_p = x^(k-1) = x^k - v^(k-1/2) dt (the leapfrog position update undone) from
    ``final/bodies/pos``, ``vel`` and ``final/dt``; without ``vel`` or ``dt``, ``pos`` as it is.

    A check on any packing: sum_p V_p sigma_p = sum_c sym(F_c (x) (x_2 - x_1)) for sphere-sphere
    contacts, whatever the contact points. In a periodic cell (``final/cell/hsize`` H and the
    contacts' ``cell_dist`` c) body 2 is the image at x_2 + H c, and the sum is the cell's
    Love–Weber stress times det H.
    """
    try:
        pos = np.asarray(final["bodies"]["pos"], dtype=float)
        if "vel" in final["bodies"] and "dt" in final:
            pos = pos - np.asarray(final["bodies"]["vel"], dtype=float) * float(final["dt"])
        radius = np.asarray(final["bodies"]["radius"], dtype=float)
        contacts = final["contacts"]
        id1, id2 = np.asarray(contacts["id1"], dtype=np.int64), np.asarray(contacts["id2"], dtype=np.int64)
        f2 = np.asarray(contacts["normal_force"], dtype=float) + np.asarray(contacts["shear_force"], dtype=float)
        cp = np.asarray(contacts["contact_point"], dtype=float)
    except KeyError as err:
        raise ValueError(f"final state lacks {err.args[0]!r}: need bodies/pos, bodies/radius and contacts/"
                         "id1, id2, normal_force, shear_force, contact_point") from None
    n = len(pos)
    ids = np.concatenate((id1, id2))
    if ids.size and (ids.min() < 0 or ids.max() >= n):
        raise ValueError(f"final/contacts: body ids must be in [0, {n - 1}], got {ids.min()}..{ids.max()}")
    centre = pos[ids]
    if "cell" in final:  # body 2 is the image x_2 + H c (P4)
        if "cell_dist" not in contacts:
            raise ValueError("final/contacts: a periodic file needs cell_dist (the image of body 2)")
        shift = np.asarray(contacts["cell_dist"], dtype=float).reshape(-1, 3) @ np.asarray(final["cell"]["hsize"], float).T
        centre[len(id1):] += shift
    force = np.concatenate((-f2, f2)).reshape(-1, 3)  # on body 1, then on body 2
    arm = centre - np.concatenate((cp, cp)).reshape(-1, 3)  # x_p - x_c
    outer = force[:, :, None] * arm[:, None, :]
    acc = np.zeros((n, 3, 3))
    np.add.at(acc, ids, 0.5 * (outer + outer.transpose(0, 2, 1)))
    volume = 4.0 / 3.0 * np.pi * radius**3
    sphere = radius > 0.0
    out = np.zeros((n, 3, 3))
    out[sphere] = acc[sphere] / volume[sphere, None, None]
    return out


# --------------------------------------------------------------------------------------------------
# a whole results file


def _record_indices(n_records: int, every: int) -> np.ndarray:
    """Records 0, every, 2 every, ... and always the last one."""
    idx = np.arange(0, n_records, every)
    if n_records and idx[-1] != n_records - 1:
        idx = np.append(idx, n_records - 1)
    return idx


def write_final(path, final: dict) -> Path:
    """Write the spheres of ``final/`` with ``stress`` (see :func:`particle_stress`), its mean
    ``pressure`` = tr(stress)/3, ``velocity``, ``angular_velocity``, ``id`` and ``material``."""
    fb = final["bodies"]
    sphere = np.flatnonzero(np.asarray(fb["radius"]) > 0.0)
    stress = particle_stress(final)[sphere]
    data = {
        "id": sphere.astype(np.int64),
        "stress": stress,
        "pressure": np.trace(stress, axis1=1, axis2=2) / 3.0,
        "velocity": np.asarray(fb["vel"])[sphere],
        "angular_velocity": np.asarray(fb["angvel"])[sphere],
    }
    if "material" in fb:
        data["material"] = np.asarray(fb["material"])[sphere]
    pos = np.asarray(fb["pos"], dtype=float)[sphere]
    if "cell" in final:
        pos = wrapped(pos, final["cell"]["hsize"])
    return write_snapshot(path, pos, np.asarray(fb["radius"])[sphere], data)


def wrapped(pos, hsize) -> np.ndarray:
    """(N,3) unwrapped centres -> the same points moved by whole periods into the cell H (base
    vectors as columns): x - H floor(H^-1 x)."""
    hsize = np.asarray(hsize, dtype=float)
    pos = np.asarray(pos, dtype=float)
    return pos - np.floor(np.linalg.solve(hsize, pos.T)).T @ hsize.T


def write_cell(path, hsize) -> Path:
    """Write the periodic cell H (base vectors as columns, origin at 0) as one hexahedron (.vtu)."""
    hsize = np.asarray(hsize, dtype=float)
    corners = (0.5 * (_HEX_CORNERS + 1.0)) @ hsize.T  # the unit cube's corners in the base vectors
    mesh = meshio.Mesh(corners, [("hexahedron", np.arange(8, dtype=np.int64).reshape(1, 8))])
    return _atomic(path, lambda tmp: meshio.write(tmp, mesh, file_format="vtu"))


def write_series(results, directory, every: int = 1) -> Path:
    """Write a results file (a :class:`Results` or its path) as VTK files in ``directory``.

    * ``spheres_<step>.vtu`` for every ``every``-th record and the last one (when bodies were
      recorded): spheres only, with ``id``, ``velocity``, ``angular_velocity``, ``force``, ``torque``;
    * ``final.vtu``: the final state with ``stress`` and ``velocity`` (see :func:`write_final`);
    * ``walls.vtu``: the boxes of the final state as hexahedra (when there are boxes);
    * ``cell.vtu``: the periodic cell at the end (periodic files);
    * ``spheres.pvd``: the collection of the record snapshots with their times, or of
      ``final.vtu`` alone when no bodies were recorded.

    Returns the path of ``spheres.pvd``. Files of an earlier export in ``directory`` are
    overwritten, not removed.
    """
    res = results if isinstance(results, Results) else read_results(results)
    src = res.path or "results"
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"every must be an integer >= 1, got {every!r}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    entries = []
    if res.bodies:
        b = res.bodies
        n_records = len(res.series)
        missing = [k for k in ("pos", "radius") if k not in b]
        if missing:
            raise ValueError(f"{src}: bodies/ lacks {', '.join(missing)}")
        if len(b["pos"]) != n_records:
            raise ValueError(f"{src}: bodies/pos has {len(b['pos'])} records, series has {n_records}")
        sphere = np.flatnonzero(np.asarray(b["radius"]) > 0.0)
        steps = np.asarray(res.series["step"], dtype=np.int64)
        times = np.asarray(res.series["time"], dtype=float)
        width = max(6, len(str(int(steps.max())))) if n_records else 6
        for k in _record_indices(n_records, int(every)):
            data = {"id": sphere.astype(np.int64)}
            data.update({name: b[key][k, sphere] for name, key in RECORD_FIELDS.items() if key in b})
            file = directory / f"spheres_{steps[k]:0{width}d}.vtu"
            write_snapshot(file, b["pos"][k, sphere], b["radius"][sphere], data)
            entries.append((times[k], file.name))
    if res.final:
        write_final(directory / "final.vtu", res.final)
        if "cell" in res.final:
            write_cell(directory / "cell.vtu", res.final["cell"]["hsize"])
        write_walls(directory / "walls.vtu", res.final["bodies"])
        if not entries:
            entries.append((float(res.final.get("time", 0.0)), "final.vtu"))
    if not entries:
        raise ValueError(f"{src}: neither bodies/ nor final/ to export")
    return write_pvd(directory / "spheres.pvd", entries)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m validation.vtk", description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="a results file (ref.h5 or yade.h5)")
    parser.add_argument("directory", type=Path, help="where to write the .vtu files and spheres.pvd")
    parser.add_argument("--every", type=int, default=1, help="write every N-th record (default 1)")
    args = parser.parse_args(argv)
    print(write_series(args.results, args.directory, every=args.every))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
