"""The narrow band: the cells near the free surface, the only ones a step can change.

In one step material moves only near the free surface (the dual is a surface height whose
slope is bounded, so only cells within a few cells of the surface can change:
``docs/physics.md``, section "The dual: a surface height with a slope bound"), so the 3-D
solve restricts its flux to the
faces between band cells; every other cell keeps its fill.  The band is the set of open
cells within ``width`` cells (Chebyshev distance) of an interface cell: a partly filled
cell, or a full or empty cell next to a cell of the other kind.

A band is a flat list of cells with, for each, the local index of its forward and
backward neighbour along x, y and z (or -1 where the face is a wall or leaves the band).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

#: a cell is full (empty) when its fill is within this of its open fraction (of zero)
FULL_TOL = 1e-9

_CUBE = np.ones((3, 3, 3), dtype=bool)
_CROSS = ndimage.generate_binary_structure(3, 1)


def interface_cells(fill: np.ndarray, open_frac: np.ndarray) -> np.ndarray:
    """Cells on the free surface: partly filled, or full/empty beside a not-full/not-empty open cell."""
    is_open = open_frac > 0
    full = is_open & (fill >= open_frac - FULL_TOL)
    empty = is_open & (fill <= FULL_TOL)
    partial = is_open & ~full & ~empty
    not_full_nbr = ndimage.binary_dilation(is_open & ~full, structure=_CROSS)
    not_empty_nbr = ndimage.binary_dilation(is_open & ~empty, structure=_CROSS)
    return partial | (full & not_full_nbr) | (empty & not_empty_nbr)


@dataclass
class Band:
    """Cells of the narrow band and their neighbour tables."""

    cells: np.ndarray  # flat indices into the grid, ascending
    forward: np.ndarray  # (N, 3) int32: local index of the +x/+y/+z neighbour, or -1
    backward: np.ndarray  # (N, 3) int32: local index of the -x/-y/-z neighbour, or -1
    position: np.ndarray  # (N, 3) float: cell centre (x, y, z) in cell units
    shell: np.ndarray  # (N,) bool: has an open neighbour outside the band
    width: int

    @property
    def size(self) -> int:
        return len(self.cells)


def build_band(mask: np.ndarray, is_open: np.ndarray, origin_cells: np.ndarray, width: int) -> Band:
    """Tables for the band ``mask`` (a boolean grid of open cells)."""
    shape = mask.shape
    cells = np.flatnonzero(mask)
    local = np.full(mask.size, -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    local = local.reshape(shape)
    k, j, i = np.unravel_index(cells, shape)
    forward = np.full((len(cells), 3), -1, dtype=np.int32)
    backward = np.full((len(cells), 3), -1, dtype=np.int32)
    for a, (dk, dj, di) in enumerate(((0, 0, 1), (0, 1, 0), (1, 0, 0))):
        n = (k + dk, j + dj, i + di)
        ok = (n[0] < shape[0]) & (n[1] < shape[1]) & (n[2] < shape[2])
        forward[ok, a] = local[n[0][ok], n[1][ok], n[2][ok]]
        m = (k - dk, j - dj, i - di)
        ok = (m[0] >= 0) & (m[1] >= 0) & (m[2] >= 0)
        backward[ok, a] = local[m[0][ok], m[1][ok], m[2][ok]]
    outside_open = is_open & ~mask
    shell = ndimage.binary_dilation(outside_open, structure=_CROSS)[mask]
    position = np.stack([i, j, k], axis=1) + 0.5 + origin_cells[None, :]
    return Band(cells, forward, backward, position.astype(float), shell, width)


def narrow_band(fill: np.ndarray, open_frac: np.ndarray, width: int, origin_cells: np.ndarray) -> Band:
    """The band of open cells within ``width`` cells of the free surface."""
    is_open = open_frac > 0
    mask = interface_cells(fill, open_frac)
    if width > 0:
        mask = ndimage.binary_dilation(mask, structure=_CUBE, iterations=width)
    mask &= is_open
    return build_band(mask, is_open, origin_cells, width)
