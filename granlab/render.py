"""3-D pictures of the free surface (pyvista, offscreen) and a GIF of one period (VTK files: :mod:`granlab.export`).

**What is drawn.**  The fill is a cell-centred field; it is put on the lattice of cell
centres (:func:`cell_image`).  The *container* is the ``open_fraction = 1/2`` contour of the
open fraction (padded by closed cells, so the outline is closed), drawn translucent.  The
*free surface* is the ``1/2`` contour of ``fill / open_fraction``, the same level set the
diagnostics fit (:mod:`granlab.surface`).  Taken as it is, that level set would also run
along every wall the material touches (outside the container the ratio is 0), so before
contouring the ratio of every closed or nearly closed cell (open fraction < 1/2) is replaced
by that of the nearest open cell (a nearest-neighbour extension across the wall), and the
contour is then clipped to ``open_fraction >= 1/2``: the free surface ends on the drawn
container wall, and the material's contact with the walls is not drawn as surface.

**Lab frame.**  Each snapshot is turned by its orientation ``R`` about the rotation axis's
``origin`` (``p_lab = R (p - origin)``) and drawn from one fixed camera: looking at the
origin mostly across the rotation axis (the scene's ``rotation.axis``), a little along it
and from above, far enough away that the container fits at every orientation.  The surface
is coloured by its height above the snapshot's best-fit plane, in cells (diverging map,
limits shared by all pictures of a run): humps are red, bowls blue.  The rotation axis is
drawn as a grey line.

**Headless.**  VTK renders without a display through EGL with Mesa's software renderer:
:func:`configure_headless` sets ``pyvista.OFF_SCREEN`` and, when no ``DISPLAY`` is set,
``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`` (before VTK makes a window).  The VTK
wheel from PyPI brings everything but the system's ``libEGL.so.1`` (Debian: ``libegl1``
and ``libegl-mesa0``; ``libgl1-mesa-dri`` for the software rasteriser).  Without a GL
library VTK aborts the process rather than raising, so :func:`rendering_available` first
renders once in a child process and the report skips its pictures (with the reason) when
that fails.  GIFs are written with Pillow.
"""

from __future__ import annotations

import functools
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

from . import diagnostics as D

#: picture size (pixels) of the phase images and of the GIF's frames
WINDOW = (640, 480)

#: the container outline's opacity
CONTAINER_OPACITY = 0.18

#: container edges drawn where the (smoothed) wall turns by more than this, degrees
FEATURE_ANGLE = 50.0

#: the smallest colour limit of the surface's height above its plane, cells
MIN_HEIGHT_LIMIT = 0.1

#: Taubin smoothing passes of the drawn surface (pictures only; diagnostics and export use the raw level set):
#: they take out the cell-scale terraces of a level set interpolated between cell centres without shrinking it
SMOOTH_ITERATIONS = 20


