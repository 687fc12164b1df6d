"""The mixing part of a study's report: per run its curves, cross-sections and species pictures; per study the
curves of every run in one figure and the tau-bias scatter.

Per run with species (``run-NN/``)::

    mixing.png            intensity of segregation, Lacey index and unreached fraction against revolutions
    sections.png          the species on the container frame's three mid-planes at up to four chosen revolutions
    species_NN.png        the species at those revolutions, the material whole and cut open (:class:`SpeciesView`)
    species.gif           the same at every snapshot (at most ``GIF_FRAMES``), animated

Per run with tracers (``[tracers]``)::

    tracer_paths.png      a few tracers' paths in 3-D, container frame and lab, inside the container's outline
    surface_returns.png   the histogram of the tracers' return intervals to the surface (revolutions)

Per study: ``mixing_curves.png`` (the intensity of segregation of every run) and
``tau_bias.png`` (each run's fitted time constant against its asymptotic value).  A cell's
colour mixes the species' colours by their concentrations (``PALETTE``), so a mixture
of two species shows as their blend; every figure has one legend of the species' colours.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

#: one colour per species (RGB in [0, 1]), at most 8 species
PALETTE = np.array([[0.84, 0.15, 0.16], [0.12, 0.47, 0.71], [1.00, 0.73, 0.06], [0.17, 0.63, 0.17],
                    [0.58, 0.40, 0.74], [0.55, 0.34, 0.29], [0.09, 0.75, 0.81], [0.50, 0.50, 0.50]])
#: revolutions shown in the cross-sections and the surface pictures (at most this many)
CHOSEN = 4
#: the most snapshots the animation shows (evenly spread over the run), and its frames' size (pixels; the
#: species pictures' aspect, two views side by side)
GIF_FRAMES = 30
GIF_SIZE = (600, 276)
#: points of a series kept in summary.json
SERIES_POINTS = 300
#: tracers whose paths the 3-D figure draws (at most)
PATHS = 6
#: triangles of the container wall drawn translucent behind the tracer paths (the wall is decimated to about this)
OUTLINE_TRIANGLES = 1500


def has_species(ds) -> bool:
    return "concentration" in ds


def colours(concentration: np.ndarray) -> np.ndarray:
    """(..., 3) colours of concentrations (species, ...): the species' colours mixed by concentration."""
    c = np.moveaxis(np.asarray(concentration, dtype=float), 0, -1)
    return c @ PALETTE[: c.shape[-1]]


def chosen_frames(ds, count: int = CHOSEN) -> list[int]:
    """Snapshots nearest to ``count`` revolutions spread evenly from the start to the end of the run."""
    t = ds.frame_time.values / (2 * math.pi)
    targets = np.linspace(0.0, t[-1], count)
    return sorted({int(np.argmin(np.abs(t - x))) for x in targets})


def _thin(a: np.ndarray, points: int = SERIES_POINTS) -> list:
    step = max(1, int(math.ceil(len(a) / points)))
    idx = np.r_[np.arange(0, len(a), step), len(a) - 1] if len(a) else np.arange(0)
    return [float(v) for v in np.asarray(a)[np.unique(idx)]]


def mixing_summary(ds) -> dict:
    """The run's mixing numbers and its thinned series (revolutions, intensity, Lacey, unreached fraction)."""
    rev = ds.time.values / (2 * math.pi)
    material = float(ds.material_volume.values[0]) or 1.0
    unreached = ds.unreached_volume.values / material
    config = json.loads(ds.attrs.get("species_config", "{}"))
    return {
        "species": [str(s) for s in ds.species.values],
        "layer": str(config.get("layer", "mixed")),  # runs from before the stratified layer mixed it
        "diffusivity": float(config.get("diffusivity", 0.0)),
        "tau_revolutions": float(ds.attrs.get("mixing_tau", math.nan)),
        "bias": float(ds.attrs.get("mixing_bias", math.nan)),
        "lacey_sample_cells": int(ds.attrs.get("lacey_sample_cells", 0)),
        "final_intensity": float(ds.segregation_intensity.values[-1]),
        "final_lacey": float(ds.lacey_index.values[-1]),
        "final_unreached_fraction": float(unreached[-1]),
        "species_drift": float(np.abs(ds.species_volume.values - ds.species_volume.values[0]).max() / material),
        "series": {"revolutions": _thin(rev), "intensity": _thin(ds.segregation_intensity.values),
                   "lacey": _thin(ds.lacey_index.values), "unreached": _thin(unreached)},
    }


