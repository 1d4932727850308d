"""VTK export (validation.vtk): round trip through meshio, the .pvd collection, atomic writes,
per-sphere stress by hand, and the box walls."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pandas as pd
import pytest

from demval.results import Results
from validation import vtk as vtk_mod
from validation.vtk import box_corners, particle_stress, write_series, write_snapshot, write_walls

RNG = np.random.default_rng(7)


# --------------------------------------------------------------------------------------------------
# synthetic results


def contacts(rows):
    """final/contacts from rows (kind, id1, id2, Fn, Fs, contact_point)."""
    rows = list(rows)
    return {
        "kind": np.array([r[0] for r in rows], dtype=str),
        "id1": np.array([r[1] for r in rows], dtype=np.int64),
        "id2": np.array([r[2] for r in rows], dtype=np.int64),
        "normal_force": np.array([r[3] for r in rows], dtype=float).reshape(-1, 3),
        "shear_force": np.array([r[4] for r in rows], dtype=float).reshape(-1, 3),
        "contact_point": np.array([r[5] for r in rows], dtype=float).reshape(-1, 3),
    }


def final_state(pos, radius, rows=(), half_size=None, orientation=None, vel=None, dt=1e-6):
    n = len(radius)
    return {
        "bodies": {
            "pos": np.asarray(pos, dtype=float),
            "radius": np.asarray(radius, dtype=float),
            "half_size": np.zeros((n, 3)) if half_size is None else np.asarray(half_size, dtype=float),
            "orientation": np.tile([1.0, 0, 0, 0], (n, 1)) if orientation is None else np.asarray(orientation, dtype=float),
            "vel": np.zeros((n, 3)) if vel is None else np.asarray(vel, dtype=float),
            "angvel": RNG.normal(size=(n, 3)),
            "material": np.arange(n) % 2,
        },
        "contacts": contacts(rows),
        "time": 1.25e-3,
        "step": 125,
        "dt": dt,
    }


def synthetic_results(n_records=10, with_bodies=True) -> Results:
    """Three spheres and a box (body 1) with random records, one sphere-sphere contact."""
    radius = np.array([0.01, 0.0, 0.02, 0.015])
    steps = np.arange(n_records) * 7
    series = pd.DataFrame({"step": steps, "time": steps * 1.3e-7 + 1e-9})
    bodies = {}
    if with_bodies:
        bodies = {k: RNG.normal(size=(n_records, 4, 3)) for k in ("pos", "vel", "angvel", "force", "torque")}
        bodies["orientation"] = np.tile([1.0, 0, 0, 0], (n_records, 4, 1))
        bodies["radius"] = radius
    pos = np.array([[0.0, 0, 0], [0, 0, -1], [0.0299, 0, 0], [0, 0.1, 0]])
    rows = [("sphere_sphere", 0, 2, [3.0, 0, 0], [0, 0.5, 0], [0.00995, 0, 0])]
    final = final_state(pos, radius, rows, half_size=[[0, 0, 0], [1.0, 2.0, 0.5], [0, 0, 0], [0, 0, 0]], vel=np.zeros((4, 3)))
    attrs = dict(engine="refdem", case_name="synthetic", status="ok")
    return Results(attrs=attrs, series=series, bodies=bodies, final=final, path=None)


# --------------------------------------------------------------------------------------------------
# write_snapshot


def test_snapshot_round_trip(tmp_path):
    n = 5
    pos, radius = RNG.normal(size=(n, 3)), RNG.uniform(0.5, 1.0, n)
    scalar, vector, tensor = RNG.normal(size=n), RNG.normal(size=(n, 3)), RNG.normal(size=(n, 3, 3))
    ids = np.arange(10, 10 + n)
    path = write_snapshot(tmp_path / "s.vtu", pos, radius, {"p": scalar, "v": vector, "sigma": tensor, "id": ids})
    mesh = meshio.read(path)
    np.testing.assert_array_equal(mesh.points, pos)
    np.testing.assert_array_equal(mesh.point_data["radius"], radius)
    np.testing.assert_array_equal(mesh.point_data["p"], scalar)
    np.testing.assert_array_equal(mesh.point_data["v"], vector)
    np.testing.assert_array_equal(mesh.point_data["sigma"].reshape(n, 3, 3), tensor)  # row-major 9 components
    np.testing.assert_array_equal(mesh.point_data["id"], ids)
    assert [c.type for c in mesh.cells] == ["vertex"]
    np.testing.assert_array_equal(mesh.cells_dict["vertex"].ravel(), np.arange(n))


@pytest.mark.parametrize(
    "data, fragment",
    [
        ({"v": np.zeros((4, 3))}, "'v' must have shape (3,), (3, 3) or (3, 3, 3); got (4, 3)"),
        ({"v": np.zeros((3, 2))}, "'v' must have shape"),
        ({"radius": np.zeros(3)}, "'radius' is reserved"),
        ({"name": np.array(["a", "b", "c"])}, "'name' must be numeric"),
    ],
)
def test_snapshot_bad_point_data_names_field_and_file(tmp_path, data, fragment):
    with pytest.raises(ValueError) as err:
        write_snapshot(tmp_path / "bad.vtu", np.zeros((3, 3)), np.ones(3), data)
    assert fragment in str(err.value) and "bad.vtu" in str(err.value)
    assert not any(tmp_path.iterdir())


def test_snapshot_bad_positions(tmp_path):
    with pytest.raises(ValueError, match=r"pos must have shape \(N, 3\), got \(3, 2\)"):
        write_snapshot(tmp_path / "bad.vtu", np.zeros((3, 2)), np.ones(3))
    with pytest.raises(ValueError, match=r"'radius' must have shape \(3,\)"):
        write_snapshot(tmp_path / "bad.vtu", np.zeros((3, 3)), np.ones(2))


def test_interrupted_write_leaves_old_file_and_no_part(tmp_path, monkeypatch):
    target = tmp_path / "s.vtu"
    write_snapshot(target, np.zeros((2, 3)), np.ones(2))
    before = target.read_bytes()

    def broken(path, mesh, file_format):
        with open(path, "w") as f:
            f.write("<VTKFile type=")  # half a file, then the disk fills up
        raise OSError("no space left on device")

    monkeypatch.setattr(vtk_mod.meshio, "write", broken)
    with pytest.raises(OSError, match="no space"):
        write_snapshot(target, np.ones((2, 3)), np.ones(2))
    with pytest.raises(OSError, match="no space"):
        write_snapshot(tmp_path / "new.vtu", np.ones((2, 3)), np.ones(2))
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.vtu"]


def test_interrupted_series_leaves_no_pvd(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(vtk_mod.ET.ElementTree, "write", broken)
    with pytest.raises(KeyboardInterrupt):
        write_series(synthetic_results(), tmp_path)
    names = [p.name for p in tmp_path.iterdir()]
    assert "spheres.pvd" not in names and not [n for n in names if n.endswith(".part")]


# --------------------------------------------------------------------------------------------------
# particle_stress by hand


def assert_the_pressed_pair(s):
    """The stresses of test_two_pressed_spheres_axis_aligned_by_hand: sigma_xx 237.54 kPa on the
    1 cm sphere, 59.53 kPa on the 2 cm one, every other component zero."""
    assert s[0, 0, 0] == pytest.approx(237538.75, rel=1e-6)
    assert s[1, 0, 0] == pytest.approx(59533.90, rel=1e-6)
    s = s.copy()
    s[:, 0, 0] = 0.0
    assert np.all(s == 0.0)


def test_two_pressed_spheres_axis_aligned_by_hand():
    """r1 = 1 cm at 0, r2 = 2 cm at +x, overlap 0.1 mm, Fn = 100 N on body 2 along +x.

    The contact point x1 + (r1 - un/2) x is 9.95 mm from sphere 1 and 19.95 mm from sphere 2:
    sigma_xx(1) = 100 * 9.95e-3 / (4/3 pi 1e-6) = 237.54 kPa, sigma_xx(2) = 100 * 19.95e-3 /
    (4/3 pi 8e-6) = 59.53 kPa, everything else zero.
    """
    r1, r2, un = 0.01, 0.02, 1e-4
    pos = [[0, 0, 0], [r1 + r2 - un, 0, 0]]
    final = final_state(pos, [r1, r2], [("sphere_sphere", 0, 1, [100.0, 0, 0], [0, 0, 0], [r1 - un / 2, 0, 0])])
    assert_the_pressed_pair(particle_stress(final))


def test_two_pressed_spheres_oblique_line_of_centres():
    """Along n = (1, 2, 2)/3 the stress is F |x_p - x_c| / V_p n n: one principal value, along n."""
    n = np.array([1.0, 2.0, 2.0]) / 3.0
    r1, r2, un, fn = 0.003, 0.005, 2e-5, 7.5
    x1 = np.array([0.1, -0.2, 0.3])
    x2 = x1 + (r1 + r2 - un) * n
    cp = x1 + (r1 - un / 2) * n
    final = final_state([x1, x2], [r1, r2], [("sphere_sphere", 0, 1, fn * n, [0, 0, 0], cp)])
    s = particle_stress(final)
    for p, (r, arm) in enumerate([(r1, r1 - un / 2), (r2, r2 - un / 2)]):
        np.testing.assert_allclose(s[p], fn * arm / (4 / 3 * np.pi * r**3) * np.outer(n, n), rtol=1e-12, atol=1e-9)
        w, v = np.linalg.eigh(s[p])
        assert w[-1] > 0 and abs(w[0]) < 1e-9 * w[-1] and abs(abs(v[:, -1] @ n) - 1) < 1e-12
    # pulling apart (adhesion) is tension: negative
    final["contacts"]["normal_force"] *= -1
    assert np.all(np.linalg.eigvalsh(particle_stress(final)[0])[0] < 0)


def test_sphere_squeezed_between_two_walls():
    """Box 0 below, sphere 1, box 2 above, each wall pressing with 40 N: sigma_zz = 2 F r / V."""
    r, un, f = 0.02, 1e-4, 40.0
    pos = [[0, 0, -0.05], [0, 0, r - un], [0, 0, 2 * r - un + 0.05]]
    half = [[1, 1, 0.05], [0, 0, 0], [1, 1, 0.05]]
    rows = [
        ("box_sphere", 0, 1, [0, 0, f], [0, 0, 0], [0, 0, -un / 2]),  # box 0 pushes the sphere up
        ("box_sphere", 2, 1, [0, 0, -f], [0, 0, 0], [0, 0, 2 * r - 3 * un / 2]),  # box 2 pushes it down
    ]
    s = particle_stress(final_state(pos, [0, r, 0], rows, half_size=half))
    expected = np.zeros((3, 3))
    expected[2, 2] = 2 * f * (r - un / 2) / (4 / 3 * np.pi * r**3)  # = 47.63 kPa
    np.testing.assert_allclose(s[1], expected, rtol=1e-12, atol=1e-12)
    assert expected[2, 2] == pytest.approx(47627.12, rel=1e-6)
    assert np.all(s[[0, 2]] == 0.0)


def test_shear_force_enters_symmetrised():
    """A sphere on a floor (box 0) with Fn = 10 N up and Fs = 3 N along x: sigma_xz = sigma_zx = F_s r / 2V."""
    r = 0.01
    rows = [("box_sphere", 0, 1, [0, 0, 10.0], [3.0, 0, 0], [0, 0, 0])]
    s = particle_stress(final_state([[0, 0, -1], [0, 0, r]], [0, r], rows, half_size=[[1, 1, 1], [0, 0, 0]]))[1]
    v = 4 / 3 * np.pi * r**3
    assert s[2, 2] == pytest.approx(10 * r / v, rel=1e-12)
    assert s[0, 2] == pytest.approx(3 * r / (2 * v), rel=1e-12) and s[2, 0] == s[0, 2]


def test_centres_are_moved_back_to_where_the_forces_were_computed():
    """Forces are of x^(k-1) = x^k - v dt: a moving pair gives the same stress as the pair at rest there."""
    r, un, fn, dt = 0.01, 1e-4, 50.0, 1e-5
    vel = np.array([[3.0, 1.0, 0.0], [-2.0, 0.0, 4.0]])
    at_rest = np.array([[0, 0, 0], [2 * r - un, 0, 0]])
    rows = [("sphere_sphere", 0, 1, [fn, 0, 0], [0, 0, 0], [r - un / 2, 0, 0])]
    moving = final_state(at_rest + vel * dt, [r, r], rows, vel=vel, dt=dt)
    still = final_state(at_rest, [r, r], rows)
    np.testing.assert_allclose(particle_stress(moving), particle_stress(still), rtol=1e-12, atol=1e-9)
    assert not np.allclose(particle_stress(dict(moving, dt=0.0)), particle_stress(still), rtol=1e-3)


def test_volume_weighted_sum_is_the_contact_sum_on_a_random_packing():
    """sum_p V_p sigma_p = sum_c sym(F_c (x) (x_2 - x_1)) whatever the contact points."""
    n, c = 30, 80
    pos, radius = RNG.normal(size=(n, 3)), RNG.uniform(0.1, 0.3, n)
    pairs = np.array([RNG.choice(n, 2, replace=False) for _ in range(c)])
    fn, fs, cp = RNG.normal(size=(c, 3)), RNG.normal(size=(c, 3)), RNG.normal(size=(c, 3))
    rows = [("sphere_sphere", a, b, fn[i], fs[i], cp[i]) for i, (a, b) in enumerate(pairs)]
    s = particle_stress(final_state(pos, radius, rows))
    lhs = np.einsum("p,pij->ij", 4 / 3 * np.pi * radius**3, s)
    f = fn + fs
    outer = np.einsum("ci,cj->ij", f, pos[pairs[:, 1]] - pos[pairs[:, 0]])
    np.testing.assert_allclose(lhs, 0.5 * (outer + outer.T), rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(s, s.transpose(0, 2, 1))


def test_stress_bad_input_is_clear():
    final = final_state([[0, 0, 0]], [0.01], [("sphere_sphere", 0, 3, [1, 0, 0], [0, 0, 0], [0, 0, 0])])
    with pytest.raises(ValueError, match=r"body ids must be in \[0, 0\], got 0..3"):
        particle_stress(final)
    del final["contacts"]["contact_point"]
    with pytest.raises(ValueError, match="lacks 'contact_point'"):
        particle_stress(final)


def test_stress_of_a_sphere_sliding_down_a_refdem_incline(ref_runner):
    """A real file: on the 30 deg slope N = m g cos(theta), |Fs| = tan(5 deg) N, arm r - un/2 along n."""
    case, res = ref_runner("incline-sliding", ["run.steps=400"])
    theta, mu, r, rho, g = np.radians(30.0), np.tan(np.radians(5.0)), 0.01, 2500.0, 9.81
    n = np.array([np.sin(theta), 0.0, np.cos(theta)])  # slope normal
    t = np.array([np.cos(theta), 0.0, -np.sin(theta)])  # downhill
    un = res.final["contacts"]["un"][0]
    s = particle_stress(res.final)
    sigma_nn = rho * g * np.cos(theta) * (r - un / 2)  # m g cos(theta) (r - un/2) / V
    assert n @ s[0] @ n == pytest.approx(sigma_nn, rel=1e-9)
    assert n @ s[0] @ t == pytest.approx(-mu / 2 * sigma_nn, rel=1e-9)  # friction points uphill
    assert abs(t @ s[0] @ t) < 1e-9 * sigma_nn and np.all(s[1] == 0.0)


# --------------------------------------------------------------------------------------------------
# walls


def test_box_corners_rotated_box():
    """A 2 x 1 x 0.5 half-size box turned 90 deg about z spans 1 in x, 2 in y; VTK hexahedron order."""
    q = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]
    c = box_corners([[1.0, 2.0, 3.0]], [[2.0, 1.0, 0.5]], [q])[0]
    np.testing.assert_allclose(c.min(0), [0.0, 0.0, 2.5], atol=1e-12)
    np.testing.assert_allclose(c.max(0), [2.0, 4.0, 3.5], atol=1e-12)
    # body corner (sx 2, sy 1, sz 0.5) -> global centre + (-sy 1, sx 2, sz 0.5); VTK order of (sx, sy, sz)
    signs = [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1), (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)]
    expected = [[1.0 - sy, 2.0 + 2 * sx, 3.0 + 0.5 * sz] for sx, sy, sz in signs]
    np.testing.assert_allclose(c, expected, atol=1e-12)
    # bottom face counter-clockwise seen from the top face: positive volume in VTK's convention
    assert np.cross(c[1] - c[0], c[3] - c[0]) @ (c[4] - c[0]) == pytest.approx(4 * 2 * 1, rel=1e-12)


def test_walls_round_trip(tmp_path):
    res = synthetic_results()
    path = write_walls(tmp_path / "walls.vtu", res.final["bodies"])
    mesh = meshio.read(path)
    assert [c.type for c in mesh.cells] == ["hexahedron"]
    pts = mesh.points[mesh.cells_dict["hexahedron"][0]]
    np.testing.assert_allclose(pts, box_corners([[0, 0, -1]], [[1.0, 2.0, 0.5]], [[1, 0, 0, 0]])[0])
    np.testing.assert_array_equal(mesh.cell_data["id"][0], [1])
    np.testing.assert_array_equal(mesh.cell_data["angular_velocity"][0], res.final["bodies"]["angvel"][[1]])
    no_box = final_state([[0, 0, 0]], [0.01])
    assert write_walls(tmp_path / "none.vtu", no_box["bodies"]) is None and not (tmp_path / "none.vtu").exists()


# --------------------------------------------------------------------------------------------------
# write_series


def read_pvd(path):
    root = ET.parse(path).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.find("Collection").findall("DataSet")]


@pytest.mark.parametrize("n_records, every, expected", [(10, 1, list(range(10))), (10, 3, [0, 3, 6, 9]), (11, 3, [0, 3, 6, 9, 10])])
def test_series_round_trip(tmp_path, n_records, every, expected):
    res = synthetic_results(n_records)
    pvd = write_series(res, tmp_path, every=every)
    assert pvd == tmp_path / "spheres.pvd"
    entries = read_pvd(pvd)
    steps, times = res.series["step"].to_numpy(), res.series["time"].to_numpy()
    assert [t for t, _ in entries] == list(times[expected])  # exact: repr round-trips
    assert [f for _, f in entries] == [f"spheres_{s:06d}.vtu" for s in steps[expected]]
    spheres = [0, 2, 3]  # body 1 is the box
    for k, (_, name) in zip(expected, entries):
        mesh = meshio.read(tmp_path / name)
        np.testing.assert_array_equal(mesh.points, res.bodies["pos"][k, spheres])
        np.testing.assert_array_equal(mesh.point_data["radius"], res.bodies["radius"][spheres])
        np.testing.assert_array_equal(mesh.point_data["id"], spheres)
        for field, key in [("velocity", "vel"), ("angular_velocity", "angvel"), ("force", "force"), ("torque", "torque")]:
            np.testing.assert_array_equal(mesh.point_data[field], res.bodies[key][k, spheres])
    final = meshio.read(tmp_path / "final.vtu")
    np.testing.assert_array_equal(final.points, res.final["bodies"]["pos"][spheres])
    stress = final.point_data["stress"].reshape(-1, 3, 3)
    np.testing.assert_array_equal(stress, particle_stress(res.final)[spheres])
    assert stress[0, 0, 0] > 0 and stress[1, 0, 0] > 0 and np.all(stress[2] == 0)  # the pressed pair, a free sphere
    np.testing.assert_allclose(final.point_data["pressure"], np.trace(stress, axis1=1, axis2=2) / 3)
    np.testing.assert_array_equal(final.point_data["velocity"], res.final["bodies"]["vel"][spheres])
    assert meshio.read(tmp_path / "walls.vtu").cells_dict["hexahedron"].shape == (1, 8)


def test_series_without_bodies_writes_the_final_snapshot(tmp_path):
    res = synthetic_results(with_bodies=False)
    entries = read_pvd(write_series(res, tmp_path))
    assert entries == [(1.25e-3, "final.vtu")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["final.vtu", "spheres.pvd", "walls.vtu"]


@pytest.mark.parametrize("every", [0, -2, 1.5, True])
def test_series_bad_every(tmp_path, every):
    with pytest.raises(ValueError, match="every must be an integer >= 1"):
        write_series(synthetic_results(), tmp_path, every=every)


def test_series_from_a_refdem_file(tmp_path, ref_runner):
    """End to end on a real results file (given by path), with its box and a live contact."""
    case, res = ref_runner("incline-sliding", ["run.steps=200"])
    entries = read_pvd(write_series(res.path, tmp_path / "vtk", every=5))
    assert len(entries) == 5 and entries[-1][0] == res.series["time"].iloc[-1]  # records 0,50,...,200 of 21
    last = meshio.read(tmp_path / "vtk" / entries[-1][1])
    np.testing.assert_array_equal(last.points, res.final["bodies"]["pos"][[0]])
    walls = meshio.read(tmp_path / "vtk" / "walls.vtu")
    assert walls.points[:, 0].max() == pytest.approx(0.5 * np.cos(np.radians(30)) + 0.01 * np.sin(np.radians(30)), rel=1e-12)


def test_files_open_in_vtk(tmp_path):
    """ParaView's own readers (VTK) accept the snapshots, the tensor and the walls."""
    vtk = pytest.importorskip("vtk")
    write_series(synthetic_results(), tmp_path)
    files = {"final.vtu": (3, vtk.VTK_VERTEX), "walls.vtu": (8, vtk.VTK_HEXAHEDRON), "spheres_000000.vtu": (3, vtk.VTK_VERTEX)}
    for name, (points, cell_type) in files.items():
        reader = vtk.vtkXMLUnstructuredGridReader()
        reader.SetFileName(str(tmp_path / name))
        reader.Update()
        grid = reader.GetOutput()
        assert reader.GetErrorCode() == 0 and grid.GetNumberOfPoints() == points
        assert grid.GetCellType(0) == cell_type
    assert grid.GetPointData().GetArray("radius").GetNumberOfComponents() == 1
    assert vtk.vtkXMLUnstructuredGridReader().CanReadFile(str(tmp_path / "final.vtu"))
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(tmp_path / "final.vtu"))
    reader.Update()
    assert reader.GetOutput().GetPointData().GetArray("stress").GetNumberOfComponents() == 9
    empty = write_snapshot(tmp_path / "empty.vtu", np.zeros((0, 3)), np.zeros(0))
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(empty))
    reader.Update()
    assert reader.GetErrorCode() == 0 and reader.GetOutput().GetNumberOfPoints() == 0


