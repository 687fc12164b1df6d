"""The mixing part of a study's report: per run its curves, cross-sections and species pictures; per study the
curves of every run in one figure and the tau-bias scatter.

Per run with species (``run-NN/``)::

    mixing.png            intensity of segregation, Lacey index and unreached fraction against revolutions
    sections.png          the species on the container frame's three mid-planes at up to four chosen revolutions
    species_NN.png        the species on the free surface at those revolutions (pyvista, as the surface pictures)
    species.gif           the species on the free surface at every snapshot (at most ``GIF_FRAMES``), animated

Per run with tracers (``[tracers]``)::

    tracer_paths.png      a few tracers' paths in 3-D, container frame, inside the container's outline
    surface_returns.png   the histogram of the tracers' return intervals to the surface (revolutions)

Per study: ``mixing_curves.png`` (the intensity of segregation of every run) and
``tau_bias.png`` (each run's fitted time constant against its asymptotic value).  A cell's
colour mixes the species' colours by their concentrations (``PALETTE``), so a mixture
of two species shows as their blend.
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
#: the most snapshots the animation shows (evenly spread over the run), and its frames' size (pixels)
GIF_FRAMES = 30
GIF_SIZE = (400, 300)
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


def plot_sections(ds, frames: list[int], path: Path) -> str:
    """The species on the three container-frame mid-planes (rows: the chosen snapshots)."""
    from matplotlib.figure import Figure

    conc = ds.concentration
    fill = ds.fill
    open_frac = ds.open_fraction.values
    nz, ny, nx = open_frac.shape
    planes = (("y", ny // 2, "x", "z"), ("x", nx // 2, "y", "z"), ("z", nz // 2, "x", "y"))
    fig = Figure(figsize=(3 * len(planes), 2.8 * len(frames)))
    axes = fig.subplots(len(frames), len(planes), squeeze=False)
    for row, f in enumerate(frames):
        c = conc[f].values
        material = fill[f].values > 0
        rgb = colours(c)
        rgb[~material] = 1.0
        rgb[open_frac <= 0] = 0.85
        for col, (axis, i, h_name, v_name) in enumerate(planes):
            sl = {"z": (i, slice(None), slice(None)), "y": (slice(None), i, slice(None)),
                  "x": (slice(None), slice(None), i)}[axis]
            img = rgb[sl]  # (z, x) / (z, y) / (y, x)
            ax = axes[row, col]
            ax.imshow(img, origin="lower", interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_xlabel(h_name, fontsize=8)
            ax.set_ylabel(v_name, fontsize=8)
            rev = float(ds.frame_time.values[f]) / (2 * math.pi)
            ax.set_title(f"{axis} = mid, t = {rev:.3g} rev", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return path.name


def _surface_colours(pics, ds, index: int, surf):
    """Colours of the lab-frame surface ``surf`` of snapshot ``index``: its material cells' species, container frame."""
    from scipy import ndimage

    from .. import diagnostics as D

    c = ds.concentration[index].values
    material = ds.fill[index].values > 0
    if not material.any():
        return np.ones((surf.n_points, 3))
    _, nearest = ndimage.distance_transform_edt(~material, return_indices=True)
    rgb = colours(c)[tuple(nearest)]
    R = pics.orientations[index]
    p = np.asarray(surf.points) @ R + pics.rot_origin  # lab -> container frame: R^T p + origin
    grid = D.grid_of(ds)
    ijk = np.floor((p - np.asarray(grid.origin)) / grid.h).astype(int)
    nz, ny, nx = material.shape
    i = np.clip(ijk[:, 0], 0, nx - 1)
    j = np.clip(ijk[:, 1], 0, ny - 1)
    k = np.clip(ijk[:, 2], 0, nz - 1)
    return rgb[k, j, i]


