"""The container-frame grid and the open fraction of each of its cells.

The grid is cubic, with ``n`` cells along the longest side of the container's bounding
box, and is centred on that box.  Arrays on it are indexed ``[k, j, i]`` = ``(z, y, x)``,
the order of the run dataset's ``fill(frame, z, y, x)``.

Open fractions are sub-sampled: a coarse pass over each cell's corner lattice finds the
cells cut by the wall, and only those are sampled finely (midpoints of ``sub**3``
sub-cells).  They depend only on (shape, grid), so they are cached.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .containers import Container

#: sub-cells per axis for the cells that the wall cuts
FINE_SAMPLES = 8
#: points per axis (corners included) of the pass that finds the cut cells
COARSE_SAMPLES = 4


@dataclass(frozen=True)
class Grid:
    """A cubic grid of ``shape = (nz, ny, nx)`` cells of side ``h`` whose lowest corner is ``origin``."""

    origin: tuple[float, float, float]
    h: float
    shape: tuple[int, int, int]

    @classmethod
    def around(cls, container: Container, n: int) -> "Grid":
        """The grid with ``n`` cells along the container's longest side, centred on its bounding box."""
        if not (isinstance(n, int) and n >= 2):
            raise ValueError(f"grid.n must be an integer >= 2, got {n!r}")
        lo, hi = container.bounds
        size = hi - lo
        h = float(size.max()) / n
        counts = np.maximum(1, np.ceil(size / h - 1e-9)).astype(int)
        centre = (lo + hi) / 2
        origin = centre - counts * h / 2
        nx, ny, nz = (int(c) for c in counts)
        return cls(tuple(float(o) for o in origin), h, (nz, ny, nx))

    def axis(self, name: str) -> np.ndarray:
        """Cell-centre coordinates along ``'x'``, ``'y'`` or ``'z'``."""
        a = "xyz".index(name)
        count = self.shape[2 - a]
        return self.origin[a] + (np.arange(count) + 0.5) * self.h

    def centres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Broadcastable (z, y, x)-shaped arrays of the cell-centre coordinates x, y, z."""
        x = self.axis("x")[None, None, :]
        y = self.axis("y")[None, :, None]
        z = self.axis("z")[:, None, None]
        return x, y, z

    @property
    def cell_volume(self) -> float:
        return self.h**3


def _fractions_from_samples(container, grid, samples, midpoints, cells=None):
    """Fraction of ``samples**3`` points inside the container, per cell (or per listed cell)."""
    if midpoints:
        offsets = (np.arange(samples) + 0.5) / samples
    else:
        offsets = np.linspace(0.0, 1.0, samples)
    ox, oy, oz = np.meshgrid(offsets, offsets, offsets, indexing="ij")
    ox, oy, oz = ox.ravel(), oy.ravel(), oz.ravel()
    o = np.asarray(grid.origin)
    if cells is None:
        nz, ny, nx = grid.shape
        k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
        cells = np.stack([k.ravel(), j.ravel(), i.ravel()], axis=1)
    out = np.empty(len(cells))
    chunk = max(1, 2_000_000 // len(ox))
    for start in range(0, len(cells), chunk):
        c = cells[start : start + chunk]
        x = o[0] + (c[:, 2, None] + ox[None, :]) * grid.h
        y = o[1] + (c[:, 1, None] + oy[None, :]) * grid.h
        z = o[2] + (c[:, 0, None] + oz[None, :]) * grid.h
        out[start : start + chunk] = container.inside(x, y, z).mean(axis=1)
    return out, cells


@functools.lru_cache(maxsize=16)
def _cached_open_fraction(container: Container, grid: Grid) -> np.ndarray:
    coarse, cells = _fractions_from_samples(container, grid, COARSE_SAMPLES, midpoints=False)
    frac = coarse.copy()
    cut = (coarse > 0) & (coarse < 1)
    if cut.any():
        fine, _ = _fractions_from_samples(
            container, grid, FINE_SAMPLES, midpoints=True, cells=cells[cut]
        )
        frac[cut] = fine
    frac = frac.reshape(grid.shape)
    frac.setflags(write=False)
    return frac


def open_fraction(container: Container, grid: Grid) -> np.ndarray:
    """Fraction of each cell's volume inside the container, shape ``grid.shape``, in [0, 1].

    Cached per (container, grid); the returned array is read-only.
    """
    return _cached_open_fraction(container, grid)


def settled_fill(open_frac: np.ndarray, grid: Grid, fraction: float) -> tuple[np.ndarray, float]:
    """Material at rest under gravity along -z: a horizontal surface holding ``fraction`` of the open volume.

    The open part of a cell is treated as spread evenly over its height, so the fill of a
    cell cut by the surface plane ``z = level`` is ``v * (level - z_bottom) / h``.  The
    material volume is a piecewise-linear increasing function of the level, so the level
    is found exactly on the linear piece that holds the target.

    Returns ``(fill, level)`` with ``fill`` in cell-volume fractions (0..open fraction).
    """
    if not (0.0 <= fraction <= 1.0):
        raise ValueError(f"material.fill must be in [0, 1], got {fraction!r}")
    layer = open_frac.sum(axis=(1, 2))  # open volume of each z layer, in cells
    target = fraction * layer.sum()
    below = np.concatenate([[0.0], np.cumsum(layer)])
    k = int(np.searchsorted(below, target, side="right") - 1)
    k = min(max(k, 0), len(layer) - 1)
    part = 0.0 if layer[k] == 0 else min(max((target - below[k]) / layer[k], 0.0), 1.0)
    fill = np.zeros_like(open_frac, dtype=float)
    fill[:k] = open_frac[:k]
    fill[k] = open_frac[k] * part
    level = grid.origin[2] + (k + part) * grid.h
    return fill, level


def require_resolved(grid: Grid, open_frac: np.ndarray) -> None:
    """Refuse grids too coarse to hold the container at all."""
    if not np.any(open_frac > 0):
        raise ValueError("the grid holds no open cell: increase grid.n")
    if math.isclose(float(open_frac.sum()), 0.0):
        raise ValueError("the container has no volume on this grid")