# --------------------------------------------------------------------------------------------------
# a periodic cell


def test_two_spheres_pressed_across_the_cell_boundary_by_hand():
    """The pair of test_two_pressed_spheres_axis_aligned_by_hand, body 2 now held through its image:
    its centre lies one period L to the left of where the contact needs it (cell distance c = +1
    along x), so x_2 + H c is the pressing centre and the stresses are those of the free pair."""
    r1, r2, un, side = 0.01, 0.02, 1e-4, 0.2
    pos = [[0.17, 0.05, 0.05], [0.17 + r1 + r2 - un - side, 0.05, 0.05]]
    final = final_state(pos, [r1, r2], [("sphere_sphere", 0, 1, [100.0, 0, 0], [0, 0, 0], [0.17 + r1 - un / 2, 0.05, 0.05])])
    final["contacts"]["cell_dist"] = np.array([[1.0, 0.0, 0.0]])
    final["cell"] = {"hsize": np.diag([side, 0.15, 0.15]), "trsf": np.eye(3)}
    assert_the_pressed_pair(particle_stress(final))


def test_periodic_file_needs_the_cell_distance():
    final = final_state([[0, 0, 0], [0.05, 0, 0]], [0.03, 0.03], [("sphere_sphere", 0, 1, [1, 0, 0], [0, 0, 0], [0.025, 0, 0])])
    final["cell"] = {"hsize": np.eye(3), "trsf": np.eye(3)}
    with pytest.raises(ValueError, match="cell_dist"):
        particle_stress(final)