def configure_headless() -> None:
    """Offscreen rendering; EGL when no X display is set (must run before the first render window)."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista

    pyvista.OFF_SCREEN = True


_PROBE = """
import sys
from granlab.render import configure_headless
configure_headless()
import pyvista
p = pyvista.Plotter(off_screen=True, window_size=(64, 48))
p.add_mesh(pyvista.Sphere())
img = p.screenshot(return_img=True)
p.close()
sys.exit(0 if img.shape[0] == 48 else 3)
"""


@functools.lru_cache(maxsize=1)
def rendering_available(timeout: float = 120.0) -> tuple[bool, str]:
    """(True, "") when an offscreen render works here, else (False, why): tried once per process, in a child process."""
    env = dict(os.environ)
    if not env.get("DISPLAY"):
        env.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=timeout, env=env)
    except (OSError, subprocess.SubprocessError) as e:
        return False, f"the render probe did not run: {e}"
    if proc.returncode == 0:
        return True, ""
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
    return False, f"offscreen rendering failed (exit status {proc.returncode}): {tail[0][:200]}"


# -- meshes ------------------------------------------------------------------------------


def cell_image(origin, h: float, shape, **arrays):
    """pyvista ImageData whose points are the cell centres of a (nz, ny, nx) grid, with the given point arrays."""
    import pyvista

    nz, ny, nx = shape
    img = pyvista.ImageData(dimensions=(nx, ny, nz), spacing=(h, h, h),
                            origin=tuple(np.asarray(origin, dtype=float) + h / 2))
    for name, values in arrays.items():
        img.point_data[name] = np.asarray(values, dtype=float).ravel(order="C")  # (z, y, x) C order: x fastest
    return img


def _extended_ratio(fill, open_frac) -> np.ndarray:
    """fill/open on cells at least half open; elsewhere the ratio of the nearest such cell."""
    open_frac = np.asarray(open_frac, dtype=float)
    ok = open_frac >= 0.5
    ratio = np.where(open_frac > 1e-9, np.asarray(fill, dtype=float) / np.maximum(open_frac, 1e-9), 0.0)
    ratio = np.clip(ratio, 0.0, 1.0)
    if not ok.any():
        return ratio
    _, nearest = ndimage.distance_transform_edt(~ok, return_indices=True)
    return ratio[tuple(nearest)]


def free_surface_mesh(fill, open_frac, origin, h: float):
    """The free surface (container frame): the 1/2 contour of the wall-extended fill/open, clipped to the container."""
    shape = np.shape(open_frac)
    padded_open = np.pad(np.asarray(open_frac, dtype=float), 1)
    padded_ratio = np.pad(_extended_ratio(fill, open_frac), 1, mode="edge")
    img = cell_image(np.asarray(origin, dtype=float) - h, h, tuple(s + 2 for s in shape),
                     ratio=padded_ratio, open_fraction=padded_open)
    surf = img.contour([0.5], scalars="ratio")
    if surf.n_points == 0:
        return surf
    surf = surf.clip_scalar(scalars="open_fraction", value=0.5, invert=False)
    return surf.extract_surface(algorithm=None) if surf.n_points else surf


def container_mesh(open_frac, origin, h: float):
    """The container wall (container frame): the open_fraction = 1/2 contour, closed by a layer of closed cells."""
    shape = np.shape(open_frac)
    img = cell_image(np.asarray(origin, dtype=float) - h, h, tuple(s + 2 for s in shape),
                     open_fraction=np.pad(np.asarray(open_frac, dtype=float), 1))
    return img.contour([0.5], scalars="open_fraction")


def _transform(mesh, R, rot_origin):
    """A copy of ``mesh`` moved to the lab frame: p -> R (p - origin)."""
    out = mesh.copy()
    if out.n_points:
        out.points = D.to_lab(np.asarray(out.points), R, rot_origin)
    return out


# -- the view ----------------------------------------------------------------------------


def view_direction(axis) -> np.ndarray:
    """Unit vector from the focal point to the camera: mostly across ``axis``, a little along it, from above."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    ez = np.array([0.0, 0.0, 1.0])
    across = np.cross(a, ez)
    if np.linalg.norm(across) < 1e-6:
        across = np.array([1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    if across[1] > 0 or (abs(across[1]) < 1e-9 and across[0] < 0):
        across = -across
    d = 0.85 * across + 0.3 * a + 0.5 * ez
    return d / np.linalg.norm(d)


def species_view_direction(axis) -> np.ndarray:
    """The species pictures' camera direction: mostly along ``axis``, a little across it, from above.

    The species pictures cut the material by a plane normal to the rotation axis
    (:func:`cut_away`): seen from mostly across the axis, as the surface pictures are
    (:func:`view_direction`), that cut would be edge-on; from here it is seen nearly face-on.
    """
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    across = view_direction(a) - a * float(view_direction(a) @ a)
    across[2] = 0.0
    if np.linalg.norm(across) < 1e-9:
        across = np.array([1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    d = 0.3 * across + 0.8 * a + 0.5 * np.array([0.0, 0.0, 1.0])
    return d / np.linalg.norm(d)


def framed_camera(points, direction, window=WINDOW, view_angle: float = 30.0, margin: float = 1.12):
    """(focal point, camera position) that look along ``-direction`` at ``points`` (lab frame) and fit them.

    The focal point is the centre of the points' box as the camera sees it (across and up
    the picture); the camera stands back until every point lies inside the view angle
    vertically and, scaled by the window's aspect, horizontally, with ``margin`` to spare.
    Framing on the container's own extent, not on a sphere about the rotation axis, lets
    a container that reaches far from its axis on one side (a V-blender) fill the picture.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(-d, up)
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else np.array([1.0, 0.0, 0.0])
    true_up = np.cross(right, -d)
    across, height, depth = pts @ right, pts @ true_up, pts @ d
    focal = (right * (across.max() + across.min()) / 2 + true_up * (height.max() + height.min()) / 2
             + d * (depth.max() + depth.min()) / 2)
    half = math.tan(math.radians(view_angle) / 2)
    aspect = window[0] / window[1]
    rel = pts - focal
    # a point at depth z toward the camera, offset (u, v) across and up the picture, fits at distance D
    # when |v| <= half (D - z) and |u| <= aspect half (D - z)
    z = rel @ d
    need = np.maximum(np.abs(rel @ true_up) / half, np.abs(rel @ right) / (half * aspect)) * margin + z
    distance = float(need.max()) if len(need) else 1.0
    return focal, focal + d * distance


def material_solid(fill, open_frac, rgb, origin, h: float):
    """The material as a solid (container frame): the region where the wall-extended fill/open is at least 1/2.

    Bounded by the same level set as :func:`free_surface_mesh` and by the wall
    (``open_fraction = 1/2``); ``rgb`` (z, y, x, 3) are the colours of the cells, carried as
    point data ``rgb`` and interpolated across the cut faces.
    """
    shape = np.shape(open_frac)
    padded_open = np.pad(np.asarray(open_frac, dtype=float), 1)
    padded_ratio = np.pad(_extended_ratio(fill, open_frac), 1, mode="edge")
    img = cell_image(np.asarray(origin, dtype=float) - h, h, tuple(s + 2 for s in shape),
                     ratio=padded_ratio, open_fraction=padded_open)
    img.point_data["rgb"] = np.pad(np.asarray(rgb, dtype=float), ((1, 1), (1, 1), (1, 1), (0, 0)),
                                   mode="edge").reshape(-1, 3)
    solid = img.clip_scalar(scalars="ratio", value=0.5, invert=False)
    if solid.n_points:
        solid = solid.clip_scalar(scalars="open_fraction", value=0.5, invert=False)
    return solid


def cut_away(solid, normal, point):
    """The boundary of ``solid`` with the half on the ``normal`` side of the plane through ``point`` taken away."""
    if not solid.n_points:
        return solid.extract_surface(algorithm=None)
    kept = solid.clip(normal=tuple(float(c) for c in normal), origin=tuple(float(c) for c in point), invert=True)
    return kept.extract_surface(algorithm=None)


class RunPictures:
    """Pictures of one run: the container, the free surface of chosen snapshots, in one fixed lab-frame view."""

    def __init__(self, ds, window=WINDOW):
        configure_headless()
        self.ds = ds
        self.window = tuple(window)
        self.grid = D.grid_of(ds)
        self.open_frac = np.asarray(ds.open_fraction.values)
        self.rot_origin = D.rotation_origin(ds)
        self.orientations = D.frame_orientations(ds)
        config = D.scene_config(ds)
        self.axis = np.asarray(config.get("rotation", {}).get("axis", (0.0, 1.0, 0.0)), dtype=float)
        self.container = container_mesh(self.open_frac, self.grid.origin, self.grid.h)
        self.container_edges = (self.container.smooth_taubin(n_iter=30, pass_band=0.05)
                                .extract_feature_edges(feature_angle=FEATURE_ANGLE, boundary_edges=False,
                                                       non_manifold_edges=False, manifold_edges=False)
                                if self.container.n_points else None)
        pts = np.asarray(self.container.points) if self.container.n_points else np.zeros((1, 3))
        self.radius = float(np.linalg.norm(pts - self.rot_origin, axis=1).max()) or 1.0
        self._surfaces = {}
        self._fits = {}
        self._fit_heights = {}

    def surface(self, index: int):
        """(lab-frame free surface with its 'height' array in cells, best-fit plane normal) of snapshot ``index``."""
        if index not in self._surfaces:
            R = self.orientations[index]
            surf = free_surface_mesh(self.ds.fill[index].values, self.open_frac, self.grid.origin, self.grid.h)
            surf = _transform(surf, R, self.rot_origin)
            pts = D.snapshot_surface(self.ds, index)
            fit = D.fit_quadric(pts)
            ok = np.all(np.isfinite(fit.normal)) and len(pts)
            self._fits[index] = fit
            self._fit_heights[index] = (pts - pts.mean(axis=0)) @ fit.normal / self.grid.h if ok else None
            if surf.n_points:
                if SMOOTH_ITERATIONS:
                    surf = surf.smooth_taubin(n_iter=SMOOTH_ITERATIONS, pass_band=0.1)
                if ok:
                    height = (np.asarray(surf.points) - pts.mean(axis=0)) @ fit.normal / self.grid.h
                else:
                    height = np.zeros(surf.n_points)
                surf.point_data["height"] = height
            self._surfaces[index] = surf
        return self._surfaces[index]

    def height_limit(self, indices) -> float:
        """Symmetric colour limit (cells) for the surfaces of ``indices``: the largest |height| of the fitted points.

        Those are the surface points the diagnostics fit, away from the walls (where the
        drawn surface bends to meet the wall and would take the whole colour range); at
        least :data:`MIN_HEIGHT_LIMIT`.
        """
        top = MIN_HEIGHT_LIMIT
        for i in indices:
            self.surface(int(i))
            fit_heights = self._fit_heights.get(int(i))
            if fit_heights is not None and len(fit_heights):
                top = max(top, float(np.abs(fit_heights).max()))
        return top

    def _plotter(self):
        import pyvista

        p = pyvista.Plotter(off_screen=True, window_size=self.window)
        p.set_background("white")
        p.enable_anti_aliasing("ssaa")  # VTK with EGL has no FXAA; SSAA works there, at a higher cost a frame in software
        d = view_direction(self.axis)
        dist = self.radius / math.sin(math.radians(15.0)) * 1.08
        p.camera.focal_point = (0.0, 0.0, 0.0)
        p.camera.position = tuple(d * dist)
        p.camera.up = (0.0, 0.0, 1.0)
        p.camera.view_angle = 30.0
        p.camera.clipping_range = (dist * 0.05, dist * 3.0)
        return p

    def draw(self, p, index: int, limit: float, label: str | None = None) -> None:
        """Add snapshot ``index`` (container, axis, surface, label) to plotter ``p``."""
        import pyvista

        p.clear_actors()
        R = self.orientations[index]
        wall = _transform(self.container, R, self.rot_origin)
        if wall.n_points:
            p.add_mesh(wall, color="#8fa8c8", opacity=CONTAINER_OPACITY, smooth_shading=False, name="container", render=False)
            edges = self.container_edges
            if edges is not None and edges.n_points:
                p.add_mesh(_transform(edges, R, self.rot_origin), color="#55657a", line_width=1.5, name="edges",
                           render=False)
        axis_lab = R @ (self.axis / np.linalg.norm(self.axis))
        p.add_mesh(pyvista.Line(tuple(-1.15 * self.radius * axis_lab), tuple(1.15 * self.radius * axis_lab)),
                   color="#777777", line_width=2, name="axis", render=False)
        surf = self.surface(index)
        if surf.n_points:
            p.add_mesh(surf, scalars="height", cmap="coolwarm", clim=(-limit, limit), smooth_shading=True,
                       show_scalar_bar=False, name="surface", render=False)
        p.add_scalar_bar(title="height above plane (cells)", n_labels=3, fmt="%.1f", position_x=0.28, width=0.44,
                         height=0.07, color="black", title_font_size=12, label_font_size=11, render=False) \
            if surf.n_points else None
        if label:
            p.add_text(label, position="upper_left", font_size=10, color="black", name="label", render=False)

    def frame_label(self, index: int, phase_start: float) -> str:
        """Phase, time, inclination and curvature (> 0 convex, a bowl) of snapshot ``index``."""
        t = float(self.ds.frame_time.values[index])
        self.surface(index)
        fit = self._fits[index]
        text = f"phase {math.degrees(t - phase_start):.0f} deg  (t = {t / D.TWO_PI:.3g} rev)"
        if np.isfinite(fit.inclination_deg):
            text += f"\ninclination {fit.inclination_deg:.1f} deg"
        if np.isfinite(fit.curvature):
            word = D.curvature_word(fit.curvature, self.grid.h * max(self.grid.shape))
            shape = {"convex": ": a bowl", "concave": ": a hump"}.get(word, "")
            text += f"\ncurvature {fit.curvature:+.2f} /m ({word}{shape})"
        return text

    def images(self, indices, phase_start: float, limit: float | None = None):
        """Yield (index, RGB array) for each snapshot of ``indices``, one plotter for all."""
        limit = self.height_limit(indices) if limit is None else limit
        p = self._plotter()
        try:
            for i in indices:
                self.draw(p, int(i), limit, self.frame_label(int(i), phase_start))
                p.render()  # the meshes were added without rendering; screenshot() alone may show the last frame
                yield int(i), p.screenshot(return_img=True)
        finally:
            p.close()


def choose_phases(frame_phase: np.ndarray, count: int = 6) -> np.ndarray:
    """Indices into ``frame_phase`` of the snapshots nearest to ``count`` phases evenly spread over the period

    (the period's end and each ``1/count`` of it before; all snapshots when there are no more than ``count``).
    """
    phase = np.asarray(frame_phase, dtype=float)
    n = len(phase)
    if n <= count:
        return np.arange(n)
    length = phase.max()
    targets = length * np.arange(1, count + 1) / count
    return np.unique([int(np.argmin(np.abs(phase - t))) for t in targets])


def report_phases(phase: D.PhaseSeries, count: int = 6) -> list[int]:
    """Snapshot indices of the ``count`` phases the report shows (:func:`choose_phases` over the last period)."""
    all_idx = [int(i) for i in phase.frame_index]
    return [all_idx[k] for k in choose_phases(phase.frame_phase, count)] if all_idx else []


def render_run(ds, out_dir, phase: D.PhaseSeries, count: int = 6, gif: bool = True, window=WINDOW,
               prefix: str = "surface", pictures: RunPictures | None = None) -> dict:
    """Write ``count`` phase pictures (PNG) of the last period and a GIF of every snapshot in it.

    ``pictures``: the run's :class:`RunPictures` when the caller has one (its meshes are
    reused), else one is made.  Returns {"phases": [(file name, phase in degrees, time in
    rev)], "gif": file name or None}.
    """
    from PIL import Image

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pics = pictures if pictures is not None else RunPictures(ds, window)
    all_idx = [int(i) for i in phase.frame_index]
    if not all_idx:
        return {"phases": [], "gif": None}
    limit = pics.height_limit(all_idx)
    chosen = set(report_phases(phase, count))
    phases, frames = [], []
    for i, img in pics.images(all_idx, phase.start, limit):
        if i in chosen:
            t = float(ds.frame_time.values[i])
            name = f"{prefix}_{len(phases):02d}.png"
            Image.fromarray(img).save(out_dir / name)
            phases.append((name, math.degrees(t - phase.start), t / D.TWO_PI))
        if gif:
            frames.append(Image.fromarray(img).convert("P", palette=Image.Palette.ADAPTIVE, colors=128))
    gif_name = None
    if gif and frames:
        gif_name = f"{prefix}_period.gif"
        duration = max(120, int(4000 / len(frames)))  # one period in about 4 s
        frames[0].save(out_dir / gif_name, save_all=True, append_images=frames[1:], duration=duration, loop=0,
                       optimize=False)
    return {"phases": phases, "gif": gif_name}


__all__ = [
    "configure_headless", "rendering_available", "cell_image", "free_surface_mesh", "container_mesh",
    "view_direction", "species_view_direction", "framed_camera", "material_solid", "cut_away", "RunPictures", "choose_phases", "report_phases", "render_run",
]