def render_species(ds, out_dir: Path, frames: list[int]) -> dict:
    """The species on the free surface: PNGs of ``frames`` and a GIF of up to ``GIF_FRAMES`` snapshots."""
    from PIL import Image

    from ..render import RunPictures

    pics = RunPictures(ds)
    n = ds.sizes["frame"]
    every = max(1, int(math.ceil(n / GIF_FRAMES)))
    indices = sorted(set(range(0, n, every)) | {n - 1} | set(frames))
    p = pics._plotter()
    pngs, gif = [], []
    try:
        for index in indices:
            p.clear_actors()
            pics.draw(p, index, 1.0, None)
            p.remove_actor("surface")
            surf = pics.surface(index)
            if surf.n_points:
                p.add_mesh(surf, scalars=_surface_colours(pics, ds, index, surf), rgb=True, smooth_shading=True,
                           name="species", render=False)
            for title in list(p.scalar_bars.keys()):  # the height bar draw() added: the colours are species here
                p.remove_scalar_bar(title)
            rev = float(ds.frame_time.values[index]) / (2 * math.pi)
            p.add_text(f"t = {rev:.3g} rev", position="upper_left", font_size=10, color="black", name="label",
                       render=False)
            p.render()
            img = p.screenshot(return_img=True)
            if index in frames:
                name = f"species_{len(pngs):02d}.png"
                Image.fromarray(img).save(out_dir / name)
                pngs.append({"file": name, "time_rev": rev})
            small = Image.fromarray(img).resize(GIF_SIZE, Image.Resampling.LANCZOS)
            gif.append(small.convert("P", palette=Image.Palette.ADAPTIVE, colors=64))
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


def _container_outline(ax, ds) -> None:
    """The container wall, translucent, shaded and decimated, on the 3-D axes ``ax`` (container frame)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .. import diagnostics as D
    from ..render import container_mesh

    grid = D.grid_of(ds)
    wall = container_mesh(np.asarray(ds.open_fraction.values), grid.origin, grid.h)
    if not wall.n_points:
        return
    wall = wall.triangulate()
    if wall.n_cells > OUTLINE_TRIANGLES:
        wall = wall.decimate(1.0 - OUTLINE_TRIANGLES / wall.n_cells)
    faces = np.asarray(wall.faces).reshape(-1, 4)[:, 1:]
    points = np.asarray(wall.points)
    ax.add_collection3d(Poly3DCollection(points[faces], facecolors="#8fa8c8", linewidths=0, alpha=0.12,
                                         shade=True))
    lo, hi = points.min(axis=0), points.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-9)))


def plot_tracer_paths(ds, path: Path) -> str:
    """A few tracers' container-frame paths (start o, end x) inside the container's outline."""
    from matplotlib import colormaps
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot(projection="3d")
    _container_outline(ax, ds)
    position = ds.tracer_position.values
    cmap = colormaps["tab10"]
    for n, tracer in enumerate(path_tracers(ds)):
        p = position[:, tracer]
        colour = cmap(n % 10)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, lw=1.0, label=f"tracer {tracer}")
        ax.scatter(*p[0], color=colour, marker="o", s=18)
        ax.scatter(*p[-1], color=colour, marker="x", s=24)
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.set_zlabel("z (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    rev = float(ds.time.values[-1]) / (2 * math.pi)
    ax.set_title(f"tracer paths, container frame, 0 to {rev:.3g} rev (o start, x end)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path.name


def plot_surface_returns(ds, summary: dict, path: Path) -> str:
    """The histogram of the return intervals to the surface (revolutions), all tracers together."""
    from matplotlib.figure import Figure

    intervals = np.asarray(ds.surface_return_interval.values, dtype=float)
    fig = Figure(figsize=(6.4, 3.6))
    ax = fig.subplots()
    if len(intervals):
        ax.hist(intervals, bins="auto", color="#1f77b4", edgecolor="white")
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
           + (f", median {median:.3g} rev" if math.isfinite(median) else "") + ".</p>", '<div class="plots">']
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
        out.append(f'<p>Species on the surface: <a href="{d}/{files["gif"]}"><img src="{d}/{files["gif"]}" '
                   'alt="species, animated" width="400"></a></p>')
    return out