def test_wrapped_centres_lie_in_a_sheared_cell():
    hsize = np.array([[0.2, 0.05, 0.0], [0.0, 0.18, 0.0], [0.0, 0.0, 0.21]])
    pos = RNG.uniform(-1.0, 1.0, size=(200, 3))
    out = vtk_mod.wrapped(pos, hsize)
    reduced = np.linalg.solve(hsize, out.T).T
    assert np.all(reduced >= -1e-12) and np.all(reduced < 1.0 + 1e-12)
    periods = np.linalg.solve(hsize, (pos - out).T).T  # moved by whole periods
    np.testing.assert_allclose(periods, np.round(periods), atol=1e-9)


@pytest.fixture(scope="module")
def periodic_window(tmp_path_factory):
    """refdem's loading of the shipped triaxial periodic window packing (100 spheres, sheared cell
    not needed: the triaxial cell is a box whose contacts cross its faces)."""
    from demval.case import load_case
    from demval.engines import run_engine
    from demval.results import read_results
    from demval.runs import resolve_case
    from validation import baseline

    entry = {e.label: e for e in baseline.SUBSETS["ci"]}["triaxial-periodic-window"]
    out = tmp_path_factory.mktemp("periodic-vtk")
    resolved = resolve_case(load_case(entry.case, list(entry.overrides)), out, packing=entry.packing_file())
    return read_results(run_engine("ref", resolved, out, progress=False))


