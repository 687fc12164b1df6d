"""Mesh containers: reading and placing, watertightness, the inside test on faces, hashing, volume, and an STL drum."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from granlab import verification as V
from granlab.containers import Box, ContainerError, Cylinder
from granlab.geometry import Grid, open_fraction
from granlab.mesh import MeshContainer, _prepare_parity, placement_matrix
from granlab.scene import SceneError, load_scene, scene_from_dict
from granlab.testing import check_container, mirror, rotation_symmetry


def l_prism() -> trimesh.Trimesh:
    """An L-shaped prism (non-convex) with every face on x, y or z = 0, 0.5 or 1: its faces lie on grid planes."""
    ring = [(0, 0), (1, 0), (1, 0.5), (0.5, 0.5), (0.5, 1), (0, 1)]
    reflex = 3  # every corner is seen from the reflex corner (0.5, 0.5): fan the caps from it
    n = len(ring)
    vertices = [(x, y, 0.0) for x, y in ring] + [(x, y, 1.0) for x, y in ring]
    faces = []
    for k in range(n):
        a, b = k, (k + 1) % n
        faces += [(a, b, b + n), (a, b + n, a + n)]  # sides, outward for a counter-clockwise ring
    for k in range(1, n - 1):
        a, b = (reflex + k) % n, (reflex + k + 1) % n
        faces += [(reflex, b, a), (reflex + n, a + n, b + n)]  # bottom (down), top (up)
    mesh = trimesh.Trimesh(vertices, faces, process=True)
    assert mesh.is_watertight and not mesh.is_convex and math.isclose(mesh.volume, 0.75)
    return mesh


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    trimesh.creation.cylinder(radius=1.0, height=1.0, sections=64).export(folder / "drum.stl")
    trimesh.creation.box(extents=(1.0, 0.6, 0.4)).export(folder / "box.obj")
    trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=0.6, sections=48).export(folder / "ring.ply")
    l_prism().export(folder / "ell.stl")
    holed = trimesh.creation.box(extents=(1, 1, 1))
    holed.update_faces(np.arange(len(holed.faces)) != 0)
    holed.export(folder / "holed.stl")
    return folder


def test_formats_and_placement(meshes):
    box = MeshContainer(str(meshes / "box.obj"))
    assert box.volume == pytest.approx(0.24, rel=1e-12) and box.convex
    np.testing.assert_allclose(box.bounds[0], [-0.5, -0.3, -0.2])
    placed = MeshContainer(str(meshes / "box.obj"), scale=2.0, rotate=(0, 0, 90), translate=(1, 2, 3))
    assert placed.volume == pytest.approx(0.24 * 8, rel=1e-12)
    np.testing.assert_allclose(placed.bounds[0], [1 - 0.6, 2 - 1.0, 3 - 0.4], atol=1e-12)
    np.testing.assert_allclose(placed.bounds[1], [1 + 0.6, 2 + 1.0, 3 + 0.4], atol=1e-12)
    np.testing.assert_allclose(placement_matrix((90, 0, 0)) @ [0, 0, 1], [0, -1, 0], atol=1e-15)
    ring = MeshContainer(str(meshes / "ring.ply"))
    assert not ring.convex and not ring.inside(np.zeros(1), np.zeros(1), np.zeros(1))[0]
    assert ring.inside(np.array([0.75]), np.zeros(1), np.zeros(1))[0]


@pytest.mark.parametrize("name", ["box.obj", "ell.stl"])
def test_points_on_faces_edges_and_corners_are_inside(meshes, name):
    """The inside test is closed, like the analytic shapes': a lattice through the faces agrees with the exact shape."""
    mesh = MeshContainer(str(meshes / name))
    g = np.arange(-12, 23) / 20  # steps of 0.05: hits 0, +-0.2, +-0.3, 0.5 and 1 exactly
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    if name == "box.obj":
        exact = Box(1.0, 0.6, 0.4).inside(x, y, z)
    else:
        in_l = ((x <= 1) & (y <= 0.5)) | ((x <= 0.5) & (y <= 1))
        exact = (x >= 0) & (y >= 0) & in_l & (z >= 0) & (z <= 1)
    assert np.array_equal(mesh.inside(x, y, z), exact)
    size = 1e-7  # just beyond the surface is outside
    lo, hi = mesh.bounds
    for axis in range(3):
        for side, edge in ((-1, lo[axis]), (1, hi[axis])):
            p = [np.array([0.25]), np.array([0.25]), np.array([0.1 if name == "box.obj" else 0.5])]
            p[axis] = np.array([edge])
            assert mesh.inside(*p)[0]
            p[axis] = np.array([edge + side * size])
            assert not mesh.inside(*p)[0]


def test_parity_and_half_spaces_agree_on_a_convex_mesh(meshes):
    drum = MeshContainer(str(meshes / "drum.stl"), rotate=(90, 0, 0))
    assert drum.convex
    parity = type(drum._geometry)(**vars(drum._geometry))
    parity.convex = False
    _prepare_parity(parity)
    grid = Grid.around(drum, 40)
    x, y, z = grid.centres()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.1, 1.1, (300_000, 3))
    assert np.array_equal(drum.inside(x, y, z), parity.inside(x, y, z))
    assert np.array_equal(drum.inside(*q.T), parity.inside(*q.T))


def test_a_mesh_that_is_not_watertight_is_refused(meshes, tmp_path):
    with pytest.raises(ContainerError, match=r"holed.stl is not watertight \(\d+ open edges \(holes\)\)"):
        MeshContainer(str(meshes / "holed.stl"))
    (tmp_path / "scene.toml").write_text('[container]\nkind = "mesh"\npath = "holed.stl"\n')
    (tmp_path / "holed.stl").write_bytes((meshes / "holed.stl").read_bytes())
    with pytest.raises(SceneError) as info:
        load_scene(tmp_path / "scene.toml")
    assert info.value.key == "container.path"
    assert "is not watertight" in str(info.value) and "close it" in str(info.value)


