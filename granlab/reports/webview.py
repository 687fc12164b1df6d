"""An interactive 3-D view of a run for the HTML report: plotly, offline, from the report folder alone.

**What is shown.**  The same lab-frame scene as the report's pictures
(:class:`granlab.render.RunPictures`): at each of the report's phases, the free surface
coloured by its height above the snapshot's best-fit plane (cells; red humps, blue bowls,
one colour scale for the run), the container wall (translucent) and the rotation axis
(grey).  A slider steps through the phases; the mouse turns, zooms and pans the view.

**Offline.**  plotly draws with WebGL in the browser from its JavaScript bundle, which the
``plotly`` package from PyPI ships (``plotly.min.js``): :func:`copy_plotly_js` copies it
into the report folder, and the page loads it with a relative ``<script src>``; nothing is
fetched at view time.  Each run's figure is a small script of its own
(``run-NN/view3d.js``, loaded by ``<script src>`` because a browser reads no JSON file
beside a page opened from disk) that registers the figure under the run's folder name.

**One view at a time.**  A browser keeps only some WebGL contexts alive (about 16), so the
page draws one run's view at a time: the first run's when the page opens, another's when
its button is pressed (the one shown before is released).

**Size.**  A surface of more than :data:`MAX_TRIANGLES` triangles, and a wall of more
than :data:`MAX_WALL_TRIANGLES`, is thinned with VTK's ``vtkDecimatePro`` (topology kept;
it only removes vertices, so the heights of those left are the drawn ones); coordinates go
as float32, vertex numbers as int16 where they fit.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np

from .. import diagnostics as D

#: the plotly bundle's name in the report folder
PLOTLY_JS = "plotly.min.js"

#: a run's figure script, in its run folder
VIEW_JS = "view3d.js"

#: the most triangles the drawn free surface keeps (each phase)
MAX_TRIANGLES = 6000

#: the most triangles the drawn container wall keeps (translucent context: coarser than the surface)
MAX_WALL_TRIANGLES = 2500

#: the container's opacity and colour (as in the pictures)
CONTAINER_OPACITY = 0.18
CONTAINER_COLOUR = "#8fa8c8"

#: points of the colour scale: the pictures' map (matplotlib's coolwarm: blue bowls, red humps), sampled
COLOURSCALE_POINTS = 11


def colourscale(name: str = "coolwarm", points: int = COLOURSCALE_POINTS) -> list:
    """A plotly colour scale ``[[position, "#rrggbb"], ...]`` sampled from matplotlib's map ``name``.

    Given as explicit colours, so the view's colours are the pictures' whatever names
    plotly.py and plotly.js give their own scales.
    """
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    cmap = colormaps[name]
    return [[k / (points - 1), to_hex(cmap(k / (points - 1)))] for k in range(points)]


def plotly_js_source() -> Path:
    """The ``plotly.min.js`` the installed plotly package ships."""
    import plotly

    path = Path(plotly.__file__).parent / "package_data" / PLOTLY_JS
    if not path.is_file():  # pragma: no cover - every plotly wheel ships it
        raise FileNotFoundError(f"{path}: the plotly package has no bundled {PLOTLY_JS}")
    return path


def copy_plotly_js(folder) -> str:
    """Copy plotly's JavaScript bundle into ``folder``; returns its file name (for ``<script src>``)."""
    shutil.copyfile(plotly_js_source(), Path(folder) / PLOTLY_JS)
    return PLOTLY_JS


def _thinned(mesh, most: int):
    """``mesh`` as triangles, decimated (vertices removed, topology kept) to at most ``most`` of them."""
    tri = mesh.triangulate()
    if tri.n_cells > most:
        tri = tri.decimate_pro(1.0 - most / tri.n_cells, preserve_topology=True)
    return tri


def _mesh3d(mesh, **style) -> dict:
    """A plotly ``mesh3d`` trace (as a dict) of a triangle mesh."""
    pts = np.asarray(mesh.points, dtype=np.float32)
    faces = np.asarray(mesh.faces).reshape(-1, 4)[:, 1:] if mesh.n_cells else np.zeros((0, 3), dtype=int)
    faces = faces.astype(np.int16 if len(pts) <= np.iinfo(np.int16).max else np.int32)
    return dict(type="mesh3d", x=pts[:, 0], y=pts[:, 1], z=pts[:, 2], i=faces[:, 0], j=faces[:, 1], k=faces[:, 2],
                **style)


