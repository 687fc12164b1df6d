"""A run dataset as VTK files that ParaView opens as one time series (``granlab export RUN.nc --vtk DIR``).

**Frames.**  ``frame="lab"`` (the default) writes everything as the container moves in
the lab: every point ``p`` of the container frame goes to ``R(t) (p - origin)``, ``R(t)``
the snapshot's orientation (container to lab) and ``origin`` the point of the rotation
axis (``rotation.origin``), so the axis passes through the lab origin, gravity points
along ``-z`` and the container turns.  ``frame="container"`` writes the same things in
the container's own frame, where the grid is fixed and gravity turns.

**Files**, per snapshot ``NNNN`` (``STEM`` is the dataset's file name)::

    STEM_material_NNNN.vts|.vti  the cells, cell data ``fill`` and ``open_fraction``
                                 (lab: a structured grid of the turned cell corners;
                                 container: image data); "Cell Data to Point Data" and
                                 "Contour" at 0.5 of ``fill`` redraw the material's boundary
    STEM_surface_NNNN.vtp        the free surface as :func:`granlab.render.free_surface_mesh`
                                 draws it, point data ``height``: cells above the snapshot's
                                 best-fit plane (> 0 a hump)
    STEM_container_NNNN.vtp      the container wall (lab frame; one ``STEM_container.vtp`` in
                                 the container frame, where it does not move)
    STEM_gravity_NNNN.vtp        an arrow from the axis's origin along gravity, as long as the
                                 container's radius about that origin, field data ``gravity``
                                 (unit vector; one ``STEM_gravity.vtp`` in the lab frame)
    STEM_axis_NNNN.vtp           the rotation axis through its origin, field data ``axis``
    STEM_tracers_NNNN.vtp        a run with tracers: one point (vertex) per tracer at the
                                 snapshot's step, point data ``tracer`` (its number),
                                 ``at_surface`` and ``in_layer`` (0 or 1)
    STEM_tracer_paths.vtp        a run with tracers, once, not in the collection: one polyline
                                 per tracer through its position after every step (not only
                                 the snapshots'), point data ``tracer``, ``time`` (rad),
                                 ``revolutions``, ``at_surface``, ``in_layer``
    STEM.pvd                     the collection: every snapshot's files as the parts of one
                                 time step, time in revolutions (rotation angle / 2 pi)

Every file's field data also holds ``time`` (rotation angle, rad), ``revolutions``,
``step`` and ``orientation`` (container to lab, row-major).

**The rotation axis** at a snapshot is the axis of the turn made by the step that ends
there, ``R_k R_{k-1}^T`` (of the first step for snapshot 0), oriented like the container's
turning: exact for a fixed axis and for every segment of a sequence, and the spin plus
precession of a wobbling axis over one step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import diagnostics as D
from .render import container_mesh, free_surface_mesh

#: the frames a run can be exported in
FRAMES = ("lab", "container")

#: the parts of each time step in the .pvd, in order
PARTS = ("material", "surface", "container", "gravity", "axis")
#: the part a run with tracers adds after them
TRACER_PART = "tracers"


class ExportError(ValueError):
    """An export that cannot be written where it was asked to be (one line for the user)."""


def check_out_dir(out_dir) -> Path:
    """``out_dir`` as a Path, or :class:`ExportError` when it, or a folder above it, exists and is not a folder."""
    out = Path(out_dir)
    for p in (out, *out.absolute().parents):
        if p.exists() and not p.is_dir():
            what = "exists and is not a folder" if p == out or p == out.absolute() else f"has the file {p} above it"
            raise ExportError(f"{out}: {what}; --vtk names the folder to write the VTK files into")
    return out


def _height_above_plane(points, fill, open_frac, grid) -> np.ndarray:
    """Height (cells) of container-frame ``points`` above the best-fit plane of the snapshot's surface points."""
    from .surface import surface_points

    pts = surface_points(fill, open_frac, grid, D.WALL_MARGIN)
    if len(pts) < D.MIN_POINTS:
        pts = surface_points(fill, open_frac, grid, 0.0)
    if len(pts) < 3:
        return np.zeros(len(points))
    fit = D.fit_plane(pts)
    return (points - pts.mean(axis=0)) @ fit.normal / grid.h


