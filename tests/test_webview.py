"""The report's interactive 3-D view: its figure (plotly) from a synthetic run, and the page's pieces.

The view in a real browser is tested in tests/test_report.py (it needs the report).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from granlab import render
from granlab.reports import webview
from granlab.schedules import rotation_matrix

from synthetic import fill_below, run_dataset


@pytest.fixture(scope="module")
def turning_plane():
    """A box turned about y in 4 steps a quarter turn each, a plane at 20 degrees (container frame) in every snapshot."""
    slope = math.tan(math.radians(20))
    f = fill_below(lambda x, y: 0.05 + slope * x, n=8)
    steps = 4
    R = np.array([rotation_matrix([0, 1, 0], 2 * math.pi * k / steps) for k in range(steps + 1)])
    ds = run_dataset([f] * (steps + 1), list(range(steps + 1)), steps, n=8, orientations=R)
    return ds, render.RunPictures(ds)


def test_figure_phases_colours_and_lab_frame(turning_plane):
    ds, pics = turning_plane
    indices = [1, 2, 3, 4]
    fig = webview.run_figure(pics, indices, phase_start=0.0)
    data = fig["data"]
    assert len(data) == 3 * len(indices)
    assert [t["type"] for t in data[:3]] == ["mesh3d", "mesh3d", "scatter3d"]
    assert [bool(t["visible"]) for t in data] == [k < 3 for k in range(len(data))]
    steps = fig["layout"]["sliders"][0]["steps"]
    assert [s["label"] for s in steps] == ["90°", "180°", "270°", "360°"]
    for n, s in enumerate(steps):
        assert s["args"][0]["visible"] == [k // 3 == n for k in range(len(data))]
    limit = pics.height_limit(indices)
    for n, i in enumerate(indices):
        surface, wall = data[3 * n], data[3 * n + 1]
        assert surface["cmin"] == -limit and surface["cmax"] == limit
        low, high = surface["colorscale"][0][1], surface["colorscale"][-1][1]
        assert low == "#3b4cc0" and high == "#b40426"  # coolwarm, as the pictures: bowls blue, humps red
        assert len(surface["intensity"]) == len(surface["x"]) > 0
        # the surface drawn is RunPictures' lab-frame surface, the wall the container turned by R about the
        # origin (float32 in the page: 1e-6 m)
        pts = np.column_stack([surface["x"], surface["y"], surface["z"]]).astype(float)
        assert np.allclose(pts, np.asarray(pics.surface(i).points), atol=1e-6)
        wall_pts = np.column_stack([wall["x"], wall["y"], wall["z"]]).astype(float)
        turned = (np.asarray(pics.container.points) - pics.rot_origin) @ pics.orientations[i].T
        assert wall_pts.shape == turned.shape and np.allclose(wall_pts, turned, atol=1e-6)
    # the axis (y, turned about itself) stays on y
    axis = data[2]
    assert np.allclose(axis["x"], 0, atol=1e-12) and np.allclose(axis["z"], 0, atol=1e-12)


def test_meshes_are_thinned(turning_plane, monkeypatch):
    _, pics = turning_plane
    monkeypatch.setattr(webview, "MAX_TRIANGLES", 100)
    monkeypatch.setattr(webview, "MAX_WALL_TRIANGLES", 60)
    fig = webview.run_figure(pics, [2], phase_start=0.0)
    surface, wall = fig["data"][:2]
    assert pics.surface(2).n_cells > 100 and pics.container.n_cells > 60
    assert 0 < len(surface["i"]) <= 100 and 0 < len(wall["i"]) <= 60
    assert len(surface["intensity"]) == len(surface["x"])
    # decimate_pro keeps vertices: every drawn surface point is one of the full surface's
    full = np.asarray(pics.surface(2).points, dtype=np.float32)
    kept = np.column_stack([surface["x"], surface["y"], surface["z"]])
    assert all(np.any(np.all(full == p, axis=1)) for p in kept)


def test_view_script_and_page_pieces(turning_plane, tmp_path):
    _, pics = turning_plane
    name = webview.write_run_view(pics, [2, 4], 0.0, tmp_path, key="run-07")
    text = (tmp_path / name).read_text()
    head = 'window.granlabViews["run-07"] = '
    assert text.startswith("window.granlabViews = window.granlabViews || {};\n" + head)
    fig = json.loads(text.split(head, 1)[1].rstrip().rstrip(";"))
    assert len(fig["data"]) == 6 and fig["layout"]["scene"]["aspectmode"] == "cube"
    assert webview.copy_plotly_js(tmp_path) == "plotly.min.js"
    assert (tmp_path / "plotly.min.js").read_bytes() == webview.plotly_js_source().read_bytes()
    piece = webview.view_html("run-07", "run-07/view3d.js")
    assert 'id="view3d-run-07"' in piece and '<script src="run-07/view3d.js">' in piece
    assert "http" not in webview.PAGE_SCRIPT