def run_figure(pics, indices, phase_start: float, limit: float | None = None) -> dict:
    """The plotly figure (``{"data", "layout"}``) of snapshots ``indices`` of a :class:`~granlab.render.RunPictures`.

    Three traces a phase (surface, container, axis), those of the first phase visible; a
    slider shows one phase at a time.  ``limit``: the colour limit (cells), by default
    :meth:`~granlab.render.RunPictures.height_limit` of ``indices``.
    """
    indices = [int(i) for i in indices]
    limit = pics.height_limit(indices) if limit is None else float(limit)
    axis_dir = pics.axis / np.linalg.norm(pics.axis)
    wall = _thinned(pics.container, MAX_WALL_TRIANGLES) if pics.container.n_points else None
    data, labels = [], []
    for n, i in enumerate(indices):
        R = pics.orientations[i]
        visible = n == 0
        surf = pics.surface(i)
        if surf.n_points:
            surf = _thinned(surf, MAX_TRIANGLES)
            data.append(_mesh3d(surf, intensity=np.asarray(surf.point_data["height"], dtype=np.float32),
                                colorscale=colourscale(), cmin=-limit, cmax=limit,
                                colorbar=dict(title=dict(text="height above plane (cells)", side="right"),
                                              len=0.6, thickness=14),
                                name="free surface", showscale=True, flatshading=False, visible=visible,
                                hovertemplate="height %{intensity:.2f} cells<extra></extra>"))
        else:
            data.append(dict(type="scatter3d", x=[], y=[], z=[], visible=visible, showlegend=False))
        if wall is not None:
            moved = wall.copy()
            moved.points = D.to_lab(np.asarray(wall.points), R, pics.rot_origin)
            data.append(_mesh3d(moved, color=CONTAINER_COLOUR, opacity=CONTAINER_OPACITY, name="container",
                                hoverinfo="skip", visible=visible, flatshading=True))
        else:
            data.append(dict(type="scatter3d", x=[], y=[], z=[], visible=visible, showlegend=False))
        a = R @ axis_dir * 1.15 * pics.radius
        data.append(dict(type="scatter3d", mode="lines", x=[-a[0], a[0]], y=[-a[1], a[1]], z=[-a[2], a[2]],
                         line=dict(color="#777777", width=4), name="rotation axis", hoverinfo="skip",
                         showlegend=False, visible=visible))
        labels.append(pics.frame_label(i, phase_start).replace("\n", "; "))
    per_phase = 3
    steps = []
    for n, i in enumerate(indices):
        vis = [k // per_phase == n for k in range(len(data))]
        phase = math.degrees(float(pics.ds.frame_time.values[i]) - phase_start)
        steps.append(dict(method="update", label=f"{phase:.0f}°", args=[{"visible": vis}, {"title.text": labels[n]}]))
    r = 1.15 * pics.radius
    d = _view_direction(pics.axis)
    layout = dict(
        title=dict(text=labels[0] if labels else "", font=dict(size=13), x=0.02),
        margin=dict(l=0, r=0, t=40, b=0),
        height=560,
        showlegend=False,
        paper_bgcolor="white",
        scene=dict(xaxis=dict(range=[-r, r], title=dict(text="x (m)")),
                   yaxis=dict(range=[-r, r], title=dict(text="y (m)")),
                   zaxis=dict(range=[-r, r], title=dict(text="z (m), up")),
                   aspectmode="cube", domain=dict(x=[0.0, 1.0], y=[0.12 if len(steps) > 1 else 0.0, 1.0]),
                   camera=dict(eye=dict(x=1.3 * d[0], y=1.3 * d[1], z=1.3 * d[2]), up=dict(x=0, y=0, z=1))),
        sliders=[dict(active=0, steps=steps, currentvalue=dict(prefix="phase "), pad=dict(t=10))] if len(steps) > 1
        else [],
    )
    return {"data": data, "layout": layout}


def _view_direction(axis) -> np.ndarray:
    from ..render import view_direction

    return view_direction(axis)


def write_run_view(pics, indices, phase_start: float, run_dir, key: str, limit: float | None = None) -> str:
    """Write ``run_dir/view3d.js``, registering the figure of :func:`run_figure` as ``granlabViews[key]``; its name."""
    import plotly.graph_objects as go
    import plotly.io as pio

    figure = go.Figure(run_figure(pics, indices, phase_start, limit))  # validated; arrays go as base64 typed arrays
    figure.layout.template = "none"  # plotly.js's own defaults, not plotly.py's default template
    text = pio.to_json(figure, pretty=False)
    path = Path(run_dir) / VIEW_JS
    path.write_text(f"window.granlabViews = window.granlabViews || {{}};\n"
                    f"window.granlabViews[{json.dumps(key)}] = {text};\n", encoding="utf-8")
    return VIEW_JS


#: the page's script: draws one run's view at a time into its ``div.view3d``
PAGE_SCRIPT = """
(function () {
  var shown = null;
  function show(key) {
    var fig = (window.granlabViews || {})[key];
    var div = document.getElementById("view3d-" + key);
    if (!fig || !div || typeof Plotly === "undefined") { return; }
    if (shown && shown !== div) {
      Plotly.purge(shown);
      shown.style.display = "none";
      var old = document.getElementById("view3d-button-" + shown.dataset.key);
      if (old) { old.disabled = false; }
    }
    div.style.display = "block";
    Plotly.newPlot(div, fig.data, fig.layout, {displaylogo: false, responsive: true});
    shown = div;
    var button = document.getElementById("view3d-button-" + key);
    if (button) { button.disabled = true; }
  }
  window.granlabShowView = show;
  window.addEventListener("load", function () {
    var first = document.querySelector("div.view3d");
    if (first) { show(first.dataset.key); }
  });
})();
"""


def view_html(key: str, script: str) -> str:
    """The run section's part of the page: the view's button and its (hidden until shown) ``div``."""
    return (f'<p><button type="button" id="view3d-button-{key}" onclick="granlabShowView(\'{key}\')">'
            f"3-D view (turn it with the mouse)</button></p>"
            f'<div class="view3d" id="view3d-{key}" data-key="{key}" style="display:none"></div>'
            f'<script src="{script}"></script>')


__all__ = ["colourscale", "PLOTLY_JS", "VIEW_JS", "MAX_TRIANGLES", "MAX_WALL_TRIANGLES", "copy_plotly_js", "plotly_js_source", "run_figure",
           "write_run_view", "PAGE_SCRIPT", "view_html"]