def rotation_axes(orientations: np.ndarray, steps) -> np.ndarray:
    """(snapshots, 3) unit rotation axes (lab frame) at the snapshot ``steps``: the axis of ``R_k R_{k-1}^T``."""
    R = np.asarray(orientations, dtype=float)
    axes = []
    last = np.array([0.0, 0.0, 1.0])
    for k in np.asarray(steps, dtype=int):
        k = max(int(k), 1) if len(R) > 1 else 0
        rotvec = Rotation.from_matrix(R[k] @ R[k - 1].T).as_rotvec() if k else np.zeros(3)
        norm = np.linalg.norm(rotvec)
        last = rotvec / norm if norm > 1e-12 else last
        axes.append(last)
    return np.array(axes)


def _material_mesh(fill, open_frac, grid, R, rot_origin, lab: bool):
    """The cells with their ``fill`` and ``open_fraction``: image data (container frame) or a turned structured grid."""
    import pyvista

    nz, ny, nx = open_frac.shape
    img = pyvista.ImageData(dimensions=(nx + 1, ny + 1, nz + 1), spacing=(grid.h,) * 3, origin=grid.origin)
    img.cell_data["fill"] = np.asarray(fill, dtype=float).ravel(order="C")  # (z, y, x) C order: x fastest
    img.cell_data["open_fraction"] = np.asarray(open_frac, dtype=float).ravel(order="C")
    if not lab:
        return img
    sg = img.cast_to_structured_grid()
    sg.points = D.to_lab(np.asarray(sg.points), R, rot_origin)
    return sg


def _moved(mesh, R, rot_origin, lab: bool):
    out = mesh.copy()
    if lab and out.n_points:
        out.points = D.to_lab(np.asarray(out.points), R, rot_origin)
    return out


def _arrow(start, direction, length: float):
    import pyvista

    return pyvista.Arrow(start=tuple(start), direction=tuple(direction), scale=float(length),
                         tip_length=0.2, tip_radius=0.06, shaft_radius=0.02)


def _axis_line(centre, direction, half_length: float):
    import pyvista

    d = np.asarray(direction, dtype=float)
    c = np.asarray(centre, dtype=float)
    return pyvista.Line(tuple(c - half_length * d), tuple(c + half_length * d))


def tracer_points(ds, snapshot: int, R, rot_origin, lab: bool):
    """The tracers at snapshot ``snapshot`` as a point cloud (one vertex each) with their number and flags."""
    import pyvista

    step = int(ds.frame.values[snapshot])
    p = np.asarray(ds.tracer_position.values[step], dtype=float)
    cloud = pyvista.PolyData(D.to_lab(p, R, rot_origin) if lab else p.copy())
    cloud.point_data["tracer"] = np.asarray(ds.tracer.values, dtype=np.int32)
    cloud.point_data["at_surface"] = np.asarray(ds.tracer_at_surface.values[step], dtype=np.int8)
    cloud.point_data["in_layer"] = np.asarray(ds.tracer_in_layer.values[step], dtype=np.int8)
    return cloud


def tracer_paths(ds, rot_origin, lab: bool):
    """Every tracer's path through all the run's steps as one polyline each (lab: each step's point turned by
    that step's orientation), with the point data of :func:`tracer_points` plus ``time`` and ``revolutions``."""
    import pyvista

    p = np.asarray(ds.tracer_position.values, dtype=float)  # (time, tracer, 3)
    steps, count = p.shape[:2]
    if lab:
        R = np.asarray(ds.orientation.values, dtype=float)
        p = np.einsum("tij,tnj->tni", R, p - np.asarray(rot_origin, dtype=float))
    points = np.ascontiguousarray(p.transpose(1, 0, 2).reshape(-1, 3))  # tracer by tracer, steps in order
    lines = np.hstack([np.full((count, 1), steps), np.arange(count * steps).reshape(count, steps)]).ravel()
    paths = pyvista.PolyData(points, lines=lines)
    t = np.asarray(ds.time.values, dtype=float)
    paths.point_data["tracer"] = np.repeat(np.asarray(ds.tracer.values, dtype=np.int32), steps)
    paths.point_data["time"] = np.tile(t, count)
    paths.point_data["revolutions"] = np.tile(t / D.TWO_PI, count)
    paths.point_data["at_surface"] = np.asarray(ds.tracer_at_surface.values, dtype=np.int8).T.ravel()
    paths.point_data["in_layer"] = np.asarray(ds.tracer_in_layer.values, dtype=np.int8).T.ravel()
    return paths


def _stamp(mesh, t: float, step: int, R: np.ndarray, **vectors) -> None:
    mesh.field_data["time"] = np.array([t])
    mesh.field_data["revolutions"] = np.array([t / D.TWO_PI])
    mesh.field_data["step"] = np.array([int(step)])
    mesh.field_data["orientation"] = np.asarray(R, dtype=float).ravel()
    for name, v in vectors.items():
        mesh.field_data[name] = np.asarray(v, dtype=float)