def plot_mixing(summary: dict, path: Path) -> str:
    from matplotlib.figure import Figure

    s = summary["series"]
    fig = Figure(figsize=(7, 3.6))
    ax = fig.subplots()
    ax.plot(s["revolutions"], s["intensity"], label="intensity of segregation")
    ax.plot(s["revolutions"], s["lacey"], label=f"Lacey index ({summary['lacey_sample_cells']}-cell samples)")
    ax.plot(s["revolutions"], s["unreached"], "--", label="unreached fraction")
    tau, bias = summary["tau_revolutions"], summary["bias"]
    if math.isfinite(tau):
        ax.axhline(bias, color="grey", lw=0.8, ls=":")
        ax.set_title(f"fit: tau = {tau:.3g} rev, bias = {bias:.3g}", fontsize=9)
    ax.set_xlabel("revolutions")
    ax.set_ylim(-0.02, 1.05)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path.name


#: the colours of a section's cells that hold no material: empty inside the container, and outside it
EMPTY_COLOUR = 1.0
OUTSIDE_COLOUR = 0.85


def species_handles(ds) -> list:
    """Legend patches: each species' colour and name, then the empty and the outside cells."""
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=PALETTE[i], label=str(name)) for i, name in enumerate(ds.species.values)]
    handles.append(Patch(facecolor=(EMPTY_COLOUR,) * 3, edgecolor="0.6", label="empty"))
    handles.append(Patch(facecolor=(OUTSIDE_COLOUR,) * 3, label="outside the container"))
    return handles


def plot_sections(ds, frames: list[int], path: Path) -> str:
    """The species on the three container-frame mid-planes (rows: the chosen snapshots), one legend for all."""
    from matplotlib.figure import Figure

    from .. import diagnostics as D

    conc = ds.concentration
    fill = ds.fill
    open_frac = ds.open_fraction.values
    nz, ny, nx = open_frac.shape
    grid = D.grid_of(ds)
    span = {a: (grid.origin[n], grid.origin[n] + grid.h * grid.shape[2 - n]) for n, a in enumerate("xyz")}
    planes = (("y", ny // 2, "x", "z"), ("x", nx // 2, "y", "z"), ("z", nz // 2, "x", "y"))
    fig = Figure(figsize=(3 * len(planes), 2.8 * len(frames) + 0.5))
    axes = fig.subplots(len(frames), len(planes), squeeze=False)
    for row, f in enumerate(frames):
        c = conc[f].values
        material = fill[f].values > 0
        rgb = colours(c)
        rgb[~material] = EMPTY_COLOUR
        rgb[open_frac <= 0] = OUTSIDE_COLOUR
        for col, (axis, i, h_name, v_name) in enumerate(planes):
            sl = {"z": (i, slice(None), slice(None)), "y": (slice(None), i, slice(None)),
                  "x": (slice(None), slice(None), i)}[axis]
            img = rgb[sl]  # (z, x) / (z, y) / (y, x)
            ax = axes[row, col]
            ax.imshow(img, origin="lower", interpolation="nearest", extent=(*span[h_name], *span[v_name]))
            ax.tick_params(labelsize=6)
            ax.set_xlabel(f"{h_name} (m)", fontsize=7)
            ax.set_ylabel(f"{v_name} (m)", fontsize=7)
            rev = float(ds.frame_time.values[f]) / (2 * math.pi)
            middle = grid.origin["xyz".index(axis)] + (i + 0.5) * grid.h
            ax.set_title(f"{axis} = {middle:.3g} m, t = {rev:.3g} rev", fontsize=8)
    handles = species_handles(ds)
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.45 / fig.get_figheight()))
    fig.savefig(path, dpi=90)
    return path.name


def extended_colours(ds, index: int) -> np.ndarray:
    """(z, y, x, 3) species colours of snapshot ``index``; an empty cell takes its nearest material cell's colour.

    The extension lets the colours interpolated between cell centres on the material's
    boundary (half a cell outside the material cells) be the species', not a blend with white.
    """
    from scipy import ndimage

    material = ds.fill[index].values > 0
    rgb = colours(ds.concentration[index].values)
    if not material.any():
        return np.ones(material.shape + (3,))
    _, nearest = ndimage.distance_transform_edt(~material, return_indices=True)
    return rgb[tuple(nearest)]