def test_periodic_sphere_stresses_add_up_to_the_cell_stress(periodic_window):
    """sum_p V_p sigma_p / det H is the cell's Love-Weber stress of the last record (lw_*): holds
    only with the shift H c of every contact across the boundary. The record's stress takes the
    centres after the step (refdem.periodic.stress S1), so the identity is checked on those
    (``vel`` left out: particle_stress then takes ``pos`` as it is)."""
    res = periodic_window
    final = dict(res.final, bodies={k: v for k, v in res.final["bodies"].items() if k != "vel"})
    assert np.any(final["contacts"]["cell_dist"] != 0.0)  # the window has contacts across the faces
    s = particle_stress(final)
    radius = final["bodies"]["radius"]
    total = np.einsum("p,pij->ij", 4.0 / 3.0 * np.pi * radius**3, s) / np.linalg.det(final["cell"]["hsize"])
    last = res.series.iloc[-1]
    lw = np.array([[last[f"lw_{a}{b}" if a <= b else f"lw_{b}{a}"] for b in "xyz"] for a in "xyz"])
    np.testing.assert_allclose(total, lw, rtol=0, atol=1e-9 * np.abs(lw).max())


def test_periodic_series_writes_the_cell_and_wrapped_spheres(periodic_window, tmp_path):
    pvd = write_series(periodic_window, tmp_path)
    assert (pvd.parent / "cell.vtu").exists() and not (pvd.parent / "walls.vtu").exists()
    mesh = meshio.read(pvd.parent / "final.vtu")
    hsize = periodic_window.final["cell"]["hsize"]
    reduced = np.linalg.solve(hsize, mesh.points.T).T
    assert np.all(reduced >= 0.0) and np.all(reduced < 1.0)
    cell = meshio.read(pvd.parent / "cell.vtu")
    np.testing.assert_allclose(cell.points.max(axis=0) - cell.points.min(axis=0), np.diag(hsize), rtol=1e-12)