def export_vtk(ds, out_dir, stem: str = "run", frame: str = "lab") -> Path:
    """Write run dataset ``ds`` as VTK files in ``out_dir`` (see the module doc); returns the ``.pvd`` collection.

    ``frame``: ``"lab"`` or ``"container"``.  Raises :class:`ExportError` for an unknown
    frame or an ``out_dir`` that is a file (or has one above it).
    """
    if frame not in FRAMES:
        raise ExportError(f"--frame must be one of {', '.join(FRAMES)}; got {frame!r}")
    out = check_out_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lab = frame == "lab"
    grid = D.grid_of(ds)
    open_frac = np.asarray(ds.open_fraction.values, dtype=float)
    rot_origin = D.rotation_origin(ds)
    orientations = D.frame_orientations(ds)
    times = np.asarray(ds.frame_time.values, dtype=float)
    steps = np.asarray(ds.frame.values, dtype=int)
    axes_lab = rotation_axes(np.asarray(ds.orientation.values), steps)
    wall = container_mesh(open_frac, grid.origin, grid.h)
    corners = np.asarray(wall.points) if wall.n_points else np.asarray(grid.origin)[None, :]
    radius = float(np.linalg.norm(corners - rot_origin, axis=1).max()) or grid.h
    centre = np.zeros(3) if lab else rot_origin

    static = {}
    if not lab:
        static["container"] = f"{stem}_container.vtp"
        wall.save(out / static["container"])
    else:
        static["gravity"] = f"{stem}_gravity.vtp"
        g = _arrow(centre, (0.0, 0.0, -1.0), radius)
        g.field_data["gravity"] = np.array([0.0, 0.0, -1.0])
        g.save(out / static["gravity"])

    entries = []
    for i, (t, step) in enumerate(zip(times, steps)):
        R = orientations[i]
        fill = np.asarray(ds.fill[i].values, dtype=float)
        files = dict(static)
        meshes = {}
        meshes["material"] = (_material_mesh(fill, open_frac, grid, R, rot_origin, lab), "vts" if lab else "vti")
        surf = free_surface_mesh(fill, open_frac, grid.origin, grid.h)
        if surf.n_points:
            surf.point_data["height"] = _height_above_plane(np.asarray(surf.points), fill, open_frac, grid)
        meshes["surface"] = (_moved(surf, R, rot_origin, lab), "vtp")
        if lab:
            meshes["container"] = (_moved(wall, R, rot_origin, lab), "vtp")
        else:
            gravity = -(R.T @ np.array([0.0, 0.0, 1.0]))
            arrow = _arrow(centre, gravity, radius)
            meshes["gravity"] = (arrow, "vtp")
        axis = axes_lab[i] if lab else R.T @ axes_lab[i]
        meshes["axis"] = (_axis_line(centre, axis, 1.15 * radius), "vtp")
        if "tracer_position" in ds:
            meshes[TRACER_PART] = (tracer_points(ds, i, R, rot_origin, lab), "vtp")
        for part, (mesh, ext) in meshes.items():
            vectors = {"axis": axis} if part == "axis" else {}
            if part == "gravity":
                vectors["gravity"] = gravity
            _stamp(mesh, float(t), int(step), R, **vectors)
            name = f"{stem}_{part}_{i:04d}.{ext}"
            mesh.save(out / name)
            files[part] = name
        entries.append((float(t) / D.TWO_PI, files))
    if "tracer_position" in ds:
        tracer_paths(ds, rot_origin, lab).save(out / f"{stem}_tracer_paths.vtp")
    pvd = out / f"{stem}.pvd"
    pvd.write_text(_pvd_text(entries), encoding="utf-8")
    return pvd


def _pvd_text(entries) -> str:
    """The .pvd collection: each time step (revolutions) lists its files as named parts."""
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for rev, files in entries:
        for part_no, part in enumerate(PARTS + ((TRACER_PART,) if TRACER_PART in files else ())):
            lines.append(f'    <DataSet timestep="{rev:.12g}" group="" part="{part_no}" name="{part}" '
                         f'file="{files[part]}"/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines)


__all__ = ["FRAMES", "PARTS", "TRACER_PART", "ExportError", "check_out_dir", "rotation_axes", "tracer_points",
           "tracer_paths", "export_vtk"]
