"""The species pictures' helpers: the camera framed on the container, the material as a solid and its cut-away."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granlab import render


@pytest.mark.parametrize("direction", [(0.3, 0.8, 0.5), (1.0, 0.0, 0.2), (-0.2, -0.5, 0.9)])
def test_framed_camera_fits_every_point_and_no_more_than_its_margin(direction):
    """Each point lies inside the 30 degree view (and the window's aspect across); the farthest-out point
    uses at least 1/margin of the room, to 1e-9: the framing is tight."""
    rng = np.random.default_rng(0)
    points = rng.normal(size=(200, 3)) * [0.8, 0.2, 0.5] + [0.3, -0.1, 0.2]
    window = (500, 460)
    margin = 1.12
    focal, position = render.framed_camera(points, direction, window, 30.0, margin)
    forward = (focal - position) / np.linalg.norm(focal - position)
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    assert np.allclose(-forward, d, atol=1e-12)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = points - position
    depth = rel @ forward
    half = math.tan(math.radians(15.0))
    used = np.maximum(np.abs(rel @ up) / (depth * half), np.abs(rel @ right) / (depth * half * window[0] / window[1]))
    assert np.all(depth > 0) and used.max() <= 1.0 + 1e-12
    assert used.max() >= 1.0 / margin - 1e-9


def box_fill(n=12, level=0.5):
    """A closed box of n^3 cells (side 1) with a flat surface at ``level`` of its height."""
    open_frac = np.ones((n, n, n))
    heights = (np.arange(n) + 0.5) / n
    z_fill = np.clip(level * n - np.arange(n), 0.0, 1.0)
    fill = np.broadcast_to(z_fill[:, None, None], (n, n, n)).copy()
    return fill, open_frac, heights, 1.0 / n


@pytest.mark.parametrize("level", [0.5, 0.43])
def test_material_solid_holds_the_material_to_a_quarter_cell(level):
    """Its volume is the material's to a quarter of a cell layer over the box's unit area (the level set
    interpolated between cell centres sits off the partly filled cells' surface by less than that), and its
    top is the surface's height to the same."""
    fill, open_frac, _, h = box_fill(level=level)
    rgb = np.zeros(fill.shape + (3,))
    rgb[..., 0] = 1.0
    solid = render.material_solid(fill, open_frac, rgb, (0.0, 0.0, 0.0), h)
    volume = float(solid.volume)
    material = float(fill.sum()) * h**3
    assert abs(volume - material) <= 0.25 * h
    assert np.allclose(solid.point_data["rgb"], [1.0, 0.0, 0.0])
    lo, hi = np.asarray(solid.bounds).reshape(3, 2).T
    assert hi[2] == pytest.approx(level, abs=0.25 * h)


def test_cut_away_keeps_the_far_half_and_its_cut_face():
    fill, open_frac, _, h = box_fill()
    rgb = np.ones(fill.shape + (3,))
    solid = render.material_solid(fill, open_frac, rgb, (0.0, 0.0, 0.0), h)
    cut = render.cut_away(solid, (0.0, 1.0, 0.0), (0.5, 0.5, 0.5))
    y = np.asarray(cut.points)[:, 1]
    assert y.max() <= 0.5 + 1e-9 and (np.abs(y - 0.5) < 1e-9).sum() > 10  # nothing beyond the plane; a face on it
    assert cut.n_cells > 0


def test_species_view_direction_looks_mostly_along_the_axis_from_above():
    for axis in ((0, 1, 0), (1, 1, 0), (0.2, 0.1, 1.0)):
        a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
        d = render.species_view_direction(axis)
        assert np.linalg.norm(d) == pytest.approx(1.0) and d[2] > 0
        if abs(a[2]) < 0.5:
            assert abs(d @ a) > 0.7  # the cut normal to the axis is seen nearly face-on