def container_centre(ds) -> np.ndarray:
    """The container's centroid (container frame, m): the open cells' centres weighted by their open fraction."""
    from .. import diagnostics as D

    grid = D.grid_of(ds)
    w = np.asarray(ds.open_fraction.values, dtype=float)
    x, y, z = grid.centres()
    return np.array([float((w * np.broadcast_to(a, w.shape)).sum() / w.sum()) for a in (x, y, z)])


def legend_entries(ds) -> list[list]:
    """[[species name, its colour], ...]: the legend of a species figure."""
    return [[str(name), PALETTE[i].tolist()] for i, name in enumerate(ds.species.values)]


#: the species pictures' size (pixels): two views side by side
SPECIES_WINDOW = (1000, 460)


class SpeciesView:
    """The species pictures of a run, two views of the material in the lab side by side under one camera:

    * left, the whole material: its free surface and, through the translucent wall, where
      it touches the wall;
    * right, the same cut open by the plane normal to the rotation axis through the
      container's centre, the half towards the camera taken away: the cut shows the species
      inside the bed.

    The camera looks mostly along the rotation axis from above
    (:func:`granlab.render.species_view_direction`) and frames the container
    (:func:`granlab.render.framed_camera`); one legend names the species' colours.
    """

    def __init__(self, ds, window=SPECIES_WINDOW):
        from ..render import RunPictures, species_view_direction

        self.ds = ds
        self.window = tuple(window)
        self.pics = RunPictures(ds, (window[0] // 2, window[1]))
        self.direction = species_view_direction(self.pics.axis)
        self.centre = container_centre(ds)
        self.legend = legend_entries(ds)
        self.axis = self.pics.axis / np.linalg.norm(self.pics.axis)

    def plotter(self):
        import pyvista

        p = pyvista.Plotter(off_screen=True, window_size=self.window, shape=(1, 2), border=False)
        p.set_background("white")
        p.enable_anti_aliasing("ssaa")  # VTK with EGL has no FXAA (as the surface pictures)
        return p

    def wall_points(self, index: int) -> np.ndarray:
        """The container wall's points in the lab at snapshot ``index`` (what the camera frames)."""
        from .. import diagnostics as D

        pts = np.asarray(self.pics.container.points) if self.pics.container.n_points else self.centre[None, :]
        return D.to_lab(pts, self.pics.orientations[index], self.pics.rot_origin)

    def material(self, index: int, cut: bool):
        """The material's boundary at snapshot ``index`` in the lab, point data ``rgb``; ``cut``: cut open (class doc)."""
        from .. import diagnostics as D
        from ..render import cut_away, material_solid

        grid = self.pics.grid
        R = self.pics.orientations[index]
        solid = material_solid(self.ds.fill[index].values, self.pics.open_frac, extended_colours(self.ds, index),
                               grid.origin, grid.h)
        if cut:
            towards_camera = self.axis if float((R @ self.axis) @ self.direction) >= 0 else -self.axis
            surf = cut_away(solid, towards_camera, self.centre)
        else:
            surf = solid.extract_surface(algorithm=None)
        if surf.n_points:
            surf.points = D.to_lab(np.asarray(surf.points), R, self.pics.rot_origin)
        return surf

    def _container(self, p, index: int) -> None:
        from ..render import CONTAINER_OPACITY, _transform

        R = self.pics.orientations[index]
        wall = _transform(self.pics.container, R, self.pics.rot_origin)
        if wall.n_points:
            p.add_mesh(wall, color="#8fa8c8", opacity=CONTAINER_OPACITY, smooth_shading=False, render=False)
        edges = self.pics.container_edges
        if edges is not None and edges.n_points:
            p.add_mesh(_transform(edges, R, self.pics.rot_origin), color="#55657a", line_width=1.5, render=False)

    def draw(self, p, index: int, framing) -> None:
        """Snapshot ``index`` on plotter ``p`` (from :meth:`plotter`) under the camera ``framing``."""
        p.clear_actors()
        rev = float(self.ds.frame_time.values[index]) / (2 * math.pi)
        focal, position = framing
        distance = float(np.linalg.norm(np.asarray(position) - np.asarray(focal)))
        for col, cut in ((0, False), (1, True)):
            p.subplot(0, col)
            self._container(p, index)
            surf = self.material(index, cut)
            if surf.n_points:
                p.add_mesh(surf, scalars="rgb", rgb=True, smooth_shading=True, ambient=0.3, diffuse=0.75,
                           render=False)
            text = f"t = {rev:.3g} rev: the material" if not cut else "cut normal to the rotation axis"
            p.add_text(text, position="upper_left", font_size=9, color="black", render=False)
            p.camera.focal_point = tuple(focal)
            p.camera.position = tuple(position)
            p.camera.up = (0.0, 0.0, 1.0)
            p.camera.view_angle = 30.0
            p.camera.clipping_range = (distance * 0.05, distance * 3.0)
        p.add_legend(labels=self.legend, bcolor="white", border=True, size=(0.16, 0.03 + 0.035 * len(self.legend)),
                     loc="upper right", face="rectangle")
        p.render()

    def framing(self, indices):
        """The camera that fits the container at every snapshot of ``indices``."""
        from ..render import framed_camera

        points = np.concatenate([self.wall_points(i) for i in indices])
        return framed_camera(points, self.direction, (self.window[0] // 2, self.window[1]))


def render_species(ds, out_dir: Path, frames: list[int]) -> dict:
    """The species pictures (:class:`SpeciesView`): PNGs of ``frames``, each framed on the container as it
    stands then, and a GIF of up to ``GIF_FRAMES`` snapshots under one camera that fits them all."""
    from PIL import Image

    view = SpeciesView(ds)
    n = ds.sizes["frame"]
    every = max(1, int(math.ceil(n / GIF_FRAMES)))
    gif_indices = sorted(set(range(0, n, every)) | {n - 1})
    p = view.plotter()
    pngs, gif = [], []
    try:
        for index in frames:
            view.draw(p, index, view.framing([index]))
            name = f"species_{len(pngs):02d}.png"
            Image.fromarray(p.screenshot(return_img=True)).save(out_dir / name)
            pngs.append({"file": name, "time_rev": float(ds.frame_time.values[index]) / (2 * math.pi)})
        framing = view.framing(gif_indices)
        p.window_size = GIF_SIZE  # the GIF's frames drawn at their own size: cheaper than drawing large and shrinking
        for index in gif_indices:
            view.draw(p, index, framing)
            frame = Image.fromarray(p.screenshot(return_img=True))
            gif.append(frame.convert("P", palette=Image.Palette.ADAPTIVE, colors=64))
    finally:
        p.close()
    name = None
    if gif:
        name = "species.gif"
        gif[0].save(out_dir / name, save_all=True, append_images=gif[1:], duration=max(100, int(6000 / len(gif))),
                    loop=0, optimize=False)
    return {"surfaces": pngs, "gif": name}


def report_run_mixing(ds, run_dir: Path, images: bool) -> dict:
    """The mixing numbers and figures of one run (``run_dir``); {} for a run without species."""
    if not has_species(ds):
        return {}
    run_dir = Path(run_dir)
    summary = mixing_summary(ds)
    frames = chosen_frames(ds)
    files = {"mixing": plot_mixing(summary, run_dir / "mixing.png"),
             "sections": plot_sections(ds, frames, run_dir / "sections.png")}
    if images:
        files.update(render_species(ds, run_dir, frames))
    summary["files"] = files
    return summary


def has_tracers(ds) -> bool:
    return "tracer_position" in ds


def tracer_summary(ds) -> dict:
    """The run's tracer numbers: count, mean surface and layer fractions, the return intervals' statistics."""
    intervals = np.asarray(ds.surface_return_interval.values, dtype=float)
    some = len(intervals) > 0
    return {"tracers": int(ds.sizes["tracer"]),
            "mean_surface_fraction": float(ds.surface_fraction.mean()),
            "mean_layer_fraction": float(ds.layer_fraction.mean()),
            "return_intervals": int(len(intervals)),
            "tracers_returning": int((ds.surface_return_count.values > 0).sum()),
            "median_return_revolutions": float(np.median(intervals)) if some else math.nan,
            "mean_return_revolutions": float(intervals.mean()) if some else math.nan}


def path_tracers(ds, count: int = PATHS) -> list[int]:
    """The tracers whose paths are drawn: up to ``count``, spread evenly over the tracers' numbers."""
    n = int(ds.sizes["tracer"])
    return sorted({int(round(v)) for v in np.linspace(0, n - 1, min(count, n))})


def _container_outline(ax, ds, orientation=None) -> np.ndarray:
    """The container wall, translucent, shaded and decimated, on the 3-D axes ``ax``; returns its points.

    Container frame, or the lab frame of ``orientation`` (container to lab, about ``rotation.origin``).
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .. import diagnostics as D
    from ..render import container_mesh

    grid = D.grid_of(ds)
    wall = container_mesh(np.asarray(ds.open_fraction.values), grid.origin, grid.h)
    if not wall.n_points:
        return np.zeros((0, 3))
    wall = wall.triangulate()
    if wall.n_cells > OUTLINE_TRIANGLES:
        wall = wall.decimate(1.0 - OUTLINE_TRIANGLES / wall.n_cells)
    faces = np.asarray(wall.faces).reshape(-1, 4)[:, 1:]
    points = np.asarray(wall.points)
    if orientation is not None:
        points = D.to_lab(points, orientation, D.rotation_origin(ds))
    ax.add_collection3d(Poly3DCollection(points[faces], facecolors="#8fa8c8", linewidths=0, alpha=0.12,
                                         shade=True))
    return points


def _fit_axes(ax, points: np.ndarray) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-9)))


def lab_paths(ds, tracers) -> np.ndarray:
    """(time, len(tracers), 3) the tracers' positions in the lab, each step's turned by that step's orientation."""
    from .. import diagnostics as D

    p = np.asarray(ds.tracer_position.values[:, tracers], dtype=float) - D.rotation_origin(ds)
    return np.einsum("tij,tnj->tni", np.asarray(ds.orientation.values, dtype=float), p)


def _draw_paths(ax, paths: np.ndarray, carried: np.ndarray, tracers) -> list:
    """Each tracer's path: solid where it rests, dotted across the steps the layer carried it; o start, x end."""
    from matplotlib import colormaps
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    cmap = colormaps["tab10"]
    handles = []
    for n, tracer in enumerate(tracers):
        p, colour = paths[:, n], cmap(n % 10)
        segments = np.stack([p[:-1], p[1:]], axis=1)
        flight = carried[1:, n]
        if (~flight).any():
            ax.add_collection3d(Line3DCollection(segments[~flight], colors=[colour], linewidths=1.1))
        if flight.any():
            ax.add_collection3d(Line3DCollection(segments[flight], colors=[colour], linewidths=0.7,
                                                 linestyles="dotted"))
        ax.scatter(*p[0], color=colour, marker="o", s=18)
        ax.scatter(*p[-1], color=colour, marker="x", s=24)
        handles.append(Line2D([], [], color=colour, lw=1.1, label=f"tracer {tracer}"))
    handles.append(Line2D([], [], color="0.3", lw=0.7, ls="dotted", label="carried by the layer"))
    return handles


def plot_tracer_paths(ds, path: Path) -> str:
    """A few tracers' paths (start o, end x), in the container frame and in the lab, inside the container.

    In the container frame a tracer moves only when the flowing layer carries it; in the
    lab it turns with the container while at rest (the container drawn where it stands at
    the end), so the lab shows its circulation through the bed and across the surface.
    """
    from matplotlib.figure import Figure

    from .. import diagnostics as D

    tracers = path_tracers(ds)
    carried = np.asarray(ds.tracer_in_layer.values[:, tracers], dtype=bool)
    container = np.asarray(ds.tracer_position.values[:, tracers], dtype=float)
    lab = lab_paths(ds, tracers)
    fig = Figure(figsize=(11.5, 5.4))
    rev = float(ds.time.values[-1]) / (2 * math.pi)
    for col, (paths, orientation, frame) in enumerate(((container, None, "container frame"),
                                                       (lab, D.frame_orientations(ds)[-1], "lab frame, z up"))):
        ax = fig.add_subplot(1, 2, col + 1, projection="3d")
        wall = _container_outline(ax, ds, orientation)
        handles = _draw_paths(ax, paths, carried, tracers)
        _fit_axes(ax, np.concatenate([wall, paths.reshape(-1, 3)]))
        for name, label in zip("xyz", (ax.set_xlabel, ax.set_ylabel, ax.set_zlabel)):
            label(f"{name} (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(f"{frame}, 0 to {rev:.3g} rev (o start, x end)", fontsize=9)
    fig.legend(handles=handles, loc="upper center", ncol=min(len(handles), 7), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    fig.savefig(path, dpi=100)
    return path.name


#: the most bars of the return-interval histogram
RETURN_BINS = 60


def step_bins(intervals: np.ndarray, steps_per_revolution: int, most: int = RETURN_BINS) -> np.ndarray:
    """Histogram edges (revolutions) centred on whole steps: an interval is a whole number of steps, so bars of
    one step (or of a whole number of steps, at most ``most`` bars) count each value once, with no empty
    bars between steps and no bar that straddles two."""
    step = 1.0 / steps_per_revolution
    lo = int(math.floor(intervals.min() / step + 0.5))
    hi = int(math.floor(intervals.max() / step + 0.5))
    width = max(1, int(math.ceil((hi - lo + 1) / most)))
    return (np.arange(lo, hi + width + 1, width) - 0.5) * step


def plot_surface_returns(ds, summary: dict, path: Path) -> str:
    """The histogram of the return intervals to the surface (revolutions), all tracers together."""
    from matplotlib.figure import Figure

    intervals = np.asarray(ds.surface_return_interval.values, dtype=float)
    fig = Figure(figsize=(6.4, 3.6))
    ax = fig.subplots()
    if len(intervals):
        ax.hist(intervals, bins=step_bins(intervals, int(ds.attrs["steps_per_revolution"])), color="#1f77b4",
                edgecolor="white")
        ax.axvline(summary["median_return_revolutions"], color="black", lw=0.8, ls="--", label="median")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no tracer returned to the surface", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("time between the starts of successive surface visits (revolutions)")
    ax.set_ylabel("intervals")
    ax.set_title(f"{summary['return_intervals']} intervals of {summary['tracers_returning']} of {summary['tracers']} "
                 f"tracers; mean time at the surface {summary['mean_surface_fraction']:.2f}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path.name


def report_run_tracers(ds, run_dir: Path) -> dict:
    """The tracer numbers and figures of one run (``run_dir``); {} for a run without tracers."""
    if not has_tracers(ds):
        return {}
    run_dir = Path(run_dir)
    summary = tracer_summary(ds)
    summary["files"] = {"paths": plot_tracer_paths(ds, run_dir / "tracer_paths.png"),
                        "returns": plot_surface_returns(ds, summary, run_dir / "surface_returns.png")}
    return summary


def tracers_html(run: dict) -> list[str]:
    """A run's tracer figures on the report page."""
    t = run.get("tracers") or {}
    if not t:
        return []
    d = run["dir"]
    median = t["median_return_revolutions"]
    out = [f"<p>{t['tracers']} tracers: at the surface {t['mean_surface_fraction']:.3g} of the time, in the flowing "
           f"layer {t['mean_layer_fraction']:.3g}; {t['return_intervals']} return intervals to the surface"
           + (f", median {median:.3g} rev" if median is not None and math.isfinite(median) else "") + ".</p>",
           '<div class="plots">']
    for key in ("paths", "returns"):
        out.append(f'<a href="{d}/{t["files"][key]}"><img src="{d}/{t["files"][key]}" alt="tracer {key}"></a>')
    out.append("</div>")
    return out


def _short(run: dict, width: int = 70) -> str:
    """A run's legend entry: its folder and as much of its label as fits."""
    text = f"{run['dir']}: {run['label']}"
    return text if len(text) <= width else text[: width - 3] + "..."


def study_mixing(runs: list[dict], folder: Path) -> dict:
    """The study's mixing figures from its runs' entries (those with a ``mixing`` part)."""
    from matplotlib.figure import Figure

    mixed = [r for r in runs if r.get("mixing")]
    if not mixed:
        return {}
    fig = Figure(figsize=(7.5, 4.6))
    ax = fig.subplots()
    for r in mixed:
        s = r["mixing"]["series"]
        ax.plot(s["revolutions"], s["intensity"], label=_short(r))
    ax.set_xlabel("revolutions")
    ax.set_ylabel("intensity of segregation")
    ax.set_yscale("log")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(folder / "mixing_curves.png", dpi=100)
    fig = Figure(figsize=(6, 4.2))
    ax = fig.subplots()
    for r in mixed:
        m = r["mixing"]
        if math.isfinite(m["tau_revolutions"]):
            ax.scatter(m["tau_revolutions"], m["bias"], label=_short(r))
            ax.annotate(r["dir"], (m["tau_revolutions"], m["bias"]), fontsize=7, xytext=(4, 4),
                        textcoords="offset points")
    ax.legend(fontsize=6, loc="best")
    ax.set_xscale("log")
    ax.set_xlabel("tau (revolutions)")
    ax.set_ylabel("bias (asymptotic intensity of segregation)")
    fig.tight_layout()
    fig.savefig(folder / "tau_bias.png", dpi=100)
    table = [{"run": r["label"], "layer": r["mixing"].get("layer", "mixed"),
              "diffusivity (m2/rad)": r["mixing"].get("diffusivity", 0.0),
              "tau (rev)": r["mixing"]["tau_revolutions"], "bias": r["mixing"]["bias"],
              "final intensity": r["mixing"]["final_intensity"], "final Lacey": r["mixing"]["final_lacey"],
              "unreached fraction": r["mixing"]["final_unreached_fraction"],
              "species drift": r["mixing"]["species_drift"]} for r in mixed]
    return {"curves": "mixing_curves.png", "tau_bias": "tau_bias.png", "table": table}


def study_html(summary: dict, fmt) -> list[str]:
    """The study's mixing section of the report page (``fmt`` formats a number)."""
    m = summary.get("mixing") or {}
    if not m:
        return []
    out = ["<h2>Mixing</h2>",
           "<p>Intensity of segregation: the concentration variance at the cell scale over its initial value; "
           "Lacey index: 1 minus the variance over samples of b x b x b cells over the segregated variance "
           "(random-mixture variance 0); tau and bias: the fit I = bias + (1 - bias) exp(-t / tau) from the first "
           "step that moved material (docs/mixing.md).</p>"]
    cols = list(m["table"][0])
    out.append("<table>" + "<tr>" + "".join(f"<th>{c}</th>" for c in cols) + "</tr>"
               + "".join("<tr>" + "".join(f"<td>{fmt(row[c])}</td>" for c in cols) + "</tr>" for row in m["table"])
               + "</table>")
    out.append(f'<div class="plots"><a href="{m["curves"]}"><img src="{m["curves"]}" alt="mixing curves"></a>'
               f'<a href="{m["tau_bias"]}"><img src="{m["tau_bias"]}" alt="tau against bias"></a></div>')
    return out


def run_html(run: dict) -> list[str]:
    """A run's mixing figures on the report page."""
    m = run.get("mixing") or {}
    if not m:
        return []
    d = run["dir"]
    files = m["files"]
    out = [f"<p>Species {', '.join(m['species'])} ({m.get('layer', 'mixed')} layer, diffusivity "
           f"{m.get('diffusivity', 0.0):g} m2/rad): tau = {m['tau_revolutions']:.3g} rev, bias = {m['bias']:.3g}, "
           f"final intensity {m['final_intensity']:.3g}, Lacey {m['final_lacey']:.3g}, unreached "
           f"{m['final_unreached_fraction']:.3g} of the material; species drift {m['species_drift']:.1e}.</p>",
           '<div class="plots">']
    for key in ("mixing", "sections"):
        out.append(f'<a href="{d}/{files[key]}"><img src="{d}/{files[key]}" alt="{key}"></a>')
    out.append("</div>")
    if files.get("surfaces"):
        out.append('<div class="pics">')
        for s in files["surfaces"]:
            out.append(f'<a href="{d}/{s["file"]}"><img src="{d}/{s["file"]}" alt="species at {s["time_rev"]:.3g} rev"></a>')
        out.append("</div>")
    if files.get("gif"):
        out.append(f'<p>The species, animated (the material; cut normal to the rotation axis): <a href="{d}/{files["gif"]}">'
                   f'<img src="{d}/{files["gif"]}" alt="species, animated" width="{GIF_SIZE[0]}"></a></p>')
    return out
