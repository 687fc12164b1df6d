"""granlab export: the VTK files read back with pyvista, positions checked against the run's orientation.

The run: the paper's pyramid turned about its base diagonal (1, 1, 0) through the point
(0.1, 0, 0.3) (not the grid's origin, so the shift is tested too), n = 8, 12 steps a
revolution, half a revolution, a snapshot every 2 steps (every 60 degrees).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import pyvista

from granlab import diagnostics as D
from granlab.export import PARTS, ExportError, check_out_dir, export_vtk, rotation_axes
from granlab.schedules import rotation_matrix
from granlab.surface import fit_plane

from conftest import run_cli

ORIGIN = np.array([0.1, 0.0, 0.3])
AXIS = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
SCENE = {
    "container": {"kind": "pyramid", "base": 1.0, "height": 1.0},
    "material": {"gamma": 0.7, "fill": 0.4},
    "rotation": {"kind": "fixed_axis", "axis": [1.0, 1.0, 0.0], "origin": ORIGIN.tolist(), "revolutions": 0.5,
                 "steps_per_revolution": 12},
    "grid": {"n": 8},
    "solver": {"kind": "alg2"},
    "output": {"every": 2},
}


@pytest.fixture(scope="module")
def pyramid_run(tmp_path_factory):
    from granlab.simulation import run_scene

    folder = tmp_path_factory.mktemp("export")
    ds = run_scene(SCENE)
    path = folder / "pyr.nc"
    ds.to_netcdf(path)
    return ds, path, folder


@pytest.fixture(scope="module")
def exported(pyramid_run):
    ds, _, folder = pyramid_run
    lab = export_vtk(ds, folder / "lab", stem="pyr", frame="lab")
    container = export_vtk(ds, folder / "container", stem="pyr", frame="container")
    return ds, lab.parent, container.parent


def _tilt_deg(normal) -> float:
    """Angle (deg) between a plane with this normal and the horizontal."""
    return math.degrees(math.acos(min(1.0, abs(float(normal[2])))))


def _angle_deg(a, b) -> float:
    """Angle (deg) between two planes' unit normals, whichever way they point."""
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b))))))


def test_pvd_time_in_revolutions_and_parts(exported):
    ds, lab, _ = exported
    reader = pyvista.get_reader(lab / "pyr.pvd")
    revs = np.asarray(ds.frame_time.values) / (2 * math.pi)
    assert np.allclose(reader.time_values, revs, rtol=0, atol=1e-11)  # written to 12 significant digits
    assert revs[-1] == pytest.approx(0.5)
    reader.set_active_time_value(reader.time_values[2])
    blocks = reader.read()
    assert len(blocks) == len(PARTS)
    names = [Path(d.path).name for d in reader.active_datasets]
    assert names == ["pyr_material_0002.vts", "pyr_surface_0002.vtp", "pyr_container_0002.vtp", "pyr_gravity.vtp",
                     "pyr_axis_0002.vtp"]


def test_lab_frame_positions_against_the_orientation(exported):
    """Every point written in the lab frame is R (p - origin) of the container-frame point, to round-off.

    And, independently of the export's own transform: the material's lab-frame height
    sum fill z h^3 equals the run's recorded potential energy (computed in the container
    frame with up(t)) less V (origin . up); the free surface in the lab is inclined like
    the diagnostics' lab-frame fit (4 deg: the exported surface keeps the half cell where it
    bends to meet the walls, the fit leaves 1.5 cells out), while the container-frame
    surface is not (more than 20 deg off: the container has turned it).
    """
    ds, lab, container = exported
    orientations = D.frame_orientations(ds)
    h = ds.attrs["grid_h"]
    for i, step in enumerate(ds.frame.values):
        R = orientations[i]
        for part, ext in (("material", None), ("surface", "vtp")):
            lab_mesh = pyvista.read(lab / f"pyr_{part}_{i:04d}.{ext or 'vts'}")
            con_mesh = pyvista.read(container / f"pyr_{part}_{i:04d}.{ext or 'vti'}")
            assert lab_mesh.n_points == con_mesh.n_points > 0
            expect = (np.asarray(con_mesh.points) - ORIGIN) @ R.T
            assert np.abs(np.asarray(lab_mesh.points) - expect).max() < 1e-12
            assert np.allclose(lab_mesh.field_data["orientation"].reshape(3, 3), R, atol=0)
        wall = pyvista.read(lab / f"pyr_container_{i:04d}.vtp")
        assert np.abs(np.asarray(wall.points) - (np.asarray(pyvista.read(container / "pyr_container.vtp").points)
                                                  - ORIGIN) @ R.T).max() < 1e-12

        material = pyvista.read(lab / f"pyr_material_{i:04d}.vts")
        fill = np.asarray(material.cell_data["fill"])
        z_lab = np.asarray(material.cell_centers().points)[:, 2]
        up = np.asarray(ds.up.values[step])
        volume = float(ds.material_volume[step])
        energy = float(ds.potential_energy[step]) - volume * float(ORIGIN @ up)
        assert float(np.sum(fill * z_lab)) * h**3 == pytest.approx(energy, rel=1e-10, abs=1e-14)
        assert float(fill.sum()) * h**3 == pytest.approx(volume, rel=1e-12)

        n_lab = fit_plane(np.asarray(pyvista.read(lab / f"pyr_surface_{i:04d}.vtp").points)).normal
        # near gamma's angle of repose (the container frame's fit stands ~61 degrees off): the pyramid's surface is
        # curved, so its best-fit plane stands a few degrees steeper (34.8-38.4 degrees in the paper scenes' reports;
        # 38.2 at n = 8 with alg2's friction set K+, which keeps curved surfaces)
        assert _tilt_deg(n_lab) < math.degrees(math.atan(0.7)) + 5.0
        if i:  # snapshot 0 is level: its diagnostics fit has no direction to compare
            n_diag = fit_plane(D.snapshot_surface(ds, i)).normal
            assert _angle_deg(n_lab, n_diag) < 4.0
        if i in (1, 2):  # (half a turn about a horizontal axis maps a plane through it onto itself)
            n_con = fit_plane(np.asarray(pyvista.read(container / f"pyr_surface_{i:04d}.vtp").points)).normal
            assert _angle_deg(n_con, n_diag) > 20.0


