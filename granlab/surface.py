"""The free surface of a fill field, and the plane that fits it.

The free surface is the level set ``fill / open_fraction = 1/2``.  Its points are found
where that ratio crosses 1/2 between two neighbouring open cells along a grid line
(linear interpolation), which needs no mesh library and gives sub-cell positions.
Points near the walls, where the surface bends to meet them, can be left out by their
distance from the wall in cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage


def surface_points(fill, open_frac, grid, min_wall_distance: float = 0.0) -> np.ndarray:
    """Container-frame points (m, 3) of the level set fill/open = 1/2, at least ``min_wall_distance`` cells from a wall."""
    is_open = open_frac > 0
    ratio = np.where(is_open, fill / np.where(is_open, open_frac, 1.0), 0.0)
    inside = open_frac >= 0.5
    wall_distance = ndimage.distance_transform_edt(np.pad(inside, 1))[1:-1, 1:-1, 1:-1]
    points = []
    x0, y0, z0 = grid.origin
    for axis in range(3):
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis] = slice(None, -1)
        b[axis] = slice(1, None)
        ra, rb = ratio[tuple(a)], ratio[tuple(b)]
        both = is_open[tuple(a)] & is_open[tuple(b)]
        cross = both & ((ra - 0.5) * (rb - 0.5) < 0)
        if not cross.any():
            continue
        k, j, i = np.nonzero(cross)
        t = (ra[cross] - 0.5) / (ra[cross] - rb[cross])
        idx = np.stack([k, j, i], axis=1).astype(float)
        idx[:, axis] += t
        dist = np.minimum(wall_distance[tuple(a)][cross], wall_distance[tuple(b)][cross]) - 0.5
        keep = dist > min_wall_distance
        idx = idx[keep]
        points.append(
            np.stack(
                [x0 + (idx[:, 2] + 0.5) * grid.h, y0 + (idx[:, 1] + 0.5) * grid.h, z0 + (idx[:, 0] + 0.5) * grid.h],
                axis=1,
            )
        )
    return np.concatenate(points) if points else np.zeros((0, 3))


@dataclass
class PlaneFit:
    """Best-fit plane z = a x + b y + c (lab frame) of a point cloud."""

    inclination_deg: float  # angle between the plane and the horizontal
    rms: float  # RMS distance of the points from the plane (length units)
    normal: np.ndarray  # unit upward normal (lab frame)
    count: int


def fit_plane(points_lab: np.ndarray) -> PlaneFit:
    """Least-squares plane through lab-frame points, measured perpendicular to the plane (total least squares)."""
    if len(points_lab) < 3:
        return PlaneFit(math.nan, math.nan, np.full(3, math.nan), len(points_lab))
    centre = points_lab.mean(axis=0)
    _, s, vt = np.linalg.svd(points_lab - centre, full_matrices=False)
    normal = vt[-1]
    if normal[2] < 0:
        normal = -normal
    rms = float(s[-1] / math.sqrt(len(points_lab)))
    incl = math.degrees(math.acos(min(1.0, abs(normal[2]))))
    return PlaneFit(incl, rms, normal, len(points_lab))


def surface_normal(fill, open_frac, grid, up, min_wall_distance: float = 1.5) -> np.ndarray:
    """Unit normal of the plane fitted to the free surface (container frame), on the side of ``up``; NaN if no surface.

    A surface that runs exactly through cell centres (a settled layer of cells half full)
    has no crossing of 1/2 between neighbours; it is then found in the fill scaled by
    ``1 - 1e-9``, which puts it at those centres.
    """
    pts = surface_points(fill, open_frac, grid, min_wall_distance)
    if len(pts) < 3:
        pts = surface_points(np.asarray(fill) * (1 - 1e-9), open_frac, grid, min_wall_distance)
    normal = fit_plane(pts).normal
    return -normal if normal @ np.asarray(up, dtype=float) < 0 else normal


def tilt_to_axis(normal, axis) -> float:
    """Angle (degrees) between a plane of unit ``normal`` and the direction ``axis``: 0 when the plane contains it.

    Positive when the plane's normal leans towards ``axis``: the surface falls along it.
    The angle does not depend on the frame both are given in.
    """
    a = np.asarray(axis, dtype=float)
    return math.degrees(math.asin(float(np.clip(np.asarray(normal) @ (a / np.linalg.norm(a)), -1.0, 1.0))))