def test_scene_paths_are_relative_to_the_scene_file_and_recorded_with_their_hash(meshes, tmp_path, monkeypatch):
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "drum.stl").write_bytes((meshes / "drum.stl").read_bytes())
    (tmp_path / "drum.toml").write_text(
        '[container]\nkind = "mesh"\npath = "parts/drum.stl"\nrotate = [90, 0, 0]\n[grid]\nn = 8\n'
    )
    monkeypatch.chdir(meshes)  # not where the scene is
    scene = load_scene(tmp_path / "drum.toml")
    cfg = scene.config["container"]
    assert cfg["path"] == str((tmp_path / "parts" / "drum.stl").resolve())
    assert len(cfg["sha256"]) == 64 and cfg["rotate"] == [90.0, 0.0, 0.0] and cfg["scale"] == 1.0
    # the recorded configuration is itself a valid scene, and gives the same hash
    assert scene_from_dict(scene.config).sha256 == scene.sha256
    with pytest.raises(SceneError, match=r"container.path: no such file: .*parts/nope.stl \(relative paths are read "
                                         r"from " + str(tmp_path)):
        load_scene(tmp_path / "drum.toml", overrides=["container.path=parts/nope.stl"])
    with pytest.raises(SceneError, match="container.sha256: does not match the file"):
        load_scene(tmp_path / "drum.toml", overrides=["container.sha256=" + "0" * 64])
    with pytest.raises(SceneError, match="container.path: required for a mesh container"):
        scene_from_dict({"container": {"kind": "mesh"}})
    with pytest.raises(SceneError, match="container.rotate: must be three numbers"):
        load_scene(tmp_path / "drum.toml", overrides=["container.rotate=[90, 0]"])
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(SceneError, match=r"container.path: must be an STL, OBJ or PLY file"):
        load_scene(tmp_path / "drum.toml", overrides=["container.path=notes.txt"])


def test_hashed_on_path_content_and_placement_not_on_the_mesh(meshes, tmp_path):
    a = MeshContainer(str(meshes / "box.obj"))
    b = MeshContainer(str(meshes / "box.obj"))
    assert a == b and hash(a) == hash(b)
    grid = Grid.around(a, 10)
    assert open_fraction(a, grid) is open_fraction(b, grid)
    assert MeshContainer(str(meshes / "box.obj"), translate=(0, 0, 1e-3)) != a
    copy = tmp_path / "box.obj"
    copy.write_bytes((meshes / "box.obj").read_bytes())
    before = MeshContainer(str(copy))
    trimesh.creation.box(extents=(1.0, 0.6, 0.5)).export(copy)  # same path, new content
    after = MeshContainer(str(copy))
    assert before != after and before.sha256 != after.sha256 and after.volume == pytest.approx(0.3)


@pytest.mark.parametrize("name, rotate, symmetries", [
    ("drum.stl", (90, 0, 0), [mirror("x"), mirror("y"), mirror("z"), rotation_symmetry((0, 1, 0), 360 / 64)]),
    ("ring.ply", (0, 0, 0), [mirror("x"), mirror("y"), mirror("z")]),
    ("ell.stl", (10, 20, 30), []),
])
def test_volume_within_half_a_percent_at_n60_and_the_container_checks(meshes, name, rotate, symmetries):
    mesh = MeshContainer(str(meshes / name), rotate=rotate)
    result = check_container(mesh, symmetries=symmetries, n=60, rtol=0.005)
    assert abs(result.grid_error) < 0.005


def plane_errors(container, n, solver="alg2", steps_per_revolution=48, revolutions=0.75, gamma=0.7):
    """Exact result 1 measured as verification.plane_case does, for any container spun about y."""
    run = V.march(container, n, gamma, 0.5, V.rotating((0, 1, 0), steps_per_revolution, revolutions), solver)
    repose = math.degrees(math.atan(gamma))
    errors = [abs(run.inclination(i)[0] - repose) for i, t in enumerate(run.times) if t >= math.pi / 2 - 1e-12]
    return max(errors), float(np.mean(errors)), run.mass_drift()


def test_an_stl_drum_keeps_the_exact_plane_as_well_as_the_analytic_cylinder(meshes):
    """A 64-sided cylinder exported by trimesh as STL, spun about its axis: the same plane at the angle of repose."""
    drum = MeshContainer(str(meshes / "drum.stl"), rotate=(90, 0, 0))
    mesh_max, mesh_mean, drift = plane_errors(drum, 16)
    exact_max, exact_mean, _ = plane_errors(Cylinder(1.0, 1.0), 16)
    assert drift < 1e-12
    assert mesh_max < 2.0, (mesh_max, exact_max)
    assert abs(mesh_max - exact_max) <= 0.1 and abs(mesh_mean - exact_mean) <= 0.1, (mesh_max, exact_max)


@pytest.mark.slow
def test_an_stl_drum_at_n24_as_the_alg2_tests_measure_it(meshes):
    drum = MeshContainer(str(meshes / "drum.stl"), rotate=(90, 0, 0))
    mesh_max, _, _ = plane_errors(drum, 24, steps_per_revolution=120)
    exact_max, _, _ = plane_errors(Cylinder(1.0, 1.0), 24, steps_per_revolution=120)
    assert mesh_max < 1.5 and abs(mesh_max - exact_max) <= 0.1, (mesh_max, exact_max)