def test_gravity_and_axis(exported):
    ds, lab, container = exported
    gravity = pyvista.read(lab / "pyr_gravity.vtp")
    assert np.allclose(gravity.field_data["gravity"], [0, 0, -1], atol=0)
    radius = float(np.linalg.norm(np.asarray(pyvista.read(container / "pyr_container.vtp").points) - ORIGIN,
                                  axis=1).max())
    assert np.asarray(gravity.points)[:, 2].min() == pytest.approx(-radius, rel=1e-6)  # the arrow's tip, below 0
    orientations = D.frame_orientations(ds)
    for i, step in enumerate(ds.frame.values):
        g_con = pyvista.read(container / f"pyr_gravity_{i:04d}.vtp").field_data["gravity"]
        assert np.allclose(g_con, -np.asarray(ds.up.values[step]), atol=1e-12)  # the run's own record of up(t)
        assert np.allclose(orientations[i] @ g_con, [0, 0, -1], atol=1e-12)
        for folder, origin in ((lab, np.zeros(3)), (container, ORIGIN)):
            axis = pyvista.read(folder / f"pyr_axis_{i:04d}.vtp")
            assert np.allclose(axis.field_data["axis"], AXIS, atol=1e-9)  # a fixed axis: the same in both frames
            ends = np.asarray(axis.points, dtype=float)  # stored as float32: 1e-6 of a unit length
            assert np.allclose(ends.mean(axis=0), origin, atol=1e-6)
            assert np.allclose(np.cross((ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0]), AXIS), 0, atol=1e-6)


def test_rotation_axes_of_a_sequence():
    """About x for 3 steps, then about z: each snapshot gets the axis of the step that ends there."""
    step = 0.1
    R = [np.eye(3)]
    for k in range(6):
        R.append(rotation_matrix([1, 0, 0] if k < 3 else [0, 0, 1], step) @ R[-1])
    axes = rotation_axes(np.array(R), [0, 2, 3, 4, 6])
    assert np.allclose(axes, [[1, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, 1]], atol=1e-12)


def test_export_refusals(pyramid_run, tmp_path):
    _, path, _ = pyramid_run
    target = tmp_path / "taken.vtk"
    target.write_text("mine")
    status, stdout, stderr = run_cli(["export", str(path), "--vtk", str(target)])
    assert status == 2 and stdout == ""
    assert stderr.strip().count("\n") == 0 and "exists and is not a folder" in stderr
    assert target.read_text() == "mine"
    status, _, stderr = run_cli(["export", str(path), "--vtk", str(target / "sub")])
    assert status == 2 and f"has the file {target} above it" in stderr
    with pytest.raises(ExportError, match="must be one of lab, container"):
        export_vtk(None, tmp_path / "x", frame="world")
    assert check_out_dir(tmp_path / "new") == tmp_path / "new"
    status, stdout, stderr = run_cli(["export", str(path), "--vtk", str(tmp_path / "out"), "--frame", "container"])
    assert status == 0, stderr
    assert "container frame" in stdout and (tmp_path / "out" / "pyr_material_0000.vti").is_file()
